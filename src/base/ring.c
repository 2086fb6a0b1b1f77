/* ring.c - see ring.h.  head and tail count items since creation; 64 bits
 * do not wrap in the daemon's lifetime, so head - tail is the fill. */
#include "ring.h"

#include <stdlib.h>
#include <string.h>

/* A type's size is a multiple of its alignment, so the largest power of
 * two dividing the slot size (up to max_align_t's) aligns whatever item
 * the slot holds. */
static size_t slot_align(size_t slot_size)
{
    size_t al = slot_size & -slot_size;
    return al && al < _Alignof(max_align_t) ? al : _Alignof(max_align_t);
}

void ring_layout(spsc_ring *r, arena *a, size_t slot_size, uint32_t capacity)
{
    r->capacity = capacity ? capacity : 1;
    r->slots = arena_take(a, r->capacity, slot_size, slot_align(slot_size));
    r->slot_size = slot_size;
    atomic_init(&r->head, 0);
    atomic_init(&r->tail, 0);
    atomic_init(&r->dropped, 0);
}

typedef struct ring_shape {
    spsc_ring *r;
    size_t slot_size;
    uint32_t capacity;
} ring_shape;

static void layout_own(arena *a, void *ctx)
{
    ring_shape *sh = ctx;
    ring_layout(sh->r, a, sh->slot_size, sh->capacity);
}

int ring_init(spsc_ring *r, size_t slot_size, uint32_t capacity)
{
    ring_shape sh = {r, slot_size, capacity};
    /* the slots are the allocation's only piece */
    return arena_alloc(layout_own, &sh, NULL) ? 0 : -1;
}

void ring_free(spsc_ring *r)
{
    free(r->slots);
    r->slots = NULL;
}

size_t ring_memory(size_t slot_size, uint32_t capacity)
{
    spsc_ring r;
    ring_shape sh = {&r, slot_size, capacity};
    return arena_size_of(layout_own, &sh);
}

void *ring_slot(spsc_ring *r, uint32_t i)
{
    return r->slots ? r->slots + (size_t)(i % r->capacity) * r->slot_size : NULL;
}

void *ring_write_slot(spsc_ring *r)
{
    uint64_t head = atomic_load_explicit(&r->head, memory_order_relaxed);
    /* acquire: the consumer is done with a slot before it releases it */
    uint64_t tail = atomic_load_explicit(&r->tail, memory_order_acquire);
    if (head - tail >= r->capacity) {
        atomic_fetch_add_explicit(&r->dropped, 1, memory_order_relaxed);
        return NULL;
    }
    return r->slots + (size_t)(head % r->capacity) * r->slot_size;
}

void ring_commit(spsc_ring *r)
{
    uint64_t head = atomic_load_explicit(&r->head, memory_order_relaxed);
    /* release: the slot's contents before the index that hands it over */
    atomic_store_explicit(&r->head, head + 1, memory_order_release);
}

int ring_push(spsc_ring *r, const void *item)
{
    void *slot = ring_write_slot(r);
    if (!slot)
        return -1;
    memcpy(slot, item, r->slot_size);
    ring_commit(r);
    return 0;
}

void *ring_read_slot(spsc_ring *r)
{
    uint64_t tail = atomic_load_explicit(&r->tail, memory_order_relaxed);
    /* acquire: pairs with ring_commit's release */
    uint64_t head = atomic_load_explicit(&r->head, memory_order_acquire);
    if (tail == head)
        return NULL;
    return r->slots + (size_t)(tail % r->capacity) * r->slot_size;
}

void ring_release(spsc_ring *r)
{
    uint64_t tail = atomic_load_explicit(&r->tail, memory_order_relaxed);
    atomic_store_explicit(&r->tail, tail + 1, memory_order_release);
}

int ring_pop(spsc_ring *r, void *out)
{
    const void *slot = ring_read_slot(r);
    if (!slot)
        return 0;
    memcpy(out, slot, r->slot_size);
    ring_release(r);
    return 1;
}
