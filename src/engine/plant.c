/*
 * plant.c - the plant in the configuration: states, dynamics, links and
 * sensors, each a list of groups checked against its keys (plant_keys.c
 * and the buses'), plus what a table cannot say: unique names, references
 * between lists, defaults taken from other keys.  What only a bus knows
 * (its derived defaults, files, checks across its keys) its hooks do.
 */
#include "cfg_ctx.h"
#include "fkf.h" /* FKF_MAX_MAGNITUDE, FKF_MIN_SIGMA */

#include <math.h>
#include <stdio.h>
#include <string.h>

/* "sensors.LT101" when the element has a usable name, else "sensors.[3]"
 * (libconfig's own path syntax, 0-based) */
void cfg_elem_path(const config_setting_t *e, const char *list, int i, char *buf, size_t size)
{
    const config_setting_t *n = config_setting_get_member(e, "name");
    const char *s = n && config_setting_type(n) == CONFIG_TYPE_STRING
                        ? config_setting_get_string(n)
                        : NULL;
    if (s && cfg_is_ident(s) && strlen(s) < CFG_NAME_MAX)
        snprintf(buf, size, "%s.%s", list, s);
    else
        snprintf(buf, size, "%s.[%d]", list, i);
}

static int check_list(cfg_ctx *ctx, const config_setting_t *list, const char *name, int max,
                      const char *what)
{
    char key[64];
    if (!list)
        return cfg_fail(ctx, NULL, name, "missing required key");
    int n = config_setting_length(list);
    if (n == 0)
        return cfg_fail(ctx, list, name, "empty: give at least one %s", what);
    if (n > max)
        return cfg_fail(ctx, list, name, "too many %ss: %d (at most %d)", what, n, max);
    for (int i = 0; i < n; i++) {
        const config_setting_t *e = config_setting_get_elem(list, (unsigned)i);
        if (config_setting_type(e) != CONFIG_TYPE_GROUP) {
            snprintf(key, sizeof key, "%s.[%d]", name, i);
            return cfg_fail(ctx, e, key, "expected a group { ... }, got %s",
                            cfg_type_name(config_setting_type(e)));
        }
    }
    return 0;
}

static int duplicate(cfg_ctx *ctx, const cfg_seen *seen, const char *path, int first_line)
{
    char key[128];
    snprintf(key, sizeof key, "%s.name", path);
    return cfg_fail(ctx, cfg_seen_key(seen, "name"), key, "duplicate name (first at line %d)",
                    first_line);
}

/* "a, b, c" of the names in a list, cut to fit a message */
void cfg_names(char *buf, size_t size, const char *first, size_t stride, uint32_t n)
{
    size_t o = 0;
    buf[0] = 0;
    for (uint32_t i = 0; i < n; i++) {
        const char *s = first + i * stride;
        if (o + strlen(s) + 8 >= size) {
            snprintf(buf + o, size - o, ", ...");
            return;
        }
        o += (size_t)snprintf(buf + o, size - o, "%s%s", i ? ", " : "", s);
    }
}

int cfg_parse_states(cfg_ctx *ctx, const config_setting_t *list)
{
    fkfd_config *cfg = ctx->cfg;
    const cfg_table *t = &cfg_state_table;
    char path[96], key[128];
    cfg_seen seen;

    if (check_list(ctx, list, "states", CFG_MAX_STATES, "state"))
        return -1;
    for (int i = 0; i < config_setting_length(list); i++) {
        const config_setting_t *e = config_setting_get_elem(list, (unsigned)i);
        cfg_state *st = &cfg->states[i];
        cfg_elem_path(e, "states", i, path, sizeof path);
        if (cfg_parse_group(ctx, e, path, t, st, &seen))
            return -1;
        /* sensors name states as keys of their measures group, and a
         * libconfig key cannot start with "_" */
        if (st->name[0] == '_') {
            snprintf(key, sizeof key, "%s.name", path);
            return cfg_fail(ctx, cfg_seen_key(&seen, "name"), key,
                            "must start with a letter: it is used as a key in measures");
        }
        int first = config_state_index(cfg, st->name);
        if (first >= 0)
            return duplicate(ctx, &seen, path, ctx->state_line[first]);
        ctx->state_line[i] = cfg_line(e);
        cfg->n_states = (uint32_t)i + 1;
    }
    return 0;
}

/* A coefficient of the core's model (h, A): 0, or a magnitude the core's
 * products neither overflow nor underflow with (its row check,
 * FKF_ROW_RANGE, skips a row with |h| beyond FKF_MAX_MAGNITUDE). */
static int check_coef(cfg_ctx *ctx, const config_setting_t *e, const char *key, double v,
                      double max)
{
    char got[32], a[32], b[32];
    if (v == 0 || (fabs(v) >= FKF_MIN_SIGMA && fabs(v) <= max))
        return 0;
    return cfg_fail(ctx, e, key, "must be 0 or of magnitude in [%s, %s] (got %s)",
                    cfg_num(FKF_MIN_SIGMA, a, sizeof a), cfg_num(max, b, sizeof b),
                    cfg_num(v, got, sizeof got));
}

/* The predicted covariance A P A' + Q (P positive definite) is positive
 * definite exactly when A A' + Q is: otherwise some combination of the
 * states is predicted with no uncertainty at all (a dynamics row of zeros
 * with no process_noise, two equal rows, ...) and the core refuses every
 * block as not positive definite.  Cholesky of A A' + Q; a pivot that
 * vanishes against its own diagonal names the state. */
static int check_prediction(cfg_ctx *ctx, const config_setting_t *s)
{
    const fkfd_config *cfg = ctx->cfg;
    const uint32_t n = cfg->n_states;
    static double M[CFG_MAX_STATES * CFG_MAX_STATES]; /* config parsing is single-threaded */
    for (uint32_t i = 0; i < n; i++)
        for (uint32_t j = 0; j <= i; j++) {
            double v = 0;
            for (uint32_t k = 0; k < n; k++)
                v += cfg->A[i * n + k] * cfg->A[j * n + k];
            if (i == j)
                v += cfg->states[i].process_noise * cfg->states[i].process_noise *
                     cfg->block_period;
            M[i * n + j] = v;
        }
    for (uint32_t j = 0; j < n; j++) {
        double d = M[j * n + j];
        const double scale = d;
        for (uint32_t k = 0; k < j; k++)
            d -= M[j * n + k] * M[j * n + k];
        if (!(d > 1e-13 * scale))
            return cfg_fail(ctx, s, "dynamics",
                            "state %s is predicted with no uncertainty (its row, with the rows "
                            "before it, leaves nothing for it and its process_noise is 0): "
                            "give states.%s.process_noise > 0 or change the row",
                            cfg->states[j].name, cfg->states[j].name);
        d = sqrt(d);
        M[j * n + j] = d;
        for (uint32_t i = j + 1; i < n; i++) {
            double v = M[i * n + j];
            for (uint32_t k = 0; k < j; k++)
                v -= M[i * n + k] * M[j * n + k];
            M[i * n + j] = v / d;
        }
    }
    return 0;
}

int cfg_parse_dynamics(cfg_ctx *ctx, const config_setting_t *s)
{
    fkfd_config *cfg = ctx->cfg;
    uint32_t n = cfg->n_states;
    char key[32];
    if (!s) {
        for (uint32_t i = 0; i < n; i++)
            cfg->A[i * n + i] = 1;
        return 0;
    }
    int len = config_setting_length(s);
    if ((uint32_t)len != n * n)
        return cfg_fail(ctx, s, "dynamics",
                        "expected %u numbers (%u x %u states, row-major), got %d", n * n, n, n,
                        len);
    for (int i = 0; i < len; i++) {
        const config_setting_t *e = config_setting_get_elem(s, (unsigned)i);
        snprintf(key, sizeof key, "dynamics.[%d]", i);
        if (!cfg_get_number(e, &cfg->A[i]))
            return cfg_fail(ctx, e, key, "expected a float, got %s",
                            cfg_type_name(config_setting_type(e)));
        if (check_coef(ctx, e, key, cfg->A[i], CFG_MAX_DYNAMICS))
            return -1;
    }
    return check_prediction(ctx, s);
}

/* The link type named by a group's "type" key (read before the table
 * check, since it decides which keys are valid): its index in the
 * merged link types, -1 if missing or unknown (the table check says so). */
static int link_type_of(const cfg_ctx *ctx, const config_setting_t *e)
{
    const config_setting_t *ty = config_setting_get_member(e, "type");
    if (!ty || config_setting_type(ty) != CONFIG_TYPE_STRING)
        return -1;
    const char *s = config_setting_get_string(ty);
    for (size_t i = 0; i < ctx->m.n_link_types; i++) {
        const cfg_merged *m = &ctx->m;
        if (strcmp(m->link_types[i].bus->types[m->link_types[i].bus_type].name, s) == 0)
            return (int)i;
    }
    return -1;
}

static void scope_of(const cfg_ctx *ctx, int type, void *base, void *bus_base, cfg_scope *sc)
{
    *sc = (cfg_scope){.bus_type = -1, .owner_unknown = 1, .base = base, .bus_base = bus_base};
    if (type >= 0) {
        sc->owner = ctx->m.link_types[type].bus;
        sc->bus_type = (int)ctx->m.link_types[type].bus_type;
        sc->owner_unknown = 0;
        sc->a_name = sc->owner->types[sc->bus_type].a_name;
    }
}

int cfg_parse_links(cfg_ctx *ctx, const config_setting_t *list)
{
    fkfd_config *cfg = ctx->cfg;
    const cfg_list_keys *keys = &ctx->m.links;
    char path[96];
    cfg_seen seen;
    cfg_scope sc;

    if (check_list(ctx, list, "links", CFG_MAX_LINKS, "link"))
        return -1;
    for (int i = 0; i < config_setting_length(list); i++) {
        const config_setting_t *e = config_setting_get_elem(list, (unsigned)i);
        cfg_link *l = &cfg->links[i];
        int type = link_type_of(ctx, e);
        scope_of(ctx, type, l, l->bus_data, &sc);
        cfg_elem_path(e, "links", i, path, sizeof path);
        if (cfg_parse_keys(ctx, e, path, keys->keys, keys->owner, keys->n, &sc, &seen))
            return -1;
        int first = config_link_index(cfg, l->name);
        if (first >= 0)
            return duplicate(ctx, &seen, path, cfg->links[first].line);
        l->line = cfg_line(e);
        l->bus = sc.owner;
        l->bus_type = (uint32_t)sc.bus_type;
        cfg->n_links = (uint32_t)i + 1;
        if (l->bus->parse_link && l->bus->parse_link(ctx, l, &seen, path))
            return -1;
    }
    return 0;
}

static int parse_measures(cfg_ctx *ctx, const config_setting_t *ms, const char *path,
                          cfg_sensor *s)
{
    const fkfd_config *cfg = ctx->cfg;
    char key[160], list[200];
    int n = config_setting_length(ms), nonzero = 0;
    snprintf(key, sizeof key, "%s.measures", path);
    if (n == 0)
        return cfg_fail(ctx, ms, key, "empty: give at least one state = coefficient");
    for (int i = 0; i < n; i++) {
        const config_setting_t *m = config_setting_get_elem(ms, (unsigned)i);
        const char *name = config_setting_name(m);
        double v;
        snprintf(key, sizeof key, "%s.measures.%s", path, name);
        int st = config_state_index(cfg, name);
        if (st < 0) {
            cfg_names(list, sizeof list, cfg->states[0].name, sizeof cfg->states[0],
                      cfg->n_states);
            return cfg_fail(ctx, m, key, "unknown state \"%s\" (states: %s)", name, list);
        }
        if (!cfg_get_number(m, &v))
            return cfg_fail(ctx, m, key, "expected a float, got %s",
                            cfg_type_name(config_setting_type(m)));
        if (check_coef(ctx, m, key, v, FKF_MAX_MAGNITUDE))
            return -1;
        s->h[st] = v;
        nonzero += v != 0;
    }
    if (!nonzero) {
        snprintf(key, sizeof key, "%s.measures", path);
        return cfg_fail(ctx, ms, key, "every coefficient is 0: it would measure nothing");
    }
    return 0;
}

static int parse_range(cfg_ctx *ctx, const config_setting_t *r, const char *path, cfg_sensor *s)
{
    char key[128], a[32], b[32];
    snprintf(key, sizeof key, "%s.range", path);
    s->range_min = -1e30;
    s->range_max = 1e30;
    if (!r)
        return 0;
    if (config_setting_length(r) != 2 ||
        !cfg_get_number(config_setting_get_elem(r, 0), &s->range_min) ||
        !cfg_get_number(config_setting_get_elem(r, 1), &s->range_max))
        return cfg_fail(ctx, r, key, "expected [min, max], two numbers");
    if (!(s->range_min < s->range_max))
        return cfg_fail(ctx, r, key, "min must be < max (got [%s, %s])",
                        cfg_num(s->range_min, a, sizeof a), cfg_num(s->range_max, b, sizeof b));
    return 0;
}

/* A reference sensor is trusted as is: no terms of its own.  (Anything
 * else needs a term that the filter can calibrate, its own or a common
 * factor's: cfg_parse_common checks that, after the common factors.) */
static int check_terms(cfg_ctx *ctx, const cfg_seen *seen, const char *path, const cfg_sensor *s)
{
    static const char *const terms[] = {"bias", "drift", "gain"};
    static const char *const walks[] = {"bias_walk", "drift_walk", "gain_walk"};
    const double v[] = {s->bias_sigma, s->drift_sigma, s->gain_sigma};
    const double w[] = {s->bias_walk, s->drift_walk, s->gain_walk};
    char key[128], got[32];
    /* a walk needs its term, and a memory that does not assume the
     * calibration constant (the core refuses a window with walks) */
    for (int j = 0; j < 3; j++) {
        if (w[j] == 0)
            continue;
        snprintf(key, sizeof key, "%s.%s", path, walks[j]);
        if (v[j] == 0)
            return cfg_fail(ctx, cfg_seen_key(seen, walks[j]), key,
                            "walks a %s term the sensor does not have: set %s (its prior sd) "
                            "too, or remove %s",
                            terms[j], terms[j], walks[j]);
        if (ctx->cfg->window)
            return cfg_fail(ctx, cfg_seen_key(seen, walks[j]), key,
                            "random-walk terms need calibration.window = 0 (a moving window "
                            "of %u blocks assumes every term constant): set calibration.window "
                            "= 0 and calibration.forgetting = 1 (or < 1 for extra fading "
                            "memory)",
                            (unsigned)ctx->cfg->window);
    }
    for (int j = 0; s->reference && j < 3; j++)
        if (v[j] != 0) {
            snprintf(key, sizeof key, "%s.%s", path, terms[j]);
            return cfg_fail(ctx, cfg_seen_key(seen, terms[j]), key,
                            "must be absent or 0 for a reference sensor (got %s)",
                            cfg_num(v[j], got, sizeof got));
        }
    return 0;
}

int cfg_parse_sensors(cfg_ctx *ctx, const config_setting_t *list)
{
    fkfd_config *cfg = ctx->cfg;
    const cfg_list_keys *keys = &ctx->m.sensors;
    char path[96], key[128], others[200];
    cfg_seen seen;
    cfg_scope sc;

    if (check_list(ctx, list, "sensors", CFG_MAX_SENSORS, "sensor"))
        return -1;
    for (int i = 0; i < config_setting_length(list); i++) {
        const config_setting_t *e = config_setting_get_elem(list, (unsigned)i), *m;
        cfg_sensor *s = &cfg->sensors[i];
        cfg_elem_path(e, "sensors", i, path, sizeof path);
        /* the link's bus decides which keys are valid; an unknown link is
         * reported below, after the table check */
        const config_setting_t *lk = config_setting_get_member(e, "link");
        int li = -1;
        if (lk && config_setting_type(lk) == CONFIG_TYPE_STRING)
            li = config_link_index(cfg, config_setting_get_string(lk));
        scope_of(ctx, li >= 0 ? (int)cfg->links[li].type : -1, s, s->bus_data, &sc);
        if (cfg_parse_keys(ctx, e, path, keys->keys, keys->owner, keys->n, &sc, &seen))
            return -1;
        for (int j = 0; j < i; j++)
            if (strcmp(cfg->sensors[j].name, s->name) == 0)
                return duplicate(ctx, &seen, path, cfg->sensors[j].line);
        s->line = cfg_line(e);
        s->index = (uint32_t)i;
        ctx->sensor_group[i] = e;

        m = cfg_seen_key(&seen, "link");
        const char *ln = config_setting_get_string(m);
        if (li < 0) {
            char q[48];
            cfg_names(others, sizeof others, cfg->links[0].name, sizeof cfg->links[0],
                      cfg->n_links);
            snprintf(key, sizeof key, "%s.link", path);
            return cfg_fail(ctx, m, key, "unknown link \"%s\" (links: %s)",
                            quote_text(ln, q, sizeof q), others);
        }
        s->link = (uint32_t)li;
        const cfg_bus *bus = cfg->links[li].bus;
        s->sample_period = cfg->block_period;
        if (bus->parse_sensor && bus->parse_sensor(ctx, s, e, &seen, path))
            return -1;
        if (!cfg_seen_key(&seen, "stale_after")) {
            /* three samples missed; inside the key's range */
            s->stale_after = 3 * s->sample_period;
            if (s->stale_after > 86400)
                s->stale_after = 86400;
        }
        if (parse_measures(ctx, cfg_seen_key(&seen, "measures"), path, s) ||
            parse_range(ctx, cfg_seen_key(&seen, "range"), path, s) ||
            check_terms(ctx, &seen, path, s))
            return -1;
        cfg->n_sensors = (uint32_t)i + 1;
    }
    return 0;
}
