/*
 * status.h - `fkfd -c FILE --status [HOST:PORT]`: read a running fkfd's
 * register map over Modbus TCP and print it as a table a person can read.
 *
 * Where each value is comes from the same table the server encodes
 * through (regmap_build of the same configuration), so the reader cannot
 * drift from the map.  The client is a tiny MBAP client of its own over a
 * blocking TCP socket, every wait bounded by a timeout (no libmodbus: that
 * is the drivers' library).  It reads the map with FC 4 (input registers):
 * the header first, checked (magic, version, the map's size against this
 * configuration's), then the rest in requests of at most 125 registers.
 * The reads are one block only when the header's block counter equals the
 * trailer's; otherwise a block was published in between and the whole map
 * is read again, at most MBS_STATUS_TRIES times.
 *
 * Every error names the peer and what happened, e.g.
 *   127.0.0.1:1502: connection refused
 *   127.0.0.1:1502: exception 6 (server busy: no block estimated yet)
 *   127.0.0.1:1502: not an fkfd map (magic 0x1234)
 */
#ifndef FKFD_MBS_STATUS_H
#define FKFD_MBS_STATUS_H

#include "config.h"
#include "regmap.h"

#include <stdint.h>
#include <stdio.h>

/* Reads of the whole map before giving up on a consistent block. */
#define MBS_STATUS_TRIES 5
/* Seconds each step (connect, one reply) may take. */
#define MBS_STATUS_TIMEOUT 2.0

/* mbs_status_run's answers (main maps them to exit statuses). */
enum {
    MBS_STATUS_OK = 0,
    MBS_STATUS_BAD_ADDRESS = 1, /* HOST:PORT malformed or not resolvable */
    MBS_STATUS_NO_MAP = 2,      /* the configuration gives no map to read */
    MBS_STATUS_FAILED = 3       /* the peer could not be read (err says why) */
};

typedef struct mbs_status_sensor {
    double corrected, corrected_sd, raw, bias, bias_sd, drift, drift_sd, gain, gain_sd, w;
    double reconciled, reconciled_sd;
    uint32_t status, rows;     /* SENSOR_* bits (snapshot.h), rows this block */
} mbs_status_sensor;

/* One link's counters as the block's publication saw them. */
typedef struct mbs_status_link {
    uint32_t connected, requests, responses, timeouts, exceptions, bad_data, reconnects;
    uint32_t samples, dropped, skipped;
    uint32_t exchanges, exchange_mean_us, exchange_max_us;
} mbs_status_link;

/* One block of the map, decoded (float32 values as doubles). */
typedef struct mbs_status {
    char peer[320];            /* HOST:PORT as read */
    uint32_t magic, version, block, time_s, time_ms, status;
    uint32_t n_states, n_sensors, rows_used, rows_rejected, rows_skipped, flags;
    double chi2;
    uint32_t block_errors, error;  /* blocks the core refused; this one's error, negated */
    /* the server's counters (live when the header was read) */
    uint32_t srv_clients, srv_accepted, srv_refused, srv_timed_out, srv_evicted;
    uint32_t srv_bad_frames, srv_wrong_unit, srv_exceptions;
    uint32_t n_links, late, dropped, overflow, clock_steps;
    uint32_t trailer_block;
    unsigned reads;            /* reads of the whole map it took (1: no retry) */
    double state[CFG_MAX_STATES], state_sd[CFG_MAX_STATES];
    double common[CFG_MAX_COMMON], common_sd[CFG_MAX_COMMON]; /* common factors */
    mbs_status_sensor sensors[CFG_MAX_SENSORS];
    mbs_status_link links[CFG_MAX_LINKS];
} mbs_status;

/* HOST:PORT, HOST or :PORT into host and port; what is missing comes from
 * the configuration's modbus_server (listen, port; a listen address of
 * "" or 0.0.0.0 is read on 127.0.0.1).  arg NULL: all of it from the
 * configuration, which must then have the server enabled.  Returns
 * MBS_STATUS_OK, or MBS_STATUS_BAD_ADDRESS / MBS_STATUS_NO_MAP with err. */
int mbs_status_address(const fkfd_config *cfg, const char *arg, char *host, size_t host_size,
                       uint16_t *port, char *err, size_t err_size);

/* Read one consistent block of map (built by regmap_build from cfg) from
 * the fkfd on host:port, unit id cfg's modbus_server.unit_id, each step
 * within timeout_s seconds.  0, or -1 with "HOST:PORT: what" in err. */
int mbs_status_read(const fkfd_config *cfg, const regmap *map, const char *host, uint16_t port,
                    double timeout_s, mbs_status *out, char *err, size_t err_size);

/* The table: block, time (UTC), status in words (a block not estimated
 * with the core's reason), rows, blocks not estimated, the server's
 * counters, samples lost; per link up or DOWN with its counters; per state value and
 * sd; per sensor corrected value, offset (bias now), drift and gain (where
 * configured) with their sd, Baarda w, status bits in words; units from
 * cfg.  now_s: the wall-clock time the block's age is taken against (0:
 * no age). */
void mbs_status_print(const fkfd_config *cfg, const mbs_status *st, double now_s, FILE *out);

/* Block status and sensor status bits in words ("forecast only"; "stale,
 * no data"; "ok" for no bit), into buf. */
const char *mbs_status_block_words(uint32_t status);
const char *mbs_status_sensor_words(uint32_t bits, char *buf, size_t size);

/* All of --status: the address (arg as mbs_status_address takes it), the
 * map from cfg, one read, the table on out.  MBS_STATUS_* with err. */
int mbs_status_run(const fkfd_config *cfg, const char *arg, FILE *out, char *err,
                   size_t err_size);

#endif
