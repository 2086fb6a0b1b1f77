/*
 * cfg_msg.c - the messages of the configuration: "FILE:LINE: KEY: reason"
 * for errors and warnings, and the words they use.  The leaf every other
 * configuration file (and every bus's or output's hook) calls.
 */
#include "cfg_ctx.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

fkfd_config *cfg_config(cfg_ctx *ctx)
{
    return ctx->cfg;
}

const char *cfg_dir(const cfg_ctx *ctx)
{
    return ctx->dir;
}

void **cfg_link_scratch(cfg_ctx *ctx, uint32_t link)
{
    return link < CFG_MAX_LINKS ? &ctx->link_scratch[link] : NULL;
}

const config_setting_t *cfg_sensor_setting(const cfg_ctx *ctx, uint32_t i)
{
    return i < CFG_MAX_SENSORS ? ctx->sensor_group[i] : NULL;
}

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

int cfg_fail_va(cfg_ctx *ctx, const char *file, int line, const char *key, const char *fmt,
                va_list ap)
{
    char reason[CFG_ERROR_MAX];
    vsnprintf(reason, sizeof reason, fmt, ap);
    if (ctx->err && ctx->err_size)
        snprintf(ctx->err, ctx->err_size, "%s:%d: %s: %s", file, line, key, reason);
    return -1;
}

int cfg_fail(cfg_ctx *ctx, const config_setting_t *s, const char *key, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    cfg_fail_va(ctx, cfg_file_of(ctx, s), cfg_line(s), key, fmt, ap);
    va_end(ap);
    return -1;
}

int cfg_fail_text(cfg_ctx *ctx, const char *text)
{
    if (ctx->err && ctx->err_size && text != ctx->err)
        snprintf(ctx->err, ctx->err_size, "%s", text);
    return -1;
}

char *cfg_err_buf(cfg_ctx *ctx, size_t *size)
{
    *size = ctx->err_size;
    return ctx->err;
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
    /* exact, but 1e+12 rather than 1000000000000 when that is the same number */
    char s[32];
    snprintf(buf, size, "%.15g", v);
    snprintf(s, sizeof s, "%g", v);
    if (strlen(buf) >= 10 && strtod(s, NULL) == v)
        snprintf(buf, size, "%s", s);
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
