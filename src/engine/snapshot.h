/*
 * snapshot.h - one block's published results, double-buffered.  The
 * estimator fills the back buffer, then publishes it in one swap; readers
 * copy it under a short lock, so every read sees exactly one block, never
 * a mix.  Bus- and output-neutral: what an output makes of a block (the
 * Modbus server's register image, an LCM message) is the output's own.
 */
#ifndef FKFD_SNAPSHOT_H
#define FKFD_SNAPSHOT_H

#include "arena.h"
#include "config.h"
#include "stats.h"

#include <stddef.h>
#include <stdint.h>

/* Sensor status bits (register "status" of each sensor). */
enum {
    SENSOR_OK = 0,
    SENSOR_STALE = 1,        /* no sample for stale_after seconds */
    SENSOR_REJECTED = 2,     /* data snooping rejected its row this block */
    SENSOR_FAULTY = 4,       /* rejected in fault_blocks consecutive blocks */
    SENSOR_OUT_OF_RANGE = 8, /* a sample outside the plausible range or not finite */
    SENSOR_NO_DATA = 16,     /* no row this block (not yet stale) */
    /* issue 11: what is served instead, and how a sensor comes back */
    SENSOR_SUBSTITUTED = 32, /* corrected value served is the reconciled
                                one (h s): its own reading is not trusted */
    SENSOR_READMITTED = 64,  /* rejected or faulty before, used again this block */
    SENSOR_STEP = 128        /* a step in its bias was found this block: the
                                bias covariance was re-opened */
};

typedef struct snap_sensor {
    double raw;                 /* last value in the block (or before) */
    /* served: the sensor's own reading with the calibration removed
     * (raw - F c), or, with SENSOR_SUBSTITUTED, the reconciled value */
    double corrected, corrected_sd;
    /* h s and sqrt(h Cov(s) h'): what it should read from all sensors
     * together (every estimated block, with or without its row) */
    double reconciled, reconciled_sd;
    double bias, bias_sd;       /* offset now: bias + drift * t */
    double drift, drift_sd;     /* per second */
    double gain, gain_sd;       /* span error (fraction) */
    double w;                   /* Baarda w of its last row */
    double variance_factor;
    uint32_t status;            /* SENSOR_* bits */
    uint32_t rows;              /* rows in this block */
    uint64_t samples;           /* totals since start */
    uint64_t rejected_range;
    uint64_t rejected_outlier;
    double range_value;         /* with SENSOR_OUT_OF_RANGE: the last such
                                   sample of the block (NaN if not finite) */
} snap_sensor;

/* A block's status beyond the core's (enum fkf_status, 0..3): the core
 * refused the block (fkf_step returned an error, in `error`), so nothing
 * was estimated; its values are NaN, the block counter that of the last
 * estimated block. */
#define SNAP_STATUS_FAILED 4

typedef struct fkfd_snapshot {
    uint64_t block;             /* blocks estimated (filter's counter) */
    int64_t block_index;        /* k: the block's place on the time axis */
    double time;                /* end of the block, s since t0 */
    double wall_time;           /* CLOCK_REALTIME at publication, s (0 in replay) */
    uint32_t status;            /* enum fkf_status, or SNAP_STATUS_FAILED */
    int32_t error;              /* 0, or the core's error (fkf.h) for this block */
    uint64_t block_errors;      /* blocks the core refused since start */
    uint32_t rows_used, rows_rejected, rows_skipped;
    double chi2, redundancy;
    uint64_t late_samples, queue_drops;
    uint64_t overflow_samples;  /* over a block's capacity, since start */
    uint64_t clock_steps;       /* wall-clock steps seen (daemon: journal.h) */
    /* the links' counters when the block was published (live only: 0 in
     * replay); links[i].dropped is what the link lost, its queue's
     * refusals included */
    uint32_t n_links;
    link_stats links[CFG_MAX_LINKS];
    /* the common factors (cfg->common, in order): estimate and sd; held
     * in the snapshot itself, as the links are (a few, fixed at most) */
    uint32_t n_common;
    double common[CFG_MAX_COMMON], common_sd[CFG_MAX_COMMON];
    uint32_t n_states, n_sensors;
    double *s, *s_sd, *cov_s;   /* n, n, n x n */
    snap_sensor *sensors;       /* k */
} fkfd_snapshot;

typedef struct snap_pub snap_pub;

snap_pub *snap_create(uint32_t n_states, uint32_t n_sensors);
void snap_destroy(snap_pub *p);
/* Writer: the buffer to fill, then publish it. */
fkfd_snapshot *snap_back(snap_pub *p);
void snap_publish(snap_pub *p);
/* Readers.  Copy the whole current snapshot into dst (made by snap_alloc);
 * returns the block counter (0 before the first block). */
uint64_t snap_copy(snap_pub *p, fkfd_snapshot *dst);
/* Wait until a block newer than `seen` is published or timeout_ms passes;
 * returns the current block counter. */
uint64_t snap_wait(snap_pub *p, uint64_t seen, int timeout_ms);
fkfd_snapshot *snap_alloc(uint32_t n_states, uint32_t n_sensors);
void snap_free(fkfd_snapshot *s);
/* Copy src's contents into dst (made by snap_alloc, of any shape: arrays
 * are copied as far as both hold them); dst keeps its own arrays.  The
 * LCM publisher's queue copies blocks with it. */
void snap_assign(fkfd_snapshot *dst, const fkfd_snapshot *src);
/* One snapshot's pieces from a (arena.h): the struct, then s, s_sd,
 * cov_s, sensors, regs.  The snapshot when placing (its shape set, the
 * rest as the arena's memory was), NULL when measuring.  snap_alloc, the
 * publisher's buffers and the LCM queue's slots are laid out by it. */
fkfd_snapshot *snap_layout(arena *a, uint32_t n_states, uint32_t n_sensors);
/* Bytes of one snap_alloc (SIZE_MAX if it cannot be allocated). */
size_t snap_size(uint32_t n_states, uint32_t n_sensors);
/* Bytes held by one publisher (for --check). */
size_t snap_memory(uint32_t n_states, uint32_t n_sensors);

#endif
