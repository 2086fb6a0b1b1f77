/*
 * bus.c - the table of buses (chrony's refclock.c: name to driver).  A
 * new bus is one line here and a folder of its own.
 */
#include "bus.h"

extern const fkfd_bus bus_modbus; /* drivers/modbus/modbus_bus.c */
extern const fkfd_bus bus_can;    /* drivers/can/can_bus.c */

const fkfd_bus *const bus_table[] = {
    &bus_modbus,
    &bus_can,
};
const size_t bus_count = sizeof bus_table / sizeof bus_table[0];

const fkfd_bus *bus_of(const cfg_link *link)
{
    for (size_t i = 0; i < bus_count; i++)
        if (&bus_table[i]->config == link->bus)
            return bus_table[i];
    return NULL;
}

uint32_t bus_link_sensors(const fkfd_config *cfg, uint32_t link, const cfg_sensor **out)
{
    uint32_t n = 0;
    for (uint32_t i = 0; i < cfg->n_sensors; i++)
        if (cfg->sensors[i].link == link)
            out[n++] = &cfg->sensors[i];
    return n;
}
