/*
 * bus.h - the one table a bus fills (chrony's refclock.h driver struct):
 * what the configuration needs of it (its link types, its link and
 * sensor keys and the checks a table cannot express, cfg_schema.h) and
 * what the daemon needs (describe for --check, and init / run / fini /
 * counters around an opaque instance per link).  run() is the body of
 * the link's own thread; it returns when *stop becomes nonzero.  A
 * driver outputs only through its sink.
 *
 * Nothing outside drivers/ names a bus.  A new bus is a folder
 * drivers/<bus>/ whose bus_<bus> fills this struct, plus one line in
 * bus.c's table; drivers/skeleton.c shows every hook.
 */
#ifndef FKFD_BUS_H
#define FKFD_BUS_H

#include "cfg_schema.h"
#include "config.h"
#include "sample.h"
#include "stats.h"

#include <stdatomic.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

typedef struct fkfd_bus {
    const char *name;          /* "modbus": for messages */
    cfg_bus config;            /* link types, keys, parse and check hooks */
    /* --check: what the bus's part of a link says after its name ("tcp
     * 127.0.0.1:502, unit 1, ...") and of a sensor after its link's name */
    void (*describe_link)(FILE *f, const cfg_link *link);
    void (*describe_sensor)(FILE *f, const cfg_sensor *s, const cfg_link *link);
    /* One instance per link: sensors are the link's own (n of them, each
     * with its index in the configuration, the sample's sensor).  The
     * configuration outlives the instance.  NULL and err on error. */
    void *(*init)(const cfg_link *link, const cfg_sensor *const *sensors, uint32_t n,
                  fkfd_sink sink, char *err, size_t err_size);
    void (*run)(void *inst, const atomic_int *stop);
    /* Optional, from the stopping thread once *stop is set: ends a wait
     * of run() on a device now (a hung device must not hold a stop for
     * its response timeout).  May come before run() starts or after it
     * returned. */
    void (*wake)(void *inst);
    void (*fini)(void *inst);
    /* safe to call from another thread while run() is active */
    void (*counters)(void *inst, link_stats *out);
} fkfd_bus;

/* Every bus fkfd has, in the order of links[].type's choices (at most
 * BUS_MAX). */
#define BUS_MAX 16
extern const fkfd_bus *const bus_table[];
extern const size_t bus_count;

/* The bus of a configured link (its cfg_bus is one of bus_table's). */
const fkfd_bus *bus_of(const cfg_link *link);

/* The link's sensors, in configuration order, into out (room for
 * cfg->n_sensors); returns how many. */
uint32_t bus_link_sensors(const fkfd_config *cfg, uint32_t link, const cfg_sensor **out);

#endif
