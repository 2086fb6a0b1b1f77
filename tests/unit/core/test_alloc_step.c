/*
 * test_alloc_step.c - fkf_step and fkf_forecast allocate nothing: this
 * binary counts heap allocations (alloc_count.h) while a step or a
 * forecast runs.  Built without sanitizers, which interpose the same symbols; the
 * sanitized build checks the same with Eigen's EIGEN_RUNTIME_NO_MALLOC.
 */
#include "alloc_count.h"
#include "fkf.h"
#include "scenario.h"
#include "unit.h"

#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>

static void test_interposition_works(void)
{
    counting = 1;
    allocations = 0;
    void *p = malloc(16);
    counting = 0;
    free(p);
    CHECK(allocations == 1);
}

/* reopen: also an fkf_reopen every few blocks (counted too). */
static long steps_allocations(scenario *sc, int blocks, int spike, int empty_blocks, int reopen)
{
    fkf *f = NULL;
    if (fkf_create(&sc->model, NULL, 0, &f) != FKF_OK)
        return -1;
    long total = 0;
    for (int b = 0; b < blocks; b++) {
        uint32_t r = scenario_block(sc);
        if (spike && b % 7 == 3)
            sc->rows[1].value += 50; /* exercises snooping's re-solve */
        if (b % 11 == 5)
            sc->rows[2].value = NAN;
        counting = 1;
        allocations = 0;
        if (reopen && b % 5 == 2 && fkf_reopen(f, (uint32_t)b % sc->model.n_cal, 0.1) != FKF_OK)
            total += 1000000;
        int err = fkf_step(f, sc->rows, empty_blocks && b % 13 == 12 ? 0 : r, NULL);
        counting = 0;
        total += allocations;
        if (err)
            total += 1000000;
        if (b % 9 == 4) {
            /* a downtime forecast between blocks: 1, 2, ... 2^b-ish gaps */
            counting = 1;
            allocations = 0;
            err = fkf_forecast(f, ((uint64_t)1 << (b % 31)) + (uint64_t)b);
            counting = 0;
            total += allocations;
            if (err)
                total += 1000000;
        }
    }
    fkf_destroy(f);
    return total;
}

static void test_dynamic_window_no_allocation(void)
{
    scenario sc;
    scenario_init(&sc, 21, 4, 16, 9);
    CHECK(steps_allocations(&sc, 40, 1, 1, 0) == 0);
}

static void test_forgetting_no_allocation(void)
{
    scenario sc;
    scenario_init(&sc, 22, 3, 12, 0);
    sc.model.forgetting = 0.98;
    sc.model.reweight = 1;
    CHECK(steps_allocations(&sc, 40, 1, 1, 0) == 0);
}

/* Random-walk terms: the collapse at every block, reopens, gaps. */
static void test_walk_no_allocation(void)
{
    scenario sc;
    scenario_init(&sc, 24, 3, 12, 0);
    double walk[SC_MAX_SENSORS] = {0};
    walk[1] = 1e-4;
    walk[5] = 1e-3;
    sc.model.c_walk = walk;
    sc.model.forgetting = 0.995;
    CHECK(steps_allocations(&sc, 40, 1, 1, 1) == 0);
    sc.model.dynamics = FKF_STATIC;
    CHECK(steps_allocations(&sc, 20, 1, 0, 1) == 0);
}

/* Re-admission: misclosure rings, the step test and its re-opening.  A
 * sensor 100 sigma off from its prior is rejected, found as a step and
 * used again, each block counted. */
static void test_readmit_no_allocation(void)
{
    scenario sc;
    scenario_init(&sc, 25, 3, 12, 0);
    int32_t bias_col[SC_MAX_SENSORS];
    for (uint32_t s = 0; s < sc.k; s++)
        bias_col[s] = sc.has_bias[s] ? (int32_t)s : -1;
    sc.model.bias_col = bias_col;
    sc.model.readmit_blocks = 4;
    sc.bias[4] += 100 * sc.c_sigma[4];
    CHECK(steps_allocations(&sc, 40, 1, 1, 0) == 0);
    /* the same run again, to see that it took the path counted above */
    scenario_init(&sc, 25, 3, 12, 0);
    sc.model.bias_col = bias_col;
    sc.model.readmit_blocks = 4;
    sc.bias[4] += 100 * sc.c_sigma[4];
    fkf *f = NULL;
    CHECK(fkf_create(&sc.model, NULL, 0, &f) == FKF_OK);
    fkf_sensor_result res[SC_MAX_SENSORS];
    for (int b = 0; b < 12; b++)
        CHECK(fkf_step(f, sc.rows, scenario_block(&sc), NULL) == FKF_OK);
    CHECK(fkf_get_sensors(f, res, sc.k) == FKF_OK);
    CHECK(res[4].steps >= 1 && res[4].readmissions >= 1);
    fkf_destroy(f);
}

static void test_static_no_allocation(void)
{
    scenario sc;
    scenario_init(&sc, 23, 2, 10, 20);
    sc.model.dynamics = FKF_STATIC;
    CHECK(steps_allocations(&sc, 40, 1, 0, 0) == 0);
}

/* Large enough that Eigen switches to its blocked level-3 kernels (and
 * a moving window to its low-rank update); walk: forgetting with a few random-walk terms (the collapse's LLT and
 * triangular solves of m x m). */
static void large_model(int walk)
{
    enum { N = 8, K = 200 };
    static double A[N * N], Q[N * N], P0[N * N], cs[K], H[K][N];
    static fkf_term term[K];
    static fkf_row rows[K];
    for (int i = 0; i < N; i++) {
        A[i * N + i] = 1;
        Q[i * N + i] = 0.01;
        P0[i * N + i] = 10;
    }
    for (int s = 0; s < K; s++) {
        cs[s] = 1;
        H[s][s % N] = 1;
        term[s] = (fkf_term){.col = s, .kind = FKF_TERM_LINEAR, .coef = 1};
        rows[s] = (fkf_row){.sensor = s, .sigma = 0.1, .h = H[s], .n_terms = s ? 1 : 0,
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
    m.window = 4;
    static double cw[K];
    if (walk) {
        for (int s = 0; s < K; s++)
            cw[s] = s % 50 == 7 ? 1e-4 : 0.0;
        m.window = 0;
        m.c_walk = cw;
    }
    fkf *f = NULL;
    CHECK(fkf_create(&m, NULL, 0, &f) == FKF_OK);
    long total = 0;
    for (int b = 0; b < 6; b++) {
        for (int s = 0; s < K; s++)
            rows[s].value = 0.01 * ((s * 7919 + b * 104729) % 17);
        counting = 1;
        allocations = 0;
        CHECK(fkf_step(f, rows, K, NULL) == FKF_OK);
        counting = 0;
        total += allocations;
    }
    /* the window's low-rank update ran (blocks 4 and 5: the same rows as
     * the blocks leaving, rank 4 n = 32 <= 200 / 6) */
    fkf_counters cn;
    CHECK(fkf_get_counters(f, &cn) == FKF_OK);
    CHECK(walk || cn.low_rank == 2);
    counting = 1;
    allocations = 0;
    int err = fkf_forecast(f, 123457);
    counting = 0;
    total += allocations;
    CHECK(err == FKF_OK);
    if (walk) {
        counting = 1;
        allocations = 0;
        err = fkf_reopen(f, 3, 0.5);
        counting = 0;
        total += allocations;
        CHECK(err == FKF_OK);
    }
    fkf_destroy(f);
    CHECK(total == 0);
}

static void test_large_model_no_allocation(void)
{
    large_model(0);
}

static void test_large_walk_model_no_allocation(void)
{
    large_model(1);
}

int main(void)
{
    UNIT_RUN(test_interposition_works);
    UNIT_RUN(test_dynamic_window_no_allocation);
    UNIT_RUN(test_forgetting_no_allocation);
    UNIT_RUN(test_static_no_allocation);
    UNIT_RUN(test_walk_no_allocation);
    UNIT_RUN(test_readmit_no_allocation);
    UNIT_RUN(test_large_model_no_allocation);
    UNIT_RUN(test_large_walk_model_no_allocation);
    return unit_summary("test_alloc_step");
}
