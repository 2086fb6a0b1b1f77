/*
 * can_conf.c - what the tables cannot say about CAN: a link's DBC file,
 * and a sensor's signal, either given bit by bit or looked up in that
 * file, never half of each (two sources for one bit position would
 * disagree sooner or later).
 */
#include "can_conf.h"

#include "can.h"
#include "can_decode.h"
#include "dbc.h"

#include <linux/can.h> /* CAN_RAW_FILTER_MAX */
#include <stdbool.h>
#include <stdio.h>
#include <string.h>

/* the keys a sensor from a DBC must not set: the DBC gives them */
static const char *const from_dbc[] = {"can_id", "extended", "start_bit", "length",
                                       "byte_order", "signed", "mux", "scale", "offset"};

static const cfg_key mux_keys[] = {
    KEY_NEED("start_bit", CK_INT, 0, CK_AT(can_mux_cfg, start_bit),
             "start bit of the multiplexor signal", .min = 0, .max = 511),
    KEY_NEED("length", CK_INT, 0, CK_AT(can_mux_cfg, length), "its length in bits", .min = 1,
             .max = 32),
    KEY_ENUM("byte_order", "intel", "intel|motorola", 0, CK_AT(can_mux_cfg, byte_order),
             "its byte order"),
    KEY_NEED("value", CK_INT, 0, CK_AT(can_mux_cfg, value),
             "the multiplexor value that selects this signal", .min = 0, .max = 4294967295.0),
};
const cfg_table can_mux_table = CK_TABLE(mux_keys);

/* The DBC file a link names, loaded for its sensors during one load. */
static dbc_file *link_dbc(cfg_ctx *ctx, uint32_t link)
{
    void **p = cfg_link_scratch(ctx, link);
    return p ? *p : NULL;
}

int can_parse_link(cfg_ctx *ctx, cfg_link *link, const cfg_seen *seen, const char *path)
{
    can_link_cfg *l = can_link_edit(link);
    const config_setting_t *m = cfg_seen_key(seen, "dbc");
    const char *dir = cfg_dir(ctx);
    char key[128];
    l->dbc[0] = 0;
    if (!m)
        return 0;
    const char *p = config_setting_get_string(m);
    int n = p[0] == '/' || !dir ? snprintf(l->dbc, sizeof l->dbc, "%s", p)
                                : snprintf(l->dbc, sizeof l->dbc, "%s/%s", dir, p);
    snprintf(key, sizeof key, "%s.dbc", path);
    if (n < 0 || (size_t)n >= sizeof l->dbc)
        return cfg_fail(ctx, m, key, "path too long (at most %d characters)", CFG_PATH_MAX - 1);
    /* a DBC error has its own file and line: "DBCFILE:LINE: reason" */
    size_t err_size;
    char *err = cfg_err_buf(ctx, &err_size);
    dbc_file *d = dbc_load(l->dbc, err, err_size);
    void **slot = cfg_link_scratch(ctx, (uint32_t)(link - cfg_config(ctx)->links));
    if (!d || !slot) {
        dbc_free(d);
        return -1;
    }
    *slot = d;
    return 0;
}

void can_load_end(cfg_ctx *ctx)
{
    for (uint32_t i = 0; i < CFG_MAX_LINKS; i++) {
        void **p = cfg_link_scratch(ctx, i);
        if (p && *p && cfg_config(ctx)->links[i].bus == &bus_can.config) {
            dbc_free(*p);
            *p = NULL;
        }
    }
}

/* 0 if sig fits a payload of len bytes */
static int fits(size_t len, uint16_t start, uint8_t length, uint8_t order)
{
    static const uint8_t zero[CD_MAX_PAYLOAD];
    cd_signal sig = {start, length, order, 0, 1, 0};
    uint64_t raw;
    return cd_extract(zero, len, &sig, &raw);
}

static int from_dbc_file(cfg_ctx *ctx, const cfg_seen *seen, const char *path, cfg_sensor *cs)
{
    can_sensor_cfg *s = can_sensor_edit(cs);
    const cfg_link *link = &cfg_config(ctx)->links[cs->link];
    const dbc_file *d = link_dbc(ctx, cs->link);
    const config_setting_t *mm = cfg_seen_key(seen, "message");
    const config_setting_t *sm = cfg_seen_key(seen, "signal");
    char key[128];
    for (size_t j = 0; j < sizeof from_dbc / sizeof from_dbc[0]; j++) {
        const config_setting_t *x = cfg_seen_key(seen, from_dbc[j]);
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
        return cfg_fail(ctx, mm, key, "link %s has no dbc file", link->name);
    }
    int mi = dbc_message_index(d, s->message);
    if (mi < 0) {
        snprintf(key, sizeof key, "%s.message", path);
        return cfg_fail(ctx, mm, key, "no message \"%s\" in %s", s->message,
                        can_link_of(link)->dbc);
    }
    int si = dbc_signal_index(d, (uint32_t)mi, s->signal);
    if (si < 0) {
        snprintf(key, sizeof key, "%s.signal", path);
        return cfg_fail(ctx, sm, key, "no signal \"%s\" in message %s of %s", s->signal,
                        s->message, can_link_of(link)->dbc);
    }
    const dbc_message *m = &d->messages[mi];
    const dbc_signal *g = &d->signals[si];
    s->can_id = m->id;
    s->extended = m->extended;
    s->start_bit = g->start_bit;
    s->length = g->length;
    s->byte_order = g->byte_order;
    s->is_signed = g->is_signed;
    cs->scale = g->factor;
    cs->offset = g->offset;
    if (!cfg_seen_key(seen, "unit"))
        snprintf(cs->unit, sizeof cs->unit, "%s", g->unit);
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
                 can_sensor_cfg *s)
{
    static const char *const need[] = {"can_id", "start_bit", "length"};
    const config_setting_t *m;
    char key[128];
    cfg_seen sub;
    for (size_t j = 0; j < 3; j++)
        if (!cfg_seen_key(seen, need[j])) {
            snprintf(key, sizeof key, "%s.%s", path, need[j]);
            return cfg_fail(ctx, e, key, "missing required key (or give message and signal)");
        }
    m = cfg_seen_key(seen, "can_id");
    if (!s->extended && s->can_id > 0x7FF) {
        snprintf(key, sizeof key, "%s.can_id", path);
        return cfg_fail(ctx, m, key,
                        "0x%X is above 0x7FF, the largest standard id (extended = true for 29 "
                        "bits)", s->can_id);
    }
    if ((m = cfg_seen_key(seen, "mux"))) {
        snprintf(key, sizeof key, "%s.mux", path);
        if (cfg_parse_group(ctx, m, key, &can_mux_table, &s->mux, &sub))
            return -1;
        s->has_mux = 1;
        if (s->mux.length < 32 && s->mux.value >> s->mux.length) {
            snprintf(key, sizeof key, "%s.mux.value", path);
            return cfg_fail(ctx, cfg_seen_key(&sub, "value"), key,
                            "%u does not fit in %u bits", s->mux.value, s->mux.length);
        }
    }
    return 0;
}

/* The driver gives the kernel one CAN_RAW_FILTER per id of a link, and
 * setsockopt refuses more than CAN_RAW_FILTER_MAX: the link would never
 * bind, retrying forever with a message about its interface. */
static int too_many_ids(cfg_ctx *ctx, const cfg_sensor *cs, const cfg_seen *seen,
                        const char *path)
{
    const fkfd_config *cfg = cfg_config(ctx);
    const can_sensor_cfg *s = can_sensor_of(cs);
    uint32_t ids = 0;
    for (uint32_t i = 0; i < cs->index; i++) {
        const cfg_sensor *o = &cfg->sensors[i];
        if (o->link != cs->link)
            continue;
        const can_sensor_cfg *a = can_sensor_of(o);
        uint32_t j;
        if (a->can_id == s->can_id && a->extended == s->extended)
            return 0; /* not a new id */
        for (j = 0; j < i; j++) {
            const can_sensor_cfg *b = can_sensor_of(&cfg->sensors[j]);
            if (cfg->sensors[j].link == cs->link && b->can_id == a->can_id &&
                b->extended == a->extended)
                break;
        }
        ids += j == i; /* the first sensor of its id */
    }
    if (ids < CAN_RAW_FILTER_MAX)
        return 0;
    const char *at = cfg_seen_key(seen, "message") ? "message" : "can_id";
    char key[128];
    snprintf(key, sizeof key, "%s.%s", path, at);
    return cfg_fail(ctx, cfg_seen_key(seen, at), key,
                    "link %s would listen to more than %d CAN ids, the most one SocketCAN "
                    "socket filters (CAN_RAW_FILTER_MAX): give the other ids a link of their own",
                    cfg->links[cs->link].name, CAN_RAW_FILTER_MAX);
}

int can_parse_sensor(cfg_ctx *ctx, cfg_sensor *cs, const config_setting_t *e,
                     const cfg_seen *seen, const char *path)
{
    can_sensor_cfg *s = can_sensor_edit(cs);
    const can_link_cfg *l = can_link_of(&cfg_config(ctx)->links[cs->link]);
    char key[128];
    int rc = cfg_seen_key(seen, "message") || cfg_seen_key(seen, "signal")
                 ? from_dbc_file(ctx, seen, path, cs)
                 : given(ctx, e, seen, path, s);
    if (rc || too_many_ids(ctx, cs, seen, path))
        return -1;
    /* a signal past the largest frame the link accepts could never arrive */
    size_t max = l->fd ? CD_MAX_PAYLOAD : 8;
    const char *what = l->fd ? "a CAN FD frame (64 bytes)"
                             : "a classic CAN frame (8 bytes; fd = true on the link for more)";
    if (fits(max, s->start_bit, s->length, s->byte_order)) {
        const char *at = cfg_seen_key(seen, "signal") ? "signal" : "start_bit";
        snprintf(key, sizeof key, "%s.%s", path, at);
        return cfg_fail(ctx, cfg_seen_key(seen, at), key, "bits %u, %u long, do not fit in %s",
                        s->start_bit, s->length, what);
    }
    if (s->has_mux && fits(max, s->mux.start_bit, s->mux.length, s->mux.byte_order)) {
        snprintf(key, sizeof key, "%s.mux", path);
        return cfg_fail(ctx, cfg_seen_key(seen, "mux") ? cfg_seen_key(seen, "mux") : e, key,
                        "multiplexor bits do not fit in %s", what);
    }
    if (!cfg_seen_key(seen, "period"))
        s->period = cfg_config(ctx)->block_period;
    /* a signal arrives with its message (stale_after's default: 3 periods) */
    cs->sample_period = s->period;
    return 0;
}
