/*
 * driver.h - what every bus driver offers: init, run, fini and counters
 * around an opaque instance.  run() is the body of the driver's own
 * thread; it returns when *stop becomes nonzero.  A driver outputs only
 * through its sink.
 */
#ifndef FKFD_DRIVER_H
#define FKFD_DRIVER_H

#include "config.h"
#include "sample.h"

#include <stdatomic.h>
#include <stdint.h>

typedef struct drv_counters {
    uint64_t requests;      /* reads sent (Modbus) / frames received (CAN) */
    uint64_t responses;     /* good replies */
    uint64_t timeouts;
    uint64_t exceptions;    /* Modbus exception replies / CAN error frames */
    uint64_t bad_data;      /* malformed replies or frames */
    uint64_t reconnects;    /* successful reconnections after the link was up */
    uint64_t samples;       /* delivered to the sink */
    uint64_t dropped;       /* refused by the sink */
    uint64_t skipped;       /* poll cycles skipped: an earlier one overran */
    uint32_t connected;     /* 1 while the link is up */
    uint32_t pad;
} drv_counters;

typedef struct drv_ops {
    const char *name;
    /* link: index into cfg->links.  Returns NULL and fills err on error. */
    void *(*init)(const fkfd_config *cfg, uint32_t link, fkfd_sink sink, char *err,
                  size_t err_size);
    void (*run)(void *inst, const atomic_int *stop);
    void (*fini)(void *inst);
    /* safe to call from another thread while run() is active */
    void (*counters)(void *inst, drv_counters *out);
} drv_ops;

extern const drv_ops drv_modbus;
extern const drv_ops drv_can;   /* can.h */

#endif
