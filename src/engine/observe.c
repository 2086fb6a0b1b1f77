/*
 * observe.c - calibration columns, and which calibration terms the data
 * can ever determine (warnings: the filter still runs, but such a term
 * keeps its prior sigma forever, and an engineer should know before
 * trusting it).
 */
#include "cfg_ctx.h"
#include "terms.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Above this many unknowns the dense elimination below costs more than a
 * start-up check should (600^2 doubles per row block, cubic time). */
#define OBS_MAX_UNKNOWNS 600
/* Relative to the (row-equilibrated) entries: far above rounding, far
 * below any real coefficient ratio in a plant model. */
#define OBS_TOL 1e-9

void cfg_assign_columns(fkfd_config *cfg)
{
    int col = 0;
    for (uint32_t i = 0; i < cfg->n_sensors; i++) {
        cfg_sensor *s = &cfg->sensors[i];
        s->bias_col = s->bias_sigma > 0 ? col++ : -1;
        s->drift_col = s->drift_sigma > 0 ? col++ : -1;
        s->gain_col = s->gain_sigma > 0 ? col++ : -1;
    }
    /* after the sensors' own: their columns do not move when a common
     * factor is added */
    for (uint32_t i = 0; i < cfg->n_common; i++)
        cfg->common[i].col = col++;
    cfg->n_cal = (uint32_t)col;
}

/* Gaussian elimination with partial pivoting of M (rows x cols, row
 * major) into echelon form in place: rows 0..rank-1 of M, row r with its
 * pivot in column piv[r] and zeros left of it.  Returns the rank. */
static size_t echelon(double *M, size_t rows, size_t cols, size_t *piv)
{
    size_t r = 0;
    for (size_t i = 0; i < rows; i++) {
        /* equilibrate, so that one tolerance fits every row */
        double mx = 0;
        for (size_t j = 0; j < cols; j++)
            mx = fmax(mx, fabs(M[i * cols + j]));
        if (mx > 0)
            for (size_t j = 0; j < cols; j++)
                M[i * cols + j] /= mx;
    }
    for (size_t c = 0; c < cols && r < rows; c++) {
        size_t p = r;
        for (size_t i = r + 1; i < rows; i++)
            if (fabs(M[i * cols + c]) > fabs(M[p * cols + c]))
                p = i;
        if (fabs(M[p * cols + c]) <= OBS_TOL) {
            for (size_t i = r; i < rows; i++)
                M[i * cols + c] = 0;
            continue;
        }
        if (p != r)
            for (size_t j = 0; j < cols; j++) {
                double t = M[r * cols + j];
                M[r * cols + j] = M[p * cols + j];
                M[p * cols + j] = t;
            }
        for (size_t i = r + 1; i < rows; i++) {
            double f = M[i * cols + c] / M[r * cols + c];
            if (f == 0)
                continue;   /* most rows are sparse: skip them cheaply */
            for (size_t j = c; j < cols; j++)
                M[i * cols + j] -= f * M[r * cols + j];
            M[i * cols + c] = 0;
        }
        piv[r++] = c;
    }
    return r;
}

/* Is e_col in the row space of the echelon rows?  Same answer as
 * rank([O; e_col]) == rank(O), without a new elimination per column:
 * reduce e_col by the pivot rows in order; what remains is zero iff it
 * was a combination of them. */
static int in_row_space(const double *M, size_t rank, size_t cols, const size_t *piv, size_t col,
                        double *v)
{
    memset(v, 0, cols * sizeof *v);
    v[col] = 1;
    for (size_t r = 0; r < rank; r++) {
        double f = v[piv[r]] / M[r * cols + piv[r]];
        if (f == 0)
            continue;
        for (size_t j = piv[r]; j < cols; j++)
            v[j] -= f * M[r * cols + j];
        v[piv[r]] = 0;
    }
    double mx = 0;
    for (size_t j = 0; j < cols; j++)
        mx = fmax(mx, fabs(v[j]));
    return mx <= 1e3 * OBS_TOL;
}

static void warn_unmeasured_states(cfg_ctx *ctx)
{
    const fkfd_config *cfg = ctx->cfg;
    for (uint32_t k = 0; k < cfg->n_states; k++) {
        uint32_t i;
        for (i = 0; i < cfg->n_sensors && cfg->sensors[i].h[k] == 0; i++)
            ;
        if (i == cfg->n_sensors) {
            char key[96];
            snprintf(key, sizeof key, "states.%s", cfg->states[k].name);
            cfg_warn(ctx, ctx->file, ctx->state_line[k], key,
                     "no sensor measures it: only its forecast will be served");
        }
    }
}

/* What a gain or product term multiplies, in block t of the check: a
 * value per state that is not affine in t (so that a gain or a product is
 * separable from a bias and a drift), different per state; a gain takes
 * its own sequence (1, 3, 2 in the first three blocks, as it always has). */
static double state_value(size_t q, size_t t)
{
    return 2.0 + sin(1.3 * (double)(t + 1) * (double)(q + 1) + 0.7 * (double)q);
}

static double term_value(const fkf_term *term, uint32_t n, size_t t)
{
    static const double gain_at[3] = {1, 3, 2};
    if (term->kind == FKF_TERM_GAIN)
        return t < 3 ? gain_at[t] : 1.5 + 0.9 * sin(2.1 * (double)t);
    double v = 0;
    for (uint32_t q = 0; term->kind == FKF_TERM_PRODUCT && q < n; q++)
        v += term->g[q] * state_value(q, t);
    return v;
}

static void warn_undetermined(cfg_ctx *ctx, const config_setting_t *where, int line,
                              const char *key)
{
    /* the group knows its file (@include) */
    cfg_warn(ctx, cfg_file_of(ctx, where), line, key,
             "cannot be determined from the data (no redundant sensor or reference on "
             "its states); its prior sigma stays");
}

void cfg_check_observability(cfg_ctx *ctx)
{
    const fkfd_config *cfg = ctx->cfg;
    /* as many blocks as a sensor has terms (at least 3): each of its
     * terms needs a row of its own to be told apart */
    const size_t nb = terms_max(cfg);
    size_t n = cfg->n_states, cols = nb * n + cfg->n_cal, rows = nb * (size_t)cfg->n_sensors;

    warn_unmeasured_states(ctx);
    if (cfg->n_cal == 0)
        return;
    if (cols > OBS_MAX_UNKNOWNS) {
        cfg_warn(ctx, ctx->file, 0, "sensors",
                 "calibration terms not checked for observability: %zu x %zu states + %u terms "
                 "= %zu unknowns (the check stops at %d)",
                 nb, n, cfg->n_cal, cols, OBS_MAX_UNKNOWNS);
        return;
    }
    double *M = calloc(rows * cols + cols, sizeof *M);
    size_t *piv = calloc(cols, sizeof *piv);
    if (!M || !piv) {
        cfg_warn(ctx, ctx->file, 0, "sensors",
                 "calibration terms not checked for observability: out of memory");
        free(M);
        free(piv);
        return;
    }
    /* nb blocks, each with its own states; calibration shared.  Drift
     * enters with t, gain and products with values that are not affine
     * in t, so that with data each term is separable from the others. */
    for (size_t t = 0; t < nb; t++)
        for (size_t i = 0; i < cfg->n_sensors; i++) {
            const cfg_sensor *s = &cfg->sensors[i];
            double *row = M + (t * cfg->n_sensors + i) * cols;
            fkf_term term[TERMS_MAX];
            const uint32_t nt = terms_of(cfg, s, (double)(t + 1), term);
            for (size_t k = 0; k < n; k++)
                row[t * n + k] = s->h[k];
            for (uint32_t j = 0; j < nt; j++)
                row[nb * n + term[j].col] +=
                    terms_coef(&term[j], term_value(&term[j], (uint32_t)n, t));
        }
    size_t rank = echelon(M, rows, cols, piv);
    double *v = M + rows * cols;
    char key[96];
    for (uint32_t i = 0; i < cfg->n_sensors; i++) {
        const cfg_sensor *s = &cfg->sensors[i];
        const int col[3] = {s->bias_col, s->drift_col, s->gain_col};
        static const char *const term[3] = {"bias", "drift", "gain"};
        for (int j = 0; j < 3; j++) {
            if (col[j] < 0 || in_row_space(M, rank, cols, piv, nb * n + (size_t)col[j], v))
                continue;
            snprintf(key, sizeof key, "sensors.%s.%s", s->name, term[j]);
            warn_undetermined(ctx, ctx->sensor_group[i], s->line, key);
        }
    }
    for (uint32_t i = 0; i < cfg->n_common; i++) {
        const cfg_common *cm = &cfg->common[i];
        if (in_row_space(M, rank, cols, piv, nb * n + (size_t)cm->col, v))
            continue;
        snprintf(key, sizeof key, "common.%s", cm->name);
        warn_undetermined(ctx, ctx->common_group[i], cm->line, key);
    }
    free(M);
    free(piv);
}
