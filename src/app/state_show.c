/*
 * state_show.c - `fkfd -c FILE --state [STATEFILE]`: what a state file
 * holds and what a start with this configuration would make of it, for
 * an engineer deciding whether to keep it.
 */
#include "state_show.h"

#include "carry.h"
#include "clock.h"
#include "persist.h"
#include "statefile.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

static void print_terms(const sf_sensor_rec *r)
{
    static const char *const names[3] = {"bias", "drift", "gain"};
    static const char *const units[3] = {"", "/s", ""};
    int any = 0;
    for (int a = 0; a < 3; a++) {
        if (!(r->terms & (1u << a)))
            continue;
        printf("%s %s %+.6g +- %.3g%s", any ? "," : "", names[a], r->c[a],
               sqrt(fmax(0.0, r->cov[a][a])), units[a]);
        any = 1;
    }
    if (!any)
        printf(" reference");
}

int state_show(const fkfd_config *cfg, const char *path)
{
    char dir[CFG_PATH_MAX], def[CFG_PATH_MAX + 32], err[512];
    if (!path) {
        if (!persist_dir(cfg, dir, sizeof dir)) {
            fprintf(stderr, "%s: no state directory (state.directory or $STATE_DIRECTORY); "
                            "name the file: --state=FILE\n", cfg->file);
            return -1;
        }
        snprintf(def, sizeof def, "%s/%s", dir, SF_NAME);
        path = def;
    }
    void *buf;
    size_t len;
    sf_image img;
    if (sf_read(path, SF_MAX_FILE, &buf, &len, err, sizeof err) != 0) {
        fprintf(stderr, "%s\n", err);
        return -1;
    }
    if (sf_parse(buf, len, &img, err, sizeof err) != 0) {
        fprintf(stderr, "%s: refused: %s\n", path, err);
        free(buf);
        return -1;
    }
    const sf_header *h = img.h;
    time_t saved = (time_t)(h->saved_wall_ns / 1000000000LL);
    struct tm tm;
    char when[64];
    strftime(when, sizeof when, "%Y-%m-%d %H:%M:%S UTC", gmtime_r(&saved, &tm));
    double age = (double)(clock_wall_ns() - h->saved_wall_ns) / 1e9;
    printf("%s: fkfd state, format %u, %zu bytes\n", path, h->version, len);
    printf("saved %s (%.0f s ago), %llu blocks of %g s estimated, drift time %.3f s\n", when,
           age, (unsigned long long)h->blocks, h->block_period, h->drift_time);
    const uint64_t fp = sf_model_fingerprint(cfg);
    printf("model fingerprint %016llx: %s\n", (unsigned long long)h->model_fp,
           h->model_fp == fp ? "this configuration's: restored as it is"
                             : "another configuration's: calibrations carried over by sensor");
    for (uint32_t q = 0; q < h->n_states; q++)
        printf("  state %-16s %.6g +- %.3g\n", img.states[q].name, img.states[q].value,
               img.states[q].sd);
    for (uint32_t i = 0; i < h->n_sensors; i++) {
        const sf_sensor_rec *r = &img.sensors[i];
        int here = config_sensor_index(cfg, r->name);
        const char *fate = here < 0 ? "removed"
                           : sf_sensor_identity(cfg, &cfg->sensors[here]) == r->identity
                               ? "kept"
                               : "changed: starts from its priors";
        printf("  sensor %-15s", r->name);
        print_terms(r);
        printf("  (%s)\n", fate);
    }
    carry plan;
    if (carry_plan(cfg, &img, clock_wall_ns(), 1, &plan, err, sizeof err) == 0) {
        printf("a start now: %s, %u sensors kept, %u added, %u removed; states forecast over "
               "%llu blocks\n",
               plan.exact ? "exact restore" : "carry-over", plan.kept, plan.added, plan.removed,
               (unsigned long long)plan.start.gap_blocks);
        carry_free(&plan);
    }
    free(buf);
    return 0;
}
