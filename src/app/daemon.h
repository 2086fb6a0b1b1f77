/*
 * daemon.h - fkfd running live, in the foreground, until SIGTERM/SIGINT.
 */
#ifndef FKFD_DAEMON_H
#define FKFD_DAEMON_H

#include "config.h"

#include <stddef.h>

/* record_path: also write the estimated samples there (NULL: no).
 * allow_large: a reloaded configuration beyond memory_budget is taken
 * with a warning (footprint.h; main.c checks the first one).  Returns 0
 * after a clean stop, -1 with err if start-up failed. */
int daemon_run(const fkfd_config *cfg, const char *record_path, int allow_large, char *err,
               size_t err_size);

#endif
