/*
 * test_forecast.c - fkf_forecast, the downtime forecast: g blocks without
 * data advance the states exactly as g empty fkf_step calls would (to
 * rounding), but leave the calibration, its window and the counters alone.
 */
#include "fkf.h"
#include "scenario.h"
#include "unit.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static fkf *make(const fkf_model *model)
{
    fkf *f = NULL;
    if (fkf_create(model, NULL, 0, &f) != FKF_OK)
        return NULL;
    return f;
}

/* The complete persistent state of f is what it was in `ref`. */
static int state_is(const fkf *f, const unsigned char *ref, size_t size)
{
    size_t s;
    unsigned char *now = scenario_checkpoint(f, &s);
    int same = now && s == size && memcmp(now, ref, size) == 0;
    free(now);
    return same;
}

/* max |a - b| <= tol * max |b| (relative to the array's scale) */
static int rel_close(const char *what, const double *a, const double *b, size_t n, double tol)
{
    double scale = 0, err = 0;
    for (size_t i = 0; i < n; i++) {
        scale = fmax(scale, fabs(b[i]));
        err = fmax(err, fabs(a[i] - b[i]));
    }
    if (err <= tol * scale && isfinite(err))
        return 1;
    printf("    %s: max error %.3g, scale %.3g, relative %.3g > %.1g\n", what, err, scale,
           err / scale, tol);
    return 0;
}

/* A 2-state constant-velocity model (position, velocity; one block per
 * unit of time), sensors alternately on position and velocity, sensor 0
 * a reference.  window 0: forgetting (lambda 1 unless changed). */
static void cv_scenario(scenario *sc, uint64_t seed, uint32_t window)
{
    scenario_init(sc, seed, 2, 4, window);
    const double q = 0.01;
    const double A[4] = {1, 1, 0, 1};
    const double Q[4] = {q / 3, q / 2, q / 2, q};
    memcpy(sc->A, A, sizeof A);
    memcpy(sc->Q, Q, sizeof Q);
    sc->P0[0] = 10;
    sc->P0[3] = 1;
    /* the simulated truth is a random walk, not this model: no snooping,
     * so that every row of a block is used */
    sc->model.snoop_threshold = 0;
}

enum { N = 2, M = 4 };

typedef struct outputs {
    double s[N], cov_s[N * N], cross[N * M], x[N], C[N * N], D[N * M], c[M], S[M * M];
} outputs;

static void get_outputs(const fkf *f, outputs *o)
{
    fkf_get_state(f, o->s, o->cov_s);
    fkf_get_cross(f, o->cross);
    fkf_get_bias_free(f, o->x, o->C);
    fkf_get_sensitivity(f, o->D);
    fkf_get_cal(f, o->c, o->S);
}

/* (1) fkf_forecast(f, g) equals g empty fkf_step calls in the states, their
 * covariance, the cross covariance (and x, C, D), for a window that evicts
 * nothing; (2) the calibration and its covariance are untouched. */
static void test_forecast_equals_empty_steps(void)
{
    static const uint64_t gaps[] = {1, 2, 3, 7, 64};
    for (size_t gi = 0; gi < sizeof gaps / sizeof gaps[0]; gi++) {
        const uint64_t g = gaps[gi];
        scenario sc;
        cv_scenario(&sc, 31 + gi, 500);
        fkf *f = make(&sc.model), *e = make(&sc.model);
        CHECK(f && e);
        for (int b = 0; b < 12; b++) {
            uint32_t r = scenario_block(&sc);
            CHECK(fkf_step(f, sc.rows, r, NULL) == FKF_OK);
            CHECK(fkf_step(e, sc.rows, r, NULL) == FKF_OK);
        }
        outputs before, fo, eo;
        get_outputs(f, &before);
        fkf_summary sm0, sm1;
        fkf_counters cn0, cn1;
        fkf_sensor_result sr0[4], sr1[4];
        fkf_get_summary(f, &sm0);
        fkf_get_counters(f, &cn0);
        fkf_get_sensors(f, sr0, 4);

        CHECK(fkf_forecast(f, g) == FKF_OK);
        for (uint64_t i = 0; i < g; i++)
            CHECK(fkf_step(e, NULL, 0, NULL) == FKF_OK);
        get_outputs(f, &fo);
        get_outputs(e, &eo);
        printf("    g %llu: Var(position) %.6g -> %.6g\n", (unsigned long long)g,
               before.cov_s[0], fo.cov_s[0]);
        CHECK(rel_close("s", fo.s, eo.s, N, 1e-10));
        CHECK(rel_close("cov_s", fo.cov_s, eo.cov_s, N * N, 1e-10));
        CHECK(rel_close("cov_sc", fo.cross, eo.cross, N * M, 1e-10));
        CHECK(rel_close("x", fo.x, eo.x, N, 1e-10));
        CHECK(rel_close("C", fo.C, eo.C, N * N, 1e-10));
        CHECK(rel_close("D", fo.D, eo.D, N * M, 1e-10));
        /* the states did move: A is not the identity */
        CHECK(fo.cov_s[0] > before.cov_s[0] && fo.s[0] != before.s[0]);
        /* (2) the calibration: untouched by the forecast, bit for bit, and
         * the same (to rounding) as after the empty steps that evicted
         * nothing */
        CHECK(memcmp(fo.c, before.c, sizeof fo.c) == 0);
        CHECK(memcmp(fo.S, before.S, sizeof fo.S) == 0);
        CHECK(rel_close("c", fo.c, eo.c, M, 1e-10));
        CHECK(rel_close("cov_c", fo.S, eo.S, M * M, 1e-10));
        /* ... and nothing that describes the estimated blocks moved */
        fkf_get_summary(f, &sm1);
        fkf_get_counters(f, &cn1);
        fkf_get_sensors(f, sr1, 4);
        CHECK(memcmp(&sm0, &sm1, sizeof sm0) == 0);
        CHECK(memcmp(&cn0, &cn1, sizeof cn0) == 0);
        CHECK(memcmp(sr0, sr1, sizeof sr0) == 0);

        /* after the gap both filters go on alike */
        uint32_t r = scenario_block(&sc);
        CHECK(fkf_step(f, sc.rows, r, NULL) == FKF_OK);
        CHECK(fkf_step(e, sc.rows, r, NULL) == FKF_OK);
        get_outputs(f, &fo);
        get_outputs(e, &eo);
        CHECK(rel_close("s after", fo.s, eo.s, N, 1e-9));
        CHECK(rel_close("c after", fo.c, eo.c, M, 1e-9));
        CHECK(rel_close("cov_c after", fo.S, eo.S, M * M, 1e-9));
        fkf_destroy(f);
        fkf_destroy(e);
    }
}

/* One gap of g equals gaps that add up to g (the binary expansion is only
 * the route). */
static void test_forecast_splits(void)
{
    scenario sc;
    cv_scenario(&sc, 40, 50);
    fkf *f = make(&sc.model), *e = make(&sc.model);
    CHECK(f && e);
    for (int b = 0; b < 5; b++) {
        uint32_t r = scenario_block(&sc);
        CHECK(fkf_step(f, sc.rows, r, NULL) == FKF_OK);
        CHECK(fkf_step(e, sc.rows, r, NULL) == FKF_OK);
    }
    double C0[4];
    fkf_get_bias_free(f, NULL, C0);
    CHECK(fkf_forecast(f, 1000) == FKF_OK);
    CHECK(fkf_forecast(e, 999) == FKF_OK);
    CHECK(fkf_forecast(e, 1) == FKF_OK);
    outputs fo, eo;
    get_outputs(f, &fo);
    get_outputs(e, &eo);
    CHECK(rel_close("s", fo.s, eo.s, N, 1e-10));
    CHECK(rel_close("cov_s", fo.cov_s, eo.cov_s, N * N, 1e-10));
    CHECK(rel_close("cov_sc", fo.cross, eo.cross, N * M, 1e-10));
    /* closed form with A^g = [1 g; 0 1]: C_g(0,0) = C00 + 2 g C01 +
     * g^2 C11 + sum_{i<g} (Q00 + 2 i Q01 + i^2 Q11) */
    const double g = 1000;
    double noise = 0;
    for (int i = 0; i < 1000; i++)
        noise += sc.Q[0] + 2.0 * i * sc.Q[1] + (double)i * i * sc.Q[3];
    CHECK_CLOSE(fo.C[0] / (C0[0] + 2 * g * C0[1] + g * g * C0[3] + noise), 1.0, 1e-12);
    fkf_destroy(f);
    fkf_destroy(e);
}

/* A = I: C grows by g Q exactly; the largest gap allowed works. */
static void test_random_walk_growth(void)
{
    scenario sc;
    scenario_init(&sc, 41, 2, 4, 20);
    fkf *f = make(&sc.model);
    CHECK(f);
    for (int b = 0; b < 5; b++)
        CHECK(fkf_step(f, sc.rows, scenario_block(&sc), NULL) == FKF_OK);
    double s0[2], P0[4], s1[2], P1[4];
    fkf_get_state(f, s0, P0);
    CHECK(fkf_forecast(f, 12345) == FKF_OK);
    fkf_get_state(f, s1, P1);
    CHECK(memcmp(s0, s1, sizeof s0) == 0);
    CHECK_CLOSE(P1[0], P0[0] + 12345 * sc.Q[0], 1e-12);
    CHECK_CLOSE(P1[3], P0[3] + 12345 * sc.Q[3], 1e-12);
    CHECK_CLOSE(P1[1], P0[1], 1e-12);
    CHECK(fkf_forecast(f, FKF_MAX_FORECAST_BLOCKS) == FKF_OK);
    double P2[4];
    fkf_get_state(f, NULL, P2);
    CHECK_CLOSE(P2[0] / (P1[0] + (double)FKF_MAX_FORECAST_BLOCKS * sc.Q[0]), 1.0, 1e-15);
    fkf_destroy(f);
}

/* A gap is not a block of the window: an empty step takes a slot of a
 * moving window (its oldest block leaves), a forecast does not; with a
 * forgetting factor an empty step forgets, a forecast does not. */
static void test_gap_is_not_a_window_block(void)
{
    scenario sc;
    cv_scenario(&sc, 42, 3);
    fkf *f = make(&sc.model), *e = make(&sc.model);
    CHECK(f && e);
    for (int b = 0; b < 6; b++) {
        uint32_t r = scenario_block(&sc);
        CHECK(fkf_step(f, sc.rows, r, NULL) == FKF_OK);
        CHECK(fkf_step(e, sc.rows, r, NULL) == FKF_OK);
    }
    CHECK(fkf_forecast(f, 2) == FKF_OK);
    CHECK(fkf_step(e, NULL, 0, NULL) == FKF_OK);
    CHECK(fkf_step(e, NULL, 0, NULL) == FKF_OK);
    uint32_t r = scenario_block(&sc);
    fkf_summary sf, se;
    CHECK(fkf_step(f, sc.rows, r, &sf) == FKF_OK);
    CHECK(fkf_step(e, sc.rows, r, &se) == FKF_OK);
    CHECK(sf.dof_window == 3.0 * r); /* three blocks of data in the window */
    CHECK(se.dof_window == 1.0 * r); /* two of its slots went to the gap */
    CHECK(sf.block == 7 && se.block == 9);
    fkf_destroy(f);
    fkf_destroy(e);

    cv_scenario(&sc, 43, 0);
    sc.model.forgetting = 0.9;
    f = make(&sc.model);
    e = make(&sc.model);
    CHECK(f && e);
    for (int b = 0; b < 6; b++) {
        uint32_t r2 = scenario_block(&sc);
        CHECK(fkf_step(f, sc.rows, r2, NULL) == FKF_OK);
        CHECK(fkf_step(e, sc.rows, r2, NULL) == FKF_OK);
    }
    double S0[16], Sf[16], Se[16];
    fkf_get_cal(f, NULL, S0);
    CHECK(fkf_forecast(f, 5) == FKF_OK);
    for (int i = 0; i < 5; i++)
        CHECK(fkf_step(e, NULL, 0, NULL) == FKF_OK);
    fkf_get_cal(f, NULL, Sf);
    fkf_get_cal(e, NULL, Se);
    CHECK(memcmp(S0, Sf, sizeof S0) == 0);
    /* sensor 2's bias (on the position, with the reference): forgotten
     * by the empty steps, which widened it */
    CHECK(Se[10] > 1.1 * S0[10]);
    fkf_destroy(f);
    fkf_destroy(e);
}

/* (3) blocks = 0 changes nothing; (5) a static model: nothing to forecast;
 * NULL and a gap beyond the bound: FKF_EINVAL, nothing changes. */
static void test_noop_and_invalid(void)
{
    scenario sc;
    cv_scenario(&sc, 44, 10);
    fkf *f = make(&sc.model);
    CHECK(f);
    for (int b = 0; b < 4; b++)
        CHECK(fkf_step(f, sc.rows, scenario_block(&sc), NULL) == FKF_OK);
    size_t size;
    unsigned char *ref = scenario_checkpoint(f, &size);
    CHECK(ref);
    CHECK(fkf_forecast(f, 0) == FKF_OK);
    CHECK(state_is(f, ref, size));
    CHECK(fkf_forecast(NULL, 5) == FKF_EINVAL);
    CHECK(fkf_forecast(f, FKF_MAX_FORECAST_BLOCKS + 1) == FKF_EINVAL);
    CHECK(fkf_forecast(f, UINT64_MAX) == FKF_EINVAL);
    CHECK(state_is(f, ref, size));
    CHECK(fkf_forecast(f, 1) == FKF_OK);
    CHECK(!state_is(f, ref, size));
    free(ref);
    fkf_destroy(f);

    scenario st;
    scenario_init(&st, 45, 2, 4, 10);
    st.model.dynamics = FKF_STATIC;
    f = make(&st.model);
    CHECK(f);
    for (int b = 0; b < 4; b++)
        CHECK(fkf_step(f, st.rows, scenario_block(&st), NULL) == FKF_OK);
    ref = scenario_checkpoint(f, &size);
    CHECK(ref);
    CHECK(fkf_forecast(f, 1) == FKF_OK);
    CHECK(fkf_forecast(f, 1000) == FKF_OK);
    CHECK(state_is(f, ref, size));
    CHECK(fkf_forecast(f, FKF_MAX_FORECAST_BLOCKS + 1) == FKF_EINVAL);
    free(ref);
    fkf_destroy(f);
}

/* Failures leave the filter as it was: an unstable A over a long gap
 * overflows (FKF_ENUMERIC); A = 0 and Q = 0 leave no uncertainty at all,
 * which an empty step refuses as well (FKF_ENOTPD). */
static void test_failures_change_nothing(void)
{
    scenario sc;
    scenario_init(&sc, 46, 2, 4, 10);
    sc.A[0] = sc.A[3] = 2.0;
    fkf *f = make(&sc.model);
    CHECK(f);
    for (int b = 0; b < 3; b++)
        CHECK(fkf_step(f, sc.rows, scenario_block(&sc), NULL) == FKF_OK);
    size_t size;
    unsigned char *ref = scenario_checkpoint(f, &size);
    CHECK(ref);
    CHECK(fkf_forecast(f, 1u << 20) == FKF_ENUMERIC);
    CHECK(state_is(f, ref, size));
    CHECK(fkf_forecast(f, 10) == FKF_OK);
    free(ref);
    fkf_destroy(f);

    scenario z;
    scenario_init(&z, 47, 2, 4, 10);
    memset(z.A, 0, sizeof z.A);
    memset(z.Q, 0, sizeof z.Q);
    f = make(&z.model);
    fkf *e = make(&z.model);
    CHECK(f && e);
    ref = scenario_checkpoint(f, &size);
    CHECK(ref);
    CHECK(fkf_step(e, NULL, 0, NULL) == FKF_ENOTPD);
    CHECK(fkf_forecast(f, 3) == FKF_ENOTPD);
    CHECK(state_is(f, ref, size));
    free(ref);
    fkf_destroy(f);
    fkf_destroy(e);
}

int main(void)
{
    UNIT_RUN(test_forecast_equals_empty_steps);
    UNIT_RUN(test_forecast_splits);
    UNIT_RUN(test_random_walk_growth);
    UNIT_RUN(test_gap_is_not_a_window_block);
    UNIT_RUN(test_noop_and_invalid);
    UNIT_RUN(test_failures_change_nothing);
    return unit_summary("test_forecast");
}
