/*
 * replay.h - recorded samples through the same assembler and estimator
 * as live, in simulated time: "record on site, tune offline".  The
 * samples come from a --record CSV or from an LCM log (lcm-logger with
 * lcm.publish_samples on); one loop replays either.
 */
#ifndef FKFD_REPLAY_H
#define FKFD_REPLAY_H

#include "config.h"

#include <stddef.h>

/* in: samples CSV ("-" for stdin), or an LCM log with fkf.samples_t on
 * lcm.samples_channel (told by its first bytes, the LCM log sync word;
 * a file, not stdin); out: estimates CSV ("-" for stdout).  Returns 0, or
 * -1 with err. */
int replay_run(const fkfd_config *cfg, const char *in, const char *out, char *err,
               size_t err_size);

/* A stretch without samples longer than this (seconds; from the start
 * to the first sample, or between two) is skipped as one gap, not
 * replayed block by block: said (where, how long), counted, the states
 * forecast over it.  An hour: a plant stopped for a shift change replays
 * as live; a damaged time (9e9 s) costs one line, not a disk of empty
 * blocks.  --max-gap sets it. */
#define REPLAY_MAX_GAP_DEFAULT 3600.0

typedef struct replay_opts {
    double max_gap;            /* seconds, >= 0 */
    int output_covariance;     /* nonzero: every row carries the joint
                                  covariance of states and calibration
                                  (csvio.h: cov:<a>:<b>) */
} replay_opts;

void replay_opts_default(replay_opts *o);
/* replay_run with options (replay_run: the defaults). */
int replay_run_opts(const fkfd_config *cfg, const char *in, const char *out,
                    const replay_opts *opt, char *err, size_t err_size);

#endif
