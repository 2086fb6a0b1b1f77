/*
 * lcmplant.h - the small plant of the LCM unit tests: two states, four
 * sensors on two links (one of them at twice the block rate), biases, a
 * drift, a gain, a range, and one long sensor name; the lcm group given
 * by the test.
 */
#ifndef LCMPLANT_H
#define LCMPLANT_H

#include "config.h"

/* lcm_group: the text inside "lcm = { ... };".  Loaded by testplant's
 * tp_load: NULL (and the reason printed) if it does not load; the one
 * test plant, replaced by the next tp_load or lcmplant_config. */
const fkfd_config *lcmplant_config(const char *lcm_group);

/* A fresh folder under /tmp for a test's files (NULL: cannot). */
const char *lcmplant_tmpdir(void);

#endif
