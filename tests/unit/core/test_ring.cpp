/*
 * test_ring.cpp - the moving window's ring in its structured form (issue
 * 12): its memory grows per block as m + 2 n m numbers (the rows' terms
 * and [Gf; T]), not m^2 / 2; a checkpoint whose ring would make the
 * filter write outside its matrices is refused, checksum or not; the
 * low-rank update from the last block's S checks what it takes; a
 * window without it keeps Cov(c) as its inverse factor, and a checkpoint
 * claiming that form where the filter makes none is refused.
 * White-box: it reads the filter's layout (fkf_impl.hpp) to find the
 * ring in a checkpoint.
 */
extern "C" {
#include "../support/scenario.h"
#include "../support/unit.h"
}
#include "../../../core/fkf_impl.hpp"

#include <cmath>
#include <cstdlib>
#include <cstring>

/* Bytes the model needs per window slot, from the public size. */
static double bytes_per_slot(scenario &sc, uint32_t w1, uint32_t w2)
{
    sc.model.window = w1;
    const double a = double(fkf_memory_size(&sc.model));
    sc.model.window = w2;
    const double b = double(fkf_memory_size(&sc.model));
    return (b - a) / (w2 - w1);
}

static void test_ring_memory_per_block(void)
{
    scenario sc;
    scenario_init(&sc, 5, 2, SC_MAX_SENSORS, 10);
    sc.model.max_terms = 1; /* the rows have one term each */
    const double n = sc.model.n_states, m = sc.model.n_cal;
    const double rows = sc.model.max_rows, terms = sc.model.max_terms, k = sc.k;
    const double per = bytes_per_slot(sc, 100, 1100);
    /* X (2 n x m), the terms (coefficient and column), b, objective,
     * rows, two statistics per sensor; each array 64-byte aligned */
    const double expect = 8 * (2 * n * m) + rows * terms * (8 + 4) + 8 * (m + 2 + 2 * k);
    CHECK(std::fabs(per - expect) <= 1.0);
    /* a static model keeps no forecast rows: X is n x m */
    sc.model.dynamics = FKF_STATIC;
    const double per_static = bytes_per_slot(sc, 100, 1100);
    CHECK(std::fabs(per_static - (expect - 8 * n * m)) <= 1.0);
    /* where m > 4 n, the information's part less than the packed
     * m (m + 1) / 2 it replaced */
    CHECK(per - 8 * (m + 2 + 2 * k) < 8 * m * (m + 1) / 2);
}

/* The checkpoint's checksum: FNV-1a, 64 bits (the core's own is not
 * exported from its per-instruction-set objects). */
static uint64_t fnv1a(const unsigned char *p, size_t len)
{
    uint64_t h = 1469598103934665603ULL;
    for (size_t i = 0; i < len; i++) {
        h ^= p[i];
        h *= 1099511628211ULL;
    }
    return h;
}

/* A checkpoint of f with one of its bytes at `offset` in the payload set
 * to `value` (size bytes), its checksum made right again. */
static unsigned char *tampered(const fkf *f, size_t offset, const void *value, size_t size,
                               size_t *ck_size)
{
    unsigned char *ck = scenario_checkpoint(f, ck_size);
    if (!ck)
        return nullptr;
    const size_t header = *ck_size - f->persist_size - sizeof(uint64_t);
    std::memcpy(ck + header + offset, value, size);
    const uint64_t sum = fnv1a(ck, header + f->persist_size);
    std::memcpy(ck + header + f->persist_size, &sum, sizeof sum);
    return ck;
}

static void test_ring_restore_checks_slots(void)
{
    scenario sc;
    scenario_init(&sc, 6, 2, 6, 4);
    fkf *f = nullptr, *g = nullptr;
    CHECK(fkf_create(&sc.model, nullptr, 0, &f) == FKF_OK);
    CHECK(fkf_create(&sc.model, nullptr, 0, &g) == FKF_OK);
    for (int b = 0; b < 6; b++)
        CHECK(fkf_step(f, sc.rows, scenario_block(&sc), nullptr) == FKF_OK);
    const size_t col_at = reinterpret_cast<unsigned char *>(f->ring_col) - f->persist;
    const size_t rows_at = reinterpret_cast<unsigned char *>(f->ring_rows) - f->persist;
    size_t size;

    /* unchanged (a column written as it is): taken */
    unsigned char *ck = tampered(f, col_at, f->ring_col, sizeof(uint32_t), &size);
    CHECK(ck && fkf_restore(g, ck, size) == FKF_OK);
    CHECK(scenario_same_state(f, g));
    std::free(ck);

    /* a term's column past m in slot 1 */
    const uint32_t bad_col = f->m;
    const size_t slot1 = size_t(f->max_rows) * f->max_terms * sizeof(uint32_t);
    ck = tampered(f, col_at + slot1, &bad_col, sizeof bad_col, &size);
    CHECK(ck && fkf_restore(g, ck, size) == FKF_EFORMAT);
    std::free(ck);

    /* a slot with more rows than a block takes, or a fraction of one */
    const double bad_rows[] = {double(f->max_rows) + 1, 1.5, -1, NAN};
    for (double r : bad_rows) {
        ck = tampered(f, rows_at + 2 * sizeof(double), &r, sizeof r, &size);
        CHECK(ck && fkf_restore(g, ck, size) == FKF_EFORMAT);
        std::free(ck);
    }
    /* g refused them all: it still steps like f */
    const uint32_t r = scenario_block(&sc);
    CHECK(fkf_step(f, sc.rows, r, nullptr) == FKF_OK);
    CHECK(fkf_step(g, sc.rows, r, nullptr) == FKF_OK);
    CHECK(scenario_same_state(f, g));
    fkf_destroy(f);
    fkf_destroy(g);
}

/* The window's low-rank update (core/fkf_lowrank.cpp) starts from the
 * last block's S.  From a checkpoint whose S is not that of its
 * information (tampered, its checksum made right), the update's check of
 * the normal equations refuses the result and the block is solved afresh:
 * the same c and Cov(c) as a filter with the right S that took the
 * update. */
static void test_low_rank_refuses_a_wrong_S(void)
{
    scenario sc;
    scenario_init(&sc, 7, 1, 30, 4); /* m = 30: up to 5 columns, 4 needed */
    sc.model.max_terms = 1;
    fkf *f = nullptr, *g = nullptr;
    CHECK(fkf_create(&sc.model, nullptr, 0, &f) == FKF_OK);
    CHECK(fkf_create(&sc.model, nullptr, 0, &g) == FKF_OK);
    for (int b = 0; b < 10; b++)
        CHECK(fkf_step(f, sc.rows, scenario_block(&sc), nullptr) == FKF_OK);
    fkf_counters cf, cg;
    CHECK(fkf_get_counters(f, &cf) == FKF_OK);
    CHECK(cf.low_rank == 6); /* blocks 4 to 9: the window full */
    const uint32_t m = f->m;
    const double wrong = 1.5 * f->S[m + 1];
    const size_t at = reinterpret_cast<unsigned char *>(f->S + m + 1) - f->persist;
    size_t size;
    unsigned char *ck = tampered(f, at, &wrong, sizeof wrong, &size);
    CHECK(ck && fkf_restore(g, ck, size) == FKF_OK);
    std::free(ck);

    const uint32_t r = scenario_block(&sc);
    CHECK(fkf_step(f, sc.rows, r, nullptr) == FKF_OK);
    CHECK(fkf_step(g, sc.rows, r, nullptr) == FKF_OK);
    CHECK(fkf_get_counters(f, &cf) == FKF_OK && cf.low_rank == 7);
    CHECK(fkf_get_counters(g, &cg) == FKF_OK && cg.low_rank == 6);
    static double c_f[30], c_g[30], S_f[900], S_g[900];
    CHECK(fkf_get_cal(f, c_f, S_f) == FKF_OK && fkf_get_cal(g, c_g, S_g) == FKF_OK);
    for (uint32_t j = 0; j < m; j++)
        CHECK_CLOSE(c_f[j], c_g[j], 1e-9);
    for (uint32_t j = 0; j < m * m; j++)
        CHECK_CLOSE(S_f[j], S_g[j], 1e-9);
    fkf_destroy(f);
    fkf_destroy(g);
}

/* Which form the committed Cov(c) is in: a window that never takes the
 * low-rank update, and forgetting, keep the inverse factor (cov_factor
 * 1), a low-rank window all of S.  A checkpoint claiming the factor where
 * the filter makes none is refused; one in factor form continues bit for
 * bit. */
static void test_cov_factor_form(void)
{
    scenario sc;
    scenario_init(&sc, 8, 2, 6, 4); /* m = 6: no low-rank update */
    fkf *f = nullptr, *g = nullptr, *fg = nullptr, *lr = nullptr;
    CHECK(fkf_create(&sc.model, nullptr, 0, &f) == FKF_OK);
    CHECK(fkf_create(&sc.model, nullptr, 0, &g) == FKF_OK);
    CHECK(f->head->cov_factor == 0); /* the prior: diagonal S */
    for (int b = 0; b < 6; b++)
        CHECK(fkf_step(f, sc.rows, scenario_block(&sc), nullptr) == FKF_OK);
    CHECK(f->head->cov_factor == 1);
    /* Li lower triangular: its strict upper triangle zero */
    for (uint32_t j = 1; j < f->m; j++)
        for (uint32_t i = 0; i < j; i++)
            CHECK(f->S[size_t(j) * f->m + i] == 0);
    const size_t at = reinterpret_cast<unsigned char *>(&f->head->cov_factor) - f->persist;
    size_t size;
    const uint32_t two = 2, zero = 0, one = 1;
    unsigned char *ck = tampered(f, at, &two, sizeof two, &size);
    CHECK(ck && fkf_restore(g, ck, size) == FKF_EFORMAT);
    std::free(ck);
    ck = tampered(f, at, &one, sizeof one, &size);
    CHECK(ck && fkf_restore(g, ck, size) == FKF_OK);
    std::free(ck);
    for (int b = 0; b < 3; b++) {
        const uint32_t r = scenario_block(&sc);
        CHECK(fkf_step(f, sc.rows, r, nullptr) == FKF_OK);
        CHECK(fkf_step(g, sc.rows, r, nullptr) == FKF_OK);
    }
    CHECK(scenario_same_state(f, g));

    scenario_init(&sc, 8, 2, 6, 0);
    sc.model.forgetting = 0.9;
    CHECK(fkf_create(&sc.model, nullptr, 0, &fg) == FKF_OK);
    for (int b = 0; b < 3; b++)
        CHECK(fkf_step(fg, sc.rows, scenario_block(&sc), nullptr) == FKF_OK);
    CHECK(fg->head->cov_factor == 1);

    scenario_init(&sc, 7, 1, 30, 4); /* as test_low_rank_refuses_a_wrong_S */
    sc.model.max_terms = 1;
    CHECK(fkf_create(&sc.model, nullptr, 0, &lr) == FKF_OK);
    for (int b = 0; b < 10; b++)
        CHECK(fkf_step(lr, sc.rows, scenario_block(&sc), nullptr) == FKF_OK);
    CHECK(lr->lr_max > 0 && lr->head->cov_factor == 0);
    ck = tampered(lr, at, &one, sizeof one, &size);
    CHECK(ck && fkf_restore(lr, ck, size) == FKF_EFORMAT);
    std::free(ck);
    ck = tampered(lr, at, &zero, sizeof zero, &size);
    CHECK(ck && fkf_restore(lr, ck, size) == FKF_OK);
    std::free(ck);
    fkf_destroy(f);
    fkf_destroy(g);
    fkf_destroy(fg);
    fkf_destroy(lr);
}

int main(void)
{
    UNIT_RUN(test_ring_memory_per_block);
    UNIT_RUN(test_ring_restore_checks_slots);
    UNIT_RUN(test_low_rank_refuses_a_wrong_S);
    UNIT_RUN(test_cov_factor_form);
    return unit_summary("core ring");
}
