/*
 * fkf_layout.cpp - model validation and the one-arena memory layout.
 */
#include "fkf_impl.hpp"

#include <cmath>
#include <cstring>

namespace fkf_core {

/* Bounds that keep every size product far from overflow and the arena
 * within what a process can map. */
static const uint32_t MAX_STATES = 1024;
static const uint32_t MAX_CAL = 8192;
static const uint32_t MAX_SENSORS = 65536;
static const uint32_t MAX_ROWS = 65536;
static const uint32_t MAX_TERMS = 64;
static const uint32_t MAX_WINDOW = 10000000;

static bool finite_all(const double *p, size_t count)
{
    for (size_t i = 0; i < count; i++)
        if (!std::isfinite(p[i]))
            return false;
    return true;
}

static bool symmetric_psd_diag(const double *P, uint32_t n)
{
    for (uint32_t i = 0; i < n; i++) {
        if (!(P[i * n + i] >= 0))
            return false;
        for (uint32_t j = 0; j < i; j++)
            if (std::fabs(P[i * n + j] - P[j * n + i]) >
                1e-9 * (std::fabs(P[i * n + j]) + std::fabs(P[j * n + i])) + 1e-300)
                return false;
    }
    return true;
}

int model_check(const fkf_model *m)
{
    if (!m)
        return FKF_EINVAL;
    if (m->n_states < 1 || m->n_states > MAX_STATES || m->n_cal < 1 || m->n_cal > MAX_CAL ||
        m->n_sensors < 1 || m->n_sensors > MAX_SENSORS || m->max_rows > MAX_ROWS ||
        m->max_terms > MAX_TERMS)
        return FKF_EINVAL;
    if (m->dynamics != FKF_DYNAMIC && m->dynamics != FKF_STATIC)
        return FKF_EINVAL;
    if (m->window > MAX_WINDOW)
        return FKF_EINVAL;
    if (m->window == 0 && !(m->forgetting > 0 && m->forgetting <= 1))
        return FKF_EINVAL;
    if (!(m->snoop_threshold >= 0) || !std::isfinite(m->snoop_threshold))
        return FKF_EINVAL;
    if (m->reweight && !(m->reweight_min > 0 && m->reweight_min <= 1 && m->reweight_max >= 1 &&
                         std::isfinite(m->reweight_max)))
        return FKF_EINVAL;
    if (!(m->min_redundancy >= 0 && m->min_redundancy < 1))
        return FKF_EINVAL;
    /* one block has no scatter to tell a step from a stuck sensor */
    if (m->readmit_blocks == 1 || m->readmit_blocks > FKF_MAX_READMIT_BLOCKS)
        return FKF_EINVAL;
    if (m->bias_col)
        for (uint32_t s = 0; s < m->n_sensors; s++)
            if (m->bias_col[s] < -1 || m->bias_col[s] >= int64_t(m->n_cal))
                return FKF_EINVAL;
    size_t n = m->n_states, mc = m->n_cal;
    if (!m->c_sigma || !finite_all(m->c_sigma, mc))
        return FKF_EINVAL;
    for (size_t i = 0; i < mc; i++)
        if (!(m->c_sigma[i] > 0) || m->c_sigma[i] > FKF_MAX_MAGNITUDE)
            return FKF_EINVAL;
    if (m->c0 && !finite_all(m->c0, mc))
        return FKF_EINVAL;
    if (m->c_walk) {
        /* a variance per block: beyond FKF_MAX_MAGNITUDE^2 it is no
         * calibration any more, and products of it would overflow */
        for (size_t i = 0; i < mc; i++)
            if (!(m->c_walk[i] >= 0) || !(m->c_walk[i] <= FKF_MAX_MAGNITUDE * FKF_MAX_MAGNITUDE))
                return FKF_EINVAL;
        /* a moving window sums the information of its blocks about one
         * constant c: a walking term has no such sum */
        for (size_t i = 0; i < mc; i++)
            if (m->window && m->c_walk[i] > 0)
                return FKF_EINVAL;
    }
    if (m->dynamics == FKF_DYNAMIC) {
        if (!m->Q || !m->P0)
            return FKF_EINVAL;
        if ((m->A && !finite_all(m->A, n * n)) || !finite_all(m->Q, n * n) ||
            !finite_all(m->P0, n * n) || (m->x0 && !finite_all(m->x0, n)))
            return FKF_EINVAL;
        if (!symmetric_psd_diag(m->Q, m->n_states) || !symmetric_psd_diag(m->P0, m->n_states))
            return FKF_EINVAL;
    }
    return FKF_OK;
}

static void take_accum(Accum &acc, Arena &a, uint32_t m, uint32_t k)
{
    acc.N = a.take<double>(size_t(m) * m);
    acc.b = a.take<double>(m);
    acc.yy = a.take<double>(1);
    acc.rows = a.take<double>(1);
    acc.sv2 = a.take<double>(k);
    acc.sr = a.take<double>(k);
}

void layout(fkf_filter *f, Arena &a)
{
    const size_t n = f->n, m = f->m, k = f->k, R = f->max_rows, T = f->max_terms;
    const size_t W = f->window;
    const size_t p = R + n;
    f->lr_rows = uint32_t(f->dynamics == FKF_DYNAMIC ? 2 * n : n);
    f->lr_stride = (size_t(f->lr_rows) * m + 7) & ~size_t(7); /* slots 64-byte aligned */

    f->A = a.take<double>(n * n);
    f->Q = a.take<double>(n * n);
    f->x0 = a.take<double>(n);
    f->P0 = a.take<double>(n * n);
    f->c0 = a.take<double>(m);
    f->pc0inv = a.take<double>(m);
    f->bias_col = a.take<int32_t>(k);
    f->c_walk = W ? nullptr : a.take<double>(m);

    /* persistent range: keep it contiguous */
    size_t begin = (a.used() + 63) & ~size_t(63);
    f->head = a.take<PersistHead>(1);
    f->persist = reinterpret_cast<unsigned char *>(f->head);
    f->x = a.take<double>(n);
    f->C = a.take<double>(n * n);
    f->D = a.take<double>(n * m);
    f->c = a.take<double>(m);
    f->S = a.take<double>(m * m);
    f->DS = a.take<double>(n * m);
    f->s = a.take<double>(n);
    f->cov_s = a.take<double>(n * n);
    take_accum(f->sum, a, f->m, f->k);
    f->zD = a.take<double>(m);
    if (W) {
        take_accum(f->fresh, a, f->m, f->k);
        f->ring_X = a.take<double>(W * f->lr_stride);
        f->ring_g = a.take<double>(W * R * T);
        f->ring_col = a.take<uint32_t>(W * R * T);
        f->ring_b = a.take<double>(W * m);
        f->ring_yy = a.take<double>(W);
        f->ring_rows = a.take<double>(W);
        f->ring_sv2 = a.take<double>(W * k);
        f->ring_sr = a.take<double>(W * k);
    } else {
        f->fresh = Accum{};
        f->ring_X = f->ring_g = nullptr;
        f->ring_col = nullptr;
        f->ring_b = f->ring_yy = f->ring_rows = f->ring_sv2 = f->ring_sr = nullptr;
    }
    f->sensors = a.take<SensorState>(k);
    /* a moving window cannot re-open a term: no step search, no ring */
    const size_t L = W ? 0 : f->readmit_blocks;
    f->rm_ring = L ? a.take<double>(k * L * RM_FIELDS) : nullptr;
    f->row_results = a.take<fkf_row_result>(R);
    f->reopen = W ? nullptr : a.take<double>(m);
    f->persist_size = ((a.used() + 63) & ~size_t(63)) - begin;

    f->M = a.take<double>(p * (n + m + 1));
    f->tau = a.take<double>(n);
    f->work = a.take<double>(n + m + 1);
    f->f = a.take<double>(n);
    f->U = a.take<double>(n * m);
    f->Pm = a.take<double>(n * n);
    f->Lf = a.take<double>(n * n);
    f->Gf = a.take<double>(n * m);
    f->Yf = a.take<double>(n);
    f->s_fc = a.take<double>(n);
    f->xn = a.take<double>(n);
    f->Cn = a.take<double>(n * n);
    f->Dn = a.take<double>(n * m);
    f->Rinv = a.take<double>(n * n);
    f->Nt = a.take<double>(m * m);
    f->bt = a.take<double>(m);
    f->blk.X = a.take<double>(f->lr_rows * m);
    f->blk.g = a.take<double>(R * T);
    f->blk.col = a.take<uint32_t>(R * T);
    f->Nold = W ? a.take<double>(m * m) : nullptr;
    /* the smallest change has 2 lr_rows columns: below that, never */
    f->lr_max = W ? uint32_t(m / LOWRANK_FRACTION) : 0;
    if (f->lr_max < 2 * f->lr_rows)
        f->lr_max = 0;
    const size_t K = f->lr_max;
    f->lr_U = K ? a.take<double>(m * K) : nullptr;
    f->lr_Y = K ? a.take<double>(m * K) : nullptr;
    f->lr_X = K ? a.take<double>(K * m) : nullptr;
    f->lr_K = K ? a.take<double>(K * K) : nullptr;
    f->lr_sign = K ? a.take<double>(K) : nullptr;
    f->lr_perm = K ? a.take<uint32_t>(K) : nullptr;
    f->lr_probe = K ? a.take<double>(3 * m) : nullptr;
    f->info = a.take<double>(m * m);
    f->rhs = a.take<double>(m);
    f->cn = a.take<double>(m);
    f->Sn = a.take<double>(m * m);
    f->inv_tmp = a.take<double>(m * SPD_INVERSE_TMP_COLS);
    f->snoop_tmp = a.take<double>(2 * n + 2 * m);
    f->DSn = a.take<double>(n * m);
    f->sn = a.take<double>(n);
    f->covn = a.take<double>(n * n);
    f->DSD = a.take<double>(n * n);
    f->cov_tmp = cov_factor_form(f) ? a.take<double>(4 * n * m) : nullptr;
    f->e = a.take<double>(p);
    f->v = a.take<double>(p);
    if (!W) {
        f->Tn = a.take<double>(m * (m + 1));
        f->Tt = a.take<double>(m * (m + 1));
        f->Gp = a.take<double>(m * (m + 1));
    } else {
        f->Tn = f->Tt = f->Gp = nullptr;
    }
    f->a = a.take<double>(n);
    f->term_coef = a.take<double>(R * T);
    f->term_col = a.take<uint32_t>(R * T);
    f->rows = a.take<RowWork>(R);
    f->row_tmp = a.take<fkf_row_result>(R);
    f->used = a.take<uint32_t>(R);
    f->vf = a.take<double>(k);
    f->blk_sv2 = a.take<double>(k);
    f->blk_sr = a.take<double>(k);
    f->blk_flags = a.take<uint32_t>(k);
    f->qc = W ? nullptr : a.take<double>(m);
    f->walk_col = W ? nullptr : a.take<uint32_t>(m);
}

/* Row-major (API) to column-major (internal) copy of an n x n matrix. */
static void copy_square_transposed(double *dst, const double *src, uint32_t n)
{
    for (uint32_t i = 0; i < n; i++)
        for (uint32_t j = 0; j < n; j++)
            dst[j * n + i] = src[i * n + j];
}

void reset_state(fkf_filter *f, const fkf_model *model)
{
    const uint32_t n = f->n, m = f->m;
    std::memset(f->persist, 0, f->persist_size);
    if (model->A)
        copy_square_transposed(f->A, model->A, n);
    else
        MatMap(f->A, n, n).setIdentity();
    if (model->Q)
        copy_square_transposed(f->Q, model->Q, n);
    else
        MatMap(f->Q, n, n).setZero();
    if (model->P0)
        copy_square_transposed(f->P0, model->P0, n);
    else
        MatMap(f->P0, n, n).setZero();
    for (uint32_t i = 0; i < n; i++)
        f->x0[i] = model->x0 ? model->x0[i] : 0.0;
    for (uint32_t s = 0; s < f->k; s++)
        f->bias_col[s] = model->bias_col ? model->bias_col[s] : -1;
    for (uint32_t j = 0; j < m; j++) {
        f->c0[j] = model->c0 ? model->c0[j] : 0.0;
        f->pc0inv[j] = 1.0 / (model->c_sigma[j] * model->c_sigma[j]);
        if (f->c_walk)
            f->c_walk[j] = model->c_walk ? model->c_walk[j] : 0.0;
    }
    /* Before the first block: the prior. */
    VecMap(f->x, n) = VecMap(f->x0, n);
    MatMap(f->C, n, n) = MatMap(f->P0, n, n);
    MatMap(f->D, n, m).setZero();
    VecMap(f->c, m) = VecMap(f->c0, m);
    MatMap S(f->S, m, m);
    S.setZero();
    for (uint32_t j = 0; j < m; j++)
        S(j, j) = 1.0 / f->pc0inv[j];
    f->head->cov_factor = 0;
    MatMap(f->DS, n, m).setZero();
    VecMap(f->s, n) = VecMap(f->x0, n);
    MatMap(f->cov_s, n, n) = MatMap(f->P0, n, n);
    f->head->summary.status = FKF_STATUS_FORECAST_ONLY;
}

} // namespace fkf_core
