/*
 * statefile.h - what fkfd learnt, on disk: the core's checkpoint, the
 * drift time base, the block counter, the wall-clock time of saving, the
 * fingerprint of the model the checkpoint belongs to, and per state and
 * per sensor what a changed configuration can still use (the values and
 * covariances by name).
 *
 * Format (native byte order, like the core's checkpoint: a state file
 * moves between runs on one machine, not across architectures):
 *
 *   sf_header | n_states x sf_state_rec | n_sensors x sf_sensor_rec |
 *   core checkpoint (core_size bytes) | u64 FNV-1a of everything before
 *
 * Written as DIR/fkfd.state through a temporary file, fsync, rename and
 * an fsync of the folder; the one it replaces becomes DIR/fkfd.state.prev,
 * so a newest file that is damaged falls back to the previous good one.
 */
#ifndef FKFD_STATEFILE_H
#define FKFD_STATEFILE_H

#include "config.h"

#include <stddef.h>
#include <stdint.h>

#define SF_VERSION 1
#define SF_NAME "fkfd.state"
#define SF_PREV_NAME "fkfd.state.prev"
/* A state file is the core's checkpoint plus a few KiB: nothing sane is
 * bigger than this, and a bigger file is not read into memory. */
#define SF_MAX_FILE ((size_t)16 << 30)

/* A sensor's calibration terms, as bits. */
enum { SF_BIAS = 1, SF_DRIFT = 2, SF_GAIN = 4 };

typedef struct sf_header {
    char magic[8];             /* "FKFDSTAT" */
    uint32_t version;
    uint32_t header_size;      /* sizeof(sf_header) */
    uint64_t total_size;       /* of the whole file, checksum included */
    uint64_t model_fp;         /* sf_model_fingerprint of the saving config */
    int64_t saved_wall_ns;     /* CLOCK_REALTIME when it was saved */
    double drift_time;         /* the drift terms' time then: s since the first start */
    double block_period;       /* s */
    uint64_t blocks;           /* blocks estimated since the first start */
    uint32_t n_states, n_sensors;
    uint64_t core_size;
} sf_header;

typedef struct sf_state_rec {
    char name[CFG_NAME_MAX];
    double value, sd;
} sf_state_rec;

typedef struct sf_sensor_rec {
    char name[CFG_NAME_MAX];
    uint64_t identity;         /* sf_sensor_identity: what it measures and its terms */
    uint32_t terms;            /* SF_BIAS | SF_DRIFT | SF_GAIN */
    uint32_t carried;          /* of those bits, the terms whose prior was carried
                                  over (else the configured one: retunable) */
    double c[3];               /* bias, drift, gain; 0 where absent */
    double cov[3][3];          /* their covariance */
    /* the prior the saving run had (its configured one, or one carried
     * over from an earlier run): the checkpoint's information is on top
     * of it, so an exact restore needs it again */
    double prior[3], prior_sd[3];
} sf_sensor_rec;

/* A state file in memory, checked (sf_parse) or to be written (sf_layout). */
typedef struct sf_image {
    sf_header *h;
    sf_state_rec *states;
    sf_sensor_rec *sensors;
    void *core;
    uint64_t *checksum;
} sf_image;

/* Bytes of a state file for n states, k sensors and a core checkpoint. */
size_t sf_size(uint32_t n, uint32_t k, size_t core_size);
/* Point img into buf (sf_size bytes) and fill the header's sizes. */
void sf_layout(void *buf, uint32_t n, uint32_t k, size_t core_size, sf_image *img);
/* Seal a filled image: magic, version, checksum. */
void sf_seal(const sf_image *img);
/* Check buf (len bytes) and point img into it.  0, or -1 with the reason
 * in err ("truncated: 100 of 4200 bytes", "checksum mismatch", ...). */
int sf_parse(void *buf, size_t len, sf_image *img, char *err, size_t err_size);

/* What the core's checkpoint depends on in the configuration (states,
 * dynamics, every sensor's identity and calibration columns, the window
 * or forgetting, with forgetting readmit_blocks): equal fingerprints
 * restore the checkpoint exactly. */
uint64_t sf_model_fingerprint(const fkfd_config *cfg);
/* A sensor is the same sensor after a configuration change when its name,
 * what it measures (states by name, coefficients) and its terms are. */
uint64_t sf_sensor_identity(const fkfd_config *cfg, const cfg_sensor *s);
uint32_t sf_terms_of(const cfg_sensor *s);

/* Write len bytes as DIR/fkfd.state: temporary file, fsync, rename, fsync
 * of DIR.  keep_current: the file it replaces is good and becomes
 * DIR/fkfd.state.prev; 0: it is not (damaged) and .prev stays as it is.
 * 0, or -1 with "DIR/fkfd.state: reason". */
int sf_write(const char *dir, const void *buf, size_t len, int keep_current, char *err,
             size_t err_size);
/* Read a whole file (at most max bytes) into a malloc'd buffer. */
int sf_read(const char *path, size_t max, void **buf, size_t *len, char *err, size_t err_size);

#endif
