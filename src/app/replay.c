/* replay.c - see replay.h */
#include "replay.h"
#include "lcm/lcm_config.h"

#include "blockloop.h"
#include "csv_in.h"
#include "csv/csvio.h"
#include "lcmlog.h"
#include "log.h"

#include <errno.h>
#include <inttypes.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct replay_out {
    fkfd_snapshot *snap;
    FILE *f;
    const fkfd_config *cfg;
    const block_loop *bl;
    csv_cov cov;               /* --output-covariance: its buffers (NULL: off) */
    double *cov_buf;
} replay_out;

static fkfd_snapshot *out_begin(void *ctx)
{
    return ((replay_out *)ctx)->snap;
}

static void out_publish(void *ctx, fkfd_snapshot *snap, const asm_block *block)
{
    replay_out *o = ctx;
    (void)block;
    if (o->cov_buf)
        est_covariances(bl_estimator(o->bl), o->cov_buf, o->cov_buf + (size_t)o->cov.n * o->cov.n,
                        o->cov_buf + (size_t)o->cov.n * o->cov.n + (size_t)o->cov.m * o->cov.m);
    csv_write_estimates(o->f, o->cfg, snap, o->cov_buf ? &o->cov : NULL);
}

/* Where the samples come from, in their recorded order: a CSV file or an
 * LCM log.  Both feed the one loop in replay_samples(). */
typedef struct sample_source {
    /* 1 and *s, 0 at the end, -1 with err */
    int (*next)(void *ctx, fkfd_sample *s, char *err, size_t err_size);
    /* where the last sample came from: "FILE:LINE", "FILE: event N" */
    void (*where)(const void *ctx, char *buf, size_t size);
    void *ctx;
} sample_source;

static int csv_source(void *ctx, fkfd_sample *s, char *err, size_t err_size)
{
    return csv_in_next(ctx, s, err, err_size);
}

static void csv_where(const void *ctx, char *buf, size_t size)
{
    csv_in_where(ctx, buf, size);
}

static int lcm_source(void *ctx, fkfd_sample *s, char *err, size_t err_size)
{
    return ll_next(ctx, s, err, err_size);
}

static void lcm_where(const void *ctx, char *buf, size_t size)
{
    ll_where(ctx, buf, size);
}

/* The last time whose block can still close in int64 nanoseconds (its
 * close time (k + 1) T + grace, and the next block's, must not wrap). */
static int64_t last_time(const fkfd_config *cfg)
{
    const int64_t T = llround(cfg->block_period * 1e9), grace = llround(cfg->grace * 1e9);
    return ((INT64_MAX - grace) / T - 2) * T;
}

/* Samples in, estimates out.  A stretch without samples longer than
 * max_gap (from t0 to the first sample, or between two) is not replayed
 * block by block: its blocks are skipped as one gap (the states are
 * forecast over it, as over a restart's downtime), said with where it is
 * and counted; a damaged time would otherwise have the replay write every
 * empty block up to it. */
static int replay_samples(const fkfd_config *cfg, sample_source src, const replay_opts *opt,
                          replay_out *ro, char *err, size_t err_size)
{
    bl_output out = {.begin = out_begin, .publish = out_publish, .ctx = ro};
    block_loop *bl = bl_create(cfg, NULL, out, err, err_size);
    if (!bl)
        return -1;
    ro->bl = bl;
    if (opt->output_covariance) {
        const size_t n = cfg->n_states, m = est_n_cal(bl_estimator(bl));
        ro->cov = (csv_cov){.n = (uint32_t)n, .m = (uint32_t)m};
        ro->cov_buf = calloc(n * n + m * m + n * m, sizeof(double));
        if (!ro->cov_buf) {
            snprintf(err, err_size, "out of memory (--output-covariance: %zu values)",
                     n * n + m * m + n * m);
            bl_destroy(bl);
            return -1;
        }
        ro->cov.cov_s = ro->cov_buf;
        ro->cov.cov_c = ro->cov_buf + n * n;
        ro->cov.cov_sc = ro->cov_buf + n * n + m * m;
    }
    csv_write_estimates_header(ro->f, cfg, ro->cov_buf ? &ro->cov : NULL);
    const int64_t t_max = last_time(cfg);
    const double gap_max = opt->max_gap;
    char where[CFG_PATH_MAX + 64], t1[32], t2[32];
    fkfd_sample s;
    int got;
    int64_t last_t = 0;
    uint64_t samples = 0, gaps = 0, gap_blocks = 0;
    while ((got = src.next(src.ctx, &s, err, err_size)) == 1) {
        if (s.t_ns > t_max) {
            src.where(src.ctx, where, sizeof where);
            csv_format_time(t1, sizeof t1, s.t_ns);
            csv_format_time(t2, sizeof t2, t_max);
            snprintf(err, err_size, "%s: time %s s beyond the last block fkfd can close (%s s)",
                     where, t1, t2);
            got = -1;
            break;
        }
        const double gap = (s.t_ns - last_t) * 1e-9;
        if (gap > gap_max) {
            uint64_t n;
            src.where(src.ctx, where, sizeof where);
            csv_format_time(t1, sizeof t1, last_t);
            int rc = bl_skip_to(bl, s.t_ns, &n);
            if (rc != 0) {
                snprintf(err, err_size, "%s: a gap of %.3f s (after %s s): the states cannot "
                         "be forecast over it: %s",
                         where, gap, t1, fkf_strerror(rc));
                got = -1;
                break;
            }
            if (n > 0) {
                gaps++;
                gap_blocks += n;
                pr_warning("%s: a gap of %.3f s without samples (after %s s, beyond "
                           "--max-gap %g s): its %" PRIu64 " blocks skipped, the states "
                           "forecast over them",
                           where, gap, t1, gap_max, n);
            }
        }
        if (s.t_ns > last_t)
            last_t = s.t_ns;
        /* simulated time: a sample at t means every block that closes by
         * t is complete */
        bl_advance(bl, s.t_ns, 0);
        bl_add(bl, &s, 0);
        samples++;
    }
    if (got == 0) {
        bl_finish(bl);
        bl_counters c;
        bl_counters_get(bl, &c);
        pr_info("replay: %" PRIu64 " samples, %" PRIu64 " blocks, %" PRIu64 " late, %" PRIu64
                " over block capacity, %" PRIu64 " blocks not estimated, %" PRIu64
                " gaps beyond --max-gap (%" PRIu64 " blocks skipped)",
                samples, c.blocks, c.late, c.overflow, c.block_errors, gaps, gap_blocks);
    }
    bl_destroy(bl);
    free(ro->cov_buf);
    ro->cov_buf = NULL;
    return got < 0 ? -1 : 0;
}

/* What an LCM log held besides the samples, and what it lacked: a replay
 * equals the live run only if no block is missing. */
static void report_log(const ll_reader *lr, const fkfd_config *cfg, const char *in)
{
    ll_counts c;
    ll_counts_get(lr, &c);
    const char *ch = lcm_config_of(cfg)->samples_channel;
    pr_info("replay: %s: %" PRIu64 " events, %" PRIu64 " fkf.samples_t on %s, %" PRIu64
            " on other channels ignored",
            in, c.events, c.sample_events, ch, c.ignored);
    if (c.sample_events == 0)
        pr_warning("%s: no fkf.samples_t on channel %s (was lcm.publish_samples on, and "
                   "lcm.samples_channel the same?)",
                   in, ch);
    if (c.first_block > 0)
        pr_warning("%s: the samples start at block %" PRId64 ", not 0: the earlier blocks are "
                   "not in the log, so the estimates differ from the live ones",
                   in, c.first_block);
    if (c.missing_blocks)
        pr_warning("%s: %" PRIu64 " blocks missing between events (missed by the publisher, "
                   "see health_t.lcm_missed_blocks, or lost on the way): the estimates differ "
                   "from the live ones after the first gap",
                   in, c.missing_blocks);
    if (c.truncated)
        pr_warning("%s: the end of the file is not a complete event (ignored: the logger "
                   "stopped while writing?)",
                   in);
    if (c.damaged)
        pr_warning("%s: %" PRIu64 " damaged events skipped (%" PRIu64 " bytes): the estimates "
                   "differ from the live ones after the first",
                   in, c.damaged, c.skipped_bytes);
}

void replay_opts_default(replay_opts *o)
{
    o->max_gap = REPLAY_MAX_GAP_DEFAULT;
    o->output_covariance = 0;
}

int replay_run(const fkfd_config *cfg, const char *in, const char *out, char *err,
               size_t err_size)
{
    replay_opts o;
    replay_opts_default(&o);
    return replay_run_opts(cfg, in, out, &o, err, err_size);
}

int replay_run_opts(const fkfd_config *cfg, const char *in, const char *out,
                    const replay_opts *opt, char *err, size_t err_size)
{
    int rc = -1;
    const int is_log = strcmp(in, "-") != 0 && ll_is_log(in);
    FILE *fi = NULL, *fo = NULL;
    ll_reader *lr = NULL;
    csv_in_reader rd;
    replay_out ro = {.snap = snap_alloc(cfg->n_states, cfg->n_sensors), .cfg = cfg};
    if (is_log) {
        lr = ll_open(in, cfg, err, err_size);
        if (!lr)
            goto done;
    } else {
        fi = strcmp(in, "-") == 0 ? stdin : fopen(in, "r");
        if (!fi) {
            snprintf(err, err_size, "%s: cannot read: %s", in, strerror(errno));
            goto done;
        }
    }
    fo = strcmp(out, "-") == 0 ? stdout : fopen(out, "w");
    if (!fo) {
        snprintf(err, err_size, "%s: cannot write: %s", out, strerror(errno));
        goto done;
    }
    if (!ro.snap) {
        snprintf(err, err_size, "out of memory");
        goto done;
    }
    ro.f = fo;
    sample_source src = {lcm_source, lcm_where, lr};
    if (!is_log) {
        if (csv_in_open(&rd, fi, in, cfg, err, err_size) != 0)
            goto done;
        src = (sample_source){csv_source, csv_where, &rd};
    }
    if (replay_samples(cfg, src, opt, &ro, err, err_size) != 0)
        goto done;
    if (lr)
        report_log(lr, cfg, in);
    if (fflush(fo) != 0 || ferror(fo)) {
        snprintf(err, err_size, "%s: write error: %s", out, strerror(errno));
        goto done;
    }
    rc = 0;
done:
    ll_close(lr);
    snap_free(ro.snap);
    if (fi && fi != stdin)
        fclose(fi);
    if (fo && fo != stdout && fclose(fo) != 0 && rc == 0) {
        snprintf(err, err_size, "%s: write error: %s", out, strerror(errno));
        rc = -1;
    }
    return rc;
}
