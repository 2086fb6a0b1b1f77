/*
 * assembler.h - samples into fixed time blocks.  Block k holds the samples
 * with floor(t / T) == k (t relative to t0) and closes at (k + 1) T +
 * grace.  A few blocks are open at once (a sample may arrive for the next
 * block before the current one closes); a sample for a block already
 * closed is late and counted.  Sizes are fixed at creation.
 *
 * Live and replay use this same code: live on CLOCK_MONOTONIC, replay on
 * the recorded times.
 */
#ifndef FKFD_ASSEMBLER_H
#define FKFD_ASSEMBLER_H

#include "sample.h"

#include <stddef.h>
#include <stdint.h>

#define ASM_RING 4

enum { ASM_OK = 0, ASM_LATE = 1, ASM_AHEAD = 2, ASM_FULL = 3 };

typedef struct asm_block {
    int64_t index;
    uint32_t n;
    fkfd_sample *samples;
} asm_block;

typedef struct assembler {
    int64_t period_ns, grace_ns;
    int64_t current;             /* oldest open block */
    uint32_t cap;                /* samples per block */
    asm_block blocks[ASM_RING];  /* block k in blocks[k % ASM_RING] */
    uint64_t late, overflow;
} assembler;

int asm_init(assembler *a, int64_t period_ns, int64_t grace_ns, uint32_t cap);
void asm_free(assembler *a);
size_t asm_memory(uint32_t cap);

int64_t asm_index(const assembler *a, int64_t t_ns);
/* When the current block closes (relative time). */
int64_t asm_close_time(const assembler *a);
/* ASM_OK, or ASM_LATE / ASM_FULL (counted, dropped), or ASM_AHEAD: the
 * sample is more than ASM_RING blocks ahead; close blocks, then retry. */
int asm_add(assembler *a, const fkfd_sample *s);
/* The current block, its samples sorted by (time, sensor). */
const asm_block *asm_take(assembler *a);
/* Done with the current block: the next one becomes current. */
void asm_next(assembler *a);
/* Replay: block k (> current) becomes the current one; the open blocks
 * must be empty (their samples would be lost). */
void asm_skip(assembler *a, int64_t k);

#endif
