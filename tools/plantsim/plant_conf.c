/*
 * plant_conf.c - the plant file (format: conf/demo-plant.conf): the truth
 * per state, sensor and link, by the names of the fkfd configuration.
 * Anything not given defaults to a plain plant: states constant at their
 * configured initial value, sensors unbiased with their configured sigma,
 * links always up.  Unknown keys and names are errors ("FILE:LINE: key:
 * reason"), since a typo would otherwise silently simulate a plant other
 * than the one meant.
 */
#include "plant.h"

#include <libconfig.h>
#include <math.h>
#include <stdarg.h>
#include <stdlib.h>
#include <string.h>

typedef struct pc_ctx {
    const char *file;
    char *err;
    size_t err_size;
} pc_ctx;

__attribute__((format(printf, 4, 5))) static int pc_fail(pc_ctx *c, const config_setting_t *s,
                                                         const char *key, const char *fmt, ...)
{
    char why[256];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(why, sizeof why, fmt, ap);
    va_end(ap);
    snprintf(c->err, c->err_size, "%s:%d: %s: %s", c->file,
             s ? (int)config_setting_source_line(s) : 0, key, why);
    return -1;
}

/* Every member of group s must be one of the NULL-terminated keys. */
static int pc_known(pc_ctx *c, const config_setting_t *s, const char *where,
                    const char *const *keys)
{
    for (int i = 0; i < config_setting_length(s); i++) {
        const config_setting_t *m = config_setting_get_elem(s, (unsigned)i);
        const char *n = config_setting_name(m);
        int ok = 0;
        for (const char *const *k = keys; *k && !ok; k++) ok = n && strcmp(n, *k) == 0;
        if (!ok) return pc_fail(c, m, where, "unknown key %s", n ? n : "(unnamed)");
    }
    return 0;
}

/* An optional number (int or float) in [lo, hi]; *v keeps its default. */
static int pc_num(pc_ctx *c, const config_setting_t *g, const char *where, const char *key,
                  double lo, double hi, double *v)
{
    const config_setting_t *m = config_setting_get_member(g, key);
    if (!m) return 0;
    double x;
    switch (config_setting_type(m)) {
    case CONFIG_TYPE_INT:
    case CONFIG_TYPE_INT64:
        x = (double)config_setting_get_int64(m);
        break;
    case CONFIG_TYPE_FLOAT:
        x = config_setting_get_float(m);
        break;
    default:
        return pc_fail(c, m, where, "%s must be a number", key);
    }
    if (!(x >= lo && x <= hi))
        return pc_fail(c, m, where, "%s = %g is outside [%g, %g]", key, x, lo, hi);
    *v = x;
    return 0;
}

static const char *pc_name(pc_ctx *c, const config_setting_t *e, const char *list)
{
    const char *n = NULL;
    if (!config_setting_is_group(e)) {
        pc_fail(c, e, list, "each entry must be a group { name = \"...\"; ... }");
        return NULL;
    }
    if (!config_setting_lookup_string(e, "name", &n)) {
        pc_fail(c, e, list, "an entry without a name");
        return NULL;
    }
    return n;
}

static int pc_states(pc_ctx *c, plant *p, const config_setting_t *list)
{
    static const char *const keys[] = {"name", "mean", "amplitude", "period", "walk", NULL};
    uint8_t seen[CFG_MAX_STATES] = {0};
    for (int i = 0; i < config_setting_length(list); i++) {
        const config_setting_t *e = config_setting_get_elem(list, (unsigned)i);
        const char *n = pc_name(c, e, "states");
        if (!n) return -1;
        int k = config_state_index(p->cfg, n);
        if (k < 0) return pc_fail(c, e, "states", "no state %s in the fkfd configuration", n);
        if (seen[k]++) return pc_fail(c, e, "states", "state %s given twice", n);
        plant_state *s = &p->states[k];
        if (pc_known(c, e, n, keys) < 0 || pc_num(c, e, n, "mean", -1e12, 1e12, &s->mean) < 0 ||
            pc_num(c, e, n, "amplitude", -1e12, 1e12, &s->amplitude) < 0 ||
            pc_num(c, e, n, "period", 0.01, 1e9, &s->period) < 0 ||
            pc_num(c, e, n, "walk", 0, 1e12, &s->walk_sd) < 0)
            return -1;
    }
    return 0;
}

static int sensor_index(const fkfd_config *cfg, const char *name)
{
    for (uint32_t i = 0; i < cfg->n_sensors; i++)
        if (strcmp(cfg->sensors[i].name, name) == 0) return (int)i;
    return -1;
}

static int pc_failure(pc_ctx *c, plant_sensor *s, const config_setting_t *f, const char *n)
{
    static const char *const keys[] = {"start", "duration", "mode", "value", NULL};
    char where[CFG_NAME_MAX + 16];
    snprintf(where, sizeof where, "%s.failure", n);
    if (!config_setting_is_group(f)) return pc_fail(c, f, where, "must be a group");
    if (pc_known(c, f, where, keys) < 0) return -1;
    if (!config_setting_get_member(f, "start") || !config_setting_get_member(f, "duration"))
        return pc_fail(c, f, where, "needs start and duration (s)");
    if (pc_num(c, f, where, "start", 0, 1e9, &s->fail_start) < 0 ||
        pc_num(c, f, where, "duration", 0, 1e9, &s->fail_duration) < 0 ||
        pc_num(c, f, where, "value", -1e300, 1e300, &s->fail_value) < 0)
        return -1;
    const char *mode = NULL;
    const config_setting_t *m = config_setting_get_member(f, "mode");
    if (m && !(mode = config_setting_get_string(m)))
        return pc_fail(c, m, where, "mode must be \"stuck\", \"nan\" or \"value\"");
    /* without a mode: a value given means serve it, else stick */
    if (!mode) mode = config_setting_get_member(f, "value") ? "value" : "stuck";
    if (strcmp(mode, "stuck") == 0)
        s->fail = PLANT_FAIL_STUCK;
    else if (strcmp(mode, "nan") == 0)
        s->fail = PLANT_FAIL_NAN;
    else if (strcmp(mode, "value") == 0 && config_setting_get_member(f, "value"))
        s->fail = PLANT_FAIL_VALUE;
    else
        return pc_fail(c, m ? m : f, where,
                       "mode must be \"stuck\", \"nan\" or \"value\" (with a value)");
    return 0;
}

static int pc_sensors(pc_ctx *c, plant *p, const config_setting_t *list)
{
    static const char *const keys[] = {"name",       "bias",       "drift",   "gain", "noise",
                                       "spike_prob", "spike_size", "failure", NULL};
    uint8_t *seen = calloc(p->cfg->n_sensors + 1, 1);
    int rc = -1;
    if (!seen) return pc_fail(c, list, "sensors", "out of memory");
    for (int i = 0; i < config_setting_length(list); i++) {
        const config_setting_t *e = config_setting_get_elem(list, (unsigned)i);
        const char *n = pc_name(c, e, "sensors");
        if (!n) goto out;
        int k = sensor_index(p->cfg, n);
        if (k < 0) {
            pc_fail(c, e, "sensors", "no sensor %s in the fkfd configuration", n);
            goto out;
        }
        if (seen[k]++) {
            pc_fail(c, e, "sensors", "sensor %s given twice", n);
            goto out;
        }
        plant_sensor *s = &p->sensors[k];
        if (pc_known(c, e, n, keys) < 0 || pc_num(c, e, n, "bias", -1e12, 1e12, &s->bias) < 0 ||
            pc_num(c, e, n, "drift", -1e12, 1e12, &s->drift) < 0 ||
            pc_num(c, e, n, "gain", -0.99, 100, &s->gain) < 0 ||
            pc_num(c, e, n, "noise", 0, 1e12, &s->noise_sd) < 0 ||
            pc_num(c, e, n, "spike_prob", 0, 1, &s->spike_prob) < 0 ||
            pc_num(c, e, n, "spike_size", -1e12, 1e12, &s->spike_size) < 0)
            goto out;
        const config_setting_t *f = config_setting_get_member(e, "failure");
        if (f && pc_failure(c, s, f, n) < 0) goto out;
    }
    rc = 0;
out:
    free(seen);
    return rc;
}

static int pc_links(pc_ctx *c, plant *p, const config_setting_t *list)
{
    static const char *const keys[] = {"name", "outage", "rtu_device", NULL};
    static const char *const okeys[] = {"start", "duration", NULL};
    uint8_t seen[CFG_MAX_LINKS] = {0};
    for (int i = 0; i < config_setting_length(list); i++) {
        const config_setting_t *e = config_setting_get_elem(list, (unsigned)i);
        const char *n = pc_name(c, e, "links");
        if (!n) return -1;
        int k = config_link_index(p->cfg, n);
        if (k < 0) return pc_fail(c, e, "links", "no link %s in the fkfd configuration", n);
        if (seen[k]++) return pc_fail(c, e, "links", "link %s given twice", n);
        plant_link *l = &p->links[k];
        if (pc_known(c, e, n, keys) < 0) return -1;
        const config_setting_t *o = config_setting_get_member(e, "outage");
        if (o) {
            if (!config_setting_is_group(o) || pc_known(c, o, n, okeys) < 0 ||
                !config_setting_get_member(o, "start") ||
                !config_setting_get_member(o, "duration"))
                return pc_fail(c, o, n, "outage must be { start = S; duration = S; }");
            if (pc_num(c, o, n, "start", 0, 1e9, &l->outage_start) < 0 ||
                pc_num(c, o, n, "duration", 0, 1e9, &l->outage_duration) < 0)
                return -1;
        }
        const config_setting_t *d = config_setting_get_member(e, "rtu_device");
        if (d) {
            const char *path = config_setting_get_string(d);
            if (p->cfg->links[k].bus_type != MB_RTU)
                return pc_fail(c, d, n, "rtu_device on a TCP link");
            if (!path || !*path || strlen(path) >= sizeof l->rtu_device)
                return pc_fail(c, d, n, "rtu_device must be a path");
            snprintf(l->rtu_device, sizeof l->rtu_device, "%s", path);
        }
    }
    return 0;
}

/* defaults from the fkfd configuration */
static void pc_defaults(plant *p)
{
    const fkfd_config *cfg = p->cfg;
    for (uint32_t j = 0; j < cfg->n_states; j++) {
        p->states[j] = (plant_state){.mean = cfg->states[j].initial, .period = 60.0};
    }
    for (uint32_t i = 0; i < cfg->n_sensors; i++) {
        plant_sensor *s = &p->sensors[i];
        memset(s, 0, sizeof *s);
        s->noise_sd = cfg->sensors[i].sigma;
        mbd_format_of(&s->format, &cfg->sensors[i]);
        s->n_regs = mbd_reg_count(mb_sensor_of(&cfg->sensors[i])->type);
    }
    for (uint32_t k = 0; k < cfg->n_links; k++) {
        p->links[k].fd = -1;
        p->links[k].pty_slave = -1;
    }
}

int plant_conf_load(plant *p, const char *file, char *err, size_t err_size)
{
    static const char *const top[] = {"states", "sensors", "links", NULL};
    pc_ctx c = {.file = file, .err = err, .err_size = err_size};
    config_t lc;
    int rc = -1;

    pc_defaults(p);
    config_init(&lc);
    if (!config_read_file(&lc, file)) {
        if (config_error_type(&lc) == CONFIG_ERR_FILE_IO)
            snprintf(err, err_size, "%s: cannot read it", file);
        else
            snprintf(err, err_size, "%s:%d: %s", file, config_error_line(&lc),
                     config_error_text(&lc));
        goto out;
    }
    const config_setting_t *root = config_root_setting(&lc);
    if (pc_known(&c, root, "plant", top) < 0) goto out;
    static const char *const lists[] = {"states", "sensors", "links"};
    int (*parse[])(pc_ctx *, plant *, const config_setting_t *) = {pc_states, pc_sensors,
                                                                   pc_links};
    for (int i = 0; i < 3; i++) {
        const config_setting_t *l = config_setting_get_member(root, lists[i]);
        if (!l) continue;
        if (!config_setting_is_list(l) && !config_setting_is_array(l)) {
            pc_fail(&c, l, lists[i], "must be a list ( {...}, {...} )");
            goto out;
        }
        if (parse[i](&c, p, l) < 0) goto out;
    }
    rc = 0;
out:
    config_destroy(&lc);
    return rc;
}
