/*
 * fkf_inverse.cpp - the covariance S = (L L')^-1 from a lower triangular
 * Cholesky factor L of the information.
 *
 * Solving L L' S = I column by column treats the identity as a dense
 * right-hand side: two triangular solves of m columns, 2 m^3 flops.  The
 * inverse of a triangular matrix is triangular, and so is each partial
 * product below: L^-1 by blocks of columns, each solved only on the
 * trailing rows where it is nonzero (m^3 / 3), then S = L^-T L^-1 by
 * rank updates with row blocks of L^-1, each only over the leading
 * columns where it is nonzero (m^3 / 3).  The same numbers to rounding,
 * a third of the work (LAPACK's potri does the same).
 */
#include "fkf_impl.hpp"

#include <algorithm>

namespace fkf_core {

static const uint32_t BLOCK = 32;

/* S = (L L')^-1 into Sp, from the lower triangular L in Lp (m x m,
 * leading dimension m; destroyed: it becomes the work space). */
void spd_inverse_lower(double *Lp, uint32_t m, double *Sp)
{
    MatMap L(Lp, m, m), Li(Sp, m, m);
    Li.setZero();
    for (uint32_t j0 = 0; j0 < m; j0 += BLOCK) {
        const uint32_t b = std::min(BLOCK, m - j0), q = m - j0;
        auto X = Li.block(j0, j0, q, b);
        X.topRows(b).setIdentity();
        L.bottomRightCorner(q, q).triangularView<Eigen::Lower>().solveInPlace(X);
    }
    /* S = sum over row blocks of Li' Li, into L's storage; row block
     * [k0, k0 + b) of Li is zero right of column k0 + b */
    MatMap W(Lp, m, m);
    W.setZero();
    for (uint32_t k0 = 0; k0 < m; k0 += BLOCK) {
        const uint32_t b = std::min(BLOCK, m - k0), c = k0 + b;
        W.topLeftCorner(c, c).selfadjointView<Eigen::Lower>().rankUpdate(
            Li.block(k0, 0, b, c).transpose());
    }
    for (uint32_t j = 0; j < m; j++) {
        for (uint32_t i = j; i < m; i++)
            Li(i, j) = W(i, j);
        for (uint32_t i = j + 1; i < m; i++)
            Li(j, i) = W(i, j);
    }
}

} // namespace fkf_core
