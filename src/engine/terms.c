/* terms.c - see terms.h */
#include "terms.h"

#include <stdio.h>

uint32_t terms_of(const cfg_sensor *s, double t, fkf_term out[TERMS_MAX])
{
    uint32_t n = 0;
    if (s->bias_col >= 0)
        out[n++] = (fkf_term){.col = (uint32_t)s->bias_col, .kind = FKF_TERM_LINEAR, .coef = 1};
    if (s->drift_col >= 0)
        out[n++] = (fkf_term){.col = (uint32_t)s->drift_col, .kind = FKF_TERM_LINEAR, .coef = t};
    if (s->gain_col >= 0)
        out[n++] = (fkf_term){.col = (uint32_t)s->gain_col, .kind = FKF_TERM_GAIN, .coef = 1};
    return n;
}

double terms_coef(const fkf_term *term, double hs)
{
    return term->kind == FKF_TERM_GAIN ? term->coef * hs : term->coef;
}

uint32_t terms_at(const cfg_sensor *s, double t, const double *state, uint32_t n,
                  fkf_term term[TERMS_MAX], double f[TERMS_MAX])
{
    double hs = 0;
    for (uint32_t k = 0; k < n; k++)
        hs += s->h[k] * state[k];
    const uint32_t nt = terms_of(s, t, term);
    for (uint32_t a = 0; a < nt; a++)
        f[a] = terms_coef(&term[a], hs);
    return nt;
}

void terms_apply(const cfg_sensor *s, double t, double hs, const double *c, const double *cov,
                 uint32_t m, double *Fc, double *FSF)
{
    fkf_term term[TERMS_MAX];
    double f[TERMS_MAX];
    const uint32_t n = terms_of(s, t, term);
    double v = 0, var = 0;
    for (uint32_t a = 0; a < n; a++) {
        f[a] = terms_coef(&term[a], hs);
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
    return -1;
}
