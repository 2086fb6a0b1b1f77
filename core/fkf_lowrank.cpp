/*
 * fkf_lowrank.cpp - a moving window's S from the last block's by low-rank
 * updates, where the window's information changed in few directions.
 *
 * In steady state the rows of the block that enters repeat those of the
 * block that leaves (same sensors, same sigmas): their F'WF cancel, and
 * the window information changes by
 *   N_t - N_old = Gf_t'Gf_t + T_old'T_old - T_t'T_t - Gf_old'Gf_old
 * (fkf-math.md, the ring's structured form), rank 4 n for a dynamic
 * model, 2 n static, plus one rank-one term per row that does not repeat.
 * With k such columns, S = I^-1 follows from the previous block's S by
 * Woodbury's identity in O(m^2 k) instead of the O(m^3) Cholesky factor
 * and inverse; worth it where k is a small part of m (LOWRANK_FRACTION).
 *
 * One indefinite Woodbury step, S_new = S - Y K^-1 Y' with Y = S U and
 * K = C^-1 + U'Y (k x k, LU with pivoting), on the change written as
 * pairs p d' + d p' (change_columns), whose rounding is that of the
 * change rather than of the two informations it is the difference of:
 * split into an added and a removed part, the same update loses all its
 * digits where the states absorb most of the rows' information (sensors
 * whose biases only the prior separates from the states, T'T ~ F'WF).
 * Taken only where the window's normal equations hold at the result as
 * closely as after a fresh solve (normal_residual), and every
 * LOWRANK_REFRESH blocks the window is solved afresh, so that the
 * updates' rounding never accumulates over more than that many blocks.
 */
#include "fkf_impl.hpp"

#include <cmath>
#include <cstring>

namespace fkf_core {

using Eigen::Lower;

/* Row qa of form a and row qb of form b are the same: same columns,
 * bit-identical coefficients (their F'WF then cancel exactly). */
static bool same_row(const fkf_filter *f, const BlockForm &a, uint32_t qa, const BlockForm &b,
                     uint32_t qb)
{
    const size_t T = f->max_terms;
    return std::memcmp(a.g + qa * T, b.g + qb * T, T * sizeof(double)) == 0 &&
           std::memcmp(a.col + qa * T, b.col + qb * T, T * sizeof(uint32_t)) == 0;
}

/* A row's order in a block: its first term's column (the assembler emits
 * rows by sensor, so by column); a row without terms carries nothing. */
static uint32_t row_key(const fkf_filter *f, const BlockForm &b, uint32_t q)
{
    for (uint32_t t = 0; t < f->max_terms; t++)
        if (b.g[q * f->max_terms + t] != 0)
            return b.col[q * f->max_terms + t];
    return UINT32_MAX;
}

/* Appends row q of form b to U as a signed column (zero but its terms);
 * false once U holds f->lr_max columns. */
static bool add_row(fkf_filter *f, const BlockForm &b, uint32_t q, double sign, uint32_t *c)
{
    const size_t T = f->max_terms, m = f->m;
    if (*c >= f->lr_max)
        return false;
    double *u = f->lr_U + *c * m;
    std::memset(u, 0, m * sizeof(double));
    for (size_t t = 0; t < T; t++)
        u[b.col[q * T + t]] += b.g[q * T + t];
    f->lr_sign[(*c)++] = sign;
    return true;
}

/* The change of the window's information, I_new = I + U C U', into
 * f->lr_U and f->lr_sign; returns the columns k (0: more than lr_max).
 * Each pair of n rows, one entering (a) and one leaving (b) - the
 * forecast rows Gf of the new block and the old, the top rows T of the
 * old block and the new - as p = (a + b) / sqrt 2, d = (a - b) / sqrt 2,
 * a a' - b b' = p d' + d p' (C's off-diagonal identity blocks: when the
 * block repeats, d is small and so is the update's rounding, where a a'
 * and b b' apart could be far larger than the change); then one signed
 * column per row that does not repeat (C's diagonal), the two blocks'
 * rows merged in their order so that a row missing from one of them
 * costs one column, not all the rows after it. */
static uint32_t change_columns(fkf_filter *f, uint32_t *pairs)
{
    const uint32_t n = f->n, m = f->m;
    const uint32_t slot = f->head->ring_head;
    const BlockForm &nw = f->blk;
    const BlockForm old = ring_slot(f, slot);
    const uint32_t rn = uint32_t(f->blk_rows), ro = uint32_t(f->ring_rows[slot]);
    const uint32_t P = f->lr_rows; /* layout: lr_max >= 2 lr_rows */
    MatMap U(f->lr_U, m, 2 * P);
    const CMatMap Xn(nw.X, f->lr_rows, m), Xo(old.X, f->lr_rows, m);
    const double h = std::sqrt(0.5);
    const auto pair = [&](uint32_t at, const auto &a, const auto &b) {
        U.middleCols(at, n) = h * (a + b).transpose();
        U.middleCols(P + at, n) = h * (a - b).transpose();
    };
    if (P > n) /* dynamic: the forecast rows */
        pair(n, Xn.topRows(n), Xo.topRows(n));
    pair(0, Xo.bottomRows(n), Xn.bottomRows(n));
    uint32_t c = 2 * P, i = 0, j = 0;
    while (i < rn || j < ro) {
        if (i < rn && j < ro && same_row(f, nw, i, old, j)) {
            i++, j++;
            continue;
        }
        const uint32_t ki = i < rn ? row_key(f, nw, i) : UINT32_MAX;
        const uint32_t kj = j < ro ? row_key(f, old, j) : UINT32_MAX;
        const bool take_new = j >= ro || (i < rn && ki <= kj);
        const BlockForm &b = take_new ? nw : old;
        const uint32_t q = take_new ? i++ : j++;
        if ((take_new ? ki : kj) != UINT32_MAX && !add_row(f, b, q, take_new ? 1.0 : -1.0, &c))
            return 0;
    }
    *pairs = P;
    return c;
}

/* LU with partial pivoting of the k x k K in place (K = P' L U, L unit
 * lower; perm[j]: the row swapped with row j at step j); false at a
 * zero or non-finite pivot.  By hand: Eigen's takes its permutation from
 * the heap. */
static bool lu_in_place(MatMap &K, uint32_t *perm)
{
    const uint32_t k = uint32_t(K.rows());
    for (uint32_t j = 0; j < k; j++) {
        uint32_t p = j;
        for (uint32_t i = j + 1; i < k; i++)
            if (std::fabs(K(i, j)) > std::fabs(K(p, j)))
                p = i;
        perm[j] = p;
        const double piv = K(p, j);
        if (!(std::fabs(piv) > 0) || !std::isfinite(piv))
            return false;
        if (p != j)
            K.row(j).swap(K.row(p));
        for (uint32_t i = j + 1; i < k; i++)
            K(i, j) /= piv;
        for (uint32_t c = j + 1; c < k; c++) {
            const double u = K(j, c);
            for (uint32_t i = j + 1; i < k; i++)
                K(i, c) -= K(i, j) * u;
        }
    }
    return true;
}

/* Residual of the window's normal equations at the update's solution,
 * max(|I cn - rhs| / |rhs|, |I (S z) - z| / |z|) for a fixed probe z of
 * +-1: a fresh Cholesky solve leaves about eps cond(I); the update is
 * taken where it leaves no more than LOWRANK_RESIDUAL_MAX. */
static double normal_residual(fkf_filter *f)
{
    const uint32_t m = f->m;
    /* out += I x from I's lower triangle (window_info writes no more), by
     * columns: Eigen's symmetric and triangular products trip GCC's
     * maybe-uninitialized */
    const MatMap I(f->info, m, m);
    const auto times_I = [&I, m](const auto &x, VecMap &out) {
        for (uint32_t j = 0; j < m; j++) {
            const auto below = I.col(j).tail(m - j - 1);
            out[j] += I(j, j) * x[j] + below.dot(x.tail(m - j - 1));
            out.tail(m - j - 1) += x[j] * below;
        }
    };
    VecMap z(f->lr_probe, m), w(f->lr_probe + m, m), r(f->lr_probe + 2 * size_t(m), m);
    for (uint32_t j = 0; j < m; j++)
        z[j] = (j * 2654435761u) & 0x100 ? 1.0 : -1.0;
    w.noalias() = MatMap(f->Sn, m, m) * z;
    r = -z;
    times_I(w, r);
    const double rs = r.norm() / z.norm();
    r = -VecMap(f->rhs, m);
    times_I(VecMap(f->cn, m), r);
    const double rb = VecMap(f->rhs, m).norm();
    const double rc = rb > 0 ? r.norm() / rb : r.norm();
    return std::fmax(rs, rc);
}

bool lowrank_window_solve(fkf_filter *f)
{
    if (!f->window || !f->lr_max || f->head->block % LOWRANK_REFRESH == 0)
        return false;
    uint32_t P;
    const uint32_t k = change_columns(f, &P);
    if (!k)
        return false;
    const uint32_t m = f->m;
    /* S_new = S - Y K^-1 Y', Y = S U, K = C^-1 + U'Y (C^-1 = C) */
    const MatMap S(f->S, m, m), U(f->lr_U, m, k);
    MatMap Sn(f->Sn, m, m), Y(f->lr_Y, m, k), X(f->lr_X, k, m), K(f->lr_K, k, k);
    Y.noalias() = S * U;
    K.noalias() = U.transpose() * Y;
    for (uint32_t j = 0; j < P; j++) {
        K(j, P + j) += 1.0;
        K(P + j, j) += 1.0;
    }
    for (uint32_t j = 2 * P; j < k; j++)
        K(j, j) += f->lr_sign[j];
    if (!lu_in_place(K, f->lr_perm))
        return false;
    X = Y.transpose();
    for (uint32_t j = 0; j < k; j++)
        if (f->lr_perm[j] != j)
            X.row(j).swap(X.row(f->lr_perm[j]));
    K.triangularView<Eigen::UnitLower>().solveInPlace(X);
    K.triangularView<Eigen::Upper>().solveInPlace(X);
    /* symmetric: the lower triangle, then its mirror */
    Sn.triangularView<Lower>() = S;
    Sn.triangularView<Lower>() -= Y * X;
    Sn.triangularView<Eigen::StrictlyUpper>() = Sn.transpose();
    VecMap(f->cn, m).noalias() = Sn * VecMap(f->rhs, m);
    return normal_residual(f) <= LOWRANK_RESIDUAL_MAX;
}

} // namespace fkf_core
