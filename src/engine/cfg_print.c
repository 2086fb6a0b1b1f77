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
            snprintf(buf, size, "%s%c%s, %s%c", k->flags & CK_OFF_OR_MIN ? "0 or " : "",
                     k->flags & CK_MIN_OPEN ? '(' : '[', cfg_num(k->min, a, sizeof a),
                     cfg_num(k->max, b, sizeof b), k->flags & CK_MAX_OPEN ? ')' : ']');
    } else if (k->type == CK_BOOL) {
        snprintf(buf, size, "true|false");
    } else {
        snprintf(buf, size, "-");
    }
}

/* One key as both printers show it: its full name, type, default and range
 * as text (the parser's own limits, cfg_group.c), its description. */
typedef struct key_text {
    const char *path, *type, *def, *range, *desc;
    int required, none; /* def is "(required)" / "-" */
} key_text;

typedef void (*key_fn)(FILE *f, const key_text *t);

static void walk_keys(FILE *f, const cfg_merged *m, const cfg_key *const *keys, size_t n,
                      const char *prefix, key_fn fn);

/* a sub-table: plain, or links[] and sensors[] with every bus's keys */
static void walk_sub(FILE *f, const cfg_merged *m, const cfg_table *t, const char *prefix,
                     key_fn fn)
{
    const cfg_key *keys[CK_MAX_KEYS];
    size_t n = 0;
    if (t == &cfg_link_table) {
        walk_keys(f, m, m->links.keys, m->links.n, prefix, fn);
        return;
    }
    if (t == &cfg_sensor_table) {
        walk_keys(f, m, m->sensors.keys, m->sensors.n, prefix, fn);
        return;
    }
    for (; n < t->n && n < CK_MAX_KEYS; n++)
        keys[n] = &t->keys[n];
    walk_keys(f, m, keys, n, prefix, fn);
}

/* k and, for a group or list, its members */
static void walk_key(FILE *f, const cfg_merged *m, const cfg_key *k, const char *prefix,
                     key_fn fn)
{
    char path[96], def[48], range[64];
    key_text t = {.path = path, .type = type_word(k), .def = def, .range = range,
                  .desc = k->desc ? k->desc : ""};
    snprintf(path, sizeof path, "%s%s", prefix, k->name);
    if (k->flags & CK_REQUIRED) {
        snprintf(def, sizeof def, "(required)");
        t.required = 1;
    } else if (!k->def_text) {
        snprintf(def, sizeof def, "-");
        t.none = 1;
    } else if ((k->type == CK_STRING || k->type == CK_ENUM) && !(k->flags & CK_DERIVED)) {
        snprintf(def, sizeof def, "\"%s\"", k->def_text);
    } else {
        snprintf(def, sizeof def, "%s", k->def_text);
    }
    range_text(k, range, sizeof range);
    fn(f, &t);
    if (k->type == CK_MAP) {
        key_text e = {.path = strcat(path, ".<state>"), .type = "float", .def = "-",
                      .range = "any, a state's name", .desc = "coefficient of that state",
                      .none = 1};
        fn(f, &e);
    }
    if (k->sub) {
        char sub[96];
        snprintf(sub, sizeof sub, "%s%s%s", prefix, k->name, k->type == CK_LIST ? "[]." : ".");
        walk_sub(f, m, k->sub, sub, fn);
    }
}

static void walk_keys(FILE *f, const cfg_merged *m, const cfg_key *const *keys, size_t n,
                      const char *prefix, key_fn fn)
{
    for (size_t i = 0; i < n; i++)
        walk_key(f, m, keys[i], prefix, fn);
}

static void table_line(FILE *f, const key_text *t)
{
    fprintf(f, "%-28s %-7s %-18s %-24s  %s\n", t->path, t->type, t->def, t->range, t->desc);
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
    walk_keys(f, &m, top, m.n_top, "", table_line);
}


/* ---- fkfd.conf(5): the same walk, in roff --------------------------------- */

/* s as roff text: backslashes escaped, a line never starting with a
 * control character; minus: '-' is a minus sign (names, numbers), not a
 * hyphen */
static void roff(FILE *f, const char *s, int minus)
{
    if (*s == '.' || *s == '\'')
        fputs("\\&", f);
    for (; *s; s++) {
        if (*s == '\\')
            fputs("\\e", f);
        else if (*s == '-' && minus)
            fputs("\\-", f);
        else
            fputc(*s, f);
    }
}

static void man_key(FILE *f, const key_text *t)
{
    fputs(".TP\n.B ", f);
    roff(f, t->path, 1);
    fputc('\n', f);
    fputs(t->type, f);
    if (t->required) {
        fputs(", required", f);
    } else if (!t->none) {
        fputs(", default \\fB", f);
        roff(f, t->def, 1);
        fputs("\\fR", f);
    }
    if (strcmp(t->range, "-") != 0) {
        fputs(", range ", f);
        roff(f, t->range, 1);
    }
    fputs(".\n.br\n", f);
    roff(f, t->desc, 0);
    fputs(".\n", f);
}

/* The hand-written part of the page: what the key tables cannot say. */
static const char man_head[] =
    ".SH NAME\n"
    "fkfd.conf \\- configuration of fkfd, the Fast Kalman Filter daemon\n"
    ".SH SYNOPSIS\n"
    ".B /etc/fkfd/fkfd.conf\n"
    ".SH DESCRIPTION\n"
    "The configuration names the plant that\n"
    ".BR fkfd (8)\n"
    "estimates: the process states, the links (Modbus TCP and RTU, CAN),\n"
    "the sensors read over them with their noise and calibration priors,\n"
    "and the outputs (the Modbus TCP server, LCM).\n"
    ".PP\n"
    "The syntax is libconfig's:\n"
    ".B key = value;\n"
    "groups in braces\n"
    ".BR \"{ ... }\" ,\n"
    "lists of groups in parentheses\n"
    ".BR \"( { ... }, { ... } )\" ,\n"
    "arrays of numbers in brackets\n"
    ".BR \"[ 1.0, 2.0 ]\" .\n"
    "Comments start with\n"
    ".B #\n"
    "or\n"
    ".BR // .\n"
    "Strings are in double quotes, booleans are\n"
    ".B true\n"
    "and\n"
    ".BR false .\n"
    "An int is accepted where a float is expected, not the other way round.\n"
    ".B @include \\(dqpart.conf\\(dq\n"
    "reads another file, its path relative to the including file's folder.\n"
    ".PP\n"
    "Every key is checked: an unknown key, a value of the wrong type or out\n"
    "of range is an error, and fkfd does not start.  The first error is\n"
    "reported as one line naming the file, the line, the key and the reason:\n"
    ".PP\n"
    ".RS\n"
    ".EX\n"
    "fkfd.conf:57: sensors.LT101.sigma: must be > 0 (got \\-1)\n"
    ".EE\n"
    ".RE\n"
    ".PP\n"
    "Time is in seconds throughout; the values of a sensor are in its\n"
    "engineering units (after\n"
    ".B scale\n"
    "and\n"
    ".BR offset ).\n"
    ".B fkfd \\-c\n"
    ".I FILE\n"
    ".B \\-\\-check\n"
    "checks a file and prints the plant it describes.\n"
    "The file\n"
    ".B fkfd.conf\n"
    "in fkfd's documentation folder sets every key, each with a comment;\n"
    ".B fkfd \\-\\-keys\n"
    "prints the table below as text.\n"
    ".SH THE TEMPLATE\n"
    "The installed\n"
    ".B /etc/fkfd/fkfd.conf\n"
    "is a template: it describes a made-up plant, and its line\n"
    ".B template = true;\n"
    "makes fkfd refuse it (exit status 1) with\n"
    ".PP\n"
    ".RS\n"
    ".EX\n"
    "/etc/fkfd/fkfd.conf:LINE: template: " CFG_TEMPLATE_REASON "\n"
    ".EE\n"
    ".RE\n"
    ".PP\n"
    "Describe your plant (states, links, sensors), then delete that line.\n"
    ".SH KEYS\n"
    "Each key with its type, default, range and meaning, from the tables the\n"
    "parser checks against.\n"
    ".IB name [].\n"
    "is a member of each group of the list\n"
    ".IR name ;\n"
    "a key marked\n"
    "\\(lqtcp only\\(rq (or rtu, can) is valid only in a link of that type\n"
    "and in the sensors on such links.\n";

static const char man_tail[] =
    ".SH FILES\n"
    ".TP\n"
    ".B /etc/fkfd/fkfd.conf\n"
    "the configuration the systemd unit runs fkfd with\n"
    ".TP\n"
    ".B /usr/share/doc/fkfd/fkfd.conf\n"
    "every key with its default, range and a comment (the package; make\n"
    "install puts it below its PREFIX)\n"
    ".SH SEE ALSO\n"
    ".BR fkfd (8)\n";

void config_print_keys_man(void *stream, const cfg_schema *schema, const char *version)
{
    FILE *f = stream;
    static cfg_merged m; /* a few KiB: not on the stack */
    char err[CFG_ERROR_MAX];
    if (cfg_merge(&m, schema, err, sizeof err) != 0) {
        fprintf(f, ".\\\" %s\n", err);
        return;
    }
    fputs(".\\\" fkfd.conf(5), generated by `fkfd --keys=man` from the key tables: do not edit\n",
          f);
    fprintf(f, ".TH FKFD.CONF 5 \"\" \"fkfd %s\" \"File Formats Manual\"\n", version);
    fputs(man_head, f);
    /* the plain top-level keys, then each group or list with its members,
     * in the order of `fkfd --keys` */
    fputs(".SS Top level\n", f);
    for (size_t i = 0; i < m.n_top; i++)
        if (!m.top[i].sub)
            walk_key(f, &m, &m.top[i], "", man_key);
    for (size_t i = 0; i < m.n_top; i++) {
        const cfg_key *k = &m.top[i];
        if (!k->sub)
            continue;
        fprintf(f, ".SS %s%s\n", k->name, k->type == CK_LIST ? "[]" : "");
        walk_key(f, &m, k, "", man_key);
    }
    fputs(man_tail, f);
}
