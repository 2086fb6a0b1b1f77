/*
 * csv_in.c - see csv_in.h.  Every error names the file and line; nothing
 * in the input is trusted (long lines, extra fields, unknown sensors and
 * bad numbers are errors, never undefined behaviour).
 */
#include "csv_in.h"

#include "csv/csvio.h" /* csv_parse_time */

#include <stdlib.h>
#include <string.h>

int csv_in_open(csv_in_reader *r, FILE *f, const char *name, const fkfd_config *cfg, char *err,
                size_t err_size)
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

int csv_in_next(csv_in_reader *r, fkfd_sample *s, char *err, size_t err_size)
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
