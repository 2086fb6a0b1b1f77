/*
 * test_core_api.c - the core's C API: model validation, arenas, error
 * codes, bad input, transactional steps, snooping, checkpoints.
 * The numerical exactness against dense references is in tests/ref.
 */
#include "fkf.h"
#include "scenario.h"
#include "unit.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

static fkf *make(scenario *sc)
{
    fkf *f = NULL;
    if (fkf_create(&sc->model, NULL, 0, &f) != FKF_OK)
        return NULL;
    return f;
}

static void test_model_validation(void)
{
    scenario sc;
    scenario_init(&sc, 1, 2, 4, 10);
    CHECK(fkf_model_check(&sc.model) == FKF_OK);
    CHECK(fkf_model_check(NULL) == FKF_EINVAL);

    fkf_model m = sc.model;
    m.n_states = 0;
    CHECK(fkf_model_check(&m) == FKF_EINVAL);
    m = sc.model;
    m.n_cal = 0;
    CHECK(fkf_model_check(&m) == FKF_EINVAL);
    m = sc.model;
    m.window = 0;
    m.forgetting = 0;
    CHECK(fkf_model_check(&m) == FKF_EINVAL);
    m.forgetting = 1.5;
    CHECK(fkf_model_check(&m) == FKF_EINVAL);
    m.forgetting = 0.99;
    CHECK(fkf_model_check(&m) == FKF_OK);

    double bad_sigma[4] = {1, 1, 0, 1};
    m = sc.model;
    m.c_sigma = bad_sigma;
    CHECK(fkf_model_check(&m) == FKF_EINVAL);
    bad_sigma[2] = NAN;
    CHECK(fkf_model_check(&m) == FKF_EINVAL);

    double Qbad[4] = {1, 0.5, 0.4, 1}; /* not symmetric */
    m = sc.model;
    m.Q = Qbad;
    CHECK(fkf_model_check(&m) == FKF_EINVAL);
    m.Q = NULL;
    CHECK(fkf_model_check(&m) == FKF_EINVAL);

    m = sc.model;
    m.dynamics = FKF_STATIC;
    m.Q = m.P0 = NULL; /* not needed for a static model */
    CHECK(fkf_model_check(&m) == FKF_OK);

    fkf *f = (fkf *)1;
    m = sc.model;
    m.n_states = 0;
    CHECK(fkf_create(&m, NULL, 0, &f) == FKF_EINVAL);
    CHECK(f == NULL);
    CHECK(fkf_memory_size(&m) == 0);
}

static void test_caller_arena(void)
{
    scenario sc;
    scenario_init(&sc, 2, 2, 4, 10);
    size_t need = fkf_memory_size(&sc.model);
    CHECK(need > 0);
    unsigned char *mem = aligned_alloc(64, (need + 64 + 63) & ~(size_t)63);
    CHECK(mem != NULL);
    fkf *f = NULL;
    CHECK(fkf_create(&sc.model, mem, need - 1, &f) == FKF_EBUFFER);
    CHECK(fkf_create(&sc.model, mem + 8, need, &f) == FKF_EBUFFER);
    CHECK(fkf_create(&sc.model, mem, need, &f) == FKF_OK);
    for (int b = 0; b < 20; b++)
        CHECK(fkf_step(f, sc.rows, scenario_block(&sc), NULL) == FKF_OK);
    fkf_destroy(f);
    free(mem);
}

static void test_strerror(void)
{
    for (int e = FKF_OK; e >= FKF_EINTERNAL; e--) {
        const char *s = fkf_strerror(e);
        CHECK(s && *s && strcmp(s, "unknown error") != 0);
        for (int g = e + 1; g <= FKF_OK; g++)
            CHECK(strcmp(s, fkf_strerror(g)) != 0);
    }
    CHECK(strcmp(fkf_strerror(-1000), "unknown error") == 0);
}

/* Static blocks, a reference sensor and a biased sensor on one state:
 * eliminating s leaves z2 - z1 = b + noise with variance s1^2 + s2^2, so
 * b = sum(z2 - z1)/V / (1/sb^2 + K/V) with Var(b) = 1/(1/sb^2 + K/V). */
static void test_static_bias_closed_form(void)
{
    scenario sc;
    scenario_init(&sc, 3, 1, 2, 1000);
    sc.model.dynamics = FKF_STATIC;
    fkf *f = make(&sc);
    CHECK(f);
    const double V = sc.sigma[0] * sc.sigma[0] + sc.sigma[1] * sc.sigma[1];
    const double prior = 1.0 / (sc.c_sigma[1] * sc.c_sigma[1]);
    double sum = 0;
    int K = 50;
    for (int b = 0; b < K; b++) {
        scenario_block(&sc);
        sum += sc.rows[1].value - sc.rows[0].value;
        CHECK(fkf_step(f, sc.rows, 2, NULL) == FKF_OK);
    }
    double c[2], S[4];
    CHECK(fkf_get_cal(f, c, S) == FKF_OK);
    double info = prior + K / V;
    CHECK_CLOSE(c[1], (sum / V) / info, 1e-12);
    CHECK_CLOSE(S[3], 1.0 / info, 1e-12);
    /* the reference sensor's column is seen by no row: prior, untouched */
    CHECK_CLOSE(S[0], sc.c_sigma[0] * sc.c_sigma[0], 1e-15);
    CHECK(c[0] == 0.0);
    CHECK(fabs(c[1] - sc.bias[1]) < 4 * sqrt(S[3]));
    fkf_destroy(f);
}

static void test_empty_block_is_forecast(void)
{
    scenario sc;
    scenario_init(&sc, 4, 2, 3, 10);
    fkf *f = make(&sc);
    CHECK(f);
    for (int b = 0; b < 5; b++)
        CHECK(fkf_step(f, sc.rows, scenario_block(&sc), NULL) == FKF_OK);
    double s0[2], P0[4], s1[2], P1[4];
    double x[2], C[4];
    fkf_get_bias_free(f, x, C);
    fkf_get_state(f, s0, P0);
    fkf_summary sm;
    CHECK(fkf_step(f, NULL, 0, &sm) == FKF_OK);
    CHECK(sm.status == FKF_STATUS_FORECAST_ONLY);
    CHECK(sm.rows_used == 0 && sm.block == 6);
    fkf_get_state(f, s1, P1);
    /* A = I: the mean stays, the covariance grows by Q (c unchanged) */
    CHECK_CLOSE(s1[0], s0[0], 1e-12);
    CHECK_CLOSE(s1[1], s0[1], 1e-12);
    CHECK_CLOSE(P1[0], P0[0] + sc.Q[0], 1e-12);
    CHECK_CLOSE(P1[3], P0[3] + sc.Q[3], 1e-12);
    fkf_destroy(f);
}

static int all_finite(const double *p, size_t n)
{
    for (size_t i = 0; i < n; i++)
        if (!isfinite(p[i]))
            return 0;
    return 1;
}

static void test_bad_numbers_are_skipped_with_reason(void)
{
    scenario sc;
    scenario_init(&sc, 5, 2, 6, 10);
    fkf *f = make(&sc);
    CHECK(f);
    for (int b = 0; b < 10; b++) {
        uint32_t r = scenario_block(&sc);
        double hbad[2] = {NAN, 1};
        sc.rows[1].value = NAN;
        sc.rows[2].sigma = 0;
        sc.rows[3].value = 1e300;
        if (b % 2)
            sc.rows[4].sigma = INFINITY;
        else
            sc.rows[4].h = hbad;
        fkf_summary sm;
        CHECK(fkf_step(f, sc.rows, r, &sm) == FKF_OK);
        CHECK(sm.rows_skipped == 4 && sm.rows_used == 2);
        CHECK(sm.status == FKF_STATUS_DEGRADED);
        fkf_row_result res[6];
        CHECK(fkf_get_rows(f, res, r) == FKF_OK);
        CHECK(res[0].reason == FKF_ROW_USED);
        CHECK(res[1].reason == FKF_ROW_NONFINITE);
        CHECK(res[2].reason == FKF_ROW_SIGMA);
        CHECK(res[3].reason == FKF_ROW_RANGE);
        CHECK(res[4].reason == FKF_ROW_NONFINITE);
        for (int i = 0; i < 6; i++)
            CHECK(all_finite(&res[i].corrected, 6));
    }
    double s[2], P[4], c[6], S[36], X[12];
    fkf_get_state(f, s, P);
    fkf_get_cal(f, c, S);
    fkf_get_cross(f, X);
    CHECK(all_finite(s, 2) && all_finite(P, 4) && all_finite(c, 6) && all_finite(S, 36) &&
          all_finite(X, 12));
    fkf_counters cn;
    fkf_get_counters(f, &cn);
    CHECK(cn.rows_reason[FKF_ROW_NONFINITE] == 20 && cn.rows_reason[FKF_ROW_SIGMA] == 10 &&
          cn.rows_reason[FKF_ROW_RANGE] == 10);
    fkf_sensor_result sr[6];
    CHECK(fkf_get_sensors(f, sr, 6) == FKF_OK);
    CHECK(sr[1].rows_skipped == 10 && sr[1].rows_used == 0 && sr[0].rows_used == 10);
    fkf_destroy(f);
}

static void test_structural_errors_change_nothing(void)
{
    scenario sc;
    scenario_init(&sc, 6, 2, 4, 10);
    sc.model.max_terms = 2;
    fkf *f = make(&sc), *g = make(&sc);
    CHECK(f && g);
    for (int b = 0; b < 8; b++) {
        uint32_t r = scenario_block(&sc);
        CHECK(fkf_step(f, sc.rows, r, NULL) == FKF_OK);
        CHECK(fkf_step(g, sc.rows, r, NULL) == FKF_OK);
    }
    scenario_block(&sc);
    fkf_row rows[5];
    memcpy(rows, sc.rows, sizeof(fkf_row) * 4);
    rows[4] = rows[3];
    CHECK(fkf_step(f, rows, 5, NULL) == FKF_ESIZE);
    rows[2].sensor = 4;
    CHECK(fkf_step(f, rows, 4, NULL) == FKF_EINVAL);
    rows[2].sensor = 2;
    fkf_term bad = {.col = 4, .kind = FKF_TERM_LINEAR, .coef = 1};
    rows[3].terms = &bad;
    CHECK(fkf_step(f, rows, 4, NULL) == FKF_EINVAL);
    bad.col = 3;
    bad.kind = 7;
    CHECK(fkf_step(f, rows, 4, NULL) == FKF_EINVAL);
    fkf_term three[3] = {{.col = 0, .coef = 1}, {.col = 1, .coef = 1}, {.col = 2, .coef = 1}};
    rows[3].terms = three;
    rows[3].n_terms = 3;
    CHECK(fkf_step(f, rows, 4, NULL) == FKF_ESIZE);
    rows[3] = sc.rows[3];
    rows[1].h = NULL;
    CHECK(fkf_step(f, rows, 4, NULL) == FKF_EINVAL);
    CHECK(fkf_step(f, NULL, 2, NULL) == FKF_EINVAL);
    CHECK(fkf_step(NULL, rows, 0, NULL) == FKF_EINVAL);
    CHECK(scenario_same_state(f, g) == 0); /* counters differ: step_errors */
    fkf_counters cn;
    fkf_get_counters(f, &cn);
    CHECK(cn.step_errors == 7);
    /* apart from the error counter, nothing moved */
    double sf[2], sg[2], cf[4], cg[4];
    fkf_get_state(f, sf, NULL);
    fkf_get_state(g, sg, NULL);
    fkf_get_cal(f, cf, NULL);
    fkf_get_cal(g, cg, NULL);
    CHECK(memcmp(sf, sg, sizeof sf) == 0 && memcmp(cf, cg, sizeof cf) == 0);
    CHECK(fkf_step(f, sc.rows, 4, NULL) == FKF_OK);
    CHECK(fkf_step(g, sc.rows, 4, NULL) == FKF_OK);
    fkf_get_state(f, sf, NULL);
    fkf_get_state(g, sg, NULL);
    CHECK(memcmp(sf, sg, sizeof sf) == 0);
    fkf_destroy(f);
    fkf_destroy(g);
}

static void test_gain_needs_dynamic_model(void)
{
    scenario sc;
    scenario_init(&sc, 7, 1, 2, 10);
    sc.model.dynamics = FKF_STATIC;
    fkf *f = make(&sc);
    CHECK(f);
    scenario_block(&sc);
    fkf_term gain = {.col = 1, .kind = FKF_TERM_GAIN, .coef = 1};
    sc.rows[1].terms = &gain;
    CHECK(fkf_step(f, sc.rows, 2, NULL) == FKF_EINVAL);
    /* a product term is linearised at the forecast as well */
    static const double g[1] = {1};
    fkf_term prod = {.col = 1, .kind = FKF_TERM_PRODUCT, .coef = 1, .g = g};
    sc.rows[1].terms = &prod;
    CHECK(fkf_step(f, sc.rows, 2, NULL) == FKF_EINVAL);
    fkf_destroy(f);
}

/* A product term without its g is the caller's bug: the step is refused;
 * a g that is not finite skips the row like any bad number. */
static void test_product_term_checked(void)
{
    scenario sc;
    scenario_init(&sc, 7, 1, 2, 10);
    fkf *f = make(&sc);
    CHECK(f);
    scenario_block(&sc);
    fkf_term prod = {.col = 1, .kind = FKF_TERM_PRODUCT, .coef = 1, .g = NULL};
    sc.rows[1].terms = &prod;
    sc.rows[1].n_terms = 1;
    CHECK(fkf_step(f, sc.rows, 2, NULL) == FKF_EINVAL);
    double g[1] = {NAN};
    prod.g = g;
    fkf_summary sm;
    CHECK(fkf_step(f, sc.rows, 2, &sm) == FKF_OK);
    fkf_row_result rr[2];
    CHECK(fkf_get_rows(f, rr, 2) == FKF_OK);
    CHECK(rr[1].reason == FKF_ROW_NONFINITE && rr[0].reason == FKF_ROW_USED);
    g[0] = 2e12;
    CHECK(fkf_step(f, sc.rows, 2, &sm) == FKF_OK);
    CHECK(fkf_get_rows(f, rr, 2) == FKF_OK);
    CHECK(rr[1].reason == FKF_ROW_RANGE);
    g[0] = 1;
    CHECK(fkf_step(f, sc.rows, 2, &sm) == FKF_OK);
    CHECK(fkf_get_rows(f, rr, 2) == FKF_OK);
    CHECK(rr[1].reason == FKF_ROW_USED);
    fkf_destroy(f);
}

/* Static model: a block whose rows measure only s0 + s1 cannot determine
 * the two states; the step is refused and the filter is unchanged. */
static void test_static_undetermined_block(void)
{
    scenario sc;
    scenario_init(&sc, 8, 2, 4, 10);
    sc.model.dynamics = FKF_STATIC;
    fkf *f = make(&sc), *g = make(&sc);
    CHECK(f && g);
    uint32_t r = scenario_block(&sc);
    CHECK(fkf_step(f, sc.rows, r, NULL) == FKF_OK);
    CHECK(fkf_step(g, sc.rows, r, NULL) == FKF_OK);
    double hsum[2] = {1, 1};
    fkf_row rows[3];
    for (int i = 0; i < 3; i++) {
        rows[i] = sc.rows[i];
        rows[i].h = hsum;
    }
    CHECK(fkf_step(f, rows, 3, NULL) == FKF_ESINGULAR);
    CHECK(fkf_step(f, NULL, 0, NULL) == FKF_ESINGULAR);
    double sf[2], sg[2], Sf[16], Sg[16];
    fkf_get_state(f, sf, NULL);
    fkf_get_state(g, sg, NULL);
    fkf_get_cal(f, NULL, Sf);
    fkf_get_cal(g, NULL, Sg);
    CHECK(memcmp(sf, sg, sizeof sf) == 0 && memcmp(Sf, Sg, sizeof Sf) == 0);
    fkf_destroy(f);
    fkf_destroy(g);
}

static void test_checkpoint_roundtrip(void)
{
    scenario sc;
    scenario_init(&sc, 9, 3, 8, 7);
    fkf *f = make(&sc), *g = make(&sc);
    CHECK(f && g);
    for (int b = 0; b < 23; b++)
        CHECK(fkf_step(f, sc.rows, scenario_block(&sc), NULL) == FKF_OK);
    size_t size;
    unsigned char *ck = scenario_checkpoint(f, &size);
    CHECK(ck);
    CHECK(fkf_restore(g, ck, size) == FKF_OK);
    CHECK(scenario_same_state(f, g));
    for (int b = 0; b < 15; b++) {
        uint32_t r = scenario_block(&sc);
        CHECK(fkf_step(f, sc.rows, r, NULL) == FKF_OK);
        CHECK(fkf_step(g, sc.rows, r, NULL) == FKF_OK);
    }
    CHECK(scenario_same_state(f, g));

    size_t w;
    CHECK(fkf_checkpoint(f, ck, size - 1, &w) == FKF_EBUFFER);
    CHECK(fkf_restore(g, ck, size - 1) == FKF_EFORMAT);
    ck[100] ^= 1;
    CHECK(fkf_restore(g, ck, size) == FKF_EFORMAT);
    ck[100] ^= 1;
    ck[0] = 'X';
    CHECK(fkf_restore(g, ck, size) == FKF_EFORMAT);
    ck[0] = 'F';
    ck[8]++;
    CHECK(fkf_restore(g, ck, size) == FKF_EVERSION);
    ck[8]--;
    CHECK(fkf_restore(g, ck, size) == FKF_OK);

    scenario other;
    scenario_init(&other, 9, 3, 8, 8); /* another window length */
    fkf *h = make(&other);
    CHECK(h);
    CHECK(fkf_restore(h, ck, size) == FKF_EMODEL);
    fkf_destroy(h);
    free(ck);
    fkf_destroy(f);
    fkf_destroy(g);
}

/* fkf_checkpoint_size_of(model) is the checkpoint of the filter made from
 * it, with a window and with forgetting, before one is made. */
static void test_checkpoint_size_of_model(void)
{
    const uint32_t windows[] = {0, 1, 7, 600};
    for (size_t i = 0; i < sizeof windows / sizeof windows[0]; i++) {
        scenario sc;
        scenario_init(&sc, 14, 3, 8, windows[i]);
        if (!windows[i])
            sc.model.forgetting = 0.99;
        fkf *f = make(&sc);
        CHECK(f);
        CHECK(fkf_checkpoint_size_of(&sc.model) == fkf_checkpoint_size(f));
        fkf_destroy(f);
    }
    CHECK(fkf_checkpoint_size_of(NULL) == 0);
    scenario sc;
    scenario_init(&sc, 14, 3, 8, 7);
    sc.model.n_states = 0;
    CHECK(fkf_checkpoint_size_of(&sc.model) == 0);
}

/* Three sensors on one state; a 40-sigma spike on one of them is found by
 * data snooping and the block re-solved without it. */
static void test_outlier_rejected(void)
{
    scenario sc;
    scenario_init(&sc, 10, 1, 3, 50);
    fkf *f = make(&sc);
    CHECK(f);
    for (int b = 0; b < 30; b++)
        CHECK(fkf_step(f, sc.rows, scenario_block(&sc), NULL) == FKF_OK);
    uint32_t r = scenario_block(&sc);
    sc.rows[2].value += 40 * sc.sigma[2];
    fkf_summary sm;
    CHECK(fkf_step(f, sc.rows, r, &sm) == FKF_OK);
    CHECK(sm.rows_rejected == 1 && sm.snoop_iterations == 1 && sm.rows_used == 2);
    fkf_row_result res[3];
    fkf_get_rows(f, res, 3);
    CHECK(res[2].reason == FKF_ROW_OUTLIER);
    CHECK(fabs(res[2].w) > 3.29);
    CHECK(res[2].residual > 30 * sc.sigma[2]);
    CHECK(res[0].reason == FKF_ROW_USED && res[1].reason == FKF_ROW_USED);
    CHECK(fabs(res[0].w) < 3.29 && fabs(res[1].w) < 3.29);
    CHECK(res[0].mdb > 0 && res[0].redundancy > 0 && res[0].redundancy < 1);
    fkf_destroy(f);
}

static void test_faulty_after_consecutive_rejections(void)
{
    scenario sc;
    scenario_init(&sc, 11, 1, 4, 50);
    sc.model.fault_blocks = 3;
    fkf *f = make(&sc);
    CHECK(f);
    for (int b = 0; b < 20; b++)
        CHECK(fkf_step(f, sc.rows, scenario_block(&sc), NULL) == FKF_OK);
    fkf_sensor_result sr[4];
    for (int b = 0; b < 3; b++) {
        uint32_t r = scenario_block(&sc);
        sc.rows[3].value += (b % 2 ? -60 : 60) * sc.sigma[3];
        CHECK(fkf_step(f, sc.rows, r, NULL) == FKF_OK);
        fkf_get_sensors(f, sr, 4);
        CHECK(sr[3].consecutive_rejected == (uint32_t)b + 1);
        CHECK(sr[3].faulty == (b == 2));
        CHECK(!sr[0].faulty && !sr[1].faulty && !sr[2].faulty);
    }
    CHECK(fkf_step(f, sc.rows, scenario_block(&sc), NULL) == FKF_OK);
    fkf_get_sensors(f, sr, 4);
    CHECK(!sr[3].faulty && sr[3].consecutive_rejected == 0 && sr[3].rows_rejected == 3);
    fkf_destroy(f);
}

static void test_window_resummation(void)
{
    scenario sc;
    scenario_init(&sc, 12, 2, 4, 5);
    fkf *f = make(&sc);
    CHECK(f);
    for (int b = 0; b < 23; b++)
        CHECK(fkf_step(f, sc.rows, scenario_block(&sc), NULL) == FKF_OK);
    fkf_counters cn;
    fkf_get_counters(f, &cn);
    CHECK(cn.resums == 4 && cn.blocks == 23);
    fkf_summary sm;
    fkf_get_summary(f, &sm);
    CHECK(sm.dof_window == 5 * 4); /* five blocks of four rows */
    fkf_destroy(f);
}

static void test_biases_found(void)
{
    scenario sc;
    scenario_init(&sc, 13, 2, 6, 2000);
    fkf *f = make(&sc);
    CHECK(f);
    for (int b = 0; b < 300; b++)
        CHECK(fkf_step(f, sc.rows, scenario_block(&sc), NULL) == FKF_OK);
    double c[6], sd[6];
    fkf_get_cal(f, c, NULL);
    fkf_get_cal_sd(f, sd);
    /* sensor 2 shares state 0 with the reference, 4 too; 1, 3, 5 share
     * state 1 with no reference: only their differences are known. */
    for (int s = 2; s < 6; s += 2) {
        if (!(fabs(c[s] - sc.bias[s]) < 4 * sd[s]))
            printf("    seed %llu sensor %d: c %g true %g sd %g\n",
                   (unsigned long long)sc.seed, s, c[s], sc.bias[s], sd[s]);
        CHECK(fabs(c[s] - sc.bias[s]) < 4 * sd[s]);
        CHECK(sd[s] < 0.05);
    }
    CHECK(sd[1] > 0.5 && sd[3] > 0.5);
    fkf_destroy(f);
}

/* Re-admission through a checkpoint: a sensor 100 prior sigmas off is
 * rejected; checkpointed half way through its misclosure ring, the
 * restored filter finds the step in the same block and ends bit for bit
 * like the one that ran on; the model checks bias_col and readmit_blocks. */
static void test_readmit_checkpoint(void)
{
    scenario sc;
    scenario_init(&sc, 31, 2, 6, 0);
    int32_t bias_col[SC_MAX_SENSORS];
    for (uint32_t s = 0; s < sc.k; s++)
        bias_col[s] = sc.has_bias[s] ? (int32_t)s : -1;
    sc.model.bias_col = bias_col;
    sc.model.readmit_blocks = 5;
    sc.bias[3] += 100 * sc.c_sigma[3];
    fkf *f = make(&sc), *g = make(&sc);
    CHECK(f && g);
    fkf_sensor_result rf[SC_MAX_SENSORS], rg[SC_MAX_SENSORS];
    for (int b = 0; b < 3; b++)
        CHECK(fkf_step(f, sc.rows, scenario_block(&sc), NULL) == FKF_OK);
    CHECK(fkf_get_sensors(f, rf, sc.k) == FKF_OK);
    CHECK(rf[3].consecutive_rejected == 3 && rf[3].steps == 0);
    size_t size;
    unsigned char *ck = scenario_checkpoint(f, &size);
    CHECK(ck && fkf_restore(g, ck, size) == FKF_OK);
    /* rings of another length: another model */
    scenario other = sc;
    other.model.readmit_blocks = 6;
    fkf *h = make(&other);
    CHECK(h && fkf_restore(h, ck, size) == FKF_EMODEL);
    fkf_destroy(h);
    free(ck);
    int found = -1;
    for (int b = 3; b < 12; b++) {
        uint32_t r = scenario_block(&sc);
        CHECK(fkf_step(f, sc.rows, r, NULL) == FKF_OK);
        CHECK(fkf_step(g, sc.rows, r, NULL) == FKF_OK);
        CHECK(fkf_get_sensors(g, rg, sc.k) == FKF_OK);
        if (rg[3].step && found < 0)
            found = b;
    }
    CHECK(found == 4); /* the fifth rejected block */
    CHECK(scenario_same_state(f, g));
    CHECK(fkf_get_sensors(f, rf, sc.k) == FKF_OK);
    CHECK(rf[3].steps == 1 && rf[3].readmissions == 1 && rf[3].consecutive_rejected == 0);
    CHECK(fabs(rf[3].step_size - 100 * sc.c_sigma[3]) < 5 * sc.c_sigma[3]);
    fkf_destroy(f);
    fkf_destroy(g);

    fkf_model m = sc.model;
    m.readmit_blocks = 1;
    CHECK(fkf_model_check(&m) == FKF_EINVAL);
    m.readmit_blocks = FKF_MAX_READMIT_BLOCKS + 1;
    CHECK(fkf_model_check(&m) == FKF_EINVAL);
    m = sc.model;
    bias_col[1] = (int32_t)sc.k;
    CHECK(fkf_model_check(&m) == FKF_EINVAL);
    bias_col[1] = -2;
    CHECK(fkf_model_check(&m) == FKF_EINVAL);
    bias_col[1] = -1;
    CHECK(fkf_model_check(&m) == FKF_OK);
}

/* Cov(c) at columns cols[0..4) (fkf_get_cal_cov) against the entries
 * of the whole matrix (fkf_get_cal), the sd's squares against its
 * diagonal; a column out of range refused. */
static void check_cov_at(const fkf *f, uint32_t m)
{
    double S[SC_MAX_SENSORS * SC_MAX_SENSORS], sd[SC_MAX_SENSORS], sub[16];
    const uint32_t cols[4] = {m - 1, 0, m - 1, 2}; /* repeated, unordered */
    CHECK(fkf_get_cal(f, NULL, S) == FKF_OK && fkf_get_cal_sd(f, sd) == FKF_OK);
    CHECK(fkf_get_cal_cov(f, cols, 4, sub) == FKF_OK);
    for (uint32_t a = 0; a < 4; a++)
        for (uint32_t b = 0; b < 4; b++) {
            const double want = S[cols[a] * m + cols[b]];
            const double scale = sqrt(S[cols[a] * m + cols[a]] * S[cols[b] * m + cols[b]]);
            CHECK(fabs(sub[a * 4 + b] - want) <= 1e-12 * scale);
        }
    for (uint32_t j = 0; j < m; j++) {
        CHECK(fabs(sd[j] * sd[j] - S[j * m + j]) <= 1e-12 * S[j * m + j]);
        for (uint32_t i = 0; i < m; i++)
            CHECK(S[i * m + j] == S[j * m + i]);
    }
    const uint32_t bad[2] = {0, m};
    CHECK(fkf_get_cal_cov(f, bad, 2, sub) == FKF_EINVAL);
    CHECK(fkf_get_cal_cov(f, cols, 1, NULL) == FKF_EINVAL);
    CHECK(fkf_get_cal_cov(f, NULL, 0, NULL) == FKF_OK);
}

/* fkf_get_cal_cov, for a moving window (which keeps Cov(c) as its
 * inverse factor) and with forgetting (as itself): through a block whose
 * outlier snooping removes (the window then forms all of S) and a
 * forecast over a gap. */
static void test_cal_cov_at_columns(void)
{
    for (int forget = 0; forget < 2; forget++) {
        scenario sc;
        scenario_init(&sc, 41, 2, 8, forget ? 0 : 5);
        if (forget)
            sc.model.forgetting = 0.95;
        fkf *f = make(&sc);
        CHECK(f);
        for (int b = 0; b < 12; b++) {
            const uint32_t r = scenario_block(&sc);
            if (b == 7)
                sc.rows[3].value += 50 * sc.sigma[3];
            CHECK(fkf_step(f, sc.rows, r, NULL) == FKF_OK);
            if (b == 7) {
                fkf_row_result res[SC_MAX_SENSORS];
                CHECK(fkf_get_rows(f, res, r) == FKF_OK && res[3].reason == FKF_ROW_OUTLIER);
            }
            if (b == 9)
                CHECK(fkf_forecast(f, 3) == FKF_OK);
            check_cov_at(f, sc.k);
        }
        fkf_destroy(f);
    }
}

int main(void)
{
    UNIT_RUN(test_model_validation);
    UNIT_RUN(test_checkpoint_size_of_model);
    UNIT_RUN(test_caller_arena);
    UNIT_RUN(test_strerror);
    UNIT_RUN(test_static_bias_closed_form);
    UNIT_RUN(test_empty_block_is_forecast);
    UNIT_RUN(test_bad_numbers_are_skipped_with_reason);
    UNIT_RUN(test_structural_errors_change_nothing);
    UNIT_RUN(test_gain_needs_dynamic_model);
    UNIT_RUN(test_product_term_checked);
    UNIT_RUN(test_static_undetermined_block);
    UNIT_RUN(test_checkpoint_roundtrip);
    UNIT_RUN(test_outlier_rejected);
    UNIT_RUN(test_faulty_after_consecutive_rejections);
    UNIT_RUN(test_window_resummation);
    UNIT_RUN(test_biases_found);
    UNIT_RUN(test_readmit_checkpoint);
    UNIT_RUN(test_cal_cov_at_columns);
    return unit_summary("test_core_api");
}
