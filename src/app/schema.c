/* schema.c - see schema.h */
#include "schema.h"

#include "bus.h"
#include "lcm/lcm_config.h"
#include "modbus_server/mbs_config.h"

/* in the order of the file's reference (conf/fkfd.conf, fkfd --keys) */
static const cfg_section *const sections[] = {&mbs_section, &lcm_section};

const cfg_schema *fkfd_schema(void)
{
    static const cfg_bus *buses[BUS_MAX];
    static cfg_schema schema;
    if (!schema.buses) {
        for (size_t i = 0; i < bus_count && i < BUS_MAX; i++)
            buses[i] = &bus_table[i]->config;
        schema = (cfg_schema){buses, bus_count, sections, sizeof sections / sizeof sections[0]};
    }
    return &schema;
}
