/*
 * schema.h - fkfd's configuration schema: every bus of drivers/bus.h and
 * the outputs' groups (modbus_server, lcm), for config_load.
 */
#ifndef FKFD_SCHEMA_H
#define FKFD_SCHEMA_H

#include "cfg_schema.h"

const cfg_schema *fkfd_schema(void);

#endif
