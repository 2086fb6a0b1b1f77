/*
 * lcmlog.h - samples from an LCM log (lcm-logger, or fkfd's own file://
 * URL) for replay: the fkf.samples_t events on lcm.samples_channel, in
 * the log's order, one sample at a time; events on other channels are
 * skipped and counted.  Each samples_t carries exactly the samples the
 * live block loop estimated, so the replay gives the live estimates again
 * as long as no block is missing from the log (gaps are counted).
 */
#ifndef FKFD_LCMLOG_H
#define FKFD_LCMLOG_H

#include "config.h"
#include "sample.h"

#include <stddef.h>
#include <stdint.h>

typedef struct ll_reader ll_reader;

typedef struct ll_counts {
    uint64_t events;          /* read, on every channel */
    uint64_t sample_events;   /* fkf.samples_t on the samples channel */
    uint64_t ignored;         /* on other channels */
    uint64_t samples;
    int64_t first_block;      /* block_index of the first samples_t; -1: none */
    uint64_t missing_blocks;  /* block_index gaps between samples_t events */
    int truncated;            /* the file ends inside an event */
} ll_counts;

/* 1 if the file at path starts with the LCM log sync word (0xEDA1DA01,
 * big-endian); 0 otherwise, also when it cannot be read. */
int ll_is_log(const char *path);
/* NULL with err ("PATH: reason") on failure. */
ll_reader *ll_open(const char *path, const fkfd_config *cfg, char *err, size_t err_size);
/* 1 and *s (sensor mapped by name to its index, time relative to t0),
 * 0 at the end, -1 with err ("PATH: event N: reason"). */
int ll_next(ll_reader *r, fkfd_sample *s, char *err, size_t err_size);
void ll_counts_get(const ll_reader *r, ll_counts *out);
void ll_close(ll_reader *r);

#endif
