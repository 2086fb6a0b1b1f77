/*
 * test_config_limits.c - every numeric key of the schema's tables (the
 * real tables, merged as the parser merges them: the engine's, every
 * bus's, every output's, nested groups included) against the core:
 *
 *  - through its refused range (below min, above max, +-inf: libconfig
 *    reads 1e999 as inf; it has no NaN literal): the load fails with
 *    "t.conf:LINE: KEY: reason" naming the key's own line and path;
 *  - at its accepted extremes (and 0 where 0 means off): either refused
 *    in the same form by a check across keys, or the configuration
 *    builds an estimator (est_create) that estimates a block with data
 *    (est_block): what --check accepts, the core accepts and can run.
 *
 * A link type with no base plant here fails the test, so that a new bus
 * is walked too.  Runs from the repository root.
 */
#include "cfg_ctx.h"
#include "config.h"
#include "estimator.h"
#include "schema.h"
#include "snapshot.h"
#include "unit.h"

#include <float.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* a check that says what it got */
#define EXPECT(cond, ...)                                                                          \
    do {                                                                                           \
        if (!(cond)) {                                                                             \
            printf("    ");                                                                        \
            printf(__VA_ARGS__);                                                                   \
            printf("\n");                                                                          \
            CHECK(cond);                                                                           \
        }                                                                                          \
    } while (0)

static fkfd_config *cfg;
static char err[CFG_ERROR_MAX];
static cfg_merged merged;

/* A valid link and sensor of each link type (bus keys only) */
static const struct {
    const char *type, *link, *sensor;
} bases[] = {
    {"tcp", "host = \"127.0.0.1\"; port = 1502;", "address = 0;"},
    {"rtu", "device = \"/dev/ttyS0\";", "address = 0;"},
    {"can", "interface = \"vcan0\";", "can_id = 256; start_bit = 0; length = 16;"},
};
/* the engine's part of the sensor */
static const char sensor_base[] = "sigma = 1; bias = 1; measures = { x = 1.0; };";
/* nested groups of a list element: their required keys */
static const struct {
    const char *name, *parts;
} nested[] = {
    {"mux", "start_bit = 16; length = 4; value = 1;"},
};

enum where { AT_TOP, AT_GROUP, AT_STATE, AT_LINK, AT_SENSOR };

/* One numeric key and where it goes. */
typedef struct walk_key {
    const cfg_key *k;
    enum where at;
    const char *group;   /* AT_GROUP: the top-level group; AT_SENSOR: a nested group or NULL */
    int type;            /* AT_LINK, AT_SENSOR: index into bases[] */
} walk_key;

/* parts without the one that sets key ("key = ...;") */
static void without(char *out, size_t size, const char *parts, const char *key)
{
    size_t o = 0, kl = strlen(key);
    out[0] = 0;
    for (const char *p = parts; *p;) {
        while (*p == ' ')
            p++;
        /* a part ends at the ';' outside braces */
        const char *e = p;
        int depth = 0;
        while (*e && !(*e == ';' && depth == 0)) {
            depth += (*e == '{') - (*e == '}');
            e++;
        }
        if (*e == ';')
            e++;
        int same = strncmp(p, key, kl) == 0 && (p[kl] == ' ' || p[kl] == '=');
        if (!same && e > p)
            o += (size_t)snprintf(out + o, size - o, "%.*s ", (int)(e - p), p);
        p = e;
    }
}

/* The plant with the key set to value on its own line; line and path get
 * where the key is and its full name. */
static void plant_with(char *text, size_t size, const walk_key *w, const char *value,
                       const char *extra, const char *extra_sensor, int *line, char *path,
                       size_t path_size)
{
    const char *name = w->k->name;
    int type = (w->at == AT_LINK || w->at == AT_SENSOR) ? w->type : 0;
    char slot[256], link[256], sensor[640], eng[256], bus[256];
    char top[700] = "", state[300] = "";
    snprintf(slot, sizeof slot, "%s = %s;", name, value);
    snprintf(link, sizeof link, "%s", bases[type].link);
    without(eng, sizeof eng, sensor_base, w->at == AT_SENSOR && !w->group ? name : "");
    without(bus, sizeof bus, bases[type].sensor, w->at == AT_SENSOR && !w->group ? name : "");
    snprintf(sensor, sizeof sensor, "%s %s %s", eng, bus, extra_sensor);
    const char *lslot = "", *sslot = "";
    char nest[600];
    switch (w->at) {
    case AT_TOP:
        snprintf(top, sizeof top, "%s", slot);
        snprintf(path, path_size, "%s", name);
        *line = 2;
        break;
    case AT_GROUP:
        snprintf(top, sizeof top, "%s = { %s };", w->group, slot);
        snprintf(path, path_size, "%s.%s", w->group, name);
        *line = 2;
        break;
    case AT_STATE:
        snprintf(state, sizeof state, "%s", slot);
        snprintf(path, path_size, "states.x.%s", name);
        *line = 4;
        break;
    case AT_LINK:
        without(link, sizeof link, bases[type].link, name);
        lslot = slot;
        snprintf(path, path_size, "links.l.%s", name);
        *line = 7;
        break;
    case AT_SENSOR:
        if (w->group) {
            const char *parts = NULL;
            char rest[256];
            for (size_t i = 0; i < sizeof nested / sizeof nested[0]; i++)
                if (strcmp(nested[i].name, w->group) == 0)
                    parts = nested[i].parts;
            if (!parts)
                unit_fail(__FILE__, __LINE__, "a nested group with no base in nested[]");
            without(rest, sizeof rest, parts ? parts : "", name);
            snprintf(nest, sizeof nest, "%s = { %s %s };", w->group, rest, slot);
            sslot = nest;
            snprintf(path, path_size, "sensors.s.%s.%s", w->group, name);
        } else {
            sslot = slot;
            snprintf(path, path_size, "sensors.s.%s", name);
        }
        *line = 10;
        break;
    }
    snprintf(text, size,
             "# limits\n"                                              /* 1 */
             "%s\n"                                                    /* 2 */
             "states = ( { name = \"x\";\n"                            /* 3 */
             "  %s\n"                                                  /* 4 */
             "} );\n"                                                  /* 5 */
             "links = ( { name = \"l\"; type = \"%s\"; %s\n"           /* 6 */
             "  %s\n"                                                  /* 7 */
             "} );\n"                                                  /* 8 */
             "sensors = ( { name = \"s\"; link = \"l\"; %s\n"          /* 9 */
             "  %s\n"                                                  /* 10 */
             "} );\n",                                                 /* 11 */
             top, state, bases[type].type, link, lslot, sensor, sslot);
    if (extra[0]) { /* on line 2 as well: the line numbers stay */
        char *eol = strchr(text + strlen("# limits\n"), '\n');
        size_t at = (size_t)(eol - text), len = strlen(extra);
        if (strlen(text) + len + 2 < size) {
            memmove(eol + len + 1, eol, strlen(eol) + 1);
            text[at] = ' ';
            memcpy(text + at + 1, extra, len);
        }
    }
}

static void plant(char *text, size_t size, const walk_key *w, const char *value, int *line,
                  char *path, size_t path_size)
{
    plant_with(text, size, w, value, "", "", line, path, path_size);
}

/* A moving window refuses the random-walk keys (a window sums information
 * about a constant c), and a walk needs the term it walks: their extremes
 * are tried again without a window and with drift and gain terms, so that
 * an estimator is built at them too. */
static const char no_window[] = "calibration = { window = 0; };";
static const char all_terms[] = "drift = 0.001; gain = 0.001;";

static int is_numeric(const cfg_key *k)
{
    return k->type == CK_FLOAT || k->type == CK_INT;
}

/* Every numeric key of the schema, each link and sensor key once per
 * link type it applies to. */
static size_t collect(walk_key *out, size_t cap)
{
    size_t n = 0;
    for (size_t i = 0; i < merged.n_top; i++) {
        const cfg_key *t = &merged.top[i];
        if (is_numeric(t) && n < cap)
            out[n++] = (walk_key){t, AT_TOP, NULL, 0};
        if (t->type != CK_GROUP || !t->sub)
            continue;
        for (size_t j = 0; j < t->sub->n; j++)
            if (is_numeric(&t->sub->keys[j]) && n < cap)
                out[n++] = (walk_key){&t->sub->keys[j], AT_GROUP, t->name, 0};
    }
    for (size_t j = 0; j < cfg_state_table.n; j++)
        if (is_numeric(&cfg_state_table.keys[j]) && n < cap)
            out[n++] = (walk_key){&cfg_state_table.keys[j], AT_STATE, NULL, 0};
    for (size_t ti = 0; ti < merged.n_link_types; ti++) {
        const cfg_bus *bus = merged.link_types[ti].bus;
        const char *tname = bus->types[merged.link_types[ti].bus_type].name;
        int type = -1;
        for (size_t b = 0; b < sizeof bases / sizeof bases[0]; b++)
            if (strcmp(bases[b].type, tname) == 0)
                type = (int)b;
        if (type < 0) {
            printf("    link type %s has no base plant in this test\n", tname);
            unit_fail(__FILE__, __LINE__, "every link type walked");
            continue;
        }
        const cfg_list_keys *lists[2] = {&merged.links, &merged.sensors};
        for (int li = 0; li < 2; li++)
            for (size_t j = 0; j < lists[li]->n; j++) {
                const cfg_key *k = lists[li]->keys[j];
                const cfg_bus *o = lists[li]->owner[j];
                /* the engine's keys once (on the first type), a bus's on its types */
                if (o ? o != bus || (k->only && strcmp(k->only, tname) != 0) : ti != 0)
                    continue;
                enum where at = li ? AT_SENSOR : AT_LINK;
                if (is_numeric(k) && n < cap)
                    out[n++] = (walk_key){k, at, NULL, type};
                if (k->type == CK_GROUP && k->sub)
                    for (size_t s = 0; s < k->sub->n; s++)
                        if (is_numeric(&k->sub->keys[s]) && n < cap)
                            out[n++] = (walk_key){&k->sub->keys[s], at, k->name, type};
            }
    }
    if (n >= cap)
        unit_fail(__FILE__, __LINE__, "more numeric keys than the test's room");
    return n;
}

static void num_text(const cfg_key *k, double v, char *buf, size_t size)
{
    if (isinf(v))
        snprintf(buf, size, "%s", v > 0 ? "1e999" : "-1e999");
    else if (k->type == CK_INT)
        /* libconfig 1.5 wraps an int literal beyond 32 bits without L */
        snprintf(buf, size, "%.0f%s", v, fabs(v) > 2147483647 ? "L" : "");
    else
        /* %.17g reads back as the same double; a float literal for libconfig */
        snprintf(buf, size, "%.17e", v);
}

/* "t.conf:LINE: PATH: " starts the message */
static int names_key(int line, const char *path)
{
    char want[200];
    snprintf(want, sizeof want, "t.conf:%d: %s: ", line, path);
    return strncmp(err, want, strlen(want)) == 0;
}

static int load(const char *text)
{
    err[0] = 0;
    return config_load_string(cfg, fkfd_schema(), text, "t.conf", err, sizeof err);
}

/* ---- refused ------------------------------------------------------------ */

static void test_every_numeric_key_refuses_its_refused_range(void)
{
    static walk_key keys[256];
    size_t n = collect(keys, sizeof keys / sizeof keys[0]);
    unsigned tried = 0, failed = 0;
    char text[2048], path[128], val[64];
    int line;
    for (size_t i = 0; i < n; i++) {
        const cfg_key *k = keys[i].k;
        double bad[6];
        size_t nb = 0;
        if (k->flags & CK_CHOICES && k->min == 0 && k->max == 0)
            continue;
        if (k->min > -INF) {
            if (k->type == CK_INT)
                bad[nb++] = k->min - 1;
            else if (k->flags & CK_MIN_OPEN)
                bad[nb++] = k->min;
            else
                bad[nb++] = nextafter(k->min, -INF);
            if ((k->flags & CK_OFF_OR_MIN) && k->min > 0) {
                bad[nb++] = k->min / 2;
                bad[nb++] = -k->min;
            }
        }
        if (k->max < INF)
            bad[nb++] = k->type == CK_INT ? k->max + 1
                        : (k->flags & CK_MAX_OPEN) ? k->max
                                                   : nextafter(k->max, INF);
        if (k->type == CK_FLOAT) {
            bad[nb++] = INF;
            bad[nb++] = -INF;
        }
        for (size_t b = 0; b < nb; b++) {
            num_text(k, bad[b], val, sizeof val);
            plant(text, sizeof text, &keys[i], val, &line, path, sizeof path);
            tried++;
            if (load(text) != -1 || !names_key(line, path)) {
                printf("    %s = %s (a %s link): want \"t.conf:%d: %s: ...\", got \"%s\"\n", path,
                       val, bases[keys[i].type].type, line, path, err);
                failed++;
            }
        }
    }
    printf("    %zu numeric keys, %u refused values tried, %u not refused as FILE:LINE: KEY:\n",
           n, tried, failed);
    CHECK(n > 30);
    CHECK(failed == 0);
}

/* ---- accepted extremes build a working estimator ------------------------ */

/* Blocks with a sample of every sensor: 0 if the core estimates each. */
static int run_blocks(int blocks, char *why, size_t size)
{
    estimator *e = est_create(cfg, NULL, why, size);
    if (!e)
        return -1;
    fkfd_sample samples[CFG_MAX_SENSORS];
    for (uint32_t i = 0; i < cfg->n_sensors; i++)
        samples[i] = (fkfd_sample){.t_ns = 1000, .sensor = i, .value = 1.0};
    asm_block b = {.index = 0, .n = cfg->n_sensors, .samples = samples};
    fkfd_snapshot *snap = snap_alloc(cfg->n_states, cfg->n_sensors);
    int rc = snap ? 0 : -1;
    for (int k = 0; k < blocks && rc == 0; k++) {
        b.index = k;
        for (uint32_t i = 0; i < cfg->n_sensors; i++)
            samples[i].t_ns = (int64_t)((k + 0.5) * cfg->block_period * 1e9);
        rc = est_block(e, &b, 0, snap);
    }
    if (rc != 0)
        snprintf(why, size, "est_block: %s", fkf_strerror(rc));
    snap_free(snap);
    est_destroy(e);
    return rc;
}

static int run_block(char *why, size_t size)
{
    return run_blocks(3, why, size);
}

static void test_accepted_extremes_build_a_working_estimator(void)
{
    static walk_key keys[256];
    size_t n = collect(keys, sizeof keys / sizeof keys[0]);
    unsigned accepted = 0, refused = 0, failed = 0, windowless = 0;
    char text[2048], path[128], val[64], why[CFG_ERROR_MAX];
    int line;
    for (size_t i = 0; i < n; i++) {
        const cfg_key *k = keys[i].k;
        double ok[3];
        size_t no = 0;
        if (k->flags & CK_CHOICES) {
            /* its first and last choice */
            char first[32];
            snprintf(first, sizeof first, "%.*s", (int)strcspn(k->choices, "|"), k->choices);
            ok[no++] = atof(first);
            ok[no++] = atof(strrchr(k->choices, '|') ? strrchr(k->choices, '|') + 1 : first);
        } else {
            /* an unbounded side: the largest finite magnitude */
            ok[no++] = k->min == -INF ? -DBL_MAX
                       : (k->flags & CK_MIN_OPEN) ? nextafter(k->min, INF)
                                                  : k->min;
            ok[no++] = k->max == INF ? DBL_MAX
                       : (k->flags & CK_MAX_OPEN) ? nextafter(k->max, -INF)
                                                  : k->max;
            if (k->flags & CK_OFF_OR_MIN)
                ok[no++] = 0;
        }
        for (size_t v = 0; v < no; v++) {
            num_text(k, ok[v], val, sizeof val);
            plant(text, sizeof text, &keys[i], val, &line, path, sizeof path);
            if (load(text) != 0) {
                /* a check across keys may refuse it: then as FILE:LINE: KEY: with
                 * the key or its group */
                char parent[128];
                snprintf(parent, sizeof parent, "%.*s", (int)(strrchr(path, '.') ? strrchr(path, '.') - path : 0), path);
                if (strncmp(err, "t.conf:", 7) != 0 || !strstr(err, parent[0] ? parent : k->name)) {
                    printf("    %s = %s: refused without FILE:LINE: KEY: \"%s\"\n", path, val,
                           err);
                    failed++;
                }
                const int in_calibration = keys[i].group && !strcmp(keys[i].group, "calibration");
                const int walk = strstr(err, "window = 0") || strstr(err, "does not have");
                plant_with(text, sizeof text, &keys[i], val, no_window, all_terms, &line, path,
                           sizeof path);
                if (in_calibration || !walk || load(text) != 0) {
                    refused++;
                    continue;
                }
                windowless++;
            }
            accepted++;
            if (run_block(why, sizeof why) != 0) {
                printf("    %s = %s (a %s link): accepted, but %s\n", path, val,
                       bases[keys[i].type].type, why);
                failed++;
            }
        }
    }
    printf("    %zu numeric keys: %u extremes accepted and estimated (%u of them with %s %s), "
           "%u refused by checks across keys, %u failures\n",
           n, accepted, windowless, no_window, all_terms, refused, failed);
    CHECK(windowless >= 3); /* the largest bias_walk, drift_walk, gain_walk at least */
    CHECK(accepted > 2 * n - 20);
    CHECK(failed == 0);
}

/* ---- what is not a key of a table: dynamics and measures ---------------- */

static void test_coefficients_refused_and_extremes_work(void)
{
    static const char *const bad[] = {"1e999", "-1e999", "1e300", "1.5e6", "-1e7", "1e-300",
                                      "1e-13"};
    char text[1024], why[CFG_ERROR_MAX];
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        snprintf(text, sizeof text,
                 "states = ( { name = \"x\"; } );\n"
                 "dynamics = [ %s ];\n"
                 "links = ( { name = \"l\"; type = \"tcp\"; } );\n"
                 "sensors = ( { name = \"s\"; link = \"l\"; address = 0; sigma = 1; bias = 1;\n"
                 "  measures = { x = 1.0; }; } );\n",
                 bad[i]);
        EXPECT(load(text) == -1 && names_key(2, "dynamics.[0]"), "dynamics %s: %s", bad[i],
               err);
        if (strcmp(bad[i], "1.5e6") == 0 || strcmp(bad[i], "-1e7") == 0)
            continue; /* a large coefficient of measures is fine */
        snprintf(text, sizeof text,
                 "states = ( { name = \"x\"; } );\n"
                 "links = ( { name = \"l\"; type = \"tcp\"; } );\n"
                 "sensors = ( { name = \"s\"; link = \"l\"; address = 0; sigma = 1; bias = 1;\n"
                 "  measures = { x = %s; }; } );\n",
                 bad[i]);
        EXPECT(load(text) == -1 && names_key(4, "sensors.s.measures.x"), "measures %s: %s",
               bad[i], err);
    }
    static const char *const good[] = {"1e6", "-1e6", "1e-12", "0.5"};
    static const char *const good_h[] = {"1e12", "-1e12", "1e-12"};
    for (size_t i = 0; i < sizeof good / sizeof good[0]; i++) {
        snprintf(text, sizeof text,
                 "states = ( { name = \"x\"; }, { name = \"y\"; } );\n"
                 "dynamics = ( %s, %s, 0, 1 );\n"
                 "links = ( { name = \"l\"; type = \"tcp\"; } );\n"
                 "sensors = ( { name = \"s\"; link = \"l\"; address = 0; sigma = 1; bias = 1;\n"
                 "  measures = { x = %s; y = 1; }; } );\n",
                 good[i], good[i], i < 3 ? good_h[i] : "1");
        EXPECT(load(text) == 0, "%s: %s", good[i], err);
        EXPECT(run_block(why, sizeof why) == 0, "dynamics %s: %s", good[i], why);
    }
}

/* ---- the nine cases of the report --------------------------------------- */

static void test_reported_cases(void)
{
    static const struct {
        const char *top, *state, *link, *sensor, *want;
    } cases[] = {
        {"", "initial = 1e999;", "", "", "t.conf:2: states.x.initial: out of range"},
        {"", "initial = 1e300;", "", "", "t.conf:2: states.x.initial: out of range"},
        {"", "initial_sigma = 1e999;", "", "", "t.conf:2: states.x.initial_sigma: out of range"},
        {"", "initial_sigma = 1e200;", "", "", "t.conf:2: states.x.initial_sigma: out of range"},
        {"", "process_noise = 1e999;", "", "", "t.conf:2: states.x.process_noise: out of range"},
        {"", "process_noise = 1e160;", "", "", "t.conf:2: states.x.process_noise: out of range"},
        {"dynamics = [ 1e300 ];", "", "", "", "t.conf:1: dynamics.[0]: must be 0 or"},
        {"", "", "", "drift = 1e13;", "t.conf:5: sensors.s.drift: must be 0 (off) or in"},
        {"", "", "", "gain = 1e-300;", "t.conf:5: sensors.s.gain: must be 0 (off) or in"},
        {"", "", "", "sigma = 1e-13;", "t.conf:5: sensors.s.sigma: out of range"},
        {"", "", "unit_id = 0;", "", "t.conf:4: links.b.unit_id: must be 1..247 on an rtu"},
        /* a stop waits for a serial read in flight: its timeout is bounded */
        {"", "", "timeout = 4.5;", "", "t.conf:4: links.b.timeout: at most 4 s on an rtu link"},
        {"", "", "", "link = \"b\"; unit_id = 0;",
         "t.conf:5: sensors.s.unit_id: must be 1..247 on an rtu"},
    };
    char text[1024];
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        int own_link = strstr(cases[i].sensor, "link =") != NULL;
        snprintf(text, sizeof text,
                 "%s\n"
                 "states = ( { name = \"x\"; %s } );\n"
                 "links = ( { name = \"l\"; type = \"tcp\"; },\n"
                 "  { name = \"b\"; type = \"rtu\"; device = \"/dev/ttyS0\"; %s } );\n"
                 "sensors = ( { name = \"s\"; %s address = 0; %s bias = 1; "
                 "measures = { x = 1.0; }; %s } );\n",
                 cases[i].top, cases[i].state, cases[i].link, own_link ? "" : "link = \"l\";",
                 strstr(cases[i].sensor, "sigma") ? "" : "sigma = 1;", cases[i].sensor);
        EXPECT(load(text) == -1 && strncmp(err, cases[i].want, strlen(cases[i].want)) == 0,
               "case %zu: want \"%s...\", got \"%s\"", i, cases[i].want, err);
    }
}

/* Every sigma at either end of its range at once: the ratios of the
 * variances the core combines reach 1e48. */
static void test_extreme_ratios(void)
{
    static const char *const ends[] = {"1e-12", "1e12"};
    char text[1024], why[CFG_ERROR_MAX];
    unsigned accepted = 0, refused = 0, failed = 0;
    for (unsigned mask = 0; mask < 64; mask++) {
        snprintf(text, sizeof text,
                 "block_period = %s;\n"
                 "states = ( { name = \"x\"; initial_sigma = %s; process_noise = %s; } );\n"
                 "links = ( { name = \"l\"; type = \"tcp\"; } );\n"
                 "sensors = ( { name = \"a\"; link = \"l\"; address = 0; sigma = %s; bias = %s;\n"
                 "  gain = %s; measures = { x = 1.0; }; },\n"
                 "  { name = \"r\"; link = \"l\"; address = 2; sigma = %s; reference = true;\n"
                 "  measures = { x = 1.0; }; } );\n",
                 mask & 32 ? "3600" : "0.001", ends[mask & 1], mask & 2 ? "1e12" : "0",
                 ends[(mask >> 2) & 1], ends[(mask >> 3) & 1], ends[(mask >> 4) & 1],
                 ends[(mask >> 2) & 1]);
        if (load(text) != 0) {
            refused++;
            if (strncmp(err, "t.conf:", 7) != 0) {
                printf("    mask %u: refused without FILE:LINE: \"%s\"\n", mask, err);
                failed++;
            }
            continue;
        }
        accepted++;
        if (run_blocks(50, why, sizeof why) != 0) {
            printf("    mask %u: accepted, but %s\n%s", mask, why, text);
            failed++;
        }
    }
    printf("    %u accepted and estimated, %u refused, %u failures\n", accepted, refused, failed);
    CHECK(failed == 0);
}

int main(void)
{
    cfg = calloc(1, sizeof *cfg);
    if (!cfg || cfg_merge(&merged, fkfd_schema(), err, sizeof err) != 0) {
        printf("setup: %s\n", err);
        return 1;
    }
    UNIT_RUN(test_every_numeric_key_refuses_its_refused_range);
    UNIT_RUN(test_accepted_extremes_build_a_working_estimator);
    UNIT_RUN(test_coefficients_refused_and_extremes_work);
    UNIT_RUN(test_reported_cases);
    UNIT_RUN(test_extreme_ratios);
    free(cfg);
    return unit_summary("test_config_limits");
}
