/*
 * check.h - `fkfd --check`: print what a valid configuration sets up.
 */
#ifndef FKFD_CHECK_H
#define FKFD_CHECK_H

#include "config.h"

/* 0, or -1 after printing why the plant cannot be served (the register
 * map would not fit) or cannot run here: its footprint beyond
 * memory_budget, unless allow_large; a block's estimation beyond half
 * the block period, unless allow_slow (both then warnings). */
int check_print(const fkfd_config *cfg, int allow_large, int allow_slow);

#endif
