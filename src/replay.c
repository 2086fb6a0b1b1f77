/* replay.c - see replay.h */
#include "replay.h"

#include "blockloop.h"
#include "csvio.h"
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

static void out_publish(void *ctx, fkfd_snapshot *snap)
{
    replay_out *o = ctx;
    csv_write_estimates(o->f, o->cfg, snap);
}

int replay_run(const fkfd_config *cfg, const char *in, const char *out, char *err,
               size_t err_size)
{
    int rc = -1;
    FILE *fi = strcmp(in, "-") == 0 ? stdin : fopen(in, "r");
    FILE *fo = NULL;
    block_loop *bl = NULL;
    replay_out ro = {snap_alloc(cfg->n_states, cfg->n_sensors, 0), NULL, cfg};
    if (!fi) {
        snprintf(err, err_size, "%s: cannot read: %s", in, strerror(errno));
        goto done;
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
    csv_reader rd;
    if (csv_open_samples(&rd, fi, in, cfg, err, err_size) != 0)
        goto done;
    bl = bl_create(cfg, (bl_output){out_begin, out_publish, &ro}, NULL, err, err_size);
    if (!bl)
        goto done;
    csv_write_estimates_header(fo, cfg);
    fkfd_sample s;
    int got;
    uint64_t samples = 0;
    while ((got = csv_next_sample(&rd, &s, err, err_size)) == 1) {
        /* simulated time: a sample at t means every block that closes by
         * t is complete */
        bl_advance(bl, s.t_ns, 0);
        bl_add(bl, &s, 0);
        samples++;
    }
    if (got < 0)
        goto done;
    bl_finish(bl);
    bl_counters c;
    bl_counters_get(bl, &c);
    pr_info("replay: %" PRIu64 " samples, %" PRIu64 " blocks, %" PRIu64 " late, %" PRIu64
            " over block capacity, %" PRIu64 " blocks not estimated",
            samples, c.blocks, c.late, c.overflow, c.block_errors);
    if (fflush(fo) != 0 || ferror(fo)) {
        snprintf(err, err_size, "%s: write error: %s", out, strerror(errno));
        goto done;
    }
    rc = 0;
done:
    bl_destroy(bl);
    snap_free(ro.snap);
    if (fi && fi != stdin)
        fclose(fi);
    if (fo && fo != stdout && fclose(fo) != 0 && rc == 0) {
        snprintf(err, err_size, "%s: write error: %s", out, strerror(errno));
        rc = -1;
    }
    return rc;
}
