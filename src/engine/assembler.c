/* assembler.c - see assembler.h */
#include "assembler.h"

#include <stdlib.h>
#include <string.h>

size_t asm_memory(uint32_t cap)
{
    return (size_t)ASM_RING * cap * sizeof(fkfd_sample);
}

int asm_init(assembler *a, int64_t period_ns, int64_t grace_ns, uint32_t cap)
{
    a->period_ns = period_ns;
    a->grace_ns = grace_ns;
    a->current = 0;
    a->cap = cap;
    a->late = a->overflow = 0;
    for (int i = 0; i < ASM_RING; i++) {
        a->blocks[i].index = i;
        a->blocks[i].n = 0;
        a->blocks[i].samples = calloc(cap ? cap : 1, sizeof(fkfd_sample));
        if (!a->blocks[i].samples) {
            asm_free(a);
            return -1;
        }
    }
    return 0;
}

void asm_free(assembler *a)
{
    for (int i = 0; i < ASM_RING; i++) {
        free(a->blocks[i].samples);
        a->blocks[i].samples = NULL;
    }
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

const asm_block *asm_take(assembler *a)
{
    asm_block *b = &a->blocks[a->current % ASM_RING];
    qsort(b->samples, b->n, sizeof(fkfd_sample), by_time_sensor);
    return b;
}

void asm_next(assembler *a)
{
    asm_block *b = &a->blocks[a->current % ASM_RING];
    b->n = 0;
    b->index = a->current + ASM_RING;
    a->current++;
}
