/* csvio.c - see csvio.h */
#include "csvio.h"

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

void csv_write_estimates_header(FILE *f, const fkfd_config *cfg)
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
    fputc('\n', f);
}

void csv_write_estimates(FILE *f, const fkfd_config *cfg, const fkfd_snapshot *snap)
{
    fprintf(f, "%" PRIu64 ",%.17g", snap->block, snap->time);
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
    fputc('\n', f);
}
