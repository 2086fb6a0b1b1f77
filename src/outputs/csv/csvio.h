/*
 * csvio.h - the CSV files of architecture.md.
 *
 * Samples (replay input, and what --record writes live): header
 * `time,sensor,value`; time in seconds since t0 (the record writes nine
 * decimals, read back to the nanosecond, so a replay sees exactly the live
 * times), sensor by its configured name, value in engineering units.
 *
 * Estimates (replay output): one row per block, `block,time`, then per
 * state `<state>,<state>.sd`, then per sensor `<s>.corrected,
 * <s>.corrected.sd,<s>.bias,<s>.bias.sd` (+ `.drift,.drift.sd`,
 * `.gain,.gain.sd` where configured), `<s>.w,<s>.status`; %.17g.
 */
#ifndef FKFD_CSVIO_H
#define FKFD_CSVIO_H

#include "config.h"
#include "quote.h" /* the time field: csv_parse_time, csv_format_time */
#include "sample.h"
#include "snapshot.h"

#include <stdio.h>

typedef struct csv_reader {
    FILE *f;
    const fkfd_config *cfg;
    const char *name;
    unsigned long line;
} csv_reader;

/* Checks the header.  -1 with err on error. */
int csv_open_samples(csv_reader *r, FILE *f, const char *name, const fkfd_config *cfg,
                     char *err, size_t err_size);
/* 1 and *s, 0 at the end, -1 with err ("FILE:LINE: reason"). */
int csv_next_sample(csv_reader *r, fkfd_sample *s, char *err, size_t err_size);

void csv_write_sample(FILE *f, const fkfd_config *cfg, const fkfd_sample *s);
void csv_write_samples_header(FILE *f);

void csv_write_estimates_header(FILE *f, const fkfd_config *cfg);
void csv_write_estimates(FILE *f, const fkfd_config *cfg, const fkfd_snapshot *snap);

#endif
