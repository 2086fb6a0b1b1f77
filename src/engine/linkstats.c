/* linkstats.c - see linkstats.h */
#include "linkstats.h"

#include <string.h>

void link_counters_get(const link_counters *c, link_stats *out)
{
    memset(out, 0, sizeof *out);
    out->requests = atomic_load_explicit(&c->requests, memory_order_relaxed);
    out->responses = atomic_load_explicit(&c->responses, memory_order_relaxed);
    out->timeouts = atomic_load_explicit(&c->timeouts, memory_order_relaxed);
    out->exceptions = atomic_load_explicit(&c->exceptions, memory_order_relaxed);
    out->bad_data = atomic_load_explicit(&c->bad_data, memory_order_relaxed);
    out->reconnects = atomic_load_explicit(&c->reconnects, memory_order_relaxed);
    out->samples = atomic_load_explicit(&c->samples, memory_order_relaxed);
    out->dropped = atomic_load_explicit(&c->dropped, memory_order_relaxed);
    out->skipped = atomic_load_explicit(&c->skipped, memory_order_relaxed);
    out->exchanges = atomic_load_explicit(&c->exchanges, memory_order_relaxed);
    out->exchange_sum_ns = atomic_load_explicit(&c->exchange_sum_ns, memory_order_relaxed);
    out->exchange_max_ns = atomic_load_explicit(&c->exchange_max_ns, memory_order_relaxed);
    out->connected = atomic_load_explicit(&c->connected, memory_order_relaxed);
}
