/* blockloop.c - see blockloop.h */
#include "blockloop.h"

#include "log.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>

struct block_loop {
    assembler as;
    estimator *est;
    bl_output out;
    int64_t last_sample_index;   /* replay: the last block with a sample */
    uint64_t blocks, block_errors;
    uint64_t samples;            /* in closed blocks, estimated or not */
    log_limit err_limit;
};

block_loop *bl_create(const fkfd_config *cfg, const est_start *start, bl_output out, char *err,
                      size_t err_size)
{
    block_loop *bl = calloc(1, sizeof *bl);
    if (!bl) {
        snprintf(err, err_size, "out of memory");
        return NULL;
    }
    bl->out = out;
    bl->last_sample_index = -1;
    const int64_t T = llround(cfg->block_period * 1e9), grace = llround(cfg->grace * 1e9);
    if (asm_init(&bl->as, T, grace, est_block_capacity(cfg)) != 0) {
        snprintf(err, err_size, "out of memory");
        free(bl);
        return NULL;
    }
    bl->est = est_create(cfg, start, err, err_size);
    if (!bl->est) {
        asm_free(&bl->as);
        free(bl);
        return NULL;
    }
    return bl;
}

void bl_destroy(block_loop *bl)
{
    if (!bl)
        return;
    est_destroy(bl->est);
    asm_free(&bl->as);
    free(bl);
}

static void close_block(block_loop *bl, double wall_time)
{
    const asm_block *b = asm_take(&bl->as);
    bl->samples += b->n;
    if (bl->out.closed)
        bl->out.closed(bl->out.ctx, b);
    fkfd_snapshot *snap = bl->out.begin(bl->out.ctx);
    int rc = est_block(bl->est, b, wall_time, snap);
    snap->late_samples = bl->as.late;
    snap->overflow_samples = bl->as.overflow;
    if (rc == 0) {
        bl->blocks++;
    } else {
        bl->block_errors++;
        pr_limited(&bl->err_limit, LOG_LVL_ERR,
                   "block %lld not estimated: the core refused it: %s (%llu so far)",
                   (long long)b->index, fkf_strerror(rc), (unsigned long long)bl->block_errors);
    }
    /* a refused block too (snap says so): the outputs show the failure
     * rather than the last block, or "busy", forever */
    bl->out.publish(bl->out.ctx, snap, b);
    asm_next(&bl->as);
}

void bl_add(block_loop *bl, const fkfd_sample *s, double wall_time)
{
    int rc;
    while ((rc = asm_add(&bl->as, s)) == ASM_AHEAD)
        close_block(bl, wall_time);
    if (rc == ASM_OK) {
        int64_t k = asm_index(&bl->as, s->t_ns);
        if (k > bl->last_sample_index)
            bl->last_sample_index = k;
    }
}

void bl_advance(block_loop *bl, int64_t now_ns, double wall_time)
{
    while (asm_close_time(&bl->as) <= now_ns)
        close_block(bl, wall_time);
}

int64_t bl_next_close(const block_loop *bl)
{
    return asm_close_time(&bl->as);
}

void bl_finish(block_loop *bl)
{
    while (bl->as.current <= bl->last_sample_index)
        close_block(bl, 0);
}

int bl_skip_to(block_loop *bl, int64_t t_ns, uint64_t *skipped)
{
    bl_finish(bl);
    const int64_t k = asm_index(&bl->as, t_ns);
    *skipped = 0;
    if (k <= bl->as.current)
        return 0;
    const uint64_t n = (uint64_t)(k - bl->as.current);
    int rc = est_forecast(bl->est, n);
    if (rc != 0)
        return rc;
    asm_skip(&bl->as, k);
    *skipped = n;
    return 0;
}

void bl_counters_get(const block_loop *bl, bl_counters *out)
{
    out->blocks = bl->blocks;
    out->block_errors = bl->block_errors;
    out->samples = bl->samples;
    out->late = bl->as.late;
    out->overflow = bl->as.overflow;
}

uint64_t bl_open_samples(const block_loop *bl, int64_t *first_open)
{
    uint64_t n = 0;
    for (int i = 0; i < ASM_RING; i++)
        n += bl->as.blocks[i].n;
    *first_open = bl->as.current;
    return n;
}

const estimator *bl_estimator(const block_loop *bl)
{
    return bl->est;
}
