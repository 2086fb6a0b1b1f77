/*
 * fkf_inverse.cpp - the window's information factorised (Cholesky) and
 * the covariance S = (L L')^-1 from its lower triangular factor L.
 *
 * The factor by column blocks of 32 (right-looking: the diagonal block,
 * a triangular solve for the panel below it, a rank update of the
 * trailing matrix): Eigen's LLT picks blocks of m / 8, 16 at m = 128,
 * where its rank updates are shallow; 32 is ~20 % faster there and no
 * slower at 512.
 *
 * Solving L L' S = I column by column treats the identity as a dense
 * right-hand side: two triangular solves of m columns, 2 m^3 flops.  The
 * inverse of a triangular matrix is triangular, and so is each partial
 * product below, which leaves a third of the work (LAPACK's potri does
 * the same):
 *   L^-1 in place, by column blocks from the last (LAPACK's trtri): a
 *     block's rows below its diagonal block are L^-1's trailing part
 *     (already inverted) times them times the inverse of the diagonal
 *     block, so nearly all of the m^3 / 3 flops are matrix products
 *     (1.4x as fast here as triangular solves on the identity's columns,
 *     at m = 128 and at 1024);
 *   S = L^-T L^-1 by rank updates with row blocks of L^-1, each only over
 *     the leading columns where it is nonzero (m^3 / 3), then mirrored.
 * The same numbers to rounding.
 *
 * Where nothing in a step needs all of S (a moving window solved
 * afresh, the forgetting factor: fkf-math.md, "Cov(c) in factor form";
 * not a window's low-rank update, which starts from S), the step stops
 * after L^-1 and keeps it as Cov(c): its entries are dot products of two
 * of its columns (cov_entry), D S = (D L^-T) L^-1 two triangular
 * products, and S itself is formed (tri_gram_lower) only when asked for.
 */
#include "fkf_impl.hpp"

#include <algorithm>

namespace fkf_core {

static const uint32_t CHOLESKY_BLOCK = 32;
static const uint32_t TRTRI_BLOCK = SPD_INVERSE_TMP_COLS;
static const uint32_t PRODUCT_BLOCK = 16; /* 16 to 64 measured within 10 % at m = 128 to 1024 */

/* The b x b lower triangular block D := D^-1 in place (LAPACK's trti2):
 * by columns from the last, [d 0; v D22]^-1 = [1/d 0; -D22^-1 v / d
 * D22^-1], where D22^-1 is in place already: a triangular
 * matrix-vector product per column (into tmp, b doubles). */
template <typename Block>
static void invert_diagonal_block(Block D, uint32_t b, double *tmp)
{
    for (uint32_t j = b; j-- > 0;) {
        const double d = 1.0 / D(j, j);
        D(j, j) = d;
        const uint32_t rest = b - j - 1;
        if (rest) {
            VecMap t(tmp, rest);
            t.noalias() = D.bottomRightCorner(rest, rest).template triangularView<Eigen::Lower>() *
                          D.col(j).tail(rest);
            D.col(j).tail(rest) = -d * t;
        }
    }
}

bool spd_cholesky_lower(double *Ap, uint32_t m)
{
    MatMap A(Ap, m, m);
    for (uint32_t k = 0; k < m; k += CHOLESKY_BLOCK) {
        const uint32_t b = std::min(CHOLESKY_BLOCK, m - k), q = m - k - b;
        auto A11 = A.block(k, k, b, b);
        for (uint32_t j = 0; j < b; j++) {
            const double d2 = A11(j, j) - A11.row(j).head(j).squaredNorm();
            if (!(d2 > 0)) /* also NaN */
                return false;
            const double d = std::sqrt(d2);
            A11(j, j) = d;
            if (j + 1 < b) {
                auto below = A11.col(j).tail(b - j - 1);
                below.noalias() -= A11.block(j + 1, 0, b - j - 1, j) * A11.row(j).head(j).transpose();
                below /= d;
            }
        }
        if (q) {
            auto A21 = A.block(k + b, k, q, b);
            A11.triangularView<Eigen::Lower>().transpose().solveInPlace<Eigen::OnTheRight>(A21);
            A.block(k + b, k + b, q, q).selfadjointView<Eigen::Lower>().rankUpdate(A21, -1.0);
        }
    }
    return true;
}

/* L := L^-1 in place (strict upper triangle zeroed).  tmp: m x
 * TRTRI_BLOCK doubles (their first (m - TRTRI_BLOCK) x TRTRI_BLOCK). */
void tri_inverse_lower(double *Lp, uint32_t m, double *tmp)
{
    MatMap L(Lp, m, m);
    const uint32_t blocks = (m + TRTRI_BLOCK - 1) / TRTRI_BLOCK;
    for (uint32_t jb = blocks; jb-- > 0;) {
        const uint32_t j0 = jb * TRTRI_BLOCK, b = std::min(TRTRI_BLOCK, m - j0);
        const uint32_t r0 = j0 + b, q = m - r0;
        if (q) {
            /* L21 := -L22^-1 L21 L11^-1: first T = L22^-1 L21 (L22^-1 in
             * place already), then L21 = -T L11^-1 by a solve with L11
             * from the right (L11 still the factor's block here) */
            MatMap T(tmp, q, b);
            T.noalias() = L.block(r0, r0, q, q).triangularView<Eigen::Lower>() * L.block(r0, j0, q, b);
            L.block(j0, j0, b, b).triangularView<Eigen::Lower>().solveInPlace<Eigen::OnTheRight>(T);
            L.block(r0, j0, q, b) = -T;
        }
        invert_diagonal_block(L.block(j0, j0, b, b), b, tmp);
    }
    L.triangularView<Eigen::StrictlyUpper>().setZero();
}

/* S = Li' Li, full and symmetric, into Sp from the lower triangular Li
 * (strict upper triangle zero): the sum over row blocks of Li' Li; row
 * block [k0, k0 + b) of Li is zero right of column k0 + b. */
void tri_gram_lower(const double *Lip, uint32_t m, double *Sp)
{
    const CMatMap Li(Lip, m, m);
    MatMap S(Sp, m, m);
    S.setZero();
    for (uint32_t k0 = 0; k0 < m; k0 += PRODUCT_BLOCK) {
        const uint32_t b = std::min(PRODUCT_BLOCK, m - k0), c = k0 + b;
        S.topLeftCorner(c, c).selfadjointView<Eigen::Lower>().rankUpdate(
            Li.block(k0, 0, b, c).transpose());
    }
    S.triangularView<Eigen::StrictlyUpper>() = S.transpose();
}

void spd_inverse_lower(double *Lp, uint32_t m, double *Sp, double *tmp)
{
    tri_inverse_lower(Lp, m, tmp);
    tri_gram_lower(Lp, m, Sp);
}

double cov_entry(const double *S, uint32_t m, bool factor, uint32_t a, uint32_t b)
{
    if (!factor)
        return S[size_t(b) * m + a];
    const double *ca = S + size_t(a) * m, *cb = S + size_t(b) * m;
    double s = 0;
    for (uint32_t i = std::max(a, b); i < m; i++)
        s += ca[i] * cb[i];
    return s;
}

} // namespace fkf_core
