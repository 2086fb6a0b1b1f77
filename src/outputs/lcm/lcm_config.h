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

/* The log a file:// URL writes, into path: LCM_FILE_NEW for mode=w
 * (liblcm truncates it: the daemon rotates an existing one aside
 * first), LCM_FILE_APPEND for mode=a; LCM_FILE_NONE for other
 * providers. */
enum { LCM_FILE_NONE = 0, LCM_FILE_NEW = 1, LCM_FILE_APPEND = 2 };
int lcm_file_target(const cfg_lcm *l, char *path, size_t size);

#endif
