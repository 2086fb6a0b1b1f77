/*
 * lcmmsg.c - see lcmmsg.h.
 *
 * Every array of the three messages lives in one allocation, laid out by
 * layout() (arena.h): once to measure, once to place.  Names are copied
 * from the configuration, so the messages' char* fields point at memory
 * of ours rather than at a const configuration.
 */
#include "lcmmsg.h"

#include "arena.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef struct lm_shape {
    lm_msgs *m;
    uint32_t n, k, L, S, C;
} lm_shape;

/* every array on 8 bytes, the widest element here, so that the layout's
 * size does not depend on the order of the narrow ones */
static void *take(arena *c, size_t count, size_t size)
{
    return arena_take(c, count, size, 8);
}

/* The sizes are bounded by the configuration's limits (CFG_MAX_*, the
 * block capacity's 65536), far from any overflow. */
static void layout(arena *c, void *ctx)
{
    const lm_shape *sh = ctx;
    lm_msgs *m = sh->m;
    const uint32_t n = sh->n, k = sh->k, L = sh->L, S = sh->S, C = sh->C;
    fkf_estimate_t *e = &m->est;
    fkf_health_t *h = &m->health;
    fkf_samples_t *s = &m->samples;
    m->names = take(c, (size_t)n + k + L + 1 + C, CFG_NAME_MAX); /* + "?", commons last */
    m->cov = take(c, (size_t)n * n, sizeof(double));
    e->state_name = take(c, n, sizeof(char *));
    e->state = take(c, n, sizeof(double));
    e->state_sd = take(c, n, sizeof(double));
    e->state_cov = take(c, n, sizeof(double *));
    e->sensor_name = take(c, k, sizeof(char *));
    double **const kd[] = {&e->corrected, &e->corrected_sd, &e->reconciled, &e->reconciled_sd,
                           &e->raw,       &e->bias,         &e->bias_sd,    &e->drift,
                           &e->drift_sd,  &e->gain,         &e->gain_sd,    &e->w,
                           &e->variance_factor};
    for (size_t i = 0; i < sizeof kd / sizeof kd[0]; i++)
        *kd[i] = take(c, k, sizeof(double));
    e->sensor_status = take(c, k, sizeof(int32_t));
    e->rows = take(c, k, sizeof(int32_t));
    h->link_name = take(c, L, sizeof(char *));
    h->link_connected = take(c, L, sizeof(int8_t));
    int64_t **const ld[] = {&h->requests,  &h->responses, &h->timeouts,
                            &h->exceptions, &h->bad_data, &h->reconnects,
                            &h->samples,   &h->queue_drops, &h->skipped_polls,
                            &h->exchanges, &h->exchange_sum_us, &h->exchange_max_us};
    for (size_t i = 0; i < sizeof ld / sizeof ld[0]; i++)
        *ld[i] = take(c, L, sizeof(int64_t));
    s->t_ns = take(c, S, sizeof(int64_t));
    s->sensor = take(c, S, sizeof(char *));
    s->value = take(c, S, sizeof(double));
    e->common_name = take(c, C, sizeof(char *));
    e->common = take(c, C, sizeof(double));
    e->common_sd = take(c, C, sizeof(double));
}

size_t lm_memory(const fkfd_config *cfg, uint32_t max_samples)
{
    lm_msgs m;
    lm_shape sh = {&m, cfg->n_states, cfg->n_sensors, cfg->n_links, max_samples, cfg->n_common};
    return arena_size_of(layout, &sh);
}

static void set_name(char *dst, const char *src)
{
    snprintf(dst, CFG_NAME_MAX, "%s", src);
}

int lm_init(lm_msgs *m, const fkfd_config *cfg, uint32_t max_samples)
{
    const uint32_t n = cfg->n_states, k = cfg->n_sensors, L = cfg->n_links;
    memset(m, 0, sizeof *m);
    lm_shape sh = {m, n, k, L, max_samples, cfg->n_common};
    if (!arena_alloc(layout, &sh, NULL)) {
        memset(m, 0, sizeof *m); /* the measuring pass's NULLs: lm_free-able */
        return -1;
    }
    m->max_samples = max_samples;

    fkf_estimate_t *e = &m->est;
    fkf_health_t *h = &m->health;
    e->n_states = (int32_t)n;
    e->n_sensors = (int32_t)k;
    h->n_links = (int32_t)L;
    for (uint32_t i = 0; i < n; i++) {
        set_name(m->names[i], cfg->states[i].name);
        e->state_name[i] = m->names[i];
        e->state_cov[i] = m->cov + (size_t)i * n;
    }
    size_t longest = 0;
    char *longest_name = m->names[n + k + L];
    set_name(longest_name, "?");
    for (uint32_t j = 0; j < k; j++) {
        set_name(m->names[n + j], cfg->sensors[j].name);
        e->sensor_name[j] = m->names[n + j];
        if (strlen(e->sensor_name[j]) > longest) {
            longest = strlen(e->sensor_name[j]);
            longest_name = e->sensor_name[j];
        }
    }
    for (uint32_t l = 0; l < L; l++) {
        set_name(m->names[n + k + l], cfg->links[l].name);
        h->link_name[l] = m->names[n + k + l];
    }
    e->n_common = (int32_t)cfg->n_common;
    for (uint32_t i = 0; i < cfg->n_common; i++) {
        set_name(m->names[n + k + L + 1 + i], cfg->common[i].name);
        e->common_name[i] = m->names[n + k + L + 1 + i];
    }

    /* The largest encoding: estimate and health have a fixed size for a
     * configuration; samples at most max_samples of the longest name. */
    fkf_samples_t *s = &m->samples;
    s->n = (int32_t)max_samples;
    for (uint32_t i = 0; i < max_samples; i++)
        s->sensor[i] = longest_name;
    int se = fkf_samples_t_encoded_size(s);
    s->n = 0;
    int ee = fkf_estimate_t_encoded_size(e), he = fkf_health_t_encoded_size(h);
    int most = ee > he ? ee : he;
    m->max_encoded = (size_t)(most > se ? most : se);
    return 0;
}

void lm_free(lm_msgs *m)
{
    /* names is the start of the one allocation */
    free(m->names);
    memset(m, 0, sizeof *m);
}

static int64_t wall_us(double wall_time)
{
    /* 1e17 us is year 5138: anything beyond is not a clock reading */
    if (!(fabs(wall_time) < 1e11))
        return 0;
    return (int64_t)llround(wall_time * 1e6);
}

void lm_fill_estimate(lm_msgs *m, const fkfd_snapshot *snap)
{
    fkf_estimate_t *e = &m->est;
    const uint32_t n = (uint32_t)e->n_states, k = (uint32_t)e->n_sensors;
    /* a snapshot of another shape (never in fkfd) fills what both have */
    const uint32_t cn = snap->n_states < n ? snap->n_states : n;
    const uint32_t ck = snap->n_sensors < k ? snap->n_sensors : k;
    e->utime = wall_us(snap->wall_time);
    e->block = (int64_t)snap->block;
    e->block_index = snap->block_index;
    e->time = snap->time;
    e->status = (int32_t)snap->status;
    e->rows_used = (int32_t)snap->rows_used;
    e->rows_rejected = (int32_t)snap->rows_rejected;
    e->rows_skipped = (int32_t)snap->rows_skipped;
    e->chi2 = snap->chi2;
    e->redundancy = snap->redundancy;
    memset(e->state, 0, n * sizeof(double));
    memset(e->state_sd, 0, n * sizeof(double));
    memset(m->cov, 0, (size_t)n * n * sizeof(double));
    for (uint32_t i = 0; i < cn; i++) {
        e->state[i] = snap->s[i];
        e->state_sd[i] = snap->s_sd[i];
        memcpy(e->state_cov[i], snap->cov_s + (size_t)i * snap->n_states, cn * sizeof(double));
    }
    for (uint32_t j = 0; j < k; j++) {
        static const snap_sensor none;
        const snap_sensor *o = j < ck ? &snap->sensors[j] : &none;
        e->corrected[j] = o->corrected;
        e->corrected_sd[j] = o->corrected_sd;
        e->reconciled[j] = o->reconciled;
        e->reconciled_sd[j] = o->reconciled_sd;
        e->raw[j] = o->raw;
        e->bias[j] = o->bias;
        e->bias_sd[j] = o->bias_sd;
        e->drift[j] = o->drift;
        e->drift_sd[j] = o->drift_sd;
        e->gain[j] = o->gain;
        e->gain_sd[j] = o->gain_sd;
        e->w[j] = o->w;
        e->variance_factor[j] = o->variance_factor;
        e->sensor_status[j] = (int32_t)o->status;
        e->rows[j] = (int32_t)o->rows;
    }
    for (uint32_t i = 0; i < (uint32_t)e->n_common; i++) {
        e->common[i] = i < snap->n_common ? snap->common[i] : 0;
        e->common_sd[i] = i < snap->n_common ? snap->common_sd[i] : 0;
    }
}

void lm_fill_health(lm_msgs *m, const fkfd_snapshot *snap, const lm_stats *st)
{
    fkf_health_t *h = &m->health;
    const uint32_t L = (uint32_t)h->n_links;
    h->utime = wall_us(snap->wall_time);
    h->block = (int64_t)snap->block;
    for (uint32_t l = 0; l < L; l++) {
        static const link_stats none;
        const link_stats *c = l < st->n_links ? &st->link[l] : &none;
        h->link_connected[l] = c->connected ? 1 : 0;
        h->requests[l] = (int64_t)c->requests;
        h->responses[l] = (int64_t)c->responses;
        h->timeouts[l] = (int64_t)c->timeouts;
        h->exceptions[l] = (int64_t)c->exceptions;
        h->bad_data[l] = (int64_t)c->bad_data;
        h->reconnects[l] = (int64_t)c->reconnects;
        h->samples[l] = (int64_t)c->samples;
        h->queue_drops[l] = l < st->n_links ? (int64_t)st->queue_drops[l] : 0;
        h->skipped_polls[l] = (int64_t)c->skipped;
        h->exchanges[l] = (int64_t)c->exchanges;
        h->exchange_sum_us[l] = (int64_t)(c->exchange_sum_ns / 1000);
        h->exchange_max_us[l] = (int64_t)(c->exchange_max_ns / 1000);
    }
    h->late_samples = (int64_t)snap->late_samples;
    h->overflow_samples = (int64_t)st->overflow;
    /* the block's own: exact for this block, a refused one included */
    h->block_errors = (int64_t)snap->block_errors;
    h->block_error = snap->error;
    /* the snapshot's per-sensor totals since start, summed */
    uint64_t range = 0, outlier = 0;
    for (uint32_t j = 0; j < snap->n_sensors; j++) {
        range += snap->sensors[j].rejected_range;
        outlier += snap->sensors[j].rejected_outlier;
    }
    h->rejected_range = (int64_t)range;
    h->rejected_outlier = (int64_t)outlier;
    const server_stats *sv = &st->server;
    int on = st->have_server;
    h->server_requests = on ? (int64_t)sv->requests : 0;
    h->server_exceptions = on ? (int64_t)sv->exceptions : 0;
    /* clients connected now: what an operator watching the server asks */
    h->server_clients = on ? (int64_t)sv->clients : 0;
    h->server_accepted = on ? (int64_t)sv->accepted : 0;
    h->server_refused = on ? (int64_t)sv->refused : 0;
    h->server_timed_out = on ? (int64_t)sv->timed_out : 0;
    h->server_evicted = on ? (int64_t)sv->evicted : 0;
    h->server_bad_frames = on ? (int64_t)sv->bad_frames : 0;
    h->server_wrong_unit = on ? (int64_t)sv->wrong_unit : 0;
    h->lcm_published = (int64_t)st->lcm_published;
    h->lcm_send_errors = (int64_t)st->lcm_send_errors;
    h->lcm_missed_blocks = (int64_t)st->lcm_missed_blocks;
}

void lm_fill_samples(lm_msgs *m, const fkfd_snapshot *snap, const fkfd_sample *s, uint32_t n)
{
    fkf_samples_t *out = &m->samples;
    const uint32_t k = (uint32_t)m->est.n_sensors, unknown = (uint32_t)m->est.n_states + k +
                                                             (uint32_t)m->health.n_links;
    if (n > m->max_samples)
        n = m->max_samples;
    out->utime = wall_us(snap->wall_time);
    out->block_index = snap->block_index;
    out->n = (int32_t)n;
    for (uint32_t i = 0; i < n; i++) {
        out->t_ns[i] = s[i].t_ns;
        out->sensor[i] = s[i].sensor < k ? m->est.sensor_name[s[i].sensor] : m->names[unknown];
        out->value[i] = s[i].value;
    }
}
