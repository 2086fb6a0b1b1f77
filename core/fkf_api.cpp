/*
 * fkf_api.cpp - the extern "C" entry points.  Each one catches every
 * exception: none may cross into C.
 */
#include "fkf_impl.hpp"

#include <cmath>
#include <cstdlib>
#include <cstring>
#include <new>

using namespace fkf_core;

#define FKF_GUARD(body)                                                                            \
    try {                                                                                          \
        body                                                                                       \
    } catch (const std::bad_alloc &) {                                                             \
        return FKF_ENOMEM;                                                                         \
    } catch (...) {                                                                                \
        return FKF_EINTERNAL;                                                                      \
    }

extern "C" {

const char *fkf_strerror(int err)
{
    switch (err) {
    case FKF_OK: return "success";
    case FKF_EINVAL: return "invalid argument or model";
    case FKF_ENOMEM: return "out of memory";
    case FKF_ESIZE: return "more rows or terms than the model allows";
    case FKF_ENOTPD: return "covariance or information matrix not positive definite";
    case FKF_ESINGULAR: return "block states not determined by the rows";
    case FKF_ENUMERIC: return "result would not be finite; block not applied";
    case FKF_EBUFFER: return "buffer too small";
    case FKF_EFORMAT: return "not an fkf checkpoint, or corrupt";
    case FKF_EVERSION: return "checkpoint format version not supported";
    case FKF_EMODEL: return "checkpoint made with another model";
    case FKF_EINTERNAL: return "internal error";
    case FKF_EISA: return "instruction set named by FKF_ISA not available";
    default: return "unknown error";
    }
}

void fkf_model_init(fkf_model *model)
{
    if (!model)
        return;
    std::memset(model, 0, sizeof *model);
    model->max_terms = 3;
    model->dynamics = FKF_DYNAMIC;
    model->forgetting = 1.0;
    model->snoop_threshold = 3.29;
    model->snoop_max_iter = 5;
    model->fault_blocks = 10;
    model->reweight_min = 0.25;
    model->reweight_max = 16.0;
    model->min_redundancy = 1e-6;
    model->readmit_blocks = 10;
}

int fkf_model_check(const fkf_model *model)
{
    FKF_GUARD(return model_check(model);)
}

static void copy_model_scalars(fkf_filter *f, const fkf_model *m)
{
    f->n = m->n_states;
    f->m = m->n_cal;
    f->k = m->n_sensors;
    f->max_rows = m->max_rows;
    f->max_terms = m->max_terms;
    f->dynamics = m->dynamics;
    f->window = m->window;
    f->forgetting = m->window ? 1.0 : m->forgetting;
    f->snoop_threshold = m->snoop_threshold;
    f->snoop_max_iter = m->snoop_max_iter;
    f->fault_blocks = m->fault_blocks;
    f->reweight = m->reweight;
    f->reweight_min = m->reweight_min;
    f->reweight_max = m->reweight_max;
    f->min_redundancy = m->min_redundancy;
    f->readmit_blocks = m->readmit_blocks;
    /* What a checkpoint depends on: the layout and the meaning of the sums.
     * Not c_walk: like Q it may be retuned between runs (PersistHead.walked
     * says what the stored information is, and either kind continues
     * exactly under any c_walk). */
    uint64_t h = 1469598103934665603ULL;
    const uint32_t dims[] = {f->n, f->m, f->k, f->max_rows, f->max_terms, uint32_t(f->dynamics),
                             f->window};
    h = fnv1a(dims, sizeof dims, h);
    h = fnv1a(&f->forgetting, sizeof f->forgetting, h);
    if (f->readmit_blocks && !f->window) /* the misclosure rings' length */
        h = fnv1a(&f->readmit_blocks, sizeof f->readmit_blocks, h);
    f->model_hash = h;
}

static size_t total_size(const fkf_model *model)
{
    fkf_filter tmp{};
    copy_model_scalars(&tmp, model);
    Arena count(nullptr, 0);
    count.take<fkf>(1);
    layout(&tmp, count);
    if (count.overflow())
        return 0;
    return count.used() + 64;
}

size_t fkf_checkpoint_size_of(const fkf_model *model)
{
    try {
        if (model_check(model) != FKF_OK || !total_size(model))
            return 0;
        fkf_filter tmp{};
        copy_model_scalars(&tmp, model);
        Arena count(nullptr, 0);
        count.take<fkf>(1); /* as fkf_create lays it out */
        layout(&tmp, count);
        return checkpoint_bytes(tmp.persist_size);
    } catch (...) {
        return 0;
    }
}

size_t fkf_memory_size(const fkf_model *model)
{
    try {
        if (model_check(model) != FKF_OK)
            return 0;
        return total_size(model);
    } catch (...) {
        return 0;
    }
}

int fkf_create(const fkf_model *model, void *arena, size_t arena_size, fkf **out)
{
    FKF_GUARD({
        if (!out)
            return FKF_EINVAL;
        *out = nullptr;
        int err = model_check(model);
        if (err)
            return err;
        const size_t size = total_size(model);
        if (!size)
            return FKF_EINVAL;
        bool owns = false;
        if (!arena) {
            arena = std::aligned_alloc(64, (size + 63) & ~size_t(63));
            if (!arena)
                return FKF_ENOMEM;
            owns = true;
            arena_size = size;
        } else if (arena_size < size || (reinterpret_cast<uintptr_t>(arena) & 63)) {
            return FKF_EBUFFER;
        }
        std::memset(arena, 0, size);
        Arena a(arena, arena_size);
        fkf *f = new (a.take<fkf>(1)) fkf();
        copy_model_scalars(f, model);
        f->owns_memory = owns;
        f->memory = arena;
        f->memory_size = size;
        layout(f, a);
        if (a.overflow()) {
            if (owns)
                std::free(arena);
            return FKF_EINTERNAL;
        }
        reset_state(f, model);
        *out = f;
        return FKF_OK;
    })
}

void fkf_destroy(fkf *f)
{
    if (!f)
        return;
    const bool owns = f->owns_memory;
    void *mem = f->memory;
    f->~fkf();
    if (owns)
        std::free(mem);
}

int fkf_step(fkf *f, const fkf_row *rows, uint32_t n_rows, fkf_summary *summary)
{
    FKF_GUARD({
        if (!f)
            return FKF_EINVAL;
        int err = step(f, rows, n_rows);
        if (err)
            f->head->counters.step_errors++;
        else if (summary)
            *summary = f->head->summary;
        return err;
    })
}

int fkf_reopen(fkf *f, uint32_t col, double variance)
{
    if (!f || f->window || col >= f->m || !(variance > 0) ||
        !(variance <= FKF_MAX_MAGNITUDE * FKF_MAX_MAGNITUDE))
        return FKF_EINVAL;
    const double v = f->reopen[col] + variance;
    if (!(v <= FKF_MAX_MAGNITUDE * FKF_MAX_MAGNITUDE))
        return FKF_EINVAL;
    f->reopen[col] = v;
    return FKF_OK;
}

int fkf_forecast(fkf *f, uint64_t blocks)
{
    FKF_GUARD({
        if (!f)
            return FKF_EINVAL;
        return forecast_gap(f, blocks);
    })
}

/* Column-major internal matrix to row-major output. */
static void out_matrix(double *dst, const double *src, uint32_t rows, uint32_t cols)
{
    for (uint32_t i = 0; i < rows; i++)
        for (uint32_t j = 0; j < cols; j++)
            dst[size_t(i) * cols + j] = src[size_t(j) * rows + i];
}

int fkf_get_state(const fkf *f, double *s, double *cov_s)
{
    if (!f)
        return FKF_EINVAL;
    if (s)
        std::memcpy(s, f->s, f->n * sizeof(double));
    if (cov_s)
        out_matrix(cov_s, f->cov_s, f->n, f->n);
    return FKF_OK;
}

int fkf_get_cal(const fkf *f, double *c, double *cov_c)
{
    if (!f)
        return FKF_EINVAL;
    if (c)
        std::memcpy(c, f->c, f->m * sizeof(double));
    if (cov_c && f->head->cov_factor)
        tri_gram_lower(f->S, f->m, cov_c); /* symmetric: either order */
    else if (cov_c)
        out_matrix(cov_c, f->S, f->m, f->m);
    return FKF_OK;
}

int fkf_get_cal_cov(const fkf *f, const uint32_t *cols, uint32_t n_cols, double *cov)
{
    if (!f || (n_cols && (!cols || !cov)))
        return FKF_EINVAL;
    for (uint32_t a = 0; a < n_cols; a++)
        if (cols[a] >= f->m)
            return FKF_EINVAL;
    for (uint32_t a = 0; a < n_cols; a++)
        for (uint32_t b = 0; b < n_cols; b++)
            cov[size_t(a) * n_cols + b] = cov_entry(f->S, f->m, f->head->cov_factor, cols[a], cols[b]);
    return FKF_OK;
}

int fkf_get_cal_sd(const fkf *f, double *c_sd)
{
    if (!f || !c_sd)
        return FKF_EINVAL;
    for (uint32_t j = 0; j < f->m; j++)
        c_sd[j] = std::sqrt(cov_entry(f->S, f->m, f->head->cov_factor, j, j));
    return FKF_OK;
}

int fkf_get_cross(const fkf *f, double *cov_sc)
{
    if (!f || !cov_sc)
        return FKF_EINVAL;
    out_matrix(cov_sc, f->DS, f->n, f->m);
    for (size_t i = 0; i < size_t(f->n) * f->m; i++)
        cov_sc[i] = -cov_sc[i];
    return FKF_OK;
}

int fkf_get_sensitivity(const fkf *f, double *D)
{
    if (!f || !D)
        return FKF_EINVAL;
    out_matrix(D, f->D, f->n, f->m);
    return FKF_OK;
}

int fkf_get_bias_free(const fkf *f, double *x, double *C)
{
    if (!f)
        return FKF_EINVAL;
    if (x)
        std::memcpy(x, f->x, f->n * sizeof(double));
    if (C)
        out_matrix(C, f->C, f->n, f->n);
    return FKF_OK;
}

int fkf_get_rows(const fkf *f, fkf_row_result *rows, uint32_t n_rows)
{
    if (!f || (n_rows && !rows))
        return FKF_EINVAL;
    if (n_rows > f->head->last_rows)
        return FKF_EBUFFER;
    std::memcpy(rows, f->row_results, n_rows * sizeof(fkf_row_result));
    return FKF_OK;
}

int fkf_get_sensors(const fkf *f, fkf_sensor_result *sensors, uint32_t n_sensors)
{
    if (!f || (n_sensors && !sensors) || n_sensors > f->k)
        return FKF_EINVAL;
    for (uint32_t s = 0; s < n_sensors; s++) {
        const SensorState &ss = f->sensors[s];
        fkf_sensor_result &out = sensors[s];
        out.variance_factor = window_sensor_factor(f, s, &out.redundancy_window);
        out.consecutive_rejected = ss.consecutive_rejected;
        out.faulty = ss.faulty;
        out.rows_used = ss.rows_used;
        out.rows_rejected = ss.rows_rejected;
        out.rows_skipped = ss.rows_skipped;
        out.readmitted = ss.readmitted;
        out.step = ss.step;
        out.step_size = ss.step_size;
        out.step_sd = ss.step_sd;
        out.readmissions = ss.readmissions;
        out.steps = ss.steps;
    }
    return FKF_OK;
}

int fkf_get_summary(const fkf *f, fkf_summary *summary)
{
    if (!f || !summary)
        return FKF_EINVAL;
    *summary = f->head->summary;
    return FKF_OK;
}

int fkf_get_counters(const fkf *f, fkf_counters *counters)
{
    if (!f || !counters)
        return FKF_EINVAL;
    *counters = f->head->counters;
    return FKF_OK;
}

} // extern "C"
