/*
 * stats.h - what the layers above the engine learn of the buses and of
 * each other: neutral counters.  A bus driver fills a link_stats for each
 * link, the Modbus server a server_stats; the outputs (LCM health, the
 * status line) read them without knowing which bus or server they came
 * from.
 */
#ifndef FKFD_STATS_H
#define FKFD_STATS_H

#include <stdint.h>

/* One link's counters, as every bus reads them (each driver's header says
 * what its events are). */
typedef struct link_stats {
    uint64_t requests;      /* requests sent, or messages received */
    uint64_t responses;     /* good replies or messages */
    uint64_t timeouts;
    uint64_t exceptions;    /* error replies, or error messages from the bus */
    uint64_t bad_data;      /* malformed replies or messages */
    uint64_t reconnects;    /* successful reconnections after the link was up */
    uint64_t samples;       /* delivered to the sink */
    uint64_t dropped;       /* refused by the sink */
    uint64_t skipped;       /* poll cycles skipped: an earlier one overran */
    /* request-reply exchanges that brought values (polled buses only):
     * how many, and the sum and the largest of their times, request sent
     * to reply read (a sample's stamp is the middle of its exchange) */
    uint64_t exchanges;
    uint64_t exchange_sum_ns, exchange_max_ns;
    uint32_t connected;     /* 1 while the link is up */
    uint32_t pad;
} link_stats;

/* A server's counters as fkf.health_t reports them (the server's header
 * says what its events are). */
typedef struct server_stats {
    uint64_t requests;      /* complete requests */
    uint64_t exceptions;    /* answered with an error (exception) reply */
    uint64_t accepted;      /* clients accepted */
    uint64_t refused;       /* clients refused: no slot at all, or out of descriptors */
    uint64_t timed_out;     /* closed after the idle timeout without a request */
    uint64_t evicted;       /* the longest idle, closed to make room for a new one */
    uint64_t bad_frames;    /* requests not well framed (the client is closed) */
    uint64_t wrong_unit;    /* requests for another unit id (not answered) */
    uint32_t clients;       /* connected now */
    uint32_t pad;
} server_stats;

#endif
