/*
 * cfg_schema.h - what the configuration engine is told by the layers
 * above it: which buses there are (their link types, link and sensor
 * keys and the checks a table cannot express) and which top-level groups
 * the outputs own.  The engine knows no bus and no output by name: the
 * app hands it a cfg_schema made of drivers/bus.h's table and the
 * outputs' sections (src/app/schema.c).
 *
 * Hooks get the parse context (opaque) and report with cfg_fail and
 * cfg_warn: "FILE:LINE: KEY: reason", the first error stops the parse.
 */
#ifndef FKFD_CFG_SCHEMA_H
#define FKFD_CFG_SCHEMA_H

#include "cfg_keys.h"
#include "config.h"
#include "quote.h" /* quote_text: input made safe for a message */

#include <libconfig.h>
#include <stddef.h>
#include <stdint.h>

typedef struct cfg_ctx cfg_ctx;

/* Where a group's keys were found (filled by the parser): NULL, absent. */
#define CK_MAX_KEYS 64
typedef struct cfg_seen {
    const config_setting_t *s[CK_MAX_KEYS];
    /* the keys s[] is indexed by: a plain table, or merged keys */
    const cfg_table *table;
    const cfg_key *const *keys;
    size_t n;
} cfg_seen;

/* One value of links[].type. */
typedef struct cfg_link_type {
    const char *name;          /* "tcp" */
    const char *a_name;        /* with its article, for messages: "an rtu" */
    const char *desc;          /* for `fkfd --keys`: "Modbus RTU (serial)" */
} cfg_link_type;

/* What a bus tells the configuration engine (drivers/bus.h embeds it). */
typedef struct cfg_bus {
    const cfg_link_type *types;
    size_t n_types;
    const char *links_desc;    /* "the CAN interfaces listened to" */
    /* its keys in links[] and sensors[], stored into cfg_link.bus_data and
     * cfg_sensor.bus_data (of at most link_size / sensor_size bytes) */
    cfg_table link_keys, sensor_keys;
    size_t link_size, sensor_size;
    /* appended to the sensors' stale_after description, NULL: nothing */
    const char *stale_note;
    /* After the table check of a link (l->bus, l->bus_type set): derived
     * defaults, files the link names.  0 or cfg_fail's -1. */
    int (*parse_link)(cfg_ctx *ctx, cfg_link *l, const cfg_seen *seen, const char *path);
    /* After the table check of a sensor on one of its links (e: the
     * sensor's group): derived defaults, checks across keys; it must set
     * s->sample_period. */
    int (*parse_sensor)(cfg_ctx *ctx, cfg_sensor *s, const config_setting_t *e,
                        const cfg_seen *seen, const char *path);
    /* After every sensor: checks across sensors (NULL: none). */
    int (*check)(cfg_ctx *ctx);
    /* At the end of every load, also a failed one: free what parse_link
     * kept with cfg_link_scratch (NULL: nothing kept). */
    void (*load_end)(cfg_ctx *ctx);
} cfg_bus;

/* A top-level group owned by an output: "lcm = { ... };". */
typedef struct cfg_section {
    const char *name;
    const char *desc;
    cfg_table keys;
    size_t size;               /* of its struct, at most CFG_SECTION_MAX */
    /* after the table check (NULL: none) */
    int (*check)(cfg_ctx *ctx, void *data, const cfg_seen *seen);
} cfg_section;

typedef struct cfg_schema {
    const cfg_bus *const *buses;
    size_t n_buses;
    const cfg_section *const *sections;
    size_t n_sections;
} cfg_schema;

/* ---- for hooks ---------------------------------------------------------- */

fkfd_config *cfg_config(cfg_ctx *ctx);
/* The configuration file's folder, NULL for a string (paths in the file
 * are relative to it). */
const char *cfg_dir(const cfg_ctx *ctx);
/* A pointer a bus may keep per link during one load (freed by its
 * load_end). */
void **cfg_link_scratch(cfg_ctx *ctx, uint32_t link);
/* The group of sensor i in the file. */
const config_setting_t *cfg_sensor_setting(const cfg_ctx *ctx, uint32_t i);

/* Writes "FILE:LINE: KEY: reason" (s gives file and line; NULL: line 1
 * of the main file) and returns -1. */
int cfg_fail(cfg_ctx *ctx, const config_setting_t *s, const char *key, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));
/* The whole message is already made (a DBC file's own FILE:LINE). */
int cfg_fail_text(cfg_ctx *ctx, const char *text);
/* Where the error buffer is, for a loader that writes its own message
 * (then return cfg_fail_text's -1 or -1). */
char *cfg_err_buf(cfg_ctx *ctx, size_t *size);
/* Appends a warning "FILE:LINE: KEY: text" (line <= 0: "FILE: KEY: text"). */
void cfg_warn(cfg_ctx *ctx, const char *file, int line, const char *key, const char *fmt, ...)
    __attribute__((format(printf, 5, 6)));
int cfg_line(const config_setting_t *s);
const char *cfg_file_of(const cfg_ctx *ctx, const config_setting_t *s);

/* "a float", "a string", ... for a libconfig setting type. */
const char *cfg_type_name(int type);
/* A number as the messages show it (%.15g). */
const char *cfg_num(double v, char *buf, size_t size);
int cfg_is_ident(const char *s);

/* A numeric setting as a double (int, int64 or float); 0 if not a number. */
int cfg_get_number(const config_setting_t *s, double *v);

/* Parse one plain group (no bus keys) against t into base: unknown keys,
 * types, ranges, required keys, defaults.  group NULL: defaults only. */
int cfg_parse_group(cfg_ctx *ctx, const config_setting_t *group, const char *path,
                    const cfg_table *t, void *base, cfg_seen *seen);
/* The setting a key was found in, NULL if absent (or not a key of seen's). */
const config_setting_t *cfg_seen_key(const cfg_seen *seen, const char *name);

#endif
