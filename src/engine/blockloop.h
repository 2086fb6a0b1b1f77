/*
 * blockloop.h - samples in, one estimated snapshot per closed block out.
 * The one path that live running and replay share: the assembler, the
 * estimator, and the optional sample record (written per closed block,
 * sorted, exactly the samples that were estimated, so that replaying the
 * record gives the live estimates again).
 */
#ifndef FKFD_BLOCKLOOP_H
#define FKFD_BLOCKLOOP_H

#include "assembler.h"
#include "config.h"
#include "estimator.h"
#include "snapshot.h"

#include <stdio.h>

typedef struct block_loop block_loop;

/* Where a block's snapshot goes: get a buffer to fill, then hand it on,
 * with the block whose samples were estimated (what --record writes and
 * LCM's samples_t carries; valid during the call only). */
typedef struct bl_output {
    fkfd_snapshot *(*begin)(void *ctx);
    void (*publish)(void *ctx, fkfd_snapshot *snap, const asm_block *block);
    void *ctx;
} bl_output;

typedef struct bl_counters {
    uint64_t blocks, block_errors, late, overflow;
} bl_counters;

block_loop *bl_create(const fkfd_config *cfg, bl_output out, FILE *record, char *err,
                      size_t err_size);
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
void bl_counters_get(const block_loop *bl, bl_counters *out);

#endif
