/* clock.c - see clock.h */
#include "clock.h"

#include <time.h>

static int64_t read_ns(clockid_t c)
{
    struct timespec ts;
    clock_gettime(c, &ts);
    return (int64_t)ts.tv_sec * CLOCK_NS_PER_S + ts.tv_nsec;
}

int64_t clock_mono_ns(void)
{
    return read_ns(CLOCK_MONOTONIC);
}

int64_t clock_wall_ns(void)
{
    return read_ns(CLOCK_REALTIME);
}

double clock_wall_s(void)
{
    /* seconds and nanoseconds apart: a double holds today's seconds with
     * sub-microsecond resolution, the nanosecond sum would round first */
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    return (double)ts.tv_sec + ts.tv_nsec * 1e-9;
}

int clock_sleep_until(int64_t t_ns, const atomic_int *stop)
{
    for (;;) {
        if (stop && atomic_load_explicit(stop, memory_order_relaxed))
            return 1;
        int64_t now = clock_mono_ns();
        if (now >= t_ns)
            return 0;
        int64_t wake = stop && t_ns - now > CLOCK_SLICE_NS ? now + CLOCK_SLICE_NS : t_ns;
        struct timespec ts = {.tv_sec = wake / CLOCK_NS_PER_S, .tv_nsec = wake % CLOCK_NS_PER_S};
        /* EINTR (a signal) just goes round again: the deadline is absolute */
        clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL);
    }
}

void clock_backoff_init(clock_backoff *b, int64_t min_ns, int64_t max_ns)
{
    b->min_ns = min_ns;
    b->max_ns = max_ns > min_ns ? max_ns : min_ns;
    b->next_ns = min_ns;
}

int64_t clock_backoff_next(clock_backoff *b)
{
    int64_t wait = b->next_ns;
    b->next_ns = wait > b->max_ns / 2 ? b->max_ns : wait * 2;
    return wait;
}

void clock_backoff_reset(clock_backoff *b)
{
    b->next_ns = b->min_ns;
}
