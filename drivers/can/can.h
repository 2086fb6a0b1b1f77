/*
 * can.h - the SocketCAN driver (bus_can's hooks, bus.h): one instance and
 * thread per CAN link, listening on a CAN_RAW socket bound to the link's
 * interface and turning every configured signal of a matching frame into
 * a sample.  How its counters read (stats.h's link_stats):
 *   requests   frames received (data and error frames)
 *   responses  data frames that gave at least one sample
 *   exceptions error frames (bus-off, controller problems, restarts)
 *   bad_data   frames too short for a configured signal or multiplexor,
 *              or of an unexpected size
 *   reconnects re-binds after the interface went down or away
 *   dropped    samples the sink refused, plus frames the kernel dropped
 *              from the socket's receive queue (SO_RXQ_OVFL)
 *   connected  1 while bound to an interface that is up and not bus-off
 */
#ifndef FKFD_DRIVERS_CAN_H
#define FKFD_DRIVERS_CAN_H

#include "bus.h"
#include "can_conf.h"
#include "clock.h"

/* the longest the driver sleeps or waits in poll() between looks at the
 * stop flag: the daemon's one slice */
#define CAN_SLICE_MS (CLOCK_SLICE_NS / 1000000)
/* first wait before re-binding a lost interface; doubles up to the
 * link's reconnect_max */
#define CAN_BACKOFF_MIN_MS 50

/* The bus table's hooks (bus.h says what each does). */
void *can_init(const cfg_link *link, const cfg_sensor *const *sensors, uint32_t n, fkfd_sink sink,
               char *err, size_t err_size);
void can_run(void *inst, const atomic_int *stop);
void can_fini(void *inst);
void can_counters(void *inst, link_stats *out);

/* The bus table's entry (can_bus.c). */
extern const fkfd_bus bus_can;

#endif
