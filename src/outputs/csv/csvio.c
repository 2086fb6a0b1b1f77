/* csvio.c - see csvio.h */
#include "csvio.h"

#include "terms.h"

#include <inttypes.h>
#include <stdio.h>

void csv_write_samples_header(FILE *f)
{
    fputs("time,sensor,value\n", f);
}

void csv_write_sample(FILE *f, const fkfd_config *cfg, const fkfd_sample *s)
{
    char t[40];
    csv_format_time(t, sizeof t, s->t_ns);
    fprintf(f, "%s,%s,%.17g\n", t, cfg->sensors[s->sensor].name, s->value);
}

void csv_write_samples(FILE *f, const fkfd_config *cfg, const fkfd_sample *s, uint32_t n)
{
    for (uint32_t i = 0; i < n; i++)
        csv_write_sample(f, cfg, &s[i]);
}

/* Name of entry i of [states; calibration columns]. */
static void joint_name(const fkfd_config *cfg, uint32_t i, char *buf, size_t size)
{
    if (i < cfg->n_states)
        snprintf(buf, size, "%s", cfg->states[i].name);
    else if (terms_col_name(cfg, i - cfg->n_states, buf, size) != 0)
        snprintf(buf, size, "cal%u", i - cfg->n_states); /* the unused column of a plant without terms */
}

static void cov_header(FILE *f, const fkfd_config *cfg, const csv_cov *cov)
{
    const uint32_t d = cov->n + cov->m;
    char a[2 * CFG_NAME_MAX + 8], b[2 * CFG_NAME_MAX + 8];
    for (uint32_t i = 0; i < d; i++) {
        joint_name(cfg, i, a, sizeof a);
        for (uint32_t j = i; j < d; j++) {
            joint_name(cfg, j, b, sizeof b);
            fprintf(f, ",cov:%s:%s", a, b);
        }
    }
}

static double joint_at(const csv_cov *cov, uint32_t i, uint32_t j)
{
    const size_t n = cov->n, m = cov->m;
    if (j < n)
        return cov->cov_s[i * n + j];
    if (i < n)
        return cov->cov_sc[i * m + (j - n)];
    return cov->cov_c[(i - n) * m + (j - n)];
}

void csv_write_estimates_header(FILE *f, const fkfd_config *cfg, const csv_cov *cov)
{
    fputs("block,time", f);
    for (uint32_t i = 0; i < cfg->n_states; i++)
        fprintf(f, ",%s,%s.sd", cfg->states[i].name, cfg->states[i].name);
    for (uint32_t i = 0; i < cfg->n_sensors; i++) {
        const cfg_sensor *s = &cfg->sensors[i];
        const char *n = s->name;
        fprintf(f, ",%s.corrected,%s.corrected.sd,%s.reconciled,%s.reconciled.sd,%s.bias,%s.bias.sd",
                n, n, n, n, n, n);
        if (s->drift_col >= 0)
            fprintf(f, ",%s.drift,%s.drift.sd", n, n);
        if (s->gain_col >= 0)
            fprintf(f, ",%s.gain,%s.gain.sd", n, n);
        fprintf(f, ",%s.w,%s.status", n, n);
    }
    for (uint32_t j = 0; j < cfg->n_common; j++)
        fprintf(f, ",%s,%s.sd", cfg->common[j].name, cfg->common[j].name);
    if (cov)
        cov_header(f, cfg, cov);
    fputc('\n', f);
}

void csv_write_estimates(FILE *f, const fkfd_config *cfg, const fkfd_snapshot *snap,
                         const csv_cov *cov)
{
    fprintf(f, "%" PRId64 ",%.17g", snap->block_index, snap->time);
    for (uint32_t i = 0; i < cfg->n_states; i++)
        fprintf(f, ",%.17g,%.17g", snap->s[i], snap->s_sd[i]);
    for (uint32_t i = 0; i < cfg->n_sensors; i++) {
        const cfg_sensor *s = &cfg->sensors[i];
        const snap_sensor *o = &snap->sensors[i];
        fprintf(f, ",%.17g,%.17g,%.17g,%.17g,%.17g,%.17g", o->corrected, o->corrected_sd,
                o->reconciled, o->reconciled_sd, o->bias, o->bias_sd);
        if (s->drift_col >= 0)
            fprintf(f, ",%.17g,%.17g", o->drift, o->drift_sd);
        if (s->gain_col >= 0)
            fprintf(f, ",%.17g,%.17g", o->gain, o->gain_sd);
        fprintf(f, ",%.17g,%u", o->w, o->status);
    }
    for (uint32_t j = 0; j < cfg->n_common; j++)
        fprintf(f, ",%.17g,%.17g", snap->common[j], snap->common_sd[j]);
    if (cov)
        for (uint32_t i = 0; i < cov->n + cov->m; i++)
            for (uint32_t j = i; j < cov->n + cov->m; j++)
                fprintf(f, ",%.17g", joint_at(cov, i, j));
    fputc('\n', f);
}
