/*
 * terms.h - a sensor's calibration terms: its part of the row F of the
 * measurement model  value = h s + F c + noise.  One builder serves the
 * estimator's rows, the "offset now" of every block, the correction of a
 * value without a row, and the observability check, so that they cannot
 * disagree about what a term is.
 *
 *   bias    F = 1
 *   drift   F = t (the drift time: seconds since t0, at the block's end)
 *   gain    F = h s (the span error scales with the measured value; the
 *           core evaluates it on its forecast, FKF_TERM_GAIN)
 *   common  per common factor the sensor is a member of (config.h
 *           cfg_common): an offset, F = 1 in the factor's column; or a
 *           coefficient times a state or another sensor's quantity,
 *           F = g s (FKF_TERM_PRODUCT, on the forecast like the gain)
 */
#ifndef FKFD_TERMS_H
#define FKFD_TERMS_H

#include "config.h"
#include "fkf.h"

#include <stddef.h>
#include <stdint.h>

#define TERMS_MAX (3 + CFG_SENSOR_COMMON_MAX)

/* The core's terms of sensor s at drift time t; returns how many.  A
 * product term's g points into cfg. */
uint32_t terms_of(const fkfd_config *cfg, const cfg_sensor *s, double t,
                  fkf_term out[TERMS_MAX]);

/* Most terms any sensor of cfg has (at least 3: the core's checkpoint
 * depends on it, and a plant without common factors keeps its own). */
uint32_t terms_max(const fkfd_config *cfg);

/* The value of the state combination a gain (h s) or product (g s) term
 * multiplies, at states st (n entries); 0 for a linear term. */
double terms_value(const fkf_term *term, const double *h, const double *st, uint32_t n);

/* A term's F entry when the combination it multiplies has the value v. */
double terms_coef(const fkf_term *term, double v);

/* The F entries of sensor s's terms at drift time t when the states are
 * `state` (n entries): what a row of the design would carry there (the
 * observability check evaluates a linearised kind at a nominal state).
 * Returns how many terms, their columns in term[]. */
uint32_t terms_at(const fkfd_config *cfg, const cfg_sensor *s, double t, const double *state,
                  uint32_t n, fkf_term term[TERMS_MAX], double f[TERMS_MAX]);

/* F c and F Cov(c) F' of sensor s at drift time t and states st, from c
 * and its covariance cov (m x m, row-major).  st NULL gives the offset
 * now: bias + drift t + the common offsets, without the shares that scale
 * with a state (gain, products). */
void terms_apply(const fkfd_config *cfg, const cfg_sensor *s, double t, const double *st,
                 const double *c, const double *cov, uint32_t m, double *Fc, double *FSF);

/* The name of calibration column col ("TT1.bias", "TT1.drift",
 * "TT1.gain", or a common factor's name) into buf; 0, or -1 if no term
 * has that column. */
int terms_col_name(const fkfd_config *cfg, uint32_t col, char *buf, size_t size);

#endif
