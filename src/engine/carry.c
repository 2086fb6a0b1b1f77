/* carry.c - see carry.h */
#include "carry.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const sf_sensor_rec *find_sensor(const sf_image *img, const char *name, uint64_t id)
{
    for (uint32_t i = 0; i < img->h->n_sensors; i++)
        if (img->sensors[i].identity == id && strcmp(img->sensors[i].name, name) == 0)
            return &img->sensors[i];
    return NULL;
}

static const sf_state_rec *find_state(const sf_image *img, const char *name)
{
    for (uint32_t i = 0; i < img->h->n_states; i++)
        if (strcmp(img->states[i].name, name) == 0)
            return &img->states[i];
    return NULL;
}

/* A carried sd as a prior: the core takes sigmas in (0, 1e12]. */
static double prior_sd(double var, double configured)
{
    double sd = sqrt(var);
    return sd > 1e-12 && sd <= 1e12 ? sd : configured;
}

static void carry_priors(const fkfd_config *cfg, const sf_image *img, carry *out)
{
    const uint32_t n = cfg->n_states, m = cfg->n_cal ? cfg->n_cal : 1;
    double *c0 = out->arrays, *cs = c0 + m, *x0 = cs + m, *P0 = x0 + n;
    for (uint32_t j = 0; j < m; j++)
        cs[j] = 1.0; /* the unused column of a plant of references only */
    for (uint32_t i = 0; i < cfg->n_sensors; i++) {
        const cfg_sensor *s = &cfg->sensors[i];
        const int col[3] = {s->bias_col, s->drift_col, s->gain_col};
        const double sigma[3] = {s->bias_sigma, s->drift_sigma, s->gain_sigma};
        const sf_sensor_rec *r = find_sensor(img, s->name, sf_sensor_identity(cfg, s));
        for (int a = 0; a < 3; a++)
            if (col[a] >= 0) {
                c0[col[a]] = r ? r->c[a] : 0;
                cs[col[a]] = r ? prior_sd(r->cov[a][a], sigma[a]) : sigma[a];
                out->carried[col[a]] = r != NULL;
            }
        if (r)
            out->kept++;
        else
            out->added++;
    }
    /* common factors are not kept in the state file: a changed model
     * starts them from their configured prior again */
    for (uint32_t j = 0; j < cfg->n_common; j++)
        cs[cfg->common[j].col] = cfg->common[j].sigma;
    for (uint32_t q = 0; q < n; q++) {
        const cfg_state *st = &cfg->states[q];
        const sf_state_rec *r = find_state(img, st->name);
        x0[q] = r ? r->value : st->initial;
        double sd = r ? prior_sd(r->sd * r->sd, st->initial_sigma) : st->initial_sigma;
        P0[(size_t)q * n + q] = sd * sd;
        out->states_kept += r != NULL;
    }
    out->start.c0 = c0;
    out->start.c_sigma = cs;
    out->start.carried = out->carried;
    out->start.x0 = x0;
    out->start.P0 = P0;
}

/* The checkpoint's information sits on the prior its run had (carried
 * over by an earlier restart or reload, or configured): the same again. */
static void exact_priors(const fkfd_config *cfg, const sf_image *img, carry *out)
{
    const uint32_t m = cfg->n_cal ? cfg->n_cal : 1;
    double *c0 = out->arrays, *cs = c0 + m;
    unsigned char *carried = out->carried;
    for (uint32_t j = 0; j < m; j++)
        cs[j] = 1.0;
    for (uint32_t i = 0; i < cfg->n_sensors; i++) {
        const cfg_sensor *s = &cfg->sensors[i];
        const int col[3] = {s->bias_col, s->drift_col, s->gain_col};
        const double sigma[3] = {s->bias_sigma, s->drift_sigma, s->gain_sigma};
        const sf_sensor_rec *r = &img->sensors[i]; /* the same model: the same order */
        for (int a = 0; a < 3; a++) {
            if (col[a] < 0)
                continue;
            /* a configured prior may have been retuned: the new one */
            carried[col[a]] = (r->carried >> a) & 1;
            c0[col[a]] = carried[col[a]] ? r->prior[a] : 0;
            cs[col[a]] = carried[col[a]] && r->prior_sd[a] > 0 ? r->prior_sd[a] : sigma[a];
        }
    }
    /* their prior is always the configured one (never carried) */
    for (uint32_t j = 0; j < cfg->n_common; j++)
        cs[cfg->common[j].col] = cfg->common[j].sigma;
    out->start.c0 = c0;
    out->start.c_sigma = cs;
    out->start.carried = carried;
}

int carry_plan(const fkfd_config *cfg, const sf_image *img, int64_t wall_now_ns,
               int exact_allowed, carry *out, char *err, size_t err_size)
{
    const sf_header *h = img->h;
    const uint32_t n = cfg->n_states, m = cfg->n_cal ? cfg->n_cal : 1;
    memset(out, 0, sizeof *out);
    /* a clock set back says nothing about how long fkfd was down */
    out->gap_s = wall_now_ns > h->saved_wall_ns ? (double)(wall_now_ns - h->saved_wall_ns) / 1e9
                                                : 0.0;
    out->start.time_base = h->drift_time + out->gap_s;
    out->start.blocks = h->blocks;
    out->start.gap_blocks = (uint64_t)floor(out->gap_s / cfg->block_period);
    out->exact = exact_allowed && h->model_fp == sf_model_fingerprint(cfg) &&
                 h->n_sensors == cfg->n_sensors && h->n_states == n;
    out->arrays = calloc(2 * (size_t)m + n + (size_t)n * n, sizeof(double));
    out->carried = calloc(m, 1);
    if (!out->arrays || !out->carried) {
        carry_free(out);
        snprintf(err, err_size, "out of memory");
        return -1;
    }
    if (out->exact) {
        out->start.checkpoint = img->core;
        out->start.checkpoint_size = (size_t)h->core_size;
        out->kept = cfg->n_sensors;
        out->states_kept = n;
        exact_priors(cfg, img, out);
        return 0;
    }
    carry_priors(cfg, img, out);
    for (uint32_t i = 0; i < h->n_sensors; i++) {
        const sf_sensor_rec *r = &img->sensors[i];
        int found = 0;
        for (uint32_t j = 0; j < cfg->n_sensors && !found; j++)
            found = strcmp(cfg->sensors[j].name, r->name) == 0 &&
                    sf_sensor_identity(cfg, &cfg->sensors[j]) == r->identity;
        out->removed += !found;
    }
    return 0;
}

void carry_free(carry *c)
{
    free(c->arrays);
    free(c->carried);
    c->arrays = NULL;
    c->carried = NULL;
}
