/*
 * fkf_readmit.cpp - how a rejected sensor comes back (fkf.h, "Re-admission").
 *
 * Data snooping takes a row out when its misclosure does not fit; nothing
 * in the recursion ever puts a sensor's bias right again if the row is
 * out, so a sensor whose bias is far from its prior (or stepped) would be
 * rejected for ever.  Here, after each committed block, every sensor that
 * is out keeps the misclosures of its last L rejected blocks, and when
 * they say "the same offset, with the sensor's own noise" the bias term
 * is re-opened (fkf_reopen: an impulse of process noise on that term, as
 * an augmented Kalman filter would model a step), so the next rows fit
 * and the data move the bias.  A sensor whose readings simply fit again
 * needs nothing: snooping keeps its row; the block only says so.
 *
 * Runs on what the step left in scratch (Cn, Dn, Sn, the effective terms,
 * the row results), after commit: it cannot fail a step.
 */
#include "fkf_impl.hpp"

#include <cmath>
#include <cstring>

namespace fkf_core {

/* Chi-square lower 0.001 quantile (Wilson-Hilferty, as chi2_quantile_999;
 * a few per cent, 0 below about 2 degrees of freedom). */
static double chi2_quantile_001(double dof)
{
    const double z = 3.090232306167813;
    const double a = 2.0 / (9.0 * dof);
    const double t = 1.0 - a - z * std::sqrt(a);
    return t > 0 ? dof * t * t * t : 0.0;
}

/* h C h' and g S g' (g = F - h D) of row i, from the block's solution: the
 * two parts of its misclosure's variance besides the noise. */
static void misclosure_var(fkf_filter *f, const fkf_row &row, uint32_t i, double *state,
                           double *cal)
{
    const uint32_t n = f->n, m = f->m;
    const size_t T = f->max_terms;
    const MatMap Cn(f->Cn, n, n);
    const MatMap DS(f->DSn, n, m), DSD(f->DSD, n, n);
    const CVecMap h(row.h, n);
    VecMap a(f->a, n); /* scratch: a product must not allocate */
    a.noalias() = Cn * h;
    *state = h.dot(a);
    a.noalias() = DSD * h;
    const double hDSDh = h.dot(a);
    /* g S g' = F S F' - 2 F S D'h + h D S D'h, without an m-vector */
    double FSF = 0, FSDh = 0;
    for (uint32_t t = 0; t < f->rows[i].n_terms; t++) {
        const double a = f->term_coef[i * T + t];
        const uint32_t ca = f->term_col[i * T + t];
        FSDh += a * DS.col(ca).dot(h);
        for (uint32_t u = 0; u < f->rows[i].n_terms; u++)
            FSF += a * f->term_coef[i * T + u] *
                   cov_entry(f->Sn, m, f->Sn_factor, ca, f->term_col[i * T + u]);
    }
    *cal = std::fmax(0.0, FSF - 2 * FSDh + hDSDh);
}

/* This block's entry of sensor s (its rejected rows) into its ring. */
static void push_block(fkf_filter *f, const fkf_row *rows, uint32_t n_rows, uint32_t s)
{
    const uint32_t L = f->readmit_blocks;
    SensorState &ss = f->sensors[s];
    double d = 0, raw = 0, noise = 0, state = 0, cal = 0;
    uint32_t r = 0;
    for (uint32_t i = 0; i < n_rows; i++) {
        if (rows[i].sensor != s || f->row_tmp[i].reason != FKF_ROW_OUTLIER)
            continue;
        double vs, vc;
        misclosure_var(f, rows[i], i, &vs, &vc);
        const double sig = f->rows[i].sigma_used;
        d += f->row_tmp[i].residual;
        raw += rows[i].value;
        noise += sig * sig;
        state += vs;
        cal += vc;
        r++;
    }
    /* the mean of the block's rows: the noise averages down, the state
     * and calibration errors (shared by the rows) do not */
    double *e = f->rm_ring + (size_t(s) * L + ss.rm_head) * RM_FIELDS;
    e[RM_MEAN] = d / r;
    e[RM_VAR] = noise / (double(r) * r) + state / r;
    e[RM_VAR_CAL] = cal / r;
    e[RM_RAW] = raw / r;
    e[RM_RAW_VAR] = noise / (double(r) * r);
    ss.rm_head = (ss.rm_head + 1) % L;
    if (ss.rm_count < L)
        ss.rm_count++;
}

/* Over sensor s's full ring: a persistent offset with the sensor's own
 * noise?  Returns true with the offset and its variance. */
static bool step_found(const fkf_filter *f, uint32_t s, double *mean, double *var)
{
    const uint32_t L = f->readmit_blocks;
    const double *ring = f->rm_ring + size_t(s) * L * RM_FIELDS;
    double sw = 0, swd = 0, swr = 0, swrr = 0, cal = 0;
    for (uint32_t j = 0; j < L; j++) {
        const double *e = ring + size_t(j) * RM_FIELDS;
        const double w = 1.0 / e[RM_VAR], wr = 1.0 / e[RM_RAW_VAR];
        sw += w;
        swd += w * e[RM_MEAN];
        swr += wr;
        swrr += wr * e[RM_RAW];
        cal += e[RM_VAR_CAL];
    }
    const double dbar = swd / sw, rbar = swrr / swr;
    double chi2 = 0, chi2_raw = 0;
    for (uint32_t j = 0; j < L; j++) {
        const double *e = ring + size_t(j) * RM_FIELDS;
        const double dd = e[RM_MEAN] - dbar, dr = e[RM_RAW] - rbar;
        chi2 += dd * dd / e[RM_VAR];
        chi2_raw += dr * dr / e[RM_RAW_VAR];
    }
    /* the calibration error is common to the blocks: it does not average
     * down (nor does it scatter, so the chi-squares leave it out) */
    const double v = 1.0 / sw + cal / L;
    const double dof = L - 1;
    *mean = dbar;
    *var = v;
    return chi2 <= chi2_quantile_999(dof) && chi2_raw >= chi2_quantile_001(dof) &&
           std::fabs(dbar) > f->snoop_threshold * std::sqrt(v);
}

/* Sensor s had rows rejected and none used this block: a step? */
static void test_step(fkf_filter *f, uint32_t s)
{
    SensorState &ss = f->sensors[s];
    double mean, var;
    if (f->snoop_threshold <= 0 || f->bias_col[s] < 0 || ss.rm_count < f->readmit_blocks ||
        !step_found(f, s, &mean, &var))
        return;
    /* pending until the next step: changes nothing this block reads */
    if (fkf_reopen(static_cast<fkf *>(f), uint32_t(f->bias_col[s]), mean * mean + var) != FKF_OK)
        return;
    ss.step = 1;
    ss.step_size = mean;
    ss.step_sd = std::sqrt(var);
    ss.steps++;
    ss.rm_count = ss.rm_head = 0; /* the next step needs L fresh blocks */
}

void readmit_commit(fkf_filter *f, const fkf_row *rows, uint32_t n_rows)
{
    for (uint32_t s = 0; s < f->k; s++) {
        SensorState &ss = f->sensors[s];
        const uint32_t fl = f->blk_flags[s];
        ss.readmitted = ss.step = 0;
        if (fl & FLAG_USED) {
            if (ss.out) {
                ss.readmitted = 1;
                ss.readmissions++;
            }
            ss.out = 0;
            ss.rm_count = ss.rm_head = 0;
        } else if (fl & FLAG_REJECTED) {
            ss.out = 1;
            if (f->rm_ring) { /* none with a moving window */
                push_block(f, rows, n_rows, s);
                test_step(f, s);
            }
        }
    }
}

bool readmit_restorable(const fkf_filter *f, const unsigned char *payload)
{
    const size_t off = reinterpret_cast<const unsigned char *>(f->sensors) - f->persist;
    const uint32_t L = f->rm_ring ? f->readmit_blocks : 0;
    for (uint32_t s = 0; s < f->k; s++) {
        SensorState ss;
        std::memcpy(&ss, payload + off + s * sizeof(SensorState), sizeof ss);
        if (ss.rm_count > L || (L ? ss.rm_head >= L : ss.rm_head != 0))
            return false;
    }
    return true;
}

} // namespace fkf_core
