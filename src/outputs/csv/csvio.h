/*
 * csvio.h - the CSV files fkfd writes (architecture.md); the samples
 * reader, replay's input, is the app's (src/app/csv_in.h).
 *
 * Samples (what --record writes live, replay reads back): header
 * `time,sensor,value`; time in seconds since t0 (nine decimals, read back
 * to the nanosecond, so a replay sees exactly the live times), sensor by
 * its configured name, value in engineering units (%.17g: exact).
 *
 * Estimates (replay output): one row per block, `block,time` (the
 * block's index k on the time axis, and its end (k + 1) x period in
 * seconds since t0), then per
 * state `<state>,<state>.sd`, then per sensor `<s>.corrected,
 * <s>.corrected.sd,<s>.reconciled,<s>.reconciled.sd,<s>.bias,<s>.bias.sd`
 * (+ `.drift,.drift.sd`, `.gain,.gain.sd` where configured),
 * `<s>.w,<s>.status`; %.17g.  corrected is what is served (the
 * reconciled value where status has SENSOR_SUBSTITUTED, 32).
 */
#ifndef FKFD_CSVIO_H
#define FKFD_CSVIO_H

#include "config.h"
#include "quote.h" /* the time field: csv_parse_time, csv_format_time */
#include "sample.h"
#include "snapshot.h"

#include <stdio.h>

void csv_write_sample(FILE *f, const fkfd_config *cfg, const fkfd_sample *s);
/* n samples, one row each, in their order (a closed block's, for --record). */
void csv_write_samples(FILE *f, const fkfd_config *cfg, const fkfd_sample *s, uint32_t n);
void csv_write_samples_header(FILE *f);

/* With cov (replay --output-covariance) every row ends with the joint
 * covariance of [states; calibration columns], upper triangle by rows,
 * named `cov:<a>:<b>` (a state's name, or a term's: `TT1.bias`). */
typedef struct csv_cov {
    uint32_t n, m;              /* states, calibration columns */
    const double *cov_s;        /* n x n */
    const double *cov_c;        /* m x m */
    const double *cov_sc;       /* n x m */
} csv_cov;

void csv_write_estimates_header(FILE *f, const fkfd_config *cfg, const csv_cov *cov);
void csv_write_estimates(FILE *f, const fkfd_config *cfg, const fkfd_snapshot *snap,
                         const csv_cov *cov);

#endif
