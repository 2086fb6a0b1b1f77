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
#include <stdio.h>
#include <string.h>

typedef struct replay_out {
    fkfd_snapshot *snap;
    FILE *f;
    const fkfd_config *cfg;
} replay_out;

static fkfd_snapshot *out_begin(void *ctx)
{
    return ((replay_out *)ctx)->snap;
}

static void out_publish(void *ctx, fkfd_snapshot *snap, const asm_block *block)
{
    replay_out *o = ctx;
    (void)block;
    csv_write_estimates(o->f, o->cfg, snap);
}

/* Where the samples come from, in their recorded order: a CSV file or an
 * LCM log.  Both feed the one loop in replay_samples(). */
typedef struct sample_source {
    /* 1 and *s, 0 at the end, -1 with err */
    int (*next)(void *ctx, fkfd_sample *s, char *err, size_t err_size);
    void *ctx;
} sample_source;

static int csv_source(void *ctx, fkfd_sample *s, char *err, size_t err_size)
{
    return csv_in_next(ctx, s, err, err_size);
}

static int lcm_source(void *ctx, fkfd_sample *s, char *err, size_t err_size)
{
    return ll_next(ctx, s, err, err_size);
}

static int replay_samples(const fkfd_config *cfg, sample_source src, replay_out *ro, char *err,
                          size_t err_size)
{
    bl_output out = {.begin = out_begin, .publish = out_publish, .ctx = ro};
    block_loop *bl = bl_create(cfg, NULL, out, err, err_size);
    if (!bl)
        return -1;
    csv_write_estimates_header(ro->f, cfg);
    fkfd_sample s;
    int got;
    uint64_t samples = 0;
    while ((got = src.next(src.ctx, &s, err, err_size)) == 1) {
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
                " over block capacity, %" PRIu64 " blocks not estimated",
                samples, c.blocks, c.late, c.overflow, c.block_errors);
    }
    bl_destroy(bl);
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
}

int replay_run(const fkfd_config *cfg, const char *in, const char *out, char *err,
               size_t err_size)
{
    int rc = -1;
    const int is_log = strcmp(in, "-") != 0 && ll_is_log(in);
    FILE *fi = NULL, *fo = NULL;
    ll_reader *lr = NULL;
    csv_in_reader rd;
    replay_out ro = {snap_alloc(cfg->n_states, cfg->n_sensors), NULL, cfg};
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
    sample_source src = {lcm_source, lr};
    if (!is_log) {
        if (csv_in_open(&rd, fi, in, cfg, err, err_size) != 0)
            goto done;
        src = (sample_source){csv_source, &rd};
    }
    if (replay_samples(cfg, src, &ro, err, err_size) != 0)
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
