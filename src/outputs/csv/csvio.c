/* csvio.c - see csvio.h */
#include "csvio.h"

#include <ctype.h>
#include <inttypes.h>
#include <stdlib.h>
#include <string.h>

int csv_open_samples(csv_reader *r, FILE *f, const char *name, const fkfd_config *cfg,
                     char *err, size_t err_size)
{
    char line[512];
    r->f = f;
    r->cfg = cfg;
    r->name = name;
    r->line = 1;
    if (!fgets(line, sizeof line, f)) {
        snprintf(err, err_size, "%s:1: empty file (expected header time,sensor,value)", name);
        return -1;
    }
    line[strcspn(line, "\r\n")] = 0;
    if (strcmp(line, "time,sensor,value") != 0) {
        snprintf(err, err_size, "%s:1: expected header time,sensor,value", name);
        return -1;
    }
    return 0;
}

static int sensor_index(const fkfd_config *cfg, const char *name)
{
    for (uint32_t i = 0; i < cfg->n_sensors; i++)
        if (strcmp(cfg->sensors[i].name, name) == 0)
            return (int)i;
    return -1;
}

int csv_next_sample(csv_reader *r, fkfd_sample *s, char *err, size_t err_size)
{
    char line[512];
    for (;;) {
        if (!fgets(line, sizeof line, r->f))
            return 0;
        r->line++;
        size_t len = strcspn(line, "\r\n");
        if (line[len] == 0 && !feof(r->f)) {
            snprintf(err, err_size, "%s:%lu: line too long", r->name, r->line);
            return -1;
        }
        line[len] = 0;
        if (len == 0)
            continue;
        char *c1 = strchr(line, ','), *c2 = c1 ? strchr(c1 + 1, ',') : NULL;
        if (!c1 || !c2 || strchr(c2 + 1, ',')) {
            snprintf(err, err_size, "%s:%lu: expected time,sensor,value", r->name, r->line);
            return -1;
        }
        *c1 = *c2 = 0;
        if (csv_parse_time(line, &s->t_ns) != 0) {
            snprintf(err, err_size, "%s:%lu: bad time \"%s\"", r->name, r->line, line);
            return -1;
        }
        int idx = sensor_index(r->cfg, c1 + 1);
        if (idx < 0) {
            snprintf(err, err_size, "%s:%lu: unknown sensor \"%s\"", r->name, r->line, c1 + 1);
            return -1;
        }
        char *end;
        s->value = strtod(c2 + 1, &end);
        if (end == c2 + 1 || *end) {
            snprintf(err, err_size, "%s:%lu: bad value \"%s\"", r->name, r->line, c2 + 1);
            return -1;
        }
        s->sensor = (uint32_t)idx;
        s->pad = 0;
        return 1;
    }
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
