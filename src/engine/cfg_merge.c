/*
 * cfg_merge.c - the engine's tables completed by the schema: links[] and
 * sensors[] take every bus's keys beside the engine's (in cfg_key.order),
 * links[].type takes the buses' link types as its choices, and the top
 * level takes one group per output section.  The parser and `fkfd
 * --keys` both work from the result, so they cannot disagree.
 */
#include "cfg_ctx.h"

#include <stdio.h>
#include <string.h>

static int add_list(cfg_list_keys *l, const cfg_table *t, const cfg_bus *owner, char *err,
                    size_t err_size)
{
    for (size_t i = 0; i < t->n; i++) {
        if (l->n >= CK_MAX_KEYS) {
            snprintf(err, err_size, "configuration schema: more than %d keys in one list",
                     CK_MAX_KEYS);
            return -1;
        }
        /* insertion by order, after the keys of equal order: stable */
        size_t at = l->n;
        while (at > 0 && l->keys[at - 1]->order > t->keys[i].order)
            at--;
        memmove(&l->keys[at + 1], &l->keys[at], (l->n - at) * sizeof l->keys[0]);
        memmove(&l->owner[at + 1], &l->owner[at], (l->n - at) * sizeof l->owner[0]);
        l->keys[at] = &t->keys[i];
        l->owner[at] = owner;
        l->n++;
    }
    return 0;
}

/* "a, b or c" (last_sep " or ") of n texts, into buf */
static void join(char *buf, size_t size, const char *const *texts, size_t n, const char *sep,
                 const char *last_sep)
{
    size_t o = 0;
    buf[0] = 0;
    for (size_t i = 0; i < n && o < size; i++)
        o += (size_t)snprintf(buf + o, size - o, "%s%s",
                              i == 0 ? "" : i + 1 == n ? last_sep : sep, texts[i]);
}

static void replace(cfg_list_keys *l, const char *name, const cfg_key *with)
{
    for (size_t i = 0; i < l->n; i++)
        if (!l->owner[i] && strcmp(l->keys[i]->name, name) == 0)
            l->keys[i] = with;
}

int cfg_merge(cfg_merged *m, const cfg_schema *schema, char *err, size_t err_size)
{
    const char *texts[CFG_MAX_LINK_TYPES];
    size_t nt = 0, o = 0;

    memset(m, 0, sizeof *m);
    m->schema = schema;
    if (add_list(&m->links, &cfg_link_table, NULL, err, err_size) ||
        add_list(&m->sensors, &cfg_sensor_table, NULL, err, err_size))
        return -1;
    for (size_t b = 0; b < schema->n_buses; b++) {
        const cfg_bus *bus = schema->buses[b];
        if (bus->link_size > CFG_BUS_LINK_MAX || bus->sensor_size > CFG_BUS_SENSOR_MAX) {
            snprintf(err, err_size, "configuration schema: a bus needs %zu + %zu bytes (room: %d "
                     "+ %d)", bus->link_size, bus->sensor_size, CFG_BUS_LINK_MAX,
                     CFG_BUS_SENSOR_MAX);
            return -1;
        }
        if (add_list(&m->links, &bus->link_keys, bus, err, err_size) ||
            add_list(&m->sensors, &bus->sensor_keys, bus, err, err_size))
            return -1;
        for (size_t t = 0; t < bus->n_types; t++) {
            if (m->n_link_types >= CFG_MAX_LINK_TYPES) {
                snprintf(err, err_size, "configuration schema: more than %d link types",
                         CFG_MAX_LINK_TYPES);
                return -1;
            }
            m->link_types[m->n_link_types].bus = bus;
            m->link_types[m->n_link_types].bus_type = (uint32_t)t;
            o += (size_t)snprintf(m->type_choices + o, o < sizeof m->type_choices
                                  ? sizeof m->type_choices - o : 0, "%s%s",
                                  m->n_link_types ? "|" : "", bus->types[t].name);
            texts[m->n_link_types++] = bus->types[t].desc;
        }
    }
    /* links[].type: one of the buses' link types */
    join(m->type_desc, sizeof m->type_desc, texts, m->n_link_types, ", ", " or ");
    m->type_key = cfg_link_table.keys[cfg_key_index(&cfg_link_table, "type")];
    m->type_key.choices = m->type_choices;
    m->type_key.desc = m->type_desc;
    replace(&m->links, "type", &m->type_key);

    /* sensors[].stale_after: with what each bus says of its default */
    m->stale_key = cfg_sensor_table.keys[cfg_key_index(&cfg_sensor_table, "stale_after")];
    o = (size_t)snprintf(m->stale_desc, sizeof m->stale_desc, "%s", m->stale_key.desc);
    for (size_t b = 0; b < schema->n_buses; b++)
        if (schema->buses[b]->stale_note)
            texts[nt++] = schema->buses[b]->stale_note;
    if (nt) {
        char notes[192];
        join(notes, sizeof notes, texts, nt, "; ", "; ");
        snprintf(m->stale_desc + o, sizeof m->stale_desc - o, " (%s)", notes);
    }
    m->stale_key.desc = m->stale_desc;
    replace(&m->sensors, "stale_after", &m->stale_key);

    /* the top level: the engine's keys (links described by the buses),
     * then the outputs' groups */
    nt = 0;
    for (size_t b = 0; b < schema->n_buses && nt < CFG_MAX_LINK_TYPES; b++)
        texts[nt++] = schema->buses[b]->links_desc;
    join(m->links_desc, sizeof m->links_desc, texts, nt, ", ", " and ");
    if (cfg_top_table.n + schema->n_sections > sizeof m->top / sizeof m->top[0] ||
        schema->n_sections > CFG_MAX_SECTIONS) {
        snprintf(err, err_size, "configuration schema: too many sections");
        return -1;
    }
    for (size_t i = 0; i < cfg_top_table.n; i++) {
        m->top[m->n_top] = cfg_top_table.keys[i];
        if (strcmp(m->top[m->n_top].name, "links") == 0)
            m->top[m->n_top].desc = m->links_desc;
        m->n_top++;
    }
    for (size_t i = 0; i < schema->n_sections; i++) {
        const cfg_section *sec = schema->sections[i];
        if (sec->size > CFG_SECTION_MAX) {
            snprintf(err, err_size, "configuration schema: section %s needs %zu bytes (room: %d)",
                     sec->name, sec->size, CFG_SECTION_MAX);
            return -1;
        }
        m->top[m->n_top++] = (cfg_key){.name = sec->name, .type = CK_GROUP, .sub = &sec->keys,
                                       .desc = sec->desc};
    }
    return 0;
}
