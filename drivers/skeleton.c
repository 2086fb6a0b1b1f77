/*
 * skeleton.c - every hook a bus fills, in one short file to copy (gpsd's
 * driver_proto.c).  To add a bus "foo":
 *
 *   1. mkdir drivers/foo; copy this file to drivers/foo/foo_bus.c.
 *   2. foo_conf.h: the bus's part of a link and of a sensor (structs that
 *      fit CFG_BUS_LINK_MAX / CFG_BUS_SENSOR_MAX), read through accessors
 *      on cfg_link.bus_data / cfg_sensor.bus_data.
 *   3. Fill the key tables below (cfg_keys.h: one line a key, the default
 *      written once; .order places a key in links[] / sensors[]), the
 *      hooks, and the driver (init / run / fini / counters).
 *   4. One line in drivers/bus.c's table.  Nothing outside drivers/
 *      changes: the parser, --keys, --check and the daemon take the bus
 *      from the table.  Add its keys to conf/fkfd.conf (a unit test holds
 *      the file and the tables to each other).
 *
 * This skeleton is compiled (so that it cannot rot) and tested as a third
 * bus (tests/unit/drivers/test_bus_skeleton.c), but it is not in the
 * table: fkfd does not offer it.  Its driver delivers one constant sample
 * per sensor and period.
 */
#include "skeleton.h"

#include "clock.h"

#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* The values links[].type takes for this bus. */
static const cfg_link_type link_types[] = {
    {"skeleton", "a skeleton", "a skeleton bus (an example)"},
};

/* Its keys in links[] and in sensors[] (the engine's are name, type,
 * reconnect_max; name, link, scale, offset, unit, sigma, measures, ...). */
static const cfg_key link_keys[] = {
    KEY_FLOAT("period", 1, 0.001, 3600, 0, CK_AT(skel_link_cfg, period),
              "skeleton only: seconds between samples", .order = 1000),
};

static const cfg_key sensor_keys[] = {
    KEY_FLOAT("value", 0, -INF, INF, 0, CK_AT(skel_sensor_cfg, value),
              "skeleton only: the raw value it delivers", .order = 1000),
};

/* After the table check of a link: defaults computed from other keys,
 * files the link names (cfg_link_scratch keeps them for the sensors). */
static int parse_link(cfg_ctx *ctx, cfg_link *l, const cfg_seen *seen, const char *path)
{
    (void)ctx, (void)l, (void)seen, (void)path;
    return 0;
}

/* After the table check of a sensor on one of this bus's links: it must
 * set how often the bus delivers the sensor (stale_after and the block
 * capacity follow from it); errors with cfg_fail (FILE:LINE: KEY). */
static int parse_sensor(cfg_ctx *ctx, cfg_sensor *s, const config_setting_t *e,
                        const cfg_seen *seen, const char *path)
{
    (void)e, (void)seen, (void)path;
    s->sample_period = skel_link_of(&cfg_config(ctx)->links[s->link])->period;
    return 0;
}

/* --check: the bus's part of a link and of a sensor, one line each. */
static void describe_link(FILE *f, const cfg_link *l)
{
    fprintf(f, "skeleton every %g s", skel_link_of(l)->period);
}

static void describe_sensor(FILE *f, const cfg_sensor *s, const cfg_link *l)
{
    (void)l;
    fprintf(f, "value %g", skel_sensor_of(s)->value);
}

/* The driver: one instance per link, run() on the link's own thread. */
typedef struct skel_link {
    int64_t period_ns;
    uint32_t n;
    const cfg_sensor *const *sensors; /* the configuration outlives us */
    fkfd_sink sink;
    _Atomic uint64_t samples, dropped;
} skel_link;

static void *init(const cfg_link *link, const cfg_sensor *const *sensors, uint32_t n,
                  fkfd_sink sink, char *err, size_t err_size)
{
    skel_link *l = calloc(1, sizeof *l);
    const cfg_sensor **copy = calloc(n ? n : 1, sizeof *copy);
    if (!l || !copy) {
        snprintf(err, err_size, "link %s: out of memory", link->name);
        free(l);
        free(copy);
        return NULL;
    }
    memcpy(copy, sensors, n * sizeof *copy);
    l->period_ns = (int64_t)(skel_link_of(link)->period * 1e9);
    l->n = n;
    l->sensors = copy;
    l->sink = sink;
    return l;
}

/* On an absolute schedule of the one clock (clock.h); a sleep cut into
 * slices sees the stop flag promptly. */
static void run(void *inst, const atomic_int *stop)
{
    skel_link *l = inst;
    for (int64_t next = clock_mono_ns(); !clock_sleep_until(next, stop); next += l->period_ns) {
        const int64_t t = clock_mono_ns();
        for (uint32_t i = 0; i < l->n; i++) {
            const cfg_sensor *s = l->sensors[i];
            fkfd_sample smp = {.t_ns = t, .sensor = s->index,
                               .value = skel_sensor_of(s)->value * s->scale + s->offset};
            atomic_fetch_add(l->sink.add_sample(l->sink.ctx, &smp) == 0 ? &l->samples
                                                                        : &l->dropped, 1);
        }
    }
}

static void fini(void *inst)
{
    skel_link *l = inst;
    if (l)
        free((void *)l->sensors);
    free(l);
}

/* From any thread, while run() is active: atomics only. */
static void counters(void *inst, link_stats *out)
{
    skel_link *l = inst;
    memset(out, 0, sizeof *out);
    out->samples = atomic_load(&l->samples);
    out->dropped = atomic_load(&l->dropped);
    out->connected = 1;
}

const fkfd_bus bus_skeleton = {
    .name = "skeleton",
    .config =
        {
            .types = link_types,
            .n_types = sizeof link_types / sizeof link_types[0],
            .links_desc = "the skeleton's links",
            .link_keys = CK_TABLE(link_keys),
            .sensor_keys = CK_TABLE(sensor_keys),
            .link_size = sizeof(skel_link_cfg),
            .sensor_size = sizeof(skel_sensor_cfg),
            .stale_note = NULL,        /* appended to stale_after's description */
            .parse_link = parse_link,
            .parse_sensor = parse_sensor,
            .check = NULL,             /* across sensors, after all are parsed */
            .load_end = NULL,          /* frees what parse_link kept */
        },
    .describe_link = describe_link,
    .describe_sensor = describe_sensor,
    .init = init,
    .run = run,
    .fini = fini,
    .wake = NULL,                  /* ends run()'s wait on a device at a stop */
    .counters = counters,
};
