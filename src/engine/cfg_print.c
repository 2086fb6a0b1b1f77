/*
 * cfg_print.c - `fkfd --keys`: every key with its type, default, range and
 * description, from the same merged tables the parser checks against
 * (cfg_merge.c), so the reference cannot disagree with what is accepted.
 */
#include "cfg_ctx.h"

#include <stdio.h>
#include <string.h>

static const char *type_word(const cfg_key *k)
{
    switch (k->type) {
    case CK_FLOAT: return "float";
    case CK_INT: return "int";
    case CK_BOOL: return "bool";
    case CK_STRING: return "string";
    case CK_ENUM: return "string";
    case CK_GROUP: return "group";
    case CK_LIST: return "list";
    case CK_ARRAY: return "array";
    case CK_MAP: return "group";
    }
    return "?";
}

static void range_text(const cfg_key *k, char *buf, size_t size)
{
    char a[32], b[32];
    if (k->range_text) {
        snprintf(buf, size, "%s", k->range_text);
    } else if (k->choices) {
        snprintf(buf, size, "%s", k->choices);
    } else if (k->type == CK_STRING) {
        if (k->flags & CK_IDENT)
            snprintf(buf, size, "[A-Za-z_][A-Za-z0-9_]*, < %zu chars", k->size);
        else if (k->flags & CK_IPV4)
            snprintf(buf, size, "IPv4 address");
        else
            snprintf(buf, size, "< %zu chars", k->size);
    } else if (k->type == CK_FLOAT || k->type == CK_INT) {
        if (k->min == -INF && k->max == INF)
            snprintf(buf, size, "any");
        else if (k->max == INF)
            snprintf(buf, size, "%s %s", k->flags & CK_MIN_OPEN ? ">" : ">=",
                     cfg_num(k->min, a, sizeof a));
        else
            snprintf(buf, size, "%c%s, %s%c", k->flags & CK_MIN_OPEN ? '(' : '[',
                     cfg_num(k->min, a, sizeof a), cfg_num(k->max, b, sizeof b),
                     k->flags & CK_MAX_OPEN ? ')' : ']');
    } else if (k->type == CK_BOOL) {
        snprintf(buf, size, "true|false");
    } else {
        snprintf(buf, size, "-");
    }
}

static void print_keys(FILE *f, const cfg_merged *m, const cfg_key *const *keys, size_t n,
                       const char *prefix);

/* a sub-table: plain, or links[] and sensors[] with every bus's keys */
static void print_sub(FILE *f, const cfg_merged *m, const cfg_table *t, const char *prefix)
{
    const cfg_key *keys[CK_MAX_KEYS];
    size_t n = 0;
    if (t == &cfg_link_table) {
        print_keys(f, m, m->links.keys, m->links.n, prefix);
        return;
    }
    if (t == &cfg_sensor_table) {
        print_keys(f, m, m->sensors.keys, m->sensors.n, prefix);
        return;
    }
    for (; n < t->n && n < CK_MAX_KEYS; n++)
        keys[n] = &t->keys[n];
    print_keys(f, m, keys, n, prefix);
}

static void print_keys(FILE *f, const cfg_merged *m, const cfg_key *const *keys, size_t n,
                       const char *prefix)
{
    for (size_t i = 0; i < n; i++) {
        const cfg_key *k = keys[i];
        char path[96], def[48], range[64];
        snprintf(path, sizeof path, "%s%s", prefix, k->name);
        if (k->flags & CK_REQUIRED)
            snprintf(def, sizeof def, "(required)");
        else if (!k->def_text)
            snprintf(def, sizeof def, "-");
        else if ((k->type == CK_STRING || k->type == CK_ENUM) && !(k->flags & CK_DERIVED))
            snprintf(def, sizeof def, "\"%s\"", k->def_text);
        else
            snprintf(def, sizeof def, "%s", k->def_text);
        range_text(k, range, sizeof range);
        fprintf(f, "%-28s %-7s %-18s %-24s  %s\n", path, type_word(k), def, range, k->desc);
        if (k->type == CK_MAP)
            fprintf(f, "%-28s %-7s %-18s %-24s  %s\n", strcat(path, ".<state>"), "float",
                    "-", "any, a state's name", "coefficient of that state");
        if (k->sub) {
            char sub[96];
            snprintf(sub, sizeof sub, "%s%s%s", prefix, k->name, k->type == CK_LIST ? "[]." : ".");
            print_sub(f, m, k->sub, sub);
        }
    }
}

void config_print_keys(void *stream, const cfg_schema *schema)
{
    FILE *f = stream;
    const cfg_key *top[sizeof ((cfg_merged *)0)->top / sizeof ((cfg_merged *)0)->top[0]];
    static cfg_merged m; /* a few KiB: not on the stack */
    char err[CFG_ERROR_MAX];
    if (cfg_merge(&m, schema, err, sizeof err) != 0) {
        fprintf(f, "# %s\n", err);
        return;
    }
    for (size_t i = 0; i < m.n_top; i++)
        top[i] = &m.top[i];
    fprintf(f, "# fkfd configuration keys (libconfig syntax); name[] is a list of groups\n");
    fprintf(f, "%-28s %-7s %-18s %-24s  %s\n", "# key", "type", "default", "range",
            "description");
    print_keys(f, &m, top, m.n_top, "");
}
