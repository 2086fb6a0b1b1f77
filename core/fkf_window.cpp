/*
 * fkf_window.cpp - the calibration information over a moving window of W
 * blocks, or with a forgetting factor.
 *
 * Window: a ring of the last W blocks' contributions (information in
 * its structured form, BlockForm: the rows' few terms and the 2n rows
 * [Gf; T], so the ring grows as W (m + 2 n m) instead of W m^2 / 2;
 * right-hand side, objective, rows, per-sensor statistics) and a running
 * sum updated by adding the new block and subtracting the one that
 * leaves, whose N~ window_begin rebuilds from its form with the same
 * code (form_info) that made the one added.  Subtraction accumulates
 * rounding, so a second accumulator sums the blocks afresh; every W
 * blocks it holds exactly the window and replaces the running sum.  Cost
 * per block is O(n m^2) whatever W is, with no periodic spike.
 *
 * Forgetting: square-root information.  The data's upper triangular
 * factor [R | z] is scaled by sqrt(lambda) and updated with the block's
 * reduced rows by Householder reflections (no normal matrix is formed);
 * the prior, never forgotten, is merged in for the solve, so directions
 * no data reaches keep their prior variance.
 *
 * Why the window keeps information sums: an exact moving window must
 * remove the block that leaves, and a square-root factor can only do that
 * by downdating, which is unstable.  Its accuracy is therefore about
 * cond(information) * eps, against eps for the forgetting factor.
 */
#include "fkf_impl.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>

namespace fkf_core {

using Eigen::Lower;

BlockForm ring_slot(const fkf_filter *f, uint32_t slot)
{
    const size_t RT = size_t(f->max_rows) * f->max_terms;
    return BlockForm{f->ring_X + slot * f->lr_stride, f->ring_g + slot * RT,
                     f->ring_col + slot * RT};
}

void form_info(const fkf_filter *f, const BlockForm &b, uint32_t rows, double *Np)
{
    const uint32_t n = f->n, m = f->m, T = f->max_terms;
    MatMap N(Np, m, m);
    N.triangularView<Lower>().setZero(); /* every reader takes the lower triangle */
    for (uint32_t q = 0; q < rows; q++) {
        const double *g = b.g + size_t(q) * T;
        const uint32_t *col = b.col + size_t(q) * T;
        for (uint32_t t = 0; t < T; t++) {
            if (g[t] == 0)
                continue;
            for (uint32_t u = 0; u < T; u++)
                if (col[t] >= col[u])
                    N(col[t], col[u]) += g[t] * g[u];
        }
    }
    const CMatMap X(b.X, f->lr_rows, m);
    if (f->lr_rows > n)
        N.selfadjointView<Lower>().rankUpdate(X.topRows(n).transpose());
    N.selfadjointView<Lower>().rankUpdate(X.bottomRows(n).transpose(), -1.0);
}

/* The information of the block this step's one replaces (zero while the
 * window fills: the ring starts zeroed) into f->Nold. */
void window_begin(fkf_filter *f)
{
    if (!f->window)
        return;
    const uint32_t slot = f->head->ring_head;
    form_info(f, ring_slot(f, slot), uint32_t(f->ring_rows[slot]), f->Nold);
}

/* rhs = P_c0^-1 c0 + b over the window with this block, its objective and
 * rows; for the window also info = P_c0^-1 + N (lower triangle). */
void window_info(const fkf_filter *f, double *yy, double *rows)
{
    const uint32_t m = f->m;
    MatMap info(f->info, m, m);
    VecMap rhs(f->rhs, m);
    const MatMap sumN(f->sum.N, m, m);
    const MatMap Nt(f->Nt, m, m);
    const VecMap sumb(f->sum.b, m);
    const VecMap bt(f->bt, m);

    if (f->window) {
        const uint32_t slot = f->head->ring_head;
        const MatMap old(f->Nold, m, m);
        const double *oldb = f->ring_b + size_t(slot) * m;
        for (uint32_t j = 0; j < m; j++)
            for (uint32_t i = j; i < m; i++)
                info(i, j) = sumN(i, j) - old(i, j) + Nt(i, j);
        for (uint32_t j = 0; j < m; j++) {
            info(j, j) += f->pc0inv[j];
            rhs[j] = sumb[j] - oldb[j] + bt[j];
        }
        *yy = *f->sum.yy - f->ring_yy[slot] + f->blk_yy;
        *rows = *f->sum.rows - f->ring_rows[slot] + f->blk_rows;
    } else {
        const double lam = f->forgetting;
        rhs = lam * sumb + bt;
        *yy = lam * *f->sum.yy + f->blk_yy;
        *rows = lam * *f->sum.rows + f->blk_rows;
    }
    for (uint32_t j = 0; j < m; j++)
        rhs[j] += f->pc0inv[j] * f->c0[j];
}

/* Householder update of an upper triangular m x (m + 1) factor T = [R | z]
 * (column-major, leading dimension m) with `rows` rows G = [G | y]
 * (leading dimension ldg), which it overwrites.  staircase: row i of G is
 * zero left of column i (diagonal prior rows), so column j involves rows
 * 0..j only.  Cost about 2 rows m^2. */
void tri_update(double *Tp, uint32_t m, double *Gp, size_t ldg, uint32_t rows, bool staircase,
                double *work)
{
    using Stride = Eigen::OuterStride<>;
    Eigen::Map<Eigen::MatrixXd> T(Tp, m, m + 1);
    Eigen::Map<Eigen::MatrixXd, 0, Stride> G(Gp, rows, m + 1, Stride(ldg));
    for (uint32_t j = 0; j < m; j++) {
        const uint32_t a = staircase ? std::min(rows, j + 1) : rows;
        auto x = G.col(j).head(a);
        const double sigma = x.squaredNorm();
        if (sigma == 0)
            continue;
        const double alpha = T(j, j);
        const double mu = std::sqrt(alpha * alpha + sigma);
        const double beta = alpha > 0 ? -mu : mu;
        const double tau = (beta - alpha) / beta;
        x /= alpha - beta;
        T(j, j) = beta;
        const uint32_t rest = m - j;
        Eigen::Map<Eigen::RowVectorXd> w(work, rest);
        auto Gr = G.block(0, j + 1, a, rest);
        w.noalias() = x.transpose() * Gr;
        w += T.row(j).segment(j + 1, rest);
        T.row(j).segment(j + 1, rest) -= tau * w;
        x *= tau;
        Gr.noalias() -= x * w;
    }
}

/* The block's contribution to acc, all but the information (which
 * window_commit adds in the same pass as the running sum's). */
static void accum_add(const fkf_filter *f, Accum &acc)
{
    const uint32_t m = f->m, k = f->k;
    for (uint32_t j = 0; j < m; j++)
        acc.b[j] += f->bt[j];
    *acc.yy += f->blk_yy;
    *acc.rows += f->blk_rows;
    for (uint32_t s = 0; s < k; s++) {
        acc.sv2[s] += f->blk_sv2[s];
        acc.sr[s] += f->blk_sr[s];
    }
}

static void accum_zero(const fkf_filter *f, Accum &acc)
{
    const size_t m = f->m, k = f->k;
    MatMap(acc.N, m, m).setZero();
    VecMap(acc.b, m).setZero();
    *acc.yy = 0;
    *acc.rows = 0;
    VecMap(acc.sv2, k).setZero();
    VecMap(acc.sr, k).setZero();
}

static void accum_copy(const fkf_filter *f, Accum &dst, const Accum &src)
{
    const size_t m = f->m, k = f->k;
    MatMap(dst.N, m, m) = MatMap(src.N, m, m);
    VecMap(dst.b, m) = VecMap(src.b, m);
    *dst.yy = *src.yy;
    *dst.rows = *src.rows;
    VecMap(dst.sv2, k) = VecMap(src.sv2, k);
    VecMap(dst.sr, k) = VecMap(src.sr, k);
}

void window_commit(fkf_filter *f)
{
    const uint32_t m = f->m, k = f->k;
    Accum &sum = f->sum;
    if (!f->window) {
        const double lam = f->forgetting;
        /* the factor updated by solve_block (Tn) becomes the data's factor */
        const MatMap Tn(f->Tn, m, m + 1);
        MatMap(sum.N, m, m) = Tn.leftCols(m);
        VecMap(f->zD, m) = Tn.col(m);
        VecMap(sum.b, m) *= lam;
        VecMap(sum.b, m) += VecMap(f->bt, m);
        *sum.yy = lam * *sum.yy + f->blk_yy;
        *sum.rows = lam * *sum.rows + f->blk_rows;
        for (uint32_t s = 0; s < k; s++) {
            sum.sv2[s] = lam * sum.sv2[s] + f->blk_sv2[s];
            sum.sr[s] = lam * sum.sr[s] + f->blk_sr[s];
        }
        return;
    }

    const uint32_t slot = f->head->ring_head;
    double *oldb = f->ring_b + size_t(slot) * m;
    double *oldsv2 = f->ring_sv2 + size_t(slot) * k;
    double *oldsr = f->ring_sr + size_t(slot) * k;
    MatMap N(sum.N, m, m), Nf(f->fresh.N, m, m);
    const MatMap Nt(f->Nt, m, m), old(f->Nold, m, m);
    for (uint32_t j = 0; j < m; j++)
        for (uint32_t i = j; i < m; i++) {
            N(i, j) += Nt(i, j) - old(i, j);
            Nf(i, j) += Nt(i, j);
        }
    const BlockForm to = ring_slot(f, slot);
    const size_t RT = size_t(f->max_rows) * f->max_terms;
    std::memcpy(to.X, f->blk.X, size_t(f->lr_rows) * m * sizeof(double));
    std::memcpy(to.g, f->blk.g, RT * sizeof(double));
    std::memcpy(to.col, f->blk.col, RT * sizeof(uint32_t));
    for (uint32_t j = 0; j < m; j++) {
        sum.b[j] += f->bt[j] - oldb[j];
        oldb[j] = f->bt[j];
    }
    *sum.yy += f->blk_yy - f->ring_yy[slot];
    f->ring_yy[slot] = f->blk_yy;
    *sum.rows += f->blk_rows - f->ring_rows[slot];
    f->ring_rows[slot] = f->blk_rows;
    for (uint32_t s = 0; s < k; s++) {
        sum.sv2[s] += f->blk_sv2[s] - oldsv2[s];
        oldsv2[s] = f->blk_sv2[s];
        sum.sr[s] += f->blk_sr[s] - oldsr[s];
        oldsr[s] = f->blk_sr[s];
    }
    f->head->ring_head = slot + 1 == f->window ? 0 : slot + 1;

    accum_add(f, f->fresh);
    if (++f->head->fresh_count == f->window) {
        accum_copy(f, sum, f->fresh);
        accum_zero(f, f->fresh);
        f->head->fresh_count = 0;
        f->head->counters.resums++;
    }
}

/* Variance factor of a sensor over the window: sum v^2 / sum r. */
double window_sensor_factor(const fkf_filter *f, uint32_t sensor, double *redundancy)
{
    double r = f->sum.sr[sensor];
    if (redundancy)
        *redundancy = r;
    if (!(r >= 0.5))
        return 1.0;
    double v = f->sum.sv2[sensor] / r;
    return v >= 0 ? v : 1.0;
}

} // namespace fkf_core
