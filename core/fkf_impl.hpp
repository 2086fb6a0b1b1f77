/*
 * fkf_impl.hpp - the filter's internal layout, shared by the core's files.
 *
 * All storage lives in one arena laid out at creation.  The persistent
 * part (everything a checkpoint must carry) is one contiguous range so
 * that a checkpoint is a header plus a copy of it.  Matrices are stored
 * column-major (Eigen's default) and viewed through Eigen::Map.
 */
#ifndef FKF_IMPL_HPP
#define FKF_IMPL_HPP

#include "fkf.h"

#include <Eigen/Dense>
#include <cstddef>
#include <cstdint>

namespace fkf_core {

using MatMap = Eigen::Map<Eigen::MatrixXd>;
using VecMap = Eigen::Map<Eigen::VectorXd>;
using CMatMap = Eigen::Map<const Eigen::MatrixXd>;
using CVecMap = Eigen::Map<const Eigen::VectorXd>;

/* Integer part of the persistent state. */
struct PersistHead {
    uint64_t block;
    uint32_t ring_head;      /* next slot to overwrite */
    uint32_t fresh_count;    /* blocks in the fresh accumulator */
    fkf_summary summary;
    fkf_counters counters;
    uint32_t last_rows;      /* rows of the last block (row results) */
    uint32_t walked;         /* 1 once a walk collapse was applied: from
                                then on sum.N / zD hold the whole square-
                                root information of c, prior included,
                                and sum.yy the running chi2_window */
    uint32_t cov_factor;     /* 1: S holds Cov(c)'s inverse Cholesky
                                factor Li (lower, Cov(c) = Li' Li), not
                                Cov(c) itself (cov_entry) */
};

struct SensorState {
    uint32_t consecutive_rejected;
    uint32_t faulty;
    uint64_t rows_used;
    uint64_t rows_rejected;
    uint64_t rows_skipped;
    /* re-admission (fkf_readmit.cpp) */
    uint32_t out;            /* its last block with rows had none used */
    uint32_t readmitted, step; /* this block */
    uint32_t rm_count;       /* blocks in its misclosure ring (<= L) */
    uint32_t rm_head;        /* next slot to overwrite (< L) */
    uint32_t pad;
    double step_size, step_sd;
    uint64_t readmissions, steps;
};

/* One block's entry of a sensor's misclosure ring. */
enum { RM_MEAN, RM_VAR, RM_VAR_CAL, RM_RAW, RM_RAW_VAR, RM_FIELDS };

/* One window accumulator: information, right-hand side, objective and
 * per-sensor statistics of a set of blocks. */
struct Accum {
    double *N;       /* m x m, lower triangle used */
    double *b;       /* m */
    double *yy;      /* 1: sum of reduced squared residuals */
    double *rows;    /* 1: measurement rows */
    double *sv2;     /* k: sum of squared residuals / configured variance */
    double *sr;      /* k: sum of redundancy numbers */
};

/* blk_flags: what a sensor had in the block being committed */
enum { FLAG_HAD_ROWS = 1, FLAG_USED = 2, FLAG_REJECTED = 4 };

/* Per-row scratch for the block being solved. */
struct RowWork {
    uint32_t reason;
    uint32_t n_terms;
    double sigma_used;   /* configured sigma times sqrt(variance factor) */
    double w_rejected;   /* w at which snooping rejected the row */
};

/* One block's calibration information N~ = F'WF + Gf'Gf - T'T in the
 * form the window ring keeps (fkf-math.md): the used rows' terms as
 * rows x max_terms entries (column, coefficient / sigma; unused entries
 * 0), and X = [Gf; T] (lr_rows x m: the n whitened forecast rows of a
 * dynamic model, then the n top rows T = Rx D).  W (m + 2 n m) numbers
 * for a window, not W m^2 / 2. */
struct BlockForm {
    double *X;
    double *g;
    uint32_t *col;
};

struct fkf_filter {
    /* model (copied) */
    uint32_t n, m, k, max_rows, max_terms;
    uint32_t lr_rows;            /* rows of a BlockForm's X: 2 n dynamic, n static */
    size_t lr_stride;            /* doubles per ring slot of X (lr_rows m, padded) */
    uint32_t dynamics;           /* enum fkf_dynamics */
    uint32_t window;             /* 0: forgetting */
    double forgetting;
    double snoop_threshold;
    uint32_t snoop_max_iter;
    uint32_t fault_blocks;
    int reweight;
    double reweight_min, reweight_max, min_redundancy;
    uint32_t readmit_blocks;     /* L, 0: no step search */
    uint64_t model_hash;

    bool owns_memory;
    void *memory;
    size_t memory_size;

    /* model matrices */
    double *A, *Q, *x0, *P0, *c0, *pc0inv;   /* pc0inv: m, diagonal */
    int32_t *bias_col;           /* k: -1 none */
    double *c_walk;              /* m, forgetting only (else nullptr) */

    /* persistent range */
    unsigned char *persist;
    size_t persist_size;
    PersistHead *head;
    double *x, *C, *D;           /* bias-free state, n, n x n, n x m */
    double *c, *S;               /* calibration, m and m x m */
    double *DS;                  /* D S, n x m (Cov(s,c) = -DS) */
    double *s, *cov_s;           /* corrected state and covariance */
    Accum sum;                   /* running window sum (or forgetting sum;
                                    there sum.N holds the data's upper
                                    triangular square-root information) */
    double *zD;                  /* forgetting: the data's z, R_D' z = b */
    Accum fresh;                 /* window only: exact re-summation */
    /* window only, per block: the information in its structured form
     * (BlockForm: W x (lr_rows x m) low-rank rows, W x max_rows x
     * max_terms weighted terms), b, objective, rows, sensor statistics */
    double *ring_X, *ring_g;
    uint32_t *ring_col;
    double *ring_b, *ring_yy, *ring_rows, *ring_sv2, *ring_sr;
    SensorState *sensors;
    double *rm_ring;             /* k x L x RM_FIELDS misclosures (L > 0) */
    fkf_row_result *row_results; /* max_rows */
    double *reopen;              /* m, forgetting only: pending fkf_reopen
                                    variances for the next block */

    /* scratch */
    double *M;                   /* (max_rows + n) x (n + m + 1): [X | G | Y] */
    double *tau;                 /* n Householder coefficients */
    double *work;                /* n + m + 1 */
    double *f, *U, *Pm, *Lf;     /* forecast: n, n x m, n x n, n x n (L^-1) */
    double *Gf, *Yf;             /* forecast rows L^-1 U (n x m), L^-1 f (n) */
    double *s_fc;                /* gain linearisation point (n) */
    double *xn, *Cn, *Dn, *Rinv; /* new bias-free state; Rx^-1 */
    double *Nt, *bt;             /* block information and right-hand side */
    BlockForm blk;               /* Nt's structured form (window and forgetting) */
    bool blk_stale;              /* snooping changed Nt after blk was written */
    double *Nold;                /* window only, m x m: the leaving block's Nt */
    /* low-rank window update (fkf_lowrank.cpp; lr_max 0: never) */
    uint32_t lr_max;             /* columns it takes at most */
    double *lr_U, *lr_Y, *lr_X;  /* m x lr_max, m x lr_max, lr_max x m */
    double *lr_K, *lr_sign;      /* lr_max x lr_max, lr_max */
    uint32_t *lr_perm;           /* lr_max */
    double *lr_probe;            /* 3 m */
    bool step_lowrank;           /* this step's window solve was one */
    double *info, *rhs, *cn, *Sn, *DSn, *sn, *covn, *DSD;
    bool Sn_factor;              /* Sn holds Li, not Cov(c) (cov_entry) */
    double *cov_tmp;             /* 4 n x m: [D; Gf] and [D; Gf] L^-T (factor form) */
    double *inv_tmp;             /* m x SPD_INVERSE_TMP_COLS: spd_inverse_lower */
    double *snoop_tmp;           /* 2 n + 2 m: snooping's row removal */
    double *e, *v;               /* p: whitened residual work */
    double *Tn, *Tt, *Gp;        /* forgetting: m x (m + 1) factor work */
    double *a;                   /* n */
    double *term_coef;           /* max_rows x max_terms effective F */
    uint32_t *term_col;          /* max_rows x max_terms */
    RowWork *rows;               /* max_rows */
    fkf_row_result *row_tmp;     /* max_rows: results before commit */
    uint32_t *used;              /* max_rows: indices of rows in the block */
    double *vf;                  /* k: variance factor applied this block */
    double *blk_sv2, *blk_sr;    /* k: this block's sensor statistics */
    double blk_yy, blk_rows;     /* this block's reduced objective and rows */
    uint32_t *blk_flags;         /* k: had rows / used / rejected */
    /* random-walk terms (forgetting only; fkf_walk.cpp) */
    double *qc;                  /* m: walk variance of this block per term */
    uint32_t *walk_col;          /* m: the terms with qc > 0 */
    bool step_walk;              /* this step runs on the whole information */
    bool step_collapsed;         /* ... and Gp holds its collapsed prior */
    double chi2_base;            /* chi2_window before this block */
};

/* A step may keep Cov(c) in factor form unless it may take the moving
 * window's low-rank update (which needs all of the last block's S). */
inline bool cov_factor_form(const fkf_filter *f)
{
    return f->lr_max == 0;
}

#ifdef EIGEN_RUNTIME_NO_MALLOC
/* Build flavour with Eigen's guard: any heap allocation inside a step
 * (or a forecast) trips an assertion (an internal bug, never input). */
struct NoMallocScope {
    NoMallocScope() { Eigen::internal::set_is_malloc_allowed(false); }
    ~NoMallocScope() { Eigen::internal::set_is_malloc_allowed(true); }
};
#else
struct NoMallocScope {
    NoMallocScope() {}
};
#endif

/* Bump allocator over the arena; with base == nullptr it only counts. */
class Arena {
public:
    Arena(void *base, size_t size) : base_(static_cast<unsigned char *>(base)), size_(size) {}
    template <typename T> T *take(size_t count) {
        used_ = (used_ + 63) & ~static_cast<size_t>(63);
        size_t bytes = count * sizeof(T);
        if (count != 0 && bytes / count != sizeof(T)) { overflow_ = true; return nullptr; }
        T *p = base_ ? reinterpret_cast<T *>(base_ + used_) : nullptr;
        if (used_ + bytes < used_) overflow_ = true;
        used_ += bytes;
        if (base_ && used_ > size_) overflow_ = true;
        return p;
    }
    size_t used() const { return used_; }
    bool overflow() const { return overflow_; }
    unsigned char *at(size_t off) const { return base_ ? base_ + off : nullptr; }

private:
    unsigned char *base_;
    size_t size_;
    size_t used_ = 0;
    bool overflow_ = false;
};

/* fkf_layout.cpp */
int model_check(const fkf_model *model);
void layout(fkf_filter *f, Arena &arena);
void reset_state(fkf_filter *f, const fkf_model *model);

/* fkf_window.cpp */
BlockForm ring_slot(const fkf_filter *f, uint32_t slot);
/* N~ (lower triangle, m x m into Np) of a block in the form b, whose
 * terms fill its first `rows` rows. */
void form_info(const fkf_filter *f, const BlockForm &b, uint32_t rows, double *Np);
void window_begin(fkf_filter *f);
void window_info(const fkf_filter *f, double *yy, double *rows);
void window_commit(fkf_filter *f);
void tri_update(double *T, uint32_t m, double *G, size_t ldg, uint32_t rows, bool staircase,
                double *work);
double window_sensor_factor(const fkf_filter *f, uint32_t sensor, double *redundancy);

/* The lower Cholesky factor of the symmetric A (its lower triangle) in
 * place; false if A is not positive definite (fkf_inverse.cpp). */
bool spd_cholesky_lower(double *Ap, uint32_t m);
/* S = (L L')^-1, full and symmetric, into Sp from the lower triangular
 * Cholesky factor L in Lp, which it destroys (fkf_inverse.cpp); tmp holds
 * m x SPD_INVERSE_TMP_COLS doubles. */
static const uint32_t SPD_INVERSE_TMP_COLS = 32;
void spd_inverse_lower(double *Lp, uint32_t m, double *Sp, double *tmp);
/* Its two halves: L := L^-1 in place (strict upper triangle zeroed; tmp
 * as above), and S = Li' Li from such an Li into Sp. */
void tri_inverse_lower(double *Lp, uint32_t m, double *tmp);
void tri_gram_lower(const double *Lip, uint32_t m, double *Sp);
/* Entry (a, b) of a covariance S (m x m) kept as itself or, factor, as
 * its inverse Cholesky factor Li (S = Li' Li): the dot product of Li's
 * columns a and b from row max(a, b) down. */
double cov_entry(const double *S, uint32_t m, bool factor, uint32_t a, uint32_t b);

/* fkf_lowrank.cpp: Sn and cn of a moving window from the last block's S
 * by low-rank updates, where few directions of its information changed;
 * false (nothing usable written) where the caller must solve afresh. */
static const uint32_t LOWRANK_FRACTION = 6; /* at most m / 6 columns */
static const uint64_t LOWRANK_REFRESH = 32; /* a fresh solve every 32 blocks */
static const double LOWRANK_RESIDUAL_MAX = 1e-11;
bool lowrank_window_solve(fkf_filter *f);

/* fkf_walk.cpp */
uint32_t walk_noise(fkf_filter *f, double scale);
int walk_collapse(fkf_filter *f, uint32_t walking, bool states);

/* fkf_step.cpp */
int step(fkf_filter *f, const fkf_row *rows, uint32_t n_rows);
void corrected_state(fkf_filter *f);

/* fkf_readmit.cpp: after a block is committed, the sensors' misclosure
 * rings, re-admissions and steps (may re-open bias terms). */
void readmit_commit(fkf_filter *f, const fkf_row *rows, uint32_t n_rows);
/* A checkpoint's payload is safe to take (its ring indices in range). */
bool readmit_restorable(const fkf_filter *f, const unsigned char *payload);

/* fkf_forecast.cpp */
int forecast_gap(fkf_filter *f, uint64_t blocks);

/* fkf_checkpoint.cpp */
uint64_t fnv1a(const void *data, size_t len, uint64_t h);
/* Bytes of a checkpoint of a persistent range of persist_size bytes. */
size_t checkpoint_bytes(size_t persist_size);

/* Chi-square upper quantile (Wilson-Hilferty), used by the global test. */
double chi2_quantile_999(double dof);

} // namespace fkf_core

struct fkf : fkf_core::fkf_filter {};

#endif
