/*
 * blockloop.h - samples in, one estimated snapshot per closed block out.
 * The one path that live running and replay share: the assembler and the
 * estimator.  What becomes of a block is its outputs' business (bl_output):
 * the loop writes no file and knows no output.
 */
#ifndef FKFD_BLOCKLOOP_H
#define FKFD_BLOCKLOOP_H

#include "assembler.h"
#include "config.h"
#include "estimator.h"
#include "snapshot.h"

#include <stddef.h>

typedef struct block_loop block_loop;

/* Where a block goes.  closed (may be NULL) gets every closed block
 * before it is estimated: its samples sorted, exactly those the estimator
 * is given, so that a record of them (--record) gives the live estimates
 * again when replayed.  Then begin gives a buffer to fill, publish hands
 * it on with the block (what LCM's samples_t carries): every block, one
 * the core refused too (its snapshot says so: SNAP_STATUS_FAILED).  The
 * block is valid during the call only. */
typedef struct bl_output {
    fkfd_snapshot *(*begin)(void *ctx);
    void (*publish)(void *ctx, fkfd_snapshot *snap, const asm_block *block);
    void (*closed)(void *ctx, const asm_block *block);
    void *ctx;
} bl_output;

/* samples: those in closed blocks; late and overflow: those refused
 * (their block had closed, or was full), so that every sample added is
 * in one of samples, late, overflow or bl_open_samples. */
typedef struct bl_counters {
    uint64_t blocks, block_errors, late, overflow, samples;
} bl_counters;

/* start: where the estimator continues from (estimator.h), NULL: the
 * configured priors. */
block_loop *bl_create(const fkfd_config *cfg, const est_start *start, bl_output out, char *err,
                      size_t err_size);
/* The estimator, for saving its state (on the thread that runs the loop). */
const estimator *bl_estimator(const block_loop *bl);
void bl_destroy(block_loop *bl);
/* A sample (time relative to t0).  Blocks more than ASM_RING ahead close
 * the blocks before them first. */
void bl_add(block_loop *bl, const fkfd_sample *s, double wall_time);
/* Close every block whose close time is <= now (relative to t0). */
void bl_advance(block_loop *bl, int64_t now_ns, double wall_time);
/* When the current block closes. */
int64_t bl_next_close(const block_loop *bl);
/* Replay: close the blocks up to the last sample's. */
void bl_finish(block_loop *bl);
/* Replay, over a gap in the samples: bl_finish, then the blocks before
 * t_ns's are skipped (neither closed nor estimated; the states are
 * forecast over them, as over a restart's downtime) and t_ns's block is
 * the current one.  *skipped: how many.  0, or a core error code (the
 * forecast failed: nothing skipped). */
int bl_skip_to(block_loop *bl, int64_t t_ns, uint64_t *skipped);
void bl_counters_get(const block_loop *bl, bl_counters *out);
/* Samples in the blocks not closed yet (a stop does not wait for them),
 * and the first of those blocks. */
uint64_t bl_open_samples(const block_loop *bl, int64_t *first_open);

#endif
