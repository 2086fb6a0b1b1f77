/*
 * fkf_walk.cpp - random-walk calibration terms: the collapse of the
 * calibration's process noise into the bias-free recursion.
 *
 * Between blocks the filter knows c ~ N(c^, S) and, given c, the states
 * s = x - D c + e, e ~ N(0, C) independent of c's error (fkf-math.md).
 * A walk c' = c + w, w ~ N(0, Qc), Qc diagonal, leaves c' ~ N(c^, Pi),
 * Pi = S + Qc, and conditioning c on c' (E[c | c'] = c^ + S Pi^-1 (c' - c^),
 * Var(c | c') = S - S Pi^-1 S = Qc Pi^-1 S) re-expresses the states in c':
 *
 *   K = Qc Pi^-1,  x <- x - D K c^,  D <- D (I - K),
 *   C <- C + D (Qc Pi^-1 S) D'.
 *
 * That is the augmented-state Kalman filter's prediction of [s; c] with
 * Qc in its calibration block, written in the two-stage variables.  The
 * block's prior for c' is then N(c^, Pi): its square-root information
 * [R | R c^] (R'R = Pi^-1, R upper triangular) replaces "prior plus
 * forgotten data" in the QR update of the step.
 *
 * K has rows only for the walking terms (Qc_jj > 0), so the state part
 * costs O(n m w) for w walking terms; the factor of Pi is O(m^3), the
 * same order as the step's solve of S.  Everything lands in scratch (the
 * step and the gap forecast copy it into the persistent state once they
 * have succeeded): xn, Cn, Dn, and [R | R c^] in Gp; Pi is left in info.
 */
#include "fkf_impl.hpp"

#include <cmath>

namespace fkf_core {

/* qc = scale c_walk + the pending reopens; the walking terms into
 * walk_col.  Returns how many walk (0 with a moving window). */
uint32_t walk_noise(fkf_filter *f, double scale)
{
    if (f->window)
        return 0;
    uint32_t w = 0;
    for (uint32_t j = 0; j < f->m; j++) {
        const double q = scale * f->c_walk[j] + f->reopen[j];
        f->qc[j] = q;
        if (q > 0)
            f->walk_col[w++] = j;
    }
    return w;
}

/* The collapse of qc (walk_noise) with `walking` terms.  states: also
 * re-express x, C, D (into xn, Cn, Dn); a static step does not need
 * them, its block's states are new unknowns. */
int walk_collapse(fkf_filter *f, uint32_t walking, bool states)
{
    const uint32_t n = f->n, m = f->m, w = walking;
    const MatMap S(f->S, m, m);
    const VecMap c(f->c, m);
    MatMap Pi(f->info, m, m);
    MatMap L(f->Tt, m, m);     /* reversed factor (scratch; Tt is m x (m+1)) */
    MatMap Rp(f->Gp, m, m);    /* [R | z] = Gp, leading dimension m */
    VecMap zp(f->Gp + size_t(m) * m, m);
    MatMap Pc(f->Nt, m, m);    /* columns of Pi^-1 of the walking terms */

    if (f->head->cov_factor)
        tri_gram_lower(f->S, m, f->info); /* S from its factor, into Pi */
    else
        Pi = S;
    for (uint32_t q = 0; q < w; q++)
        Pi(f->walk_col[q], f->walk_col[q]) += f->qc[f->walk_col[q]];
    /* Pi = U U' with U upper triangular, from the Cholesky factor of the
     * reversed matrix (J Pi J = L L', U = J L J); then R = U^-1 = J L^-1 J
     * is upper triangular with R'R = Pi^-1, as the QR update needs. */
    L = Pi.reverse();
    {
        Eigen::Ref<Eigen::MatrixXd> Lref(L);
        Eigen::LLT<Eigen::Ref<Eigen::MatrixXd>, Eigen::Lower> llt(Lref);
        if (llt.info() != Eigen::Success)
            return FKF_ENOTPD;
    }
    Rp.setIdentity();
    L.triangularView<Eigen::Lower>().solveInPlace(Rp);
    Rp.reverseInPlace();
    Rp.triangularView<Eigen::StrictlyLower>().setZero();
    zp.noalias() = Rp.triangularView<Eigen::Upper>() * c;

    if (!states)
        return FKF_OK;
    /* Pi^-1 e_j = R' (R e_j); R e_j is zero below row j */
    for (uint32_t q = 0; q < w; q++) {
        const uint32_t j = f->walk_col[q];
        Pc.col(q).noalias() = Rp.topRows(j + 1).transpose() * Rp.col(j).head(j + 1);
    }
    const MatMap D(f->D, n, m), C(f->C, n, n);
    const VecMap x(f->x, n);
    MatMap Dn(f->Dn, n, m), Cn(f->Cn, n, n), DJ(f->U, n, w), E(f->DSn, n, w);
    VecMap xn(f->xn, n), kc(f->rhs, w);
    /* the walking block of Qc Pi^-1 S = Qc - Qc Pi^-1 Qc (into info: Pi
     * is no longer needed), and D's walking columns */
    MatMap Mw(f->info, w, w);
    for (uint32_t r = 0; r < w; r++) {
        const uint32_t jr = f->walk_col[r];
        for (uint32_t q = 0; q < w; q++) {
            const uint32_t jq = f->walk_col[q];
            Mw(q, r) = -f->qc[jq] * Pc(jq, r) * f->qc[jr];
        }
        Mw(r, r) += f->qc[jr];
        DJ.col(r) = D.col(jr);
    }
    for (uint32_t r = 0; r < w; r++)
        for (uint32_t q = r + 1; q < w; q++)
            Mw(q, r) = Mw(r, q) = 0.5 * (Mw(q, r) + Mw(r, q));
    E.noalias() = DJ * Mw;
    Cn = C;
    Cn.noalias() += E * DJ.transpose();
    for (uint32_t j = 0; j < n; j++)
        for (uint32_t i = j + 1; i < n; i++)
            Cn(i, j) = Cn(j, i) = 0.5 * (Cn(i, j) + Cn(j, i));
    /* K's walking rows are qc_j (Pi^-1 e_j)': D K = (DJ diag(qc_J)) Pc' */
    for (uint32_t q = 0; q < w; q++)
        DJ.col(q) *= f->qc[f->walk_col[q]];
    kc.noalias() = Pc.leftCols(w).transpose() * c;
    xn = x;
    xn.noalias() -= DJ * kc;
    Dn = D;
    Dn.noalias() -= DJ * Pc.leftCols(w).transpose();
    return FKF_OK;
}

} // namespace fkf_core
