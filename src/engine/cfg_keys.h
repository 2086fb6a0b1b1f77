/*
 * cfg_keys.h - configuration keys, one line each, in the module that owns
 * them (linuxptp config.c's item macros): the engine's own keys in
 * plant_keys.c, each bus's link and sensor keys in drivers/<bus>/, each
 * output's group in src/outputs/<output>/.  The parser (cfg_group.c) and
 * `fkfd --keys` (cfg_print.c) read these tables and nothing else, so the
 * documentation cannot disagree with what is accepted.
 *
 *   KEY_FLOAT("sigma", 0.01, 0, INF, CK_MIN_OPEN, CK_AT(cfg_sensor, sigma), "noise sd")
 *
 * The default is written once: its text is the literal as written.  A
 * trailing designated initializer overrides a field (.range_text = ...,
 * .order = ...).
 */
#ifndef FKFD_CFG_KEYS_H
#define FKFD_CFG_KEYS_H

#include <math.h>
#include <stddef.h>

enum ck_type {
    CK_FLOAT,   /* an int is accepted too */
    CK_INT,     /* int or int64; a float is an error */
    CK_BOOL,
    CK_STRING,
    CK_ENUM,    /* a string, one of choices ("a|b|c"), stored as its index */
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
    CK_NONEMPTY = 1 << 9,  /* string: must not be "" */
    CK_LATE = 1 << 10,     /* required, but code reports it missing when it gets
                              there, so that errors come in the file's order */
    CK_LINK_TYPE = 1 << 11, /* enum whose choices are the link types of the buses */
    CK_OFF_OR_MIN = 1 << 12, /* number: 0 (off), or within [min, max] */
    CK_TEXT = 1 << 13        /* string shown as is (--check, register map): no control
                                characters (libconfig turns "\x1b" into one) */
};

typedef struct cfg_table cfg_table;

/* One key.  size == 0: the parser checks the type and range (if any) but
 * code stores the value (names across lists, arrays, derived defaults). */
typedef struct cfg_key {
    const char *name;
    enum ck_type type;
    unsigned flags;
    const char *def_text;   /* default as shown; NULL: required or none */
    double def;             /* numeric default (an enum's comes from def_text) */
    double min, max;        /* numbers; strings: unused */
    const char *range_text; /* overrides the range made from min/max */
    const char *choices;
    size_t off, size;
    const cfg_table *sub;   /* CK_GROUP, CK_LIST: the members' table */
    const char *desc;
    /* a bus's link key that only one of its link types takes ("tcp");
     * NULL: every type of the bus */
    const char *only;
    /* links[] and sensors[] gather keys from the engine and every bus into
     * one list; order is a key's place in it (and in `fkfd --keys`):
     * ascending, ties in table order.  Other tables keep table order. */
    int order;
} cfg_key;

struct cfg_table {
    const cfg_key *keys;
    size_t n;
};

#define CK_TABLE(keys) {keys, sizeof keys / sizeof keys[0]}

/* Where the parser stores a key: a field of the group's struct. */
#define CK_AT(type, field) .off = offsetof(type, field), .size = sizeof(((type *)0)->field)
/* Stored by code (the parser only checks it). */
#define CK_CODE .off = 0, .size = 0

#define INF HUGE_VAL
#define CK_STR_(x) #x
#define CK_STR(x) CK_STR_(x)

#define KEY_FLOAT(nm, dflt, lo, hi, fl, at, d, ...)                                                \
    {.name = nm, .type = CK_FLOAT, .flags = (fl), .def_text = #dflt, .def = (dflt), .min = (lo),   \
     .max = (hi), at, .desc = d, __VA_ARGS__}
#define KEY_INT(nm, dflt, lo, hi, fl, at, d, ...)                                                  \
    {.name = nm, .type = CK_INT, .flags = (fl), .def_text = #dflt, .def = (dflt), .min = (lo),     \
     .max = (hi), at, .desc = d, __VA_ARGS__}
/* int restricted to a list: "1200|2400|..." */
#define KEY_CHOICE(nm, dflt, list, fl, at, d, ...)                                                 \
    {.name = nm, .type = CK_INT, .flags = CK_CHOICES | (fl), .def_text = #dflt, .def = (dflt),     \
     .choices = list, at, .desc = d, __VA_ARGS__}
/* dflt is true or false (stdbool.h): its text is the word */
#define KEY_BOOL(nm, dflt, fl, at, d, ...)                                                         \
    {.name = nm, .type = CK_BOOL, .flags = (fl), .def_text = #dflt, .def = (dflt), at, .desc = d,  \
     __VA_ARGS__}
#define KEY_STRING(nm, dflt, fl, at, d, ...)                                                       \
    {.name = nm, .type = CK_STRING, .flags = (fl), .def_text = dflt, at, .desc = d, __VA_ARGS__}
/* dflt is one of list ("a|b|c"), NULL for none */
#define KEY_ENUM(nm, dflt, list, fl, at, d, ...)                                                   \
    {.name = nm, .type = CK_ENUM, .flags = (fl), .def_text = dflt, .choices = list, at,            \
     .desc = d, __VA_ARGS__}
/* required: no default */
#define KEY_NEED(nm, ty, fl, at, d, ...)                                                           \
    {.name = nm, .type = ty, .flags = CK_REQUIRED | (fl), at, .desc = d, __VA_ARGS__}
/* a default computed by code from other keys; dflt says how */
#define KEY_DERIVED(nm, ty, how, lo, hi, fl, at, d, ...)                                           \
    {.name = nm, .type = ty, .flags = CK_DERIVED | (fl), .def_text = how, .min = (lo), .max = (hi), \
     at, .desc = d, __VA_ARGS__}
/* a group, list, array or map whose members code or a sub-table checks */
#define KEY_NEST(nm, ty, fl, table, d, ...)                                                        \
    {.name = nm, .type = ty, .flags = (fl), .sub = (table), CK_CODE, .desc = d, __VA_ARGS__}

/* The index of name in t, -1 if absent. */
int cfg_key_index(const cfg_table *t, const char *name);

#endif
