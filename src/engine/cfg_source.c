/*
 * cfg_source.c - the text libconfig parses: the file with every
 * `@include "part.conf"` expanded by fkfd itself, and the map from the
 * expanded text's lines back to each file's own.
 *
 * libconfig (1.5 here, without config_set_include_func) exits the
 * process on `@include ""` or a folder (flex's fatal error), puts its
 * include folder in front of an absolute path, and leaks on a syntax
 * error inside an included file.  So it is never given an @include: the
 * scan below finds them where libconfig's scanner would (at the start of
 * a line, outside comments and strings), checks and reads the file, and
 * splices it in.  The same scan refuses what libconfig would misread
 * without a word: an int literal beyond 32 bits (4294967297 reads as 1),
 * a string or comment left open at the end of a file (the rest of the
 * file vanishes into it, and the string's buffer leaks).
 */
#include "cfg_ctx.h"

#include <ctype.h>
#include <errno.h>
#include <limits.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>

/* libconfig's own limit for nested includes */
#define SRC_MAX_DEPTH 10

typedef struct expander {
    cfg_ctx *ctx;
    char *out;
    size_t len, cap;
    int out_line;     /* line of the expanded text being written, from 1 */
} expander;

static int fail_at(expander *x, int file, int line, const char *key, const char *fmt, ...)
    __attribute__((format(printf, 5, 6)));
static int fail_at(expander *x, int file, int line, const char *key, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    cfg_fail_va(x->ctx, x->ctx->src.files[file], line, key, fmt, ap);
    va_end(ap);
    return -1;
}

static int put(expander *x, const char *s, size_t n)
{
    if (x->len + n + 1 > x->cap) {
        size_t cap = x->cap ? x->cap : 4096;
        while (x->len + n + 1 > cap)
            cap *= 2;
        if (x->len + n >= CFG_FILE_MAX)
            return -1;
        char *p = realloc(x->out, cap);
        if (!p)
            return -1;
        x->out = p;
        x->cap = cap;
    }
    memcpy(x->out + x->len, s, n);
    x->len += n;
    x->out[x->len] = 0;
    for (size_t i = 0; i < n; i++)
        x->out_line += s[i] == '\n';
    return 0;
}

/* From the expanded text's line at on, file's lines from line on. */
static int segment(expander *x, int file, int line)
{
    cfg_source *src = &x->ctx->src;
    if (src->n_segs == src->cap_segs) {
        size_t cap = src->cap_segs ? 2 * src->cap_segs : 16;
        cfg_segment *p = realloc(src->segs, cap * sizeof *p);
        if (!p)
            return -1;
        src->segs = p;
        src->cap_segs = cap;
    }
    src->segs[src->n_segs++] = (cfg_segment){x->out_line, file, line};
    return 0;
}

static int add_file(cfg_source *src, const char *name)
{
    if (src->n_files == CFG_MAX_SOURCES)
        return -1;
    if (!(src->files[src->n_files] = strdup(name)))
        return -1;
    return (int)src->n_files++;
}

/* A whole file, NUL-terminated; its size in *len.  0, or errno. */
static int slurp(const char *path, char **text, size_t *len)
{
    struct stat st;
    FILE *f = fopen(path, "r");
    if (!f)
        return errno;
    if (fstat(fileno(f), &st) != 0 || !S_ISREG(st.st_mode)) {
        /* a folder would make libconfig's scanner exit the process */
        int e = fstat(fileno(f), &st) != 0 ? errno : S_ISDIR(st.st_mode) ? EISDIR : EINVAL;
        fclose(f);
        return e;
    }
    if (st.st_size >= CFG_FILE_MAX) {
        fclose(f);
        return EFBIG;
    }
    char *buf = malloc((size_t)st.st_size + 1);
    size_t n = buf ? fread(buf, 1, (size_t)st.st_size, f) : 0;
    int e = !buf ? ENOMEM : ferror(f) ? EIO : 0;
    fclose(f);
    if (e) {
        free(buf);
        return e;
    }
    buf[n] = 0;
    *text = buf;
    *len = n;
    return 0;
}

static int expand(expander *x, const char *t, size_t n, int file, const char *dir, int depth);

/* `@include "path"` at t (the quote just after): the path's end, or NULL. */
static const char *include_path(const char *t, char *path, size_t size)
{
    size_t o = 0;
    for (; *t && *t != '"' && *t != '\n'; t++) {
        if (*t == '\\' && (t[1] == '\\' || t[1] == '"'))
            t++;
        if (o + 1 < size)
            path[o++] = *t;
        else
            return NULL;
    }
    path[o] = 0;
    return *t == '"' ? t : NULL;
}

static int do_include(expander *x, const char *name, int file, int line, const char *dir,
                      int depth)
{
    char path[CFG_PATH_MAX], sub[CFG_PATH_MAX];
    char q[CFG_PATH_MAX + 8];
    quote_text(name, q, sizeof q);
    if (!*name)
        return fail_at(x, file, line, "@include", "empty file name");
    if (depth >= SRC_MAX_DEPTH)
        return fail_at(x, file, line, "@include",
                       "\"%s\": nested too deep (at most %d levels; does it include itself?)", q,
                       SRC_MAX_DEPTH);
    int w = name[0] == '/' || !dir ? snprintf(path, sizeof path, "%s", name)
                                   : snprintf(path, sizeof path, "%s/%s", dir, name);
    if (w < 0 || (size_t)w >= sizeof path)
        return fail_at(x, file, line, "@include", "\"%s\": path longer than %d characters", q,
                       CFG_PATH_MAX - 1);
    char *text = NULL;
    size_t len = 0;
    int e = slurp(path, &text, &len);
    if (e)
        return fail_at(x, file, line, "@include", "cannot read \"%s\": %s", q,
                       e == EINVAL ? "not a regular file" : strerror(e));
    /* its own @include are relative to its folder */
    snprintf(sub, sizeof sub, "%s", path);
    char *slash = strrchr(sub, '/');
    const char *subdir = slash ? (slash == sub ? "/" : (*slash = 0, sub)) : dir;
    int fi = add_file(&x->ctx->src, name);
    int rc = fi < 0 ? fail_at(x, file, line, "@include", "more than %d files", CFG_MAX_SOURCES)
                    : expand(x, text, len, fi, subdir, depth + 1);
    free(text);
    return rc;
}

/* A number at t (libconfig's scanner: integer, integer64, hex, hex64,
 * float): its end; an int libconfig would wrap is an error. */
static const char *number(expander *x, const char *t, int file, int line, const char *key)
{
    const char *p = t;
    if (*p == '+' || *p == '-')
        p++;
    int hex = p[0] == '0' && (p[1] == 'x' || p[1] == 'X');
    const char *d = hex ? p + 2 : p;
    while (hex ? (*d >= '0' && *d <= '9') || (*d >= 'a' && *d <= 'f') || (*d >= 'A' && *d <= 'F')
               : *d >= '0' && *d <= '9')
        d++;
    if (!hex && (*d == '.' || *d == 'e' || *d == 'E')) {
        char *end;
        strtod(t, &end);
        /* "..", ".e": not a number, and the scan must still move on */
        return end > d ? end : d > t ? d : t + 1;
    }
    char lit[40];
    snprintf(lit, sizeof lit, "%.*s", (int)(d - t) < 32 ? (int)(d - t) : 32, t);
    errno = 0;
    if (*d == 'L') {
        /* libconfig reads it with atoll, which clamps or worse */
        int big = 0;
        if (hex)
            big = strtoull(p, NULL, 16) > (unsigned long long)LLONG_MAX;
        else
            (void)strtoll(t, NULL, 10);
        if (big || errno == ERANGE) {
            fail_at(x, file, line, key ? key : "?", "%s does not fit in a 64-bit int", lit);
            return NULL;
        }
        return d + (d[1] == 'L' ? 2 : 1);
    }
    long long v = hex ? (long long)strtoull(p, NULL, 16) : strtoll(t, NULL, 10);
    if (errno == ERANGE || (hex ? (v < 0 || v > INT_MAX) : (v < INT_MIN || v > INT_MAX))) {
        fail_at(x, file, line, key ? key : "?",
                "%s does not fit in a 32-bit int: write %sL for a 64-bit one", lit, lit);
        return NULL;
    }
    return d;
}

static int is_name_start(char c)
{
    return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || c == '*';
}

static int is_name_char(char c)
{
    return is_name_start(c) || (c >= '0' && c <= '9') || c == '-' || c == '_';
}

/* Copy t (n bytes, one file) into x, expanding its @include. */
static int expand(expander *x, const char *t, size_t n, int file, const char *dir, int depth)
{
    const char *p = t, *end = t + n, *copied = t;
    char key[CFG_NAME_MAX + 16] = "";
    int line = 1, bol = 1, opened = 0;
    enum { CODE, COMMENT, STRING } st = CODE;

    const char *nul = memchr(t, 0, n);
    if (nul) {
        for (const char *c = t; c < nul; c++)
            line += *c == '\n';
        return fail_at(x, file, line, "(file)", "contains a NUL byte: not a configuration file");
    }
    if (segment(x, file, 1))
        return fail_at(x, file, 1, "(file)", "%s", strerror(ENOMEM));
#define FLUSH(to)                                                                                  \
    do {                                                                                           \
        if (put(x, copied, (size_t)((to) - copied)))                                              \
            return fail_at(x, file, line, "(file)", "too large (at most %u MiB in all)",          \
                           CFG_FILE_MAX >> 20);                                                    \
        copied = (to);                                                                             \
    } while (0)
    while (p < end) {
        if (bol && st == CODE) {
            /* ^[ \t]*@include[ \t]+\" */
            const char *q = p;
            while (*q == ' ' || *q == '\t')
                q++;
            if (strncmp(q, "@include", 8) == 0 && (q[8] == ' ' || q[8] == '\t')) {
                q += 8;
                while (*q == ' ' || *q == '\t')
                    q++;
                if (*q == '"') {
                    char name[CFG_PATH_MAX];
                    const char *close = include_path(q + 1, name, sizeof name);
                    if (!close)
                        return fail_at(x, file, line, "@include",
                                       "expected \"file name\" on one line, of at most %d "
                                       "characters",
                                       CFG_PATH_MAX - 1);
                    FLUSH(p);
                    if (do_include(x, name, file, line, dir, depth))
                        return -1;
                    if (x->len && x->out[x->len - 1] != '\n' && put(x, "\n", 1))
                        return fail_at(x, file, line, "(file)", "too large");
                    if (segment(x, file, line))
                        return fail_at(x, file, line, "(file)", "%s", strerror(ENOMEM));
                    p = copied = close + 1;
                    bol = 0;
                    continue;
                }
            }
        }
        bol = 0;
        char c = *p;
        if (c == '\n') {
            line++;
            bol = 1;
            p++;
        } else if (st == COMMENT) {
            if (c == '*' && p[1] == '/') {
                st = CODE;
                p++;
            }
            p++;
        } else if (st == STRING) {
            if (c == '\\' && p + 1 < end && p[1] != '\n')
                p++;
            else if (c == '"')
                st = CODE;
            p++;
        } else if (c == '#' || (c == '/' && p[1] == '/')) {
            while (p < end && *p != '\n')
                p++;
        } else if (c == '/' && p[1] == '*') {
            st = COMMENT;
            opened = line;
            p += 2;
        } else if (c == '"') {
            st = STRING;
            opened = line;
            p++;
        } else if (is_name_start(c)) {
            const char *s = p;
            while (p < end && is_name_char(*p))
                p++;
            int kn = (int)(p - s) < (int)sizeof key ? (int)(p - s) : (int)sizeof key - 1;
            snprintf(key, sizeof key, "%.*s", kn, s);
        } else if ((c >= '0' && c <= '9') || ((c == '+' || c == '-' || c == '.') && p + 1 < end &&
                                              ((p[1] >= '0' && p[1] <= '9') || p[1] == '.'))) {
            if (!(p = number(x, p, file, line, key[0] ? key : NULL)))
                return -1;
        } else {
            p++;
        }
    }
    /* libconfig 1.5 takes a string left open at the end as the rest of
     * the file, says nothing and leaks its buffer */
    if (st != CODE)
        return fail_at(x, file, opened, st == STRING ? "(string)" : "(comment)",
                       "%s opened here is not closed by the end of the file",
                       st == STRING ? "a string" : "a /* comment");
    FLUSH(end);
#undef FLUSH
    return 0;
}

int cfg_source_expand(cfg_ctx *ctx, const char *text, size_t len, const char *dir, char **out)
{
    expander x = {.ctx = ctx, .out_line = 1};
    *out = NULL;
    if (add_file(&ctx->src, ctx->file) < 0) {
        if (ctx->err && ctx->err_size)
            snprintf(ctx->err, ctx->err_size, "%s: cannot read: %s", ctx->file, strerror(ENOMEM));
        return -1;
    }
    if (expand(&x, text, len, 0, dir, 0) || put(&x, "", 0)) {
        free(x.out);
        return -1;
    }
    *out = x.out;
    return 0;
}

int cfg_source_line(const cfg_ctx *ctx, int line, const char **file)
{
    const cfg_source *src = &ctx->src;
    size_t i = src->n_segs;
    while (i > 0 && src->segs[i - 1].at > line)
        i--;
    if (i == 0) {
        *file = ctx->file;
        return line;
    }
    const cfg_segment *s = &src->segs[i - 1];
    *file = src->files[s->file];
    return s->line + (line - s->at);
}

static void map_tree(const cfg_ctx *ctx, config_setting_t *s)
{
    const char *file;
    if (s->line > 0) {
        s->line = (unsigned)cfg_source_line(ctx, (int)s->line, &file);
        s->file = file;
    }
    if (config_setting_is_aggregate(s))
        for (int i = 0; i < config_setting_length(s); i++)
            map_tree(ctx, config_setting_get_elem(s, (unsigned)i));
}

void cfg_source_map(const cfg_ctx *ctx, config_setting_t *root)
{
    map_tree(ctx, root);
}

void cfg_source_free(cfg_ctx *ctx)
{
    cfg_source *src = &ctx->src;
    for (size_t i = 0; i < src->n_files; i++)
        free(src->files[i]);
    free(src->segs);
    memset(src, 0, sizeof *src);
}

/* ---- the grammar, checked before libconfig parses ---------------------- */

/* libconfig 1.5's parser (bison without %destructor) leaks the string of
 * a syntax error's token ("a = 1 \"x\";"): each SIGHUP with such a file
 * would lose memory.  So the text is checked against libconfig's grammar
 * first, token by token as its scanner reads them, and libconfig only
 * parses text whose syntax is right. */

enum tok { T_END, T_NAME, T_VALUE, T_STRING, T_PUNCT, T_GARBAGE };

typedef struct syntax {
    const char *p;
    int line;                  /* where the scan is: the end of the token */
    enum tok tok;
    char punct;
    int depth;
} syntax;

#define SYNTAX_MAX_DEPTH 200

/* length of the longest match of libconfig's number rules at p, 0: none */
static size_t number_len(const char *p)
{
    size_t best = 0, i;
    const char *s = p + (*p == '-' || *p == '+');
    size_t sign = (size_t)(s - p);
    /* hex, hex64: no sign */
    if (!sign && s[0] == '0' && (s[1] == 'x' || s[1] == 'X') && isxdigit((unsigned char)s[2])) {
        for (i = 2; isxdigit((unsigned char)s[i]); i++)
            ;
        if (s[i] == 'L')
            i += 1 + (s[i + 1] == 'L');
        best = i;
    }
    /* integer, integer64 */
    for (i = 0; isdigit((unsigned char)s[i]); i++)
        ;
    size_t digits = i;
    if (digits) {
        size_t n = digits;
        if (s[n] == 'L')
            n += 1 + (s[n + 1] == 'L');
        if (sign + n > best)
            best = sign + n;
    }
    /* float: [0-9]*\.[0-9]*(e[-+]?[0-9]+)?  or  [0-9]+(\.[0-9]*)?e[-+]?[0-9]+ */
    i = digits;
    int dot = s[i] == '.';
    if (dot)
        for (i++; isdigit((unsigned char)s[i]); i++)
            ;
    if (dot || digits) {
        size_t n = dot ? i : 0;
        if (s[i] == 'e' || s[i] == 'E') {
            size_t j = i + 1 + (s[i + 1] == '-' || s[i + 1] == '+');
            if (isdigit((unsigned char)s[j])) {
                while (isdigit((unsigned char)s[j]))
                    j++;
                n = j;
            }
        }
        if (n && sign + n > best)
            best = sign + n;
    }
    return best;
}

static int name_char(char c)
{
    return isalnum((unsigned char)c) || c == '-' || c == '_' || c == '*';
}

static void next(syntax *sx)
{
    const char *p = sx->p;
    for (;;) {
        if (*p == '\n') {
            sx->line++;
            p++;
        } else if (*p == ' ' || *p == '\t' || *p == '\r' || *p == '\f') {
            p++;
        } else if (*p == '#' || (p[0] == '/' && p[1] == '/')) {
            while (*p && *p != '\n')
                p++;
        } else if (p[0] == '/' && p[1] == '*') {
            for (p += 2; *p && !(p[0] == '*' && p[1] == '/'); p++)
                sx->line += *p == '\n';
            p += *p ? 2 : 0;
        } else {
            break;
        }
    }
    size_t n;
    if (!*p) {
        sx->tok = T_END;
    } else if (*p == '"') {
        /* closed: cfg_source_expand refuses an open one */
        for (p++; *p && *p != '"'; p++) {
            if (*p == '\\' && (p[1] == '"' || p[1] == '\\'))
                p++;
            sx->line += *p == '\n';
        }
        p += *p == '"';
        sx->tok = T_STRING;
    } else if (strchr("=:;,{}[]()", *p)) {
        sx->punct = *p == ':' ? '=' : *p;
        sx->tok = T_PUNCT;
        p++;
    } else if (isalpha((unsigned char)*p) || *p == '*') {
        const char *s = p;
        while (name_char(*p))
            p++;
        sx->tok = (p - s == 4 && !strncasecmp(s, "true", 4)) ||
                          (p - s == 5 && !strncasecmp(s, "false", 5))
                      ? T_VALUE
                      : T_NAME;
    } else if ((n = number_len(p))) {
        p += n;
        sx->tok = T_VALUE;
    } else {
        sx->tok = T_GARBAGE;
        p++;
    }
    sx->p = p;
}

static int is_punct(const syntax *sx, char c)
{
    return sx->tok == T_PUNCT && sx->punct == c;
}

static int settings(syntax *sx, char end);

/* a simple value (strings next to each other are one) */
static int simple(syntax *sx)
{
    if (sx->tok == T_VALUE) {
        next(sx);
        return 0;
    }
    if (sx->tok != T_STRING)
        return -1;
    while (sx->tok == T_STRING)
        next(sx);
    return 0;
}

static int value(syntax *sx)
{
    char open = sx->tok == T_PUNCT ? sx->punct : 0;
    if (open != '[' && open != '(' && open != '{')
        return simple(sx);
    if (++sx->depth > SYNTAX_MAX_DEPTH)
        return -1;
    next(sx);
    if (open == '{') {
        if (settings(sx, '}'))
            return -1;
    } else {
        char close = open == '[' ? ']' : ')';
        if (!is_punct(sx, close))
            for (;;) {
                if (open == '[' ? simple(sx) : value(sx))
                    return -1;
                if (!is_punct(sx, ','))
                    break;
                next(sx);
            }
        if (!is_punct(sx, close))
            return -1;
    }
    next(sx);
    sx->depth--;
    return 0;
}

/* settings up to end ('}', or 0: the end of the text), which is not read */
static int settings(syntax *sx, char end)
{
    while (sx->tok == T_NAME) {
        next(sx);
        if (!is_punct(sx, '='))
            return -1;
        next(sx);
        if (value(sx))
            return -1;
        if (is_punct(sx, ';') || is_punct(sx, ','))
            next(sx);
    }
    if (end)
        return is_punct(sx, end) ? 0 : -1;
    return sx->tok == T_END ? 0 : -1;
}

int cfg_source_syntax(const cfg_ctx *ctx, const char *text)
{
    syntax sx = {.p = text, .line = 1};
    next(&sx);
    if (settings(&sx, 0) == 0)
        return 0;
    if (ctx->err && ctx->err_size) {
        const char *file;
        /* libconfig's line: where the offending token ends */
        int line = cfg_source_line(ctx, sx.line, &file);
        snprintf(ctx->err, ctx->err_size, "%s:%d: syntax error: %s", file, line,
                 sx.depth > SYNTAX_MAX_DEPTH ? "nested too deep" : "syntax error");
    }
    return -1;
}
