/*
 * journal.c - see journal.h.
 */
#include "journal.h"

#include "log.h"

#include <inttypes.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* The states said, entering and leaving; SENSOR_NO_DATA is not
 * (journal.h). */
#define WATCHED (SENSOR_STALE | SENSOR_REJECTED | SENSOR_FAULTY | SENSOR_OUT_OF_RANGE | \
                 SENSOR_SUBSTITUTED)
/* One-block events: said in the block they are set in. */
#define EVENTS (SENSOR_READMITTED | SENSOR_STEP)
/* Out of the estimate: rejected, or faulty (which is rejected for long). */
#define OUT (SENSOR_REJECTED | SENSOR_FAULTY)
/* Bits that mean trouble beyond one rejected row: said as a warning. */
#define TROUBLE (SENSOR_STALE | SENSOR_FAULTY | SENSOR_OUT_OF_RANGE | SENSOR_STEP)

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
    uint32_t said;      /* states entered and events said in this window */
    uint32_t owed;      /* states whose entering was said: leaving them is
                           said too, past the window's lines (the journal
                           never leaves a sensor faulty that came back) */
    /* when each state began: block index (stale: block time) */
    int64_t out_since, range_since, subst_since;
    double stale_since;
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
        {SENSOR_SUBSTITUTED, "substituted (the estimate served)"},
        {SENSOR_READMITTED, "re-admitted"},
        {SENSOR_STEP, "step in its bias"},
    };
    size_t n = 0;
    buf[0] = '\0';
    for (size_t i = 0; i < sizeof bits / sizeof bits[0]; i++)
        if (status & bits[i].bit && n < size) {
            int m = snprintf(buf + n, size - n, "%s%s", n ? ", " : "", bits[i].words);
            n += m > 0 ? (size_t)m : 0;
        }
    if (!(status & (WATCHED | EVENTS)))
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

/* A line being put together in a fixed buffer: clauses joined by "; ". */
typedef struct line {
    char text[768];
    size_t n;
} line;

static void clause(line *l, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void clause(line *l, const char *fmt, ...)
{
    if (l->n + 3 >= sizeof l->text)
        return;
    if (l->n) {
        memcpy(l->text + l->n, "; ", 3);
        l->n += 2;
    }
    va_list ap;
    va_start(ap, fmt);
    int m = vsnprintf(l->text + l->n, sizeof l->text - l->n, fmt, ap);
    va_end(ap);
    if (m > 0)
        l->n += (size_t)m < sizeof l->text - l->n ? (size_t)m : sizeof l->text - l->n - 1;
}

/* "81.2 degC", "nan" */
static const char *quantity(double v, const cfg_sensor *c, char *buf, size_t size)
{
    int unit = c->unit[0] && isfinite(v);
    snprintf(buf, size, "%.6g%s%s", v, unit ? " " : "", unit ? c->unit : "");
    return buf;
}

/* "1 block", "12 blocks" */
static const char *blocks(int64_t k, char *buf, size_t size)
{
    snprintf(buf, size, "%" PRId64 " block%s", k, k == 1 ? "" : "s");
    return buf;
}

/* The plausible range, if one was configured (the default is all finite
 * values). */
static int has_range(const cfg_sensor *c)
{
    return c->range_min > -1e30 || c->range_max < 1e30;
}

/* What changed in one block, as clauses: the states entered, the states
 * left, then the block's own events. */
static void sensor_clauses(line *l, const cfg_sensor *c, const jw_sensor *s, uint32_t now,
                           const snap_sensor *v, const fkfd_snapshot *snap, uint32_t fault_blocks)
{
    uint32_t on = now & ~s->status, off = s->status & ~now;
    char val[64], sv[64], n[32];
    quantity(v->raw, c, val, sizeof val);
    if (on & SENSOR_STALE)
        clause(l, "stale (no sample for %g s, last value %s)", c->stale_after, val);
    if (on & SENSOR_OUT_OF_RANGE) {
        quantity(v->range_value, c, sv, sizeof sv);
        if (has_range(c) && isfinite(v->range_value))
            clause(l, "out of range (value %s, plausible [%g, %g]%s%s)", sv, c->range_min,
                   c->range_max, c->unit[0] ? " " : "", c->unit);
        else
            clause(l, "out of range (value %s: not finite)", sv);
    }
    if (on & SENSOR_FAULTY)
        clause(l, "faulty (rejected %u blocks in a row; w = %.1f, value %s)", fault_blocks,
               v->w, val);
    else if (on & SENSOR_REJECTED)
        clause(l, "rejected (w = %.1f, value %s)", v->w, val);
    if (on & SENSOR_SUBSTITUTED)
        clause(l, "substituted (served %s +- %.3g, the estimate from the other sensors)",
               quantity(v->corrected, c, sv, sizeof sv), v->corrected_sd);

    if (off & SENSOR_STALE)
        clause(l, "samples again after %.1f s stale (value %s)", snap->time - s->stale_since,
               val);
    if (off & SENSOR_OUT_OF_RANGE)
        clause(l, "back in range after %s (value %s)",
               blocks(snap->block_index - s->range_since, n, sizeof n), val);
    if ((off & OUT) && !(now & OUT))
        clause(l, "%sused again after %s (w = %.1f, value %s)",
               now & SENSOR_READMITTED ? "re-admitted: " : "",
               blocks(snap->block_index - s->out_since, n, sizeof n), v->w, val);
    else if (off & SENSOR_FAULTY)
        clause(l, "no longer faulty, still rejected (w = %.1f, value %s)", v->w, val);
    if (off & SENSOR_SUBSTITUTED)
        clause(l, "its own value served again after %s",
               blocks(snap->block_index - s->subst_since, n, sizeof n));

    if ((now & SENSOR_READMITTED) && !((off & OUT) && !(now & OUT)))
        clause(l, "re-admitted (w = %.1f, value %s)", v->w, val);
    if (now & SENSOR_STEP)
        clause(l, "step in its bias found: bias now %s +- %.3g, its uncertainty re-opened",
               quantity(v->bias, c, sv, sizeof sv), v->bias_sd);
}

/* When each state began, for the lines that say how long it lasted. */
static void sensor_since(jw_sensor *s, uint32_t now, const fkfd_snapshot *snap)
{
    uint32_t on = now & ~s->status;
    if (on & SENSOR_STALE)
        s->stale_since = snap->time;
    if (on & SENSOR_OUT_OF_RANGE)
        s->range_since = snap->block_index;
    if ((now & OUT) && !(s->status & OUT))
        s->out_since = snap->block_index;
    if (on & SENSOR_SUBSTITUTED)
        s->subst_since = snap->block_index;
}

static void sensor_block(jw *w, uint32_t j, const fkfd_snapshot *snap)
{
    jw_sensor *s = &w->sensors[j];
    limit *l = &s->lim;
    const cfg_sensor *c = &w->cfg->sensors[j];
    const snap_sensor *v = &snap->sensors[j];
    const double t = snap->time;
    char now_words[160], seen[160];
    uint32_t status = v->status & WATCHED, events = v->status & EVENTS;
    if (limit_new_window(l, t))
        s->said = 0;
    if (status != s->status || events) {
        double span = limit_span(l, t);
        uint32_t pending = l->pending;
        uint32_t news = (status | events) & ~s->status;
        uint32_t gone = s->status & ~status;
        /* beyond the window's lines, a state entered or an event not yet
         * said in it still is: a sensor flapping between ok and rejected
         * that then turns faulty, or is re-admitted, must not have that
         * swallowed (at most one line more for each kind); and leaving a
         * state whose entering was said is (at most one line per line
         * said entering: still bounded) */
        int pass = limit_pass(l, t);
        if (pass || (news & ~s->said) || (gone & s->owed)) {
            line ln = {.n = 0};
            sensor_clauses(&ln, c, s, status | events, v, snap, w->cfg->fault_blocks);
            /* newly in trouble: a warning; rejected now and then, or better: a notice */
            int level = (news & TROUBLE) ? LOG_LVL_WARNING : LOG_LVL_NOTICE;
            if (pending)
                LOG_AT(level, "sensor %s: %s; %u changes before it in %.0f s not said",
                       c->name, ln.text, pending, span);
            else
                LOG_AT(level, "sensor %s: %s", c->name, ln.text);
            limit_said(l);
            s->seen = 0;
            s->said |= news;
            s->owed = (s->owed & ~gone) | (news & WATCHED);
        } else {
            l->pending++;
            s->seen |= status | events;
        }
        sensor_since(s, status, snap);
        s->status = status;
    } else if (limit_due(l, t)) {
        pr_notice("sensor %s: %u more status changes in the last %.0f s (%s among them), now %s",
                  c->name, l->pending, limit_span(l, t),
                  jw_status_words(s->seen, seen, sizeof seen),
                  jw_status_words(status, now_words, sizeof now_words));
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
        sensor_block(w, j, snap);
    uint32_t n = snap->n_links < w->n_links ? snap->n_links : w->n_links;
    for (uint32_t i = 0; i < n; i++)
        link_block(w, i, snap->links[i].dropped, t);
}
