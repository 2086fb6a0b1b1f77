/*
 * terms.h - a sensor's calibration terms: its part of the row F of the
 * measurement model  value = h s + F c + noise.  One builder serves the
 * estimator's rows, the "offset now" of every block, the correction of a
 * value without a row, and the observability check, so that they cannot
 * disagree about what a term is.
 *
 *   bias   F = 1
 *   drift  F = t (the drift time: seconds since t0, at the block's end)
 *   gain   F = h s (the span error scales with the measured value; the
 *          core evaluates it on its forecast, FKF_TERM_GAIN)
 */
#ifndef FKFD_TERMS_H
#define FKFD_TERMS_H

#include "config.h"
#include "fkf.h"

#include <stddef.h>
#include <stdint.h>

#define TERMS_MAX 3

/* The core's terms of sensor s at drift time t; returns how many. */
uint32_t terms_of(const cfg_sensor *s, double t, fkf_term out[TERMS_MAX]);

/* A term's F entry for the state combination's value hs = h s. */
double terms_coef(const fkf_term *term, double hs);

/* The F entries of sensor s's terms at drift time t when the states are
 * `state` (n entries): what a row of the design would carry there (the
 * observability check evaluates a linearised kind at a nominal state).
 * Returns how many terms, their columns in term[]. */
uint32_t terms_at(const cfg_sensor *s, double t, const double *state, uint32_t n,
                  fkf_term term[TERMS_MAX], double f[TERMS_MAX]);

/* F c and F Cov(c) F' of sensor s at drift time t and value hs, from c
 * and its covariance cov (m x m, row-major).  hs = 0 gives the offset
 * now: bias + drift t, without the gain's share. */
void terms_apply(const cfg_sensor *s, double t, double hs, const double *c, const double *cov,
                 uint32_t m, double *Fc, double *FSF);

/* The name of calibration column col ("TT1.bias", "TT1.drift",
 * "TT1.gain") into buf; 0, or -1 if no term has that column. */
int terms_col_name(const fkfd_config *cfg, uint32_t col, char *buf, size_t size);

#endif
