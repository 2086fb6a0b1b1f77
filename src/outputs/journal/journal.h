/*
 * journal.h - what the journal hears of each block: a sensor's status
 * word changing, a link's samples beginning and ceasing to be dropped, the
 * wall clock stepping.  The registers and LCM show these block by block;
 * the journal says when they change, in words and with the figures, so an
 * operator reading it afterwards sees when and where the plant's trouble
 * began and ended, and why.
 *
 * A sensor's states (stale, out of range, rejected, faulty, substituted)
 * are each said when entered, with the figures that put it there (w, the
 * value, the plausible range where one is configured, the value served
 * instead), and when left, with how long it lasted ("used again after 12
 * blocks").  Re-admission and a step found in its bias last one block and
 * are said in that block.  What changed in one block is one line, its
 * parts joined by "; ".  New trouble (stale, out of range, faulty, a step)
 * is a warning, the rest a notice.
 *
 * Every line is rate-limited per sensor, per link and for the clock: the
 * first JW_BURST changes in a window of JW_INTERVAL_S are said at once
 * (a sensor going rejected, then faulty); further ones are counted and
 * said as one summary line (or with the next line) once the window has
 * passed, so that a flapping sensor gives at most JW_BURST + 1 lines a
 * minute.  A sensor's state entered or event not yet said in the window
 * is said all the same: at most one line more for each kind.  Time is
 * the block's (fkfd_snapshot.time, on the monotonic clock).
 *
 * The estimator thread calls jw_block for every block it publishes; every
 * size is fixed at jw_create (nothing is allocated per block: the soak
 * test and test_journal count allocations).  The status bit
 * SENSOR_NO_DATA is left out: a sensor read less often than once a block
 * has it in most blocks, and one without data for long enough turns
 * stale, which is said.
 */
#ifndef FKFD_JOURNAL_H
#define FKFD_JOURNAL_H

#include "config.h"
#include "snapshot.h"

#include <stddef.h>
#include <stdint.h>

/* Lines about one sensor, one link, the clock: at most JW_BURST in
 * JW_INTERVAL_S seconds, then a summary. */
#define JW_INTERVAL_S 60.0
#define JW_BURST 3
/* Seconds without a drop after which a link's drops have stopped. */
#define JW_DROPS_QUIET_S 5.0
/* A change of CLOCK_REALTIME - CLOCK_MONOTONIC from one block to the next
 * beyond this is a step (NTP slews at most 500 ppm: 50 us a 0.1 s block). */
#define JW_STEP_NS 1000000000LL

typedef struct jw jw;

/* NULL when out of memory. */
jw *jw_create(const fkfd_config *cfg);
void jw_destroy(jw *w);

/* The wall clock's offset from the monotonic one (CLOCK_REALTIME -
 * CLOCK_MONOTONIC, ns) at the block of time t_s: a change beyond
 * JW_STEP_NS since the previous call is a step, logged with its size.
 * Returns the steps seen so far. */
uint64_t jw_clock(jw *w, int64_t offset_ns, double t_s);

/* One published block: its sensors' status words and figures (raw, w,
 * corrected and its sd, bias and its sd), its links' dropped counters
 * (snap->links[i].dropped, snap->n_links of them). */
void jw_block(jw *w, const fkfd_snapshot *snap);

/* A status word in words, e.g. "rejected as an outlier, faulty"; "ok"
 * for none of the bits journal.h watches (the summary lines). */
const char *jw_status_words(uint32_t status, char *buf, size_t size);

#endif
