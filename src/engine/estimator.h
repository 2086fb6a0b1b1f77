/*
 * estimator.h - one closed block in, one snapshot out: turns the block's
 * samples into the core's rows (range checks, calibration terms), runs
 * fkf_step and fills the snapshot.  No I/O, no threads: the live daemon
 * and replay call it the same way.
 */
#ifndef FKFD_ESTIMATOR_H
#define FKFD_ESTIMATOR_H

#include "assembler.h"
#include "config.h"
#include "fkf.h"
#include "snapshot.h"

#include <stddef.h>
#include <stdint.h>

typedef struct estimator estimator;

/* Samples one block can hold: every sensor's polls in a block, plus two. */
uint32_t est_block_capacity(const fkfd_config *cfg);
/* Bytes the estimator takes for cfg: the core's arena and the row buffers. */
size_t est_memory(const fkfd_config *cfg);

/* Where a new estimator starts when fkfd ran before (carry.h makes it
 * from a state file).  NULL: from the configured priors, at time 0. */
typedef struct est_start {
    /* the core's checkpoint, restored as it is (the model is the same), or NULL */
    const void *checkpoint;
    size_t checkpoint_size;
    /* the priors instead of the configured ones (NULL: configured): c0
     * and c_sigma for every calibration column, x0 and P0 (n x n) */
    const double *c0, *c_sigma, *x0, *P0;
    /* per calibration column: 1 where c0/c_sigma is carried over, 0 where
     * it is the configured prior (NULL: none carried) */
    const unsigned char *carried;
    double time_base;          /* the drift terms' time at this run's t0, s */
    uint64_t blocks;           /* blocks estimated before (without a checkpoint) */
    uint64_t gap_blocks;       /* blocks fkfd was down: forecast (fkf_forecast) */
} est_start;

estimator *est_create(const fkfd_config *cfg, const est_start *start, char *err,
                      size_t err_size);
void est_destroy(estimator *e);
/* Estimate block b (closed at block end t_end_ns, relative to t0) and
 * fill snap (everything but the register image).  Returns 0 or a core
 * error code: the block is then counted and snap says so (status
 * SNAP_STATUS_FAILED, the error, NaN estimates: snapshot.h). */
int est_block(estimator *e, const asm_block *b, double wall_time, fkfd_snapshot *snap);

/* Replay: the states over `blocks` blocks skipped without estimating
 * them, as over the downtime of a restart (fkf_forecast).  0, or a core
 * error code (nothing changed). */
int est_forecast(estimator *e, uint64_t blocks);
/* Calibration columns of the core (at least 1: a plant without terms
 * has one unused column). */
uint32_t est_n_cal(const estimator *e);
/* The covariances after the last block, row-major: Cov(s) n x n,
 * Cov(c) m x m (m = est_n_cal), Cov(s, c) n x m.  0, or a core error
 * code. */
int est_covariances(const estimator *e, double *cov_s, double *cov_c, double *cov_sc);
/* The drift terms' time at this run's t0 (0 on a first start). */
double est_time_base(const estimator *e);
/* Bytes of a state file of e (statefile.h), fixed at creation. */
size_t est_save_size(const estimator *e);
/* The same for cfg, before an estimator is made (0: the model is invalid
 * or too large to count). */
size_t est_save_size_of(const fkfd_config *cfg);
/* Write e's state file image into buf (est_save_size bytes): the core's
 * checkpoint and, by name, every state and sensor, saved at wall_ns when
 * the drift time is drift_now.  0, or a core error code. */
int est_save(const estimator *e, double drift_now, int64_t wall_ns, void *buf, size_t size);

#endif
