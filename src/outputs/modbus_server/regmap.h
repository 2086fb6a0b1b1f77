/*
 * regmap.h - the Modbus register map: one table, generated from the
 * configuration, that both the server (encoding) and --register-map
 * (CSV) use.  0-based PDU addresses; input registers (FC 4) mirrored as
 * holding registers (FC 3); 32-bit values in two registers in the
 * configured word order.
 *
 * Layout (map version 4):
 *   0   header: magic 0x464B ("FK"), map version, block counter, block
 *       time (UNIX s + ms), status, sizes, row counts, flags, chi2;
 *       blocks the core refused and this block's error; the Modbus
 *       server's own counters (live: as they are when the read is
 *       answered, regmap_encode_server); the number of links; samples
 *       late, dropped by full queues, over block capacity; wall-clock
 *       steps seen
 *   43  per state: value, sd (float32)
 *       per sensor: corrected, corrected sd, raw, bias, bias sd, drift,
 *       drift sd, gain, gain sd, w (float32), status, rows (uint16),
 *       reconciled, reconciled sd (float32)
 *       state covariance, upper triangle row by row (float32)
 *       per link: connected (uint16), requests, responses, timeouts,
 *       exceptions, bad data, reconnects, samples, dropped, skipped polls,
 *       exchanges, their mean and longest time in microseconds (uint32,
 *       as at the block's publication)
 *       per common factor (only a plant with them): value, sd (float32)
 *       trailer: block counter again (a read spanning header and trailer
 *       sees the same value: one block)
 * Version 3 added the header's last five fields and the link blocks;
 * every address of version 2 but the states' and after is the same.
 * Version 4 added the sensors' reconciled value and sd at the end of each
 * sensor's block (a sensor's block is 26 registers: the covariance and
 * the links move), status bit 32 (substituted) and header flag bit 4,
 * and the links' exchanges (their blocks are 6 registers longer; the
 * trailer moves); the header and a sensor's first 22 registers are as in
 * version 3.  A plant with common factors has their block before the
 * trailer (version 4 too: no other address moves).
 */
#ifndef FKFD_REGMAP_H
#define FKFD_REGMAP_H

#include "config.h"
#include "snapshot.h"
#include "stats.h"
#include "words.h"

#include <stdint.h>
#include <stdio.h>

#define REGMAP_MAGIC 0x464B
#define REGMAP_VERSION 4
#define REGMAP_HEADER_REGS 43
#define REGMAP_STATE_REGS 4
#define REGMAP_SENSOR_REGS 26
#define REGMAP_LINK_REGS 25
#define REGMAP_COMMON_REGS 4

enum rm_type { RM_U16 = 0, RM_U32, RM_F32 };

/* What an entry shows. */
enum rm_field {
    RM_MAGIC, RM_VERSION, RM_BLOCK, RM_TIME_S, RM_TIME_MS, RM_STATUS, RM_N_STATES,
    RM_N_SENSORS, RM_ROWS_USED, RM_ROWS_REJECTED, RM_ROWS_SKIPPED, RM_FLAGS, RM_CHI2,
    RM_BLOCK_ERRORS, RM_ERROR,
    RM_SRV_CLIENTS, RM_SRV_ACCEPTED, RM_SRV_REFUSED, RM_SRV_TIMED_OUT, RM_SRV_EVICTED,
    RM_SRV_BAD_FRAMES, RM_SRV_WRONG_UNIT, RM_SRV_EXCEPTIONS,
    RM_N_LINKS, RM_LATE, RM_DROPPED, RM_OVERFLOW, RM_CLOCK_STEPS,
    RM_STATE, RM_STATE_SD,
    RM_S_CORRECTED, RM_S_CORRECTED_SD, RM_S_RAW, RM_S_BIAS, RM_S_BIAS_SD, RM_S_DRIFT,
    RM_S_DRIFT_SD, RM_S_GAIN, RM_S_GAIN_SD, RM_S_W, RM_S_STATUS, RM_S_ROWS,
    RM_S_RECONCILED, RM_S_RECONCILED_SD,
    RM_COV,
    RM_L_CONNECTED, RM_L_REQUESTS, RM_L_RESPONSES, RM_L_TIMEOUTS, RM_L_EXCEPTIONS,
    RM_L_BAD_DATA, RM_L_RECONNECTS, RM_L_SAMPLES, RM_L_DROPPED, RM_L_SKIPPED,
    RM_L_EXCHANGES, RM_L_EXCHANGE_MEAN, RM_L_EXCHANGE_MAX,
    RM_TRAILER_BLOCK,
    RM_COMMON, RM_COMMON_SD
};

typedef struct rm_entry {
    uint16_t address;
    uint8_t registers;
    uint8_t type;              /* enum rm_type */
    uint8_t field;             /* enum rm_field */
    uint16_t index;            /* state, sensor, link or common factor index */
    uint16_t index2;           /* second state index (covariance) */
    char name[2 * CFG_NAME_MAX + 8];
    char unit[2 * CFG_UNIT_MAX + 2];
    const char *description;
} rm_entry;

typedef struct regmap {
    rm_entry *entries;
    uint32_t n_entries;
    uint32_t n_regs;
    uint32_t n_links;          /* the configuration's (the header's n_links) */
    enum word_order word_order;
} regmap;

/* Registers of the map of n states, k sensors and l links (and no
 * common factors: each adds REGMAP_COMMON_REGS before the trailer). */
uint64_t regmap_size(uint64_t n, uint64_t k, uint64_t l);
/* Build the map for cfg; returns -1 (and err) if it would exceed 65536. */
int regmap_build(regmap *map, const fkfd_config *cfg, char *err, size_t err_size);
void regmap_free(regmap *map);
/* Encode snap's values into regs, an image of n_regs registers (the
 * map's n_regs; an entry that does not fit in a smaller one is left out). */
void regmap_encode(const regmap *map, const fkfd_snapshot *snap, uint16_t *regs,
                   uint32_t n_regs);
/* The server's counters of the header (RM_SRV_*) that lie in [addr,
 * addr + count) into out (out[0] is register addr); other registers are
 * not touched.  regmap_encode leaves them 0. */
void regmap_encode_server(const regmap *map, const server_stats *st, uint32_t addr,
                          uint32_t count, uint16_t *out);
/* address,registers,type,name,unit,description */
void regmap_print_csv(const regmap *map, FILE *out);

#endif
