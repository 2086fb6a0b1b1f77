/*
 * test_statefile.c - what fkfd learnt, on disk and back: the format
 * (round trip; truncated, corrupted, foreign, other version refused), the
 * atomic write that keeps the previous file, an estimator restored from
 * its own image (exactly: the same core checkpoint, the time base and
 * block counter continued, the states forecast over the time down), and
 * a changed configuration (unchanged sensors keep their calibration as
 * priors, new ones start from theirs, removed ones are dropped).
 */
#include "carry.h"
#include "estimator.h"
#include "snapshot.h"
#include "statefile.h"
#include "testplant.h"
#include "unit.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#define PLANT(extra_sensor)                                                                        \
    "block_period = 0.1;\n"                                                                        \
    "states = ( { name = \"level\"; initial_sigma = 10.0; process_noise = 0.01; } );\n"           \
    "links = ( { name = \"l\"; type = \"tcp\"; } );\n"                                             \
    "sensors = (\n"                                                                                \
    "  { name = \"REF\"; link = \"l\"; address = 0; sigma = 0.01; measures = { level = 1.0; };\n"  \
    "    reference = true; },\n"                                                                   \
    "  { name = \"B\"; link = \"l\"; address = 2; sigma = 0.02; measures = { level = 1.0; };\n"    \
    "    bias = 1.0; drift = 0.01; }" extra_sensor "\n"                                            \
    ");\n"

#define EXTRA ",\n  { name = \"C\"; link = \"l\"; address = 4; sigma = 0.05; measures = { level = 1.0; };\n" \
              "    bias = 2.0; }"

static fkfd_config a_cfg, b_cfg; /* large: not on the stack */

static int load(fkfd_config *dst, const char *text)
{
    const fkfd_config *c = tp_load("%s", text);
    if (!c)
        return -1;
    memcpy(dst, c, sizeof *dst);
    return 0;
}

/* blocks first.. of REF = level, B = level + 0.3, C = level - 0.2 (no
 * noise), level a ramp over the blocks; shift: the ramp's block of the
 * first (a restarted run's block 0 is the stopped run's next block) */
static void feed_from(estimator *e, const fkfd_config *cfg, int64_t first, int n,
                      fkfd_snapshot *snap, int64_t shift)
{
    fkfd_sample s[3];
    for (int64_t k = first; k < first + n; k++) {
        double level = 1.0 + 0.001 * (double)(k + shift);
        int64_t t = k * 100000000LL + 50000000LL;
        s[0] = (fkfd_sample){.t_ns = t, .sensor = 0, .value = level};
        s[1] = (fkfd_sample){.t_ns = t, .sensor = 1, .value = level + 0.3};
        s[2] = (fkfd_sample){.t_ns = t, .sensor = 2, .value = level - 0.2};
        asm_block b = {.index = k, .n = cfg->n_sensors < 3 ? 2 : 3, .samples = s};
        est_block(e, &b, 0, snap);
    }
}

static void feed(estimator *e, const fkfd_config *cfg, int64_t first, int n, fkfd_snapshot *snap)
{
    feed_from(e, cfg, first, n, snap, 0);
}

static void *save(const estimator *e, double drift, int64_t wall, size_t *len)
{
    *len = est_save_size(e);
    void *buf = malloc(*len);
    if (buf && est_save(e, drift, wall, buf, *len) != 0) {
        free(buf);
        return NULL;
    }
    return buf;
}

static void test_format_round_trip_and_refusals(void)
{
    CHECK(load(&a_cfg, PLANT("")) == 0);
    char err[256];
    estimator *e = est_create(&a_cfg, NULL, err, sizeof err);
    CHECK(e);
    fkfd_snapshot *snap = snap_alloc(a_cfg.n_states, a_cfg.n_sensors);
    feed(e, &a_cfg, 0, 50, snap);
    size_t len;
    unsigned char *buf = save(e, 5.0, 1000000000000LL, &len);
    CHECK(buf);
    sf_image img;
    CHECK(sf_parse(buf, len, &img, err, sizeof err) == 0);
    CHECK(img.h->n_states == 1 && img.h->n_sensors == 2 && img.h->blocks == 50);
    CHECK(img.h->drift_time == 5.0 && img.h->saved_wall_ns == 1000000000000LL);
    CHECK(img.h->model_fp == sf_model_fingerprint(&a_cfg));
    CHECK(strcmp(img.sensors[1].name, "B") == 0 && img.sensors[1].terms == (SF_BIAS | SF_DRIFT));
    /* what the snapshot served is what was saved */
    CHECK_CLOSE(img.sensors[1].c[0], snap->sensors[1].bias - snap->sensors[1].drift * 5.0, 1e-6);
    CHECK(strcmp(img.states[0].name, "level") == 0);
    CHECK_CLOSE(img.states[0].value, snap->s[0], 1e-12);

    CHECK(sf_parse(buf, len - 1, &img, err, sizeof err) == -1 && strstr(err, "truncated"));
    CHECK(sf_parse(buf, 10, &img, err, sizeof err) == -1 && strstr(err, "truncated"));
    buf[len / 2] ^= 0x20;
    CHECK(sf_parse(buf, len, &img, err, sizeof err) == -1 && strstr(err, "checksum"));
    buf[len / 2] ^= 0x20;
    buf[0] = 'X';
    CHECK(sf_parse(buf, len, &img, err, sizeof err) == -1 && strstr(err, "not an fkfd state"));
    buf[0] = 'F';
    uint32_t v = 99;
    memcpy(buf + 8, &v, sizeof v);
    CHECK(sf_parse(buf, len, &img, err, sizeof err) == -1 && strstr(err, "version 99"));
    free(buf);
    snap_free(snap);
    est_destroy(e);
}

static void test_write_keeps_the_previous(void)
{
    char dir[] = "/tmp/fkfd-state-XXXXXX", path[96], err[256];
    CHECK(mkdtemp(dir));
    CHECK(sf_write(dir, "first", 5, 1, err, sizeof err) == 0);
    CHECK(sf_write(dir, "second!", 7, 1, err, sizeof err) == 0);
    void *buf;
    size_t len;
    snprintf(path, sizeof path, "%s/%s", dir, SF_NAME);
    CHECK(sf_read(path, 1 << 20, &buf, &len, err, sizeof err) == 0);
    CHECK(len == 7 && memcmp(buf, "second!", 7) == 0);
    free(buf);
    snprintf(path, sizeof path, "%s/%s", dir, SF_PREV_NAME);
    CHECK(sf_read(path, 1 << 20, &buf, &len, err, sizeof err) == 0);
    CHECK(len == 5 && memcmp(buf, "first", 5) == 0);
    free(buf);
    /* a newest file that is not good is replaced, and .prev stays */
    CHECK(sf_write(dir, "third", 5, 0, err, sizeof err) == 0);
    CHECK(sf_read(path, 1 << 20, &buf, &len, err, sizeof err) == 0);
    CHECK(len == 5 && memcmp(buf, "first", 5) == 0);
    free(buf);
    unlink(path);
    snprintf(path, sizeof path, "%s/%s", dir, SF_NAME);
    CHECK(sf_read(path, 1 << 20, &buf, &len, err, sizeof err) == 0);
    CHECK(len == 5 && memcmp(buf, "third", 5) == 0);
    free(buf);
    unlink(path);
    /* no temporary file is left behind */
    CHECK(rmdir(dir) == 0);
    CHECK(sf_write("/nonexistent/dir", "x", 1, 1, err, sizeof err) == -1 &&
          strstr(err, "/nonexistent/dir/fkfd.state.tmp: cannot create"));
}

static void test_exact_restore_continues(void)
{
    CHECK(load(&a_cfg, PLANT("")) == 0);
    char err[256];
    estimator *e = est_create(&a_cfg, NULL, err, sizeof err);
    fkfd_snapshot *snap = snap_alloc(1, 2), *snap2 = snap_alloc(1, 2);
    CHECK(e && snap && snap2);
    feed(e, &a_cfg, 0, 80, snap);
    size_t len;
    void *buf = save(e, 8.0, 2000000000000LL, &len);
    CHECK(buf);
    sf_image img;
    CHECK(sf_parse(buf, len, &img, err, sizeof err) == 0);
    /* down for 30 s: 300 blocks */
    carry plan;
    CHECK(carry_plan(&a_cfg, &img, 2000000000000LL + 30000000000LL, 1, &plan, err,
                     sizeof err) == 0);
    CHECK(plan.exact && plan.kept == 2 && plan.start.gap_blocks == 300);
    CHECK_CLOSE(plan.start.time_base, 38.0, 1e-12);
    estimator *r = est_create(&a_cfg, &plan.start, err, sizeof err);
    if (!r)
        printf("    %s\n", err);
    CHECK(r);
    CHECK_CLOSE(est_time_base(r), 38.0, 1e-12);
    /* the same next block on both: the calibration is the restored one,
     * the state's sd grew over the gap (q^2 T per block) */
    feed(e, &a_cfg, 80, 1, snap);
    feed(r, &a_cfg, 0, 1, snap2);
    CHECK(snap2->block == snap->block);
    CHECK_CLOSE(snap2->sensors[1].drift, snap->sensors[1].drift, 1e-3);
    CHECK(snap2->sensors[1].bias_sd > 0 && snap2->sensors[1].bias_sd < 1.0);
    carry_free(&plan);
    free(buf);
    est_destroy(r);
    est_destroy(e);
    snap_free(snap);
    snap_free(snap2);
}

static void test_forecast_grows_the_states(void)
{
    CHECK(load(&a_cfg, PLANT("")) == 0);
    char err[256];
    estimator *e = est_create(&a_cfg, NULL, err, sizeof err);
    fkfd_snapshot *snap = snap_alloc(1, 2);
    feed(e, &a_cfg, 0, 40, snap);
    size_t len;
    void *buf = save(e, 4.0, 0, &len);
    sf_image img;
    CHECK(buf && sf_parse(buf, len, &img, err, sizeof err) == 0);
    const double sd_before = img.states[0].sd;
    carry plan;
    /* 10000 blocks of 0.1 s: variance + 10000 * 0.01^2 * 0.1 */
    CHECK(carry_plan(&a_cfg, &img, 1000000000000LL, 1, &plan, err, sizeof err) == 0);
    CHECK(plan.start.gap_blocks == 10000);
    estimator *r = est_create(&a_cfg, &plan.start, err, sizeof err);
    CHECK(r);
    size_t len2;
    void *buf2 = save(r, 1004.0, 1000000000000LL, &len2);
    sf_image img2;
    CHECK(buf2 && sf_parse(buf2, len2, &img2, err, sizeof err) == 0);
    CHECK_CLOSE(img2.states[0].sd * img2.states[0].sd,
                sd_before * sd_before + 10000 * 0.01 * 0.01 * 0.1, 1e-9);
    /* the calibration did not move over the gap */
    CHECK_CLOSE(img2.sensors[1].c[0], img.sensors[1].c[0], 1e-12);
    CHECK_CLOSE(img2.sensors[1].cov[0][0], img.sensors[1].cov[0][0], 1e-12);
    carry_free(&plan);
    free(buf);
    free(buf2);
    est_destroy(r);
    est_destroy(e);
    snap_free(snap);
}

static void test_changed_configuration_carries_by_sensor(void)
{
    CHECK(load(&a_cfg, PLANT("")) == 0);
    CHECK(load(&b_cfg, PLANT(EXTRA)) == 0);
    char err[256];
    estimator *e = est_create(&a_cfg, NULL, err, sizeof err);
    fkfd_snapshot *snap = snap_alloc(1, 2);
    feed(e, &a_cfg, 0, 60, snap);
    size_t len;
    void *buf = save(e, 6.0, 5000000000LL, &len);
    sf_image img;
    CHECK(buf && sf_parse(buf, len, &img, err, sizeof err) == 0);
    carry plan;
    CHECK(carry_plan(&b_cfg, &img, 5000000000LL, 1, &plan, err, sizeof err) == 0);
    CHECK(!plan.exact && plan.kept == 2 && plan.added == 1 && plan.removed == 0);
    const cfg_sensor *b = &b_cfg.sensors[1], *c = &b_cfg.sensors[2];
    /* B: its saved values and sds as the prior; C: its configured prior */
    CHECK_CLOSE(plan.start.c0[b->bias_col], img.sensors[1].c[0], 1e-15);
    CHECK_CLOSE(plan.start.c_sigma[b->bias_col], sqrt(img.sensors[1].cov[0][0]), 1e-15);
    CHECK_CLOSE(plan.start.c0[b->drift_col], img.sensors[1].c[1], 1e-15);
    CHECK(plan.start.c0[c->bias_col] == 0 && plan.start.c_sigma[c->bias_col] == 2.0);
    CHECK_CLOSE(plan.start.x0[0], img.states[0].value, 1e-15);
    estimator *r = est_create(&b_cfg, &plan.start, err, sizeof err);
    CHECK(r);
    fkfd_snapshot *s3 = snap_alloc(1, 3);
    feed(r, &b_cfg, 0, 1, s3);
    CHECK(s3->block == 61);
    CHECK(fabs(s3->sensors[1].bias - 0.3) < 0.05 && s3->sensors[1].bias_sd < 0.5);
    /* C has one block of data, B its 60 before the reload */
    CHECK(s3->sensors[2].bias_sd > 3 * s3->sensors[1].bias_sd);
    /* and back: a sensor removed is dropped */
    size_t len2;
    void *buf2 = save(r, 6.1, 5100000000LL, &len2);
    sf_image img2;
    CHECK(buf2 && sf_parse(buf2, len2, &img2, err, sizeof err) == 0);
    carry plan2;
    CHECK(carry_plan(&a_cfg, &img2, 5100000000LL, 1, &plan2, err, sizeof err) == 0);
    CHECK(!plan2.exact && plan2.kept == 2 && plan2.added == 0 && plan2.removed == 1);
    carry_free(&plan2);
    /* a kill -9 after that reload: the exact restore continues the filter
     * that stopped, on the prior it had (carried), with its block counter */
    carry plan3;
    CHECK(carry_plan(&b_cfg, &img2, 5100000000LL, 1, &plan3, err, sizeof err) == 0);
    CHECK(plan3.exact);
    estimator *r3 = est_create(&b_cfg, &plan3.start, err, sizeof err);
    CHECK(r3);
    fkfd_snapshot *s4 = snap_alloc(1, 3);
    feed(r, &b_cfg, 1, 1, s3);
    feed_from(r3, &b_cfg, 0, 1, s4, 1);
    CHECK(s4->block == s3->block && s3->block == 62);
    for (int i = 1; i < 3; i++) {
        CHECK_CLOSE(s4->sensors[i].bias, s3->sensors[i].bias, 1e-9);
        CHECK_CLOSE(s4->sensors[i].bias_sd, s3->sensors[i].bias_sd, 1e-9);
    }
    carry_free(&plan3);
    est_destroy(r3);
    snap_free(s4);
    carry_free(&plan);
    free(buf);
    free(buf2);
    est_destroy(r);
    est_destroy(e);
    snap_free(snap);
    snap_free(s3);
}

/* The core's checkpoint holds misclosure rings of readmit_blocks blocks,
 * with forgetting only: the fingerprint follows it there (another length
 * is a carry-over, not an exact restore), not with a moving window. */
static void test_fingerprint_follows_readmit_blocks(void)
{
    CHECK(load(&a_cfg, PLANT("")) == 0);
    CHECK(load(&b_cfg, PLANT("")) == 0);
    CHECK(a_cfg.window > 0 && a_cfg.readmit_blocks == 10);
    b_cfg.readmit_blocks = 20;
    CHECK(sf_model_fingerprint(&a_cfg) == sf_model_fingerprint(&b_cfg));
    a_cfg.window = b_cfg.window = 0;
    CHECK(sf_model_fingerprint(&a_cfg) != sf_model_fingerprint(&b_cfg));
    b_cfg.readmit_blocks = 10;
    CHECK(sf_model_fingerprint(&a_cfg) == sf_model_fingerprint(&b_cfg));
}

int main(void)
{
    UNIT_RUN(test_format_round_trip_and_refusals);
    UNIT_RUN(test_fingerprint_follows_readmit_blocks);
    UNIT_RUN(test_write_keeps_the_previous);
    UNIT_RUN(test_exact_restore_continues);
    UNIT_RUN(test_forecast_grows_the_states);
    UNIT_RUN(test_changed_configuration_carries_by_sensor);
    return unit_summary("test_statefile");
}
