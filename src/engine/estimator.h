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

estimator *est_create(const fkfd_config *cfg, char *err, size_t err_size);
void est_destroy(estimator *e);
/* Estimate block b (closed at block end t_end_ns, relative to t0) and
 * fill snap (everything but the register image).  Returns 0 or a core
 * error code (the block is then counted and the snapshot not filled). */
int est_block(estimator *e, const asm_block *b, double wall_time, fkfd_snapshot *snap);

#endif
