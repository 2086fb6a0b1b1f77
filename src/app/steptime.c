/* steptime.c - see steptime.h */
#include "steptime.h"

#include "assembler.h"
#include "clock.h"
#include "estimator.h"
#include "snapshot.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>

static int by_time(const void *a, const void *b)
{
    const fkfd_sample *x = a, *y = b;
    if (x->t_ns != y->t_ns)
        return x->t_ns < y->t_ns ? -1 : 1;
    return x->sensor < y->sensor ? -1 : x->sensor > y->sensor;
}

/* Block k as the assembler would close it at its fullest: every sensor's
 * samples at its rate, reading what it would read at the states' initial values (kept
 * inside its range), within the block capacity the estimator is made for. */
static uint32_t fill_block(const fkfd_config *cfg, int64_t k, fkfd_sample *out, uint32_t cap)
{
    const int64_t T = llround(cfg->block_period * 1e9);
    uint32_t n = 0;
    for (uint32_t i = 0; i < cfg->n_sensors; i++) {
        const cfg_sensor *s = &cfg->sensors[i];
        /* a block holds at most one sample more than its length over
         * the period (the phase): the slowest block is the one to fit */
        double polls = floor(cfg->block_period / s->sample_period) + 1;
        uint32_t p = polls > cap ? cap : (uint32_t)polls;
        double v = 0;
        for (uint32_t q = 0; q < cfg->n_states; q++)
            v += s->h[q] * cfg->states[q].initial;
        v = fmin(fmax(v, s->range_min), s->range_max);
        for (uint32_t j = 0; j < p && n < cap; j++)
            out[n++] = (fkfd_sample){.t_ns = k * T + (int64_t)((j + 0.5) * (double)T / p),
                                     .sensor = i, .value = v};
    }
    qsort(out, n, sizeof *out, by_time);
    return n;
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}

int steptime_measure(const fkfd_config *cfg, step_time *st, char *err, size_t err_size)
{
    *st = (step_time){.limit = STEP_MAX_FRACTION * cfg->block_period};
    const uint32_t cap = est_block_capacity(cfg);
    estimator *e = est_create(cfg, NULL, err, err_size);
    fkfd_sample *samples = malloc((size_t)cap * sizeof *samples);
    fkfd_snapshot *snap = snap_alloc(cfg->n_states, cfg->n_sensors);
    if (!e || !samples || !snap) {
        if (e)
            snprintf(err, err_size, "out of memory");
        est_destroy(e);
        free(samples);
        snap_free(snap);
        return -1;
    }
    double t[STEP_TIMES];
    int64_t spent = 0;
    unsigned i, over = 0;
    for (i = 0; i < STEP_TIMES;) {
        asm_block b = {.index = i, .samples = samples};
        b.n = fill_block(cfg, i, samples, cap);
        st->rows = b.n;
        const int64_t t0 = clock_mono_ns();
        int rc = est_block(e, &b, 0, snap);
        const int64_t dt = clock_mono_ns() - t0;
        t[i++] = (double)dt / 1e9;
        if (rc != 0) {
            st->failed = rc;
            break;
        }
        /* The first also pays for the first touch of the estimator's
         * working memory: only far beyond the limit is it the verdict.
         * After it, two blocks beyond the limit are (one may have been
         * preempted on a busy machine). */
        if (i == 1 ? t[0] > 4 * st->limit : t[i - 1] > st->limit && ++over == 2)
            break;
        if (i > 1 && (spent += dt) > STEP_TIMING_NS)
            break;
    }
    st->blocks = i;
    if (i == 1) {
        st->seconds = t[0];
    } else {
        qsort(t + 1, i - 1, sizeof t[0], cmp_double);
        st->seconds = t[1 + (i - 1) / 2];
    }
    est_destroy(e);
    free(samples);
    snap_free(snap);
    return 0;
}
