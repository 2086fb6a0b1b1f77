/*
 * dbc.c - a line parser for BO_ and SG_ lines of a DBC file (dbc.h).
 * Strict about those two (a silently misread bit position would give
 * plausible wrong values), indifferent to everything else (BU_, CM_,
 * VAL_, ... carry nothing fkfd uses).
 */
#include "dbc.h"

#include "can_decode.h"
#include "fkf.h" /* FKF_MAX_MAGNITUDE: what a sensor's scale and offset may be */

#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* a DBC of a plant is kilobytes; this only refuses a wrong file */
#define DBC_FILE_MAX (8u << 20)

typedef struct dbc_ctx {
    const char *name;
    int line;
    char *err;
    size_t err_size;
} dbc_ctx;

static void *dbc_fail(dbc_ctx *c, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void *dbc_fail(dbc_ctx *c, const char *fmt, ...)
{
    char reason[256];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(reason, sizeof reason, fmt, ap);
    va_end(ap);
    if (c->err && c->err_size)
        snprintf(c->err, c->err_size, "%s:%d: %s", c->name, c->line, reason);
    return NULL;
}

static const char *skip_ws(const char *p)
{
    while (*p == ' ' || *p == '\t' || *p == '\r')
        p++;
    return p;
}

/* an identifier into buf; NULL if there is none or it is too long */
static const char *ident(const char *p, char *buf, size_t size)
{
    size_t n = 0;
    p = skip_ws(p);
    while ((*p >= 'A' && *p <= 'Z') || (*p >= 'a' && *p <= 'z') || (*p >= '0' && *p <= '9') ||
           *p == '_') {
        if (n + 1 >= size)
            return NULL;
        buf[n++] = *p++;
    }
    buf[n] = 0;
    return n ? p : NULL;
}

static const char *unsigned_num(const char *p, unsigned long long max, unsigned long long *v)
{
    char *end;
    p = skip_ws(p);
    if (*p < '0' || *p > '9')
        return NULL;
    errno = 0;
    *v = strtoull(p, &end, 10);
    if (errno || *v > max)
        return NULL;
    return end;
}

static const char *real(const char *p, double *v)
{
    char *end;
    p = skip_ws(p);
    errno = 0;
    *v = strtod(p, &end);
    if (end == p || errno)
        return NULL;
    return end;
}

static const char *expect(const char *p, char ch)
{
    p = skip_ws(p);
    return *p == ch ? p + 1 : NULL;
}

static void *parse_bo(dbc_ctx *c, dbc_file *d, const char *p)
{
    unsigned long long id, dlc;
    dbc_message *m;
    if (d->n_messages >= DBC_MAX_MESSAGES)
        return dbc_fail(c, "BO_: too many messages (at most %d)", DBC_MAX_MESSAGES);
    m = &d->messages[d->n_messages];
    memset(m, 0, sizeof *m);
    if (!(p = unsigned_num(p, 0xFFFFFFFFull, &id)))
        return dbc_fail(c, "BO_: expected the message id (a number)");
    m->extended = (id & DBC_EXTENDED_FLAG) != 0;
    m->id = (uint32_t)id & ~DBC_EXTENDED_FLAG;
    if (m->id > (m->extended ? 0x1FFFFFFFu : 0x7FFu))
        return dbc_fail(c, "BO_: id %llu out of range for a%s id", id,
                        m->extended ? "n extended" : " standard (bit 31 marks extended)");
    if (!(p = ident(p, m->name, sizeof m->name)))
        return dbc_fail(c, "BO_: expected the message name (< %d chars)", DBC_NAME_MAX);
    if (!(p = expect(p, ':')))
        return dbc_fail(c, "BO_ %s: expected ':' after the name", m->name);
    if (!unsigned_num(p, 64, &dlc)) /* the rest, the sending node, is not used */
        return dbc_fail(c, "BO_ %s: expected the length in bytes (0..64)", m->name);
    m->dlc = (uint8_t)dlc;
    for (uint32_t i = 0; i < d->n_messages; i++) {
        if (!strcmp(d->messages[i].name, m->name))
            return dbc_fail(c, "BO_ %s: duplicate message name (first at line %d)", m->name,
                            d->messages[i].line);
        if (d->messages[i].id == m->id && d->messages[i].extended == m->extended)
            return dbc_fail(c, "BO_ %s: duplicate id %u (message %s, line %d)", m->name, m->id,
                            d->messages[i].name, d->messages[i].line);
    }
    m->line = c->line;
    d->n_messages++;
    return d;
}

/* SG_ <name> [M|m<k>] : <start>|<len>@<1|0><+|-> (<factor>,<offset>) [<min>|<max>] "<unit>" <receivers> */
static void *parse_sg(dbc_ctx *c, dbc_file *d, const char *p)
{
    unsigned long long start, len, order, k;
    char tok[DBC_NAME_MAX];
    dbc_signal *s;
    if (d->n_messages == 0)
        return dbc_fail(c, "SG_: signal before any BO_ message");
    if (d->n_signals >= DBC_MAX_SIGNALS)
        return dbc_fail(c, "SG_: too many signals (at most %d)", DBC_MAX_SIGNALS);
    s = &d->signals[d->n_signals];
    memset(s, 0, sizeof *s);
    s->message = d->n_messages - 1;
    if (!(p = ident(p, s->name, sizeof s->name)))
        return dbc_fail(c, "SG_: expected the signal name (< %d chars)", DBC_NAME_MAX);
    p = skip_ws(p);
    if (*p != ':') {
        if (!(p = ident(p, tok, sizeof tok)))
            return dbc_fail(c, "SG_ %s: expected ':' or a multiplexer indicator", s->name);
        if (!strcmp(tok, "M")) {
            s->mux = 1;
        } else if (tok[0] == 'm' && tok[1] >= '0' && tok[1] <= '9') {
            char *end;
            errno = 0;
            k = strtoull(tok + 1, &end, 10);
            if (errno || k > 0xFFFFFFFFull || (*end && strcmp(end, "M")))
                return dbc_fail(c, "SG_ %s: bad multiplexer indicator \"%s\"", s->name, tok);
            if (*end)
                return dbc_fail(c, "SG_ %s: extended multiplexing (%s) is not supported",
                                s->name, tok);
            s->mux = 2;
            s->mux_value = (uint32_t)k;
        } else {
            return dbc_fail(c, "SG_ %s: bad multiplexer indicator \"%s\" (M or m<k>)", s->name,
                            tok);
        }
    }
    if (!(p = expect(p, ':')))
        return dbc_fail(c, "SG_ %s: expected ':'", s->name);
    if (!(p = unsigned_num(p, 511, &start)))
        return dbc_fail(c, "SG_ %s: expected the start bit (0..511)", s->name);
    if (!(p = expect(p, '|')) || !(p = unsigned_num(p, 64, &len)) || len == 0)
        return dbc_fail(c, "SG_ %s: expected '|' and the length in bits (1..64)", s->name);
    if (!(p = expect(p, '@')) || (*p != '0' && *p != '1'))
        return dbc_fail(c, "SG_ %s: expected '@1' (intel) or '@0' (motorola)", s->name);
    order = (unsigned long long)(*p++ - '0');
    s->byte_order = order ? 0 : 1;
    if (*p != '+' && *p != '-')
        return dbc_fail(c, "SG_ %s: expected '+' (unsigned) or '-' (signed) after @%llu",
                        s->name, order);
    s->is_signed = *p++ == '-';
    if (!(p = expect(p, '(')) || !(p = real(p, &s->factor)) || !(p = expect(p, ',')) ||
        !(p = real(p, &s->offset)) || !(p = expect(p, ')')))
        return dbc_fail(c, "SG_ %s: expected (factor,offset)", s->name);
    /* strtod reads nan and inf; they, and magnitudes the filter refuses,
     * would make every value of the signal unusable */
    if (s->factor == 0 || !(fabs(s->factor) <= FKF_MAX_MAGNITUDE))
        return dbc_fail(c, "SG_ %s: factor must be nonzero and within [-1e+12, 1e+12] (got %g)",
                        s->name, s->factor);
    if (!(fabs(s->offset) <= FKF_MAX_MAGNITUDE))
        return dbc_fail(c, "SG_ %s: offset must be within [-1e+12, 1e+12] (got %g)", s->name,
                        s->offset);
    if (!(p = expect(p, '[')) || !(p = real(p, &s->min)) || !(p = expect(p, '|')) ||
        !(p = real(p, &s->max)) || !(p = expect(p, ']')))
        return dbc_fail(c, "SG_ %s: expected [min|max]", s->name);
    if (isnan(s->min) || isnan(s->max))
        return dbc_fail(c, "SG_ %s: [min|max] must be numbers (got nan)", s->name);
    if (!(p = expect(p, '"')))
        return dbc_fail(c, "SG_ %s: expected the unit in quotes", s->name);
    const char *q = strchr(p, '"');
    if (!q)
        return dbc_fail(c, "SG_ %s: unterminated unit string", s->name);
    if ((size_t)(q - p) >= sizeof s->unit)
        return dbc_fail(c, "SG_ %s: unit longer than %d characters", s->name, DBC_UNIT_MAX - 1);
    memcpy(s->unit, p, (size_t)(q - p));
    s->unit[q - p] = 0;
    /* the unit is shown (--check, the register map): no control characters */
    for (const char *u = s->unit; *u; u++)
        if ((unsigned char)*u < 0x20 || *u == 0x7f)
            return dbc_fail(c, "SG_ %s: control character 0x%02x in the unit", s->name,
                            (unsigned char)*u);
    /* receivers: node names, not used */
    const dbc_message *m = &d->messages[s->message];
    if (m->dlc && start >= 8u * m->dlc)
        return dbc_fail(c, "SG_ %s: start bit %llu outside message %s (%u bytes)", s->name,
                        start, m->name, m->dlc);
    s->start_bit = (uint16_t)start;
    s->length = (uint8_t)len;
    /* every bit, in its byte order, inside the message: a frame of the
     * message's length would never hold it */
    static const uint8_t zero[CD_MAX_PAYLOAD];
    const cd_signal sig = {s->start_bit, s->length, s->byte_order, 0, 1, 0};
    uint64_t raw;
    if (m->dlc && cd_extract(zero, m->dlc, &sig, &raw) != CD_OK)
        return dbc_fail(c, "SG_ %s: bits %llu, %llu long (%s), extend past message %s (%u bytes)",
                        s->name, start, len, s->byte_order ? "motorola" : "intel", m->name,
                        m->dlc);
    if (dbc_signal_index(d, s->message, s->name) >= 0)
        return dbc_fail(c, "SG_ %s: duplicate signal in message %s", s->name, m->name);
    if (s->mux == 1 && dbc_multiplexor(d, s->message) >= 0)
        return dbc_fail(c, "SG_ %s: message %s has a multiplexor already", s->name, m->name);
    s->line = c->line;
    d->n_signals++;
    return d;
}

dbc_file *dbc_parse(const char *text, const char *name, char *err, size_t err_size)
{
    dbc_ctx c = {name, 0, err, err_size};
    dbc_file *d = calloc(1, sizeof *d);
    if (!d) {
        c.line = 1;
        return dbc_fail(&c, "out of memory");
    }
    for (const char *p = text; p && *p;) {
        char line[1024];
        const char *nl = strchr(p, '\n');
        size_t n = nl ? (size_t)(nl - p) : strlen(p);
        c.line++;
        /* only BO_/SG_ lines are read, so only they must fit */
        const char *t = skip_ws(p);
        int ours = !strncmp(t, "BO_ ", 4) || !strncmp(t, "SG_ ", 4);
        if (ours && n >= sizeof line) {
            dbc_fail(&c, "line longer than %zu characters", sizeof line - 1);
            free(d);
            return NULL;
        }
        if (ours) {
            memcpy(line, p, n);
            line[n] = 0;
            t = skip_ws(line);
            void *ok = t[0] == 'B' ? parse_bo(&c, d, t + 4) : parse_sg(&c, d, t + 4);
            if (!ok) {
                free(d);
                return NULL;
            }
        }
        p = nl ? nl + 1 : NULL;
    }
    return d;
}

dbc_file *dbc_load(const char *path, char *err, size_t err_size)
{
    FILE *f = fopen(path, "r");
    if (!f) {
        if (err && err_size)
            snprintf(err, err_size, "%s: cannot read: %s", path, strerror(errno));
        return NULL;
    }
    char *buf = malloc(DBC_FILE_MAX + 1);
    size_t n = buf ? fread(buf, 1, DBC_FILE_MAX + 1, f) : 0;
    int bad = !buf || ferror(f) || n > DBC_FILE_MAX;
    fclose(f);
    if (bad) {
        if (err && err_size)
            snprintf(err, err_size, "%s: cannot read: %s", path,
                     !buf ? strerror(ENOMEM) : n > DBC_FILE_MAX ? "larger than 8 MiB" : "I/O error");
        free(buf);
        return NULL;
    }
    buf[n] = 0;
    dbc_file *d = dbc_parse(buf, path, err, err_size);
    free(buf);
    return d;
}

void dbc_free(dbc_file *d)
{
    free(d);
}

int dbc_message_index(const dbc_file *d, const char *name)
{
    for (uint32_t i = 0; i < d->n_messages; i++)
        if (!strcmp(d->messages[i].name, name))
            return (int)i;
    return -1;
}

int dbc_signal_index(const dbc_file *d, uint32_t msg, const char *name)
{
    for (uint32_t i = 0; i < d->n_signals; i++)
        if (d->signals[i].message == msg && !strcmp(d->signals[i].name, name))
            return (int)i;
    return -1;
}

int dbc_multiplexor(const dbc_file *d, uint32_t msg)
{
    for (uint32_t i = 0; i < d->n_signals; i++)
        if (d->signals[i].message == msg && d->signals[i].mux == 1)
            return (int)i;
    return -1;
}
