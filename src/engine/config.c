/*
 * config.c - reading a configuration: the file, libconfig's parse, the
 * top level, and the message helpers.  One group is checked against its
 * key table (config_table.c) by config_group.c; the plant (states, links,
 * sensors) is in config_plant.c, checks across sensors in config_check.c.
 *
 * The first error stops the parse: one message, "FILE:LINE: KEY: reason",
 * which is what a plant engineer fixing a file one line at a time needs.
 */
#include "config_priv.h"
#include "dbc.h"

#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* A configuration is a few hundred lines; anything this big is a wrong
 * file, and reading it whole would only waste memory. */
#define CFG_FILE_MAX (16u << 20)

int cfg_line(const config_setting_t *s)
{
    /* the root group has line 0; a missing top-level key is reported at 1 */
    int line = s ? (int)config_setting_source_line(s) : 0;
    return line > 0 ? line : 1;
}

const char *cfg_file_of(const cfg_ctx *ctx, const config_setting_t *s)
{
    /* settings from an @include carry that file's name */
    const char *f = s ? config_setting_source_file(s) : NULL;
    return f ? f : ctx->file;
}

int cfg_fail(cfg_ctx *ctx, const config_setting_t *s, const char *key, const char *fmt, ...)
{
    char reason[CFG_ERROR_MAX];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(reason, sizeof reason, fmt, ap);
    va_end(ap);
    if (ctx->err && ctx->err_size)
        snprintf(ctx->err, ctx->err_size, "%s:%d: %s: %s", cfg_file_of(ctx, s), cfg_line(s), key,
                 reason);
    return -1;
}

void cfg_warn(cfg_ctx *ctx, const char *file, int line, const char *key, const char *fmt, ...)
{
    enum { SLOTS = sizeof ctx->cfg->warnings / sizeof ctx->cfg->warnings[0] };
    fkfd_config *cfg = ctx->cfg;
    char text[CFG_ERROR_MAX / 2]; /* leaves room for file, line and key */
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    if (cfg->n_warnings >= SLOTS) {
        /* keep the count honest rather than dropping warnings silently */
        ctx->warnings_dropped++;
        snprintf(cfg->warnings[SLOTS - 1], CFG_ERROR_MAX, "%s: %u more warnings not shown", file,
                 ctx->warnings_dropped + 1);
        return;
    }
    char *w = cfg->warnings[cfg->n_warnings++];
    if (line > 0)
        snprintf(w, CFG_ERROR_MAX, "%s:%d: %s: %s", file, line, key, text);
    else
        snprintf(w, CFG_ERROR_MAX, "%s: %s: %s", file, key, text);
}

const char *cfg_type_name(int type)
{
    switch (type) {
    case CONFIG_TYPE_INT:
    case CONFIG_TYPE_INT64: return "an int";
    case CONFIG_TYPE_FLOAT: return "a float";
    case CONFIG_TYPE_STRING: return "a string";
    case CONFIG_TYPE_BOOL: return "a bool";
    case CONFIG_TYPE_GROUP: return "a group";
    case CONFIG_TYPE_ARRAY: return "an array";
    case CONFIG_TYPE_LIST: return "a list";
    }
    return "nothing";
}

const char *cfg_num(double v, char *buf, size_t size)
{
    snprintf(buf, size, "%.15g", v);
    return buf;
}

const char *cfg_quote(const char *s, char *buf, size_t size)
{
    enum { MAXLEN = 40 };
    size_t o = 0, i;
    for (i = 0; s[i] && i < MAXLEN && o + 1 < size; i++)
        buf[o++] = (s[i] >= 0x20 && s[i] < 0x7f) ? s[i] : '?';
    buf[o] = 0;
    if (s[i] && size > 4 && o + 4 < size)
        strcat(buf, "...");
    return buf;
}

int cfg_is_ident(const char *s)
{
    if (!((*s >= 'A' && *s <= 'Z') || (*s >= 'a' && *s <= 'z') || *s == '_'))
        return 0;
    for (s++; *s; s++)
        if (!((*s >= 'A' && *s <= 'Z') || (*s >= 'a' && *s <= 'z') || (*s >= '0' && *s <= '9') ||
              *s == '_'))
            return 0;
    return 1;
}

int cfg_get_number(const config_setting_t *s, double *v)
{
    switch (config_setting_type(s)) {
    case CONFIG_TYPE_INT:
    case CONFIG_TYPE_INT64: *v = (double)config_setting_get_int64(s); return 1;
    case CONFIG_TYPE_FLOAT: *v = config_setting_get_float(s); return 1;
    }
    return 0;
}

static int parse_top(cfg_ctx *ctx, const config_t *lc)
{
    fkfd_config *cfg = ctx->cfg;
    const cfg_table *t = &cfg_top_table;
    const config_setting_t *root = config_root_setting(lc), *g;
    cfg_seen top, sub;
    char a[32], b[32];

    ctx->root = root;
    if (cfg_parse_group(ctx, root, "", t, cfg, -1, &top))
        return -1;
    if ((g = cfg_seen_key(&top, t, "grace"))) {
        if (!(cfg->grace < cfg->block_period))
            return cfg_fail(ctx, g, "grace", "out of range [0, block_period = %s) (got %s)",
                            cfg_num(cfg->block_period, a, sizeof a),
                            cfg_num(cfg->grace, b, sizeof b));
    } else {
        cfg->grace = 0.25 * cfg->block_period;
    }
    if (cfg_parse_group(ctx, cfg_seen_key(&top, t, "calibration"), "calibration",
                        &cfg_calibration_table, cfg, -1, &sub) ||
        cfg_parse_states(ctx, cfg_seen_key(&top, t, "states")) ||
        cfg_parse_dynamics(ctx, cfg_seen_key(&top, t, "dynamics")) ||
        cfg_parse_links(ctx, cfg_seen_key(&top, t, "links")) ||
        cfg_parse_sensors(ctx, cfg_seen_key(&top, t, "sensors")) ||
        cfg_parse_group(ctx, cfg_seen_key(&top, t, "modbus_server"), "modbus_server",
                        &cfg_modbus_table, &cfg->modbus, -1, &sub) ||
        cfg_parse_group(ctx, cfg_seen_key(&top, t, "lcm"), "lcm", &cfg_lcm_table, &cfg->lcm, -1,
                        &sub) ||
        cfg_check_lcm(ctx, &sub) || cfg_check_overlaps(ctx))
        return -1;
    cfg_assign_columns(cfg);
    cfg_check_observability(ctx);
    return 0;
}

/* libconfig's words, plus what to do about the common ones */
static const char *hint(const char *why)
{
    if (why && strstr(why, "mismatched element type"))
        return " (write all numbers of an [ array ] alike, e.g. [0.0, 5.5], or use a ( list ))";
    if (why && strstr(why, "include file"))
        return " (an @include path is relative to the including file's directory)";
    return "";
}

static int load_text(fkfd_config *cfg, const char *text, const char *name, const char *dir,
                     char *err, size_t err_size)
{
    cfg_ctx *ctx = calloc(1, sizeof *ctx);
    config_t lc;
    int rc = -1;

    if (err && err_size)
        err[0] = 0;
    if (!ctx) {
        if (err && err_size)
            snprintf(err, err_size, "%s: cannot read: %s", name, strerror(ENOMEM));
        return -1;
    }
    memset(cfg, 0, sizeof *cfg);
    ctx->file = name;
    ctx->err = err;
    ctx->err_size = err_size;
    ctx->cfg = cfg;
    ctx->dir = dir;
    snprintf(cfg->file, sizeof cfg->file, "%s", name);

    config_init(&lc);
    if (dir)
        config_set_include_dir(&lc, dir);
    if (!config_read_string(&lc, text)) {
        const char *why = config_error_text(&lc);
        const char *f = config_error_file(&lc);
        if (err && err_size)
            snprintf(err, err_size, "%s:%d: syntax error: %s%s", f ? f : name,
                     config_error_line(&lc), why ? why : "?",
                     hint(why));
    } else {
        rc = parse_top(ctx, &lc);
    }
    config_destroy(&lc);
    for (uint32_t i = 0; i < CFG_MAX_LINKS; i++)
        dbc_free(ctx->dbc[i]);
    free(ctx);
    return rc;
}

int config_load_string(fkfd_config *cfg, const char *text, const char *name, char *err,
                       size_t err_size)
{
    return load_text(cfg, text ? text : "", name ? name : "(string)", NULL, err, err_size);
}

static void say(char *err, size_t err_size, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));
static void say(char *err, size_t err_size, const char *fmt, ...)
{
    va_list ap;
    if (!err || !err_size)
        return;
    va_start(ap, fmt);
    vsnprintf(err, err_size, fmt, ap);
    va_end(ap);
}

int config_load(fkfd_config *cfg, const char *file, char *err, size_t err_size)
{
    char dir[CFG_PATH_MAX];
    size_t len = 0, cap = 4096;
    char *buf = NULL;
    FILE *f;
    int rc, e = 0, failed;

    if (!file) {
        say(err, err_size, "(null): cannot read: no file name");
        return -1;
    }
    if (strlen(file) >= CFG_PATH_MAX) {
        say(err, err_size, "%s: cannot read: path longer than %d characters", file,
            CFG_PATH_MAX - 1);
        return -1;
    }
    /* read it ourselves: libconfig reports an unreadable file only as
     * "file I/O error", without errno */
    if (!(f = fopen(file, "r"))) {
        say(err, err_size, "%s: cannot read: %s", file, strerror(errno));
        return -1;
    }
    for (;;) {
        char *nb = realloc(buf, cap + 1);
        if (!nb) {
            e = ENOMEM;
            break;
        }
        buf = nb;
        len += fread(buf + len, 1, cap - len, f);
        if (len < cap || cap >= CFG_FILE_MAX)
            break;
        cap *= 2;
    }
    failed = ferror(f);
    if (failed)
        e = errno;
    fclose(f);
    if (e || failed || len >= CFG_FILE_MAX) {
        if (e || failed)
            say(err, err_size, "%s: cannot read: %s", file, strerror(e ? e : EIO));
        else
            say(err, err_size, "%s: cannot read: larger than %u MiB", file, CFG_FILE_MAX >> 20);
        free(buf);
        return -1;
    }
    buf[len] = 0;
    /* @include "x.conf" is relative to the including file, not to the
     * daemon's working directory */
    snprintf(dir, sizeof dir, "%s", file);
    char *slash = strrchr(dir, '/');
    if (slash)
        slash[slash == dir ? 1 : 0] = 0;
    else
        snprintf(dir, sizeof dir, ".");
    rc = load_text(cfg, buf, file, dir, err, err_size);
    free(buf);
    return rc;
}

int config_state_index(const fkfd_config *cfg, const char *name)
{
    for (uint32_t i = 0; i < cfg->n_states; i++)
        if (strcmp(cfg->states[i].name, name) == 0)
            return (int)i;
    return -1;
}

int config_link_index(const fkfd_config *cfg, const char *name)
{
    for (uint32_t i = 0; i < cfg->n_links; i++)
        if (strcmp(cfg->links[i].name, name) == 0)
            return (int)i;
    return -1;
}

int config_sensor_index(const fkfd_config *cfg, const char *name)
{
    for (uint32_t i = 0; i < cfg->n_sensors; i++)
        if (strcmp(cfg->sensors[i].name, name) == 0)
            return (int)i;
    return -1;
}
