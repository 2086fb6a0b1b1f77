/*
 * testplant.h - the one builder of the unit tests' plants: a
 * configuration text through the real parser and fkfd's schema, as fkfd
 * reads its file, rather than structs filled in by hand (which drift
 * from what the parser makes: defaults, derived keys, bus parts).
 */
#ifndef TESTPLANT_H
#define TESTPLANT_H

#include "config.h"
#include "sample.h"

#include <stddef.h>
#include <stdint.h>

struct fkfd_bus;

/* The plant of a printf-style configuration text, named "testplant.conf"
 * in messages.  One static configuration (about 1 MB) shared by all
 * callers: each call replaces the previous plant.  NULL after printing
 * the parser's message. */
fkfd_config *tp_load(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
/* A plant text written piece by piece (cases that make their plant
 * from a table): tp_begin, any number of tp_put, then tp_end loads it as
 * tp_load does.  The text may be of any length. */
void tp_begin(void);
void tp_put(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
fkfd_config *tp_end(void);

/* The same from a file (relative paths in it: to its folder). */
fkfd_config *tp_load_file(const char *path);

/* The bus of a link, and an instance of its driver made as the daemon
 * makes it (the link's own sensors).  NULL with err on failure. */
const struct fkfd_bus *tp_bus(const fkfd_config *cfg, uint32_t link);
void *tp_link_init(const fkfd_config *cfg, uint32_t link, fkfd_sink sink, char *err,
                   size_t err_size);

#endif
