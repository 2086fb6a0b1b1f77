/*
 * lcmpub.h - publishing every block on LCM from a thread of its own, so
 * that LCM never delays the estimator.
 *
 * The estimator thread hands each block over with lp_publish: the
 * snapshot and the block's samples are copied into one of queue_blocks
 * slots allocated at creation, and the publisher thread is woken.  When
 * every slot is taken (the publisher lags queue_blocks blocks behind) the
 * block is dropped and counted as missed; lp_publish never waits, never
 * allocates.  The publisher thread sends per block fkf.estimate_t, then
 * fkf.health_t, then (lcm.publish_samples) fkf.samples_t, each encoded
 * into one buffer allocated at creation; the lcm_t is used by that thread
 * alone.
 */
#ifndef FKFD_LCMPUB_H
#define FKFD_LCMPUB_H

#include "config.h"
#include "lcmmsg.h"
#include "sample.h"
#include "snapshot.h"

#include <lcm/lcm.h>
#include <stddef.h>
#include <stdint.h>

typedef struct lp_publisher lp_publisher;

typedef struct lp_counters {
    uint64_t published;     /* messages sent */
    uint64_t send_errors;   /* messages LCM refused (or that did not encode) */
    uint64_t missed_blocks; /* blocks dropped: every slot was taken */
} lp_counters;

/* The daemon's counters for fkf.health_t, filled on the publisher thread
 * once per block (so whatever it reads must be safe to read from there);
 * the lcm_* fields are the publisher's and filled by it afterwards. */
typedef void (*lp_stats_fn)(void *ctx, lm_stats *out);

/* lcm_create(the lcm group's url) and the thread.  stats may be NULL (health
 * then has zero link and server counters).  NULL with err on failure:
 * an LCM URL that does not open is an error, never silently no LCM. */
lp_publisher *lp_create(const fkfd_config *cfg, lp_stats_fn stats, void *ctx, char *err,
                        size_t err_size);
/* Publishes what was queued, stops the thread, frees everything. */
void lp_destroy(lp_publisher *p);
/* Estimator thread: queue one block.  0, or -1 when it was dropped (every
 * slot taken; counted).  n beyond the block capacity is cut (counted as
 * nothing: the assembler never makes such a block). */
int lp_publish(lp_publisher *p, const fkfd_snapshot *snap, const fkfd_sample *samples,
               uint32_t n);
/* From any thread. */
void lp_counters_get(lp_publisher *p, lp_counters *out);
/* The LCM instance, for a subscriber in the same process (memq:// in the
 * tests); in fkfd nothing but the publisher thread touches it. */
lcm_t *lp_lcm(lp_publisher *p);
/* Bytes a publisher takes for cfg, the lcm_t aside (for --check). */
size_t lp_memory(const fkfd_config *cfg);

#endif
