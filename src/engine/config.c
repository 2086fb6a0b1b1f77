/*
 * config.c - reading a configuration: the file, libconfig's parse and the
 * top level.  One group is checked against its keys by cfg_group.c; the
 * plant (states, links, sensors) is in plant.c, what only a bus knows in
 * its hooks (cfg_schema.h), the outputs' groups in their sections.
 *
 * The first error stops the parse: one message, "FILE:LINE: KEY: reason",
 * which is what a plant engineer fixing a file one line at a time needs.
 */
#include "cfg_ctx.h"

#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* The outputs' groups, each into its slot of cfg->section_data. */
static int parse_sections(cfg_ctx *ctx, const cfg_seen *top)
{
    const cfg_schema *schema = ctx->m.schema;
    cfg_seen sub;
    for (size_t i = 0; i < schema->n_sections; i++) {
        const cfg_section *sec = schema->sections[i];
        void *data = ctx->cfg->section_data[i];
        if (cfg_parse_group(ctx, cfg_seen_key(top, sec->name), sec->name, &sec->keys, data,
                            &sub) ||
            (sec->check && sec->check(ctx, data, &sub)))
            return -1;
    }
    return 0;
}

static int parse_top(cfg_ctx *ctx, const config_t *lc)
{
    fkfd_config *cfg = ctx->cfg;
    const config_setting_t *root = config_root_setting(lc), *g;
    const cfg_key *keys[sizeof ctx->m.top / sizeof ctx->m.top[0]];
    const cfg_scope sc = {.bus_type = -1, .base = cfg};
    const cfg_schema *schema = ctx->m.schema;
    cfg_seen top, sub;
    char a[32], b[32];

    ctx->root = root;
    /* the installed template: refused first, whatever else it holds */
    g = config_setting_get_member(root, "template");
    if (g && config_setting_type(g) == CONFIG_TYPE_BOOL && config_setting_get_bool(g))
        return cfg_fail(ctx, g, "template", "%s", CFG_TEMPLATE_REASON);
    for (size_t i = 0; i < ctx->m.n_top; i++)
        keys[i] = &ctx->m.top[i];
    if (cfg_parse_keys(ctx, root, "", keys, NULL, ctx->m.n_top, &sc, &top))
        return -1;
    if ((g = cfg_seen_key(&top, "grace"))) {
        if (!(cfg->grace < cfg->block_period))
            return cfg_fail(ctx, g, "grace", "out of range [0, block_period = %s) (got %s)",
                            cfg_num(cfg->block_period, a, sizeof a),
                            cfg_num(cfg->grace, b, sizeof b));
    } else {
        cfg->grace = 0.25 * cfg->block_period;
    }
    if (cfg_parse_group(ctx, cfg_seen_key(&top, "calibration"), "calibration",
                        &cfg_calibration_table, cfg, &sub) ||
        cfg_parse_states(ctx, cfg_seen_key(&top, "states")) ||
        cfg_parse_dynamics(ctx, cfg_seen_key(&top, "dynamics")) ||
        cfg_parse_links(ctx, cfg_seen_key(&top, "links")) ||
        cfg_parse_sensors(ctx, cfg_seen_key(&top, "sensors")) ||
        cfg_parse_common(ctx, cfg_seen_key(&top, "common")) ||
        cfg_parse_group(ctx, cfg_seen_key(&top, "state"), "state", &cfg_state_dir_table, cfg,
                        &sub) ||
        parse_sections(ctx, &top))
        return -1;
    for (size_t i = 0; i < schema->n_buses; i++)
        if (schema->buses[i]->check && schema->buses[i]->check(ctx))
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
    return "";
}

static int load_text(fkfd_config *cfg, const cfg_schema *schema, const char *text, size_t len,
                     const char *name, const char *dir, char *err, size_t err_size)
{
    cfg_ctx *ctx = calloc(1, sizeof *ctx);
    char *expanded = NULL;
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
    cfg->schema = schema;
    if (cfg_merge(&ctx->m, schema, err, err_size) != 0) {
        free(ctx);
        return -1;
    }
    ctx->file = name;
    ctx->err = err;
    ctx->err_size = err_size;
    ctx->cfg = cfg;
    ctx->dir = dir;
    snprintf(cfg->file, sizeof cfg->file, "%s", name);

    /* libconfig never sees an @include (cfg_source.c says why) */
    if (cfg_source_expand(ctx, text, len, dir, &expanded) != 0) {
        cfg_source_free(ctx);
        free(ctx);
        return -1;
    }
    config_init(&lc);
    if (cfg_source_syntax(ctx, expanded) != 0) {
        /* the message is made */
    } else if (!config_read_string(&lc, expanded)) {
        const char *why = config_error_text(&lc), *f;
        int line = cfg_source_line(ctx, config_error_line(&lc), &f);
        if (err && err_size)
            snprintf(err, err_size, "%s:%d: syntax error: %s%s", f, line, why ? why : "?",
                     hint(why));
    } else {
        cfg_source_map(ctx, config_root_setting(&lc));
        rc = parse_top(ctx, &lc);
    }
    config_destroy(&lc);
    free(expanded);
    /* after config_destroy: the settings named their files from it */
    cfg_source_free(ctx);
    for (size_t i = 0; i < schema->n_buses; i++)
        if (schema->buses[i]->load_end)
            schema->buses[i]->load_end(ctx);
    free(ctx);
    return rc;
}

int config_load_string(fkfd_config *cfg, const cfg_schema *schema, const char *text,
                       const char *name, char *err, size_t err_size)
{
    return load_text(cfg, schema, text ? text : "", text ? strlen(text) : 0,
                     name ? name : "(string)", NULL, err, err_size);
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

int config_load(fkfd_config *cfg, const cfg_schema *schema, const char *file, char *err,
                size_t err_size)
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
    rc = load_text(cfg, schema, buf, len, file, dir, err, err_size);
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

int config_common_index(const fkfd_config *cfg, const char *name)
{
    for (uint32_t i = 0; i < cfg->n_common; i++)
        if (strcmp(cfg->common[i].name, name) == 0)
            return (int)i;
    return -1;
}

const void *config_section(const fkfd_config *cfg, const cfg_section *sec)
{
    if (!cfg->schema)
        return NULL;
    for (size_t i = 0; i < cfg->schema->n_sections; i++)
        if (cfg->schema->sections[i] == sec)
            return cfg->section_data[i];
    return NULL;
}
