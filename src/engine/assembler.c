/* assembler.c - see assembler.h */
#include "assembler.h"

#include "arena.h"

#include <stdlib.h>
#include <string.h>

typedef struct asm_shape {
    uint32_t cap;
    fkfd_sample *samples[ASM_RING];
} asm_shape;

/* every open block's samples, in one allocation (block 0's first) */
static void asm_layout(arena *ar, void *ctx)
{
    asm_shape *sh = ctx;
    for (int i = 0; i < ASM_RING; i++)
        sh->samples[i] = arena_array(ar, fkfd_sample, sh->cap);
}

size_t asm_memory(uint32_t cap)
{
    asm_shape sh = {.cap = cap};
    return arena_size_of(asm_layout, &sh);
}

int asm_init(assembler *a, int64_t period_ns, int64_t grace_ns, uint32_t cap)
{
    a->period_ns = period_ns;
    a->grace_ns = grace_ns;
    a->current = 0;
    a->cap = cap;
    a->late = a->overflow = 0;
    asm_shape sh = {.cap = cap};
    void *mem = arena_alloc(asm_layout, &sh, NULL);
    for (int i = 0; i < ASM_RING; i++) {
        a->blocks[i].index = i;
        a->blocks[i].n = 0;
        a->blocks[i].samples = mem ? sh.samples[i] : NULL;
    }
    return mem ? 0 : -1;
}

void asm_free(assembler *a)
{
    /* block 0's samples start the one allocation */
    free(a->blocks[0].samples);
    for (int i = 0; i < ASM_RING; i++)
        a->blocks[i].samples = NULL;
}

int64_t asm_index(const assembler *a, int64_t t_ns)
{
    int64_t k = t_ns / a->period_ns;
    if (t_ns % a->period_ns < 0)
        k--; /* floor, also before t0 */
    return k;
}

int64_t asm_close_time(const assembler *a)
{
    return (a->current + 1) * a->period_ns + a->grace_ns;
}

int asm_add(assembler *a, const fkfd_sample *s)
{
    int64_t k = asm_index(a, s->t_ns);
    if (k < a->current) {
        a->late++;
        return ASM_LATE;
    }
    if (k >= a->current + ASM_RING)
        return ASM_AHEAD;
    asm_block *b = &a->blocks[k % ASM_RING];
    if (b->n >= a->cap) {
        a->overflow++;
        return ASM_FULL;
    }
    b->samples[b->n++] = *s;
    return ASM_OK;
}

static int by_time_sensor(const void *pa, const void *pb)
{
    const fkfd_sample *x = pa, *y = pb;
    if (x->t_ns != y->t_ns)
        return x->t_ns < y->t_ns ? -1 : 1;
    if (x->sensor != y->sensor)
        return x->sensor < y->sensor ? -1 : 1;
    /* same sensor, same nanosecond: order by the value's bits so that
     * live and replay agree whatever order the queue delivered */
    return memcmp(&x->value, &y->value, sizeof x->value);
}

/* Heapsort: in place, O(n log n), and no allocation (glibc's qsort takes
 * a malloc'd merge buffer above 1 KiB: one allocation a block, found by
 * tools/soak.py).  Not stable, but by_time_sensor orders every field that
 * matters, so the result is the one order whatever the arrival. */
static void sift_down(fkfd_sample *v, size_t root, size_t n)
{
    for (size_t child; (child = 2 * root + 1) < n; root = child) {
        if (child + 1 < n && by_time_sensor(&v[child], &v[child + 1]) < 0)
            child++;
        if (by_time_sensor(&v[root], &v[child]) >= 0)
            return;
        fkfd_sample t = v[root];
        v[root] = v[child];
        v[child] = t;
    }
}

static void sort_samples(fkfd_sample *v, size_t n)
{
    for (size_t i = n / 2; i-- > 0;)
        sift_down(v, i, n);
    for (size_t end = n; end > 1; end--) {
        fkfd_sample t = v[0];
        v[0] = v[end - 1];
        v[end - 1] = t;
        sift_down(v, 0, end - 1);
    }
}

const asm_block *asm_take(assembler *a)
{
    asm_block *b = &a->blocks[a->current % ASM_RING];
    sort_samples(b->samples, b->n);
    return b;
}

void asm_skip(assembler *a, int64_t k)
{
    for (int64_t j = k; j < k + ASM_RING; j++) {
        a->blocks[j % ASM_RING].index = j;
        a->blocks[j % ASM_RING].n = 0;
    }
    a->current = k;
}

void asm_next(assembler *a)
{
    asm_block *b = &a->blocks[a->current % ASM_RING];
    b->n = 0;
    b->index = a->current + ASM_RING;
    a->current++;
}
