/*
 * fkf.h - Fast Kalman Filter core (Helmert-Wolf blocking), C API.
 *
 * Numbers in, numbers and a state out: no I/O, no logging, no globals.
 * One handle belongs to one thread at a time.  All memory is taken at
 * creation (one allocation, or a caller-provided arena of fkf_memory_size()
 * bytes); fkf_step() allocates nothing.  No C++ exception crosses this API.
 *
 * The numerical contract is core/fkf-math.md: per block, the
 * bias-free state x, its covariance C and the sensitivity D (so that
 * E[s | data, c] = x - D c) are propagated; the calibration c is solved
 * from the prior plus the information of the blocks in the window.
 *
 * Matrices crossing this API are dense, row-major, double precision.
 */
#ifndef FKF_H
#define FKF_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Error codes: 0 is success, negative values are errors. */
enum fkf_error {
    FKF_OK = 0,
    FKF_EINVAL = -1,     /* argument or model invalid (NULL, size 0, bad range) */
    FKF_ENOMEM = -2,     /* allocation at creation failed */
    FKF_ESIZE = -3,      /* more rows or terms than the model allows */
    FKF_ENOTPD = -4,     /* a covariance or information matrix is not positive definite */
    FKF_ESINGULAR = -5,  /* block states not determined (static model) */
    FKF_ENUMERIC = -6,   /* a result would not be finite; the step was not applied */
    FKF_EBUFFER = -7,    /* caller buffer too small */
    FKF_EFORMAT = -8,    /* checkpoint is not an fkf checkpoint or is corrupt */
    FKF_EVERSION = -9,   /* checkpoint has another format version */
    FKF_EMODEL = -10,    /* checkpoint was made by a filter with another model */
    FKF_EINTERNAL = -11, /* internal error (a bug); the step was not applied */
    FKF_EISA = -12       /* environment FKF_ISA names an instruction set this
                            CPU or build lacks, or none (fkf_strerror says) */
};

/* Text for an error code (never NULL). */
const char *fkf_strerror(int err);

/* The instruction set of the core that runs: "baseline" (any x86-64),
 * "x86-64-v3" (AVX2, FMA) or "x86-64-v4" (AVX-512).  The plain build
 * carries all three and takes, at the first call into the core, the
 * newest the CPU runs; environment FKF_ISA=baseline|v3|v4|auto chooses
 * (for tests and comparisons).  NULL: FKF_ISA named one this CPU or build
 * cannot run, and fkf_create refuses with FKF_EISA (fkf_strerror(FKF_EISA)
 * says why).  The variants' results agree to rounding (FMA contraction
 * and vector kernels change the order of operations). */
const char *fkf_isa(void);

/* How the process states evolve between blocks. */
enum fkf_dynamics {
    FKF_DYNAMIC = 0,   /* s_t = A s_(t-1) + w_t: Kalman-type forecast */
    FKF_STATIC = 1     /* every block's states are new unknowns (classic
                          Helmert-Wolf blocking; A, Q, x0, P0 unused) */
};

/* Model: read only at creation.  fkf_model_init() fills the defaults. */
typedef struct fkf_model {
    uint32_t n_states;        /* n >= 1 */
    uint32_t n_cal;           /* m >= 1 calibration parameters */
    uint32_t n_sensors;       /* k >= 1 sensors, for per-sensor statistics */
    uint32_t max_rows;        /* most measurement rows in one block */
    uint32_t max_terms;       /* most calibration terms in one row (default 3) */
    uint32_t dynamics;        /* enum fkf_dynamics */
    const double *A;          /* n x n (NULL: identity) */
    const double *Q;          /* n x n process noise covariance */
    const double *x0;         /* n initial state mean (NULL: zeros) */
    const double *P0;         /* n x n initial state covariance */
    const double *c0;         /* m prior calibration mean (NULL: zeros) */
    const double *c_sigma;    /* m prior calibration sigmas, each > 0 */
    uint32_t window;          /* > 0: moving window of this many blocks
                                 (information sums: accuracy ~ cond * eps) */
    double forgetting;        /* used when window == 0: 0 < lambda <= 1
                                 (square-root information, QR updates) */
    const double *c_walk;     /* m: variance added to each calibration term
                                 at the start of every block, the first
                                 included (q_j^2 T: a random walk); NULL =
                                 all 0 (constant).  Each >= 0 and finite.
                                 Needs window == 0: a moving window sums
                                 the information of its blocks about one
                                 constant c, which a walking term is not
                                 (window > 0 with any c_walk > 0:
                                 FKF_EINVAL).  See "Random-walk terms". */
    double snoop_threshold;   /* |w| above this rejects a row (default 3.29); 0: off */
    uint32_t snoop_max_iter;  /* most rows rejected per block (default 5) */
    uint32_t fault_blocks;    /* rejected in this many consecutive blocks: faulty (default 10) */
    int reweight;             /* nonzero: scale each sensor's variance by its
                                 variance factor, bounded (default 0) */
    double reweight_min;      /* default 0.25 */
    double reweight_max;      /* default 16 */
    double min_redundancy;    /* rows with redundancy below this are not
                                 tested (default 1e-6) */
    uint32_t readmit_blocks;  /* L: a sensor whose rows are rejected has its
                                 misclosures of its last L rejected blocks
                                 tested for a step in its bias (see
                                 "Re-admission" below; default 10); 0: no
                                 step search; else 2..FKF_MAX_READMIT_BLOCKS */
    const int32_t *bias_col;  /* k: each sensor's bias column (the LINEAR term
                                 with coef 1 that does not depend on time),
                                 -1: none; NULL: no sensor has one.  Copied. */
} fkf_model;
#define FKF_MAX_READMIT_BLOCKS 100000

void fkf_model_init(fkf_model *model);

/* Kind of a calibration term in a measurement row. */
enum fkf_term_kind {
    FKF_TERM_LINEAR = 0,   /* F entry = coef (bias: 1; drift: t - t_ref) */
    FKF_TERM_GAIN = 1,     /* F entry = coef * h' s_forecast, where s_forecast
                              is the forecast corrected with c from the
                              previous block (linearised span error;
                              dynamic model only) */
    FKF_TERM_PRODUCT = 2   /* F entry = coef * g' s_forecast with the term's
                              own g: a coefficient times another state
                              combination (an ambient sensitivity),
                              linearised like GAIN; dynamic model only */
};

typedef struct fkf_term {
    uint32_t col;              /* calibration parameter index < m */
    uint32_t kind;             /* enum fkf_term_kind */
    double coef;
    const double *g;           /* FKF_TERM_PRODUCT: n entries; else unused
                                  (last, so positional initialisers of the
                                  other kinds stay valid) */
} fkf_term;

/* One measurement: value = h' s + sum(F_j c_j) + noise(sigma). */
typedef struct fkf_row {
    uint32_t sensor;           /* < n_sensors */
    double value;
    double sigma;              /* configured noise sd, > 0 */
    const double *h;           /* n entries */
    uint32_t n_terms;          /* <= max_terms */
    const fkf_term *terms;
} fkf_row;

/* Why a row was not used. */
enum fkf_row_reason {
    FKF_ROW_USED = 0,
    FKF_ROW_NONFINITE = 1,     /* value, h, sigma or coef is NaN/Inf */
    FKF_ROW_RANGE = 2,         /* a magnitude is beyond FKF_MAX_MAGNITUDE */
    FKF_ROW_SIGMA = 3,         /* sigma <= 0 or outside [FKF_MIN_SIGMA, FKF_MAX_MAGNITUDE] */
    FKF_ROW_OUTLIER = 4,       /* rejected by data snooping (|w| > threshold) */
    FKF_ROW_REASONS = 5
};
#define FKF_MAX_MAGNITUDE 1e12
#define FKF_MIN_SIGMA 1e-12

/* Outcome of a block. */
enum fkf_status {
    FKF_STATUS_OK = 0,            /* all rows used, global test passed */
    FKF_STATUS_DEGRADED = 1,      /* some rows skipped or rejected */
    FKF_STATUS_FORECAST_ONLY = 2, /* no usable row: forecast only */
    FKF_STATUS_INCONSISTENT = 3   /* block global test failed (alpha 0.001) */
};

typedef struct fkf_summary {
    uint64_t block;            /* blocks applied so far, this one included */
    uint32_t status;           /* enum fkf_status */
    uint32_t rows_in;
    uint32_t rows_used;
    uint32_t rows_skipped;     /* bad input */
    uint32_t rows_rejected;    /* outliers */
    uint32_t snoop_iterations;
    double chi2;               /* block: sum of squared whitened residuals of
                                  all its rows, measurement and forecast */
    double redundancy;         /* block: trace of Qvv = rows - trace(S N) */
    double chi2_window;        /* window: objective at c, prior term included
                                  (with forgetting: lambda-weighted); once
                                  a term has walked (random-walk terms), the
                                  lambda-weighted sum of the blocks'
                                  innovation chi-squares, which the walk
                                  collapses do not change */
    double dof_window;         /* window: measurement rows in the window
                                  (empty blocks take a slot too; with
                                  forgetting: lambda-weighted) */
} fkf_summary;

/* Per input row of the last block, in input order. */
typedef struct fkf_row_result {
    uint32_t reason;           /* enum fkf_row_reason */
    double corrected;          /* value - F c */
    double corrected_sd;       /* sqrt(sigma^2 + F S F') */
    double residual;           /* v in engineering units; for an outlier the
                                  misclosure against the solution without
                                  it; 0 for a skipped row */
    double redundancy;         /* r_j = diag(Qvv)_j, in [0, 1] */
    double w;                  /* Baarda w statistic (0 if not testable; for
                                  an outlier the w that rejected it) */
    double mdb;                /* minimal detectable bias, engineering units;
                                  -1 if not testable */
} fkf_row_result;

typedef struct fkf_sensor_result {
    double variance_factor;    /* sigma2_k over the window, relative to the
                                  configured sigma; 1 while the window's
                                  redundancy is below 0.5 */
    double redundancy_window;  /* sum of r_j over the window */
    uint32_t consecutive_rejected; /* blocks in a row where it had rows and
                                      none was used */
    uint32_t faulty;           /* rejected in fault_blocks consecutive blocks */
    uint64_t rows_used;        /* totals since creation */
    uint64_t rows_rejected;
    uint64_t rows_skipped;
    uint32_t readmitted;       /* a row used this block after its last block
                                  with rows had none used (rejected, faulty) */
    uint32_t step;             /* a step in its bias found this block: its bias
                                  variance is re-opened before the next block */
    double step_size;          /* the last step found: misclosure mean, bias
                                  units (new bias minus the estimate); 0: none */
    double step_sd;            /* its sd */
    uint64_t readmissions;     /* totals since creation */
    uint64_t steps;
} fkf_sensor_result;

/* Re-admission (model.readmit_blocks = L > 0).  A rejected row's
 * misclosure d = value - F c - h s (against the solution without it) has
 * the variance sigma^2 + h C h' + g S g', g = F - h D (s = x - D c, the
 * error of x independent of that of c).  While a sensor's rows are
 * rejected, the core keeps per block the mean of its misclosures, the
 * noise-and-state part of the variance, the calibration part and the mean
 * reading, for its last L blocks with rejected rows (blocks without its
 * rows do not count; a block where one of its rows is used empties it).
 * A sensor comes back in two ways:
 *  - its readings fit again (|w| under snoop_threshold): data snooping
 *    keeps its row; the block reports `readmitted` (and `faulty` clears);
 *  - a step: over L full blocks the misclosures scatter like the noise
 *    about a common mean (chi-square about the weighted mean within its
 *    0.999 quantile with L - 1 degrees of freedom), the readings are not
 *    flat (their own scatter above the 0.001 quantile: a reading frozen at
 *    one value is not a step), and the mean is significant (|mean| over
 *    snoop_threshold times its sd, the calibration part not averaging
 *    down).  Then the sensor's bias term (bias_col) is re-opened,
 *    fkf_reopen(f, bias_col, mean^2 + var(mean)), so that its next rows
 *    fit and move the bias to the new value; `step` and `step_size` say it
 *    and the misclosures start afresh.
 * A stuck sensor's misclosures follow the process and scatter far beyond
 * its noise: it stays rejected and comes back by the first way once it
 * reads right.  With a moving window (window > 0) a covariance cannot be
 * re-opened: no step is searched, a sensor comes back only by the first
 * way (once the window has forgotten enough of its old bias for the new
 * readings to fit).  Needs snooping on (snoop_threshold > 0). */

typedef struct fkf_counters {
    uint64_t blocks;
    uint64_t rows;
    uint64_t rows_reason[FKF_ROW_REASONS];
    uint64_t step_errors;      /* steps refused with an error code */
    uint64_t resums;           /* exact window re-summations */
    uint64_t low_rank;         /* blocks whose moving-window solve was a
                                  low-rank update of the last block's */
} fkf_counters;

typedef struct fkf fkf;

/* Bytes fkf_create needs for this model (0 if the model is invalid). */
size_t fkf_memory_size(const fkf_model *model);

/* Validate a model: FKF_OK or the first error found. */
int fkf_model_check(const fkf_model *model);

/* Create from a model.  arena: NULL to allocate once internally, or at
 * least fkf_memory_size() bytes, aligned to 64, that outlive the handle. */
int fkf_create(const fkf_model *model, void *arena, size_t arena_size, fkf **out);
void fkf_destroy(fkf *f);

/* Apply one block (rows may be 0).  On error the filter is unchanged. */
int fkf_step(fkf *f, const fkf_row *rows, uint32_t n_rows, fkf_summary *summary);

/* Random-walk terms (model.c_walk, fkf_reopen; core/fkf-math.md).
 *
 * A walking term's process noise is applied at the start of a block, as
 * an augmented-state Kalman filter on [s; c] does in its prediction:
 * with Qc = diag(c_walk + pending reopens), Pi = S + Qc, K = Qc Pi^-1,
 *   x <- x - D K c,  C <- C + D (Qc Pi^-1 S) D',  D <- D (I - K),
 * and the block's prior for c is N(c, Pi) (its square-root information
 * replaces prior plus past data), then the block is added as always.
 * From the first such block on, the forgetting factor forgets that whole
 * information towards the prior (stabilised forgetting: information
 * I <- lambda I + (1 - lambda) P_c0^-1, which for constant terms is the
 * P_c0^-1 + sum lambda^k N of the filter without walks, and keeps a
 * direction no data reaches at its prior); with lambda = 1 the results
 * equal the augmented filter to rounding.  With every c_walk 0 and
 * nothing reopened the filter runs exactly as without.
 *
 * fkf_reopen adds `variance` (> 0, finite) to term `col`'s variance once,
 * before the next fkf_step (or fkf_forecast): an impulse of process noise
 * on that one term, e.g. for a bias believed to have stepped.  Reopens
 * before the same step add up; pending ones are in the checkpoint and are
 * kept when that step fails.  f NULL, col >= m, a bad variance, or a
 * filter with a moving window (whose sums assume a constant c):
 * FKF_EINVAL. */
int fkf_reopen(fkf *f, uint32_t col, double variance);

/* Advance the states over `blocks` blocks without data (fkfd was down):
 * exactly what that many empty fkf_step calls would do to the states
 * (x, C, D; s = x - D c and Cov(s)), without touching the calibration's
 * information, window or counters of blocks estimated.  A static model
 * (FKF_STATIC) has no states to forecast.  O(n^3 log(blocks)).
 *
 * A gap is not a block of the window: an empty fkf_step takes a slot of a
 * moving window (the oldest block's information leaves it) or forgets
 * (S^-1 <- lambda S^-1), and counts as a block; fkf_forecast does neither.
 * The window keeps the last `window` blocks that were estimated, c and
 * Cov(c) stay as they were, and the summary, row results, sensor results
 * and counters still describe the last estimated block (a checkpoint
 * taken after it carries the forecast states).  So only the states'
 * uncertainty grows over the gap, with the process noise:
 *   x <- A^g x,  D <- A^g D,  C <- A^g C A^g' + sum_{i<g} A^i Q A^i'.
 * Except for random-walk terms: they walked during the gap, so first the
 * walk collapse above is applied once with g c_walk (plus any pending
 * reopen), exact since no data came in between; Cov(c) grows by it
 * (also for a static model), c stays.
 *
 * blocks = 0 (or a static model without walking terms): FKF_OK, nothing
 * changes.  f NULL, or
 * blocks above FKF_MAX_FORECAST_BLOCKS (2^40: 3500 years of 100 ms blocks,
 * 3.5 years of 100 us ones; more is a wrong clock, not downtime; any
 * model): FKF_EINVAL.  A state that would not be finite (an unstable A
 * over a long gap): FKF_ENUMERIC; a forecast covariance that is not
 * positive definite (an empty step would refuse it too): FKF_ENOTPD.  On
 * any error the filter is unchanged.  Allocates nothing. */
#define FKF_MAX_FORECAST_BLOCKS (UINT64_C(1) << 40)
int fkf_forecast(fkf *f, uint64_t blocks);

/* Results of the last applied block.  Where a getter has two outputs,
 * either may be NULL (it is not filled); a getter's only output must not
 * be NULL (FKF_EINVAL), nor an array with a count above 0. */
int fkf_get_state(const fkf *f, double *s, double *cov_s /* n x n */);
int fkf_get_cal(const fkf *f, double *c, double *cov_c /* m x m */);
int fkf_get_cal_sd(const fkf *f, double *c_sd /* m */);
/* Cov(c) at the columns cols[0..n_cols) (n_cols x n_cols, row-major):
 * what one sensor's terms need, without forming all of Cov(c) (the core
 * keeps it as its inverse Cholesky factor, except in a window large
 * enough for the low-rank update: fkf_get_cal then makes the m x m
 * matrix, m^3 / 3 flops).  A column >= m: FKF_EINVAL. */
int fkf_get_cal_cov(const fkf *f, const uint32_t *cols, uint32_t n_cols,
                    double *cov /* n_cols x n_cols */);
int fkf_get_cross(const fkf *f, double *cov_sc /* n x m: Cov(s, c) */);
int fkf_get_sensitivity(const fkf *f, double *D /* n x m */);
int fkf_get_bias_free(const fkf *f, double *x, double *C /* n x n */);
int fkf_get_rows(const fkf *f, fkf_row_result *rows, uint32_t n_rows);
int fkf_get_sensors(const fkf *f, fkf_sensor_result *sensors, uint32_t n_sensors);
int fkf_get_summary(const fkf *f, fkf_summary *summary);
int fkf_get_counters(const fkf *f, fkf_counters *counters);

/* Checkpoint: the complete filter state, versioned and checksummed. */
#define FKF_CHECKPOINT_VERSION 4 /* 2: random-walk terms, pending reopens, re-admission rings (issue 11);
                                   3: the window ring in structured form (issue 12);
                                   4: Cov(c) kept in factor form (issue 12) */
size_t fkf_checkpoint_size(const fkf *f);
/* The same for a filter of this model, before one is made (0 if the model
 * is invalid): what a caller sizes its capture buffers by, and counts in
 * its memory footprint, without taking fkf_memory_size() bytes first. */
size_t fkf_checkpoint_size_of(const fkf_model *model);
int fkf_checkpoint(const fkf *f, void *buf, size_t size, size_t *written);
int fkf_restore(fkf *f, const void *buf, size_t size);

#ifdef __cplusplus
}
#endif

#endif /* FKF_H */
