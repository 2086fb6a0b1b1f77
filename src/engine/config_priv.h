/*
 * config_priv.h - what the src/config*.c files share: the key tables (one
 * per group, the parser's and config_print_keys()'s only source of keys,
 * defaults and ranges), the parse context and the error helpers.  Not
 * for use outside src/config*.c.
 */
#ifndef FKFD_CONFIG_PRIV_H
#define FKFD_CONFIG_PRIV_H

#include "config.h"

#include <libconfig.h>
#include <stddef.h>

enum ck_type {
    CK_FLOAT,   /* an int is accepted too */
    CK_INT,     /* int or int64; a float is an error */
    CK_BOOL,
    CK_STRING,
    CK_ENUM,    /* a string, one of choices ("a|b|c") */
    CK_GROUP,   /* { ... } with its own table */
    CK_LIST,    /* ( { ... }, ... ) */
    CK_ARRAY,   /* [ numbers ] or ( numbers ) */
    CK_MAP      /* { name = float; ... } with names chosen by the user */
};

enum {
    CK_REQUIRED = 1 << 0,  /* no default: missing is an error */
    CK_DERIVED = 1 << 1,   /* default computed from other keys, by code */
    CK_MIN_OPEN = 1 << 2,  /* value > min rather than >= min */
    CK_MAX_OPEN = 1 << 3,
    CK_NONZERO = 1 << 4,
    CK_CHOICES = 1 << 5,   /* int: one of choices ("1200|2400") */
    CK_IDENT = 1 << 6,     /* string: [A-Za-z_][A-Za-z0-9_]* */
    CK_IPV4 = 1 << 7,      /* string: dotted-quad IPv4 address */
    CK_LETTER = 1 << 8,    /* enum into a char field: stores the choice's letter */
    CK_TCP = 1 << 9,       /* only in a tcp link */
    CK_RTU = 1 << 10,      /* only in an rtu link */
    CK_NONEMPTY = 1 << 11, /* string: must not be "" */
    CK_CAN = 1 << 13,      /* only in a can link (or a sensor on one) */
    CK_LATE = 1 << 12      /* required, but code reports it missing when it gets
                              there, so that errors come in the file's order */
};

/* One key.  size == 0: the parser checks the type and range (if any) but
 * code stores the value (links, arrays, groups, derived defaults). */
typedef struct cfg_key {
    const char *name;
    enum ck_type type;
    unsigned flags;
    const char *def_text;   /* default as shown; NULL: required or none */
    double def;             /* numeric default (enum: choice index) */
    double min, max;        /* numbers; strings: unused */
    const char *range_text; /* overrides the range made from min/max */
    const char *choices;
    size_t off, size;
    const struct cfg_table *sub; /* CK_GROUP, CK_LIST: the members' table */
    const char *desc;
} cfg_key;

typedef struct cfg_table {
    const char *path;       /* as printed: "", "calibration.", "links[]." */
    const cfg_key *keys;
    size_t n;
} cfg_table;

extern const cfg_table cfg_top_table, cfg_calibration_table, cfg_state_table,
    cfg_link_table, cfg_sensor_table, cfg_mux_table, cfg_modbus_table, cfg_lcm_table;

#define CK_MAX_KEYS 32   /* most keys in one table */

/* Where a table's keys were found in one group (NULL: absent). */
typedef struct cfg_seen {
    const config_setting_t *s[CK_MAX_KEYS];
} cfg_seen;

typedef struct cfg_ctx {
    const char *file;       /* as given by the caller */
    char *err;
    size_t err_size;
    fkfd_config *cfg;
    const config_setting_t *root;
    unsigned warnings_dropped;
    int state_line[CFG_MAX_STATES];
    /* per sensor, its address setting, for overlap messages */
    const config_setting_t *addr[CFG_MAX_SENSORS];
    const char *dir;        /* the config file's folder, NULL: cwd */
    struct dbc_file *dbc[CFG_MAX_LINKS]; /* per CAN link with a dbc, freed by config.c */
} cfg_ctx;

/* Writes "FILE:LINE: KEY: reason" (s gives file and line; NULL: line 1
 * of the main file) and returns -1. */
int cfg_fail(cfg_ctx *ctx, const config_setting_t *s, const char *key, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));
int cfg_line(const config_setting_t *s);
const char *cfg_file_of(const cfg_ctx *ctx, const config_setting_t *s);
/* Appends a warning "FILE:LINE: KEY: text" (line <= 0: "FILE: KEY: text"). */
void cfg_warn(cfg_ctx *ctx, const char *file, int line, const char *key, const char *fmt, ...)
    __attribute__((format(printf, 5, 6)));

/* "a float", "a string", ... for a libconfig setting type. */
const char *cfg_type_name(int type);
/* A number as the messages show it (%.15g). */
const char *cfg_num(double v, char *buf, size_t size);
/* Input text made safe for a one-line message: control characters
 * replaced, long values cut. */
const char *cfg_quote(const char *s, char *buf, size_t size);
int cfg_is_ident(const char *s);
int cfg_key_index(const cfg_table *t, const char *name);

/* Parse one group against its table into base: unknown keys, types,
 * ranges, required keys, defaults.  group NULL: defaults only.
 * link_type: CFG_LINK_TCP/RTU/CAN for a link or a sensor on one, -1 otherwise. */
int cfg_parse_group(cfg_ctx *ctx, const config_setting_t *group, const char *path,
                    const cfg_table *t, void *base, int link_type, cfg_seen *seen);
/* The setting a table's key was found in, NULL if absent. */
const config_setting_t *cfg_seen_key(const cfg_seen *seen, const cfg_table *t, const char *name);
/* A numeric setting as a double (int, int64 or float); 0 if not a number. */
int cfg_get_number(const config_setting_t *s, double *v);

/* config_plant.c: states, dynamics, links, sensors */
int cfg_parse_states(cfg_ctx *ctx, const config_setting_t *list);
int cfg_parse_dynamics(cfg_ctx *ctx, const config_setting_t *s);
int cfg_parse_links(cfg_ctx *ctx, const config_setting_t *list);
int cfg_parse_sensors(cfg_ctx *ctx, const config_setting_t *list);

/* config_can.c: a can link's dbc file (loaded into ctx->dbc[link]) and a
 * sensor on a can link: its signal, given or from the dbc */
int cfg_parse_can_link(cfg_ctx *ctx, const cfg_seen *seen, const char *path, uint32_t link);
int cfg_parse_can_sensor(cfg_ctx *ctx, const config_setting_t *e, const cfg_seen *seen,
                         const char *path, cfg_sensor *s);

/* config_lcm.c: the lcm group's URL policy and channel names (seen: where
 * the group's keys were found) */
int cfg_check_lcm(cfg_ctx *ctx, const cfg_seen *seen);

/* config_check.c: checks across sensors, calibration columns, warnings */
int cfg_check_overlaps(cfg_ctx *ctx);
void cfg_assign_columns(fkfd_config *cfg);
void cfg_check_observability(cfg_ctx *ctx);

#endif
