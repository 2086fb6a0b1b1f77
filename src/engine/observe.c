/*
 * observe.c - calibration columns, and which combinations of calibration
 * terms the data can never determine (warnings: the filter still runs, but
 * such a combination keeps its prior forever, and an engineer should know
 * before trusting it).
 *
 * The question is exact.  A combination of terms is never determined when
 * changing c along it, together with some change of the states that the
 * dynamics allow, changes nothing any sensor reads.  Over J samples of
 * every sensor, those are the c-parts of the null space of
 *
 *     h_i A^(t-1) s + F_i(t) c = 0     for every sample (sensor i, block t)
 *
 * with s the states of the first block.  The states there are unknown (the
 * initial prior is a one-off that a window forgets), and the dynamics hold
 * exactly (process noise of any size only weights s_t - A s_(t-1) = 0; the
 * null space does not depend on weights).  F_i(t) comes from terms.c's
 * builder at drift time t and at a nominal trajectory of the states (the
 * configured initial values, moved by the process noise): a gain separates
 * from a bias exactly when the process can move.  J = n + 4: for regular
 * samples, a sensor's rows [h A^(qj), 1, qj T] follow a recurrence of order
 * at most n + 2 (Cayley-Hamilton on A^q and the time ramp), so their span
 * stops growing after n + 2 samples; a gain's coefficient adds one.
 *
 * How, without the dense (J k) x (n + m) design: sensors that share no term
 * are separate groups (today every group is one sensor; a term shared by
 * several sensors joins them).  A group's rows [F H] are reduced to a
 * square R (Givens), its F columns (unit norm) pivoted out: rank r, and the
 * rows below r are the part of H that no change of the group's terms can
 * explain.  Stacked over all groups (R_S) they give the states that every
 * group could absorb; R_H, all of H, the states seen at all.  In
 * coordinates z where the seen states have unit information, the null
 * space of R_S is the set S of state changes the terms can absorb
 * everywhere; each s in S needs c = -F^+ H s in every group, and a group's
 * own rank deficiency adds its null vectors.  Cost: O(k J (n + 3)^2).
 *
 * Rank decisions: one relative tolerance, OBS_TOL, on matrices whose
 * columns have unit norm (units and prior sigmas drop out): a singular
 * value below OBS_TOL times the largest counts as zero.
 */
#include "cfg_ctx.h"
#include "terms.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Far above rounding (the matrices here are at most a group's terms + n
 * wide: 67 without shared terms), far below a real ratio between
 * coefficients of a plant model. */
#define OBS_TOL 1e-8
/* samples of each sensor beyond n (see above: n + 3 suffice) */
#define OBS_EXTRA 4
/* Terms of one group of sensors that share terms: its R is (m + n)^2.  A
 * group beyond it is not checked (said in a warning). */
#define OBS_MAX_GROUP 512
/* Blocks the samples span at most (a sensor slower than the block is
 * sampled every sample_period / block_period blocks): bounds the powers of
 * A kept (one per bit). */
#define OBS_MAX_BITS 24
/* A row whose states shrank by more than 2^-OBS_MAX_EXP against its terms
 * (a stable A over a long span) keeps them at that ratio. */
#define OBS_MAX_EXP 600
/* gaps between samples whose power of A is kept */
#define OBS_GAPS 8
/* entries of the null directions said together (32 MB) */
#define OBS_MAX_KEPT ((size_t)1 << 22)

void cfg_assign_columns(fkfd_config *cfg)
{
    int col = 0;
    for (uint32_t i = 0; i < cfg->n_sensors; i++) {
        cfg_sensor *s = &cfg->sensors[i];
        s->bias_col = s->bias_sigma > 0 ? col++ : -1;
        s->drift_col = s->drift_sigma > 0 ? col++ : -1;
        s->gain_col = s->gain_sigma > 0 ? col++ : -1;
    }
    /* after the sensors' own: their columns do not move when a common
     * factor is added */
    for (uint32_t i = 0; i < cfg->n_common; i++)
        cfg->common[i].col = col++;
    cfg->n_cal = (uint32_t)col;
}

/* ---- what a column is ---------------------------------------------------- */

/* A column as the warnings name it ("TT1.bias"), where it is configured
 * and its prior sigma and unit.  A kind of term this table does not know
 * yet is "calibration term N", without a sigma: checked all the same. */
typedef struct obs_col {
    char name[CFG_NAME_MAX + 8];
    const char *file;
    int line;
    double sigma;              /* 0: not known */
    char unit[CFG_UNIT_MAX + 2];
} obs_col;

static void describe_columns(const cfg_ctx *ctx, obs_col *col)
{
    const fkfd_config *cfg = ctx->cfg;
    for (uint32_t j = 0; j < cfg->n_cal; j++) {
        col[j] = (obs_col){.file = ctx->file};
        snprintf(col[j].name, sizeof col[j].name, "calibration term %u", j);
    }
    for (uint32_t i = 0; i < cfg->n_sensors; i++) {
        const cfg_sensor *s = &cfg->sensors[i];
        const int c[3] = {s->bias_col, s->drift_col, s->gain_col};
        static const char *const kind[3] = {"bias", "drift", "gain"};
        static const char *const per[3] = {"", "/s", ""};
        const double sigma[3] = {s->bias_sigma, s->drift_sigma, s->gain_sigma};
        for (int a = 0; a < 3; a++) {
            if (c[a] < 0)
                continue;
            obs_col *o = &col[c[a]];
            snprintf(o->name, sizeof o->name, "%s.%s", s->name, kind[a]);
            /* the sensor's group knows its file (@include) */
            o->file = cfg_file_of(ctx, ctx->sensor_group[i]);
            o->line = s->line;
            o->sigma = sigma[a];
            if (a != 2)
                snprintf(o->unit, sizeof o->unit, "%s%s", s->unit, per[a]);
        }
    }
    for (uint32_t i = 0; i < cfg->n_common; i++) {
        const cfg_common *cm = &cfg->common[i];
        obs_col *o = &col[cm->col];
        snprintf(o->name, sizeof o->name, "%s", cm->name);
        o->file = cfg_file_of(ctx, ctx->common_group[i]);
        o->line = cm->line;
        o->sigma = cm->sigma;
        snprintf(o->unit, sizeof o->unit, "%s", cm->unit);
    }
}

/* ---- small dense algebra ------------------------------------------------- */

/* Add one row (p entries, destroyed) to the upper triangular R (p x p) by
 * Givens rotations: R'R grows by row row'. */
static void givens_add(double *R, size_t p, double *row)
{
    for (size_t k = 0; k < p; k++) {
        if (row[k] == 0)
            continue;
        double *rk = R + k * p;
        const double r = hypot(rk[k], row[k]), c = rk[k] / r, s = row[k] / r;
        rk[k] = r;
        row[k] = 0;
        for (size_t j = k + 1; j < p; j++) {
            const double x = rk[j], y = row[j];
            rk[j] = c * x + s * y;
            row[j] = c * y - s * x;
        }
    }
}

/* One-sided Jacobi: rotate the columns of G (r x c, row-major) until they
 * are orthogonal, the same rotations applied to V (c x c, starts as I).
 * Then G V0 = U diag(sigma), sigma_j the norm of column j of G. */
static void jacobi(double *G, size_t r, size_t c, double *V)
{
    for (size_t i = 0; i < c * c; i++)
        V[i] = i % (c + 1) == 0;
    for (int sweep = 0; sweep < 60; sweep++) {
        int rotated = 0;
        for (size_t p = 0; p + 1 < c; p++)
            for (size_t q = p + 1; q < c; q++) {
                double a = 0, b = 0, g = 0;
                for (size_t i = 0; i < r; i++) {
                    a += G[i * c + p] * G[i * c + p];
                    b += G[i * c + q] * G[i * c + q];
                    g += G[i * c + p] * G[i * c + q];
                }
                if (g == 0 || fabs(g) <= 1e-15 * sqrt(a * b))
                    continue;
                rotated = 1;
                const double zeta = (b - a) / (2 * g);
                const double t = (zeta >= 0 ? 1 : -1) / (fabs(zeta) + sqrt(1 + zeta * zeta));
                const double cs = 1 / sqrt(1 + t * t), sn = cs * t;
                for (size_t i = 0; i < r; i++) {
                    const double x = G[i * c + p], y = G[i * c + q];
                    G[i * c + p] = cs * x - sn * y;
                    G[i * c + q] = sn * x + cs * y;
                }
                for (size_t i = 0; i < c; i++) {
                    const double x = V[i * c + p], y = V[i * c + q];
                    V[i * c + p] = cs * x - sn * y;
                    V[i * c + q] = sn * x + cs * y;
                }
            }
        if (!rotated)
            break;
    }
}

static double col_norm(const double *G, size_t r, size_t c, size_t j)
{
    double s = 0;
    for (size_t i = 0; i < r; i++)
        s += G[i * c + j] * G[i * c + j];
    return sqrt(s);
}

/* x = R^-1 y for the leading r x r upper triangle of R (row stride ld) */
static void back_solve(const double *R, size_t ld, size_t r, double *x)
{
    for (size_t i = r; i-- > 0;) {
        double v = x[i];
        for (size_t j = i + 1; j < r; j++)
            v -= R[i * ld + j] * x[j];
        x[i] = v / R[i * ld + i];
    }
}

/* ---- the samples -------------------------------------------------------- */

typedef struct obs {
    const fkfd_config *cfg;
    cfg_ctx *ctx;
    size_t n, m, k, J;
    double *P;        /* OBS_MAX_BITS powers A^(2^b), each n x n, scaled by 2^-Pe[b] */
    int Pe[OBS_MAX_BITS];
    int bits;
    double *gaps;     /* OBS_GAPS powers A^gap[i], scaled by 2^-gap_e[i] */
    uint64_t gap[OBS_GAPS];
    int gap_e[OBS_GAPS], n_gaps;
    double gap_tmp[2 * CFG_MAX_STATES];
    double *f;        /* k x J x TERMS_MAX: F entries of each sample */
    uint32_t *tcol;   /* k x TERMS_MAX: the terms' columns */
    uint32_t *nterm;  /* k */
    obs_col *col;     /* m */
    double *scale;    /* m: a column's norm in its group's F */
    double *RS, *RH;  /* n x n */
    double *work;     /* 3 (OBS_MAX_GROUP + n)^2 */
    double *W;        /* d x m: null directions to say (keep()) */
    size_t d, cap;
    int oom, undetermined;
} obs;

static double ratio_of(const obs *o, const cfg_sensor *s)
{
    double r = s->sample_period / o->cfg->block_period;
    const double most = (double)((1u << OBS_MAX_BITS) - 1) / (double)o->J;
    return r > 1 ? fmin(r, most) : 1;
}

/* the block (1, 2, ...) of a sensor's sample j (0, 1, ...) */
static uint64_t sample_block(double ratio, size_t j)
{
    return ratio == 1 ? j + 1 : (uint64_t)ceil((double)(j + 1) * ratio - 1e-9);
}

/* out <- v M (row = 1) or M v (row = 0), renormalised: returns the
 * exponent taken out */
static int mul(size_t n, const double *M, const double *v, int row, double *out)
{
    double mx = 0;
    for (size_t i = 0; i < n; i++) {
        double s = 0;
        for (size_t j = 0; j < n; j++)
            s += row ? v[j] * M[j * n + i] : M[i * n + j] * v[j];
        out[i] = s;
        mx = fmax(mx, fabs(s));
    }
    int x = 0;
    if (mx > 0)
        frexp(mx, &x);
    for (size_t i = 0; i < n; i++)
        out[i] = ldexp(out[i], -x);
    return x;
}

/* A^g, scaled by 2^-*e: one of the gaps kept, or made from the powers and
 * kept while there is room (sensors polled alike share their gaps);
 * NULL if there is none */
static const double *gap_power(obs *o, uint64_t g, int *e)
{
    const size_t n = o->n, nn = n * n;
    for (int i = 0; i < o->n_gaps; i++)
        if (o->gap[i] == g) {
            *e = o->gap_e[i];
            return o->gaps + (size_t)i * nn;
        }
    if (o->n_gaps == OBS_GAPS)
        return NULL;
    double *M = o->gaps + (size_t)o->n_gaps * nn, *col = o->gap_tmp, *out = col + n;
    int ex = 0, first = 1;
    for (int b = 0; g >> b; b++) {
        if (!((g >> b) & 1))
            continue;
        const double *P = o->P + (size_t)b * nn;
        if (first) {
            memcpy(M, P, nn * sizeof *M);
            ex = o->Pe[b];
            first = 0;
            continue;
        }
        /* M <- P M column by column; one exponent for all: the largest */
        int top = INT32_MIN, xs[CFG_MAX_STATES];
        for (size_t j = 0; j < n; j++) {
            for (size_t i = 0; i < n; i++)
                col[i] = M[i * n + j];
            xs[j] = mul(n, P, col, 0, out);
            for (size_t i = 0; i < n; i++)
                M[i * n + j] = out[i];
            top = xs[j] > top ? xs[j] : top;
        }
        for (size_t j = 0; j < n; j++)
            for (size_t i = 0; i < n; i++)
                M[i * n + j] = ldexp(M[i * n + j], xs[j] - top);
        ex += o->Pe[b] + top;
    }
    o->gap[o->n_gaps] = g;
    o->gap_e[o->n_gaps] = ex;
    *e = ex;
    return o->gaps + (size_t)o->n_gaps++ * nn;
}

/* v <- v A^g (row = 1) or A^g v (row = 0), v scaled by 2^-e, renormalised */
static void advance(obs *o, double *v, int *e, uint64_t g, int row, double *tmp)
{
    const size_t n = o->n;
    int ge;
    const double *G = g > 1 ? gap_power(o, g, &ge) : NULL;
    if (G) {
        *e += ge + mul(n, G, v, row, tmp);
        memcpy(v, tmp, n * sizeof *v);
        return;
    }
    for (int b = 0; g; b++, g >>= 1) {
        if (!(g & 1))
            continue;
        *e += o->Pe[b] + mul(n, o->P + (size_t)b * n * n, v, row, tmp);
        memcpy(v, tmp, n * sizeof *v);
    }
}

static void make_powers(obs *o, uint64_t span)
{
    const size_t n = o->n, nn = n * n;
    o->bits = 1;
    while (o->bits < OBS_MAX_BITS && (span >> o->bits))
        o->bits++;
    memcpy(o->P, o->cfg->A, nn * sizeof *o->P);
    o->Pe[0] = 0;
    for (int b = 1; b < o->bits; b++) {
        const double *Q = o->P + (size_t)(b - 1) * nn;
        double *M = o->P + (size_t)b * nn, mx = 0;
        for (size_t i = 0; i < n; i++)
            for (size_t j = 0; j < n; j++) {
                double s = 0;
                for (size_t l = 0; l < n; l++)
                    s += Q[i * n + l] * Q[l * n + j];
                M[i * n + j] = s;
                mx = fmax(mx, fabs(s));
            }
        int x = 0;
        if (mx > 0)
            frexp(mx, &x);
        for (size_t i = 0; i < nn; i++)
            M[i] = ldexp(M[i], -x);
        o->Pe[b] = 2 * o->Pe[b - 1] + x;
    }
}

/* fixed seed: the same configuration, the same answer */
static double uniform(uint64_t *x)
{
    *x ^= *x << 13;
    *x ^= *x >> 7;
    *x ^= *x << 17;
    return (double)(*x >> 11) / 9007199254740992.0 * 2 - 1;
}

/* Every sample's F entries, along one nominal trajectory of the states
 * (blocks in order, each sensor's samples where they fall). */
static int sample_terms(obs *o)
{
    const fkfd_config *cfg = o->cfg;
    const size_t n = o->n, J = o->J;
    double st[CFG_MAX_STATES], tmp[CFG_MAX_STATES];
    uint64_t rng = 0x9e3779b97f4a7c15u, now = 1;
    int e = 0;
    for (size_t i = 0; i < n; i++)
        st[i] = cfg->states[i].initial;
    {
        double mx = 0;
        for (size_t i = 0; i < n; i++)
            mx = fmax(mx, fabs(st[i]));
        if (mx > 0) {
            frexp(mx, &e);
            for (size_t i = 0; i < n; i++)
                st[i] = ldexp(st[i], -e);
        }
    }
    size_t *next = calloc(o->k, sizeof *next);
    if (!next)
        return -1;
    for (;;) {
        uint64_t t = UINT64_MAX;
        for (size_t i = 0; i < o->k; i++)
            if (next[i] < J) {
                const uint64_t b = sample_block(ratio_of(o, &cfg->sensors[i]), next[i]);
                t = b < t ? b : t;
            }
        if (t == UINT64_MAX)
            break;
        if (t > now) {
            const uint64_t g = t - now;
            advance(o, st, &e, g, 0, tmp);
            for (size_t i = 0; i < n; i++)
                st[i] += ldexp(cfg->states[i].process_noise *
                                   sqrt(cfg->block_period * (double)g) * uniform(&rng),
                               -e);
            now = t;
        }
        double x[CFG_MAX_STATES];
        const int ee = e > 900 ? 900 : e < -900 ? -900 : e;
        for (size_t i = 0; i < n; i++)
            x[i] = ldexp(st[i], ee);
        for (size_t i = 0; i < o->k; i++) {
            const cfg_sensor *s = &cfg->sensors[i];
            if (next[i] >= J || sample_block(ratio_of(o, s), next[i]) != t)
                continue;
            fkf_term term[TERMS_MAX];
            double *f = o->f + (i * J + next[i]) * TERMS_MAX;
            o->nterm[i] =
                terms_at(cfg, s, (double)t * cfg->block_period, x, (uint32_t)n, term, f);
            for (uint32_t a = 0; a < o->nterm[i]; a++)
                o->tcol[i * TERMS_MAX + a] = term[a].col;
            next[i]++;
        }
    }
    free(next);
    return 0;
}

static void say_directions(obs *o, double *W, size_t d);

/* Room for one more null direction (o->m entries, zeroed) among those
 * said together at the end, so that directions sharing terms are said as
 * one set; beyond OBS_MAX_KEPT entries the ones kept are said first. */
static double *keep(obs *o)
{
    if ((o->d + 1) * o->m > OBS_MAX_KEPT && o->d) {
        say_directions(o, o->W, o->d);
        o->d = 0;
    }
    if (o->d == o->cap) {
        const size_t cap = o->cap ? 2 * o->cap : 8;
        double *W = realloc(o->W, cap * o->m * sizeof *W);
        if (!W) {
            o->oom = 1;
            return NULL;
        }
        o->W = W;
        o->cap = cap;
    }
    double *w = o->W + o->d++ * o->m;
    memset(w, 0, o->m * sizeof *w);
    return w;
}

/* ---- groups --------------------------------------------------------------- */

static uint32_t root(uint32_t *up, uint32_t j)
{
    while (up[j] != j)
        j = up[j] = up[up[j]];
    return j;
}

typedef struct obs_group {
    uint32_t m, rank;
    uint32_t *cols;    /* m: the group's columns, in pivot order */
    double *top;       /* rank x (m + n): R11 | R12, F columns unit norm */
} obs_group;

/* A group's rows into its square R; its F pivoted out; what is left of H
 * into RS, all of H into RH; the group's own null vectors warned about. */
static void group_reduce(obs *o, obs_group *g, const uint32_t *sensors, size_t n_sensors,
                         const int32_t *local)
{
    const size_t n = o->n, m = g->m, p = m + n, J = o->J;
    double *R = o->work, *row = R + p * p, *v = row + p, *tmp = v + n;
    memset(R, 0, p * p * sizeof *R);
    for (size_t a = 0; a < n_sensors; a++) {
        const uint32_t i = sensors[a];
        const cfg_sensor *s = &o->cfg->sensors[i];
        const double ratio = ratio_of(o, s);
        uint64_t now = 1;
        int e = 0;
        memcpy(v, s->h, n * sizeof *v);
        for (size_t j = 0; j < J; j++) {
            const uint64_t t = sample_block(ratio, j);
            advance(o, v, &e, t - now, 1, tmp);
            now = t;
            memset(row, 0, p * sizeof *row);
            const int ee = e < -OBS_MAX_EXP ? -OBS_MAX_EXP : e;
            const double *f = o->f + ((size_t)i * J + j) * TERMS_MAX;
            for (uint32_t b = 0; b < o->nterm[i]; b++)
                row[local[o->tcol[i * TERMS_MAX + b]]] += ldexp(f[b], -ee);
            for (size_t l = 0; l < n; l++)
                row[m + l] = ldexp(v[l], e - ee);
            givens_add(R, p, row);
        }
    }
    /* F columns to unit norm, then pivot them out (Householder) */
    for (size_t j = 0; j < m; j++) {
        const double nr = col_norm(R, p, p, j);
        o->scale[g->cols[j]] = nr;
        for (size_t i = 0; i < p; i++)
            R[i * p + j] = nr > 0 ? R[i * p + j] / nr : 0;
    }
    size_t r = 0;
    for (; r < m; r++) {
        size_t best = r;
        double bn = 0;
        for (size_t j = r; j < m; j++) {
            double s = 0;
            for (size_t i = r; i < p; i++)
                s += R[i * p + j] * R[i * p + j];
            if (j == r || s > bn) {
                bn = s;
                best = j;
            }
        }
        if (bn <= OBS_TOL * OBS_TOL)
            break;
        if (best != r) {
            for (size_t i = 0; i < p; i++) {
                const double x = R[i * p + r];
                R[i * p + r] = R[i * p + best];
                R[i * p + best] = x;
            }
            const uint32_t c = g->cols[r];
            g->cols[r] = g->cols[best];
            g->cols[best] = c;
        }
        /* Householder on rows r.. of column r, applied to columns r.. */
        double alpha = sqrt(bn), x0 = R[r * p + r];
        if (x0 > 0)
            alpha = -alpha;
        double *u = row; /* p entries: rows r..p-1 */
        for (size_t i = r; i < p; i++)
            u[i] = R[i * p + r];
        u[r] -= alpha;
        double un = 0;
        for (size_t i = r; i < p; i++)
            un += u[i] * u[i];
        if (un > 0)
            for (size_t j = r; j < p; j++) {
                double d = 0;
                for (size_t i = r; i < p; i++)
                    d += u[i] * R[i * p + j];
                d = 2 * d / un;
                for (size_t i = r; i < p; i++)
                    R[i * p + j] -= d * u[i];
            }
        R[r * p + r] = alpha;
        for (size_t i = r + 1; i < p; i++)
            R[i * p + r] = 0;
    }
    g->rank = (uint32_t)r;
    for (size_t i = r; i < p; i++) {
        memcpy(row, R + i * p + m, n * sizeof *row);
        givens_add(o->RS, n, row);
    }
    memcpy(g->top, R, r * p * sizeof *R);
    /* the group's own null vectors: column q against the pivoted ones */
    if (r == m)
        return;
    for (size_t q = r; q < m; q++) {
        double *c = tmp + n; /* m entries, in the group's pivot order */
        memset(c, 0, m * sizeof *c);
        for (size_t i = 0; i < r; i++)
            c[i] = -R[i * p + q];
        back_solve(R, p, r, c);
        c[q] = 1;
        double *w = keep(o);
        if (!w)
            return;
        for (size_t j = 0; j < m; j++)
            w[g->cols[j]] = c[j];
    }
}

/* ---- saying it ------------------------------------------------------------ */

/* One null direction w (o->m entries, in unit-norm columns): in words,
 * weights in the terms' own units.  linked > 0: one of that many
 * directions that share terms; then what can be determined is more than
 * a sentence about one of them says, so it only names the combination. */
static void say_direction(obs *o, const double *w, size_t linked)
{
    double mx = 0;
    for (size_t j = 0; j < o->m; j++)
        mx = fmax(mx, fabs(w[j]));
    if (mx == 0)
        return;
    /* the first 8 terms are named; equal / opposite weights are judged
     * on all of them */
    uint32_t idx[8];
    double wt[8];
    size_t nz = 0, all = 0;
    int same = 1, flip = 1;
    for (size_t j = 0; j < o->m; j++) {
        if (fabs(w[j]) <= 1e-7 * mx)
            continue;
        const double x = o->scale[j] > 0 ? w[j] / o->scale[j] : w[j];
        if (nz < 8) {
            idx[nz] = (uint32_t)j;
            wt[nz++] = x;
        }
        same &= fabs(x - wt[0]) <= 1e-6 * fabs(wt[0]);
        flip &= all == 0 || fabs(x + wt[0]) <= 1e-6 * fabs(wt[0]);
        all++;
    }
    if (all == 0)
        return;
    o->undetermined++;
    const obs_col *first = &o->col[idx[0]];
    const char *file = first->file;
    const int line = first->line;
    char text[CFG_ERROR_MAX / 2];
    size_t at = 0;
    if (all == 1 && !linked) {
        char sg[48] = "";
        if (first->sigma > 0)
            snprintf(sg, sizeof sg, " sigma %g%s%s", first->sigma, first->unit[0] ? " " : "",
                     first->unit);
        cfg_warn(o->ctx, file, line, "sensors", "%s cannot be determined: it stays at its prior%s",
                 first->name, sg);
        return;
    }
    const int equal = same && !linked, opposite = flip && all == 2 && !linked;
    if (equal || opposite) {
        for (size_t a = 0; a < nz; a++) {
            at += (size_t)snprintf(text + at, sizeof text - at, "%s%s",
                                   a == 0 ? "" : a + 1 == all ? " and " : ", ",
                                   o->col[idx[a]].name);
            if (at >= sizeof text)
                break;
        }
        if (all > nz && at < sizeof text)
            snprintf(text + at, sizeof text - at, ", ... (%zu terms)", all);
        if (equal)
            cfg_warn(o->ctx, file, line, "sensors",
                     "%s: only their difference%s can be determined; their common offset stays "
                     "at its prior",
                     text, all > 2 ? "s" : "");
        else
            cfg_warn(o->ctx, file, line, "sensors",
                     "%s: only their sum can be determined; their difference stays at its prior",
                     text);
        return;
    }
    for (size_t a = 0; a < nz && at < sizeof text; a++) {
        const double x = wt[a] / wt[0];
        const char *name = o->col[idx[a]].name;
        if (a == 0)
            at += (size_t)snprintf(text + at, sizeof text - at, "%s", name);
        else if (fabs(fabs(x) - 1) <= 1e-9)
            at += (size_t)snprintf(text + at, sizeof text - at, " %c %s", x < 0 ? '-' : '+', name);
        else
            at += (size_t)snprintf(text + at, sizeof text - at, " %c %.6g %s", x < 0 ? '-' : '+',
                                   fabs(x), name);
    }
    if (all > nz && at < sizeof text)
        snprintf(text + at, sizeof text - at, " + ... (%zu terms)", all);
    char also[64] = "";
    if (linked)
        snprintf(also, sizeof also, " (one of %zu that share terms)", linked);
    cfg_warn(o->ctx, file, line, "sensors",
             "%s: this combination cannot be determined; it stays at its prior%s", text, also);
}

/* The directions of W (d x m, rows), in reduced row echelon form (columns
 * in configuration order, so that a direction starts at its first term),
 * said one by one, each saying whether it shares terms with others. */
static void say_directions(obs *o, double *W, size_t d)
{
    const size_t m = o->m;
    for (size_t r = 0; r < d; r++) {
        double mx = 0;
        for (size_t j = 0; j < m; j++)
            mx = fmax(mx, fabs(W[r * m + j]));
        for (size_t j = 0; j < m; j++)
            W[r * m + j] = mx > 0 ? W[r * m + j] / mx : 0;
    }
    size_t r = 0;
    for (size_t j = 0; j < m && r < d; j++) {
        size_t p = r;
        for (size_t i = r + 1; i < d; i++)
            if (fabs(W[i * m + j]) > fabs(W[p * m + j]))
                p = i;
        if (fabs(W[p * m + j]) <= 1e-7)
            continue;
        for (size_t l = 0; l < m; l++) {
            const double x = W[r * m + l];
            W[r * m + l] = W[p * m + l];
            W[p * m + l] = x;
        }
        const double piv = W[r * m + j];
        for (size_t l = 0; l < m; l++)
            W[r * m + l] /= piv;
        for (size_t i = 0; i < d; i++) {
            const double f = W[i * m + j];
            if (i == r || f == 0)
                continue;
            for (size_t l = 0; l < m; l++)
                W[i * m + l] -= f * W[r * m + l];
        }
        r++;
    }
    d = r;
    for (size_t i = 0; i < d * m; i++)
        if (fabs(W[i]) <= 1e-7)
            W[i] = 0;
    /* clusters: directions linked by a shared term (union-find on rows) */
    size_t *up = malloc((d ? d : 1) * sizeof *up);
    double *C = malloc((d ? d : 1) * m * sizeof *C);
    if (!up || !C) {
        free(up);
        free(C);
        return;
    }
    for (size_t i = 0; i < d; i++)
        up[i] = i;
    for (size_t j = 0; j < m; j++) {
        size_t first = d;
        for (size_t i = 0; i < d; i++) {
            if (W[i * m + j] == 0)
                continue;
            if (first == d) {
                first = i;
                continue;
            }
            size_t a = first, b = i;
            while (up[a] != a)
                a = up[a];
            while (up[b] != b)
                b = up[b];
            up[b] = a;
        }
    }
    for (size_t i = 0; i < d; i++) {
        size_t a = i;
        while (up[a] != a)
            a = up[a];
        if (a != i)
            continue;
        size_t c = 0;
        for (size_t l = 0; l < d; l++) {
            size_t b = l;
            while (up[b] != b)
                b = up[b];
            if (b == i)
                memcpy(C + c++ * m, W + l * m, m * sizeof *C);
        }
        for (size_t l = 0; l < c; l++)
            say_direction(o, C + l * m, c > 1 ? c : 0);
    }
    free(up);
    free(C);
}

/* ---- the check ------------------------------------------------------------ */

static void warn_unmeasured_states(cfg_ctx *ctx)
{
    const fkfd_config *cfg = ctx->cfg;
    for (uint32_t k = 0; k < cfg->n_states; k++) {
        uint32_t i;
        for (i = 0; i < cfg->n_sensors && cfg->sensors[i].h[k] == 0; i++)
            ;
        if (i == cfg->n_sensors) {
            char key[96];
            snprintf(key, sizeof key, "states.%s", cfg->states[k].name);
            cfg_warn(ctx, ctx->file, ctx->state_line[k], key,
                     "no sensor measures it: only its forecast will be served");
        }
    }
}

/* The states every group's terms can absorb, and the c each needs. */
static void cross_directions(obs *o, obs_group *grp, size_t n_groups)
{
    const size_t n = o->n;
    double *RH = o->RH, *G = o->work, *V = G + n * n, *M = V + n * n, sig[CFG_MAX_STATES];
    /* the states seen at all, in unit-norm columns */
    double dn[CFG_MAX_STATES];
    for (size_t j = 0; j < n; j++) {
        dn[j] = col_norm(RH, n, n, j);
        for (size_t i = 0; i < n; i++)
            G[i * n + j] = dn[j] > 0 ? RH[i * n + j] / dn[j] : 0;
    }
    jacobi(G, n, n, V);
    double smax = 0;
    for (size_t j = 0; j < n; j++)
        smax = fmax(smax, sig[j] = col_norm(G, n, n, j));
    /* M (n x r): z -> s, the seen states with unit information */
    size_t r = 0;
    for (size_t j = 0; j < n; j++) {
        if (!(sig[j] > OBS_TOL * smax))
            continue;
        for (size_t i = 0; i < n; i++)
            M[i * n + r] = dn[i] > 0 ? V[i * n + j] / sig[j] / dn[i] : 0;
        r++;
    }
    if (r == 0)
        return;
    /* G = RS M: singular values in [0, 1], the share of a seen state
     * change that no group's terms can absorb */
    for (size_t i = 0; i < n; i++)
        for (size_t j = 0; j < r; j++) {
            double s = 0;
            for (size_t l = 0; l < n; l++)
                s += o->RS[i * n + l] * M[l * n + j];
            G[i * r + j] = s;
        }
    jacobi(G, n, r, V);
    for (size_t j = 0; j < r; j++) {
        if (col_norm(G, n, r, j) > OBS_TOL)
            continue;
        double s[CFG_MAX_STATES];
        for (size_t i = 0; i < n; i++) {
            s[i] = 0;
            for (size_t l = 0; l < r; l++)
                s[i] += M[i * n + l] * V[l * r + j];
        }
        double *w = keep(o);
        if (!w)
            return;
        for (size_t gi = 0; gi < n_groups; gi++) {
            const obs_group *g = &grp[gi];
            const size_t p = g->m + n;
            double x[OBS_MAX_GROUP];
            for (size_t i = 0; i < g->rank; i++) {
                double v = 0;
                for (size_t l = 0; l < n; l++)
                    v += g->top[i * p + g->m + l] * s[l];
                x[i] = -v;
            }
            back_solve(g->top, p, g->rank, x);
            for (size_t i = 0; i < g->rank; i++)
                w[g->cols[i]] = x[i];
        }
    }
}

void cfg_check_observability(cfg_ctx *ctx)
{
    fkfd_config *cfg = ctx->cfg;
    obs o = {.cfg = cfg, .ctx = ctx, .n = cfg->n_states, .m = cfg->n_cal, .k = cfg->n_sensors};
    o.J = o.n + OBS_EXTRA;
    cfg->obs_undetermined = -1;
    warn_unmeasured_states(ctx);
    if (cfg->n_cal == 0) {
        cfg->obs_undetermined = 0;
        return;
    }
    const size_t n = o.n, m = o.m, k = o.k, nn = n * n;
    /* groups: sensors joined by a shared term */
    uint32_t *up = malloc(m * sizeof *up), *gid = malloc(k * sizeof *gid),
             *gof = malloc(m * sizeof *gof), *order = malloc(k * sizeof *order),
             *gcols = malloc(m * sizeof *gcols);
    int32_t *local = malloc(m * sizeof *local);
    obs_group *grp = calloc(k, sizeof *grp);
    o.P = malloc((OBS_MAX_BITS + OBS_GAPS) * nn * sizeof *o.P);
    o.f = calloc(k * o.J * TERMS_MAX, sizeof *o.f);
    o.tcol = calloc(k * TERMS_MAX, sizeof *o.tcol);
    o.nterm = calloc(k, sizeof *o.nterm);
    o.col = calloc(m, sizeof *o.col);
    o.scale = calloc(m, sizeof *o.scale);
    o.RS = calloc(2 * nn, sizeof *o.RS);
    double *top = NULL;
    const char *why = "out of memory";
    if (!up || !gid || !gof || !order || !gcols || !local || !grp || !o.P || !o.f || !o.tcol ||
        !o.nterm || !o.col || !o.scale || !o.RS)
        goto skip;
    o.RH = o.RS + nn;
    o.gaps = o.P + OBS_MAX_BITS * nn;
    describe_columns(ctx, o.col);
    uint64_t span = 1;
    for (size_t i = 0; i < k; i++) {
        const uint64_t last = sample_block(ratio_of(&o, &cfg->sensors[i]), o.J - 1);
        span = last > span ? last : span;
    }
    make_powers(&o, span);
    if (sample_terms(&o))
        goto skip;
    for (uint32_t j = 0; j < m; j++)
        up[j] = j;
    for (size_t i = 0; i < k; i++)
        for (uint32_t a = 1; a < o.nterm[i]; a++)
            up[root(up, o.tcol[i * TERMS_MAX + a])] = root(up, o.tcol[i * TERMS_MAX]);
    /* group ids: one per root column, one per sensor without terms */
    size_t n_groups = 0;
    for (uint32_t j = 0; j < m; j++)
        gof[j] = UINT32_MAX;
    for (size_t i = 0; i < k; i++) {
        if (o.nterm[i] == 0) {
            gid[i] = (uint32_t)n_groups++;
            continue;
        }
        const uint32_t r = root(up, o.tcol[i * TERMS_MAX]);
        if (gof[r] == UINT32_MAX)
            gof[r] = (uint32_t)n_groups++;
        gid[i] = gof[r];
    }
    /* a group's columns, contiguous in gcols, ascending within it */
    size_t at = 0, biggest = 0, need = 0;
    for (size_t gi = 0; gi < n_groups; gi++) {
        grp[gi].cols = gcols + at;
        for (uint32_t j = 0; j < m; j++)
            if (gof[root(up, j)] == gi) {
                local[j] = (int32_t)grp[gi].m;
                gcols[at++] = j;
                grp[gi].m++;
            }
        biggest = grp[gi].m > biggest ? grp[gi].m : biggest;
        need += grp[gi].m * (grp[gi].m + n);
    }
    if (biggest > OBS_MAX_GROUP) {
        static char msg[128];
        snprintf(msg, sizeof msg, "%zu terms are shared by one group of sensors (the check stops "
                 "at %d)", biggest, OBS_MAX_GROUP);
        why = msg;
        goto skip;
    }
    top = malloc((need ? need : 1) * sizeof *top);
    o.work = malloc((3 * (biggest + n) * (biggest + n) + 4 * (biggest + n) + m + 3 * nn) *
                    sizeof *o.work);
    if (!top || !o.work)
        goto skip;
    at = 0;
    for (size_t gi = 0; gi < n_groups; gi++) {
        grp[gi].top = top + at;
        at += grp[gi].m * (grp[gi].m + n);
        size_t c = 0;
        for (size_t i = 0; i < k; i++)
            if (gid[i] == gi)
                order[c++] = (uint32_t)i;
        group_reduce(&o, &grp[gi], order, c, local);
    }
    /* RH: what RS holds plus the part of H the terms took (the top rows) */
    memcpy(o.RH, o.RS, nn * sizeof *o.RH);
    for (size_t gi = 0; gi < n_groups; gi++) {
        const size_t p = grp[gi].m + n;
        for (size_t i = 0; i < grp[gi].rank; i++) {
            double row[CFG_MAX_STATES];
            memcpy(row, grp[gi].top + i * p + grp[gi].m, n * sizeof *row);
            givens_add(o.RH, n, row);
        }
    }
    cross_directions(&o, grp, n_groups);
    if (o.oom)
        goto skip;
    say_directions(&o, o.W, o.d);
    cfg->obs_undetermined = o.undetermined;
    goto done;
skip:
    cfg_warn(ctx, ctx->file, 0, "sensors", "calibration terms not checked for observability: %s",
             why);
done:
    free(up);
    free(gid);
    free(gof);
    free(order);
    free(gcols);
    free(local);
    free(grp);
    free(o.P);
    free(o.f);
    free(o.tcol);
    free(o.nterm);
    free(o.col);
    free(o.scale);
    free(o.RS);
    free(top);
    free(o.work);
    free(o.W);
}
