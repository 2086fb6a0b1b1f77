/*
 * config_can.c - what the tables cannot say about CAN: a link's DBC file,
 * and a sensor's signal, either given bit by bit or looked up in that
 * file, never half of each (two sources for one bit position would
 * disagree sooner or later).
 */
#include "config_priv.h"

#include "can_decode.h"
#include "dbc.h"

#include <stdio.h>
#include <string.h>

/* the keys a sensor from a DBC must not set: the DBC gives them */
static const char *const from_dbc[] = {"can_id", "extended", "start_bit", "length",
                                       "byte_order", "signed", "mux", "scale", "offset"};

int cfg_parse_can_link(cfg_ctx *ctx, const cfg_seen *seen, const char *path, uint32_t link)
{
    cfg_link *l = &ctx->cfg->links[link];
    const config_setting_t *m = cfg_seen_key(seen, &cfg_link_table, "dbc");
    char key[128];
    l->dbc[0] = 0;
    if (!m)
        return 0;
    const char *p = config_setting_get_string(m);
    int n = p[0] == '/' || !ctx->dir ? snprintf(l->dbc, sizeof l->dbc, "%s", p)
                                     : snprintf(l->dbc, sizeof l->dbc, "%s/%s", ctx->dir, p);
    snprintf(key, sizeof key, "%s.dbc", path);
    if (n < 0 || (size_t)n >= sizeof l->dbc)
        return cfg_fail(ctx, m, key, "path too long (at most %d characters)", CFG_PATH_MAX - 1);
    /* a DBC error has its own file and line: "DBCFILE:LINE: reason" */
    ctx->dbc[link] = dbc_load(l->dbc, ctx->err, ctx->err_size);
    return ctx->dbc[link] ? 0 : -1;
}

/* 0 if sig fits a payload of len bytes */
static int fits(size_t len, uint16_t start, uint8_t length, uint8_t order)
{
    static const uint8_t zero[CD_MAX_PAYLOAD];
    cd_signal sig = {start, length, order, 0, 1, 0};
    uint64_t raw;
    return cd_extract(zero, len, &sig, &raw);
}

static int from_dbc_file(cfg_ctx *ctx, const cfg_seen *seen, const char *path, cfg_sensor *s)
{
    const cfg_table *t = &cfg_sensor_table;
    const dbc_file *d = ctx->dbc[s->link];
    const config_setting_t *mm = cfg_seen_key(seen, t, "message");
    const config_setting_t *sm = cfg_seen_key(seen, t, "signal");
    char key[128];
    for (size_t j = 0; j < sizeof from_dbc / sizeof from_dbc[0]; j++) {
        const config_setting_t *x = cfg_seen_key(seen, t, from_dbc[j]);
        if (x) {
            snprintf(key, sizeof key, "%s.%s", path, from_dbc[j]);
            return cfg_fail(ctx, x, key, "not allowed with message and signal (the dbc gives it)");
        }
    }
    if (!mm || !sm) {
        snprintf(key, sizeof key, "%s.%s", path, mm ? "signal" : "message");
        return cfg_fail(ctx, mm ? mm : sm, key, "missing: message and signal go together");
    }
    if (!d) {
        snprintf(key, sizeof key, "%s.message", path);
        return cfg_fail(ctx, mm, key, "link %s has no dbc file", ctx->cfg->links[s->link].name);
    }
    int mi = dbc_message_index(d, s->message);
    if (mi < 0) {
        snprintf(key, sizeof key, "%s.message", path);
        return cfg_fail(ctx, mm, key, "no message \"%s\" in %s", s->message,
                        ctx->cfg->links[s->link].dbc);
    }
    int si = dbc_signal_index(d, (uint32_t)mi, s->signal);
    if (si < 0) {
        snprintf(key, sizeof key, "%s.signal", path);
        return cfg_fail(ctx, sm, key, "no signal \"%s\" in message %s of %s", s->signal,
                        s->message, ctx->cfg->links[s->link].dbc);
    }
    const dbc_message *m = &d->messages[mi];
    const dbc_signal *g = &d->signals[si];
    s->can_id = m->id;
    s->extended = m->extended;
    s->start_bit = g->start_bit;
    s->length = g->length;
    s->byte_order = g->byte_order;
    s->is_signed = g->is_signed;
    s->scale = g->factor;
    s->offset = g->offset;
    if (!cfg_seen_key(seen, t, "unit"))
        snprintf(s->unit, sizeof s->unit, "%s", g->unit);
    if (g->mux == 2) {
        int xi = dbc_multiplexor(d, (uint32_t)mi);
        if (xi < 0) {
            snprintf(key, sizeof key, "%s.signal", path);
            return cfg_fail(ctx, sm, key, "%s is multiplexed (m%u) but message %s has no M signal",
                            s->signal, g->mux_value, s->message);
        }
        const dbc_signal *x = &d->signals[xi];
        if (x->length > 32) {
            snprintf(key, sizeof key, "%s.signal", path);
            return cfg_fail(ctx, sm, key, "multiplexor %s is longer than 32 bits", x->name);
        }
        s->has_mux = 1;
        s->mux.start_bit = x->start_bit;
        s->mux.length = x->length;
        s->mux.byte_order = x->byte_order;
        s->mux.value = g->mux_value;
    }
    return 0;
}

static int given(cfg_ctx *ctx, const config_setting_t *e, const cfg_seen *seen, const char *path,
                 cfg_sensor *s)
{
    const cfg_table *t = &cfg_sensor_table;
    static const char *const need[] = {"can_id", "start_bit", "length"};
    const config_setting_t *m;
    char key[128];
    cfg_seen sub;
    for (size_t j = 0; j < 3; j++)
        if (!cfg_seen_key(seen, t, need[j])) {
            snprintf(key, sizeof key, "%s.%s", path, need[j]);
            return cfg_fail(ctx, e, key, "missing required key (or give message and signal)");
        }
    m = cfg_seen_key(seen, t, "can_id");
    if (!s->extended && s->can_id > 0x7FF) {
        snprintf(key, sizeof key, "%s.can_id", path);
        return cfg_fail(ctx, m, key,
                        "0x%X is above 0x7FF, the largest standard id (extended = true for 29 "
                        "bits)", s->can_id);
    }
    if ((m = cfg_seen_key(seen, t, "mux"))) {
        snprintf(key, sizeof key, "%s.mux", path);
        if (cfg_parse_group(ctx, m, key, &cfg_mux_table, &s->mux, -1, &sub))
            return -1;
        s->has_mux = 1;
        if (s->mux.length < 32 && s->mux.value >> s->mux.length) {
            snprintf(key, sizeof key, "%s.mux.value", path);
            return cfg_fail(ctx, cfg_seen_key(&sub, &cfg_mux_table, "value"), key,
                            "%u does not fit in %u bits", s->mux.value, s->mux.length);
        }
    }
    return 0;
}

int cfg_parse_can_sensor(cfg_ctx *ctx, const config_setting_t *e, const cfg_seen *seen,
                         const char *path, cfg_sensor *s)
{
    const cfg_table *t = &cfg_sensor_table;
    const cfg_link *l = &ctx->cfg->links[s->link];
    char key[128];
    int rc = cfg_seen_key(seen, t, "message") || cfg_seen_key(seen, t, "signal")
                 ? from_dbc_file(ctx, seen, path, s)
                 : given(ctx, e, seen, path, s);
    if (rc)
        return rc;
    /* a signal past the largest frame the link accepts could never arrive */
    size_t max = l->fd ? CD_MAX_PAYLOAD : 8;
    const char *what = l->fd ? "a CAN FD frame (64 bytes)"
                             : "a classic CAN frame (8 bytes; fd = true on the link for more)";
    if (fits(max, s->start_bit, s->length, s->byte_order)) {
        snprintf(key, sizeof key, "%s.%s", path, cfg_seen_key(seen, t, "signal") ? "signal"
                                                                                 : "start_bit");
        return cfg_fail(ctx,
                        cfg_seen_key(seen, t, cfg_seen_key(seen, t, "signal") ? "signal"
                                                                              : "start_bit"),
                        key, "bits %u, %u long, do not fit in %s", s->start_bit, s->length, what);
    }
    if (s->has_mux && fits(max, s->mux.start_bit, s->mux.length, s->mux.byte_order)) {
        snprintf(key, sizeof key, "%s.mux", path);
        return cfg_fail(ctx, e, key, "multiplexor bits do not fit in %s", what);
    }
    if (!cfg_seen_key(seen, t, "period"))
        s->period = ctx->cfg->block_period;
    if (!cfg_seen_key(seen, t, "stale_after"))
        s->stale_after = 3 * s->period;
    if (s->stale_after > 86400)
        s->stale_after = 86400;
    return 0;
}
