/*
 * state_show.h - `fkfd --state`: print what a state file holds.
 */
#ifndef FKFD_STATE_SHOW_H
#define FKFD_STATE_SHOW_H

#include "config.h"

/* path NULL: the configuration's state folder's fkfd.state.  0, or -1
 * after printing why the file cannot be used. */
int state_show(const fkfd_config *cfg, const char *path);

#endif
