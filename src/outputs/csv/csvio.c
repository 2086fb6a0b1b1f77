/* csvio.c - see csvio.h */
#include "csvio.h"

#include <ctype.h>
#include <inttypes.h>
#include <stdlib.h>
#include <string.h>

int csv_parse_time(const char *p, int64_t *ns)
{
    int neg = 0;
    while (*p == ' ')
        p++;
    if (*p == '-' || *p == '+')
        neg = *p++ == '-';
    if (!isdigit((unsigned char)*p) && *p != '.')
        return -1;
    int64_t sec = 0, frac = 0;
    int digits = 0;
    while (isdigit((unsigned char)*p)) {
        if (sec > 9000000000LL)
            return -1; /* beyond what int64 nanoseconds hold */
        sec = sec * 10 + (*p++ - '0');
    }
    if (*p == '.') {
        p++;
        while (isdigit((unsigned char)*p)) {
            if (digits < 9) {
                frac = frac * 10 + (*p - '0');
                digits++;
            }
            p++;
        }
    }
    while (*p == ' ')
        p++;
    if (*p)
        return -1;
    for (; digits < 9; digits++)
        frac *= 10;
    *ns = (sec * 1000000000LL + frac) * (neg ? -1 : 1);
    return 0;
}

void csv_format_time(char *buf, size_t size, int64_t ns)
{
    const char *sign = ns < 0 ? "-" : "";
    uint64_t a = ns < 0 ? (uint64_t)(-(ns + 1)) + 1 : (uint64_t)ns;
    snprintf(buf, size, "%s%" PRIu64 ".%09" PRIu64, sign, a / 1000000000u, a % 1000000000u);
}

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
        fprintf(f, ",%s.corrected,%s.corrected.sd,%s.bias,%s.bias.sd", n, n, n, n);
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
        fprintf(f, ",%.17g,%.17g,%.17g,%.17g", o->corrected, o->corrected_sd, o->bias, o->bias_sd);
        if (s->drift_col >= 0)
            fprintf(f, ",%.17g,%.17g", o->drift, o->drift_sd);
        if (s->gain_col >= 0)
            fprintf(f, ",%.17g,%.17g", o->gain, o->gain_sd);
        fprintf(f, ",%.17g,%u", o->w, o->status);
    }
    fputc('\n', f);
}
