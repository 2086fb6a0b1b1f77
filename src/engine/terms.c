/* terms.c - see terms.h */
#include "terms.h"

#include <stdio.h>

uint32_t terms_of(const fkfd_config *cfg, const cfg_sensor *s, double t,
                  fkf_term out[TERMS_MAX])
{
    uint32_t n = 0;
    if (s->bias_col >= 0)
        out[n++] = (fkf_term){.col = (uint32_t)s->bias_col, .kind = FKF_TERM_LINEAR, .coef = 1};
    if (s->drift_col >= 0)
        out[n++] = (fkf_term){.col = (uint32_t)s->drift_col, .kind = FKF_TERM_LINEAR, .coef = t};
    if (s->gain_col >= 0)
        out[n++] = (fkf_term){.col = (uint32_t)s->gain_col, .kind = FKF_TERM_GAIN, .coef = 1};
    for (uint32_t j = 0; j < s->n_common; j++) {
        const cfg_common *cm = &cfg->common[s->common[j]];
        out[n++] = cm->times[0] ? (fkf_term){.col = (uint32_t)cm->col,
                                             .kind = FKF_TERM_PRODUCT,
                                             .coef = 1,
                                             .g = cm->g}
                                : (fkf_term){.col = (uint32_t)cm->col,
                                             .kind = FKF_TERM_LINEAR,
                                             .coef = 1};
    }
    return n;
}

uint32_t terms_max(const fkfd_config *cfg)
{
    uint32_t most = 3;
    for (uint32_t i = 0; i < cfg->n_sensors; i++) {
        const cfg_sensor *s = &cfg->sensors[i];
        uint32_t n = (s->bias_col >= 0) + (s->drift_col >= 0) + (s->gain_col >= 0) + s->n_common;
        if (n > most)
            most = n;
    }
    return most;
}

double terms_value(const fkf_term *term, const double *h, const double *st, uint32_t n)
{
    const double *g = term->kind == FKF_TERM_GAIN      ? h
                      : term->kind == FKF_TERM_PRODUCT ? term->g
                                                       : NULL;
    double v = 0;
    for (uint32_t q = 0; g && q < n; q++)
        v += g[q] * st[q];
    return v;
}

double terms_coef(const fkf_term *term, double v)
{
    return term->kind == FKF_TERM_LINEAR ? term->coef : term->coef * v;
}

uint32_t terms_at(const fkfd_config *cfg, const cfg_sensor *s, double t, const double *state,
                  uint32_t n, fkf_term term[TERMS_MAX], double f[TERMS_MAX])
{
    const uint32_t nt = terms_of(cfg, s, t, term);
    for (uint32_t a = 0; a < nt; a++)
        f[a] = terms_coef(&term[a], terms_value(&term[a], s->h, state, n));
    return nt;
}

void terms_apply(const fkfd_config *cfg, const cfg_sensor *s, double t, const double *st,
                 const double *c, const double *cov, uint32_t m, double *Fc, double *FSF)
{
    fkf_term term[TERMS_MAX];
    double f[TERMS_MAX];
    const uint32_t n = terms_of(cfg, s, t, term);
    double v = 0, var = 0;
    for (uint32_t a = 0; a < n; a++) {
        f[a] = terms_coef(&term[a], st ? terms_value(&term[a], s->h, st, cfg->n_states) : 0);
        v += f[a] * c[term[a].col];
    }
    for (uint32_t a = 0; a < n; a++)
        for (uint32_t b = 0; b < n; b++)
            var += f[a] * f[b] * cov[(size_t)term[a].col * m + term[b].col];
    *Fc = v;
    *FSF = var;
}

int terms_col_name(const fkfd_config *cfg, uint32_t col, char *buf, size_t size)
{
    static const char *const kind[3] = {"bias", "drift", "gain"};
    for (uint32_t i = 0; i < cfg->n_sensors; i++) {
        const cfg_sensor *s = &cfg->sensors[i];
        const int cols[3] = {s->bias_col, s->drift_col, s->gain_col};
        for (int k = 0; k < 3; k++)
            if (cols[k] >= 0 && (uint32_t)cols[k] == col) {
                snprintf(buf, size, "%s.%s", s->name, kind[k]);
                return 0;
            }
    }
    for (uint32_t i = 0; i < cfg->n_common; i++)
        if (cfg->common[i].col >= 0 && (uint32_t)cfg->common[i].col == col) {
            snprintf(buf, size, "%s", cfg->common[i].name);
            return 0;
        }
    return -1;
}
