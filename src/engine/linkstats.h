/*
 * linkstats.h - a link's counters as its driver keeps them: atomics that
 * the driver thread bumps and any other thread (the status line, LCM
 * health) copies out as a neutral link_stats.  One home for the bump and
 * the copy, so that every bus counts the same way.
 */
#ifndef FKFD_LINKSTATS_H
#define FKFD_LINKSTATS_H

#include "stats.h"

#include <stdatomic.h>
#include <stdint.h>

/* The fields of link_stats (stats.h says what each counts); a bus leaves
 * at zero what it has no events for. */
typedef struct link_counters {
    _Atomic uint64_t requests, responses, timeouts, exceptions, bad_data, reconnects, samples,
        dropped, skipped, exchanges, exchange_sum_ns, exchange_max_ns;
    _Atomic uint32_t connected;
} link_counters;

/* Driver thread.  Relaxed: each counter is a total on its own, nothing is
 * published through it. */
static inline void link_count(_Atomic uint64_t *c, uint64_t n)
{
    atomic_fetch_add_explicit(c, n, memory_order_relaxed);
}

/* Driver thread: one exchange of ns nanoseconds (exchanges, its sum and
 * its largest).  The maximum only its own thread raises: a plain store. */
static inline void link_count_exchange(link_counters *c, int64_t ns)
{
    uint64_t d = ns > 0 ? (uint64_t)ns : 0;
    link_count(&c->exchanges, 1);
    link_count(&c->exchange_sum_ns, d);
    if (d > atomic_load_explicit(&c->exchange_max_ns, memory_order_relaxed))
        atomic_store_explicit(&c->exchange_max_ns, d, memory_order_relaxed);
}

/* Any thread: a copy of each counter (not one instant across them). */
void link_counters_get(const link_counters *c, link_stats *out);

#endif
