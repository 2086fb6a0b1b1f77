/*
 * regmap.c - see regmap.h.  The table is built once from the
 * configuration; the server encodes every block through it and
 * --register-map prints it, so the CSV cannot drift from what is served.
 */
#include "regmap.h"
#include "mbs_config.h"

#include <float.h>
#include <inttypes.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

/* Modbus PDU addresses are 16 bits: registers 0 .. 65535. */
#define REGMAP_MAX_REGS 65536u

/* Header fields in address order: name, type, unit, description. */
static const struct {
    uint8_t field, type;
    const char *name, *unit, *description;
} header[] = {
    {RM_MAGIC, RM_U16, "magic", "", "0x464B (\"FK\"): this is an fkfd register map"},
    {RM_VERSION, RM_U16, "version", "", "register map layout version"},
    {RM_BLOCK, RM_U32, "block", "",
     "blocks estimated (mod 2^32); equals trailer.block within one read"},
    {RM_TIME_S, RM_U32, "time.s", "s", "wall-clock time the block was published, UNIX seconds"},
    {RM_TIME_MS, RM_U16, "time.ms", "ms", "milliseconds part of time.s"},
    {RM_STATUS, RM_U16, "status", "",
     "block status: 0 ok, 1 degraded, 2 forecast only, 3 inconsistent, 4 not estimated "
     "(see error; values NaN)"},
    {RM_N_STATES, RM_U16, "n_states", "", "process states in this map"},
    {RM_N_SENSORS, RM_U16, "n_sensors", "", "sensors in this map"},
    {RM_ROWS_USED, RM_U16, "rows.used", "", "measurement rows used in this block"},
    {RM_ROWS_REJECTED, RM_U16, "rows.rejected", "", "rows rejected as outliers in this block"},
    {RM_ROWS_SKIPPED, RM_U16, "rows.skipped", "", "rows skipped as bad input in this block"},
    {RM_FLAGS, RM_U16, "flags", "",
     "bit 0: a sensor is stale, bit 1: a sensor is faulty, bit 2: a sensor is out of range, "
     "bit 3: this block was not estimated, bit 4: a sensor's corrected value is substituted"},
    {RM_CHI2, RM_F32, "chi2", "1", "sum of squared whitened residuals of this block"},
    {RM_BLOCK_ERRORS, RM_U32, "blocks.failed", "",
     "blocks the core refused since start (mod 2^32)"},
    {RM_ERROR, RM_U16, "error", "",
     "0, or the core's error for this block, negated (6: a result would not be finite)"},
    {RM_SRV_CLIENTS, RM_U16, "server.clients", "", "Modbus clients connected now"},
    {RM_SRV_ACCEPTED, RM_U32, "server.accepted", "", "Modbus clients accepted since start"},
    {RM_SRV_REFUSED, RM_U32, "server.refused", "",
     "clients refused (max_clients 0, or out of file descriptors)"},
    {RM_SRV_TIMED_OUT, RM_U32, "server.timed_out", "",
     "clients closed after idle_timeout without a request"},
    {RM_SRV_EVICTED, RM_U32, "server.evicted", "",
     "clients closed to make room for a new one (the longest idle, when all slots are taken)"},
    {RM_SRV_BAD_FRAMES, RM_U32, "server.bad_frames", "",
     "bad frames (protocol id or length wrong: the client was closed)"},
    {RM_SRV_WRONG_UNIT, RM_U32, "server.wrong_unit", "",
     "requests for another unit id (not answered)"},
    {RM_SRV_EXCEPTIONS, RM_U32, "server.exceptions", "", "requests answered with an exception"},
    {RM_N_LINKS, RM_U16, "n_links", "", "links in this map"},
    {RM_LATE, RM_U32, "samples.late", "",
     "samples that came after their block had closed, since start (mod 2^32)"},
    {RM_DROPPED, RM_U32, "samples.dropped", "",
     "samples the links lost (a full queue, or before it), since start (mod 2^32)"},
    {RM_OVERFLOW, RM_U32, "samples.overflow", "",
     "samples beyond a block's capacity, since start (mod 2^32)"},
    {RM_CLOCK_STEPS, RM_U32, "clock.steps", "",
     "wall-clock steps seen since start (time.s jumped; blocks go on, on the monotonic clock)"},
};

/* Per sensor fields in address order.  unit: 0 the sensor's unit, 1 the
 * sensor's unit per second, 2 dimensionless ("1"), 3 none. */
static const struct {
    uint8_t field, type, unit;
    const char *suffix, *description;
} sensor_fields[] = {
    {RM_S_CORRECTED, RM_F32, 0, "corrected",
     "value with the estimated calibration removed; the reconciled value when substituted "
     "(status 32)"},
    {RM_S_CORRECTED_SD, RM_F32, 0, "corrected.sd", "standard deviation of corrected"},
    {RM_S_RAW, RM_F32, 0, "raw", "last value read in the block (or before it)"},
    {RM_S_BIAS, RM_F32, 0, "bias", "estimated offset now: bias + drift x time (0 without either)"},
    {RM_S_BIAS_SD, RM_F32, 0, "bias.sd", "standard deviation of bias"},
    {RM_S_DRIFT, RM_F32, 1, "drift", "estimated drift rate (0 without a drift term)"},
    {RM_S_DRIFT_SD, RM_F32, 1, "drift.sd", "standard deviation of drift"},
    {RM_S_GAIN, RM_F32, 2, "gain", "estimated span error, fraction (0 without a gain term)"},
    {RM_S_GAIN_SD, RM_F32, 2, "gain.sd", "standard deviation of gain"},
    {RM_S_W, RM_F32, 2, "w", "Baarda w statistic of its last row"},
    {RM_S_STATUS, RM_U16, 3, "status",
     "bits: 1 stale, 2 rejected, 4 faulty, 8 out of range, 16 no data this block, "
     "32 substituted (corrected is the reconciled value), 64 re-admitted this block, "
     "128 bias step found this block"},
    {RM_S_ROWS, RM_U16, 3, "rows", "rows in this block (saturates at 65535)"},
    {RM_S_RECONCILED, RM_F32, 0, "reconciled",
     "what it should read from all sensors together: h s, the data-reconciliation estimate"},
    {RM_S_RECONCILED_SD, RM_F32, 0, "reconciled.sd", "standard deviation of reconciled"},
};

/* Per link fields in address order. */
static const struct {
    uint8_t field, type;
    const char *suffix, *description;
} link_fields[] = {
    {RM_L_CONNECTED, RM_U16, "connected", "1 while the link is up, 0 while it is down"},
    {RM_L_REQUESTS, RM_U32, "requests", "requests sent, or messages received (mod 2^32)"},
    {RM_L_RESPONSES, RM_U32, "responses", "good replies or messages"},
    {RM_L_TIMEOUTS, RM_U32, "timeouts", "requests without a reply in time"},
    {RM_L_EXCEPTIONS, RM_U32, "exceptions", "error replies, or error messages from the bus"},
    {RM_L_BAD_DATA, RM_U32, "bad_data", "malformed replies or messages"},
    {RM_L_RECONNECTS, RM_U32, "reconnects", "reconnections after the link was up"},
    {RM_L_SAMPLES, RM_U32, "samples", "samples delivered to the estimator's queue"},
    {RM_L_DROPPED, RM_U32, "dropped",
     "samples lost: refused by the full queue (queue_size), or lost before it"},
    {RM_L_SKIPPED, RM_U32, "skipped", "poll cycles skipped: an earlier one overran"},
    {RM_L_EXCHANGES, RM_U32, "exchanges",
     "request-reply exchanges that brought values (polled links; mod 2^32)"},
    {RM_L_EXCHANGE_MEAN, RM_U32, "exchange_mean_us",
     "their mean time, request sent to reply read, microseconds, since start"},
    {RM_L_EXCHANGE_MAX, RM_U32, "exchange_max_us", "the longest of them, microseconds"},
};

static const char *const type_names[] = {"uint16", "uint32", "float32"};

uint64_t regmap_size(uint64_t n, uint64_t k, uint64_t l)
{
    return REGMAP_HEADER_REGS + n * REGMAP_STATE_REGS + k * REGMAP_SENSOR_REGS +
           n * (n + 1) / 2 * 2 + l * REGMAP_LINK_REGS + 2;
}

static rm_entry *add(regmap *map, uint32_t *addr, uint8_t type, uint8_t field, uint32_t index,
                     uint32_t index2, const char *unit, const char *description)
{
    rm_entry *e = &map->entries[map->n_entries++];
    e->address = (uint16_t)*addr;
    e->registers = type == RM_U16 ? 1 : 2;
    e->type = type;
    e->field = field;
    e->index = (uint16_t)index;
    e->index2 = (uint16_t)index2;
    snprintf(e->unit, sizeof e->unit, "%s", unit);
    e->description = description;
    *addr += e->registers;
    return e;
}

int regmap_build(regmap *map, const fkfd_config *cfg, char *err, size_t err_size)
{
    memset(map, 0, sizeof *map);
    /* The size check comes first and needs only the counts, so it also
     * guards shapes the config struct could not hold. */
    uint64_t n_regs = regmap_size(cfg->n_states, cfg->n_sensors, cfg->n_links) +
                      (uint64_t)cfg->n_common * REGMAP_COMMON_REGS;
    if (n_regs > REGMAP_MAX_REGS) {
        snprintf(err, err_size,
                 "register map: %" PRIu32 " states, %" PRIu32 " sensors and %" PRIu32
                 " links need %" PRIu64 " registers, more than the 65536 Modbus addresses",
                 cfg->n_states, cfg->n_sensors, cfg->n_links, n_regs);
        return -1;
    }
    if (cfg->n_states > CFG_MAX_STATES || cfg->n_sensors > CFG_MAX_SENSORS ||
        cfg->n_links > CFG_MAX_LINKS) {
        snprintf(err, err_size, "register map: %" PRIu32 " states / %" PRIu32 " sensors / %"
                 PRIu32 " links exceed the configuration's limits (%d / %d / %d)",
                 cfg->n_states, cfg->n_sensors, cfg->n_links, CFG_MAX_STATES, CFG_MAX_SENSORS,
                 CFG_MAX_LINKS);
        return -1;
    }
    const enum word_order order = mbs_config_of(cfg)->word_order;
    if ((unsigned)order > WORD_DCBA) {
        snprintf(err, err_size, "register map: unknown word order %d", (int)order);
        return -1;
    }

    const uint32_t n = cfg->n_states, k = cfg->n_sensors, l = cfg->n_links;
    const uint32_t n_entries = (uint32_t)(sizeof header / sizeof header[0]) + 2 * n +
                               k * (uint32_t)(sizeof sensor_fields / sizeof sensor_fields[0]) +
                               n * (n + 1) / 2 +
                               l * (uint32_t)(sizeof link_fields / sizeof link_fields[0]) +
                               2 * cfg->n_common + 1;
    map->entries = calloc(n_entries, sizeof *map->entries);
    if (!map->entries) {
        snprintf(err, err_size, "register map: out of memory for %" PRIu32 " entries", n_entries);
        return -1;
    }
    map->word_order = order;
    map->n_links = l;

    uint32_t addr = 0;
    for (size_t i = 0; i < sizeof header / sizeof header[0]; i++) {
        rm_entry *e = add(map, &addr, header[i].type, header[i].field, 0, 0, header[i].unit,
                          header[i].description);
        snprintf(e->name, sizeof e->name, "%s", header[i].name);
    }
    /* header fields add up to REGMAP_HEADER_REGS: a layout bug otherwise */
    if (addr != REGMAP_HEADER_REGS) {
        snprintf(err, err_size, "register map: header is %" PRIu32 " registers (bug)", addr);
        regmap_free(map);
        return -1;
    }

    for (uint32_t i = 0; i < n; i++) {
        const cfg_state *s = &cfg->states[i];
        rm_entry *e = add(map, &addr, RM_F32, RM_STATE, i, 0, s->unit, "estimated state");
        snprintf(e->name, sizeof e->name, "state.%s", s->name);
        e = add(map, &addr, RM_F32, RM_STATE_SD, i, 0, s->unit,
                "standard deviation of the state");
        snprintf(e->name, sizeof e->name, "state.%s.sd", s->name);
    }

    for (uint32_t j = 0; j < k; j++) {
        const cfg_sensor *s = &cfg->sensors[j];
        for (size_t f = 0; f < sizeof sensor_fields / sizeof sensor_fields[0]; f++) {
            char unit[sizeof ((rm_entry *)0)->unit];
            switch (sensor_fields[f].unit) {
            case 0: snprintf(unit, sizeof unit, "%s", s->unit); break;
            case 1: snprintf(unit, sizeof unit, "%s/s", s->unit[0] ? s->unit : "1"); break;
            case 2: snprintf(unit, sizeof unit, "1"); break;
            default: unit[0] = '\0'; break;
            }
            rm_entry *e = add(map, &addr, sensor_fields[f].type, sensor_fields[f].field, j, 0,
                              unit, sensor_fields[f].description);
            snprintf(e->name, sizeof e->name, "sensor.%s.%s", s->name, sensor_fields[f].suffix);
        }
    }

    for (uint32_t i = 0; i < n; i++)
        for (uint32_t q = i; q < n; q++) {
            const cfg_state *a = &cfg->states[i], *b = &cfg->states[q];
            char unit[sizeof ((rm_entry *)0)->unit];
            if (i == q)
                snprintf(unit, sizeof unit, "%s%s", a->unit, a->unit[0] ? "^2" : "");
            else if (a->unit[0] && b->unit[0])
                snprintf(unit, sizeof unit, "%s*%s", a->unit, b->unit);
            else
                snprintf(unit, sizeof unit, "%s", a->unit[0] ? a->unit : b->unit);
            rm_entry *e = add(map, &addr, RM_F32, RM_COV, i, q, unit,
                              i == q ? "variance of the state" : "covariance of the two states");
            snprintf(e->name, sizeof e->name, "cov.%s.%s", a->name, b->name);
        }

    for (uint32_t i = 0; i < l; i++)
        for (size_t f = 0; f < sizeof link_fields / sizeof link_fields[0]; f++) {
            rm_entry *e = add(map, &addr, link_fields[f].type, link_fields[f].field, i, 0, "",
                              link_fields[f].description);
            snprintf(e->name, sizeof e->name, "link.%s.%s", cfg->links[i].name,
                     link_fields[f].suffix);
        }

    for (uint32_t i = 0; i < cfg->n_common; i++) {
        const cfg_common *cm = &cfg->common[i];
        rm_entry *e = add(map, &addr, RM_F32, RM_COMMON, i, 0, cm->unit,
                          "estimated common factor (a calibration term shared by sensors)");
        snprintf(e->name, sizeof e->name, "common.%s", cm->name);
        e = add(map, &addr, RM_F32, RM_COMMON_SD, i, 0, cm->unit,
                "standard deviation of the common factor");
        snprintf(e->name, sizeof e->name, "common.%s.sd", cm->name);
    }

    rm_entry *e = add(map, &addr, RM_U32, RM_TRAILER_BLOCK, 0, 0, "",
                      "block counter again: equal to block when a read sees one block");
    snprintf(e->name, sizeof e->name, "trailer.block");

    map->n_regs = addr;
    if (map->n_entries != n_entries || addr != n_regs) {
        snprintf(err, err_size, "register map: layout miscounted (bug)");
        regmap_free(map);
        return -1;
    }
    return 0;
}

void regmap_free(regmap *map)
{
    free(map->entries);
    map->entries = NULL;
    map->n_entries = 0;
    map->n_regs = 0;
}

static uint16_t sat_u16(uint64_t v)
{
    return v > UINT16_MAX ? UINT16_MAX : (uint16_t)v;
}

static uint32_t sat_u32(uint64_t v)
{
    return v > UINT32_MAX ? UINT32_MAX : (uint32_t)v;
}

/* A double beyond float's range becomes an infinity of its sign, not
 * undefined behaviour (C11 6.3.1.5); NaN stays NaN. */
static float to_f32(double v)
{
    if (v > FLT_MAX)
        return INFINITY;
    if (v < -FLT_MAX)
        return -INFINITY;
    return (float)v;
}

static void wall_split(double t, uint32_t *sec, uint16_t *ms)
{
    *sec = 0;
    *ms = 0;
    /* negative, not finite, past 2106 (or 0 in replay): no wall-clock time */
    if (!(t > 0) || t >= 4294967295.0)
        return;
    /* to the nearest millisecond: 12.678 is stored as 12.67799.. */
    double whole = floor(t);
    long long m = llround((t - whole) * 1000.0);
    if (m >= 1000) {
        whole += 1;
        m = 0;
    }
    *sec = (uint32_t)whole;
    *ms = (uint16_t)(m < 0 ? 0 : m);
}

void regmap_encode(const regmap *map, const fkfd_snapshot *snap, uint16_t *regs,
                   uint32_t n_regs)
{
    const enum word_order wo = map->word_order;
    const uint32_t n = snap->n_states, k = snap->n_sensors;
    uint32_t time_s;
    uint16_t time_ms;
    wall_split(snap->wall_time, &time_s, &time_ms);

    uint16_t flags = 0;
    for (uint32_t j = 0; j < k; j++) {
        uint32_t st = snap->sensors[j].status;
        if (st & SENSOR_STALE) flags |= 1;
        if (st & SENSOR_FAULTY) flags |= 2;
        if (st & SENSOR_OUT_OF_RANGE) flags |= 4;
        if (st & SENSOR_SUBSTITUTED) flags |= 16;
    }
    if (snap->status == SNAP_STATUS_FAILED)
        flags |= 8;

    for (uint32_t i = 0; i < map->n_entries; i++) {
        const rm_entry *e = &map->entries[i];
        /* an image smaller than the map (never the server's) gets what
         * fits */
        if ((uint32_t)e->address + e->registers > n_regs)
            continue;
        uint64_t u = 0;
        double f = 0;
        const snap_sensor *s = e->index < k ? &snap->sensors[e->index] : NULL;
        const int in_state = e->index < n;
        const link_stats *ln = e->index < snap->n_links && e->index < CFG_MAX_LINKS
                                   ? &snap->links[e->index] : NULL;
        switch ((enum rm_field)e->field) {
        case RM_MAGIC: u = REGMAP_MAGIC; break;
        case RM_VERSION: u = REGMAP_VERSION; break;
        case RM_BLOCK:
        case RM_TRAILER_BLOCK: u = (uint32_t)snap->block; break;
        case RM_TIME_S: u = time_s; break;
        case RM_TIME_MS: u = time_ms; break;
        case RM_STATUS: u = snap->status; break;
        case RM_N_STATES: u = n; break;
        case RM_N_SENSORS: u = k; break;
        case RM_ROWS_USED: u = snap->rows_used; break;
        case RM_ROWS_REJECTED: u = snap->rows_rejected; break;
        case RM_ROWS_SKIPPED: u = snap->rows_skipped; break;
        case RM_FLAGS: u = flags; break;
        case RM_CHI2: f = snap->chi2; break;
        case RM_BLOCK_ERRORS: u = (uint32_t)snap->block_errors; break;
        case RM_ERROR: u = snap->error < 0 ? (uint64_t)-(int64_t)snap->error : 0; break;
        case RM_SRV_CLIENTS: case RM_SRV_ACCEPTED: case RM_SRV_REFUSED: case RM_SRV_TIMED_OUT:
        case RM_SRV_EVICTED: case RM_SRV_BAD_FRAMES: case RM_SRV_WRONG_UNIT:
        case RM_SRV_EXCEPTIONS: break; /* the server's, when read */
        case RM_N_LINKS: u = map->n_links; break;
        case RM_LATE: u = (uint32_t)snap->late_samples; break;
        case RM_DROPPED: u = (uint32_t)snap->queue_drops; break;
        case RM_OVERFLOW: u = (uint32_t)snap->overflow_samples; break;
        case RM_CLOCK_STEPS: u = (uint32_t)snap->clock_steps; break;
        case RM_STATE: f = in_state ? snap->s[e->index] : 0; break;
        case RM_STATE_SD: f = in_state ? snap->s_sd[e->index] : 0; break;
        case RM_S_CORRECTED: f = s ? s->corrected : 0; break;
        case RM_S_CORRECTED_SD: f = s ? s->corrected_sd : 0; break;
        case RM_S_RAW: f = s ? s->raw : 0; break;
        case RM_S_BIAS: f = s ? s->bias : 0; break;
        case RM_S_BIAS_SD: f = s ? s->bias_sd : 0; break;
        case RM_S_DRIFT: f = s ? s->drift : 0; break;
        case RM_S_DRIFT_SD: f = s ? s->drift_sd : 0; break;
        case RM_S_GAIN: f = s ? s->gain : 0; break;
        case RM_S_GAIN_SD: f = s ? s->gain_sd : 0; break;
        case RM_S_W: f = s ? s->w : 0; break;
        case RM_S_STATUS: u = s ? s->status : 0; break;
        case RM_S_ROWS: u = s ? s->rows : 0; break;
        case RM_S_RECONCILED: f = s ? s->reconciled : 0; break;
        case RM_S_RECONCILED_SD: f = s ? s->reconciled_sd : 0; break;
        case RM_COV:
            f = in_state && e->index2 < n ? snap->cov_s[(size_t)e->index * n + e->index2] : 0;
            break;
        case RM_L_CONNECTED: u = ln ? ln->connected : 0; break;
        case RM_L_REQUESTS: u = ln ? (uint32_t)ln->requests : 0; break;
        case RM_L_RESPONSES: u = ln ? (uint32_t)ln->responses : 0; break;
        case RM_L_TIMEOUTS: u = ln ? (uint32_t)ln->timeouts : 0; break;
        case RM_L_EXCEPTIONS: u = ln ? (uint32_t)ln->exceptions : 0; break;
        case RM_L_BAD_DATA: u = ln ? (uint32_t)ln->bad_data : 0; break;
        case RM_L_RECONNECTS: u = ln ? (uint32_t)ln->reconnects : 0; break;
        case RM_L_SAMPLES: u = ln ? (uint32_t)ln->samples : 0; break;
        case RM_L_DROPPED: u = ln ? (uint32_t)ln->dropped : 0; break;
        case RM_L_SKIPPED: u = ln ? (uint32_t)ln->skipped : 0; break;
        case RM_L_EXCHANGES: u = ln ? (uint32_t)ln->exchanges : 0; break;
        case RM_L_EXCHANGE_MEAN:
            u = ln && ln->exchanges ? sat_u32(ln->exchange_sum_ns / ln->exchanges / 1000) : 0;
            break;
        case RM_L_EXCHANGE_MAX: u = ln ? sat_u32(ln->exchange_max_ns / 1000) : 0; break;
        case RM_COMMON: f = e->index < snap->n_common ? snap->common[e->index] : 0; break;
        case RM_COMMON_SD: f = e->index < snap->n_common ? snap->common_sd[e->index] : 0; break;
        }
        uint16_t *r = regs + e->address;
        switch ((enum rm_type)e->type) {
        case RM_U16: r[0] = sat_u16(u); break;
        case RM_U32: words_put_u32(r, (uint32_t)u, wo); break;
        case RM_F32: words_put_f32(r, to_f32(f), wo); break;
        }
    }
}

void regmap_encode_server(const regmap *map, const server_stats *st, uint32_t addr,
                          uint32_t count, uint16_t *out)
{
    /* the header's entries come first, in address order */
    for (uint32_t i = 0; i < map->n_entries && map->entries[i].address < REGMAP_HEADER_REGS;
         i++) {
        const rm_entry *e = &map->entries[i];
        uint64_t u;
        switch ((enum rm_field)e->field) {
        case RM_SRV_CLIENTS: u = st->clients; break;
        case RM_SRV_ACCEPTED: u = st->accepted; break;
        case RM_SRV_REFUSED: u = st->refused; break;
        case RM_SRV_TIMED_OUT: u = st->timed_out; break;
        case RM_SRV_EVICTED: u = st->evicted; break;
        case RM_SRV_BAD_FRAMES: u = st->bad_frames; break;
        case RM_SRV_WRONG_UNIT: u = st->wrong_unit; break;
        case RM_SRV_EXCEPTIONS: u = st->exceptions; break;
        default: continue;
        }
        uint16_t r[2];
        if (e->type == RM_U16)
            r[0] = sat_u16(u);
        else
            words_put_u32(r, (uint32_t)u, map->word_order); /* mod 2^32, as block */
        for (uint32_t j = 0; j < e->registers; j++) {
            uint32_t a = (uint32_t)e->address + j;
            if (a >= addr && a - addr < count)
                out[a - addr] = r[j];
        }
    }
}

/* RFC 4180: a field with a comma, quote or line break is quoted, quotes
 * doubled. */
static void csv_field(const char *s, FILE *out)
{
    if (!strpbrk(s, ",\"\r\n")) {
        fputs(s, out);
        return;
    }
    fputc('"', out);
    for (; *s; s++) {
        if (*s == '"')
            fputc('"', out);
        fputc(*s, out);
    }
    fputc('"', out);
}

void regmap_print_csv(const regmap *map, FILE *out)
{
    fputs("address,registers,type,name,unit,description\n", out);
    for (uint32_t i = 0; i < map->n_entries; i++) {
        const rm_entry *e = &map->entries[i];
        fprintf(out, "%u,%u,%s,", e->address, e->registers,
                e->type <= RM_F32 ? type_names[e->type] : "?");
        csv_field(e->name, out);
        fputc(',', out);
        csv_field(e->unit, out);
        fputc(',', out);
        csv_field(e->description ? e->description : "", out);
        fputc('\n', out);
    }
}
