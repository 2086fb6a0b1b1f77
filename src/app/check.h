/*
 * check.h - `fkfd --check`: print what a valid configuration sets up.
 */
#ifndef FKFD_CHECK_H
#define FKFD_CHECK_H

#include "config.h"

/* 0, or -1 after printing why the plant cannot be served (the register
 * map would not fit). */
int check_print(const fkfd_config *cfg);

#endif
