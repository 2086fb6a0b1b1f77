/*
 * test_terms.c - the terms builder (terms.h): a sensor's row of F with its
 * own terms and its common factors' (an offset, a product with a state,
 * a product with another sensor's h), the "offset now" without the shares
 * that scale with a state, F c and F S F' against sums written out here;
 * and the estimator's use of it: a member's corrected value subtracts
 * its common factors' share, with a row and without one; a restart keeps
 * the factors (the same model) or starts them from their configured
 * prior (a changed one).
 */
#include "carry.h"
#include "estimator.h"
#include "snapshot.h"
#include "terms.h"
#include "testplant.h"
#include "unit.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define PLANT                                                                                      \
    "block_period = 0.1;\n"                                                                        \
    "calibration = { snoop_threshold = 0.0; };\n"                                                  \
    "states = ( { name = \"x\"; initial_sigma = 10.0; process_noise = 0.01; },\n"                 \
    "           { name = \"T\"; initial = 20.0; initial_sigma = 10.0; process_noise = 0.5; } );\n" \
    "links = ( { name = \"l\"; type = \"tcp\"; } );\n"                                             \
    "sensors = (\n"                                                                                \
    "  { name = \"REF\"; link = \"l\"; address = 0; sigma = 0.01; measures = { x = 1.0; };\n"      \
    "    reference = true; },\n"                                                                   \
    "  { name = \"TA\"; link = \"l\"; address = 2; sigma = 0.01; measures = { T = 1.0; };\n"       \
    "    reference = true; },\n"                                                                   \
    "  { name = \"PT1\"; link = \"l\"; address = 4; sigma = 0.01; measures = { x = 1.0; };\n"      \
    "    bias = 1.0; drift = 0.01; gain = 0.01; },\n"                                              \
    "  { name = \"PT2\"; link = \"l\"; address = 6; sigma = 0.01;\n"                               \
    "    measures = { x = 2.0; T = 0.5; }; }\n"                                                    \
    ");\n"                                                                                         \
    "common = (\n"                                                                                 \
    "  { name = \"leg\"; sensors = [\"PT1\", \"PT2\"]; sigma = 0.5; },\n"                          \
    "  { name = \"k\"; sensors = [\"PT1\"]; times = \"T\"; sigma = 0.05; },\n"                     \
    "  { name = \"q\"; sensors = [\"PT1\"]; times = \"PT2\"; sigma = 0.05; }\n"                    \
    ");\n"

static fkfd_config cfg; /* large: not on the stack */

static int load(void)
{
    const fkfd_config *c = tp_load("%s", PLANT);
    if (!c)
        return -1;
    memcpy(&cfg, c, sizeof cfg);
    return 0;
}

static void test_rows(void)
{
    CHECK(load() == 0);
    const cfg_sensor *ref = &cfg.sensors[0], *pt1 = &cfg.sensors[2], *pt2 = &cfg.sensors[3];
    fkf_term t[TERMS_MAX];
    CHECK(terms_of(&cfg, ref, 5.0, t) == 0);
    /* PT1: bias, drift, gain of its own (columns 0..2), then leg (3), k
     * (4) and q (5) in the order of the common list */
    CHECK(cfg.n_cal == 6 && terms_max(&cfg) == 6);
    CHECK(terms_of(&cfg, pt1, 5.0, t) == 6);
    CHECK(t[0].col == 0 && t[0].kind == FKF_TERM_LINEAR && t[0].coef == 1);
    CHECK(t[1].col == 1 && t[1].kind == FKF_TERM_LINEAR && t[1].coef == 5.0);
    CHECK(t[2].col == 2 && t[2].kind == FKF_TERM_GAIN && t[2].coef == 1);
    CHECK(t[3].col == 3 && t[3].kind == FKF_TERM_LINEAR && t[3].coef == 1);
    CHECK(t[4].col == 4 && t[4].kind == FKF_TERM_PRODUCT && t[4].coef == 1);
    CHECK(t[4].g && t[4].g[0] == 0 && t[4].g[1] == 1);
    /* q multiplies PT2's quantity: PT2's h */
    CHECK(t[5].col == 5 && t[5].kind == FKF_TERM_PRODUCT && t[5].g[0] == 2.0 &&
          t[5].g[1] == 0.5);
    /* PT2: only the leg */
    CHECK(terms_of(&cfg, pt2, 5.0, t) == 1 && t[0].col == 3 && t[0].kind == FKF_TERM_LINEAR);

    /* the value each multiplies */
    const double st[2] = {3.0, 20.0};
    terms_of(&cfg, pt1, 5.0, t);
    CHECK(terms_value(&t[0], pt1->h, st, 2) == 0);
    CHECK(terms_value(&t[2], pt1->h, st, 2) == 3.0);
    CHECK(terms_value(&t[4], pt1->h, st, 2) == 20.0);
    CHECK(terms_value(&t[5], pt1->h, st, 2) == 2.0 * 3.0 + 0.5 * 20.0);

    /* a plant without common factors keeps 3 (the core's checkpoint) */
    CHECK(terms_max(tp_load("states = ( { name = \"x\"; } );\n"
                            "links = ( { name = \"l\"; type = \"tcp\"; } );\n"
                            "sensors = ( { name = \"A\"; link = \"l\"; address = 0; sigma = 1;\n"
                            "  measures = { x = 1; }; bias = 1; } );\n")) == 3);
}

/* F c and F S F' against the sums written out */
static void test_apply(void)
{
    CHECK(load() == 0);
    const cfg_sensor *pt1 = &cfg.sensors[2];
    const double c[6] = {0.1, 0.002, 0.01, 0.4, 0.03, -0.02};
    double cov[36];
    for (int i = 0; i < 6; i++)
        for (int j = 0; j < 6; j++)
            cov[i * 6 + j] = i == j ? 0.01 * (i + 1) : 0.001 / (1 + i + j);
    const double st[2] = {3.0, 20.0}, t = 5.0;
    const double F[6] = {1, t, 3.0, 1, 20.0, 2.0 * 3.0 + 0.5 * 20.0};
    double want = 0, want_var = 0;
    for (int i = 0; i < 6; i++) {
        want += F[i] * c[i];
        for (int j = 0; j < 6; j++)
            want_var += F[i] * F[j] * cov[i * 6 + j];
    }
    double Fc, FSF;
    terms_apply(&cfg, pt1, t, st, c, cov, 6, &Fc, &FSF);
    CHECK(fabs(Fc - want) < 1e-12 && fabs(FSF - want_var) < 1e-12);
    /* offset now: bias + drift t + leg, none of what scales with a state */
    const double F0[6] = {1, t, 0, 1, 0, 0};
    want = want_var = 0;
    for (int i = 0; i < 6; i++) {
        want += F0[i] * c[i];
        for (int j = 0; j < 6; j++)
            want_var += F0[i] * F0[j] * cov[i * 6 + j];
    }
    terms_apply(&cfg, pt1, t, NULL, c, cov, 6, &Fc, &FSF);
    CHECK(fabs(Fc - want) < 1e-12 && fabs(FSF - want_var) < 1e-12);
}

/* The estimator: PT2 = 2 x + 0.5 T + leg; the corrected value is raw - F
 * c with the leg's share, in a block with its row and in one without. */
static const char *leg_plant =
    "block_period = 0.1;\n"
    "calibration = { snoop_threshold = 0.0; };\n"
    "states = ( { name = \"x\"; initial_sigma = 10.0; process_noise = 0.01; } );\n"
    "links = ( { name = \"l\"; type = \"tcp\"; } );\n"
    "sensors = (\n"
    "  { name = \"REF\"; link = \"l\"; address = 0; sigma = 0.01; measures = { x = 1.0; };\n"
    "    reference = true; },\n"
    "  { name = \"PT1\"; link = \"l\"; address = 2; sigma = 0.01; measures = { x = 1.0; };\n"
    "    stale_after = 10; %s },\n"
    "  { name = \"PT2\"; link = \"l\"; address = 4; sigma = 0.01; measures = { x = 1.0; };\n"
    "    stale_after = 10; }\n"
    ");\n"
    "common = ( { name = \"leg\"; sensors = [\"PT1\", \"PT2\"]; sigma = 0.25; } );\n";

/* blocks first..first+n-1: REF = x, PT1 = PT2 = x + 0.4 (no noise); the
 * members only if members */
static void feed_leg(estimator *e, int64_t first, int n, fkfd_snapshot *snap, int members)
{
    for (int64_t k = first; k < first + n; k++) {
        double x = 1.0 + 0.01 * (double)k;
        int64_t t = k * 100000000LL + 50000000LL;
        fkfd_sample s[3] = {{.t_ns = t, .sensor = 0, .value = x},
                            {.t_ns = t, .sensor = 1, .value = x + 0.4},
                            {.t_ns = t, .sensor = 2, .value = x + 0.4}};
        asm_block b = {.index = k, .samples = s, .n = members ? 3 : 1};
        CHECK(est_block(e, &b, 0, snap) == 0);
    }
}

/* An estimator of leg_plant (PT1's extra keys) started from a saved
 * image; NULL with the reason printed. */
static estimator *restarted(const char *extra, void *buf, size_t len, int *exact)
{
    char err[256];
    const fkfd_config *c = tp_load(leg_plant, extra);
    if (!c)
        return NULL;
    memcpy(&cfg, c, sizeof cfg);
    sf_image img;
    carry plan;
    if (sf_parse(buf, len, &img, err, sizeof err) != 0 ||
        carry_plan(&cfg, &img, 0, 1, &plan, err, sizeof err) != 0) {
        printf("    %s\n", err);
        return NULL;
    }
    *exact = plan.exact;
    estimator *r = est_create(&cfg, &plan.start, err, sizeof err);
    if (!r)
        printf("    %s\n", err);
    carry_free(&plan);
    return r;
}

static void test_restart(void)
{
    const fkfd_config *c = tp_load(leg_plant, "");
    CHECK(c);
    memcpy(&cfg, c, sizeof cfg);
    char err[256];
    estimator *e = est_create(&cfg, NULL, err, sizeof err);
    fkfd_snapshot *snap = snap_alloc(1, 3), *snap2 = snap_alloc(1, 3);
    CHECK(e && snap && snap2);
    feed_leg(e, 0, 30, snap, 1);
    CHECK(fabs(snap->common[0] - 0.4) < 1e-3);
    size_t len = est_save_size(e);
    void *buf = malloc(len);
    CHECK(buf && est_save(e, 3.0, 0, buf, len) == 0);

    /* the same model: the checkpoint as it is, the leg where it was */
    int exact = 0;
    estimator *r = restarted("", buf, len, &exact);
    CHECK(r && exact);
    feed_leg(e, 30, 1, snap, 1);
    feed_leg(r, 30, 1, snap2, 1);
    CHECK(fabs(snap2->common[0] - snap->common[0]) < 1e-9);
    CHECK(fabs(snap2->common_sd[0] - snap->common_sd[0]) < 1e-9);
    est_destroy(r);

    /* a changed model (PT1 has a bias now): the leg starts from its
     * configured prior, 0 +- 0.25 (not the unused column's 1), seen
     * through a block without the members' rows */
    r = restarted("bias = 0.5;", buf, len, &exact);
    CHECK(r && !exact);
    feed_leg(r, 30, 1, snap2, 0);
    CHECK(snap2->common[0] == 0 && fabs(snap2->common_sd[0] - 0.25) < 1e-12);
    est_destroy(r);
    free(buf);
    est_destroy(e);
    snap_free(snap);
    snap_free(snap2);
}

/* A walking common factor: without its members' rows its variance grows
 * by walk^2 T per block from the prior (the core's random walk). */
static void test_walk(void)
{
    static const char *plant =
        "block_period = 0.1;\n"
        "calibration = { window = 0; forgetting = 1.0; };\n"
        "states = ( { name = \"x\"; initial_sigma = 10.0; process_noise = 0.01; } );\n"
        "links = ( { name = \"l\"; type = \"tcp\"; } );\n"
        "sensors = (\n"
        "  { name = \"REF\"; link = \"l\"; address = 0; sigma = 0.01; measures = { x = 1.0; };\n"
        "    reference = true; },\n"
        "  { name = \"PT1\"; link = \"l\"; address = 2; sigma = 0.01; measures = { x = 1.0; }; },\n"
        "  { name = \"PT2\"; link = \"l\"; address = 4; sigma = 0.01; measures = { x = 1.0; }; }\n"
        ");\n"
        "common = ( { name = \"leg\"; sensors = [\"PT1\", \"PT2\"]; sigma = 0.25; "
        "walk = 0.1; } );\n";
    const fkfd_config *c = tp_load("%s", plant);
    CHECK(c);
    memcpy(&cfg, c, sizeof cfg);
    char err[256];
    estimator *e = est_create(&cfg, NULL, err, sizeof err);
    fkfd_snapshot *snap = snap_alloc(1, 3);
    CHECK(e && snap);
    feed_leg(e, 0, 10, snap, 0);
    const double want = 0.25 * 0.25 + 10 * 0.1 * 0.1 * 0.1;
    CHECK(fabs(snap->common_sd[0] * snap->common_sd[0] - want) < 1e-12);
    est_destroy(e);
    snap_free(snap);
}

static void test_corrected_subtracts_common(void)
{
    static const char *plant =
        "block_period = 0.1;\n"
        "calibration = { snoop_threshold = 0.0; };\n"
        "states = ( { name = \"x\"; initial_sigma = 10.0; process_noise = 0.01; } );\n"
        "links = ( { name = \"l\"; type = \"tcp\"; } );\n"
        "sensors = (\n"
        "  { name = \"REF\"; link = \"l\"; address = 0; sigma = 0.01; measures = { x = 1.0; };\n"
        "    reference = true; },\n"
        "  { name = \"PT1\"; link = \"l\"; address = 2; sigma = 0.01; measures = { x = 1.0; };\n"
        "    stale_after = 10; },\n"
        "  { name = \"PT2\"; link = \"l\"; address = 4; sigma = 0.01; measures = { x = 1.0; };\n"
        "    stale_after = 10; }\n"
        ");\n"
        "common = ( { name = \"leg\"; sensors = [\"PT1\", \"PT2\"]; sigma = 1.0; } );\n";
    const fkfd_config *c = tp_load("%s", plant);
    CHECK(c);
    memcpy(&cfg, c, sizeof cfg);
    char err[256];
    estimator *e = est_create(&cfg, NULL, err, sizeof err);
    CHECK(e);
    fkfd_snapshot *snap = snap_alloc(cfg.n_states, cfg.n_sensors);
    CHECK(snap);
    const double leg = 0.4;
    for (int64_t k = 0; k < 20; k++) {
        double x = 1.0 + 0.01 * (double)k;
        int64_t t = k * 100000000LL + 50000000LL;
        fkfd_sample s[3] = {{.t_ns = t, .sensor = 0, .value = x},
                            {.t_ns = t, .sensor = 1, .value = x + leg},
                            {.t_ns = t, .sensor = 2, .value = x + leg}};
        /* the last block: PT2 has no row */
        asm_block b = {.index = k, .samples = s, .n = k == 19 ? 2 : 3};
        CHECK(est_block(e, &b, 0, snap) == 0);
    }
    CHECK(snap->n_common == 1);
    CHECK(fabs(snap->common[0] - leg) < 1e-3 && snap->common_sd[0] < 0.01);
    const double x = 1.19;
    /* PT1 with a row, PT2 from its last value: both corrected by the leg */
    CHECK(fabs(snap->sensors[1].corrected - x) < 1e-3);
    CHECK(fabs(snap->sensors[2].corrected - (x - 0.01)) < 1e-3);
    CHECK(snap->sensors[2].rows == 0);
    /* offset now: the leg */
    CHECK(fabs(snap->sensors[2].bias - snap->common[0]) < 1e-12);
    CHECK(fabs(snap->sensors[2].bias_sd - snap->common_sd[0]) < 1e-12);
    snap_free(snap);
    est_destroy(e);
}

int main(void)
{
    UNIT_RUN(test_rows);
    UNIT_RUN(test_apply);
    UNIT_RUN(test_corrected_subtracts_common);
    UNIT_RUN(test_restart);
    UNIT_RUN(test_walk);
    return unit_summary("test_terms");
}
