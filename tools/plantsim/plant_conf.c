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
    static const char *const keys[] = {"name", "mean", "amplitude", "period", "walk", "rate", NULL};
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
            pc_num(c, e, n, "walk", 0, 1e12, &s->walk_sd) < 0 ||
            pc_num(c, e, n, "rate", -1e12, 1e12, &s->rate) < 0)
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

/* a failure mode's name, for the file and --fault alike */
static int failure_mode(const char *mode, int have_value, enum plant_fail *out)
{
    static const struct {
        const char *name;
        enum plant_fail mode;
        int needs_value;
    } modes[] = {{"stuck", PLANT_FAIL_STUCK, 0},
                 {"nan", PLANT_FAIL_NAN, 0},
                 {"value", PLANT_FAIL_VALUE, 1},
                 {"spike", PLANT_FAIL_SPIKE, 1},
                 {"step", PLANT_FAIL_STEP, 1}};
    for (size_t i = 0; i < sizeof modes / sizeof modes[0]; i++)
        if (strcmp(mode, modes[i].name) == 0 && (have_value || !modes[i].needs_value)) {
            *out = modes[i].mode;
            return 0;
        }
    return -1;
}

#define FAILURE_MODES "\"stuck\", \"nan\", \"value\", \"spike\" or \"step\" (the last three with a value)"

static int pc_failure(pc_ctx *c, plant_sensor *s, const config_setting_t *f, const char *n)
{
    static const char *const keys[] = {"start", "duration", "mode", "value", "prob", NULL};
    char where[CFG_NAME_MAX + 16];
    snprintf(where, sizeof where, "%s.failure", n);
    if (!config_setting_is_group(f)) return pc_fail(c, f, where, "must be a group");
    if (pc_known(c, f, where, keys) < 0) return -1;
    if (!config_setting_get_member(f, "start") || !config_setting_get_member(f, "duration"))
        return pc_fail(c, f, where, "needs start and duration (s)");
    s->fail_prob = 0.2;
    if (pc_num(c, f, where, "start", 0, 1e9, &s->fail_start) < 0 ||
        pc_num(c, f, where, "duration", 0, 1e9, &s->fail_duration) < 0 ||
        pc_num(c, f, where, "value", -1e300, 1e300, &s->fail_value) < 0 ||
        pc_num(c, f, where, "prob", 0, 1, &s->fail_prob) < 0)
        return -1;
    const char *mode = NULL;
    const config_setting_t *m = config_setting_get_member(f, "mode");
    if (m && !(mode = config_setting_get_string(m)))
        return pc_fail(c, m, where, "mode must be " FAILURE_MODES);
    int have_value = config_setting_get_member(f, "value") != NULL;
    /* without a mode: a value given means serve it, else stick */
    if (!mode) mode = have_value ? "value" : "stuck";
    if (failure_mode(mode, have_value, &s->fail) < 0)
        return pc_fail(c, m ? m : f, where, "mode must be " FAILURE_MODES);
    if (s->fail != PLANT_FAIL_SPIKE && config_setting_get_member(f, "prob"))
        return pc_fail(c, f, where, "prob is for mode \"spike\"");
    return 0;
}

/* a link fault's name, for the file and --fault alike */
static enum plant_link_fault link_fault_mode(const char *mode)
{
    static const char *const names[] = {"", "stop", "exception", "garbage", "slow"};
    for (int i = 1; i < (int)(sizeof names / sizeof names[0]); i++)
        if (strcmp(mode, names[i]) == 0) return (enum plant_link_fault)i;
    return PLANT_LF_NONE;
}

/* the argument's default and range per mode: an exception code (libmodbus
 * sends any byte; 1..255 is what a device can say), a delay */
static void link_fault_arg_range(enum plant_link_fault m, double *def, double *lo, double *hi)
{
    *def = m == PLANT_LF_EXCEPTION ? 4 : m == PLANT_LF_SLOW ? 0.2 : 0;
    *lo = m == PLANT_LF_EXCEPTION ? 1 : 0;
    *hi = m == PLANT_LF_EXCEPTION ? 255 : 10;
}

static int add_link_fault(plant_link *l, enum plant_link_fault mode, double start, double end,
                          double arg)
{
    if (l->n_faults == PLANT_LINK_FAULTS) return -1;
    l->faults[l->n_faults++] = (plant_fault){mode, start, end, arg};
    return 0;
}

static int pc_link_faults(pc_ctx *c, plant_link *l, const config_setting_t *list, const char *n)
{
    static const char *const keys[] = {"mode", "start", "duration", "code", "delay", NULL};
    char where[CFG_NAME_MAX + 16];
    snprintf(where, sizeof where, "%s.faults", n);
    if (!config_setting_is_list(list))
        return pc_fail(c, list, where, "must be a list ( { mode = ...; start = S; duration = S; } )");
    for (int i = 0; i < config_setting_length(list); i++) {
        const config_setting_t *f = config_setting_get_elem(list, (unsigned)i);
        const char *mode = NULL;
        if (!config_setting_is_group(f) || pc_known(c, f, where, keys) < 0 ||
            !config_setting_lookup_string(f, "mode", &mode) ||
            !config_setting_get_member(f, "start") || !config_setting_get_member(f, "duration"))
            return pc_fail(c, f, where, "each fault is { mode = \"stop\" | \"exception\" | "
                           "\"garbage\" | \"slow\"; start = S; duration = S; [code = N;] "
                           "[delay = S;] }");
        enum plant_link_fault m = link_fault_mode(mode);
        if (m == PLANT_LF_NONE)
            return pc_fail(c, f, where, "mode \"%s\": want stop, exception, garbage or slow", mode);
        double start = 0, duration = 0, arg, lo, hi;
        link_fault_arg_range(m, &arg, &lo, &hi);
        const char *ak = m == PLANT_LF_EXCEPTION ? "code" : "delay";
        const char *other = m == PLANT_LF_EXCEPTION ? "delay" : "code";
        if (config_setting_get_member(f, other) ||
            (m != PLANT_LF_EXCEPTION && m != PLANT_LF_SLOW && config_setting_get_member(f, ak)))
            return pc_fail(c, f, where, "mode %s takes %s", mode,
                           m == PLANT_LF_EXCEPTION ? "code" : m == PLANT_LF_SLOW ? "delay"
                                                                                  : "no argument");
        if (pc_num(c, f, where, "start", 0, 1e9, &start) < 0 ||
            pc_num(c, f, where, "duration", 0, 1e9, &duration) < 0 ||
            pc_num(c, f, where, ak, lo, hi, &arg) < 0)
            return -1;
        if (add_link_fault(l, m, start, start + duration, arg) < 0)
            return pc_fail(c, f, where, "more than %d faults", PLANT_LINK_FAULTS);
    }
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
    static const char *const keys[] = {"name", "outage", "faults", "rtu_device", NULL};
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
        const config_setting_t *fl = config_setting_get_member(e, "faults");
        if (fl && pc_link_faults(c, l, fl, n) < 0) return -1;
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

/* --fault NAME:MODE:START:END[:ARG[:PROB]]: a link fault (stop, exception
 * [code], garbage, slow [delay]) or a sensor failure (stuck, nan, value
 * VALUE, spike SIZE [PROB]); times in seconds from the start.  A sensor's
 * failure given here replaces the plant file's. */
int plant_fault_arg(plant *p, const char *arg, char *err, size_t err_size)
{
    char buf[256], *f[7];
    int n = 0;
    if (strlen(arg) >= sizeof buf) goto usage;
    snprintf(buf, sizeof buf, "%s", arg);
    for (char *s = buf, *e; n < 7; s = e + 1) {
        f[n++] = s;
        if (!(e = strchr(s, ':'))) break;
        *e = 0;
    }
    if (n < 4 || n > 6) goto usage;
    double x[4] = {0, 0, NAN, NAN};
    for (int i = 2; i < n; i++) {
        char *end;
        x[i - 2] = strtod(f[i], &end);
        if (!*f[i] || *end || !isfinite(x[i - 2])) goto usage;
    }
    double start = x[0], stop = x[1];
    if (!(start >= 0 && stop >= start && stop <= 1e9)) {
        snprintf(err, err_size, "--fault %s: want 0 <= START <= END", arg);
        return -1;
    }
    enum plant_link_fault lm = link_fault_mode(f[1]);
    if (lm != PLANT_LF_NONE) {
        int k = config_link_index(p->cfg, f[0]);
        double def, lo, hi;
        link_fault_arg_range(lm, &def, &lo, &hi);
        if (k < 0) {
            snprintf(err, err_size, "--fault %s: no link %s in the fkfd configuration", arg, f[0]);
            return -1;
        }
        if (n > 5 || (n == 5 && lm != PLANT_LF_EXCEPTION && lm != PLANT_LF_SLOW) ||
            (n == 5 && !(x[2] >= lo && x[2] <= hi))) {
            snprintf(err, err_size, "--fault %s: %s takes %s", arg, f[1],
                     lm == PLANT_LF_EXCEPTION ? "an exception code 1..255"
                     : lm == PLANT_LF_SLOW    ? "a delay of 0..10 s"
                                              : "no argument");
            return -1;
        }
        if (add_link_fault(&p->links[k], lm, start, stop, n == 5 ? x[2] : def) < 0) {
            snprintf(err, err_size, "--fault %s: more than %d faults on link %s", arg,
                     PLANT_LINK_FAULTS, f[0]);
            return -1;
        }
        return 0;
    }
    int k = sensor_index(p->cfg, f[0]);
    enum plant_fail sm;
    if (k < 0 || failure_mode(f[1], n >= 5, &sm) < 0 || (n == 6 && sm != PLANT_FAIL_SPIKE) ||
        (n == 5 && sm != PLANT_FAIL_VALUE && sm != PLANT_FAIL_SPIKE && sm != PLANT_FAIL_STEP) ||
        (n == 6 && !(x[3] >= 0 && x[3] <= 1))) {
        snprintf(err, err_size, "--fault %s: want a link with stop, exception[:CODE], garbage "
                 "or slow[:DELAY], or a sensor with stuck, nan, value:VALUE, "
                 "spike:SIZE[:PROB] or step:SIZE", arg);
        return -1;
    }
    plant_sensor *s = &p->sensors[k];
    s->fail = sm;
    s->fail_start = start;
    s->fail_duration = stop - start;
    s->fail_value = n >= 5 ? x[2] : 0;
    s->fail_prob = n == 6 ? x[3] : 0.2;
    return 0;
usage:
    snprintf(err, err_size, "--fault %s: want NAME:MODE:START:END[:ARG[:PROB]]", arg);
    return -1;
}
