/*
 * steptime.h - how long one block's estimation takes for a configuration:
 * the real estimator (est_block: rows, fkf_step, the snapshot) of the
 * configured size, on synthetic blocks in which every sensor delivers its
 * samples.  --check refuses a step beyond STEP_MAX_FRACTION of the block
 * period: the estimator thread also drains the queues, publishes and
 * captures checkpoints within the period, and a step that does not fit
 * makes every block late, for good.
 */
#ifndef FKFD_STEPTIME_H
#define FKFD_STEPTIME_H

#include "config.h"

#include <stddef.h>

#define STEP_MAX_FRACTION 0.5
/* most synthetic blocks timed, and the time spent on them after the
 * first (which also touches the estimator's memory for the first time) */
#define STEP_TIMES 5
#define STEP_TIMING_NS 2000000000LL

typedef struct step_time {
    double seconds;        /* the median of the blocks after the first (the first if alone) */
    double limit;          /* STEP_MAX_FRACTION x block_period */
    unsigned blocks;       /* timed */
    unsigned rows;         /* per block */
    int failed;            /* a synthetic block was not estimated: its core error code */
} step_time;

/* 0 with st filled, -1 with err (the estimator cannot be made).  Stops
 * when two blocks after the first take longer than the limit, or the
 * first takes 4 times as long. */
int steptime_measure(const fkfd_config *cfg, step_time *st, char *err, size_t err_size);

#endif
