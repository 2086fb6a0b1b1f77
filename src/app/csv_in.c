/*
 * csv_in.c - see csv_in.h.  Every error names the file and line; nothing
 * in the input is trusted (long lines, NUL bytes, extra fields, unknown
 * sensors, bad numbers and times are errors, never undefined behaviour).
 */
#include "csv_in.h"

#include "csv/csvio.h" /* csv_parse_time */

#include <stdlib.h>
#include <string.h>

enum { LINE_OK = 0, LINE_END = 1, LINE_LONG = 2, LINE_NUL = 3 };

/* One line into buf (size CSV_IN_LINE_MAX + 1), without its "\n" or
 * "\r\n"; the last line of a file needs no "\n".  LINE_OK, LINE_END (no
 * more), LINE_LONG (more than CSV_IN_LINE_MAX characters), or LINE_NUL
 * (a NUL byte, at column *col, counted from 1).  Read byte by byte:
 * fgets cannot tell a NUL from the end of what it read. */
static int read_line(FILE *f, char *buf, unsigned long *col)
{
    size_t n = 0;
    int ch, nul = 0;
    while ((ch = getc_unlocked(f)) != EOF && ch != '\n') {
        if (ch == 0 && !nul)
            nul = 1, *col = n + 1;
        if (n == CSV_IN_LINE_MAX) {
            /* one more is allowed if it is the "\r" of "\r\n" */
            if (ch == '\r') {
                int next = getc_unlocked(f);
                if (next == '\n' || next == EOF)
                    break;
            }
            return LINE_LONG;
        }
        buf[n++] = (char)ch;
    }
    if (ch == EOF && n == 0)
        return LINE_END;
    if (n > 0 && buf[n - 1] == '\r')
        n--;
    buf[n] = 0;
    return nul ? LINE_NUL : LINE_OK;
}

int csv_in_open(csv_in_reader *r, FILE *f, const char *name, const fkfd_config *cfg, char *err,
                size_t err_size)
{
    char line[CSV_IN_LINE_MAX + 1];
    unsigned long col;
    r->f = f;
    r->cfg = cfg;
    r->name = name;
    r->line = 1;
    int rc = read_line(f, line, &col);
    if (rc == LINE_END) {
        snprintf(err, err_size, "%s:1: empty file (expected header time,sensor,value)", name);
        return -1;
    }
    if (rc != LINE_OK || strcmp(line, "time,sensor,value") != 0) {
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
    char line[CSV_IN_LINE_MAX + 1], q[48];
    for (;;) {
        unsigned long col = 0;
        int rc = read_line(r->f, line, &col);
        if (rc == LINE_END)
            return 0;
        r->line++;
        if (rc == LINE_LONG) {
            snprintf(err, err_size, "%s:%lu: line longer than %d characters", r->name, r->line,
                     CSV_IN_LINE_MAX);
            return -1;
        }
        if (rc == LINE_NUL) {
            snprintf(err, err_size, "%s:%lu: a NUL byte at column %lu (not a text file?)",
                     r->name, r->line, col);
            return -1;
        }
        if (line[0] == 0)
            continue;
        char *c1 = strchr(line, ','), *c2 = c1 ? strchr(c1 + 1, ',') : NULL;
        if (!c1 || !c2 || strchr(c2 + 1, ',')) {
            snprintf(err, err_size, "%s:%lu: expected time,sensor,value", r->name, r->line);
            return -1;
        }
        *c1 = *c2 = 0;
        int t = csv_parse_time(line, &s->t_ns);
        if (t == -2) {
            snprintf(err, err_size,
                     "%s:%lu: time \"%s\" beyond what int64 nanoseconds hold (292 years)",
                     r->name, r->line, quote_text(line, q, sizeof q));
            return -1;
        }
        if (t != 0) {
            snprintf(err, err_size,
                     "%s:%lu: bad time \"%s\" (seconds since the start, e.g. 12.5)", r->name,
                     r->line, quote_text(line, q, sizeof q));
            return -1;
        }
        if (s->t_ns < 0) {
            /* fkfd records no sample before its start: a damaged file */
            snprintf(err, err_size, "%s:%lu: negative time \"%s\"", r->name, r->line,
                     quote_text(line, q, sizeof q));
            return -1;
        }
        int idx = sensor_index(r->cfg, c1 + 1);
        if (idx < 0) {
            snprintf(err, err_size, "%s:%lu: unknown sensor \"%s\"", r->name, r->line,
                     quote_text(c1 + 1, q, sizeof q));
            return -1;
        }
        char *end;
        s->value = strtod(c2 + 1, &end);
        if (end == c2 + 1 || *end) {
            snprintf(err, err_size, "%s:%lu: bad value \"%s\"", r->name, r->line,
                     quote_text(c2 + 1, q, sizeof q));
            return -1;
        }
        s->sensor = (uint32_t)idx;
        s->pad = 0;
        return 1;
    }
}

void csv_in_where(const csv_in_reader *r, char *buf, size_t size)
{
    snprintf(buf, size, "%s:%lu", r->name, r->line);
}
