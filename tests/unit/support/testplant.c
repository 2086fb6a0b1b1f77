/* testplant.c - see testplant.h */
#include "testplant.h"

#include "bus.h"
#include "schema.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

static fkfd_config plant; /* about 1 MB: not on the stack */

fkfd_config *tp_load(const char *fmt, ...)
{
    static char text[65536];
    char err[CFG_ERROR_MAX];
    va_list ap;
    va_start(ap, fmt);
    int n = vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    if (n < 0 || (size_t)n >= sizeof text) {
        printf("    testplant: text longer than %zu bytes\n", sizeof text);
        return NULL;
    }
    if (config_load_string(&plant, fkfd_schema(), text, "testplant.conf", err, sizeof err)) {
        printf("    testplant: %s\n", err);
        return NULL;
    }
    return &plant;
}

static char *piece_text;
static size_t piece_len, piece_cap;

void tp_begin(void)
{
    piece_len = 0;
}

void tp_put(const char *fmt, ...)
{
    for (;;) {
        va_list ap;
        va_start(ap, fmt);
        int n = vsnprintf(piece_text + piece_len, piece_cap - piece_len, fmt, ap);
        va_end(ap);
        if (n < 0)
            abort(); /* the test's own bug, not input */
        if ((size_t)n < piece_cap - piece_len) {
            piece_len += (size_t)n;
            return;
        }
        size_t cap = 2 * (piece_cap + (size_t)n + 1);
        char *t = realloc(piece_text, cap);
        if (!t)
            abort();
        piece_text = t;
        piece_cap = cap;
    }
}

fkfd_config *tp_end(void)
{
    char err[CFG_ERROR_MAX];
    if (config_load_string(&plant, fkfd_schema(), piece_len ? piece_text : "", "testplant.conf",
                           err, sizeof err)) {
        printf("    testplant: %s\n", err);
        return NULL;
    }
    return &plant;
}

fkfd_config *tp_load_file(const char *path)
{
    char err[CFG_ERROR_MAX];
    if (config_load(&plant, fkfd_schema(), path, err, sizeof err)) {
        printf("    testplant: %s\n", err);
        return NULL;
    }
    return &plant;
}

const fkfd_bus *tp_bus(const fkfd_config *cfg, uint32_t link)
{
    return link < cfg->n_links ? bus_of(&cfg->links[link]) : NULL;
}

void *tp_link_init(const fkfd_config *cfg, uint32_t link, fkfd_sink sink, char *err,
                   size_t err_size)
{
    const fkfd_bus *bus = tp_bus(cfg, link);
    const cfg_sensor **sensors = calloc(cfg->n_sensors + 1, sizeof *sensors);
    if (!bus || !sensors) {
        snprintf(err, err_size, "testplant: no link %u, or out of memory", (unsigned)link);
        free(sensors);
        return NULL;
    }
    uint32_t n = bus_link_sensors(cfg, link, sensors);
    void *inst = bus->init(&cfg->links[link], sensors, n, sink, err, err_size);
    free(sensors);
    return inst;
}
