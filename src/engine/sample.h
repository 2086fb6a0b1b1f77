/*
 * sample.h - one timestamped reading, the only thing a driver produces.
 */
#ifndef FKFD_SAMPLE_H
#define FKFD_SAMPLE_H

#include <stdint.h>

typedef struct fkfd_sample {
    int64_t t_ns;      /* CLOCK_MONOTONIC (live) or simulated time (replay) */
    uint32_t sensor;   /* index into fkfd_config.sensors */
    uint32_t pad;
    double value;      /* engineering units: raw * scale + offset */
} fkfd_sample;

/* Where a driver delivers samples (chrony's refclock "add sample"). */
typedef struct fkfd_sink {
    /* returns 0, or -1 if the sample was dropped (queue full; counted) */
    int (*add_sample)(void *ctx, const fkfd_sample *sample);
    void *ctx;
} fkfd_sink;

#endif
