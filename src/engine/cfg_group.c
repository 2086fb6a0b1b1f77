/*
 * cfg_group.c - the generic check of one group against its keys (cfg_keys.h):
 * unknown keys, types, ranges, choices, required keys and defaults, with
 * the messages for each.  In links[] and sensors[] the keys are the
 * engine's and every bus's (cfg_merge), and a key applies only to the
 * links of its own bus (and type).  What a table cannot express (names
 * across lists, derived defaults) is in plant.c and the buses' hooks.
 */
#include "cfg_ctx.h"

#include <arpa/inet.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

static void join(char *buf, size_t size, const char *path, const char *name)
{
    snprintf(buf, size, "%s%s%s", path, *path ? "." : "", name);
}

/* Levenshtein distance, capped: only "is it a typo" matters. */
static int distance(const char *a, const char *b)
{
    size_t la = strlen(a), lb = strlen(b);
    int row[64];
    if (la >= 63 || lb >= 63)
        return 99;
    for (size_t j = 0; j <= lb; j++)
        row[j] = (int)j;
    for (size_t i = 1; i <= la; i++) {
        int diag = row[0];
        row[0] = (int)i;
        for (size_t j = 1; j <= lb; j++) {
            int up = row[j];
            int best = diag + (a[i - 1] != b[j - 1]);
            if (row[j - 1] + 1 < best) best = row[j - 1] + 1;
            if (up + 1 < best) best = up + 1;
            row[j] = best;
            diag = up;
        }
    }
    return row[lb];
}

/* Does key i apply in this group?  The engine's keys always do; a bus's
 * only on its own links (of its type, if the key names one). */
static int applicable(const cfg_bus *owner, const cfg_key *k, const cfg_scope *sc)
{
    if (!owner)
        return 1;
    if (!sc || sc->owner_unknown || owner != sc->owner)
        return 0;
    return !k->only || (sc->bus_type >= 0 && (size_t)sc->bus_type < owner->n_types &&
                        strcmp(k->only, owner->types[sc->bus_type].name) == 0);
}

static int unknown_key(cfg_ctx *ctx, const config_setting_t *m, const char *key,
                       const cfg_key *const *keys, const cfg_bus *const *owner, size_t n,
                       const cfg_scope *sc)
{
    const char *name = config_setting_name(m), *best = NULL;
    int best_d = 3;
    for (size_t i = 0; i < n; i++) {
        int d = distance(name, keys[i]->name);
        if (d < best_d && applicable(owner ? owner[i] : NULL, keys[i], sc) &&
            (size_t)d < strlen(keys[i]->name)) {
            best_d = d;
            best = keys[i]->name;
        }
    }
    if (best)
        return cfg_fail(ctx, m, key, "unknown key (did you mean \"%s\"?)", best);
    return cfg_fail(ctx, m, key, "unknown key");
}

static void store_uint(void *p, size_t size, unsigned long long v)
{
    /* ranges keep every value within its field; enum and int fields take
     * the bit pattern of the equal uint32 */
    if (size == 1) {
        uint8_t x = (uint8_t)v;
        memcpy(p, &x, 1);
    } else if (size == 2) {
        uint16_t x = (uint16_t)v;
        memcpy(p, &x, 2);
    } else if (size == 4) {
        uint32_t x = (uint32_t)v;
        memcpy(p, &x, 4);
    }
}

static int in_range(const cfg_key *k, double v)
{
    if ((k->flags & CK_OFF_OR_MIN) && v == 0)
        return 1;
    int lo = (k->flags & CK_MIN_OPEN) ? v > k->min : v >= k->min;
    int hi = (k->flags & CK_MAX_OPEN) ? v < k->max : v <= k->max;
    return lo && hi;
}

static int range_fail(cfg_ctx *ctx, const config_setting_t *m, const char *key, const cfg_key *k,
                      const char *got)
{
    char a[32], b[32];
    if (k->flags & CK_OFF_OR_MIN)
        return cfg_fail(ctx, m, key, "must be 0 (off) or in %c%s, %s%c (got %s)",
                        k->flags & CK_MIN_OPEN ? '(' : '[', cfg_num(k->min, a, sizeof a),
                        cfg_num(k->max, b, sizeof b), k->flags & CK_MAX_OPEN ? ')' : ']', got);
    if (k->max == HUGE_VAL)
        return cfg_fail(ctx, m, key, "must be %s %s (got %s)", k->flags & CK_MIN_OPEN ? ">" : ">=",
                        cfg_num(k->min, a, sizeof a), got);
    return cfg_fail(ctx, m, key, "out of range %c%s, %s%c (got %s)",
                    k->flags & CK_MIN_OPEN ? '(' : '[', cfg_num(k->min, a, sizeof a),
                    cfg_num(k->max, b, sizeof b), k->flags & CK_MAX_OPEN ? ')' : ']', got);
}

/* choices "a|b|c" as `"a", "b", "c"` (quoted) or `a, b, c` */
static void list_choices(const char *choices, int quoted, char *buf, size_t size)
{
    size_t o = 0;
    const char *q = quoted ? "\"" : "";
    buf[0] = 0;
    for (const char *c = choices; *c && o < size;) {
        size_t n = strcspn(c, "|");
        o += (size_t)snprintf(buf + o, size - o, "%s%s%.*s%s", o ? ", " : "", q, (int)n, c, q);
        c += n + (c[n] == '|');
    }
}

static int choice_index(const char *choices, const char *s)
{
    int i = 0;
    for (const char *c = choices; *c; i++) {
        size_t n = strcspn(c, "|");
        if (strlen(s) == n && strncmp(c, s, n) == 0)
            return i;
        c += n + (c[n] == '|');
    }
    return -1;
}

static int check_int(cfg_ctx *ctx, const config_setting_t *m, const char *key, const cfg_key *k,
                     void *base)
{
    char got[32], list[160];
    int type = config_setting_type(m);
    if (type == CONFIG_TYPE_FLOAT)
        return cfg_fail(ctx, m, key, "expected an int, got a float (%s)",
                        cfg_num(config_setting_get_float(m), got, sizeof got));
    if (type != CONFIG_TYPE_INT && type != CONFIG_TYPE_INT64)
        return cfg_fail(ctx, m, key, "expected an int, got %s", cfg_type_name(type));
    long long v = config_setting_get_int64(m);
    snprintf(got, sizeof got, "%lld", v);
    if (k->flags & CK_CHOICES) {
        if (choice_index(k->choices, got) < 0) {
            list_choices(k->choices, 0, list, sizeof list);
            return cfg_fail(ctx, m, key, "must be one of %s (got %s)", list, got);
        }
    } else if (!in_range(k, (double)v)) {
        return range_fail(ctx, m, key, k, got);
    }
    if (k->size)
        store_uint((char *)base + k->off, k->size, (unsigned long long)v);
    return 0;
}

static int check_float(cfg_ctx *ctx, const config_setting_t *m, const char *key, const cfg_key *k,
                       void *base)
{
    char got[32];
    double v;
    if (!cfg_get_number(m, &v))
        return cfg_fail(ctx, m, key, "expected a float, got %s",
                        cfg_type_name(config_setting_type(m)));
    cfg_num(v, got, sizeof got);
    if ((k->flags & CK_NONZERO) && v == 0)
        return cfg_fail(ctx, m, key, "must not be 0");
    if (!in_range(k, v))
        return range_fail(ctx, m, key, k, got);
    if (k->size)
        memcpy((char *)base + k->off, &v, sizeof v);
    return 0;
}

static int check_string(cfg_ctx *ctx, const config_setting_t *m, const char *key,
                        const cfg_key *k, void *base)
{
    char q[48], list[160];
    int type = config_setting_type(m);
    if (type != CONFIG_TYPE_STRING)
        return cfg_fail(ctx, m, key, "expected a string, got %s", cfg_type_name(type));
    const char *s = config_setting_get_string(m);
    quote_text(s, q, sizeof q);
    if (k->type == CK_ENUM) {
        int i = choice_index(k->choices, s);
        if (i < 0) {
            list_choices(k->choices, 1, list, sizeof list);
            return cfg_fail(ctx, m, key, "must be one of %s (got \"%s\")", list, q);
        }
        if (k->flags & CK_LETTER)
            ((char *)base)[k->off] = s[0];
        else
            store_uint((char *)base + k->off, k->size, (unsigned)i);
        return 0;
    }
    if ((k->flags & CK_IDENT) && !cfg_is_ident(s))
        return cfg_fail(ctx, m, key,
                        "must be a name: a letter or _, then letters, digits or _ (got \"%s\")", q);
    if ((k->flags & CK_NONEMPTY) && !*s)
        return cfg_fail(ctx, m, key, "must not be empty");
    if (k->flags & CK_TEXT)
        for (const char *c = s; *c; c++)
            if ((unsigned char)*c < 0x20 || *c == 0x7f)
                return cfg_fail(ctx, m, key, "control character 0x%02x in \"%s\"",
                                (unsigned char)*c, q);
    if (k->flags & CK_IPV4) {
        struct in_addr a;
        if (inet_pton(AF_INET, s, &a) != 1)
            return cfg_fail(ctx, m, key, "expected an IPv4 address such as 127.0.0.1 (got \"%s\")",
                            q);
    }
    if (k->size && strlen(s) >= k->size)
        return cfg_fail(ctx, m, key, "too long: %zu characters (at most %zu)", strlen(s),
                        k->size - 1);
    if (k->size)
        memcpy((char *)base + k->off, s, strlen(s) + 1);
    return 0;
}

static int check_value(cfg_ctx *ctx, const config_setting_t *m, const char *key,
                       const cfg_key *k, void *base)
{
    int type = config_setting_type(m);
    switch (k->type) {
    case CK_FLOAT: return check_float(ctx, m, key, k, base);
    case CK_INT: return check_int(ctx, m, key, k, base);
    case CK_STRING:
    case CK_ENUM: return check_string(ctx, m, key, k, base);
    case CK_BOOL:
        if (type != CONFIG_TYPE_BOOL)
            return cfg_fail(ctx, m, key, "expected a bool (true or false), got %s",
                            cfg_type_name(type));
        if (k->size)
            store_uint((char *)base + k->off, k->size, (unsigned)config_setting_get_bool(m));
        return 0;
    case CK_GROUP:
    case CK_MAP:
        if (type != CONFIG_TYPE_GROUP)
            return cfg_fail(ctx, m, key, "expected a group { ... }, got %s", cfg_type_name(type));
        return 0;
    case CK_LIST:
        if (type != CONFIG_TYPE_LIST)
            return cfg_fail(ctx, m, key, "expected a list of groups ( { ... }, ... ), got %s",
                            cfg_type_name(type));
        return 0;
    case CK_ARRAY:
        if (type != CONFIG_TYPE_ARRAY && type != CONFIG_TYPE_LIST)
            return cfg_fail(ctx, m, key, "expected an array [ ... ], got %s", cfg_type_name(type));
        return 0;
    }
    return 0;
}

static void store_default(const cfg_key *k, void *base)
{
    char *p = (char *)base + k->off;
    switch (k->type) {
    case CK_FLOAT: memcpy(p, &k->def, sizeof k->def); break;
    case CK_INT:
    case CK_BOOL: store_uint(p, k->size, (unsigned long long)k->def); break;
    case CK_STRING: snprintf(p, k->size, "%s", k->def_text ? k->def_text : ""); break;
    case CK_ENUM:
        if (!k->def_text)
            break;
        if (k->flags & CK_LETTER)
            *p = k->def_text[0];
        else
            store_uint(p, k->size, (unsigned long long)choice_index(k->choices, k->def_text));
        break;
    default: break;
    }
}

int cfg_parse_keys(cfg_ctx *ctx, const config_setting_t *group, const char *path,
                   const cfg_key *const *keys, const cfg_bus *const *owner, size_t n,
                   const cfg_scope *sc, cfg_seen *seen)
{
    char key[160];
    int len = group ? config_setting_length(group) : 0;
    memset(seen, 0, sizeof *seen);
    seen->keys = keys;
    seen->n = n;
    /* in file order, so that the first error reported is the first in the file */
    for (int i = 0; i < len; i++) {
        const config_setting_t *m = config_setting_get_elem(group, (unsigned)i);
        const char *name = config_setting_name(m);
        join(key, sizeof key, path, name ? name : "?");
        size_t ki = 0;
        while (name && ki < n && strcmp(keys[ki]->name, name) != 0)
            ki++;
        if (!name || ki == n)
            return unknown_key(ctx, m, key, keys, owner, n, sc);
        const cfg_key *k = keys[ki];
        const cfg_bus *o = owner ? owner[ki] : NULL;
        if (!applicable(o, k, sc) && !sc->owner_unknown)
            return cfg_fail(ctx, m, key, "key not valid for %s link", sc->a_name);
        seen->s[ki] = m;
        if (check_value(ctx, m, key, k, o ? sc->bus_base : sc->base))
            return -1;
    }
    for (size_t ki = 0; ki < n; ki++) {
        const cfg_key *k = keys[ki];
        const cfg_bus *o = owner ? owner[ki] : NULL;
        if (seen->s[ki] || !applicable(o, k, sc))
            continue;
        if ((k->flags & CK_REQUIRED) && !(k->flags & CK_LATE)) {
            join(key, sizeof key, path, k->name);
            return cfg_fail(ctx, group, key, "missing required key");
        }
        if (!(k->flags & CK_DERIVED) && k->size)
            store_default(k, o ? sc->bus_base : sc->base);
    }
    return 0;
}

int cfg_parse_group(cfg_ctx *ctx, const config_setting_t *group, const char *path,
                    const cfg_table *t, void *base, cfg_seen *seen)
{
    const cfg_key *keys[CK_MAX_KEYS];
    const cfg_scope sc = {.bus_type = -1, .base = base};
    size_t n = t->n; /* a clamp cppcheck 2.10 reads right, unlike "x < C ? x : C" */
    if (n > CK_MAX_KEYS)
        n = CK_MAX_KEYS;
    for (size_t i = 0; i < n; i++)
        keys[i] = &t->keys[i];
    if (cfg_parse_keys(ctx, group, path, keys, NULL, n, &sc, seen))
        return -1;
    /* seen must not point at this frame's array: name lookups only */
    seen->keys = NULL;
    seen->n = 0;
    seen->table = t;
    return 0;
}

const config_setting_t *cfg_seen_key(const cfg_seen *seen, const char *name)
{
    if (seen->table) {
        int i = cfg_key_index(seen->table, name);
        return i < 0 ? NULL : seen->s[i];
    }
    for (size_t i = 0; i < seen->n; i++)
        if (strcmp(seen->keys[i]->name, name) == 0)
            return seen->s[i];
    return NULL;
}
