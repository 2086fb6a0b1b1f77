/*
 * can_conf.h - the CAN bus's part of a link and of a sensor, as its keys
 * (can_bus.c) and hooks (can_conf.c) store them in cfg_link.bus_data and
 * cfg_sensor.bus_data.  Read them through can_link_of / can_sensor_of.
 */
#ifndef FKFD_CAN_CONF_H
#define FKFD_CAN_CONF_H

#include "cfg_schema.h"
#include "config.h"

#include <stdint.h>

#define CAN_IFNAME_MAX 16      /* IFNAMSIZ */

/* Bit numbering of a CAN signal, as in DBC files: intel is little-endian
 * (start = least significant bit), motorola big-endian (start = most
 * significant bit, in DBC's sawtooth numbering). */
enum can_byte_order { CAN_INTEL = 0, CAN_MOTOROLA = 1 };

/* The multiplexor of a multiplexed CAN signal: the signal is in a frame
 * only when the multiplexor field holds value. */
typedef struct can_mux_cfg {
    uint16_t start_bit;
    uint8_t length;
    uint8_t byte_order;        /* enum can_byte_order */
    uint32_t value;
} can_mux_cfg;

typedef struct can_link_cfg {
    char interface[CAN_IFNAME_MAX]; /* network interface, e.g. vcan0 */
    int fd;                    /* accept CAN FD frames */
    char dbc[CFG_PATH_MAX];    /* DBC file, resolved against the config's
                                  folder; "" if none */
} can_link_cfg;

/* From the DBC when message/signal are set. */
typedef struct can_sensor_cfg {
    uint32_t can_id;
    int extended;              /* 29-bit id */
    uint16_t start_bit;        /* DBC numbering, see can_byte_order */
    uint8_t length;            /* bits, 1..64 */
    uint8_t byte_order;        /* enum can_byte_order */
    int is_signed;
    int has_mux;
    can_mux_cfg mux;
    char message[CFG_NAME_MAX], signal[CFG_NAME_MAX]; /* DBC names, "" if none */
    double period;             /* s, expected message period */
} can_sensor_cfg;

static inline const can_link_cfg *can_link_of(const cfg_link *l)
{
    return (const can_link_cfg *)(const void *)l->bus_data;
}

static inline const can_sensor_cfg *can_sensor_of(const cfg_sensor *s)
{
    return (const can_sensor_cfg *)(const void *)s->bus_data;
}

static inline can_link_cfg *can_link_edit(cfg_link *l)
{
    return (can_link_cfg *)(void *)l->bus_data;
}

static inline can_sensor_cfg *can_sensor_edit(cfg_sensor *s)
{
    return (can_sensor_cfg *)(void *)s->bus_data;
}

/* can_conf.c: what the tables cannot say (cfg_bus's hooks) */
extern const cfg_table can_mux_table;
int can_parse_link(cfg_ctx *ctx, cfg_link *l, const cfg_seen *seen, const char *path);
int can_parse_sensor(cfg_ctx *ctx, cfg_sensor *s, const config_setting_t *e,
                     const cfg_seen *seen, const char *path);
void can_load_end(cfg_ctx *ctx);

#endif
