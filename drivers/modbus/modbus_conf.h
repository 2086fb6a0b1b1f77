/*
 * modbus_conf.h - the Modbus bus's part of a link and of a sensor, as its
 * keys (modbus_bus.c) store them in cfg_link.bus_data and
 * cfg_sensor.bus_data.  Read them through mb_link_of / mb_sensor_of only.
 */
#ifndef FKFD_MODBUS_CONF_H
#define FKFD_MODBUS_CONF_H

#include "config.h"
#include "words.h"

#include <stdint.h>

/* The link types of this bus, in its cfg_bus.types order. */
enum mb_link_type { MB_TCP = 0, MB_RTU = 1 };

/* How a value sits in Modbus registers. */
enum mb_reg_type { MB_UINT16 = 0, MB_INT16, MB_UINT32, MB_INT32, MB_FLOAT32 };

typedef struct mb_link_cfg {
    char host[CFG_NAME_MAX];   /* tcp */
    uint16_t port;
    char device[CFG_PATH_MAX]; /* rtu */
    uint32_t baud;
    char parity;               /* 'N', 'E', 'O' */
    uint8_t data_bits, stop_bits;
    uint8_t unit_id;
    double poll_period;        /* s */
    double timeout;            /* s, response timeout */
    double latency;            /* s, subtracted from a sample's stamp */
    uint32_t max_gap;          /* registers a coalesced read may skip */
} mb_link_cfg;

typedef struct mb_sensor_cfg {
    uint8_t unit_id;           /* defaults to the link's */
    uint8_t function;          /* 3 holding, 4 input */
    uint16_t address;          /* 0-based PDU address */
    enum mb_reg_type type;
    enum word_order word_order;
} mb_sensor_cfg;

static inline const mb_link_cfg *mb_link_of(const cfg_link *l)
{
    return (const mb_link_cfg *)(const void *)l->bus_data;
}

static inline const mb_sensor_cfg *mb_sensor_of(const cfg_sensor *s)
{
    return (const mb_sensor_cfg *)(const void *)s->bus_data;
}

/* For the bus's parse hooks, which fill these parts (and tests that
 * edit a parsed plant). */
static inline mb_link_cfg *mb_link_edit(cfg_link *l)
{
    return (mb_link_cfg *)(void *)l->bus_data;
}

static inline mb_sensor_cfg *mb_sensor_edit(cfg_sensor *s)
{
    return (mb_sensor_cfg *)(void *)s->bus_data;
}

/* "uint16", ...; "?" outside the enum. */
const char *mb_reg_type_name(enum mb_reg_type t);

#endif
