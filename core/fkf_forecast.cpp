/*
 * fkf_forecast.cpp - the downtime forecast: g blocks without data.
 *
 * While fkfd was down the process states kept moving: g empty blocks
 * take the bias-free state to
 *
 *   x_g = A^g x,   D_g = A^g D,   C_g = A^g C A^g' + Q_g,
 *   Q_g = sum_{i<g} A^i Q A^i',
 *
 * and the corrected state and its covariances follow from them with the
 * unchanged calibration (s = x - D c, Cov(s) = C + D S D', Cov(s, c) =
 * -D S), exactly as at the end of a step.  The pair (A_k, Q_k) doubles as
 * (A_2k, Q_2k) = (A_k A_k, A_k Q_k A_k' + Q_k), so g is applied bit by bit
 * of its binary expansion in O(n^3 log g): the segments are all powers of
 * the one A, so the order they are applied in does not matter.
 *
 * The calibration's information (window ring, running and fresh sums,
 * forgetting factor), c, S, the summary, the row results and the counters
 * are not touched: a gap is not a block of the window (fkf-math.md).
 *
 * As in a step, everything is computed in the arena's scratch and copied
 * into the persistent state only once it is known to be finite and
 * positive definite, so a forecast that fails changes nothing.
 */
#include "fkf_impl.hpp"

#include <cmath>
#include <cstring>

namespace fkf_core {

static bool finite_all(const double *p, size_t count)
{
    for (size_t i = 0; i < count; i++)
        if (!std::isfinite(p[i]))
            return false;
    return true;
}

static void symmetrise(MatMap &P)
{
    const Eigen::Index n = P.rows();
    for (Eigen::Index j = 0; j < n; j++)
        for (Eigen::Index i = j + 1; i < n; i++)
            P(i, j) = P(j, i) = 0.5 * (P(i, j) + P(j, i));
}

int forecast_gap(fkf_filter *f, uint64_t blocks)
{
    NoMallocScope guard;
    if (blocks > FKF_MAX_FORECAST_BLOCKS)
        return FKF_EINVAL;
    if (blocks == 0)
        return FKF_OK;
    /* walking terms walked through the gap: one collapse of g Qc (plus
     * pending reopens) is g empty blocks' worth, no data came between */
    const uint32_t walking = walk_noise(f, double(blocks));
    if (!walking && f->dynamics != FKF_DYNAMIC)
        return FKF_OK;

    const uint32_t n = f->n, m = f->m;
    /* scratch: the step recomputes all of these before it reads them */
    MatMap Ak(f->Pm, n, n);   /* A^(2^j) */
    MatMap Qk(f->Lf, n, n);   /* Q_(2^j) */
    MatMap T(f->Rinv, n, n);  /* products */
    MatMap T2(f->DSD, n, n);
    MatMap Cn(f->Cn, n, n), Dn(f->Dn, n, m), Dt(f->U, n, m);
    VecMap xn(f->xn, n), xt(f->f, n);

    if (walking) {
        int err = walk_collapse(f, walking, true);
        if (err)
            return err;
    } else {
        xn = VecMap(f->x, n);
        Cn = MatMap(f->C, n, n);
        Dn = MatMap(f->D, n, m);
    }
    Ak = MatMap(f->A, n, n);
    Qk = MatMap(f->Q, n, n);
    for (uint64_t g = f->dynamics == FKF_DYNAMIC ? blocks : 0; g;) {
        if (g & 1) {
            /* 2^j more blocks: x <- A_k x, D <- A_k D, C <- A_k C A_k' + Q_k */
            xt.noalias() = Ak * xn;
            xn = xt;
            Dt.noalias() = Ak * Dn;
            Dn = Dt;
            T.noalias() = Ak * Cn;
            Cn.noalias() = T * Ak.transpose();
            Cn += Qk;
            symmetrise(Cn);
        }
        g >>= 1;
        if (!g)
            break;
        /* (A_k, Q_k) -> (A_2k, Q_2k) */
        T.noalias() = Ak * Qk;
        T2.noalias() = T * Ak.transpose();
        Qk += T2;
        symmetrise(Qk);
        T.noalias() = Ak * Ak;
        Ak = T;
    }
    if (!finite_all(f->xn, n) || !finite_all(f->Cn, size_t(n) * n) ||
        !finite_all(f->Dn, size_t(n) * m))
        return FKF_ENUMERIC;
    /* The next step's forecast needs a positive definite covariance, as
     * every empty step of the gap would have. */
    if (f->dynamics == FKF_DYNAMIC) {
        T = Cn;
        Eigen::Ref<Eigen::MatrixXd> Tref(T);
        Eigen::LLT<Eigen::Ref<Eigen::MatrixXd>, Eigen::Lower> llt(Tref);
        if (llt.info() != Eigen::Success)
            return FKF_ENOTPD;
    }

    /* the corrected state with the calibration as it is (walked: its
     * covariance Pi = S + g Qc, whose factor walk_collapse left in Gp) */
    MatMap Sn(f->Sn, m, m);
    VecMap(f->cn, m) = VecMap(f->c, m);
    if (f->head->cov_factor)
        tri_gram_lower(f->S, m, f->Sn);
    else
        Sn = MatMap(f->S, m, m);
    f->Sn_factor = false;
    for (uint32_t q = 0; q < walking; q++)
        Sn(f->walk_col[q], f->walk_col[q]) += f->qc[f->walk_col[q]];
    corrected_state(f);
    if (!finite_all(f->sn, n) || !finite_all(f->covn, size_t(n) * n) ||
        !finite_all(f->DSn, size_t(n) * m) || !finite_all(f->Sn, size_t(m) * m) ||
        (walking && !finite_all(f->Gp, size_t(m) * (m + 1))))
        return FKF_ENUMERIC;

    std::memcpy(f->x, f->xn, n * sizeof(double));
    std::memcpy(f->C, f->Cn, size_t(n) * n * sizeof(double));
    std::memcpy(f->D, f->Dn, size_t(n) * m * sizeof(double));
    std::memcpy(f->DS, f->DSn, size_t(n) * m * sizeof(double));
    std::memcpy(f->s, f->sn, n * sizeof(double));
    std::memcpy(f->cov_s, f->covn, size_t(n) * n * sizeof(double));
    if (walking) {
        /* the gap's collapsed prior is the information from now on */
        std::memcpy(f->S, f->Sn, size_t(m) * m * sizeof(double));
        f->head->cov_factor = 0;
        if (!f->head->walked)
            *f->sum.yy = f->head->summary.chi2_window;
        MatMap(f->sum.N, m, m) = MatMap(f->Gp, m, m);
        VecMap(f->zD, m) = VecMap(f->Gp + size_t(m) * m, m);
        VecMap(f->reopen, m).setZero();
        f->head->walked = 1;
    }
    return FKF_OK;
}

} // namespace fkf_core
