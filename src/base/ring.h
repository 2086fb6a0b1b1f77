/*
 * ring.h - the one single-producer single-consumer ring: fixed-size slots,
 * a fixed capacity, and a full ring refuses (and counts) what does not
 * fit rather than wait, so the producer never blocks.  Used by the
 * driver threads' sample queues and the LCM publisher's block queue.
 *
 * Items are copied in and out (push, pop), or filled and read in place
 * (write_slot + commit, read_slot + release) when an item is too large to
 * copy twice.  The producer owns slot head % capacity until it commits,
 * the consumer slot tail % capacity until it releases, so no slot is
 * touched by both; release stores and acquire loads of head and tail
 * order a slot's contents before the index that hands it over.
 *
 * The capacity is exact: the LCM queue holds lcm.queue_blocks blocks, a
 * number the user chose and --check counts; callers that want a power of
 * two round it themselves.
 */
#ifndef FKFD_RING_H
#define FKFD_RING_H

#include "arena.h"

#include <stdatomic.h>
#include <stddef.h>
#include <stdint.h>

typedef struct spsc_ring {
    unsigned char *slots;
    size_t slot_size;
    uint32_t capacity;
    _Atomic uint64_t head;    /* items committed (producer) */
    _Atomic uint64_t tail;    /* items released (consumer) */
    _Atomic uint64_t dropped; /* refused: the ring was full */
} spsc_ring;

/* capacity slots of slot_size bytes from a (counted while measuring); r is
 * empty and ready once a places.  A capacity of 0 is taken as 1. */
void ring_layout(spsc_ring *r, arena *a, size_t slot_size, uint32_t capacity);
/* The same in an allocation of its own: 0, or -1 out of memory. */
int ring_init(spsc_ring *r, size_t slot_size, uint32_t capacity);
/* Only for a ring_init ring (a laid-out ring goes with its arena). */
void ring_free(spsc_ring *r);
/* Bytes ring_init allocates. */
size_t ring_memory(size_t slot_size, uint32_t capacity);
/* Slot i, to fill the slots before the ring is used (NULL while the ring
 * is only measured). */
void *ring_slot(spsc_ring *r, uint32_t i);

/* Producer.  Copy one item in: 0, or -1 when full (counted). */
int ring_push(spsc_ring *r, const void *item);
/* The next slot to fill, or NULL when full (counted: the caller drops its
 * item).  Nothing is handed over until ring_commit. */
void *ring_write_slot(spsc_ring *r);
void ring_commit(spsc_ring *r);

/* Consumer.  Copy the oldest item out: 1, or 0 when empty. */
int ring_pop(spsc_ring *r, void *out);
/* The oldest item in place, or NULL when empty; it stays the consumer's
 * (and the slot taken) until ring_release. */
void *ring_read_slot(spsc_ring *r);
void ring_release(spsc_ring *r);

#endif
