/*
 * test_regmap.c - the register map against the layout written out by
 * hand (regmap.h), encoding of a hand-filled snapshot register by register
 * in two word orders, the CSV, the 65536 limit; the snapshot double
 * buffer the blocks are published in; and the server's register image
 * (image.h): busy before the first block, one block per read.
 */
#include "modbus_server/image.h"
#include "modbus_server/mbs_config.h"
#include "modbus_server/regmap.h"
#include "snapshot.h"
#include "testplant.h"
#include "unit.h"

#include <math.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

static const char *const state_names[] = {"level", "flow", "temp"};
static const char *const state_units[] = {"m", "m3/h", ""};
static const char *const sensor_names[] = {"LT101", "FT201"};
static const char *const sensor_units[] = {"m", "m3/h"};

/* The plant of n states and k sensors (level, flow, temp, then x3, ...;
 * LT101, FT201, then S2, ...) served in word order wo, written out as
 * configuration text and read by the real parser (testplant.h): each
 * sensor a float32 reference on one Modbus link, measuring one state.
 * NULL (and the parser's message printed) if it does not load. */
static fkfd_config *make_config(uint32_t n, uint32_t k, enum word_order wo)
{
    /* the parser wants at least one state and one sensor */
    uint32_t n_text = n ? n : 1, k_text = k ? k : 1;
    tp_begin();
    tp_put("states = (\n");
    for (uint32_t i = 0; i < n_text; i++) {
        if (i < 3)
            tp_put("  { name = \"%s\"; unit = \"%s\"; }", state_names[i], state_units[i]);
        else
            tp_put("  { name = \"x%u\"; unit = \"u\"; }", (unsigned)i);
        tp_put("%s\n", i + 1 < n_text ? "," : "");
    }
    tp_put(");\nlinks = ( { name = \"plc\"; type = \"tcp\"; } );\nsensors = (\n");
    for (uint32_t j = 0; j < k_text; j++) {
        uint32_t state = j % n_text;
        char measured[16];
        if (state < 3)
            snprintf(measured, sizeof measured, "%s", state_names[state]);
        else
            snprintf(measured, sizeof measured, "x%u", (unsigned)state);
        if (j < 2)
            tp_put("  { name = \"%s\"; unit = \"%s\";", sensor_names[j], sensor_units[j]);
        else
            tp_put("  { name = \"S%u\"; unit = \"bar\";", (unsigned)j);
        tp_put(" link = \"plc\"; address = %u; sigma = 1.0;\n"
               "    measures = { %s = 1.0; }; reference = true; }%s\n",
               (unsigned)(2 * j), measured, j + 1 < k_text ? "," : "");
    }
    tp_put(");\nmodbus_server = { word_order = \"%s\"; };\n", word_order_name(wo));
    fkfd_config *cfg = tp_end();
    if (cfg && (n == 0 || k == 0)) {
        /* Edited after the parse, which refuses a plant without states or
         * sensors: the map of one is its header and trailer. */
        cfg->n_states = n;
        cfg->n_sensors = k;
    }
    return cfg;
}

static const rm_entry *find(const regmap *m, const char *name)
{
    for (uint32_t i = 0; i < m->n_entries; i++)
        if (strcmp(m->entries[i].name, name) == 0)
            return &m->entries[i];
    return NULL;
}

/* name at address, width and type as regmap.h says */
static int at(const regmap *m, const char *name, unsigned addr, enum rm_type type,
              const char *unit)
{
    const rm_entry *e = find(m, name);
    if (!e) {
        printf("    missing entry %s\n", name);
        return 0;
    }
    unsigned regs = type == RM_U16 ? 1 : 2;
    if (e->address != addr || e->registers != regs || e->type != type ||
        (unit && strcmp(e->unit, unit) != 0)) {
        printf("    %s: address %u registers %u type %u unit '%s'; want %u %u %u '%s'\n", name,
               e->address, e->registers, e->type, e->unit, addr, regs, type, unit ? unit : "*");
        return 0;
    }
    return 1;
}

static void test_layout(void)
{
    fkfd_config *cfg = make_config(3, 2, WORD_ABCD);
    CHECK(cfg);
    regmap m;
    char err[256];
    int rc = regmap_build(&m, cfg, err, sizeof err);
    CHECK(rc == 0);
    /* 43 header + 3 x 4 state + 2 x 26 sensor + 6 x 2 covariance + 1 x 25
     * link + 2 */
    CHECK(m.n_regs == 146);
    CHECK(m.n_entries == 28 + 6 + 28 + 6 + 13 + 1);
    CHECK(m.n_links == 1);
    CHECK(m.word_order == WORD_ABCD);

    CHECK(at(&m, "magic", 0, RM_U16, NULL));
    CHECK(at(&m, "version", 1, RM_U16, NULL));
    CHECK(at(&m, "block", 2, RM_U32, NULL));
    CHECK(at(&m, "time.s", 4, RM_U32, "s"));
    CHECK(at(&m, "time.ms", 6, RM_U16, "ms"));
    CHECK(at(&m, "status", 7, RM_U16, NULL));
    CHECK(at(&m, "n_states", 8, RM_U16, NULL));
    CHECK(at(&m, "n_sensors", 9, RM_U16, NULL));
    CHECK(at(&m, "rows.used", 10, RM_U16, NULL));
    CHECK(at(&m, "rows.rejected", 11, RM_U16, NULL));
    CHECK(at(&m, "rows.skipped", 12, RM_U16, NULL));
    CHECK(at(&m, "flags", 13, RM_U16, NULL));
    CHECK(at(&m, "chi2", 14, RM_F32, NULL));
    CHECK(at(&m, "blocks.failed", 16, RM_U32, NULL));
    CHECK(at(&m, "error", 18, RM_U16, NULL));
    CHECK(at(&m, "server.clients", 19, RM_U16, NULL));
    CHECK(at(&m, "server.accepted", 20, RM_U32, NULL));
    CHECK(at(&m, "server.refused", 22, RM_U32, NULL));
    CHECK(at(&m, "server.timed_out", 24, RM_U32, NULL));
    CHECK(at(&m, "server.evicted", 26, RM_U32, NULL));
    CHECK(at(&m, "server.bad_frames", 28, RM_U32, NULL));
    CHECK(at(&m, "server.wrong_unit", 30, RM_U32, NULL));
    CHECK(at(&m, "server.exceptions", 32, RM_U32, NULL));
    CHECK(at(&m, "n_links", 34, RM_U16, NULL));
    CHECK(at(&m, "samples.late", 35, RM_U32, NULL));
    CHECK(at(&m, "samples.dropped", 37, RM_U32, NULL));
    CHECK(at(&m, "samples.overflow", 39, RM_U32, NULL));
    CHECK(at(&m, "clock.steps", 41, RM_U32, NULL));

    CHECK(at(&m, "state.level", 43, RM_F32, "m"));
    CHECK(at(&m, "state.level.sd", 45, RM_F32, "m"));
    CHECK(at(&m, "state.flow", 47, RM_F32, "m3/h"));
    CHECK(at(&m, "state.flow.sd", 49, RM_F32, "m3/h"));
    CHECK(at(&m, "state.temp", 51, RM_F32, ""));
    CHECK(at(&m, "state.temp.sd", 53, RM_F32, ""));

    static const char *const fields[] = {"corrected", "corrected.sd", "raw",   "bias",
                                         "bias.sd",   "drift",        "drift.sd", "gain",
                                         "gain.sd",   "w"};
    for (unsigned j = 0; j < 2; j++) {
        unsigned base = 55 + 26 * j;
        char name[128], unit[32];
        for (unsigned f = 0; f < 10; f++) {
            snprintf(name, sizeof name, "sensor.%s.%s", sensor_names[j], fields[f]);
            const char *u = sensor_units[j];
            if (f == 5 || f == 6) {
                snprintf(unit, sizeof unit, "%s/s", sensor_units[j]);
                u = unit;
            } else if (f >= 7) {
                u = "1";
            }
            CHECK(at(&m, name, base + 2 * f, RM_F32, u));
        }
        snprintf(name, sizeof name, "sensor.%s.status", sensor_names[j]);
        CHECK(at(&m, name, base + 20, RM_U16, NULL));
        snprintf(name, sizeof name, "sensor.%s.rows", sensor_names[j]);
        CHECK(at(&m, name, base + 21, RM_U16, NULL));
        /* map version 4: reconciled and its sd after rows */
        snprintf(name, sizeof name, "sensor.%s.reconciled", sensor_names[j]);
        CHECK(at(&m, name, base + 22, RM_F32, sensor_units[j]));
        snprintf(name, sizeof name, "sensor.%s.reconciled.sd", sensor_names[j]);
        CHECK(at(&m, name, base + 24, RM_F32, sensor_units[j]));
    }

    CHECK(at(&m, "cov.level.level", 107, RM_F32, "m^2"));
    CHECK(at(&m, "cov.level.flow", 109, RM_F32, "m*m3/h"));
    CHECK(at(&m, "cov.level.temp", 111, RM_F32, "m"));
    CHECK(at(&m, "cov.flow.flow", 113, RM_F32, "m3/h^2"));
    CHECK(at(&m, "cov.flow.temp", 115, RM_F32, "m3/h"));
    CHECK(at(&m, "cov.temp.temp", 117, RM_F32, ""));
    CHECK(find(&m, "cov.flow.level") == NULL); /* upper triangle only */

    CHECK(at(&m, "link.plc.connected", 119, RM_U16, ""));
    static const char *const link_fields[] = {"requests", "responses", "timeouts",
                                              "exceptions", "bad_data", "reconnects",
                                              "samples", "dropped", "skipped", "exchanges",
                                              "exchange_mean_us", "exchange_max_us"};
    for (unsigned f = 0; f < 12; f++) {
        char name[64];
        snprintf(name, sizeof name, "link.plc.%s", link_fields[f]);
        CHECK(at(&m, name, 120 + 2 * f, RM_U32, ""));
    }
    CHECK(at(&m, "trailer.block", 144, RM_U32, NULL));

    /* no gaps, no overlaps, every entry described */
    unsigned next = 0;
    for (uint32_t i = 0; i < m.n_entries; i++) {
        CHECK(m.entries[i].address == next);
        CHECK(m.entries[i].description && m.entries[i].description[0]);
        next += m.entries[i].registers;
    }
    CHECK(next == m.n_regs);
    regmap_free(&m);
}

static void test_sizes(void)
{
    char err[256];
    regmap m;
    fkfd_config *cfg = make_config(0, 0, WORD_ABCD);
    CHECK(cfg);
    int rc = regmap_build(&m, cfg, err, sizeof err);
    CHECK(rc == 0 && m.n_regs == 43 + 25 + 2); /* header, its one link, trailer */
    regmap_free(&m);

    /* the largest configuration fits: 43 + 256 + 26624 + 4160 + 64 x 25 +
     * 2 (links edited after the parse: the same one 64 times) */
    cfg = make_config(CFG_MAX_STATES, CFG_MAX_SENSORS, WORD_DCBA);
    CHECK(cfg);
    for (uint32_t i = 1; i < CFG_MAX_LINKS; i++) {
        cfg->links[i] = cfg->links[0];
        snprintf(cfg->links[i].name, sizeof cfg->links[i].name, "l%u", (unsigned)i);
    }
    cfg->n_links = CFG_MAX_LINKS;
    rc = regmap_build(&m, cfg, err, sizeof err);
    CHECK(rc == 0 && m.n_regs == 32685);
    CHECK(find(&m, "trailer.block") && find(&m, "trailer.block")->address == 32683);
    CHECK(find(&m, "link.l63.skipped") && find(&m, "link.l63.skipped")->address == 32675);
    cfg->n_links = CFG_MAX_LINKS + 1; /* beyond what the config holds */
    regmap_free(&m);
    err[0] = '\0';
    CHECK(regmap_build(&m, cfg, err, sizeof err) == -1 && strstr(err, "links"));
    regmap_free(&m);
}

static void test_limit(void)
{
    char err[256] = "";
    regmap m;
    /* The config's maxima cannot reach 65536 registers (see test_sizes),
     * so the counts alone go beyond: the check must come before any
     * array is read.  43 + 1000 + 26624 + 62750 + 25 + 2 = 90444. */
    fkfd_config *cfg = make_config(64, CFG_MAX_SENSORS, WORD_ABCD);
    CHECK(cfg);
    /* Counts edited after the parse, here and below: no configuration
     * has more than CFG_MAX_STATES states or CFG_MAX_SENSORS sensors. */
    cfg->n_states = 250;
    int rc = regmap_build(&m, cfg, err, sizeof err);
    CHECK(rc == -1);
    CHECK(strstr(err, "65536") && strstr(err, "90444"));
    CHECK(m.entries == NULL);
    regmap_free(&m); /* harmless after a failure */

    /* within 65536 but beyond what the config struct holds */
    cfg->n_states = 100;
    cfg->n_sensors = 10;
    err[0] = '\0';
    CHECK(regmap_build(&m, cfg, err, sizeof err) == -1 && err[0]);

    cfg->n_states = 1;
    cfg->n_sensors = 1;
    /* Edited after the parse, which knows only the four word orders: the
     * map refuses any other (the section, cast from the parsed config). */
    ((cfg_modbus_server *)mbs_config_of(cfg))->word_order = (enum word_order)7;
    err[0] = '\0';
    CHECK(regmap_build(&m, cfg, err, sizeof err) == -1 && err[0]);
}

/* A snapshot with every value distinct and known. */
static void fill_snapshot(fkfd_snapshot *s)
{
    s->block = 0x112345678ull; /* the register holds it mod 2^32 */
    s->wall_time = 1700000000.678;
    s->status = 3;
    s->rows_used = 70000; /* saturates */
    s->rows_rejected = 2;
    s->rows_skipped = 1;
    s->chi2 = 12.5;
    s->block_errors = 0x100000007ull; /* mod 2^32 too */
    s->error = -6;
    s->late_samples = 0x100000011ull; /* counters mod 2^32 */
    s->queue_drops = 0x12;
    s->overflow_samples = 0x13;
    s->clock_steps = 2;
    s->n_links = 1;
    s->links[0] = (link_stats){.requests = 21, .responses = 22, .timeouts = 23,
                               .exceptions = 24, .bad_data = 25, .reconnects = 26,
                               .samples = 0x10000001Bull, .dropped = 28, .skipped = 29,
                               .exchanges = 30, .exchange_sum_ns = 30 * 31000,
                               .exchange_max_ns = 32999, .connected = 1};
    for (uint32_t i = 0; i < s->n_states; i++) {
        s->s[i] = 1.0 + i;
        s->s_sd[i] = 0.5 + i;
        for (uint32_t q = 0; q < s->n_states; q++)
            /* lower triangle poisoned: only the upper one may be served */
            s->cov_s[i * s->n_states + q] = q >= i ? 100.0 + 10 * i + q : -999.0;
    }
    for (uint32_t j = 0; j < s->n_sensors; j++) {
        snap_sensor *o = &s->sensors[j];
        double b = 1000 * (j + 1);
        o->corrected = b + 1;
        o->corrected_sd = b + 2;
        o->raw = b + 3;
        o->bias = b + 4;
        o->bias_sd = b + 5;
        o->drift = b + 6;
        o->drift_sd = b + 7;
        o->gain = b + 8;
        o->gain_sd = b + 9;
        o->w = -(b + 10);
        o->rows = 7 + j;
        o->reconciled = b + 11;
        o->reconciled_sd = b + 12;
    }
    s->sensors[0].status = SENSOR_STALE | SENSOR_NO_DATA | SENSOR_SUBSTITUTED;
    s->sensors[1].status = SENSOR_OUT_OF_RANGE;
    s->sensors[1].w = 1e40; /* beyond float: +inf */
    s->sensors[0].drift = NAN;
}

static void check_encoding(enum word_order wo)
{
    fkfd_config *cfg = make_config(3, 2, wo);
    CHECK(cfg);
    regmap m;
    char err[256];
    int rc = regmap_build(&m, cfg, err, sizeof err);
    CHECK(rc == 0);
    fkfd_snapshot *s = snap_alloc(3, 2);
    uint16_t *r = malloc(m.n_regs * sizeof *r);
    if (!s || !r) {
        snap_free(s);
        free(r);
    }
    CHECK(s && r);
    fill_snapshot(s);
    memset(r, 0xAB, m.n_regs * sizeof *r); /* every register must be written */
    regmap_encode(&m, s, r, m.n_regs);
    const int abcd = wo == WORD_ABCD;

    /* header, register by register; 32-bit words written out by hand */
    CHECK(r[0] == 0x464B);
    CHECK(r[1] == 4);
    CHECK(r[2] == (abcd ? 0x1234 : 0x5678) && r[3] == (abcd ? 0x5678 : 0x1234));
    /* 1700000000 = 0x6553F100 */
    CHECK(r[4] == (abcd ? 0x6553 : 0xF100) && r[5] == (abcd ? 0xF100 : 0x6553));
    CHECK(r[6] == 678);
    CHECK(r[7] == 3);
    CHECK(r[8] == 3 && r[9] == 2);
    CHECK(r[10] == 65535 && r[11] == 2 && r[12] == 1);
    CHECK(r[13] == (1 | 4 | 16)); /* stale, out of range and substituted, not faulty */
    /* 12.5f = 0x41480000 */
    CHECK(r[14] == (abcd ? 0x4148 : 0x0000) && r[15] == (abcd ? 0x0000 : 0x4148));
    CHECK(r[16] == (abcd ? 0 : 7) && r[17] == (abcd ? 7 : 0));
    CHECK(r[18] == 6);
    /* the server's counters are the server's (regmap_encode_server): 0 */
    for (unsigned a = 19; a < 34; a++)
        CHECK(r[a] == 0);
    CHECK(r[34] == 1); /* links */
    CHECK(r[35] == (abcd ? 0 : 0x11) && r[36] == (abcd ? 0x11 : 0));
    CHECK(words_get_u32(r + 37, wo) == 0x12 && words_get_u32(r + 39, wo) == 0x13);
    CHECK(words_get_u32(r + 41, wo) == 2);
    /* state.level 1.0f = 0x3F800000, state.level.sd 0.5f = 0x3F000000 */
    CHECK(r[43] == (abcd ? 0x3F80 : 0) && r[44] == (abcd ? 0 : 0x3F80));
    CHECK(r[45] == (abcd ? 0x3F00 : 0) && r[46] == (abcd ? 0 : 0x3F00));
    for (unsigned i = 0; i < 3; i++) {
        CHECK(words_get_f32(r + 43 + 4 * i, wo) == (float)(1.0 + i));
        CHECK(words_get_f32(r + 45 + 4 * i, wo) == (float)(0.5 + i));
    }
    for (unsigned j = 0; j < 2; j++) {
        const uint16_t *b = r + 55 + 26 * j;
        for (unsigned f = 0; f < 10; f++) {
            float want = (float)(1000.0 * (j + 1) + f + 1);
            float got = words_get_f32(b + 2 * f, wo);
            if (j == 0 && f == 5)
                CHECK(isnan(got));
            else if (j == 1 && f == 9)
                CHECK(isinf(got) && got > 0);
            else if (f == 9)
                CHECK(got == -want);
            else
                CHECK(got == want);
        }
        CHECK(b[20] == (j == 0 ? (SENSOR_STALE | SENSOR_NO_DATA | SENSOR_SUBSTITUTED)
                               : SENSOR_OUT_OF_RANGE));
        CHECK(b[21] == 7 + j);
        CHECK(words_get_f32(b + 22, wo) == (float)(1000.0 * (j + 1) + 11));
        CHECK(words_get_f32(b + 24, wo) == (float)(1000.0 * (j + 1) + 12));
    }
    /* sensor.LT101.corrected 1001.0f = 0x447A4000 */
    CHECK(r[55] == (abcd ? 0x447A : 0x4000) && r[56] == (abcd ? 0x4000 : 0x447A));
    unsigned a = 107;
    for (unsigned i = 0; i < 3; i++)
        for (unsigned q = i; q < 3; q++, a += 2)
            CHECK(words_get_f32(r + a, wo) == (float)(100 + 10 * i + q));
    CHECK(a == 119);
    /* the link: connected, then its counters mod 2^32 */
    CHECK(r[119] == 1);
    for (unsigned f = 0; f < 12; f++) /* exchanges 30, mean 31 us, max 32 us */
        CHECK(words_get_u32(r + 120 + 2 * f, wo) == 21 + f);
    CHECK(r[144] == r[2] && r[145] == r[3]);
    /* a snapshot without links (replay): the link's registers 0 */
    s->n_links = 0;
    regmap_encode(&m, s, r, m.n_regs);
    CHECK(r[34] == 1 && r[119] == 0 && words_get_u32(r + 132, wo) == 0);
    s->n_links = 1;

    /* a block the core refused: status 4, flag bit 3, no error when fine */
    s->status = SNAP_STATUS_FAILED;
    regmap_encode(&m, s, r, m.n_regs);
    CHECK(r[7] == 4 && r[13] == (1 | 4 | 8 | 16) && r[18] == 6);
    s->status = 3;
    s->error = 0;
    regmap_encode(&m, s, r, m.n_regs);
    CHECK(r[13] == (1 | 4 | 16) && r[18] == 0);

    /* the server's counters: into the registers of a read that has them */
    server_stats st = {.clients = 70000, .accepted = 0x100000002ull, .refused = 3,
                       .timed_out = 4, .evicted = 5, .bad_frames = 6, .wrong_unit = 7,
                       .exceptions = 8, .requests = 99};
    uint16_t h[43];
    memset(h, 0xAB, sizeof h);
    regmap_encode_server(&m, &st, 0, 43, h);
    CHECK(h[0] == 0xABAB && h[18] == 0xABAB && h[34] == 0xABAB && h[42] == 0xABAB);
    CHECK(h[19] == 65535); /* clients saturate */
    CHECK(words_get_u32(h + 20, wo) == 2); /* mod 2^32 */
    for (unsigned i = 0; i < 6; i++)
        CHECK(words_get_u32(h + 22 + 2 * i, wo) == 3 + i);
    /* a read that starts in the middle of one: its part only */
    memset(h, 0xAB, sizeof h);
    regmap_encode_server(&m, &st, 23, 2, h);
    CHECK(h[0] == (abcd ? 3 : 0) && h[1] == (abcd ? 0 : 4) && h[2] == 0xABAB);
    memset(h, 0xAB, sizeof h);
    regmap_encode_server(&m, &st, 43, 6, h); /* past the header: nothing */
    for (unsigned i = 0; i < 6; i++)
        CHECK(h[i] == 0xABAB);

    /* no wall-clock time (replay) and rounding up into the next second */
    s->wall_time = 0;
    regmap_encode(&m, s, r, m.n_regs);
    CHECK(r[4] == 0 && r[5] == 0 && r[6] == 0);
    s->wall_time = 1700000000.9996;
    regmap_encode(&m, s, r, m.n_regs);
    CHECK(words_get_u32(r + 4, wo) == 1700000001u && r[6] == 0);
    s->wall_time = NAN;
    regmap_encode(&m, s, r, m.n_regs);
    CHECK(words_get_u32(r + 4, wo) == 0 && r[6] == 0);

    /* a smaller image gets the entries that fit, nothing past its end */
    memset(r, 0xAB, m.n_regs * sizeof *r);
    regmap_encode(&m, s, r, 44); /* chi2 (14, 15) fits, state.level (43, 44) not */
    CHECK(r[0] == 0x464B && words_get_f32(r + 14, wo) == 12.5f);
    CHECK(r[43] == 0xABAB && r[44] == 0xABAB);
    snap_free(s);
    free(r);
    regmap_free(&m);
}

static void test_encode_abcd(void)
{
    check_encoding(WORD_ABCD);
}

static void test_encode_cdab(void)
{
    check_encoding(WORD_CDAB);
}

/* Split one CSV line (RFC 4180 quoting) into at most max fields. */
static int csv_split(const char *line, char fields[][256], int max)
{
    int n = 0;
    const char *p = line;
    for (;;) {
        if (n == max)
            return -1;
        char *o = fields[n];
        size_t len = 0;
        if (*p == '"') {
            p++;
            for (; *p; p++) {
                if (*p == '"') {
                    if (p[1] == '"')
                        p++;
                    else {
                        p++;
                        break;
                    }
                }
                if (len < 255)
                    o[len++] = *p;
            }
        } else {
            for (; *p && *p != ',' && *p != '\n'; p++)
                if (len < 255)
                    o[len++] = *p;
        }
        o[len] = '\0';
        n++;
        if (*p != ',')
            return n;
        p++;
    }
}

static void test_csv(void)
{
    fkfd_config *cfg = make_config(3, 2, WORD_ABCD);
    CHECK(cfg);
    /* a name that needs quoting, quotes doubled (edited after the parse,
     * whose sensor names are identifiers) */
    snprintf(cfg->sensors[1].name, CFG_NAME_MAX, "odd,\"name\"");
    regmap m;
    char err[256];
    int rc = regmap_build(&m, cfg, err, sizeof err);
    CHECK(rc == 0);

    char *buf = NULL;
    size_t size = 0;
    FILE *f = open_memstream(&buf, &size);
    CHECK(f);
    regmap_print_csv(&m, f);
    fclose(f);

    const char *header = "address,registers,type,name,unit,description\n";
    CHECK(strncmp(buf, header, strlen(header)) == 0);
    unsigned lines = 0;
    for (const char *p = buf; *p; p++)
        lines += *p == '\n';
    CHECK(lines == m.n_entries + 1);

    const char *line = strchr(buf, '\n') + 1;
    int quoted_seen = 0;
    for (uint32_t i = 0; i < m.n_entries; i++) {
        const rm_entry *e = &m.entries[i];
        char fields[8][256];
        int n = csv_split(line, fields, 8);
        CHECK(n == 6);
        CHECK((unsigned)atoi(fields[0]) == e->address);
        CHECK((unsigned)atoi(fields[1]) == e->registers);
        const char *type = e->type == RM_U16 ? "uint16" : e->type == RM_U32 ? "uint32" : "float32";
        CHECK(strcmp(fields[2], type) == 0);
        CHECK(strcmp(fields[3], e->name) == 0);
        CHECK(strcmp(fields[4], e->unit) == 0);
        CHECK(strcmp(fields[5], e->description) == 0);
        quoted_seen += line[strlen(fields[0]) + strlen(fields[1]) + strlen(fields[2]) + 3] == '"';
        line = strchr(line, '\n') + 1;
    }
    CHECK(quoted_seen == 14); /* the odd sensor's fourteen names */
    CHECK(strstr(buf, "\n55,2,float32,sensor.LT101.corrected,m,"));
    CHECK(strstr(buf, "\n119,1,uint16,link.plc.connected,,\"1 while the link is up"));
    CHECK(strstr(buf, "\n77,2,float32,sensor.LT101.reconciled,m,\"what it should read"));
    CHECK(strstr(buf, "\"sensor.odd,\"\"name\"\".corrected\""));
    /* the status description has commas: quoted */
    CHECK(strstr(buf, "\n7,1,uint16,status,,\"block status: 0 ok, 1 degraded"));
    free(buf);
    regmap_free(&m);
}

/* --- the snapshot the blocks are published in --- */

static void test_snapshot_basics(void)
{
    snap_pub *p = snap_create(2, 3);
    CHECK(p);
    fkfd_snapshot *c = snap_alloc(2, 3);
    CHECK(c);
    c->block = 77;
    c->s[1] = 1;
    CHECK(snap_copy(p, c) == 0); /* nothing published yet: an empty block */
    CHECK(c->block == 0 && c->s[1] == 0);
    CHECK(snap_wait(p, 0, 0) == 0);

    fkfd_snapshot *b = snap_back(p);
    CHECK(b && b->n_states == 2 && b->n_sensors == 3);
    b->block = 1;
    b->s[1] = 4.5;
    b->cov_s[3] = 7;
    b->sensors[2].bias = -3;
    b->late_samples = 11;
    snap_publish(p);
    CHECK(snap_copy(p, c) == 1 && c->block == 1 && c->s[1] == 4.5);

    /* the next back buffer starts as a copy of the block just published */
    fkfd_snapshot *b2 = snap_back(p);
    CHECK(b2 != b);
    CHECK(b2->block == 1 && b2->s[1] == 4.5 && b2->cov_s[3] == 7 && b2->late_samples == 11);
    CHECK(b2->sensors[2].bias == -3);
    b2->block = 2;
    b2->s[0] = 9;
    /* filling the back buffer does not show until published */
    CHECK(snap_copy(p, c) == 1 && c->block == 1 && c->s[0] == 0);
    snap_publish(p);
    CHECK(snap_wait(p, 1, 1000) == 2);

    CHECK(snap_copy(p, c) == 2);
    CHECK(c->block == 2 && c->s[0] == 9 && c->s[1] == 4.5 && c->sensors[2].bias == -3);
    CHECK(c->s != b2->s && c->sensors != b2->sensors); /* its own arrays */
    snap_free(c);

    CHECK(snap_memory(2, 3) > 2 * (3 * sizeof(snap_sensor)));
    CHECK(snap_memory(64, 1024) < 2 * 1024 * 1024);
    CHECK(snap_memory(UINT32_MAX, UINT32_MAX) == SIZE_MAX);
    snap_destroy(p);
}

static void test_snapshot_wait_timeout(void)
{
    snap_pub *p = snap_create(1, 1);
    CHECK(p);
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    CHECK(snap_wait(p, 0, 150) == 0);
    clock_gettime(CLOCK_MONOTONIC, &t1);
    double dt = (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec);
    CHECK(dt >= 0.14 && dt < 2.0);
    snap_destroy(p);
}

static void *late_publisher(void *arg)
{
    struct timespec pause = {0, 50000000};
    nanosleep(&pause, NULL);
    snap_back(arg)->block = 1;
    snap_publish(arg);
    return NULL;
}

static void test_snapshot_wait_wakes_on_publish(void)
{
    snap_pub *p = snap_create(1, 1);
    CHECK(p);
    pthread_t t;
    CHECK(pthread_create(&t, NULL, late_publisher, p) == 0);
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    uint64_t got = snap_wait(p, 0, 10000);
    clock_gettime(CLOCK_MONOTONIC, &t1);
    pthread_join(t, NULL);
    double dt = (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec);
    CHECK(got == 1);
    CHECK(dt >= 0.04 && dt < 5.0); /* woken by the publish, not the timeout */
    CHECK(snap_wait(p, 1, 10) == 1); /* nothing newer: the timeout */
    snap_destroy(p);
}

/* A writer publishing blocks whose every value holds the block number
 * while a reader copies the whole snapshot: each copy is one block. */
#define MIX_SENSORS 400
typedef struct {
    snap_pub *p;
    atomic_int done;
} mix_ctx;

static void *mix_writer(void *arg)
{
    mix_ctx *m = arg;
    for (uint64_t blk = 1; blk <= 3000; blk++) {
        fkfd_snapshot *b = snap_back(m->p);
        b->block = blk;
        b->s[0] = (double)blk;
        for (int j = 0; j < MIX_SENSORS; j++)
            b->sensors[j].bias = (double)blk;
        snap_publish(m->p);
        /* give the reader time to see many blocks, not just the last */
        struct timespec pause = {0, 20000};
        nanosleep(&pause, NULL);
    }
    atomic_store(&m->done, 1);
    return NULL;
}

static void test_snapshot_one_block_per_read(void)
{
    mix_ctx m = {snap_create(1, MIX_SENSORS), 0};
    fkfd_snapshot *c = snap_alloc(1, MIX_SENSORS);
    CHECK(m.p && c);
    pthread_t t;
    CHECK(pthread_create(&t, NULL, mix_writer, &m) == 0);
    int mixed = 0, reads = 0, distinct = 0;
    uint64_t last = 0;
    while (!atomic_load(&m.done) && reads < 200000) {
        uint64_t blk = snap_copy(m.p, c);
        reads++;
        if (blk != last)
            distinct++;
        last = blk;
        int bad = c->block != blk || c->s[0] != (double)blk;
        for (int j = 0; j < MIX_SENSORS && !bad; j++)
            bad = c->sensors[j].bias != (double)blk;
        mixed += bad;
    }
    pthread_join(t, NULL);
    CHECK(mixed == 0);
    CHECK(distinct > 10);
    CHECK(snap_wait(m.p, 0, 0) == 3000);
    snap_free(c);
    snap_destroy(m.p);
}

/* --- the server's register image --- */

/* A block whose every float in the map is `v`, block counter `blk`. */
static void fill_all(fkfd_snapshot *s, uint64_t blk, double v)
{
    s->block = blk;
    s->chi2 = v;
    for (uint32_t i = 0; i < s->n_states; i++) {
        s->s[i] = s->s_sd[i] = v;
        for (uint32_t q = 0; q < s->n_states; q++)
            s->cov_s[i * s->n_states + q] = v;
    }
    for (uint32_t j = 0; j < s->n_sensors; j++) {
        snap_sensor *o = &s->sensors[j];
        o->corrected = o->corrected_sd = o->raw = o->bias = o->bias_sd = v;
        o->drift = o->drift_sd = o->gain = o->gain_sd = o->w = v;
        o->reconciled = o->reconciled_sd = v;
        o->rows = (uint32_t)blk;
    }
}

static void test_image_basics(void)
{
    fkfd_config *cfg = make_config(3, 2, WORD_ABCD);
    CHECK(cfg);
    regmap m;
    char err[256];
    int rc = regmap_build(&m, cfg, err, sizeof err);
    CHECK(rc == 0 && m.n_regs == 146);
    mbs_image *img = mbs_image_create(&m);
    fkfd_snapshot *s = snap_alloc(3, 2);
    CHECK(img && s && mbs_image_regs(img) == 146);

    /* before the first block: busy, and nothing written */
    uint16_t out[150];
    uint64_t blk = 77;
    memset(out, 0xFF, sizeof out);
    CHECK(mbs_image_read(img, 0, 146, out, &blk) == MBS_IMAGE_BUSY);
    CHECK(blk == 77 && out[0] == 0xFFFF && out[145] == 0xFFFF);

    /* one block: what regmap_encode makes of it, register by register */
    uint16_t want[146];
    fill_snapshot(s);
    regmap_encode(&m, s, want, 146);
    mbs_image_publish(img, s);
    CHECK(mbs_image_read(img, 0, 146, out, &blk) == 0 && blk == s->block);
    CHECK(memcmp(out, want, sizeof want) == 0);
    CHECK(mbs_image_read(img, 55, 3, out, &blk) == 0);
    CHECK(out[0] == want[55] && out[1] == want[56] && out[2] == want[57]);
    /* beyond the image: zeros, never past the array */
    CHECK(mbs_image_read(img, 144, 4, out, &blk) == 0);
    CHECK(out[0] == want[144] && out[1] == want[145] && out[2] == 0 && out[3] == 0);
    CHECK(mbs_image_read(img, 70000, 2, out, &blk) == 0 && out[0] == 0 && out[1] == 0);

    /* the next block replaces it whole; the snapshot may change after */
    fill_all(s, 5, 2.5);
    mbs_image_publish(img, s);
    fill_all(s, 6, 3.5);
    CHECK(mbs_image_read(img, 0, 146, out, &blk) == 0 && blk == 5);
    CHECK(words_get_u32(out + 2, WORD_ABCD) == 5 && words_get_u32(out + 144, WORD_ABCD) == 5);
    CHECK(words_get_f32(out + 43, WORD_ABCD) == 2.5f && words_get_f32(out + 117, WORD_ABCD) == 2.5f);
    CHECK(out[8] == 3 && out[9] == 2);

    CHECK(mbs_image_memory(146) >= 2 * 146 * sizeof(uint16_t));
    CHECK(mbs_image_memory(65536) < 300 * 1024);
    snap_free(s);
    mbs_image_destroy(img);
    mbs_image_destroy(NULL); /* harmless */
    regmap_free(&m);
}

/* A writer publishing blocks whose every float holds the block number
 * while a reader reads the whole image: each read is one block, header
 * and trailer counter and every value alike. */
#define MIX_IMAGE_SENSORS 90 /* 43 + 4 + 90 x 26 + 2 + 25 + 2 = 2416 registers */
typedef struct {
    mbs_image *img;
    fkfd_snapshot *snap;
    atomic_int done;
} image_mix_ctx;

static void *image_mix_writer(void *arg)
{
    image_mix_ctx *m = arg;
    for (uint64_t blk = 1; blk <= 3000; blk++) {
        fill_all(m->snap, blk, (double)blk);
        mbs_image_publish(m->img, m->snap);
        struct timespec pause = {0, 20000};
        nanosleep(&pause, NULL);
    }
    atomic_store(&m->done, 1);
    return NULL;
}

static void test_image_one_block_per_read(void)
{
    fkfd_config *cfg = make_config(1, MIX_IMAGE_SENSORS, WORD_CDAB);
    CHECK(cfg);
    regmap m;
    char err[256];
    int rc = regmap_build(&m, cfg, err, sizeof err);
    CHECK(rc == 0 && m.n_regs == 2416);
    image_mix_ctx x = {mbs_image_create(&m), snap_alloc(1, MIX_IMAGE_SENSORS), 0};
    CHECK(x.img && x.snap);
    static uint16_t out[2416];
    pthread_t t;
    CHECK(pthread_create(&t, NULL, image_mix_writer, &x) == 0);
    int mixed = 0, reads = 0, distinct = 0, busy = 0;
    uint64_t last = 0;
    while (!atomic_load(&x.done) && reads < 200000) {
        uint64_t blk;
        if (mbs_image_read(x.img, 0, m.n_regs, out, &blk) != 0) {
            busy++;
            continue;
        }
        reads++;
        if (blk != last)
            distinct++;
        last = blk;
        int bad = words_get_u32(out + 2, WORD_CDAB) != blk ||
                  words_get_u32(out + 2414, WORD_CDAB) != blk;
        for (uint32_t i = 0; i < m.n_entries && !bad; i++) {
            const rm_entry *e = &m.entries[i];
            if (e->type == RM_F32)
                bad = words_get_f32(out + e->address, WORD_CDAB) != (float)blk;
            else if (e->field == RM_S_ROWS)
                bad = out[e->address] != (uint16_t)blk;
        }
        mixed += bad;
    }
    pthread_join(t, NULL);
    CHECK(mixed == 0);
    CHECK(distinct > 10);
    uint64_t blk;
    CHECK(mbs_image_read(x.img, 0, 1, out, &blk) == 0 && blk == 3000);
    snap_free(x.snap);
    mbs_image_destroy(x.img);
    regmap_free(&m);
}

int main(void)
{
    UNIT_RUN(test_layout);
    UNIT_RUN(test_sizes);
    UNIT_RUN(test_limit);
    UNIT_RUN(test_encode_abcd);
    UNIT_RUN(test_encode_cdab);
    UNIT_RUN(test_csv);
    UNIT_RUN(test_snapshot_basics);
    UNIT_RUN(test_snapshot_wait_timeout);
    UNIT_RUN(test_snapshot_wait_wakes_on_publish);
    UNIT_RUN(test_snapshot_one_block_per_read);
    UNIT_RUN(test_image_basics);
    UNIT_RUN(test_image_one_block_per_read);
    return unit_summary("test_regmap");
}
