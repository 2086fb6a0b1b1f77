/*
 * lcmlog.h - samples from an LCM log (lcm-logger, or fkfd's own file://
 * URL) for replay: the fkf.samples_t events on lcm.samples_channel, in
 * the log's order, one sample at a time; events on other channels are
 * skipped and counted.  Each samples_t carries exactly the samples the
 * live block loop estimated, so the replay gives the live estimates again
 * as long as no block is missing from the log (gaps are counted).
 *
 * The log is input like any other: every event header is checked here
 * (liblcm's reader is not used: it trusts the lengths).  A damaged
 * header (no sync word where an event starts, a channel length outside
 * 1..999 or unprintable, a data length beyond the file, beyond
 * LL_EVENT_MAX or not followed by the next sync word, a negative event
 * number or timestamp) is reported as "FILE: event N at byte offset X:
 * reason" and skipped: the reader goes on at the next sync word, as
 * lcm-logplayer would, and counts what it skipped.  A bad payload on the
 * samples channel (not an fkf.samples_t of this lcm/fkf.lcm, sample times
 * out of order or outside their block, an unknown sensor) stops the
 * replay with that same FILE: event N at byte offset X: reason.
 */
#ifndef FKFD_LCMLOG_H
#define FKFD_LCMLOG_H

#include "config.h"
#include "sample.h"

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

/* the largest event data accepted (LCM's own limit for a message) */
#define LL_EVENT_MAX (1 << 28)

typedef struct ll_reader ll_reader;

typedef struct ll_counts {
    uint64_t events;          /* read, on every channel */
    uint64_t sample_events;   /* fkf.samples_t on the samples channel */
    uint64_t ignored;         /* on other channels */
    uint64_t samples;
    int64_t first_block;      /* block_index of the first samples_t; -1: none */
    uint64_t missing_blocks;  /* block_index gaps between samples_t events */
    int truncated;            /* the file ends inside an event */
    uint64_t damaged;         /* damaged event headers skipped */
    uint64_t skipped_bytes;   /* bytes skipped to the next sync word */
    uint64_t renumbered;      /* event numbers not the previous + 1 (nor 0) */
} ll_counts;

/* 1 if the file at path starts with the LCM log sync word (0xEDA1DA01,
 * big-endian); 0 otherwise, also when it cannot be read. */
int ll_is_log(const char *path);
/* NULL with err ("PATH: reason") on failure. */
ll_reader *ll_open(const char *path, const fkfd_config *cfg, char *err, size_t err_size);
/* The same on an open stream (a file, or fmemopen of a buffer: what a
 * fuzz target calls); name is for messages.  f stays the caller's (not
 * closed by ll_close); it must be seekable. */
ll_reader *ll_open_stream(FILE *f, const char *name, const fkfd_config *cfg, char *err,
                          size_t err_size);
/* 1 and *s (sensor mapped by name to its index, time relative to t0),
 * 0 at the end, -1 with err ("PATH: event N at byte offset X: reason"). */
int ll_next(ll_reader *r, fkfd_sample *s, char *err, size_t err_size);
/* Where the last sample came from, "PATH: event N" (for messages). */
void ll_where(const ll_reader *r, char *buf, size_t size);
void ll_counts_get(const ll_reader *r, ll_counts *out);
void ll_close(ll_reader *r);

#endif
