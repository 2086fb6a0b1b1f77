/*
 * fkf_step.cpp - one block of the exact FKF recursion (fkf-math.md).
 *
 * Per block: forecast the bias-free state and its sensitivity, stack the
 * whitened measurement rows and forecast rows into [X | G | Y], reduce it
 * with Householder reflections on the n state columns (the orthogonal
 * factorisation of Helmert-Wolf blocking), read off x, C, D from the top
 * rows and the block's calibration information N = G~'G~, b = G~'y~, add
 * it to the window and solve for c with a Cholesky factor of the
 * information (square-root information with forgetting).  Then
 * residuals, redundancy numbers and Baarda's w; the largest outlier is
 * removed and the block solved again, a bounded number of times.
 *
 * The structure that keeps this O(n m^2 + m^3 / 1.5) rather than
 * O(r m^2 + 2 m^3): F is a few terms per row, R is diagonal, so
 * N = F'WF + Gf'Gf - T'T (sparse plus rank n minus rank n, T = Rx D);
 * with a moving window the p x m reduced block G~ is never formed (the
 * top rows by the reflections' compact WY form, b by G' Q [0; y~]); S
 * from the factor by a blocked triangular inverse (fkf_inverse.cpp), or
 * in a large window's steady state from the last block's S by a low-rank
 * update (fkf_lowrank.cpp); a row data snooping rejects leaves a window's
 * solved block by rank-one downdates (snoop_remove), not a second solve.
 *
 * Everything is computed into scratch first and copied into the
 * persistent state only at the end, so a step that fails changes nothing.
 */
#include "fkf_impl.hpp"

#include <cmath>
#include <cstring>

namespace fkf_core {

using Eigen::Lower;
using Eigen::Upper;

static const double BAARDA_MDB_FACTOR = 4.13; /* alpha 0.001, power 0.80 */

static bool all_finite(const double *p, size_t count)
{
    for (size_t i = 0; i < count; i++)
        if (!std::isfinite(p[i]))
            return false;
    return true;
}

/* Structural errors refuse the whole step: they are the caller's bugs. */
static int check_rows(const fkf_filter *f, const fkf_row *rows, uint32_t n_rows)
{
    if (n_rows > f->max_rows)
        return FKF_ESIZE;
    if (n_rows && !rows)
        return FKF_EINVAL;
    for (uint32_t i = 0; i < n_rows; i++) {
        const fkf_row &r = rows[i];
        if (r.sensor >= f->k || !r.h)
            return FKF_EINVAL;
        if (r.n_terms > f->max_terms)
            return FKF_ESIZE;
        if (r.n_terms && !r.terms)
            return FKF_EINVAL;
        for (uint32_t t = 0; t < r.n_terms; t++) {
            if (r.terms[t].col >= f->m)
                return FKF_EINVAL;
            if (r.terms[t].kind == FKF_TERM_GAIN || r.terms[t].kind == FKF_TERM_PRODUCT) {
                if (f->dynamics != FKF_DYNAMIC)
                    return FKF_EINVAL;
                if (r.terms[t].kind == FKF_TERM_PRODUCT && !r.terms[t].g)
                    return FKF_EINVAL;
            } else if (r.terms[t].kind != FKF_TERM_LINEAR) {
                return FKF_EINVAL;
            }
        }
    }
    return FKF_OK;
}

/* Bad numbers skip the row with a reason. */
static uint32_t screen_row(const fkf_row &r, uint32_t n)
{
    bool finite = std::isfinite(r.value) && std::isfinite(r.sigma);
    bool in_range = std::fabs(r.value) <= FKF_MAX_MAGNITUDE;
    for (uint32_t i = 0; i < n; i++) {
        finite = finite && std::isfinite(r.h[i]);
        in_range = in_range && std::fabs(r.h[i]) <= FKF_MAX_MAGNITUDE;
    }
    for (uint32_t t = 0; t < r.n_terms; t++) {
        finite = finite && std::isfinite(r.terms[t].coef);
        in_range = in_range && std::fabs(r.terms[t].coef) <= FKF_MAX_MAGNITUDE;
        if (r.terms[t].kind != FKF_TERM_PRODUCT)
            continue;
        for (uint32_t i = 0; i < n; i++) {
            finite = finite && std::isfinite(r.terms[t].g[i]);
            in_range = in_range && std::fabs(r.terms[t].g[i]) <= FKF_MAX_MAGNITUDE;
        }
    }
    if (!finite)
        return FKF_ROW_NONFINITE;
    if (!(r.sigma >= FKF_MIN_SIGMA) || r.sigma > FKF_MAX_MAGNITUDE)
        return FKF_ROW_SIGMA;
    if (!in_range)
        return FKF_ROW_RANGE;
    return FKF_ROW_USED;
}

/* Forecast of the bias-free state: f = A x, U = A D, P- = A C A' + Q,
 * and the whitened forecast rows L^-1 [I | U | f].  x, C, D are the
 * persistent ones, or after a walk collapse its xn, Cn, Dn. */
static int forecast(fkf_filter *f)
{
    const uint32_t n = f->n, m = f->m;
    const MatMap A(f->A, n, n);
    VecMap fx(f->f, n);
    MatMap U(f->U, n, m), Pm(f->Pm, n, n), L(f->Lf, n, n);
    MatMap Gf(f->Gf, n, m), Rinv(f->Rinv, n, n);
    VecMap Yf(f->Yf, n), sfc(f->s_fc, n);
    const bool col = f->step_collapsed;

    fx.noalias() = A * VecMap(col ? f->xn : f->x, n);
    U.noalias() = A * MatMap(col ? f->Dn : f->D, n, m);
    Rinv.noalias() = A * MatMap(col ? f->Cn : f->C, n, n); /* Rinv as scratch for A C */
    Pm.noalias() = Rinv * A.transpose();
    Pm += MatMap(f->Q, n, n);
    for (uint32_t j = 0; j < n; j++)
        for (uint32_t i = j + 1; i < n; i++)
            Pm(i, j) = Pm(j, i) = 0.5 * (Pm(i, j) + Pm(j, i));

    L = Pm;
    Eigen::Ref<Eigen::MatrixXd> Lref(L);
    Eigen::LLT<Eigen::Ref<Eigen::MatrixXd>, Lower> llt(Lref);
    if (llt.info() != Eigen::Success)
        return FKF_ENOTPD;
    /* L := L^-1 (lower triangular) */
    Rinv.setIdentity();
    L.triangularView<Lower>().solveInPlace(Rinv);
    L = Rinv.triangularView<Lower>();
    Gf.noalias() = L.triangularView<Lower>() * U;
    Yf.noalias() = L.triangularView<Lower>() * fx;
    sfc = fx;
    sfc.noalias() -= U * VecMap(f->c, m);
    return FKF_OK;
}

/* Effective calibration Jacobian of every usable row (gain and product
 * terms are linearised at the forecast corrected with the current c). */
static void effective_terms(fkf_filter *f, const fkf_row *rows, uint32_t n_rows)
{
    const uint32_t n = f->n, T = f->max_terms;
    for (uint32_t i = 0; i < n_rows; i++) {
        const fkf_row &r = rows[i];
        f->rows[i].n_terms = r.n_terms;
        for (uint32_t t = 0; t < r.n_terms; t++) {
            double coef = r.terms[t].coef;
            if (r.terms[t].kind != FKF_TERM_LINEAR) {
                const double *g = r.terms[t].kind == FKF_TERM_GAIN ? r.h : r.terms[t].g;
                double gs = 0;
                for (uint32_t j = 0; j < n; j++)
                    gs += g[j] * f->s_fc[j];
                coef *= gs;
            }
            f->term_coef[size_t(i) * T + t] = coef;
            f->term_col[size_t(i) * T + t] = r.terms[t].col;
        }
    }
}

/* F_i c for row i (engineering units). */
static double row_Fc(const fkf_filter *f, uint32_t i, const double *c)
{
    const size_t T = f->max_terms;
    double s = 0;
    for (uint32_t t = 0; t < f->rows[i].n_terms; t++)
        s += f->term_coef[i * T + t] * c[f->term_col[i * T + t]];
    return s;
}

/* F_i S F_i' (engineering units) with this step's S (Sn, either form). */
static double row_FSF(const fkf_filter *f, uint32_t i)
{
    const size_t T = f->max_terms;
    double s = 0;
    for (uint32_t t = 0; t < f->rows[i].n_terms; t++)
        for (uint32_t u = 0; u < f->rows[i].n_terms; u++)
            s += f->term_coef[i * T + t] * f->term_coef[i * T + u] *
                 cov_entry(f->Sn, f->m, f->Sn_factor, f->term_col[i * T + t],
                           f->term_col[i * T + u]);
    return s;
}

/* The prior's square-root information rows sqrt(w P_c0^-1) [I | c0]
 * (diagonal: a staircase for tri_update) into G, m x (m + 1). */
static void prior_rows(const fkf_filter *f, MatMap &G, double w)
{
    const uint32_t m = f->m;
    G.setZero();
    for (uint32_t j = 0; j < m; j++) {
        const double d = std::sqrt(w * f->pc0inv[j]);
        G(j, j) = d;
        G(j, m) = d * f->c0[j];
    }
}

/* Cov(c) from the lower Cholesky factor L of the window's or the
 * forgetting's information (info's lower triangle): L^-1 into Sn where
 * the filter keeps the factor form (fkf_inverse.cpp), else all of S;
 * info is work space from here. */
static void covariance_from_factor(fkf_filter *f)
{
    const uint32_t m = f->m;
    if (cov_factor_form(f)) {
        MatMap(f->Sn, m, m).triangularView<Lower>() = MatMap(f->info, m, m).triangularView<Lower>();
        tri_inverse_lower(f->Sn, m, f->inv_tmp);
        f->Sn_factor = true;
    } else {
        spd_inverse_lower(f->info, m, f->Sn, f->inv_tmp);
    }
}

/* Forgetting: [R | z] <- qr([sqrt(lambda) [R_D | z_D]; [G~ | y~]]) into Tn,
 * then the prior rows merged into a copy (Tt) for the solve:
 * c = R^-1 z, S = R^-1 R^-T.  Once terms walk (step_walk), [R_D | z_D]
 * is the whole information, prior included (or this block's collapsed
 * prior in Gp), so nothing is merged; the update's residual column is
 * then the block's innovation chi-square, returned in *nis.  There
 * lambda < 1 forgets towards the prior (stabilised forgetting):
 * I <- lambda I + (1 - lambda) P_c0^-1, which with constant terms is
 * exactly the P_c0^-1 + sum lambda^k N of the constant filter, and keeps
 * a direction no data reaches at its prior instead of letting its
 * variance grow as lambda^-t. */
static int solve_sqrt(fkf_filter *f, MatMap &M, uint32_t p, double *nis)
{
    const uint32_t n = f->n, m = f->m;
    MatMap Tn(f->Tn, m, m + 1), Tt(f->Tt, m, m + 1), Gp(f->Gp, m, m + 1);
    MatMap info(f->info, m, m);
    VecMap cn(f->cn, m);
    const double sl = std::sqrt(f->forgetting);
    if (f->step_collapsed) {
        Tn = sl * Gp;
    } else {
        Tn.leftCols(m) = sl * MatMap(f->sum.N, m, m);
        Tn.col(m) = sl * VecMap(f->zD, m);
    }
    if (f->step_walk && f->forgetting < 1) {
        prior_rows(f, Tt, 1 - f->forgetting); /* Tt as scratch */
        tri_update(f->Tn, m, f->Tt, m, m, true, f->work);
    }
    *nis = 0;
    if (p > n) {
        tri_update(f->Tn, m, &M(n, n), p, p - n, false, f->work);
        *nis = M.col(n + m).segment(n, p - n).squaredNorm();
    }
    Tt = Tn;
    if (!f->step_walk) {
        prior_rows(f, Gp, 1.0);
        tri_update(f->Tt, m, f->Gp, m, m, true, f->work);
    }
    const auto R = Tt.leftCols(m).triangularView<Upper>();
    for (uint32_t j = 0; j < m; j++)
        if (!(Tt(j, j) != 0) || !std::isfinite(Tt(j, j)))
            return FKF_ENOTPD;
    cn = Tt.col(m);
    R.solveInPlace(cn);
    /* S = R^-1 R^-T = (L L')^-1 with L = R' */
    info.triangularView<Lower>() = Tt.leftCols(m).transpose();
    covariance_from_factor(f);
    return FKF_OK;
}

struct BlockResult {
    uint32_t r;          /* measurement rows used */
    uint32_t p;          /* stacked rows */
    double chi2, redundancy, chi2_window, dof_window;
    double yy_window;    /* the window's y~'y~ (a moving window's snooping updates it) */
};

/* The block's equations [X | G | Y]: each used measurement row whitened
 * by its sigma (its calibration terms summed into G), then for a dynamic
 * model the whitened forecast rows L^-1 [I | U | f] below them, so that
 * one reduction treats data and forecast alike (fkf-math.md, step 2).
 * Without `full` the reduction reads only G's top n rows
 * (reduce_state_columns), so only those are written: the p x m block
 * would be a memset of (p - n) m doubles per block for nothing. */
static void assemble_block(fkf_filter *f, const fkf_row *rows, uint32_t r, MatMap &M, bool full)
{
    const uint32_t n = f->n, m = f->m, p = uint32_t(M.rows());
    const uint32_t g_rows = full ? p : std::min(n, p);
    const size_t T = f->max_terms;
    M.block(0, n, g_rows, m).setZero(); /* X and Y: every entry written below */
    for (uint32_t q = 0; q < r; q++) {
        const uint32_t i = f->used[q];
        const double inv = 1.0 / f->rows[i].sigma_used;
        for (uint32_t j = 0; j < n; j++)
            M(q, j) = rows[i].h[j] * inv;
        if (q < g_rows)
            for (uint32_t t = 0; t < f->rows[i].n_terms; t++)
                M(q, n + f->term_col[i * T + t]) += f->term_coef[i * T + t] * inv;
        M(q, n + m) = rows[i].value * inv;
    }
    if (f->dynamics == FKF_DYNAMIC) {
        M.block(r, 0, n, n) = MatMap(f->Lf, n, n);
        if (r < g_rows)
            M.block(r, n, g_rows - r, m) = MatMap(f->Gf, n, m).topRows(g_rows - r);
        M.block(r, n + m, n, 1) = VecMap(f->Yf, n);
    }
}

/* Householder reflections on the n state columns eliminate the states
 * (Helmert-Wolf blocking as an orthogonal factorisation instead of normal
 * equations): the top n rows become [Rx | Rx D | Rx x], the p - n rows
 * below the reduced calibration rows [G~ | y~].  The reflections stay in
 * M's lower part and f->tau, for the residuals.
 *
 * full: the reduced rows G~ are formed (the forgetting factor's QR update
 * consumes them).  Otherwise (a moving window, whose information needs
 * only T = Rx D and G~'y~: block_information) the reflections are
 * applied to the state columns and to Y only, and the top rows of G by
 * their compact WY form, Q = I - V Tw V' (Tw upper triangular, LAPACK's
 * larft): Q'G's top rows = G_top - V_top Tw' (V'G), where V'G takes the
 * measurement rows' few terms and the n forecast rows, instead of
 * filling the p x m block by n rank-one updates.  M's rows below n keep
 * the unreduced G then. */
static int reduce_state_columns(fkf_filter *f, MatMap &M, uint32_t r, uint32_t p, bool full)
{
    const uint32_t n = f->n, m = f->m;
    const uint32_t cols = n + m + 1;
    double rmax = 0;
    for (uint32_t k = 0; k < n; k++) {
        const uint32_t rem = p - k;
        double tau, beta;
        M.col(k).segment(k, rem).makeHouseholderInPlace(tau, beta);
        M(k, k) = beta;
        f->tau[k] = tau;
        if (rem > 1 || tau != 0) {
            const auto ess = M.col(k).segment(k + 1, rem - 1);
            if (full) {
                M.block(k, k + 1, rem, cols - k - 1).applyHouseholderOnTheLeft(ess, tau, f->work);
            } else {
                if (k + 1 < n)
                    M.block(k, k + 1, rem, n - k - 1).applyHouseholderOnTheLeft(ess, tau, f->work);
                M.block(k, n + m, rem, 1).applyHouseholderOnTheLeft(ess, tau, f->work);
            }
        }
        rmax = std::fmax(rmax, std::fabs(beta));
    }
    /* Static model: H must determine the block's states.  (A dynamic
     * block always is: its forecast rows have full rank.) */
    if (f->dynamics != FKF_DYNAMIC)
        for (uint32_t k = 0; k < n; k++)
            if (!(std::fabs(M(k, k)) > 1e-10 * rmax))
                return FKF_ESINGULAR;
    if (full)
        return FKF_OK;

    /* V (p x n): column k is 0 above row k, 1 at row k, M's column k
     * below.  Wv = V'G from the original G (the rows' terms, the forecast
     * rows' f->Gf): M's top rows are overwritten below. */
    const size_t T = f->max_terms;
    const auto V = [&M](uint32_t q, uint32_t k) { return q < k ? 0.0 : q == k ? 1.0 : M(q, k); };
    MatMap Wv(f->U, n, m), Z(f->DSn, n, m), Tw(f->Pm, n, n);
    Wv.setZero();
    for (uint32_t q = 0; q < r; q++) {
        const uint32_t i = f->used[q];
        const double inv = 1.0 / f->rows[i].sigma_used;
        for (uint32_t t = 0; t < f->rows[i].n_terms; t++) {
            const uint32_t c = f->term_col[i * T + t];
            const double g = f->term_coef[i * T + t] * inv;
            for (uint32_t k = 0; k <= q && k < n; k++)
                Wv(k, c) += V(q, k) * g;
        }
    }
    if (f->dynamics == FKF_DYNAMIC) {
        MatMap Vf(f->Rinv, n, n); /* V's forecast rows r..p-1 (scratch) */
        for (uint32_t k = 0; k < n; k++)
            for (uint32_t q = 0; q < n; q++)
                Vf(q, k) = V(r + q, k);
        Wv.noalias() += Vf.transpose() * MatMap(f->Gf, n, m);
    }
    /* Tw: Tw(k, k) = tau_k, Tw(0:k, k) = -tau_k Tw(0:k, 0:k) V(:, 0:k)' v_k */
    VecMap tmp(f->a, n);
    Tw.setZero();
    for (uint32_t k = 0; k < n; k++) {
        for (uint32_t i = 0; i < k; i++)
            tmp[i] = V(k, i) + M.col(i).tail(p - k - 1).dot(M.col(k).tail(p - k - 1));
        if (k) {
            Tw.col(k).head(k).noalias() = Tw.topLeftCorner(k, k).triangularView<Upper>() * tmp.head(k);
            Tw.col(k).head(k) *= -f->tau[k];
        }
        Tw(k, k) = f->tau[k];
    }
    Z.noalias() = Tw.triangularView<Upper>().transpose() * Wv;
    M.block(0, n, n, m).noalias() -= M.topLeftCorner(n, n).triangularView<Eigen::UnitLower>() * Z;
    return FKF_OK;
}

/* The bias-free solution from the top rows: x = Rx^-1 (Rx x),
 * D = Rx^-1 (Rx D), C = Rx^-1 Rx^-T (Rx^-1 in f->Rinv, scratch). */
static void bias_free_solution(fkf_filter *f, const MatMap &M)
{
    const uint32_t n = f->n, m = f->m;
    const auto Rx = M.topLeftCorner(n, n).triangularView<Upper>();
    VecMap xn(f->xn, n);
    MatMap Dn(f->Dn, n, m), Cn(f->Cn, n, n), Rinv(f->Rinv, n, n);
    xn = M.col(n + m).head(n);
    Rx.solveInPlace(xn);
    Dn = M.block(0, n, n, m);
    Rx.solveInPlace(Dn);
    Rinv.setIdentity();
    Rx.solveInPlace(Rinv);
    Cn.noalias() = Rinv.triangularView<Upper>() * Rinv.transpose();
}

/* The used rows' terms, coefficient / sigma, into the block's form (all
 * zero when the block has no reduced rows: it then adds no information
 * and its form must rebuild none). */
static void block_terms(fkf_filter *f, uint32_t r, bool reduced)
{
    const size_t T = f->max_terms;
    for (uint32_t q = 0; q < r; q++) {
        const uint32_t i = f->used[q];
        const double inv = 1.0 / f->rows[i].sigma_used;
        for (uint32_t t = 0; t < T; t++) {
            const bool has = reduced && t < f->rows[i].n_terms;
            f->blk.g[q * T + t] = has ? f->term_coef[i * T + t] * inv : 0.0;
            f->blk.col[q * T + t] = has ? f->term_col[i * T + t] : 0;
        }
    }
}

/* N~ from the block's form (its X already written) with the terms of
 * its r used rows: zero when it has no reduced rows (p <= n). */
static void block_form_info(fkf_filter *f, uint32_t r, uint32_t p)
{
    const uint32_t n = f->n, m = f->m;
    block_terms(f, r, p > n);
    if (p > n)
        form_info(f, f->blk, r, f->Nt);
    else
        MatMap(f->Nt, m, m).triangularView<Lower>().setZero();
    f->blk_stale = false;
}

/* The block's calibration information from its reduced rows,
 * N~ = G~'G~, b~ = G~'y~ and y~'y~: the contribution window_info adds to
 * the window (or to the forgotten past) and window_commit stores. */
static void block_information(fkf_filter *f, const MatMap &M, uint32_t r, uint32_t p, bool full)
{
    const uint32_t n = f->n, m = f->m;
    VecMap bt(f->bt, m);
    MatMap(f->blk.X, f->lr_rows, m).setZero();
    bt.setZero();
    f->blk_yy = 0;
    if (p > n) {
        const size_t Tm = f->max_terms;
        const auto yr = M.col(n + m).segment(n, p - n);
        f->blk_yy = yr.squaredNorm();
        if (full) {
            bt.noalias() = M.block(n, n, p - n, m).transpose() * yr;
        } else {
            /* G~'y~ = G' Q [0; y~]: y~ rotated back, against the original
             * G (the rows' terms and the forecast rows) */
            VecMap e(f->e, p);
            e.head(n).setZero();
            e.tail(p - n) = yr;
            for (uint32_t k = n; k-- > 0;)
                e.segment(k, p - k).applyHouseholderOnTheLeft(M.col(k).segment(k + 1, p - k - 1),
                                                              f->tau[k], f->work);
            for (uint32_t q = 0; q < r; q++) {
                const uint32_t i = f->used[q];
                const double ei = e[q] / f->rows[i].sigma_used;
                for (uint32_t t = 0; t < f->rows[i].n_terms; t++)
                    bt[f->term_col[i * Tm + t]] += f->term_coef[i * Tm + t] * ei;
            }
            if (f->dynamics == FKF_DYNAMIC)
                bt.noalias() += MatMap(f->Gf, n, m).transpose() * e.segment(r, n);
        }
        /* N~ = G~'G~ = G'G - T'T (Q orthogonal: G'G = [T; G~]'[T; G~]),
         * T = Rx D the top rows: the measurement rows' sparse F'WF, plus
         * the forecast rows' rank n, minus rank n, instead of a product
         * over all p - n dense reduced rows; made from the block's form,
         * which the window ring keeps */
        MatMap X(f->blk.X, f->lr_rows, m);
        if (f->dynamics == FKF_DYNAMIC)
            X.topRows(n) = MatMap(f->Gf, n, m);
        X.bottomRows(n) = M.block(0, n, n, m);
    }
    block_form_info(f, r, p);
    f->blk_rows = r;
}

/* The window's objective at its solution: y~'y~ plus the prior's, less
 * c' rhs (the normal equations' minimum), from cn and rhs. */
static double window_chi2(const fkf_filter *f, double yy_total)
{
    const uint32_t m = f->m;
    double prior = 0;
    for (uint32_t j = 0; j < m; j++)
        prior += f->pc0inv[j] * f->c0[j] * f->c0[j];
    return std::fmax(0.0, yy_total + prior - VecMap(f->cn, m).dot(VecMap(f->rhs, m)));
}

/* Calibration c and its covariance S over the window (Cholesky of the
 * summed information) or with forgetting (square-root information, QR
 * update in solve_sqrt, which consumes the reduced rows in M: they are
 * overwritten, so block_information must have read them first), and the
 * window's chi-square and degrees of freedom for the summary. */
static int solve_calibration(fkf_filter *f, MatMap &M, uint32_t p, BlockResult &out)
{
    const uint32_t m = f->m;
    double yy_total, rows_total;
    window_info(f, &yy_total, &rows_total);
    MatMap info(f->info, m, m);
    VecMap rhs(f->rhs, m), cn(f->cn, m);
    f->Sn_factor = false;
    f->step_lowrank = f->window && lowrank_window_solve(f);
    if (f->window && !f->step_lowrank) {
        if (!spd_cholesky_lower(f->info, m))
            return FKF_ENOTPD;
        cn = rhs;
        info.triangularView<Lower>().solveInPlace(cn);
        info.triangularView<Lower>().transpose().solveInPlace(cn);
        covariance_from_factor(f);
    } else if (!f->window) {
        double nis;
        int err = solve_sqrt(f, M, p, &nis);
        if (err)
            return err;
        if (f->step_walk)
            yy_total = f->forgetting * f->chi2_base + nis;
    }
    out.dof_window = rows_total;
    out.yy_window = yy_total;
    if (f->step_walk) {
        /* the running minimum of the objective: a collapse moves no
         * minimum, a block adds its innovation chi-square */
        out.chi2_window = yy_total;
        return FKF_OK;
    }
    out.chi2_window = window_chi2(f, yy_total);
    return FKF_OK;
}

/* The corrected state and the covariances served with it from D S
 * already in DSn: s = x - D c, Cov(s) = C + D S D', from the new xn, Cn,
 * Dn, cn into sn, covn (and DSD).  Snooping's row removal updates DSn
 * itself. */
static void corrected_state_from_DS(fkf_filter *f)
{
    const uint32_t n = f->n, m = f->m;
    const MatMap Dn(f->Dn, n, m), Cn(f->Cn, n, n), DSn(f->DSn, n, m);
    const VecMap xn(f->xn, n), cn(f->cn, m);
    MatMap DSD(f->DSD, n, n), covn(f->covn, n, n);
    VecMap sn(f->sn, n);
    DSD.noalias() = DSn * Dn.transpose();
    covn = Cn + DSD;
    sn = xn;
    sn.noalias() -= Dn * cn;
}

/* [D; Gf] L^-T (n x m without forecast rows: [D] L^-T) in factor form:
 * corrected_state writes it, trace_S_info_factor reads its Gf part. */
static MatMap factor_products(const fkf_filter *f)
{
    const uint32_t rows = f->dynamics == FKF_DYNAMIC ? 2 * f->n : f->n;
    return MatMap(f->cov_tmp + size_t(rows) * f->m, rows, f->m);
}

/* The same with Cov(s, c) = -D S formed first, from the new Sn (in
 * factor form D S = (D Li') Li, with Gf Li' for block_redundancy).
 * fkf_forecast ends with it too. */
void corrected_state(fkf_filter *f)
{
    const uint32_t n = f->n, m = f->m;
    const MatMap Dn(f->Dn, n, m), Sn(f->Sn, m, m);
    MatMap DSn(f->DSn, n, m);
    if (f->Sn_factor) {
        /* [D; Gf] L^-T in one product (trace_S_info_factor takes the
         * second half), then D S = (D L^-T) L^-1 */
        MatMap E = factor_products(f), A(f->cov_tmp, E.rows(), m);
        A.topRows(n) = Dn;
        if (E.rows() > n)
            A.bottomRows(n) = MatMap(f->Gf, n, m);
        E.noalias() = A * Sn.triangularView<Lower>().transpose();
        DSn.noalias() = E.topRows(n) * Sn.triangularView<Lower>();
    } else {
        DSn.noalias() = Dn * Sn;
    }
    corrected_state_from_DS(f);
}

/* S = Li' Li into Sn where it is in factor form (snooping's rank-one
 * removals update all of it); info is work space then. */
static void full_Sn(fkf_filter *f)
{
    if (!f->Sn_factor)
        return;
    const uint32_t m = f->m;
    MatMap(f->info, m, m) = MatMap(f->Sn, m, m);
    tri_gram_lower(f->info, m, f->Sn);
    f->Sn_factor = false;
}

/* Whitened residuals v = Q [0; Q2'(Y - G c)] into f->v: the stacked
 * rows' misclosures at the new c, rotated with the block's reflections,
 * the state part zeroed and rotated back.  Returns the block's
 * chi-square, the squared norm of the reduced part. */
static double whitened_residuals(fkf_filter *f, const fkf_row *rows, const MatMap &M, uint32_t r,
                                 uint32_t p)
{
    const uint32_t n = f->n, m = f->m;
    const VecMap cn(f->cn, m);
    VecMap e(f->e, p), v(f->v, p);
    for (uint32_t q = 0; q < r; q++) {
        const uint32_t i = f->used[q];
        e[q] = (rows[i].value - row_Fc(f, i, f->cn)) / f->rows[i].sigma_used;
    }
    if (f->dynamics == FKF_DYNAMIC) {
        e.segment(r, n) = VecMap(f->Yf, n);
        e.segment(r, n).noalias() -= MatMap(f->Gf, n, m) * cn;
    }
    for (uint32_t k = 0; k < n; k++)
        e.segment(k, p - k).applyHouseholderOnTheLeft(M.col(k).segment(k + 1, p - k - 1), f->tau[k],
                                                      f->work);
    const double chi2 = e.tail(p - n).squaredNorm();
    v.head(n).setZero();
    v.tail(p - n) = e.tail(p - n);
    for (uint32_t k = n; k-- > 0;)
        v.segment(k, p - k).applyHouseholderOnTheLeft(M.col(k).segment(k + 1, p - k - 1), f->tau[k],
                                                      f->work);
    return chi2;
}

/* trace(S N~) with S in factor form, from the block's form (solve_block
 * wrote it: N~ = sum g g' + Gf'Gf - T'T): the rows' terms g S g', plus
 * |Gf Li'|^2 for a dynamic model (corrected_state made Gf Li'), less
 * trace(T S T') = trace(Rx (D S D') Rx'), since T = Rx D (n^3 from DSD)
 * instead of a product with T. */
static double trace_S_info_factor(const fkf_filter *f, uint32_t p)
{
    const uint32_t n = f->n, m = f->m, T = f->max_terms;
    const MatMap DSD(f->DSD, n, n);
    double tr = 0;
    for (uint32_t q = 0; q < uint32_t(f->blk_rows); q++) {
        const double *g = f->blk.g + size_t(q) * T;
        const uint32_t *col = f->blk.col + size_t(q) * T;
        for (uint32_t t = 0; t < T; t++)
            for (uint32_t u = 0; u < T; u++)
                if (g[t] != 0 && g[u] != 0)
                    tr += g[t] * g[u] * cov_entry(f->Sn, m, true, col[t], col[u]);
    }
    if (f->dynamics == FKF_DYNAMIC)
        tr += factor_products(f).bottomRows(n).squaredNorm();
    const MatMap M(f->M, p, n + m + 1); /* Rx: its upper triangle */
    for (uint32_t i = 0; i < n; i++)
        for (uint32_t j = i; j < n; j++)
            for (uint32_t k = i; k < n; k++)
                tr -= M(i, j) * DSD(j, k) * M(i, k);
    return tr;
}

/* Redundancy of the block, trace(Qvv) = (p - n) - trace(S N~): the
 * degrees of freedom the block's chi-square is tested against. */
static double block_redundancy(const fkf_filter *f, uint32_t p)
{
    const uint32_t n = f->n, m = f->m;
    if (f->Sn_factor)
        return std::fmax(0.0, double(p - n) - (p > n ? trace_S_info_factor(f, p) : 0.0));
    const MatMap Sn(f->Sn, m, m), Nt(f->Nt, m, m);
    double trSN = 0;
    for (uint32_t j = 0; j < m; j++) {
        trSN += Sn(j, j) * Nt(j, j);
        for (uint32_t i = j + 1; i < m; i++)
            trSN += 2 * Sn(i, j) * Nt(i, j);
    }
    return std::fmax(0.0, double(p - n) - trSN);
}

/* Baarda's test of each used row into f->row_tmp: its redundancy number
 * Qvv_jj = R_jj - (RG)_j S (RG)_j', with (RG)_j = g_j - x_j' D and R_jj
 * = 1 - x_j' C x_j, its residual in engineering units, w and the minimal
 * detectable bias.  Snooping rejects on w.  x' C x + x' D S D' x is
 * x' Cov(s) x (covn = C + D S D'): one n x n product per row. */
static void row_tests(fkf_filter *f, const fkf_row *rows, uint32_t r)
{
    const uint32_t n = f->n, m = f->m;
    const size_t T = f->max_terms;
    const MatMap covn(f->covn, n, n), DSn(f->DSn, n, m);
    const VecMap v(f->v, r);
    VecMap a(f->a, n);
    for (uint32_t q = 0; q < r; q++) {
        const uint32_t i = f->used[q];
        const double sig = f->rows[i].sigma_used;
        const CVecMap h(rows[i].h, n);
        a.noalias() = covn * h;
        double gSd = 0;
        for (uint32_t t = 0; t < f->rows[i].n_terms; t++)
            gSd += f->term_coef[i * T + t] * DSn.col(f->term_col[i * T + t]).dot(h);
        double qvv = 1.0 - (h.dot(a) + row_FSF(f, i) - 2 * gSd) / (sig * sig);
        qvv = std::fmin(1.0, std::fmax(0.0, qvv));
        fkf_row_result &res = f->row_tmp[i];
        res.residual = v[q] * sig;
        res.redundancy = qvv;
        if (qvv > f->min_redundancy) {
            res.w = v[q] / std::sqrt(qvv);
            res.mdb = BAARDA_MDB_FACTOR * sig / std::sqrt(qvv);
        } else {
            res.w = 0;
            res.mdb = -1;
        }
    }
}

/* Solve the block with the rows in f->used[0..r): each step leaves its
 * results in the filter's scratch for the next, and nothing persistent
 * is touched (commit copies them once the whole step has succeeded). */
static int solve_block(fkf_filter *f, const fkf_row *rows, uint32_t r, BlockResult &out)
{
    const uint32_t n = f->n;
    const uint32_t p = r + (f->dynamics == FKF_DYNAMIC ? n : 0);
    out.r = r;
    out.p = p;
    if (p < n)
        return FKF_ESINGULAR;

    MatMap M(f->M, p, n + f->m + 1);
    const bool full = f->window == 0; /* the QR update needs G~ */
    assemble_block(f, rows, r, M, full);
    int err = reduce_state_columns(f, M, r, p, full);
    if (err)
        return err;
    bias_free_solution(f, M);
    block_information(f, M, r, p, full);
    err = solve_calibration(f, M, p, out);
    if (err)
        return err;
    corrected_state(f);
    out.chi2 = whitened_residuals(f, rows, M, r, p);
    out.redundancy = block_redundancy(f, p);
    row_tests(f, rows, r);
    return FKF_OK;
}

static void fill_unused_rows(fkf_filter *f, const fkf_row *rows, uint32_t n_rows)
{
    for (uint32_t i = 0; i < n_rows; i++) {
        fkf_row_result &res = f->row_tmp[i];
        res.reason = f->rows[i].reason;
        if (res.reason == FKF_ROW_USED)
            continue;
        res.redundancy = 0;
        res.mdb = -1;
        res.w = 0;
        res.residual = 0;
        res.corrected = 0;
        res.corrected_sd = 0;
        if (res.reason == FKF_ROW_OUTLIER) {
            /* misclosure against the solution without the row */
            double hs = 0;
            for (uint32_t j = 0; j < f->n; j++)
                hs += rows[i].h[j] * f->sn[j];
            res.w = f->rows[i].w_rejected;
            res.corrected = rows[i].value - row_Fc(f, i, f->cn);
            res.residual = res.corrected - hs;
            const double sig = f->rows[i].sigma_used;
            res.corrected_sd = std::sqrt(sig * sig + row_FSF(f, i));
        }
    }
    for (uint32_t i = 0; i < n_rows; i++) {
        fkf_row_result &res = f->row_tmp[i];
        if (res.reason != FKF_ROW_USED)
            continue;
        const double sig = f->rows[i].sigma_used;
        res.corrected = rows[i].value - row_Fc(f, i, f->cn);
        res.corrected_sd = std::sqrt(sig * sig + row_FSF(f, i));
    }
}

static bool results_finite(const fkf_filter *f, uint32_t n_rows)
{
    const size_t n = f->n, m = f->m;
    if (!all_finite(f->xn, n) || !all_finite(f->Cn, n * n) || !all_finite(f->Dn, n * m) ||
        !all_finite(f->cn, m) || !all_finite(f->Sn, m * m) || !all_finite(f->sn, n) ||
        !all_finite(f->covn, n * n) || !all_finite(f->DSn, n * m))
        return false;
    for (uint32_t i = 0; i < n_rows; i++) {
        const fkf_row_result &r = f->row_tmp[i];
        if (!std::isfinite(r.corrected) || !std::isfinite(r.corrected_sd) ||
            !std::isfinite(r.residual) || !std::isfinite(r.w) || !std::isfinite(r.mdb))
            return false;
    }
    return true;
}

static void commit(fkf_filter *f, const fkf_row *rows, uint32_t n_rows, const BlockResult &br,
                   uint32_t iterations)
{
    const size_t n = f->n, m = f->m, k = f->k;
    PersistHead &h = *f->head;

    /* per-sensor statistics of the block */
    std::memset(f->blk_flags, 0, k * sizeof(uint32_t));
    VecMap(f->blk_sv2, k).setZero();
    VecMap(f->blk_sr, k).setZero();
    uint32_t skipped = 0, rejected = 0;
    for (uint32_t i = 0; i < n_rows; i++) {
        const uint32_t s = rows[i].sensor;
        const fkf_row_result &res = f->row_tmp[i];
        SensorState &ss = f->sensors[s];
        f->blk_flags[s] |= FLAG_HAD_ROWS;
        h.counters.rows_reason[res.reason]++;
        if (res.reason == FKF_ROW_USED) {
            const double z = res.residual / rows[i].sigma;
            f->blk_sv2[s] += z * z;
            f->blk_sr[s] += res.redundancy;
            f->blk_flags[s] |= FLAG_USED;
            ss.rows_used++;
        } else if (res.reason == FKF_ROW_OUTLIER) {
            f->blk_flags[s] |= FLAG_REJECTED;
            ss.rows_rejected++;
            rejected++;
        } else {
            ss.rows_skipped++;
            skipped++;
        }
    }
    for (uint32_t s = 0; s < k; s++) {
        SensorState &ss = f->sensors[s];
        if (f->blk_flags[s] & FLAG_USED)
            ss.consecutive_rejected = 0;
        else if (f->blk_flags[s] & FLAG_REJECTED)
            ss.consecutive_rejected++;
        ss.faulty = f->fault_blocks && ss.consecutive_rejected >= f->fault_blocks;
    }

    window_commit(f);
    if (f->step_lowrank)
        h.counters.low_rank++;
    if (f->step_walk) {
        /* from now on sum.N / zD (set by window_commit) are the whole
         * information and sum.yy the running chi2_window */
        *f->sum.yy = br.chi2_window;
        h.walked = 1;
        VecMap(f->reopen, m).setZero();
    }

    std::memcpy(f->x, f->xn, n * sizeof(double));
    std::memcpy(f->C, f->Cn, n * n * sizeof(double));
    std::memcpy(f->D, f->Dn, n * m * sizeof(double));
    std::memcpy(f->c, f->cn, m * sizeof(double));
    std::memcpy(f->S, f->Sn, m * m * sizeof(double));
    h.cov_factor = f->Sn_factor;
    std::memcpy(f->DS, f->DSn, n * m * sizeof(double));
    std::memcpy(f->s, f->sn, n * sizeof(double));
    std::memcpy(f->cov_s, f->covn, n * n * sizeof(double));
    std::memcpy(f->row_results, f->row_tmp, n_rows * sizeof(fkf_row_result));
    h.last_rows = n_rows;
    readmit_commit(f, rows, n_rows);

    h.block++;
    h.counters.blocks++;
    h.counters.rows += n_rows;
    fkf_summary &sm = h.summary;
    sm.block = h.block;
    sm.rows_in = n_rows;
    sm.rows_used = br.r;
    sm.rows_skipped = skipped;
    sm.rows_rejected = rejected;
    sm.snoop_iterations = iterations;
    sm.chi2 = br.chi2;
    sm.redundancy = br.redundancy;
    sm.chi2_window = br.chi2_window;
    sm.dof_window = br.dof_window;
    if (br.r == 0)
        sm.status = FKF_STATUS_FORECAST_ONLY;
    else if (br.redundancy >= 0.5 && br.chi2 > chi2_quantile_999(br.redundancy))
        sm.status = FKF_STATUS_INCONSISTENT;
    else if (skipped || rejected)
        sm.status = FKF_STATUS_DEGRADED;
    else
        sm.status = FKF_STATUS_OK;
}

/* Index of the used row with the largest |w| over the threshold, or -1. */
static int worst_row(const fkf_filter *f, uint32_t r)
{
    int worst = -1;
    double wmax = f->snoop_threshold;
    for (uint32_t q = 0; q < r; q++) {
        const double w = std::fabs(f->row_tmp[f->used[q]].w);
        if (w > wmax) {
            wmax = w;
            worst = int(q);
        }
    }
    return worst;
}

static uint32_t collect_used(fkf_filter *f, uint32_t n_rows)
{
    uint32_t r = 0;
    for (uint32_t i = 0; i < n_rows; i++)
        if (f->rows[i].reason == FKF_ROW_USED)
            f->used[r++] = i;
    return r;
}

/* The stacked rows' whitened residuals at the solution (sn, cn) into
 * f->v, straight from their equations: (y - h' s - F c) / sigma for the
 * measurement rows, L^-1 (f - s) - L^-1 U c for the forecast rows (what
 * whitened_residuals gets by projecting with the block's reflections).
 * Returns their squared norm, the block's chi-square. */
static double direct_residuals(fkf_filter *f, const fkf_row *rows, uint32_t r)
{
    const uint32_t n = f->n, m = f->m;
    const VecMap sn(f->sn, n), cn(f->cn, m);
    VecMap v(f->v, r + (f->dynamics == FKF_DYNAMIC ? n : 0));
    for (uint32_t q = 0; q < r; q++) {
        const uint32_t i = f->used[q];
        v[q] = (rows[i].value - CVecMap(rows[i].h, n).dot(sn) - row_Fc(f, i, f->cn)) /
               f->rows[i].sigma_used;
    }
    if (f->dynamics == FKF_DYNAMIC) {
        auto vf = v.segment(r, n);
        vf = VecMap(f->Yf, n);
        vf.noalias() -= MatMap(f->Lf, n, n).triangularView<Lower>() * sn;
        vf.noalias() -= MatMap(f->Gf, n, m) * cn;
    }
    return v.squaredNorm();
}

/* Moving window: the solved block without its row i, by the identities of
 * removing one row (x = h / sigma, g = F / sigma, y = value / sigma) from
 * a least-squares problem, instead of solving the block again.  With
 * k = C x / R_jj, R_jj = 1 - x' C x, v = g - D' x (the row's part of the
 * block's reduced calibration rows) and e = y - x' x^ (its misclosure
 * against the bias-free state):
 *   x^ - k e, D - k v', C + R_jj k k'     the bias-free solution,
 *   N~ - v v' / R_jj, b~ - v e / R_jj,    the block's information (a
 *   y~'y~ - e^2 / R_jj                    Schur complement's downdate),
 *   S + (S v)(S v)' / qvv                 Sherman-Morrison, qvv = R_jj -
 *                                         v' S v the row's redundancy,
 *   D S + ((D S v - C x) / qvv) (S v)'    the product of the two,
 * then c = S rhs and the rows' residuals and tests at the new solution:
 * O(m^2 + n m + rows n^2), not a reduction, a rank-n information and an
 * n x m x m product.  Only where that is well conditioned (qvv >=
 * SNOOP_DOWNDATE_MIN: at most a tenfold growth of S's rounding);
 * otherwise, and with forgetting (whose factor must take the block's
 * rows), the block is solved afresh. */
static const double SNOOP_DOWNDATE_MIN = 0.1;

static bool snoop_remove(fkf_filter *f, const fkf_row *rows, uint32_t n_rows, uint32_t i,
                         BlockResult &br)
{
    const uint32_t n = f->n, m = f->m;
    const size_t T = f->max_terms;
    if (!f->window)
        return false;
    full_Sn(f);
    const fkf_row &row = rows[i];
    const double sig = f->rows[i].sigma_used;
    const CVecMap h(row.h, n);
    MatMap Dn(f->Dn, n, m), Cn(f->Cn, n, n), Sn(f->Sn, m, m), Nt(f->Nt, m, m), DSn(f->DSn, n, m);
    VecMap xn(f->xn, n), bt(f->bt, m), rhs(f->rhs, m), cn(f->cn, m);
    VecMap Cx(f->snoop_tmp, n), Ds(f->snoop_tmp + n, n);
    VecMap v(f->snoop_tmp + 2 * n, m), Sv(f->snoop_tmp + 2 * n + m, m);
    Cx.noalias() = Cn * h;
    Cx /= sig;
    const double Rjj = 1.0 - h.dot(Cx) / sig;
    v.noalias() = Dn.transpose() * h;
    v /= -sig;
    for (uint32_t t = 0; t < f->rows[i].n_terms; t++)
        v[f->term_col[i * T + t]] += f->term_coef[i * T + t] / sig;
    Sv.noalias() = Sn * v;
    const double qvv = Rjj - v.dot(Sv);
    if (!(qvv >= SNOOP_DOWNDATE_MIN))
        return false;
    const double e = (row.value - h.dot(xn)) / sig;

    /* D S's update needs the D with the row; the rank-one updates as
     * loops (an Eigen outer product of scaled vectors would take a
     * temporary from the heap) */
    Ds.noalias() = Dn * Sv;
    Ds -= Cx;
    const double iq = 1.0 / qvv, iR = 1.0 / Rjj;
    for (uint32_t j = 0; j < m; j++) {
        const double sj = Sv[j] * iq, vj = v[j] * iR;
        for (uint32_t k = 0; k < m; k++)
            Sn(k, j) += Sv[k] * sj;
        for (uint32_t k = 0; k < n; k++) {
            DSn(k, j) += Ds[k] * sj;
            Dn(k, j) -= Cx[k] * vj;
        }
    }
    for (uint32_t j = 0; j < n; j++)
        for (uint32_t k = 0; k < n; k++)
            Cn(k, j) += Cx[k] * Cx[j] * iR;
    xn -= Cx * (e * iR);
    Nt.selfadjointView<Lower>().rankUpdate(v, -iR);
    bt -= v * (e * iR);
    rhs -= v * (e * iR);
    f->blk_yy -= e * e * iR;
    f->blk_rows -= 1;
    cn.noalias() = Sn * rhs;

    f->rows[i].reason = FKF_ROW_OUTLIER;
    f->blk_stale = true;
    const uint32_t r = collect_used(f, n_rows);
    br.r = r;
    br.p -= 1;
    br.dof_window -= 1;
    br.yy_window -= e * e * iR;
    br.chi2_window = window_chi2(f, br.yy_window);
    corrected_state_from_DS(f);
    br.chi2 = direct_residuals(f, rows, r);
    br.redundancy = block_redundancy(f, br.p);
    row_tests(f, rows, r);
    return true;
}

/* After rank-one removals the block's form still holds the removed
 * rows: rewritten for the rows kept (their terms; T with T'T = D' C^-1 D
 * from the new C and D, by a Cholesky factor L_C of C: T = L_C^-1 D) and
 * N~ made from it, so that the window later takes out exactly what it
 * put in.  False if rounding left C not positive definite. */
static bool reform_block(fkf_filter *f, uint32_t r, uint32_t p)
{
    const uint32_t n = f->n, m = f->m;
    MatMap Lc(f->Rinv, n, n); /* scratch */
    Lc = MatMap(f->Cn, n, n);
    if (!spd_cholesky_lower(f->Rinv, n))
        return false;
    MatMap X(f->blk.X, f->lr_rows, m);
    auto T = X.bottomRows(n);
    T = MatMap(f->Dn, n, m);
    Lc.triangularView<Lower>().solveInPlace(T);
    block_form_info(f, r, p);
    return true;
}

/* Data snooping on the solved block in br: reject the used row with the
 * largest |w| over the threshold and solve again, at most snoop_max_iter
 * times.  A row without which the block is not determined is kept (the
 * solution with it is restored), so snooping never fails a solvable step.
 * Counts the rejections in iterations. */
static int snoop(fkf_filter *f, const fkf_row *rows, uint32_t n_rows, BlockResult &br,
                 uint32_t &iterations)
{
    uint32_t r = br.r;
    while (f->snoop_threshold > 0 && iterations < f->snoop_max_iter) {
        const int q = worst_row(f, r);
        if (q < 0)
            break;
        const uint32_t i = f->used[q];
        const double w = f->row_tmp[i].w;
        if (snoop_remove(f, rows, n_rows, i, br)) {
            r = br.r;
            f->rows[i].w_rejected = w;
            iterations++;
            continue;
        }
        f->rows[i].reason = FKF_ROW_OUTLIER;
        r = collect_used(f, n_rows);
        int err = solve_block(f, rows, r, br);
        if (err == FKF_ESINGULAR) {
            /* without the row the block is not determined: keep it */
            f->rows[i].reason = FKF_ROW_USED;
            r = collect_used(f, n_rows);
            err = solve_block(f, rows, r, br);
            if (err)
                return err;
            break;
        }
        if (err)
            return err;
        f->rows[i].w_rejected = w;
        iterations++;
    }
    if (f->blk_stale && !reform_block(f, br.r, br.p))
        return solve_block(f, rows, br.r, br);
    return FKF_OK;
}

int step(fkf_filter *f, const fkf_row *rows, uint32_t n_rows)
{
    NoMallocScope guard;
    int err = check_rows(f, rows, n_rows);
    if (err)
        return err;

    for (uint32_t s = 0; s < f->k; s++) {
        double vf = 1.0;
        if (f->reweight)
            vf = std::fmin(f->reweight_max, std::fmax(f->reweight_min, window_sensor_factor(f, s, nullptr)));
        f->vf[s] = vf;
    }
    for (uint32_t i = 0; i < n_rows; i++) {
        RowWork &rw = f->rows[i];
        rw.reason = screen_row(rows[i], f->n);
        rw.n_terms = 0;
        rw.w_rejected = 0;
        rw.sigma_used = rw.reason == FKF_ROW_USED ? rows[i].sigma * std::sqrt(f->vf[rows[i].sensor]) : 0;
        f->row_tmp[i] = fkf_row_result{};
        f->row_tmp[i].mdb = -1;
    }

    /* random-walk terms and reopens: collapse their noise into x, C, D
     * and this block's prior for c (fkf_walk.cpp) */
    f->step_walk = f->head->walked != 0;
    f->step_collapsed = false;
    const uint32_t walking = walk_noise(f, 1.0);
    if (walking) {
        err = walk_collapse(f, walking, f->dynamics == FKF_DYNAMIC);
        if (err)
            return err;
        f->step_walk = f->step_collapsed = true;
    }
    if (f->step_walk)
        f->chi2_base = f->head->walked ? *f->sum.yy : f->head->summary.chi2_window;

    if (f->dynamics == FKF_DYNAMIC) {
        err = forecast(f);
        if (err)
            return err;
    }
    effective_terms(f, rows, n_rows);

    window_begin(f);
    BlockResult br{};
    uint32_t iterations = 0;
    err = solve_block(f, rows, collect_used(f, n_rows), br);
    if (err)
        return err;
    err = snoop(f, rows, n_rows, br, iterations);
    if (err)
        return err;
    fill_unused_rows(f, rows, n_rows);
    if (!results_finite(f, n_rows))
        return FKF_ENUMERIC;
    commit(f, rows, n_rows, br, iterations);
    return FKF_OK;
}

double chi2_quantile_999(double dof)
{
    /* Wilson-Hilferty: accurate to a few per cent for dof >= 1, enough
     * for a status flag. */
    const double z = 3.090232306167813; /* standard normal 0.999 quantile */
    const double a = 2.0 / (9.0 * dof);
    const double t = 1.0 - a + z * std::sqrt(a);
    return dof * t * t * t;
}

} // namespace fkf_core
