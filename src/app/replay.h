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

#endif
