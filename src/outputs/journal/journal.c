/*
 * journal.c - see journal.h.
 */
#include "journal.h"

#include "log.h"

#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>

/* The bits said; SENSOR_NO_DATA is not (journal.h). */
#define WATCHED (SENSOR_STALE | SENSOR_REJECTED | SENSOR_FAULTY | SENSOR_OUT_OF_RANGE)
/* Bits that mean trouble beyond one rejected row: said as a warning. */
#define TROUBLE (SENSOR_STALE | SENSOR_FAULTY | SENSOR_OUT_OF_RANGE)

/* One sensor's, link's or the clock's lines: at most JW_BURST in a
 * window of JW_INTERVAL_S that opens with its first line; what comes
 * beyond is counted (pending) and said when the window has passed. */
typedef struct limit {
    double since_s;     /* block time the window opened */
    int open;           /* a window was opened at all */
    uint32_t lines;     /* said in this window */
    uint32_t pending;   /* changes not said */
} limit;

/* The seconds since the window opened (the span a summary covers). */
static double limit_span(const limit *l, double t)
{
    return t - l->since_s;
}

/* May a line be said now?  Opens a new window when the last has passed. */
static int limit_pass(limit *l, double t)
{
    if (!l->open || t - l->since_s >= JW_INTERVAL_S) {
        l->open = 1;
        l->since_s = t;
        l->lines = 0;
    }
    return l->lines < JW_BURST;
}

/* Would limit_pass open a new window now? */
static int limit_new_window(const limit *l, double t)
{
    return !l->open || t - l->since_s >= JW_INTERVAL_S;
}

/* Is a summary of what was not said due? */
static int limit_due(const limit *l, double t)
{
    return l->pending && t - l->since_s >= JW_INTERVAL_S;
}

static void limit_said(limit *l)
{
    l->lines++;
    l->pending = 0;
}

typedef struct jw_sensor {
    uint32_t status;    /* watched bits as last seen */
    uint32_t seen;      /* bits set in the changes not said */
    uint32_t said;      /* trouble bits said in this window */
    limit lim;
} jw_sensor;

typedef struct jw_link {
    uint64_t dropped;   /* the counter at the last block */
    uint64_t episode;   /* dropped since the drops began */
    uint64_t unsaid;    /* dropped since the last line */
    double began_s, last_drop_s;
    int dropping;
    limit lim;
} jw_link;

struct jw {
    const fkfd_config *cfg;
    uint32_t n_sensors, n_links;
    jw_sensor *sensors;
    jw_link links[CFG_MAX_LINKS];
    int64_t offset_ns;  /* the clocks' offset at the last call */
    int have_offset;
    uint64_t steps;
    int64_t unsaid_ns;  /* steps not said, summed */
    limit clock_lim;
};

jw *jw_create(const fkfd_config *cfg)
{
    jw *w = calloc(1, sizeof *w);
    if (!w)
        return NULL;
    w->cfg = cfg;
    w->n_sensors = cfg->n_sensors;
    w->n_links = cfg->n_links < CFG_MAX_LINKS ? cfg->n_links : CFG_MAX_LINKS;
    w->sensors = calloc(w->n_sensors ? w->n_sensors : 1, sizeof *w->sensors);
    if (!w->sensors) {
        free(w);
        return NULL;
    }
    return w;
}

void jw_destroy(jw *w)
{
    if (!w)
        return;
    free(w->sensors);
    free(w);
}

const char *jw_status_words(uint32_t status, char *buf, size_t size)
{
    static const struct { uint32_t bit; const char *words; } bits[] = {
        {SENSOR_STALE, "stale (no sample for stale_after)"},
        {SENSOR_REJECTED, "rejected as an outlier"},
        {SENSOR_FAULTY, "faulty (rejected block after block)"},
        {SENSOR_OUT_OF_RANGE, "out of range (implausible or not finite)"},
    };
    size_t n = 0;
    buf[0] = '\0';
    for (size_t i = 0; i < sizeof bits / sizeof bits[0]; i++)
        if (status & bits[i].bit && n < size) {
            int m = snprintf(buf + n, size - n, "%s%s", n ? ", " : "", bits[i].words);
            n += m > 0 ? (size_t)m : 0;
        }
    if (!(status & WATCHED))
        snprintf(buf, size, "ok");
    return buf;
}

/* ---- the clock ---- */

uint64_t jw_clock(jw *w, int64_t offset_ns, double t_s)
{
    int64_t step = offset_ns - w->offset_ns;
    int had = w->have_offset;
    w->offset_ns = offset_ns;
    w->have_offset = 1;
    limit *l = &w->clock_lim;
    if (had && (step > JW_STEP_NS || step < -JW_STEP_NS)) {
        w->steps++;
        double span = limit_span(l, t_s);
        uint32_t pending = l->pending;
        if (limit_pass(l, t_s)) {
            if (pending)
                pr_warning("wall clock stepped by %+.3f s (and %u steps not said, %+.3f s in "
                           "all, in the %.0f s before): blocks go on on the monotonic clock, "
                           "the published wall-clock times (time.s, utime) jump with it",
                           (double)step / 1e9, pending, (double)w->unsaid_ns / 1e9, span);
            else
                pr_warning("wall clock stepped by %+.3f s: blocks go on on the monotonic "
                           "clock, the published wall-clock times (time.s, utime) jump with it",
                           (double)step / 1e9);
            limit_said(l);
            w->unsaid_ns = 0;
        } else {
            l->pending++;
            w->unsaid_ns += step;
        }
    } else if (limit_due(l, t_s)) {
        pr_warning("wall clock stepped %u more times, %+.3f s in all, in the last %.0f s",
                   l->pending, (double)w->unsaid_ns / 1e9, limit_span(l, t_s));
        limit_pass(l, t_s);
        limit_said(l);
        w->unsaid_ns = 0;
    }
    return w->steps;
}

/* ---- sensors ---- */

static void sensor_block(jw *w, uint32_t j, uint32_t status, double t)
{
    jw_sensor *s = &w->sensors[j];
    limit *l = &s->lim;
    const char *name = w->cfg->sensors[j].name;
    char was[160], now[160], seen[160];
    status &= WATCHED;
    if (limit_new_window(l, t))
        s->said = 0;
    if (status != s->status) {
        double span = limit_span(l, t);
        uint32_t pending = l->pending;
        /* beyond the window's lines, trouble not yet said in it still is:
         * a sensor flapping between ok and rejected that then turns
         * faulty must not have that swallowed (at most 3 more lines) */
        int pass = limit_pass(l, t);
        if (pass || (status & TROUBLE & ~s->said)) {
            jw_status_words(s->status, was, sizeof was);
            jw_status_words(status, now, sizeof now);
            /* newly in trouble: a warning; rejected now and then, or better: a notice */
            int level = (status & TROUBLE & ~s->status) ? LOG_LVL_WARNING : LOG_LVL_NOTICE;
            if (pending)
                LOG_AT(level, "sensor %s: %s -> %s; %u changes before it in %.0f s not said",
                       name, was, now, pending, span);
            else
                LOG_AT(level, "sensor %s: %s -> %s", name, was, now);
            limit_said(l);
            s->seen = 0;
            s->said |= status & TROUBLE;
        } else {
            l->pending++;
            s->seen |= status;
        }
        s->status = status;
    } else if (limit_due(l, t)) {
        pr_notice("sensor %s: %u more status changes in the last %.0f s (%s among them), now %s",
                  name, l->pending, limit_span(l, t),
                  jw_status_words(s->seen, seen, sizeof seen),
                  jw_status_words(status, now, sizeof now));
        limit_pass(l, t);
        limit_said(l);
        s->seen = 0;
    }
}

/* ---- links ---- */

static void link_block(jw *w, uint32_t i, uint64_t dropped, double t)
{
    jw_link *k = &w->links[i];
    limit *l = &k->lim;
    const char *name = w->cfg->links[i].name;
    uint64_t d = dropped > k->dropped ? dropped - k->dropped : 0;
    k->dropped = dropped;
    if (d) {
        k->last_drop_s = t;
        k->unsaid += d;
        if (!k->dropping) {
            k->dropping = 1;
            k->began_s = t;
            k->episode = d;
            if (limit_pass(l, t)) {
                pr_warning("link %s: dropping samples: %" PRIu64 " lost (its queue of %u is "
                           "full: the estimator does not keep up, or queue_size is too small; "
                           "%" PRIu64 " since start)", name, d, w->cfg->queue_size, dropped);
                limit_said(l);
                k->unsaid = 0;
            } else {
                l->pending++;
            }
            return;
        }
        k->episode += d;
        if (limit_due(l, t) || (!l->pending && t - l->since_s >= JW_INTERVAL_S)) {
            pr_warning("link %s: still dropping samples: %" PRIu64 " lost in the last %.0f s (%"
                       PRIu64 " since start)", name, k->unsaid, limit_span(l, t), dropped);
            limit_pass(l, t);
            limit_said(l);
            k->unsaid = 0;
        }
        return;
    }
    if (k->dropping && t - k->last_drop_s >= JW_DROPS_QUIET_S) {
        k->dropping = 0;
        if (limit_pass(l, t)) {
            pr_notice("link %s: no samples dropped for %.0f s: %" PRIu64 " lost in the %.1f s "
                      "before (%" PRIu64 " since start)", name, t - k->last_drop_s, k->episode,
                      k->last_drop_s - k->began_s, dropped);
            limit_said(l);
            k->unsaid = 0;
        } else {
            l->pending++;
        }
        return;
    }
    if (limit_due(l, t)) {
        pr_notice("link %s: %" PRIu64 " samples dropped in the last %.0f s, %s (%" PRIu64
                  " since start)", name, k->unsaid, limit_span(l, t),
                  k->dropping ? "still dropping" : "none now", dropped);
        limit_pass(l, t);
        limit_said(l);
        k->unsaid = 0;
    }
}

void jw_block(jw *w, const fkfd_snapshot *snap)
{
    const double t = snap->time;
    uint32_t k = snap->n_sensors < w->n_sensors ? snap->n_sensors : w->n_sensors;
    for (uint32_t j = 0; j < k; j++)
        sensor_block(w, j, snap->sensors[j].status, t);
    uint32_t n = snap->n_links < w->n_links ? snap->n_links : w->n_links;
    for (uint32_t i = 0; i < n; i++)
        link_block(w, i, snap->links[i].dropped, t);
}
