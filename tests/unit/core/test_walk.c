/*
 * test_walk.c - random-walk calibration terms at the C API: pending
 * reopens travel in the checkpoint, a checkpoint moves between models
 * that differ only in c_walk (like Q, the walk may be retuned), bad
 * reopens are refused without changing anything, and under the san
 * build (EIGEN_RUNTIME_NO_MALLOC) walking steps and gaps allocate nothing
 * through Eigen.  The numbers themselves are checked against independent
 * references in tests/ref/test_walk.py.
 */
#include "fkf.h"
#include "scenario.h"
#include "unit.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

static void walk_model(scenario *sc, double *walk, double q)
{
    scenario_init(sc, 31, 2, 5, 0);
    for (uint32_t j = 0; j < sc->k; j++)
        walk[j] = j == 2 ? q : 0.0;
    sc->model.c_walk = walk;
}

/* A reopen pending at checkpoint time is applied by the restored filter
 * at its next step, exactly as by the original. */
static void pending_reopen(scenario *scp, fkf *a, fkf *b, fkf *c)
{
    scenario sc = *scp;
    for (int t = 0; t < 8; t++) {
        uint32_t r = scenario_block(&sc);
        CHECK(fkf_step(a, sc.rows, r, NULL) == FKF_OK);
        CHECK(fkf_step(c, sc.rows, r, NULL) == FKF_OK);
    }
    CHECK(fkf_reopen(a, 3, 0.25) == FKF_OK);
    CHECK(fkf_reopen(a, 3, 0.25) == FKF_OK); /* reopens add up */
    size_t size;
    unsigned char *ck = scenario_checkpoint(a, &size);
    CHECK(ck && fkf_restore(b, ck, size) == FKF_OK);
    free(ck);
    CHECK(scenario_same_state(a, b));
    uint32_t r = scenario_block(&sc);
    CHECK(fkf_step(a, sc.rows, r, NULL) == FKF_OK);
    CHECK(fkf_step(b, sc.rows, r, NULL) == FKF_OK);
    CHECK(fkf_step(c, sc.rows, r, NULL) == FKF_OK);
    CHECK(scenario_same_state(a, b));
    /* the reopen mattered: its term's variance is larger than without */
    double sa[SC_MAX_SENSORS], sc_[SC_MAX_SENSORS];
    CHECK(fkf_get_cal_sd(a, sa) == FKF_OK && fkf_get_cal_sd(c, sc_) == FKF_OK);
    CHECK(sa[3] > 1.01 * sc_[3]);
    /* and it was applied once: the next step consumes nothing more */
    double before = sa[3];
    r = scenario_block(&sc);
    CHECK(fkf_step(a, sc.rows, r, NULL) == FKF_OK);
    CHECK(fkf_get_cal_sd(a, sa) == FKF_OK && sa[3] < before);
}

static void test_pending_reopen_in_checkpoint(void)
{
    scenario sc;
    double walk[SC_MAX_SENSORS];
    walk_model(&sc, walk, 1e-4);
    fkf *a = NULL, *b = NULL, *c = NULL;
    int ok = fkf_create(&sc.model, NULL, 0, &a) == FKF_OK &&
             fkf_create(&sc.model, NULL, 0, &b) == FKF_OK &&
             fkf_create(&sc.model, NULL, 0, &c) == FKF_OK;
    if (ok)
        pending_reopen(&sc, a, b, c);
    fkf_destroy(a);
    fkf_destroy(b);
    fkf_destroy(c);
    CHECK(ok);
}

/* c_walk is not part of the model hash: a checkpoint of a constant filter
 * restores into a walking one and back. */
static void test_checkpoint_across_walks(void)
{
    scenario sc;
    double walk[SC_MAX_SENSORS];
    walk_model(&sc, walk, 1e-3);
    fkf_model constant = sc.model;
    constant.c_walk = NULL;
    fkf *a = NULL, *b = NULL;
    CHECK(fkf_create(&constant, NULL, 0, &a) == FKF_OK);
    CHECK(fkf_create(&sc.model, NULL, 0, &b) == FKF_OK);
    if (!a || !b)
        goto out;
    for (int t = 0; t < 5; t++) {
        uint32_t r = scenario_block(&sc);
        CHECK(fkf_step(a, sc.rows, r, NULL) == FKF_OK);
    }
    size_t size;
    unsigned char *ck = scenario_checkpoint(a, &size);
    CHECK(ck && fkf_restore(b, ck, size) == FKF_OK);
    free(ck);
    uint32_t r = scenario_block(&sc);
    CHECK(fkf_step(b, sc.rows, r, NULL) == FKF_OK);
    ck = scenario_checkpoint(b, &size);
    CHECK(ck && fkf_restore(a, ck, size) == FKF_OK);
    free(ck);
    r = scenario_block(&sc);
    CHECK(fkf_step(a, sc.rows, r, NULL) == FKF_OK);
out:
    fkf_destroy(a);
    fkf_destroy(b);
}

/* Refused reopens change nothing; a window filter refuses all. */
static void test_reopen_refused(void)
{
    scenario sc;
    double walk[SC_MAX_SENSORS];
    walk_model(&sc, walk, 1e-3);
    fkf *a = NULL, *b = NULL;
    CHECK(fkf_create(&sc.model, NULL, 0, &a) == FKF_OK);
    CHECK(fkf_create(&sc.model, NULL, 0, &b) == FKF_OK);
    if (!a || !b)
        goto out;
    CHECK(fkf_reopen(NULL, 0, 1.0) == FKF_EINVAL);
    CHECK(fkf_reopen(a, sc.k, 1.0) == FKF_EINVAL);
    CHECK(fkf_reopen(a, 0, 0.0) == FKF_EINVAL);
    CHECK(fkf_reopen(a, 0, -1.0) == FKF_EINVAL);
    CHECK(fkf_reopen(a, 0, NAN) == FKF_EINVAL);
    CHECK(fkf_reopen(a, 0, INFINITY) == FKF_EINVAL);
    CHECK(fkf_reopen(a, 0, 1e24) == FKF_OK);
    CHECK(fkf_reopen(a, 0, 1e24) == FKF_EINVAL); /* the sum would exceed the bound */
    CHECK(fkf_reopen(b, 0, 1e24) == FKF_OK);
    CHECK(scenario_same_state(a, b));
    fkf_destroy(a);
    a = NULL;
    scenario_init(&sc, 32, 2, 5, 10);
    CHECK(fkf_create(&sc.model, NULL, 0, &a) == FKF_OK);
    CHECK(a && fkf_reopen(a, 1, 1.0) == FKF_EINVAL);
out:
    fkf_destroy(a);
    fkf_destroy(b);
}

/* A failed step keeps the pending reopen: the filter is unchanged. */
static void test_failed_step_keeps_reopen(void)
{
    scenario sc;
    double walk[SC_MAX_SENSORS];
    walk_model(&sc, walk, 1e-3);
    fkf *a = NULL;
    CHECK(fkf_create(&sc.model, NULL, 0, &a) == FKF_OK);
    if (!a)
        return;
    uint32_t r = scenario_block(&sc);
    CHECK(fkf_step(a, sc.rows, r, NULL) == FKF_OK);
    CHECK(fkf_reopen(a, 1, 0.5) == FKF_OK);
    size_t size;
    unsigned char *before = scenario_checkpoint(a, &size);
    r = scenario_block(&sc);
    sc.rows[0].sensor = 999; /* a caller bug: the step is refused */
    CHECK(fkf_step(a, sc.rows, r, NULL) == FKF_EINVAL);
    sc.rows[0].sensor = 0;
    size_t s2;
    unsigned char *after = scenario_checkpoint(a, &s2);
    /* only the step_errors counter moved: compare everything else by
     * stepping a restored copy of `before` and `a` identically */
    fkf *b = NULL;
    CHECK(fkf_create(&sc.model, NULL, 0, &b) == FKF_OK);
    CHECK(b && before && fkf_restore(b, before, size) == FKF_OK);
    CHECK(fkf_step(a, sc.rows, r, NULL) == FKF_OK);
    CHECK(b && fkf_step(b, sc.rows, r, NULL) == FKF_OK);
    double ca[SC_MAX_SENSORS * SC_MAX_SENSORS], cb[SC_MAX_SENSORS * SC_MAX_SENSORS];
    CHECK(fkf_get_cal(a, NULL, ca) == FKF_OK && b && fkf_get_cal(b, NULL, cb) == FKF_OK);
    CHECK(memcmp(ca, cb, sizeof(double) * sc.k * sc.k) == 0);
    free(before);
    free(after);
    fkf_destroy(a);
    fkf_destroy(b);
}

/* Walking steps, reopens and gaps under the sanitizer build's Eigen
 * guard (an allocation would abort). */
static void test_walk_steps_and_gaps(void)
{
    scenario sc;
    double walk[SC_MAX_SENSORS];
    walk_model(&sc, walk, 1e-3);
    sc.model.forgetting = 0.99;
    fkf *a = NULL;
    CHECK(fkf_create(&sc.model, NULL, 0, &a) == FKF_OK);
    if (!a)
        return;
    for (int t = 0; t < 30; t++) {
        if (t % 7 == 3)
            CHECK(fkf_reopen(a, (uint32_t)(t % sc.k), 0.1) == FKF_OK);
        uint32_t r = scenario_block(&sc);
        CHECK(fkf_step(a, sc.rows, t % 11 == 10 ? 0 : r, NULL) == FKF_OK);
        if (t % 9 == 4)
            CHECK(fkf_forecast(a, (uint64_t)1 << (t % 20)) == FKF_OK);
    }
    double sd[SC_MAX_SENSORS];
    CHECK(fkf_get_cal_sd(a, sd) == FKF_OK);
    for (uint32_t j = 0; j < sc.k; j++)
        CHECK(isfinite(sd[j]) && sd[j] > 0);
    fkf_destroy(a);
}

/* The same with m = 200 (Eigen's blocked LLT and triangular solves in
 * the collapse): under san, EIGEN_RUNTIME_NO_MALLOC aborts on a heap
 * allocation. */
static void test_large_walk_model(void)
{
    enum { N = 4, K = 200 };
    static double A[N * N], Q[N * N], P0[N * N], cs[K], cw[K], H[K][N];
    static fkf_term term[K];
    static fkf_row rows[K];
    for (int i = 0; i < N; i++) {
        A[i * N + i] = 1;
        Q[i * N + i] = 0.01;
        P0[i * N + i] = 10;
    }
    for (int s = 0; s < K; s++) {
        cs[s] = 1;
        cw[s] = s % 40 == 9 ? 1e-4 : 0.0;
        H[s][s % N] = 1;
        term[s] = (fkf_term){.col = (uint32_t)s, .kind = FKF_TERM_LINEAR, .coef = 1};
        rows[s] = (fkf_row){.sensor = (uint32_t)s, .sigma = 0.1, .h = H[s], .n_terms = s ? 1 : 0,
                            .terms = &term[s]};
    }
    fkf_model m;
    fkf_model_init(&m);
    m.n_states = N;
    m.n_cal = m.n_sensors = m.max_rows = K;
    m.A = A;
    m.Q = Q;
    m.P0 = P0;
    m.c_sigma = cs;
    m.c_walk = cw;
    fkf *f = NULL;
    CHECK(fkf_create(&m, NULL, 0, &f) == FKF_OK);
    int ok = 1;
    for (int b = 0; b < 4 && ok; b++) {
        for (int s = 0; s < K; s++)
            rows[s].value = 0.01 * ((s * 7919 + b * 104729) % 17);
        ok = fkf_step(f, rows, K, NULL) == FKF_OK;
    }
    ok = ok && fkf_forecast(f, 1000) == FKF_OK;
    double sd[K];
    ok = ok && fkf_get_cal_sd(f, sd) == FKF_OK && isfinite(sd[9]) && sd[9] > 0;
    fkf_destroy(f);
    CHECK(ok);
}

/* Forgetting (lambda < 1) with a walk on a plant where the common offset
 * of two biased sensors (no reference) is never measured: that direction
 * forgets towards its prior and stays there (sd about the prior's, 1),
 * instead of its variance growing as lambda^-t (e^50 after 5000 blocks
 * of lambda = 0.99). */
static void test_unobservable_direction_stays_bounded(void)
{
    double Q = 0.01, P0 = 1.0, cs[2] = {1.0, 1.0}, cw[2] = {1e-4, 0.0}, h = 1.0;
    fkf_term term[2] = {{.col = 0, .kind = FKF_TERM_LINEAR, .coef = 1},
                        {.col = 1, .kind = FKF_TERM_LINEAR, .coef = 1}};
    fkf_row rows[2] = {{.sensor = 0, .sigma = 0.1, .h = &h, .n_terms = 1, .terms = &term[0]},
                       {.sensor = 1, .sigma = 0.1, .h = &h, .n_terms = 1, .terms = &term[1]}};
    fkf_model m;
    fkf_model_init(&m);
    m.n_states = 1;
    m.n_cal = m.n_sensors = m.max_rows = 2;
    m.Q = &Q;
    m.P0 = &P0;
    m.c_sigma = cs;
    m.c_walk = cw;
    m.forgetting = 0.99;
    fkf *f = NULL;
    CHECK(fkf_create(&m, NULL, 0, &f) == FKF_OK);
    int ok = 1;
    for (int b = 0; b < 5000 && ok; b++) {
        rows[0].value = 0.3 + 0.01 * (b % 7);
        rows[1].value = -0.2 + 0.01 * (b % 5);
        ok = fkf_step(f, rows, 2, NULL) == FKF_OK;
    }
    double sd[2] = {0, 0};
    ok = ok && fkf_get_cal_sd(f, sd) == FKF_OK;
    fkf_destroy(f);
    CHECK(ok);
    CHECK(sd[0] > 0.5 && sd[0] < 2 && sd[1] > 0.5 && sd[1] < 2);
}

int main(void)
{
    UNIT_RUN(test_pending_reopen_in_checkpoint);
    UNIT_RUN(test_checkpoint_across_walks);
    UNIT_RUN(test_reopen_refused);
    UNIT_RUN(test_failed_step_keeps_reopen);
    UNIT_RUN(test_walk_steps_and_gaps);
    UNIT_RUN(test_large_walk_model);
    UNIT_RUN(test_unobservable_direction_stays_bounded);
    return unit_summary("test_walk");
}
