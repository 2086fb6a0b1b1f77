/*
 * lcm_config.h - the lcm group of the configuration (lcm_config.c: its
 * keys and the URL policy): fkfd sends nothing beyond this host unless
 * the user asks for it with a ttl.
 */
#ifndef FKFD_LCM_CONFIG_H
#define FKFD_LCM_CONFIG_H

#include "cfg_schema.h"
#include "config.h"

#include <stdint.h>

typedef struct cfg_lcm {
    int enabled;
    char url[CFG_PATH_MAX];    /* udpm://, file://...?mode=w|a, memq:// */
    char estimate_channel[CFG_NAME_MAX];
    char health_channel[CFG_NAME_MAX];
    char samples_channel[CFG_NAME_MAX];
    int publish_samples;
    uint32_t queue_blocks;     /* blocks the publisher may lag behind */
} cfg_lcm;

extern const cfg_section lcm_section;

/* The group as parsed; NULL if the configuration's schema has no lcm. */
const cfg_lcm *lcm_config_of(const fkfd_config *cfg);

#endif
