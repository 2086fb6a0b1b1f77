/*
 * test_substitute.c - the reconciled value of every sensor (h s and
 * sqrt(h Cov(s) h'), recomputed here from the snapshot's state and
 * covariance) and what is served when a reading is not believed: a stuck
 * sensor (rejected, then faulty), a reading out of range, a sensor gone
 * stale or never heard, each served as its reconciled value with the
 * reconciled sd and SENSOR_SUBSTITUTED; the good sensors keep their own
 * reading (raw - bias); a slower sensor between its samples keeps its
 * held reading without the status word flapping.
 *
 * The plant: flow = 50 + 10 sin(2 pi t / 90) m3/h, a reference REF, A
 * and B with biases +4 and -6, a slow sensor S every 5 blocks on a link of
 * its own, and D measuring flow + 2 temp (temp with its own reference T).
 * Gaussian noise of a fixed seed (printed on failure).
 */
#include "estimator.h"
#include "snapshot.h"
#include "testplant.h"
#include "unit.h"

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define PLANT                                                                                      \
    "block_period = 0.1;\n"                                                                        \
    "states = ( { name = \"flow\"; initial = 50.0; initial_sigma = 20.0; process_noise = 1.0; },\n" \
    "           { name = \"temp\"; initial = 60.0; initial_sigma = 5.0; process_noise = 0.05; } );\n" \
    "links = ( { name = \"l\"; type = \"tcp\"; poll_period = 0.1; },\n"                            \
    "          { name = \"slow\"; type = \"tcp\"; poll_period = 0.5; } );\n"                       \
    "sensors = (\n"                                                                                \
    "  { name = \"REF\"; link = \"l\"; address = 0; sigma = 0.5; measures = { flow = 1.0; };\n"     \
    "    reference = true; range = [0.0, 200.0]; },\n"                                             \
    "  { name = \"A\"; link = \"l\"; address = 2; sigma = 0.8; measures = { flow = 1.0; };\n"       \
    "    bias = 10.0; range = [0.0, 200.0]; },\n"                                                  \
    "  { name = \"B\"; link = \"l\"; address = 4; sigma = 1.0; measures = { flow = 1.0; };\n"       \
    "    bias = 10.0; range = [0.0, 200.0]; stale_after = 1.0; },\n"                              \
    "  { name = \"S\"; link = \"slow\"; address = 0; sigma = 0.8; measures = { flow = 1.0; };\n"    \
    "    bias = 10.0; stale_after = 2.0; },\n"                                                     \
    "  { name = \"T\"; link = \"l\"; address = 6; sigma = 0.1; measures = { temp = 1.0; };\n"       \
    "    reference = true; },\n"                                                                   \
    "  { name = \"D\"; link = \"l\"; address = 8; sigma = 0.5;\n"                                  \
    "    measures = { flow = 1.0; temp = 2.0; }; bias = 5.0; stale_after = 1.0; }\n"               \
    ");\n"

enum { REF, A, B, S, T, D, K };
static const double bias_true[K] = {0, 4.0, -6.0, 1.5, 0, -3.0};

static fkfd_config cfg; /* large: not on the stack */
static const unsigned seed = 20261215;
static uint64_t rng;

static double uniform(void)
{
    rng = rng * 6364136223846793005ULL + 1442695040888963407ULL;
    return ((double)(rng >> 11) + 0.5) / 9007199254740992.0;
}

static double gauss(void)
{
    return sqrt(-2 * log(uniform())) * cos(2 * M_PI * uniform());
}

static double flow_at(double t)
{
    return 50.0 + 10.0 * sin(2 * M_PI * t / 90.0);
}

static double temp_at(double t)
{
    return 60.0 + 0.5 * sin(2 * M_PI * t / 150.0);
}

static double truth(int i, double t)
{
    return i == T ? temp_at(t) : i == D ? flow_at(t) + 2 * temp_at(t) : flow_at(t);
}

/* What a test does to a sensor in a block: the reading it gives, or none. */
typedef struct feed_ctx {
    int64_t k;
    int stuck_from;           /* A stuck at its reading of this block, -1: never */
    int silent_from, silent_to; /* D gives nothing in [from, to) */
    int wild;                 /* B gives 999 (out of range) in this block, -1 */
    int b_skip_from, b_skip_to; /* B gives nothing in [from, to) */
    double stuck_value;
} feed_ctx;

static int setup(void)
{
    rng = seed;
    const fkfd_config *c = tp_load("%s", PLANT);
    if (!c)
        return -1;
    memcpy(&cfg, c, sizeof cfg);
    return 0;
}

static void step(estimator *e, feed_ctx *f, fkfd_snapshot *snap)
{
    fkfd_sample smp[K];
    uint32_t n = 0;
    const double t = (double)(f->k + 1) * 0.1;
    const int64_t t_ns = (f->k + 1) * 100000000LL - 1000;
    static const double sigma[K] = {0.5, 0.8, 1.0, 0.8, 0.1, 0.5};
    for (int i = 0; i < K; i++) {
        double v = truth(i, t) + bias_true[i] + sigma[i] * gauss();
        if (i == S && f->k % 5 != 0)
            continue;
        if (i == D && f->k >= f->silent_from && f->k < f->silent_to)
            continue;
        if (i == B && f->k >= f->b_skip_from && f->k < f->b_skip_to)
            continue;
        if (i == A && f->stuck_from >= 0 && f->k >= f->stuck_from) {
            if (f->k == f->stuck_from)
                f->stuck_value = v;
            v = f->stuck_value;
        }
        if (i == B && f->k == f->wild)
            v = 999.0;
        smp[n++] = (fkfd_sample){.t_ns = t_ns, .sensor = (uint32_t)i, .value = v};
    }
    asm_block b = {.index = f->k, .n = n, .samples = smp};
    int rc = est_block(e, &b, 0, snap);
    if (rc != 0)
        printf("    block %lld: est_block %d (seed %u)\n", (long long)f->k, rc, seed);
    f->k++;
}

/* h s and sqrt(h Cov(s) h') of sensor i, from the snapshot */
static void reconciled_of(const fkfd_snapshot *snap, int i, double *v, double *sd)
{
    const uint32_t n = snap->n_states;
    const double *h = cfg.sensors[i].h;
    double hs = 0, var = 0;
    for (uint32_t q = 0; q < n; q++) {
        hs += h[q] * snap->s[q];
        for (uint32_t p = 0; p < n; p++)
            var += h[q] * snap->cov_s[q * n + p] * h[p];
    }
    *v = hs;
    *sd = sqrt(var);
}

static void test_reconciled_is_h_s_for_every_sensor(void)
{
    CHECK(setup() == 0);
    char err[256];
    estimator *e = est_create(&cfg, NULL, err, sizeof err);
    fkfd_snapshot *snap = snap_alloc(cfg.n_states, cfg.n_sensors);
    CHECK(e && snap);
    feed_ctx f = {.stuck_from = -1, .silent_from = -1, .wild = -1, .b_skip_from = -1};
    for (int j = 0; j < 300; j++) {
        step(e, &f, snap);
        for (int i = 0; i < K; i++) {
            double v, sd;
            reconciled_of(snap, i, &v, &sd);
            CHECK_CLOSE(snap->sensors[i].reconciled, v, 1e-12);
            CHECK_CLOSE(snap->sensors[i].reconciled_sd, sd, 1e-12);
        }
    }
    /* a good plant: nothing substituted, every served value the sensor's
     * own reading (B: raw - bias), and the reconciled value within 3 sd of
     * the truth (D: a combination of two states) */
    const double t = 30.0;
    for (int i = 0; i < K; i++) {
        const snap_sensor *o = &snap->sensors[i];
        if (o->status & SENSOR_SUBSTITUTED)
            printf("    sensor %d status %u (seed %u)\n", i, o->status, seed);
        CHECK(!(o->status & SENSOR_SUBSTITUTED));
        CHECK(fabs(o->reconciled - truth(i, t)) < 3 * o->reconciled_sd);
        CHECK(o->reconciled_sd > 0);
    }
    const snap_sensor *b = &snap->sensors[B];
    CHECK_CLOSE(b->corrected, b->raw - b->bias, 1e-12);
    CHECK(b->corrected != b->reconciled);
    /* the reconciled value uses all sensors: better than B's own reading */
    CHECK(b->reconciled_sd < b->corrected_sd);
    est_destroy(e);
    snap_free(snap);
}

/* A stuck at 30 s: after detection it is rejected, then faulty; what is
 * served for it is its reconciled value with its sd and the substituted
 * bit, within 3 sd of the truth; B and REF are served as before. */
static void test_stuck_sensor_is_substituted(void)
{
    CHECK(setup() == 0);
    char err[256];
    estimator *e = est_create(&cfg, NULL, err, sizeof err);
    fkfd_snapshot *snap = snap_alloc(cfg.n_states, cfg.n_sensors);
    CHECK(e && snap);
    feed_ctx f = {.stuck_from = 300, .silent_from = -1, .wild = -1, .b_skip_from = -1};
    int substituted = 0, faulty = 0, far = 0, false_alarms = 0;
    double worst_stuck = 0;
    while (f.k < 500) {
        step(e, &f, snap);
        const snap_sensor *a = &snap->sensors[A];
        const double t = snap->time, flow = flow_at(t);
        /* B and REF: served as read, but for a false alarm of the
         * outlier test (alpha 0.001 per row) */
        for (int i = REF; i <= B; i += B - REF) { /* REF and B */
            const snap_sensor *o = &snap->sensors[i];
            CHECK(!(o->status & SENSOR_SUBSTITUTED) == !(o->status & SENSOR_REJECTED));
            false_alarms += (o->status & SENSOR_REJECTED) != 0;
            if (!(o->status & SENSOR_SUBSTITUTED))
                CHECK_CLOSE(o->corrected, o->raw - o->bias, 1e-12);
        }
        if (f.k <= 300) {
            CHECK(!(a->status & SENSOR_SUBSTITUTED));
            continue;
        }
        /* what the stuck reading would have been served as */
        worst_stuck = fmax(worst_stuck, fabs(a->raw - a->bias - flow));
        if (!(a->status & (SENSOR_REJECTED | SENSOR_FAULTY))) {
            CHECK(!(a->status & SENSOR_SUBSTITUTED));
            continue;
        }
        CHECK(a->status & SENSOR_SUBSTITUTED);
        substituted++;
        faulty += (a->status & SENSOR_FAULTY) != 0;
        double v, sd;
        reconciled_of(snap, A, &v, &sd);
        CHECK(a->corrected == a->reconciled && a->corrected_sd == a->reconciled_sd);
        CHECK_CLOSE(a->corrected, v, 1e-12);
        CHECK_CLOSE(a->corrected_sd, sd, 1e-12);
        /* honest: the truth within its sd (3 sd never, over ~170 blocks,
         * bar a rare one), and the sd is the state's, not sigma's */
        far += fabs(a->corrected - flow) > 3 * a->corrected_sd;
        CHECK(a->corrected_sd < 0.8);
    }
    printf("    A substituted in %d of 199 blocks (%d faulty), stuck reading off by up to "
           "%.2f m3/h, %d beyond 3 sd; B, REF: %d false alarms\n", substituted, faulty,
           worst_stuck, far, false_alarms);
    CHECK(false_alarms <= 5);
    CHECK(substituted > 100 && faulty > 100);
    CHECK(worst_stuck > 5.0); /* the test would see a served stuck value */
    CHECK(far <= 2);
    est_destroy(e);
    snap_free(snap);
}

/* B out of range in one block: substituted there and in the blocks after
 * without a reading; its next good reading is served again.  D silent
 * longer than stale_after: stale and substituted, then back. */
static void test_out_of_range_and_stale(void)
{
    CHECK(setup() == 0);
    char err[256];
    estimator *e = est_create(&cfg, NULL, err, sizeof err);
    fkfd_snapshot *snap = snap_alloc(cfg.n_states, cfg.n_sensors);
    CHECK(e && snap);
    feed_ctx f = {.stuck_from = -1, .silent_from = 200, .silent_to = 240, .wild = 150,
                  .b_skip_from = 151, .b_skip_to = 154};
    while (f.k < 260) {
        step(e, &f, snap);
        const int64_t k = f.k - 1;
        const snap_sensor *b = &snap->sensors[B], *d = &snap->sensors[D];
        if (k == 150)
            CHECK(b->status == (SENSOR_OUT_OF_RANGE | SENSOR_NO_DATA | SENSOR_SUBSTITUTED));
        if (k > 150 && k < 154)
            CHECK(b->status == (SENSOR_NO_DATA | SENSOR_SUBSTITUTED));
        if (k >= 150 && k < 154) {
            CHECK(b->corrected == b->reconciled && b->corrected_sd == b->reconciled_sd);
            CHECK(fabs(b->corrected - flow_at(snap->time)) < 3 * b->corrected_sd);
        }
        if (k == 154) {
            CHECK(b->status == 0);
            CHECK_CLOSE(b->corrected, b->raw - b->bias, 1e-12);
        }
        /* D: no data for stale_after (1 s, 10 blocks), then stale */
        if (k >= 200 && k < 209)
            CHECK(d->status == SENSOR_NO_DATA);
        if (k >= 211 && k < 240) {
            CHECK(d->status == (SENSOR_STALE | SENSOR_SUBSTITUTED));
            double v, sd;
            reconciled_of(snap, D, &v, &sd);
            CHECK_CLOSE(d->corrected, v, 1e-12);
            CHECK_CLOSE(d->corrected_sd, sd, 1e-12);
            CHECK(fabs(d->corrected - truth(D, snap->time)) < 3 * d->corrected_sd);
        }
        if (k >= 240)
            CHECK(!(d->status & SENSOR_SUBSTITUTED));
    }
    est_destroy(e);
    snap_free(snap);
}

/* S reads every 5th block: between its samples it is "no data", its held
 * reading served (raw - bias), never substituted, its status word only
 * ever 0 or SENSOR_NO_DATA. */
static void test_slow_sensor_holds_without_flapping(void)
{
    CHECK(setup() == 0);
    char err[256];
    estimator *e = est_create(&cfg, NULL, err, sizeof err);
    fkfd_snapshot *snap = snap_alloc(cfg.n_states, cfg.n_sensors);
    CHECK(e && snap);
    feed_ctx f = {.stuck_from = -1, .silent_from = -1, .wild = -1, .b_skip_from = -1};
    double held = NAN;
    while (f.k < 200) {
        step(e, &f, snap);
        const snap_sensor *s = &snap->sensors[S];
        CHECK(s->status == 0 || s->status == SENSOR_NO_DATA);
        CHECK_CLOSE(s->corrected, s->raw - s->bias, 1e-12);
        if (s->status == 0)
            held = s->raw;
        else
            CHECK(s->raw == held);
    }
    est_destroy(e);
    snap_free(snap);
}

/* A sensor never heard: stale from the first block, served as its
 * reconciled value (not 0). */
static void test_never_heard_is_reconciled(void)
{
    CHECK(setup() == 0);
    char err[256];
    estimator *e = est_create(&cfg, NULL, err, sizeof err);
    fkfd_snapshot *snap = snap_alloc(cfg.n_states, cfg.n_sensors);
    CHECK(e && snap);
    feed_ctx f = {.stuck_from = -1, .silent_from = 0, .silent_to = 1000, .wild = -1,
                  .b_skip_from = -1};
    while (f.k < 50)
        step(e, &f, snap);
    const snap_sensor *d = &snap->sensors[D];
    CHECK(d->status == (SENSOR_STALE | SENSOR_SUBSTITUTED));
    CHECK(d->corrected == d->reconciled && d->corrected_sd == d->reconciled_sd);
    CHECK(fabs(d->corrected - truth(D, snap->time)) < 3 * d->corrected_sd);
    est_destroy(e);
    snap_free(snap);
}

int main(void)
{
    UNIT_RUN(test_reconciled_is_h_s_for_every_sensor);
    UNIT_RUN(test_stuck_sensor_is_substituted);
    UNIT_RUN(test_out_of_range_and_stale);
    UNIT_RUN(test_slow_sensor_holds_without_flapping);
    UNIT_RUN(test_never_heard_is_reconciled);
    return unit_summary("test_substitute");
}
