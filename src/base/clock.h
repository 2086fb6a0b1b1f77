/*
 * clock.h - the daemon's one clock.  Blocks, timeouts, schedules and
 * backoff all run on CLOCK_MONOTONIC, which never steps; CLOCK_REALTIME is
 * read only for the wall-clock time that is published (architecture.md,
 * "One clock").
 */
#ifndef FKFD_CLOCK_H
#define FKFD_CLOCK_H

#include <stdatomic.h>
#include <stdint.h>

#define CLOCK_NS_PER_S 1000000000LL
/* The longest clock_sleep_until sleeps between looks at its stop flag:
 * what "a stop ends a sleep promptly" means for every thread. */
#define CLOCK_SLICE_NS 50000000LL

/* CLOCK_MONOTONIC in nanoseconds. */
int64_t clock_mono_ns(void);
/* CLOCK_REALTIME in seconds, for publishing only. */
double clock_wall_s(void);
/* CLOCK_REALTIME in nanoseconds: to move a kernel time stamp (which is
 * realtime) onto the monotonic clock. */
int64_t clock_wall_ns(void);

/* Sleep until t_ns on CLOCK_MONOTONIC (absolute, so a schedule built on it
 * does not drift).  With a stop flag the sleep is cut into CLOCK_SLICE_NS
 * slices and ends as soon as *stop is seen nonzero; stop may be NULL.
 * Returns 1 if it ended because of *stop, 0 when t_ns was reached. */
int clock_sleep_until(int64_t t_ns, const atomic_int *stop);

/* Exponential backoff between retries (reconnecting, re-binding): the
 * first wait is min_ns, each failure doubles the next one up to max_ns, a
 * success starts again at min_ns.  A ceiling below min_ns means "retry
 * every min_ns". */
typedef struct clock_backoff {
    int64_t min_ns, max_ns;
    int64_t next_ns; /* the wait before the next try */
} clock_backoff;

void clock_backoff_init(clock_backoff *b, int64_t min_ns, int64_t max_ns);
/* After a failed try: the wait before the next one (then doubled). */
int64_t clock_backoff_next(clock_backoff *b);
/* After a successful try. */
void clock_backoff_reset(clock_backoff *b);

#endif
