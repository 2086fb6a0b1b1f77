/* queue.c - see queue.h.  Acquire/release on head and tail is all the
 * synchronisation one producer and one consumer need. */
#include "queue.h"

#include <stdlib.h>

static uint32_t round_pow2(uint32_t n)
{
    uint32_t p = 1;
    while (p < n && p < (1u << 30))
        p <<= 1;
    return p;
}

size_t sq_memory(uint32_t capacity)
{
    return (size_t)round_pow2(capacity) * sizeof(fkfd_sample);
}

int sq_init(sample_queue *q, uint32_t capacity)
{
    uint32_t cap = round_pow2(capacity < 2 ? 2 : capacity);
    q->slots = calloc(cap, sizeof(fkfd_sample));
    if (!q->slots)
        return -1;
    q->mask = cap - 1;
    atomic_init(&q->head, 0);
    atomic_init(&q->tail, 0);
    atomic_init(&q->dropped, 0);
    return 0;
}

void sq_free(sample_queue *q)
{
    free(q->slots);
    q->slots = NULL;
}

int sq_push(sample_queue *q, const fkfd_sample *s)
{
    uint64_t head = atomic_load_explicit(&q->head, memory_order_relaxed);
    uint64_t tail = atomic_load_explicit(&q->tail, memory_order_acquire);
    if (head - tail > q->mask) {
        atomic_fetch_add_explicit(&q->dropped, 1, memory_order_relaxed);
        return -1;
    }
    q->slots[head & q->mask] = *s;
    atomic_store_explicit(&q->head, head + 1, memory_order_release);
    return 0;
}

int sq_pop(sample_queue *q, fkfd_sample *out)
{
    uint64_t tail = atomic_load_explicit(&q->tail, memory_order_relaxed);
    uint64_t head = atomic_load_explicit(&q->head, memory_order_acquire);
    if (tail == head)
        return 0;
    *out = q->slots[tail & q->mask];
    atomic_store_explicit(&q->tail, tail + 1, memory_order_release);
    return 1;
}

static int sink_push(void *ctx, const fkfd_sample *s)
{
    return sq_push(ctx, s);
}

fkfd_sink sq_sink(sample_queue *q)
{
    fkfd_sink sink = {sink_push, q};
    return sink;
}
