/* mbs_config.c - the modbus_server group's keys (cfg_keys.h) */
#include "mbs_config.h"

#include <stdbool.h>

static const cfg_key modbus_keys[] = {
    KEY_BOOL("enabled", true, 0, CK_AT(cfg_modbus_server, enabled),
             "serve the results as Modbus registers"),
    KEY_STRING("listen", "127.0.0.1", CK_IPV4, CK_AT(cfg_modbus_server, listen),
               "IPv4 address to listen on (0.0.0.0: all)"),
    KEY_INT("port", 1502, 1, 65535, 0, CK_AT(cfg_modbus_server, port), "TCP port"),
    KEY_INT("unit_id", 1, 0, 247, 0, CK_AT(cfg_modbus_server, unit_id), "unit id it answers to"),
    KEY_INT("max_clients", 16, 1, 1000, 0, CK_AT(cfg_modbus_server, max_clients),
            "most simultaneous client connections"),
    KEY_FLOAT("idle_timeout", 60, 0.1, 86400, 0, CK_AT(cfg_modbus_server, idle_timeout),
              "seconds before an idle client is dropped"),
    KEY_ENUM("word_order", "ABCD", "ABCD|CDAB|BADC|DCBA", 0, CK_AT(cfg_modbus_server, word_order),
             "word order of the served 32-bit values"),
};

const cfg_section mbs_section = {
    .name = "modbus_server",
    .desc = "the Modbus TCP server that publishes the results",
    .keys = CK_TABLE(modbus_keys),
    .size = sizeof(cfg_modbus_server),
};

const cfg_modbus_server *mbs_config_of(const fkfd_config *cfg)
{
    return config_section(cfg, &mbs_section);
}
