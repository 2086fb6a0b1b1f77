/*
 * modbus_poll.h - the Modbus client driver (bus_modbus's init / run /
 * fini / counters, bus.h): one instance per configured link, polling its
 * coalesced plan every poll_period from the link's own thread.  What the
 * tests need beyond the bus table is here too.
 */
#ifndef FKFD_DRIVERS_MODBUS_H
#define FKFD_DRIVERS_MODBUS_H

#include <modbus/modbus.h>

#include "bus.h"
#include "modbus_conf.h"
#include "modbus_decode.h"
#include "modbus_plan.h"

#include <stdint.h>

/* On TCP, this many timeouts in a row, with no good reply or exception in
 * between, mean a dead connection: close and reconnect. */
#define MB_TCP_TIMEOUTS_RECONNECT 3

/* What a failed libmodbus call means to the poll loop. */
enum mb_error_class {
    MB_ERR_TIMEOUT = 0,  /* ETIMEDOUT: count, flush, go on */
    MB_ERR_EXCEPTION,    /* a Modbus exception reply: count, go on */
    MB_ERR_BAD_DATA,     /* CRC, wrong unit id, malformed reply: count, flush */
    MB_ERR_CONNECTION    /* anything else: close and reconnect */
};

enum mb_error_class mb_classify(int errnum);

/* The bus table's hooks (bus.h says what each does). */
void *mb_init(const cfg_link *link, const cfg_sensor *const *sensors, uint32_t n, fkfd_sink sink,
              char *err, size_t err_size);
void mb_run(void *inst, const atomic_int *stop);
void mb_fini(void *inst);
void mb_wake(void *inst);
void mb_counters(void *inst, link_stats *out);

/* The bus table's entry (modbus_bus.c). */
extern const fkfd_bus bus_modbus;

#endif
