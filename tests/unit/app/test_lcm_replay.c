/*
 * test_lcm_replay.c - `fkfd --replay` from an LCM log.
 *
 * A simulated live run (the daemon's order: samples as they arrive, then
 * bl_advance, one of them late) with the real block loop, a --record CSV
 * written the daemon's way (every closed block the loop hands out) and the
 * real publisher writing an LCM log through file://: the
 * replays of the CSV and of the log, and the live estimates, are the same
 * file byte for byte.  A log written by hand with lcm_eventlog (other
 * channels mixed in) replays like the CSV of its samples.  Broken logs:
 * unknown sensors, foreign or malformed payloads, blocks out of order are
 * errors naming the event; a log cut inside its last event replays what
 * is complete.
 */
#include "blockloop.h"
#include "csv_in.h"
#include "csv/csvio.h"
#include "lcmlog.h"
#include "lcmplant.h"
#include "lcm/lcmpub.h"
#include "replay.h"
#include "unit.h"

#include <lcm/eventlog.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#define T_NS 100000000LL /* the plant's block period */

static char dir[64];

static const char *file_in(const char *name)
{
    static char paths[8][128];
    static int next;
    char *p = paths[next++ % 8];
    snprintf(p, sizeof paths[0], "%s/%s", dir, name);
    return p;
}

static char *slurp(const char *path, size_t *len)
{
    FILE *f = fopen(path, "rb");
    if (!f)
        return NULL;
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    char *buf = malloc((size_t)n + 1);
    if (buf && fread(buf, 1, (size_t)n, f) != (size_t)n) {
        free(buf);
        buf = NULL;
    }
    fclose(f);
    if (buf)
        buf[n] = 0;
    *len = (size_t)n;
    return buf;
}

/* Same bytes; else the first line that differs is printed. */
static int same_file(const char *a, const char *b)
{
    size_t la, lb;
    char *x = slurp(a, &la), *y = slurp(b, &lb);
    int same = x && y && la == lb && memcmp(x, y, la) == 0;
    if (!same && x && y) {
        size_t i = 0, line = 1;
        while (i < la && i < lb && x[i] == y[i])
            line += x[i++] == '\n';
        printf("    %s and %s differ at line %zu\n", a, b, line);
    }
    free(x);
    free(y);
    return same;
}

static int lines(const char *path)
{
    size_t n;
    char *x = slurp(path, &n);
    int l = 0;
    for (size_t i = 0; x && i < n; i++)
        l += x[i] == '\n';
    free(x);
    return l;
}

/* ---- the simulated plant ---- */

typedef struct arrival {
    fkfd_sample s;
    int64_t at_ns; /* when the estimator sees it */
} arrival;

static uint64_t rng = 88172645463325252ULL;
static double noise(void)
{
    /* xorshift, then a sum of uniforms: deterministic, roughly normal */
    double sum = 0;
    for (int i = 0; i < 4; i++) {
        rng ^= rng << 13, rng ^= rng >> 7, rng ^= rng << 17;
        sum += (double)(rng >> 11) / 9007199254740992.0 - 0.5;
    }
    return sum;
}

/* Samples of `blocks` blocks in arrival order: links a (L0, T0) once and
 * b (L1, T1) twice per block; T0 once out of range, L1 once NaN, one L0
 * sample delivered 0.5 s late, and L1 silent in block 80. */
static int plant(arrival *out, int blocks)
{
    int n = 0;
    for (int k = 0; k < blocks; k++) {
        int64_t t0 = k * T_NS;
        double t = k * 0.1, level = 2 + 0.3 * sin(t / 3), temp = 60 + 2 * cos(t / 5);
        struct { int64_t dt; uint32_t sensor; double v; } r[6] = {
            {10000000, 0, level + 0.01 * noise()},
            {12000000, 2, k == 50 ? 150.0 : temp + 0.1 * noise()},
            {20000000, 1, k == 60 ? NAN : level + 0.2 + 0.001 * t + 0.02 * noise()},
            {21000000, 3, temp * 1.02 + 3 + 0.2 * noise()},
            {70000000, 1, level + 0.2 + 0.001 * t + 0.02 * noise()},
            {71000000, 3, temp * 1.02 + 3 + 0.2 * noise()},
        };
        for (int j = 0; j < 6; j++) {
            if (k == 80 && r[j].sensor == 1)
                continue;
            arrival *a = &out[n++];
            a->s = (fkfd_sample){.t_ns = t0 + r[j].dt, .sensor = r[j].sensor, .value = r[j].v};
            a->at_ns = a->s.t_ns + 3000000 + (k == 10 && j == 0 ? 500000000 : 0);
        }
    }
    /* in arrival order (stable: equal times keep their order) */
    for (int i = 1; i < n; i++)
        for (int j = i; j > 0 && out[j - 1].at_ns > out[j].at_ns; j--) {
            arrival x = out[j];
            out[j] = out[j - 1];
            out[j - 1] = x;
        }
    return n;
}

/* ---- the live run: block loop -> estimates CSV and the LCM publisher ---- */

typedef struct live_out {
    const fkfd_config *cfg;
    fkfd_snapshot *snap;
    FILE *f;
    lp_publisher *lp;
    int dropped;
    FILE *rec;
} live_out;

static fkfd_snapshot *live_begin(void *ctx)
{
    return ((live_out *)ctx)->snap;
}

static void live_publish(void *ctx, fkfd_snapshot *snap, const asm_block *b)
{
    live_out *o = ctx;
    csv_write_estimates(o->f, o->cfg, snap, NULL);
    o->dropped += lp_publish(o->lp, snap, b->samples, b->n) != 0;
}

/* the daemon's --record */
static void live_closed(void *ctx, const asm_block *b)
{
    live_out *o = ctx;
    csv_write_samples(o->rec, o->cfg, b->samples, b->n);
    fflush(o->rec);
}

static void test_log_replays_as_live_and_as_csv(void)
{
    char group[256], err[512];
    const char *log = file_in("live.lcmlog"), *record = file_in("record.csv");
    const char *live = file_in("live.csv"), *from_csv = file_in("from_csv.csv");
    const char *from_log = file_in("from_log.csv");
    snprintf(group, sizeof group,
             "enabled = true; url = \"file://%s?mode=w\"; publish_samples = true; "
             "queue_blocks = 4096;",
             log);
    const fkfd_config *cfg = lcmplant_config(group);
    CHECK(cfg);
    enum { BLOCKS = 200 };
    static arrival a[BLOCKS * 6];
    int n = plant(a, BLOCKS);

    live_out o = {cfg, snap_alloc(cfg->n_states, cfg->n_sensors), fopen(live, "w"), NULL, 0,
                  fopen(record, "w")};
    CHECK(o.snap && o.f && o.rec);
    csv_write_samples_header(o.rec);
    o.lp = lp_create(cfg, NULL, NULL, err, sizeof err);
    CHECK(o.lp);
    bl_output out = {.begin = live_begin, .publish = live_publish, .closed = live_closed, .ctx = &o};
    block_loop *bl = bl_create(cfg, NULL, out, err, sizeof err);
    CHECK(bl);
    csv_write_estimates_header(o.f, cfg, NULL);
    /* the estimator thread's loop: wake every 50 ms, take what arrived,
     * close what is due; stop after the last block closed */
    const int64_t grace = llround(cfg->grace * 1e9), end = BLOCKS * T_NS + grace + 10000000;
    int i = 0;
    for (int64_t now = 50000000; now <= end; now += 50000000) {
        double wall = 1.7e9 + now * 1e-9;
        for (; i < n && a[i].at_ns <= now; i++)
            bl_add(bl, &a[i].s, wall);
        bl_advance(bl, now, wall);
    }
    if (end % 50000000) /* the last wake */
        bl_advance(bl, end, 1.7e9 + end * 1e-9);
    bl_counters c;
    bl_counters_get(bl, &c);
    bl_destroy(bl);
    fclose(o.rec);
    fclose(o.f);
    lp_destroy(o.lp);
    snap_free(o.snap);
    CHECK(i == n && c.blocks == BLOCKS && c.late == 1 && o.dropped == 0);

    CHECK(ll_is_log(log) && !ll_is_log(record) && !ll_is_log(file_in("nonexistent")));
    CHECK(replay_run(cfg, record, from_csv, err, sizeof err) == 0);
    int rc = replay_run(cfg, log, from_log, err, sizeof err);
    if (rc)
        printf("    %s\n", err);
    CHECK(rc == 0);
    CHECK(lines(live) == BLOCKS + 1);
    CHECK(same_file(from_csv, from_log));
    CHECK(same_file(live, from_log));

    /* sample by sample, the log holds exactly the record */
    ll_reader *lr = ll_open(log, cfg, err, sizeof err);
    FILE *fr = fopen(record, "r");
    csv_in_reader rd;
    CHECK(lr && fr && csv_in_open(&rd, fr, record, cfg, err, sizeof err) == 0);
    fkfd_sample x, y;
    int gx, gy, count = 0, equal = 1;
    while ((gx = ll_next(lr, &x, err, sizeof err)) == 1 &&
           (gy = csv_in_next(&rd, &y, err, sizeof err)) == 1) {
        equal &= x.t_ns == y.t_ns && x.sensor == y.sensor &&
                 memcmp(&x.value, &y.value, sizeof x.value) == 0;
        count++;
    }
    CHECK(gx == 0 && csv_in_next(&rd, &y, err, sizeof err) == 0);
    CHECK(equal && count == n - 1); /* all but the late one */
    ll_counts lc;
    ll_counts_get(lr, &lc);
    CHECK(lc.events == 3 * BLOCKS && lc.sample_events == BLOCKS && lc.ignored == 2 * BLOCKS);
    CHECK(lc.samples == (uint64_t)n - 1 && lc.first_block == 0 && lc.missing_blocks == 0);
    CHECK(!lc.truncated);
    ll_close(lr);
    fclose(fr);
}

/* ---- logs written by hand ---- */

static int put(lcm_eventlog_t *log, const char *channel, const void *data, int len)
{
    lcm_eventlog_event_t ev = {0};
    ev.timestamp = 1700000000000000LL;
    ev.channellen = (int32_t)strlen(channel);
    ev.datalen = len;
    ev.channel = (char *)channel;
    ev.data = (void *)data;
    return lcm_eventlog_write_event(log, &ev);
}

/* The samples of block k of the hand-made log, as fkf.samples_t encoded
 * by the generated code alone (not by lcmmsg.c). */
static int encode_block(uint8_t *buf, int size, int64_t k, const char *bad_name)
{
    static char *names[4] = {"L0", "L1", "T0", "T1_with_a_name_as_long_as_names_get_xxxxxxxxxx"};
    int64_t t[4];
    double v[4] = {2.0 + k * 0.001, 2.3 - k * 0.002, 61.0 + 0.01 * k, 65.1 - 0.005 * k};
    char *s[4];
    for (int i = 0; i < 4; i++) {
        t[i] = k * T_NS + (i + 1) * 10000000;
        s[i] = names[i];
    }
    if (bad_name)
        s[1] = (char *)bad_name;
    fkf_samples_t m = {.utime = 0, .block_index = k, .n = 4, .t_ns = t, .sensor = s, .value = v};
    return fkf_samples_t_encode(buf, 0, size, &m);
}

static void csv_block(FILE *f, const fkfd_config *cfg, int64_t k)
{
    uint8_t buf[1024];
    fkf_samples_t m;
    int len = encode_block(buf, sizeof buf, k, NULL);
    if (fkf_samples_t_decode(buf, 0, len, &m) != len)
        return;
    for (int i = 0; i < m.n; i++) {
        fkfd_sample s = {.t_ns = m.t_ns[i],
                         .sensor = (uint32_t)config_sensor_index(cfg, m.sensor[i]),
                         .value = m.value[i]};
        csv_write_sample(f, cfg, &s);
    }
    fkf_samples_t_decode_cleanup(&m);
}

static void test_hand_written_log_replays_as_csv(void)
{
    char err[512];
    const fkfd_config *cfg = lcmplant_config("publish_samples = true;");
    const char *log = file_in("hand.lcmlog"), *csv = file_in("hand.csv");
    const char *o1 = file_in("hand_log.csv"), *o2 = file_in("hand_csv.csv");
    CHECK(cfg);
    lcm_eventlog_t *l = lcm_eventlog_create(log, "w");
    FILE *f = fopen(csv, "w");
    CHECK(l && f);
    csv_write_samples_header(f);
    uint8_t buf[1024];
    static const uint8_t junk[5] = {1, 2, 3, 4, 5};
    CHECK(put(l, "SOMETHING_ELSE", junk, sizeof junk) == 0);
    for (int64_t k = 0; k < 60; k++) {
        int len = encode_block(buf, sizeof buf, k, NULL);
        CHECK(len > 0 && put(l, "FKF_SAMPLES", buf, len) == 0);
        CHECK(put(l, "FKF_ESTIMATE", junk, sizeof junk) == 0); /* not decoded: ignored */
        csv_block(f, cfg, k);
    }
    lcm_eventlog_destroy(l);
    fclose(f);
    CHECK(replay_run(cfg, csv, o2, err, sizeof err) == 0);
    int rc = replay_run(cfg, log, o1, err, sizeof err);
    if (rc)
        printf("    %s\n", err);
    CHECK(rc == 0 && lines(o1) == 61 && same_file(o1, o2));
}

/* A log of blocks 0..n-1 with one event changed by `edit` (NULL: none);
 * returns replay_run's result, err holds its message. */
typedef int (*edit_fn)(int64_t k, uint8_t *buf, int len, int64_t *block);
static int replay_edited(const fkfd_config *cfg, const char *name, int n, edit_fn edit,
                         char *err, size_t err_size)
{
    const char *log = file_in(name);
    lcm_eventlog_t *l = lcm_eventlog_create(log, "w");
    if (!l)
        return -2;
    uint8_t buf[1024];
    for (int64_t k = 0; k < n; k++) {
        int len = encode_block(buf, sizeof buf - 64, k, NULL);
        int64_t block = k;
        if (edit)
            len = edit(k, buf, len, &block);
        if (block != k)
            len = encode_block(buf, sizeof buf, block, NULL);
        put(l, "FKF_SAMPLES", buf, len);
    }
    lcm_eventlog_destroy(l);
    err[0] = 0;
    return replay_run(cfg, log, file_in("edited.csv"), err, err_size);
}

static int unknown_name(int64_t k, uint8_t *buf, int len, int64_t *block)
{
    (void)block;
    return k == 2 ? encode_block(buf, 1024, k, "NOPE\n") : len;
}
static int foreign(int64_t k, uint8_t *buf, int len, int64_t *block)
{
    (void)block;
    if (k == 1)
        buf[3] ^= 0x40; /* the fingerprint of another type */
    return len;
}
static int huge_count(int64_t k, uint8_t *buf, int len, int64_t *block)
{
    (void)block;
    if (k == 0)
        buf[24] = 0x00, buf[25] = 0x0f, buf[26] = 0x42, buf[27] = 0x40; /* 1000000 */
    return len;
}
static int unterminated(int64_t k, uint8_t *buf, int len, int64_t *block)
{
    (void)block;
    /* the first name "L0": length 3 at 28 + 4 * 8, its NUL at + 4 + 2 */
    if (k == 3)
        buf[28 + 32 + 4 + 2] = 'x';
    return len;
}
static int trailing(int64_t k, uint8_t *buf, int len, int64_t *block)
{
    (void)block;
    if (k == 4)
        buf[len++] = 0;
    return len;
}
static int backwards(int64_t k, uint8_t *buf, int len, int64_t *block)
{
    (void)buf;
    if (k == 6)
        *block = 3;
    return len;
}
static void put_be64(uint8_t *p, int64_t v)
{
    for (int i = 0; i < 8; i++)
        p[i] = (uint8_t)((uint64_t)v >> (56 - 8 * i));
}
static int flipped_time(int64_t k, uint8_t *buf, int len, int64_t *block)
{
    (void)block;
    if (k == 5)
        buf[28 + 8] ^= 0x01; /* t_ns[1], its top byte */
    return len;
}
static int unordered(int64_t k, uint8_t *buf, int len, int64_t *block)
{
    (void)block;
    if (k == 2) /* t_ns[1] after t_ns[2], both in the block */
        put_be64(buf + 28 + 8, 2 * T_NS + 35000000);
    return len;
}
static int gap(int64_t k, uint8_t *buf, int len, int64_t *block)
{
    (void)buf;
    if (k >= 5)
        *block = k + 2; /* blocks 5 and 6 never logged */
    return len;
}

static void test_broken_logs(void)
{
    char err[512], want[512];
    const fkfd_config *cfg = lcmplant_config("publish_samples = true;");
    CHECK(cfg);
#define EXPECT_REPLAY_ERR(name, edit, text)                                                        \
    do {                                                                                           \
        int rc_ = replay_edited(cfg, name, 10, edit, err, sizeof err);                             \
        snprintf(want, sizeof want, "%s: %s", file_in(name), text);                                \
        if (rc_ != -1 || strcmp(err, want) != 0)                                                   \
            printf("    rc %d\n    got:  %s\n    want: %s\n", rc_, err, want);                     \
        CHECK(rc_ == -1 && strcmp(err, want) == 0);                                                \
    } while (0)
    /* every event of these logs takes 28 + 11 + 164 = 203 bytes up to the
     * edited one */
    EXPECT_REPLAY_ERR("unknown.lcmlog", unknown_name,
                      "event 2 at byte offset 406: unknown sensor \"NOPE?\"");
    EXPECT_REPLAY_ERR("foreign.lcmlog", foreign,
                      "event 1 at byte offset 203 on FKF_SAMPLES: not an fkf.samples_t of this "
                      "lcm/fkf.lcm (fingerprint)");
    EXPECT_REPLAY_ERR("huge.lcmlog", huge_count,
                      "event 0 at byte offset 0 on FKF_SAMPLES: sample count 1000000 does not fit "
                      "its 164 bytes");
    EXPECT_REPLAY_ERR("unterminated.lcmlog", unterminated,
                      "event 3 at byte offset 609 on FKF_SAMPLES: sensor name 0 malformed");
    EXPECT_REPLAY_ERR("trailing.lcmlog", trailing,
                      "event 4 at byte offset 812 on FKF_SAMPLES: 33 bytes where 4 values belong");
    EXPECT_REPLAY_ERR("backwards.lcmlog", backwards,
                      "event 6 at byte offset 1218: block 3 after block 5 (two fkfd runs in one "
                      "log? replay one run at a time)");
    /* one flipped byte in a time (the top one of sample 1 of block 5):
     * refused where it is, not replayed as a jump of 2^56 ns */
    EXPECT_REPLAY_ERR("flipped_time.lcmlog", flipped_time,
                      "event 5 at byte offset 1015 on FKF_SAMPLES: sample 1 at 72057594.557927936 s "
                      "is not in block 5 ([0.500000000, 0.600000000) s): a damaged event, or a "
                      "log of another block_period");
    EXPECT_REPLAY_ERR("unordered.lcmlog", unordered,
                      "event 2 at byte offset 406 on FKF_SAMPLES: sample 2 at 0.230000000 s before "
                      "the one at 0.235000000 s");
    /* a gap is not an error (the replay warns): blocks 5 and 6 are empty */
    CHECK(replay_edited(cfg, "gap.lcmlog", 10, gap, err, sizeof err) == 0);
    CHECK(lines(file_in("edited.csv")) == 13);
    CHECK(replay_edited(cfg, "fine.lcmlog", 10, NULL, err, sizeof err) == 0);
    CHECK(lines(file_in("edited.csv")) == 11);
#undef EXPECT_REPLAY_ERR
}

/* ---- damaged event headers (defect: a data length of 0x7fffffff went to
 * liblcm, which crashed) ---- */

enum { EV = 28 + 11 + 164 }; /* one event of encode_block on FKF_SAMPLES */

static int write_file(const char *path, const void *buf, size_t len)
{
    FILE *f = fopen(path, "wb");
    int ok = f && fwrite(buf, 1, len, f) == len;
    if (f && fclose(f) != 0)
        ok = 0;
    return ok ? 0 : -1;
}

static void set_be32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)(v >> 24), p[1] = (uint8_t)(v >> 16), p[2] = (uint8_t)(v >> 8), p[3] = (uint8_t)v;
}

typedef struct damage {
    const char *what;
    int event;                 /* which one (0..9) */
    int at;                    /* header byte offset in it */
    uint32_t value;            /* written there, big-endian */
    int skipped;               /* 1: the event is skipped; 0: kept */
} damage;

static void test_damaged_headers(void)
{
    char err[512];
    const fkfd_config *cfg = lcmplant_config("publish_samples = true;");
    CHECK(cfg);
    char good[128], bad[128]; /* file_in's buffers are reused */
    snprintf(good, sizeof good, "%s", file_in("fine.lcmlog"));
    snprintf(bad, sizeof bad, "%s", file_in("damaged.lcmlog"));
    CHECK(replay_edited(cfg, "fine.lcmlog", 10, NULL, err, sizeof err) == 0);
    size_t len;
    uint8_t *orig = (uint8_t *)slurp(good, &len), *buf = malloc(len);
    CHECK(orig && buf && len == 10 * EV);

    /* what the replay of blocks 0..9 without block 3 gives */
    FILE *f = fopen(file_in("damaged.csv"), "w");
    CHECK(f);
    csv_write_samples_header(f);
    for (int64_t k = 0; k < 10; k++)
        if (k != 3)
            csv_block(f, cfg, k);
    fclose(f);
    CHECK(replay_run(cfg, file_in("damaged.csv"), file_in("damaged_ref.csv"), err, sizeof err) ==
          0);

    static const damage cases[] = {
        {"data length 0x7fffffff", 3, 24, 0x7fffffffu, 1},
        {"data length negative", 3, 24, 0x80000000u, 1},
        {"data length one short", 3, 24, 163, 1},
        {"data length one long", 3, 24, 165, 1},
        {"no sync word", 3, 0, 0xEDA1DA00u, 1},
        {"channel length 0", 3, 20, 0, 1},
        {"channel length 0x7fffffff", 3, 20, 0x7fffffffu, 1},
        {"event number negative", 3, 4, 0x80000000u, 1},
        {"timestamp negative", 3, 12, 0xff000000u, 1},
        {"event number out of sequence", 3, 8, 77, 0},
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        const damage *d = &cases[i];
        memcpy(buf, orig, len);
        set_be32(buf + d->event * EV + d->at, d->value);
        CHECK(write_file(bad, buf, len) == 0);
        int rc = replay_run(cfg, bad, file_in("edited.csv"), err, sizeof err);
        if (rc)
            printf("    %s: %s\n", d->what, err);
        CHECK(rc == 0);
        ll_reader *lr = ll_open(bad, cfg, err, sizeof err);
        CHECK(lr);
        fkfd_sample x;
        int got, n = 0;
        while ((got = ll_next(lr, &x, err, sizeof err)) == 1)
            n++;
        ll_counts c;
        ll_counts_get(lr, &c);
        ll_close(lr);
        if (got != 0 || n != (d->skipped ? 36 : 40) || c.damaged != (uint64_t)d->skipped ||
            c.missing_blocks != (uint64_t)d->skipped || c.truncated)
            printf("    %s: got %d, %d samples, %llu damaged, %llu missing, truncated %d\n",
                   d->what, got, n, (unsigned long long)c.damaged,
                   (unsigned long long)c.missing_blocks, c.truncated);
        CHECK(got == 0 && n == (d->skipped ? 36 : 40) && !c.truncated);
        CHECK(c.damaged == (uint64_t)d->skipped && c.missing_blocks == (uint64_t)d->skipped);
        CHECK((c.renumbered > 0) == !d->skipped);
        if (d->skipped)
            CHECK(same_file(file_in("edited.csv"), file_in("damaged_ref.csv")));
        else
            CHECK(lines(file_in("edited.csv")) == 11);
    }

    /* the last event's data length past the end, nothing after it: the
     * logger stopped while writing; what is complete is replayed */
    memcpy(buf, orig, len);
    set_be32(buf + 9 * EV + 24, 0x7fffffffu);
    CHECK(write_file(file_in("huge_last.lcmlog"), buf, len) == 0);
    ll_reader *lr = ll_open(file_in("huge_last.lcmlog"), cfg, err, sizeof err);
    CHECK(lr);
    fkfd_sample x;
    int got, n = 0;
    while ((got = ll_next(lr, &x, err, sizeof err)) == 1)
        n++;
    ll_counts c;
    ll_counts_get(lr, &c);
    ll_close(lr);
    CHECK(got == 0 && n == 36 && c.truncated && c.damaged == 0 && c.sample_events == 9);

    /* from memory, as a fuzz target reads: the same samples */
    FILE *m = fmemopen(orig, len, "rb");
    CHECK(m);
    lr = ll_open_stream(m, "mem", cfg, err, sizeof err);
    CHECK(lr);
    n = 0;
    while ((got = ll_next(lr, &x, err, sizeof err)) == 1)
        n++;
    ll_close(lr);
    fclose(m);
    CHECK(got == 0 && n == 40);
    free(orig);
    free(buf);
}

/* A logger killed while writing leaves half an event: what is complete is
 * replayed, as the CSV of those samples would be. */
static void test_truncated_log(void)
{
    char err[512];
    const fkfd_config *cfg = lcmplant_config("publish_samples = true;");
    const char *log = file_in("cut.lcmlog"), *csv = file_in("cut.csv");
    CHECK(cfg);
    lcm_eventlog_t *l = lcm_eventlog_create(log, "w");
    FILE *f = fopen(csv, "w");
    CHECK(l && f);
    csv_write_samples_header(f);
    uint8_t buf[1024];
    for (int64_t k = 0; k < 8; k++) {
        int len = encode_block(buf, sizeof buf, k, NULL);
        put(l, "FKF_SAMPLES", buf, len);
        if (k < 7)
            csv_block(f, cfg, k);
    }
    lcm_eventlog_destroy(l);
    fclose(f);
    size_t size;
    free(slurp(log, &size));
    CHECK(truncate(log, (off_t)size - 40) == 0);
    ll_reader *lr = ll_open(log, cfg, err, sizeof err);
    CHECK(lr);
    fkfd_sample s;
    int got, samples = 0;
    while ((got = ll_next(lr, &s, err, sizeof err)) == 1)
        samples++;
    ll_counts c;
    ll_counts_get(lr, &c);
    ll_close(lr);
    CHECK(got == 0 && samples == 28 && c.truncated && c.sample_events == 7);
    CHECK(replay_run(cfg, log, file_in("cut_log.csv"), err, sizeof err) == 0);
    CHECK(replay_run(cfg, csv, file_in("cut_csv.csv"), err, sizeof err) == 0);
    CHECK(same_file(file_in("cut_log.csv"), file_in("cut_csv.csv")));
}

static void remove_dir(void)
{
    static const char *const files[] = {
        "live.lcmlog", "record.csv",     "live.csv",       "from_csv.csv",  "from_log.csv",
        "hand.lcmlog", "hand.csv",       "hand_log.csv",   "hand_csv.csv",  "edited.csv",
        "unknown.lcmlog", "foreign.lcmlog", "huge.lcmlog", "unterminated.lcmlog",
        "trailing.lcmlog", "backwards.lcmlog", "gap.lcmlog", "fine.lcmlog", "cut.lcmlog",
        "flipped_time.lcmlog", "unordered.lcmlog", "damaged.lcmlog", "damaged.csv",
        "damaged_ref.csv", "huge_last.lcmlog", "mem.lcmlog",
        "cut.csv",     "cut_log.csv",    "cut_csv.csv"};
    for (size_t i = 0; i < sizeof files / sizeof files[0]; i++)
        unlink(file_in(files[i]));
    rmdir(dir);
}

int main(void)
{
    const char *d = lcmplant_tmpdir();
    if (!d)
        return 1;
    snprintf(dir, sizeof dir, "%s", d);
    UNIT_RUN(test_log_replays_as_live_and_as_csv);
    UNIT_RUN(test_hand_written_log_replays_as_csv);
    UNIT_RUN(test_broken_logs);
    UNIT_RUN(test_truncated_log);
    UNIT_RUN(test_damaged_headers);
    remove_dir();
    return unit_summary("test_lcm_replay");
}
