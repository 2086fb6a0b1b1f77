/* queue.c - see queue.h: the ring's calls with the sample type, and the
 * sink a driver is given. */
#include "queue.h"

/* A queue holds a power of two samples (at least 2, at most 2^30):
 * queue_size has always been rounded up so, and --check counts what is
 * held. */
static uint32_t round_pow2(uint32_t n)
{
    uint32_t p = 1;
    while (p < n && p < (1u << 30))
        p <<= 1;
    return p;
}

size_t sq_memory(uint32_t capacity)
{
    return ring_memory(sizeof(fkfd_sample), round_pow2(capacity));
}

int sq_init(sample_queue *q, uint32_t capacity)
{
    return ring_init(q, sizeof(fkfd_sample), round_pow2(capacity < 2 ? 2 : capacity));
}

void sq_free(sample_queue *q)
{
    ring_free(q);
}

int sq_push(sample_queue *q, const fkfd_sample *s)
{
    return ring_push(q, s);
}

int sq_pop(sample_queue *q, fkfd_sample *out)
{
    return ring_pop(q, out);
}

static int sink_push(void *ctx, const fkfd_sample *s)
{
    return ring_push(ctx, s);
}

fkfd_sink sq_sink(sample_queue *q)
{
    fkfd_sink sink = {sink_push, q};
    return sink;
}
