/*
 * cfg_ctx.h - the parse context and the merged key lists, shared by the
 * engine's configuration files (config.c, cfg_*.c, plant.c, observe.c)
 * and nothing else: hooks see cfg_ctx through cfg_schema.h's functions.
 */
#ifndef FKFD_CFG_CTX_H
#define FKFD_CFG_CTX_H

#include "cfg_schema.h"

#include <stdarg.h>

/* Every link type of the schema, flattened: links[].type's choices. */
#define CFG_MAX_LINK_TYPES 16

/* links[] and sensors[]: the engine's keys and every bus's, merged in
 * cfg_key.order; owner[i] is the bus of keys[i] (NULL: the engine's). */
typedef struct cfg_list_keys {
    const cfg_key *keys[CK_MAX_KEYS];
    const cfg_bus *owner[CK_MAX_KEYS];
    size_t n;
} cfg_list_keys;

/* What the schema adds to the engine's own tables, made once per load
 * (and for `fkfd --keys`). */
typedef struct cfg_merged {
    const cfg_schema *schema;
    cfg_list_keys links, sensors;
    /* links[].type with its choices "tcp|rtu|..." and description */
    cfg_key type_key;
    char type_choices[256];
    char type_desc[256];
    /* sensors[].stale_after with the buses' notes */
    cfg_key stale_key;
    char stale_desc[256];
    /* the top level: the engine's keys, then one group per section */
    cfg_key top[24];
    size_t n_top;
    char links_desc[256];
    struct {
        const cfg_bus *bus;
        uint32_t bus_type;
    } link_types[CFG_MAX_LINK_TYPES];
    size_t n_link_types;
} cfg_merged;

/* A configuration is a few hundred lines; anything this big (all its
 * files together) is a wrong file, and reading it whole would only waste
 * memory. */
#define CFG_FILE_MAX (16u << 20)
/* the file and those it includes */
#define CFG_MAX_SOURCES 64

/* From line at of the expanded text on: file's lines from line on. */
typedef struct cfg_segment {
    int at, file, line;
} cfg_segment;

/* What cfg_source.c made of the file's @include (freed at the end of a load). */
typedef struct cfg_source {
    char *files[CFG_MAX_SOURCES]; /* as named in messages; [0] the file itself */
    size_t n_files;
    cfg_segment *segs;
    size_t n_segs, cap_segs;
} cfg_source;

struct cfg_ctx {
    const char *file;       /* as given by the caller */
    char *err;
    size_t err_size;
    fkfd_config *cfg;
    const config_setting_t *root;
    unsigned warnings_dropped;
    int state_line[CFG_MAX_STATES];
    const config_setting_t *sensor_group[CFG_MAX_SENSORS];
    const config_setting_t *common_group[CFG_MAX_COMMON];
    const char *dir;        /* the config file's folder, NULL: cwd */
    void *link_scratch[CFG_MAX_LINKS];
    cfg_source src;
    cfg_merged m;
};

/* -1 with a message if the schema does not fit (too many keys, a bus
 * whose parts exceed the room in cfg_link / cfg_sensor): an internal bug
 * of whoever wrote the bus, reported rather than written past. */
int cfg_merge(cfg_merged *m, const cfg_schema *schema, char *err, size_t err_size);

/* Parse a group against merged keys (owner: the bus whose keys apply,
 * NULL: only the engine's; bus_type its link type, -1: any).  Engine keys
 * are stored into base, the owner's into bus_base.  A key of another bus
 * or type is "not valid for a_name link"; with owner_unknown (a sensor on
 * a link not found yet) every key is checked and none defaulted. */
typedef struct cfg_scope {
    const cfg_bus *owner;
    int bus_type;
    int owner_unknown;
    const char *a_name;     /* "a tcp": for "key not valid for a tcp link" */
    void *base, *bus_base;
} cfg_scope;

int cfg_parse_keys(cfg_ctx *ctx, const config_setting_t *group, const char *path,
                   const cfg_key *const *keys, const cfg_bus *const *owner, size_t n,
                   const cfg_scope *scope, cfg_seen *seen);

/* cfg_source.c: text (len bytes, the file ctx->file, relative @include
 * paths from dir, NULL: the working directory) with every @include
 * expanded, into *out (malloc'd); 0, or -1 with the message in ctx.
 * cfg_source_line maps a line of *out to its file and line;
 * cfg_source_map does so for every setting libconfig made of *out. */
/* "FILE:LINE: KEY: reason" into the context's error buffer, for a place
 * that is not a setting (cfg_fail's own, and the @include expansion's);
 * returns -1. */
int cfg_fail_va(cfg_ctx *ctx, const char *file, int line, const char *key, const char *fmt,
                va_list ap) __attribute__((format(printf, 5, 0)));
int cfg_source_expand(cfg_ctx *ctx, const char *text, size_t len, const char *dir, char **out);
int cfg_source_line(const cfg_ctx *ctx, int line, const char **file);
void cfg_source_map(const cfg_ctx *ctx, config_setting_t *root);
void cfg_source_free(cfg_ctx *ctx);
/* 0 if text (expanded) follows libconfig's grammar; -1 with
 * "FILE:LINE: syntax error: ..." (libconfig leaks on some syntax errors). */
int cfg_source_syntax(const cfg_ctx *ctx, const char *text);

/* plant.c: states, dynamics, links, sensors */
int cfg_parse_states(cfg_ctx *ctx, const config_setting_t *list);
int cfg_parse_dynamics(cfg_ctx *ctx, const config_setting_t *s);
int cfg_parse_links(cfg_ctx *ctx, const config_setting_t *list);
int cfg_parse_sensors(cfg_ctx *ctx, const config_setting_t *list);
/* "sensors.LT101" for element i of a list when it has a usable name, else
 * "sensors.[3]"; and "a, b, c" of the names in a list (cut to fit) */
void cfg_elem_path(const config_setting_t *e, const char *list, int i, char *buf, size_t size);
void cfg_names(char *buf, size_t size, const char *first, size_t stride, uint32_t n);
/* cfg_common.c: common factors (after the sensors), and then every
 * non-reference sensor's need of a calibration term */
int cfg_parse_common(cfg_ctx *ctx, const config_setting_t *list);

/* plant_keys.c: the engine's own tables */
extern const cfg_table cfg_top_table, cfg_calibration_table, cfg_state_table, cfg_link_table,
    cfg_sensor_table, cfg_state_dir_table, cfg_common_table;

/* observe.c: calibration columns, and the terms no data can determine */
void cfg_assign_columns(fkfd_config *cfg);
void cfg_check_observability(cfg_ctx *ctx);

#endif
