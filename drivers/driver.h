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
#include "stats.h"

#include <stdatomic.h>
#include <stdint.h>


typedef struct drv_ops {
    const char *name;
    /* link: index into cfg->links.  Returns NULL and fills err on error. */
    void *(*init)(const fkfd_config *cfg, uint32_t link, fkfd_sink sink, char *err,
                  size_t err_size);
    void (*run)(void *inst, const atomic_int *stop);
    void (*fini)(void *inst);
    /* safe to call from another thread while run() is active */
    void (*counters)(void *inst, link_stats *out);
} drv_ops;

extern const drv_ops drv_modbus;
extern const drv_ops drv_can;   /* can.h */

#endif
