/*
 * modbus_poll.h - the Modbus client driver (drv_modbus in driver.h): one
 * instance per configured link, polling its coalesced plan every
 * poll_period from the link's own thread.  What the tests need beyond
 * drv_ops is here too.
 */
#ifndef FKFD_DRIVERS_MODBUS_H
#define FKFD_DRIVERS_MODBUS_H

#include <modbus/modbus.h>

#include "driver.h"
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

#endif
