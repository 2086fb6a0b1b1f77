/*
 * queue.h - a bounded single-producer single-consumer queue of samples:
 * one per driver thread, drained by the estimator.  The base ring (ring.h)
 * typed for samples; fixed size at creation, a full queue drops the new
 * sample and counts it in `dropped`.
 */
#ifndef FKFD_QUEUE_H
#define FKFD_QUEUE_H

#include "ring.h"
#include "sample.h"

#include <stddef.h>
#include <stdint.h>

typedef spsc_ring sample_queue;

/* capacity is rounded up to a power of two. */
int sq_init(sample_queue *q, uint32_t capacity);
void sq_free(sample_queue *q);
size_t sq_memory(uint32_t capacity);
/* Producer: 0, or -1 if full (counted in dropped). */
int sq_push(sample_queue *q, const fkfd_sample *s);
/* Consumer: 1 and *out, or 0 if empty. */
int sq_pop(sample_queue *q, fkfd_sample *out);
/* An fkfd_sink that pushes into q. */
fkfd_sink sq_sink(sample_queue *q);

#endif
