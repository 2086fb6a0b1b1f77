/* estimator.c - see estimator.h */
#include "estimator.h"

#include "arena.h"
#include "statefile.h"
#include "terms.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct sensor_track {
    double last_value;
    int64_t last_t_ns;       /* last sample in range; INT64_MIN: never */
    double last_drift_t;     /* the drift term's time of that sample's row */
    int have_value;
    int distrusted;          /* its last reading was not believed (DISTRUST) */
    uint64_t samples, rejected_range;
    double range_value;      /* the block's last out-of-range sample */
} sensor_track;

/* A reading with one of these is not served: the reconciled value is, with
 * SENSOR_SUBSTITUTED (README "Reconciled and substituted values").  Not
 * SENSOR_NO_DATA: between the samples of a slower sensor its last reading
 * is held while it is younger than stale_after (what a SCADA tag of a
 * slow analyser shows), unless that reading itself was distrusted; a tag
 * does not flip between substituted and not at the sensor's own rate. */
#define DISTRUST (SENSOR_STALE | SENSOR_REJECTED | SENSOR_FAULTY | SENSOR_OUT_OF_RANGE)

struct estimator {
    const fkfd_config *cfg;
    fkf *core;
    uint32_t n, m, k, max_rows;
    double period_s;
    double time_base;         /* the drift time at t0 (a restart continues it) */
    uint64_t block_base;      /* blocks estimated before this core was made */
    uint64_t block_errors;    /* blocks the core refused */
    uint64_t model_fp;        /* sf_model_fingerprint(cfg) */
    double *s_now, *cov_s_now; /* n, n x n: est_save's */
    double *prior, *prior_sd;  /* m: the calibration prior the core was made with */
    unsigned char *carried;    /* m: 1 where that prior was carried over */
    size_t ckpt_size;         /* of the core's checkpoint */
    fkf_row *rows;
    uint32_t max_terms;       /* terms_max(cfg) */
    fkf_term *terms;          /* max_terms per row */
    fkf_row_result *results;
    fkf_sensor_result *sres;
    double *c, *cov_c, *c_sd; /* m; m x m, only the sensors' term entries after a block (sensor_cal_cov); m */
    uint32_t *row_flags;      /* k: this block's SENSOR_* bits */
    int32_t *last_row;        /* k: index of its last row in the block, -1 */
    sensor_track *track;
};

uint32_t est_block_capacity(const fkfd_config *cfg)
{
    uint64_t cap = 0;
    for (uint32_t i = 0; i < cfg->n_sensors; i++) {
        /* as often as its bus delivers it (a poll, a message) */
        cap += (uint64_t)floor(cfg->block_period / cfg->sensors[i].sample_period) + 2;
    }
    return cap > 65536 ? 65536 : (uint32_t)cap;
}

typedef struct model_arrays {
    uint32_t n, m, k;
    double *A, *Q, *P0, *x0, *cs, *cw; /* n x n three times, n, m, m */
    int32_t *bias_col;                 /* k */
} model_arrays;

static void model_layout(arena *a, void *ctx)
{
    model_arrays *ma = ctx;
    const size_t nn = (size_t)ma->n * ma->n;
    ma->A = arena_array(a, double, nn);
    ma->Q = arena_array(a, double, nn);
    ma->P0 = arena_array(a, double, nn);
    ma->x0 = arena_array(a, double, ma->n);
    ma->cs = arena_array(a, double, ma->m);
    ma->cw = arena_array(a, double, ma->m);
    ma->bias_col = arena_array(a, int32_t, ma->k);
}

/* The core model for cfg (priors from start where it has them); its
 * arrays in one allocation (A first) that the caller frees. */
static double *build_model(const fkfd_config *cfg, const est_start *start, fkf_model *model)
{
    const uint32_t n = cfg->n_states, m = cfg->n_cal ? cfg->n_cal : 1;
    model_arrays ma = {.n = n, .m = m, .k = cfg->n_sensors};
    double *buf = arena_alloc(model_layout, &ma, NULL);
    if (!buf)
        return NULL;
    double *A = ma.A, *Q = ma.Q, *P0 = ma.P0, *x0 = ma.x0, *cs = ma.cs, *cw = ma.cw;
    memcpy(A, cfg->A, sizeof(double) * n * n);
    for (uint32_t i = 0; i < n; i++) {
        const cfg_state *st = &cfg->states[i];
        Q[i * n + i] = st->process_noise * st->process_noise * cfg->block_period;
        P0[i * n + i] = st->initial_sigma * st->initial_sigma;
        x0[i] = st->initial;
    }
    for (uint32_t j = 0; j < m; j++) {
        cs[j] = 1.0; /* a column no sensor uses (a plant of references only) */
        cw[j] = 0.0;
    }
    for (uint32_t i = 0; i < cfg->n_sensors; i++) {
        const cfg_sensor *s = &cfg->sensors[i];
        /* the term a step re-opens (terms.c: LINEAR, coef 1) */
        ma.bias_col[i] = s->bias_col;
        if (s->bias_col >= 0)
            cs[s->bias_col] = s->bias_sigma;
        if (s->drift_col >= 0)
            cs[s->drift_col] = s->drift_sigma;
        if (s->gain_col >= 0)
            cs[s->gain_col] = s->gain_sigma;
        /* random walks: variance q^2 T per block (a walk without its
         * term is a config error, plant.c) */
        const double T = cfg->block_period;
        if (s->bias_col >= 0)
            cw[s->bias_col] = s->bias_walk * s->bias_walk * T;
        if (s->drift_col >= 0)
            cw[s->drift_col] = s->drift_walk * s->drift_walk * T;
        if (s->gain_col >= 0)
            cw[s->gain_col] = s->gain_walk * s->gain_walk * T;
    }
    for (uint32_t i = 0; i < cfg->n_common; i++) {
        const cfg_common *cm = &cfg->common[i];
        cs[cm->col] = cm->sigma;
        cw[cm->col] = cm->walk * cm->walk * cfg->block_period;
    }
    fkf_model_init(model);
    model->n_states = n;
    model->n_cal = m;
    model->n_sensors = cfg->n_sensors;
    model->max_rows = est_block_capacity(cfg);
    model->max_terms = terms_max(cfg);
    model->dynamics = FKF_DYNAMIC;
    model->A = A;
    model->Q = Q;
    model->P0 = P0;
    model->x0 = x0;
    model->c_sigma = cs;
    model->c_walk = cw;
    if (start && start->c0 && start->c_sigma) {
        model->c0 = start->c0;
        model->c_sigma = start->c_sigma;
    }
    if (start && start->x0 && start->P0) {
        model->x0 = start->x0;
        model->P0 = start->P0;
    }
    model->window = cfg->window;
    model->forgetting = cfg->forgetting;
    model->snoop_threshold = cfg->snoop_threshold;
    model->snoop_max_iter = cfg->snoop_max_iter;
    model->fault_blocks = cfg->fault_blocks;
    model->reweight = cfg->reweight;
    model->readmit_blocks = cfg->readmit_blocks;
    model->bias_col = ma.bias_col;
    return buf;
}

/* What one estimator holds: the struct, the row buffers and the core's
 * own arena (fkf_memory_size bytes, 64-aligned as fkf_create asks). */
typedef struct est_shape {
    uint32_t max_rows, max_terms, n, m, k;
    size_t core_bytes;
    estimator *e;
    void *core_mem;
} est_shape;

static void est_layout(arena *a, void *ctx)
{
    est_shape *sh = ctx;
    estimator *e = arena_array(a, estimator, 1);
    fkf_row *rows = arena_array(a, fkf_row, sh->max_rows);
    fkf_term *terms = arena_array(a, fkf_term, (size_t)sh->max_rows * sh->max_terms);
    fkf_row_result *results = arena_array(a, fkf_row_result, sh->max_rows);
    fkf_sensor_result *sres = arena_array(a, fkf_sensor_result, sh->k);
    double *c = arena_array(a, double, sh->m);
    double *c_sd = arena_array(a, double, sh->m);
    double *cov_c = arena_array(a, double, (size_t)sh->m * sh->m);
    uint32_t *row_flags = arena_array(a, uint32_t, sh->k);
    int32_t *last_row = arena_array(a, int32_t, sh->k);
    sensor_track *track = arena_array(a, sensor_track, sh->k);
    double *s_now = arena_array(a, double, sh->n);
    double *prior = arena_array(a, double, sh->m);
    double *prior_sd = arena_array(a, double, sh->m);
    unsigned char *carried = arena_array(a, unsigned char, sh->m);
    double *cov_s_now = arena_array(a, double, (size_t)sh->n * sh->n);
    void *core_mem = arena_take(a, sh->core_bytes, 1, 64);
    sh->e = NULL;
    if (!arena_placing(a))
        return;
    e->rows = rows;
    e->terms = terms;
    e->results = results;
    e->sres = sres;
    e->c = c;
    e->c_sd = c_sd;
    e->cov_c = cov_c;
    e->row_flags = row_flags;
    e->last_row = last_row;
    e->track = track;
    e->s_now = s_now;
    e->prior = prior;
    e->prior_sd = prior_sd;
    e->carried = carried;
    e->cov_s_now = cov_s_now;
    sh->e = e;
    sh->core_mem = core_mem;
}

static est_shape est_shape_of(const fkfd_config *cfg, const fkf_model *model)
{
    est_shape sh = {.max_rows = model->max_rows, .max_terms = model->max_terms,
                    .n = model->n_states, .m = model->n_cal,
                    .k = cfg->n_sensors, .core_bytes = fkf_memory_size(model)};
    return sh;
}

size_t est_memory(const fkfd_config *cfg)
{
    fkf_model model;
    double *buf = build_model(cfg, NULL, &model);
    if (!buf)
        return 0;
    est_shape sh = est_shape_of(cfg, &model);
    free(buf);
    size_t bytes = arena_size_of(est_layout, &sh);
    return bytes == SIZE_MAX ? 0 : bytes;
}

/* Continue where a previous run stopped: its checkpoint (the same model),
 * then the time it was down as a forecast of the states. */
static int resume(estimator *e, const est_start *start, char *err, size_t err_size)
{
    int rc;
    if (start->checkpoint &&
        (rc = fkf_restore(e->core, start->checkpoint, start->checkpoint_size)) != FKF_OK) {
        snprintf(err, err_size, "the core refused the checkpoint: %s", fkf_strerror(rc));
        return -1;
    }
    if (start->gap_blocks && (rc = fkf_forecast(e->core, start->gap_blocks)) != FKF_OK) {
        snprintf(err, err_size, "forecast over %llu blocks: %s",
                 (unsigned long long)start->gap_blocks, fkf_strerror(rc));
        return -1;
    }
    e->time_base = start->time_base;
    /* the counter continues: blocks before this core, and the core's own */
    fkf_summary sm;
    fkf_get_summary(e->core, &sm);
    e->block_base = start->blocks >= sm.block ? start->blocks - sm.block : 0;
    return 0;
}

estimator *est_create(const fkfd_config *cfg, const est_start *start, char *err,
                      size_t err_size)
{
    fkf_model model;
    double *buf = build_model(cfg, start, &model);
    if (!buf) {
        snprintf(err, err_size, "out of memory");
        return NULL;
    }
    est_shape sh = est_shape_of(cfg, &model);
    /* no size: the model is not one the core takes, and says why */
    int rc = sh.core_bytes ? FKF_OK : fkf_model_check(&model);
    if (!sh.core_bytes && rc == FKF_OK)
        rc = FKF_EINVAL;
    if (rc != FKF_OK) {
        snprintf(err, err_size, "estimator: %s", fkf_strerror(rc));
        free(buf);
        return NULL;
    }
    /* the struct is the first piece: est_destroy frees the allocation */
    if (!arena_alloc(est_layout, &sh, NULL)) {
        snprintf(err, err_size, "out of memory");
        free(buf);
        return NULL;
    }
    estimator *e = sh.e;
    rc = fkf_create(&model, sh.core_mem, sh.core_bytes, &e->core);
    for (uint32_t j = 0; j < model.n_cal; j++) {
        e->prior[j] = model.c0 ? model.c0[j] : 0.0;
        e->prior_sd[j] = model.c_sigma[j];
        e->carried[j] = start && start->carried ? start->carried[j] : 0;
    }
    free(buf);
    if (rc != FKF_OK) {
        snprintf(err, err_size, "estimator: %s", fkf_strerror(rc));
        free(e);
        return NULL;
    }
    e->cfg = cfg;
    e->n = model.n_states;
    e->m = model.n_cal;
    e->k = cfg->n_sensors;
    e->max_rows = model.max_rows;
    e->max_terms = model.max_terms;
    e->period_s = cfg->block_period;
    e->model_fp = sf_model_fingerprint(cfg);
    for (uint32_t i = 0; i < e->k; i++)
        e->track[i].last_t_ns = INT64_MIN;
    e->ckpt_size = fkf_checkpoint_size(e->core);
    if (start && resume(e, start, err, err_size) != 0) {
        est_destroy(e);
        return NULL;
    }
    /* what the outputs show before the first block: the priors, or what
     * was restored */
    fkf_get_cal(e->core, e->c, e->cov_c);
    fkf_get_cal_sd(e->core, e->c_sd);
    return e;
}

void est_destroy(estimator *e)
{
    if (!e)
        return;
    /* the core lives in e's allocation: fkf_destroy frees nothing */
    fkf_destroy(e->core);
    free(e);
}

/* The drift term's time: the block's end, seconds since the first start
 * (a restart continues the time base, so a drift rate stays a rate). */
static double drift_time(const estimator *e, int64_t block_index)
{
    return e->time_base + (double)(block_index + 1) * e->period_s;
}

/* Rows from the block's samples; out-of-range and non-finite values are
 * counted and flagged, not rows. */
static uint32_t build_rows(estimator *e, const asm_block *b, double t)
{
    uint32_t r = 0;
    for (uint32_t i = 0; i < e->k; i++) {
        e->row_flags[i] = 0;
        e->last_row[i] = -1;
    }
    for (uint32_t j = 0; j < b->n && r < e->max_rows; j++) {
        const fkfd_sample *smp = &b->samples[j];
        if (smp->sensor >= e->k)
            continue;
        const cfg_sensor *s = &e->cfg->sensors[smp->sensor];
        sensor_track *tr = &e->track[smp->sensor];
        tr->samples++;
        if (!isfinite(smp->value) || smp->value < s->range_min || smp->value > s->range_max) {
            tr->rejected_range++;
            tr->range_value = smp->value;
            e->row_flags[smp->sensor] |= SENSOR_OUT_OF_RANGE;
            continue;
        }
        tr->last_value = smp->value;
        tr->last_t_ns = smp->t_ns;
        tr->last_drift_t = t;
        tr->have_value = 1;
        fkf_row *row = &e->rows[r];
        row->sensor = smp->sensor;
        row->value = smp->value;
        row->sigma = s->sigma;
        row->h = s->h;
        fkf_term all[TERMS_MAX];
        row->terms = &e->terms[(size_t)r * e->max_terms];
        row->n_terms = terms_of(e->cfg, s, t, all);
        memcpy(&e->terms[(size_t)r * e->max_terms], all, sizeof all[0] * row->n_terms);
        e->last_row[smp->sensor] = (int32_t)r;
        r++;
    }
    return r;
}

/* corrected = raw - F c for a sensor without a row this block. */
static void correct_last(const estimator *e, uint32_t i, const double *s_est, snap_sensor *out)
{
    const cfg_sensor *s = &e->cfg->sensors[i];
    const sensor_track *tr = &e->track[i];
    if (!tr->have_value) {
        out->raw = out->corrected = out->corrected_sd = 0;
        return;
    }
    double Fc, FSF;
    terms_apply(e->cfg, s, tr->last_drift_t, s_est, e->c, e->cov_c, e->m, &Fc, &FSF);
    out->raw = tr->last_value;
    out->corrected = tr->last_value - Fc;
    out->corrected_sd = sqrt(s->sigma * s->sigma + (FSF > 0 ? FSF : 0));
}

/* h s and sqrt(h Cov(s) h') of sensor s from the block's state. */
static void reconcile(const estimator *e, const cfg_sensor *s, const double *st,
                      const double *cov, snap_sensor *out)
{
    double hs = 0, var = 0;
    for (uint32_t q = 0; q < e->n; q++) {
        if (s->h[q] == 0)
            continue;
        hs += s->h[q] * st[q];
        for (uint32_t p = 0; p < e->n; p++)
            var += s->h[q] * cov[(size_t)q * e->n + p] * s->h[p];
    }
    out->reconciled = hs;
    out->reconciled_sd = sqrt(var > 0 ? var : 0);
}

/* The sensor's status with SENSOR_SUBSTITUTED decided, and its served
 * value replaced by the reconciled one where it is. */
static uint32_t substitute(sensor_track *tr, uint32_t st, snap_sensor *o)
{
    /* a block with a reading of it (a row, or one out of range) decides
     * anew; a block without keeps what the last reading was */
    if (o->rows || (st & SENSOR_OUT_OF_RANGE))
        tr->distrusted = (st & DISTRUST) != 0;
    if (!(st & DISTRUST) && !tr->distrusted)
        return st;
    o->corrected = o->reconciled;
    o->corrected_sd = o->reconciled_sd;
    return st | SENSOR_SUBSTITUTED;
}

/* The sensor's offset at drift time t, bias + drift t + its common
 * offsets, and its sd from Cov(c): what a user reads as "how far off is
 * it now". */
static void offset_now(const estimator *e, const cfg_sensor *s, double t, double *value,
                       double *sd)
{
    double var;
    terms_apply(e->cfg, s, t, NULL, e->c, e->cov_c, e->m, value, &var);
    *sd = sqrt(var > 0 ? var : 0);
}

/* stale: no sample for stale_after; else no data: no row this block */
static uint32_t age_bits(const estimator *e, uint32_t i, int64_t t_end_ns, uint32_t rows)
{
    const int64_t stale_ns = (int64_t)llround(e->cfg->sensors[i].stale_after * 1e9);
    const sensor_track *tr = &e->track[i];
    if (tr->last_t_ns == INT64_MIN || t_end_ns - tr->last_t_ns > stale_ns)
        return SENSOR_STALE;
    return rows == 0 ? SENSOR_NO_DATA : 0;
}

/* The snapshot of a block the core refused (rc): the block's time and
 * rows offered, the error and the count, NaN for everything that would
 * have been estimated (a client that does not look at the status must
 * not take the last block's values, or the priors, for this one's), and
 * the block counter of the last estimated block (the core is unchanged). */
static void failed_block(estimator *e, const asm_block *b, uint32_t r, double wall_time, int rc,
                         fkfd_snapshot *snap)
{
    fkf_summary sm;
    fkf_get_summary(e->core, &sm);
    const int64_t t_end_ns = (b->index + 1) * (int64_t)llround(e->period_s * 1e9);
    snap->block = e->block_base + sm.block;
    snap->block_index = b->index;
    snap->time = (double)(b->index + 1) * e->period_s;
    snap->wall_time = wall_time;
    snap->status = SNAP_STATUS_FAILED;
    snap->error = rc;
    snap->block_errors = e->block_errors;
    snap->rows_used = snap->rows_rejected = snap->rows_skipped = 0;
    snap->chi2 = snap->redundancy = NAN;
    snap->n_common = e->cfg->n_common;
    for (uint32_t j = 0; j < e->cfg->n_common; j++)
        snap->common[j] = snap->common_sd[j] = NAN;
    for (uint32_t q = 0; q < e->n; q++) {
        snap->s[q] = snap->s_sd[q] = NAN;
        for (uint32_t p = 0; p < e->n; p++)
            snap->cov_s[q * e->n + p] = NAN;
    }
    for (uint32_t i = 0; i < e->k; i++) {
        snap_sensor *o = &snap->sensors[i];
        const sensor_track *tr = &e->track[i];
        o->rows = 0;
        for (uint32_t j = 0; j < r; j++)
            o->rows += e->rows[j].sensor == i;
        o->raw = tr->have_value ? tr->last_value : 0;
        o->corrected = o->corrected_sd = o->bias = o->bias_sd = o->drift = o->drift_sd = NAN;
        o->reconciled = o->reconciled_sd = NAN;
        o->gain = o->gain_sd = o->w = o->variance_factor = NAN;
        o->status = e->row_flags[i] | age_bits(e, i, t_end_ns, o->rows);
        o->samples = tr->samples;
        o->rejected_range = tr->rejected_range;
        o->range_value = tr->range_value;
    }
}

/* Cov(c) at each sensor's term columns into cov_c (those entries only):
 * all that correct_last, offset_now and est_save read of it, so that the
 * core need not form all of Cov(c) each block (fkf_get_cal_cov). */
static void sensor_cal_cov(estimator *e)
{
    for (uint32_t i = 0; i < e->k; i++) {
        fkf_term term[TERMS_MAX];
        uint32_t cols[TERMS_MAX];
        double sub[TERMS_MAX * TERMS_MAX];
        const uint32_t nt = terms_of(e->cfg, &e->cfg->sensors[i], 0.0, term);
        for (uint32_t a = 0; a < nt; a++)
            cols[a] = term[a].col;
        if (fkf_get_cal_cov(e->core, cols, nt, sub) != FKF_OK)
            continue; /* columns from the model the core was built with: never */
        for (uint32_t a = 0; a < nt; a++)
            for (uint32_t b = 0; b < nt; b++)
                e->cov_c[(size_t)cols[a] * e->m + cols[b]] = sub[a * nt + b];
    }
}

int est_block(estimator *e, const asm_block *b, double wall_time, fkfd_snapshot *snap)
{
    const double t = drift_time(e, b->index);
    const uint32_t r = build_rows(e, b, t);
    fkf_summary sm;
    int rc = fkf_step(e->core, e->rows, r, &sm);
    if (rc != FKF_OK) {
        e->block_errors++;
        failed_block(e, b, r, wall_time, rc, snap);
        return rc;
    }
    fkf_get_rows(e->core, e->results, r);
    fkf_get_sensors(e->core, e->sres, e->k);
    fkf_get_cal(e->core, e->c, NULL);
    sensor_cal_cov(e);
    fkf_get_cal_sd(e->core, e->c_sd);
    fkf_get_state(e->core, snap->s, snap->cov_s);

    const int64_t t_end_ns = (b->index + 1) * (int64_t)llround(e->period_s * 1e9);
    snap->block = e->block_base + sm.block;
    snap->block_index = b->index;
    snap->time = (double)(b->index + 1) * e->period_s;
    snap->wall_time = wall_time;
    snap->status = sm.status;
    snap->error = 0;
    snap->block_errors = e->block_errors;
    snap->rows_used = sm.rows_used;
    snap->rows_rejected = sm.rows_rejected;
    snap->rows_skipped = sm.rows_skipped;
    snap->chi2 = sm.chi2;
    snap->redundancy = sm.redundancy;
    for (uint32_t q = 0; q < e->n; q++)
        snap->s_sd[q] = sqrt(fmax(0.0, snap->cov_s[q * e->n + q]));
    snap->n_common = e->cfg->n_common;
    for (uint32_t j = 0; j < e->cfg->n_common; j++) {
        snap->common[j] = e->c[e->cfg->common[j].col];
        snap->common_sd[j] = e->c_sd[e->cfg->common[j].col];
    }

    for (uint32_t i = 0; i < e->k; i++) {
        const cfg_sensor *s = &e->cfg->sensors[i];
        snap_sensor *o = &snap->sensors[i];
        const sensor_track *tr = &e->track[i];
        uint32_t st = e->row_flags[i];
        o->rows = 0;
        o->w = 0;
        if (e->last_row[i] >= 0) {
            const fkf_row_result *res = &e->results[e->last_row[i]];
            o->raw = e->rows[e->last_row[i]].value;
            o->corrected = res->corrected;
            o->corrected_sd = res->corrected_sd;
            o->w = res->w;
            if (res->reason == FKF_ROW_OUTLIER)
                st |= SENSOR_REJECTED;
        } else {
            correct_last(e, i, snap->s, o);
        }
        for (uint32_t j = 0; j < r; j++)
            if (e->rows[j].sensor == i) {
                o->rows++;
                if (e->results[j].reason == FKF_ROW_OUTLIER)
                    st |= SENSOR_REJECTED;
            }
        offset_now(e, s, t, &o->bias, &o->bias_sd);
        o->drift = s->drift_col >= 0 ? e->c[s->drift_col] : 0;
        o->drift_sd = s->drift_col >= 0 ? e->c_sd[s->drift_col] : 0;
        o->gain = s->gain_col >= 0 ? e->c[s->gain_col] : 0;
        o->gain_sd = s->gain_col >= 0 ? e->c_sd[s->gain_col] : 0;
        o->variance_factor = e->sres[i].variance_factor;
        if (e->sres[i].faulty)
            st |= SENSOR_FAULTY;
        if (e->sres[i].readmitted)
            st |= SENSOR_READMITTED;
        if (e->sres[i].step)
            st |= SENSOR_STEP;
        reconcile(e, s, snap->s, snap->cov_s, o);
        o->status = substitute(&e->track[i], st | age_bits(e, i, t_end_ns, o->rows), o);
        o->samples = tr->samples;
        o->rejected_range = tr->rejected_range;
        o->range_value = tr->range_value;
        o->rejected_outlier = e->sres[i].rows_rejected;
    }
    return 0;
}

int est_forecast(estimator *e, uint64_t blocks)
{
    return fkf_forecast(e->core, blocks);
}

uint32_t est_n_cal(const estimator *e)
{
    return e->m;
}

/* The core's getters: every block after the last one estimated. */
int est_covariances(const estimator *e, double *cov_s, double *cov_c, double *cov_sc)
{
    int rc = fkf_get_state(e->core, NULL, cov_s);
    if (rc == 0)
        rc = fkf_get_cal(e->core, NULL, cov_c);
    if (rc == 0)
        rc = fkf_get_cross(e->core, cov_sc);
    return rc;
}

double est_time_base(const estimator *e)
{
    return e->time_base;
}

size_t est_save_size(const estimator *e)
{
    return sf_size(e->n, e->k, e->ckpt_size);
}

size_t est_save_size_of(const fkfd_config *cfg)
{
    fkf_model model;
    double *buf = build_model(cfg, NULL, &model);
    if (!buf)
        return 0;
    size_t ckpt = fkf_checkpoint_size_of(&model);
    free(buf);
    return ckpt ? sf_size(model.n_states, cfg->n_sensors, ckpt) : 0;
}

int est_save(const estimator *e, double drift_now, int64_t wall_ns, void *buf, size_t size)
{
    if (size < est_save_size(e))
        return FKF_EBUFFER;
    sf_image img;
    size_t written = 0;
    sf_layout(buf, e->n, e->k, e->ckpt_size, &img);
    int rc = fkf_checkpoint(e->core, img.core, e->ckpt_size, &written);
    if (rc == FKF_OK)
        rc = fkf_get_state(e->core, e->s_now, e->cov_s_now);
    if (rc != FKF_OK)
        return rc;
    fkf_summary sm;
    fkf_get_summary(e->core, &sm);
    sf_header *h = img.h;
    h->model_fp = e->model_fp;
    h->saved_wall_ns = wall_ns;
    h->drift_time = drift_now;
    h->block_period = e->period_s;
    h->blocks = e->block_base + sm.block;
    for (uint32_t q = 0; q < e->n; q++) {
        sf_state_rec *r = &img.states[q];
        snprintf(r->name, sizeof r->name, "%s", e->cfg->states[q].name);
        r->value = e->s_now[q];
        r->sd = sqrt(fmax(0.0, e->cov_s_now[(size_t)q * e->n + q]));
    }
    for (uint32_t i = 0; i < e->k; i++) {
        const cfg_sensor *s = &e->cfg->sensors[i];
        sf_sensor_rec *r = &img.sensors[i];
        const int col[3] = {s->bias_col, s->drift_col, s->gain_col};
        snprintf(r->name, sizeof r->name, "%s", s->name);
        r->identity = sf_sensor_identity(e->cfg, s);
        r->terms = sf_terms_of(s);
        for (int a = 0; a < 3; a++) {
            if (col[a] < 0)
                continue;
            r->c[a] = e->c[col[a]];
            r->prior[a] = e->prior[col[a]];
            r->prior_sd[a] = e->prior_sd[col[a]];
            if (e->carried[col[a]])
                r->carried |= 1u << a;
            for (int b = 0; b < 3; b++)
                if (col[b] >= 0)
                    r->cov[a][b] = e->cov_c[(size_t)col[a] * e->m + (size_t)col[b]];
        }
    }
    sf_seal(&img);
    return FKF_OK;
}
