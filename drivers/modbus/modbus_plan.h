/*
 * modbus_plan.h - the reads one Modbus link makes every poll: its sensors
 * grouped by (unit id, function), sorted by address and merged into
 * requests of at most MB_MAX_READ registers wherever the registers skipped
 * between neighbours are no more than the link's max_gap.  Built once at
 * init; the poll loop only walks it.
 */
#ifndef FKFD_MODBUS_PLAN_H
#define FKFD_MODBUS_PLAN_H

#include "config.h"
#include "modbus_decode.h"

#include <stddef.h>
#include <stdint.h>

/* Modbus' own limit for FC 3 and FC 4 (MODBUS_MAX_READ_REGISTERS). */
#define MB_MAX_READ 125

/* One sensor inside a request. */
typedef struct mb_item {
    uint32_t sensor;   /* the sample's sensor: its index in the configuration */
    uint16_t offset;   /* first register, relative to the request's address */
    uint16_t pad;
    mbd_format format;
} mb_item;

typedef struct mb_request {
    uint8_t unit_id;
    uint8_t function;  /* 3 or 4 */
    uint16_t address;
    uint16_t count;    /* 1 .. MB_MAX_READ */
    uint16_t pad;
    uint32_t first;    /* its items: plan->items[first .. first + n_items) */
    uint32_t n_items;
} mb_request;

typedef struct mb_plan {
    uint32_t n_requests, n_items;
    mb_request *requests;
    mb_item *items;
} mb_plan;

/* Plan the link's n sensors.  Returns 0, or -1 with a reason in err (a
 * sensor with a function other than 3/4, an unknown type, or registers
 * past 65535).  A link without sensors gives an empty plan. */
int mb_plan_build(mb_plan *plan, const cfg_link *link, const cfg_sensor *const *sensors,
                  uint32_t n, char *err, size_t err_size);
void mb_plan_free(mb_plan *plan);

#endif
