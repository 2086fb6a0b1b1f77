/*
 * mbs_config.h - the modbus_server group of the configuration: where and
 * how fkfd serves its register map (mbs_config.c: the keys).
 */
#ifndef FKFD_MBS_CONFIG_H
#define FKFD_MBS_CONFIG_H

#include "cfg_schema.h"
#include "config.h"
#include "words.h"

#include <stdint.h>

typedef struct cfg_modbus_server {
    int enabled;
    char listen[CFG_NAME_MAX];
    uint16_t port;
    uint8_t unit_id;
    uint32_t max_clients;
    double idle_timeout;       /* s */
    enum word_order word_order;
} cfg_modbus_server;

extern const cfg_section mbs_section;

/* The group as parsed; NULL if the configuration's schema has none. */
const cfg_modbus_server *mbs_config_of(const fkfd_config *cfg);

#endif
