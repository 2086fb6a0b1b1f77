/*
 * test_lcm_msg.c - the three LCM messages filled by lcmmsg.c from a
 * hand-made snapshot, samples and counters, encoded and decoded again by
 * the code lcm-gen made from lcm/fkf.lcm: every field arrives as it was
 * in the snapshot, and the encode buffer's size is enough for the largest
 * message.
 */
#include "lcm/lcmmsg.h"
#include "lcmplant.h"
#include "testplant.h"
#include "unit.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

static const fkfd_config *cfg;

/* Every field a distinct value, so that a swapped field shows. */
static fkfd_snapshot *hand_made(void)
{
    fkfd_snapshot *s = snap_alloc(cfg->n_states, cfg->n_sensors);
    if (!s)
        return NULL;
    double v = 1.25;
    s->block = 4711;
    s->block_index = 4720;
    s->time = 472.1;
    s->wall_time = 1700000000.123456;
    s->status = 1;
    s->rows_used = 11;
    s->rows_rejected = 2;
    s->rows_skipped = 3;
    s->chi2 = 9.5;
    s->redundancy = 7;
    s->late_samples = 17;
    for (uint32_t i = 0; i < s->n_states; i++) {
        s->s[i] = (v += 1.5);
        s->s_sd[i] = (v += 0.25);
        for (uint32_t j = 0; j < s->n_states; j++)
            s->cov_s[i * s->n_states + j] = (v += 0.125) * (i == j ? 1 : -1);
    }
    for (uint32_t k = 0; k < s->n_sensors; k++) {
        snap_sensor *o = &s->sensors[k];
        double *f[] = {&o->raw,   &o->corrected, &o->corrected_sd, &o->bias, &o->bias_sd,
                       &o->drift, &o->drift_sd,  &o->gain,         &o->gain_sd, &o->w,
                       &o->variance_factor, &o->reconciled, &o->reconciled_sd};
        for (size_t q = 0; q < sizeof f / sizeof f[0]; q++)
            *f[q] = (v += 0.5) * (q % 2 ? -1 : 1);
        o->status = SENSOR_STALE | (k << 2) | (k % 2 ? SENSOR_SUBSTITUTED : 0);
        o->rows = 10 + k;
        o->rejected_range = 100 + k;
        o->rejected_outlier = 1000 * (k + 1);
    }
    return s;
}

static void test_estimate_round_trip(void)
{
    lm_msgs m;
    fkfd_snapshot *s = hand_made();
    CHECK(s && lm_init(&m, cfg, 8) == 0);
    lm_fill_estimate(&m, s);
    unsigned char *buf = malloc(m.max_encoded);
    CHECK(buf);
    int len = fkf_estimate_t_encode(buf, 0, (int)m.max_encoded, &m.est);
    CHECK(len > 0 && len == fkf_estimate_t_encoded_size(&m.est));

    fkf_estimate_t e;
    CHECK(fkf_estimate_t_decode(buf, 0, len, &e) == len);
    CHECK(e.utime == 1700000000123456LL);
    CHECK(e.block == 4711 && e.block_index == 4720 && e.time == 472.1 && e.status == 1);
    CHECK(e.rows_used == 11 && e.rows_rejected == 2 && e.rows_skipped == 3);
    CHECK(e.chi2 == 9.5 && e.redundancy == 7);
    CHECK(e.n_states == (int32_t)cfg->n_states && e.n_sensors == (int32_t)cfg->n_sensors);
    CHECK(e.n_common == 0);
    for (uint32_t i = 0; i < cfg->n_states; i++) {
        CHECK(strcmp(e.state_name[i], cfg->states[i].name) == 0);
        CHECK(e.state[i] == s->s[i] && e.state_sd[i] == s->s_sd[i]);
        for (uint32_t j = 0; j < cfg->n_states; j++)
            CHECK(e.state_cov[i][j] == s->cov_s[i * cfg->n_states + j]);
    }
    for (uint32_t k = 0; k < cfg->n_sensors; k++) {
        const snap_sensor *o = &s->sensors[k];
        CHECK(strcmp(e.sensor_name[k], cfg->sensors[k].name) == 0);
        CHECK(e.raw[k] == o->raw && e.corrected[k] == o->corrected);
        CHECK(e.corrected_sd[k] == o->corrected_sd);
        CHECK(e.reconciled[k] == o->reconciled && e.reconciled_sd[k] == o->reconciled_sd);
        CHECK(e.reconciled[k] != e.corrected[k]);
        CHECK(e.bias[k] == o->bias && e.bias_sd[k] == o->bias_sd);
        CHECK(e.drift[k] == o->drift && e.drift_sd[k] == o->drift_sd);
        CHECK(e.gain[k] == o->gain && e.gain_sd[k] == o->gain_sd);
        CHECK(e.w[k] == o->w && e.variance_factor[k] == o->variance_factor);
        CHECK(e.sensor_status[k] == (int32_t)o->status && e.rows[k] == (int32_t)o->rows);
    }
    fkf_estimate_t_decode_cleanup(&e);
    free(buf);
    lm_free(&m);
    snap_free(s);
}

static void test_health_round_trip(void)
{
    lm_msgs m;
    fkfd_snapshot *s = hand_made();
    static lm_stats st;
    CHECK(s && lm_init(&m, cfg, 8) == 0);
    memset(&st, 0, sizeof st);
    st.n_links = cfg->n_links;
    for (uint32_t l = 0; l < st.n_links; l++) {
        link_stats *c = &st.link[l];
        uint64_t b = 1000 * (l + 1);
        *c = (link_stats){.requests = b + 1, .responses = b + 2, .timeouts = b + 3,
                            .exceptions = b + 4, .bad_data = b + 5, .reconnects = b + 6,
                            .samples = b + 7, .dropped = b + 8, .skipped = b + 9,
                            .exchanges = b + 11, .exchange_sum_ns = (b + 12) * 1000 + 999,
                            .exchange_max_ns = (b + 13) * 1000, .connected = l == 0};
        st.queue_drops[l] = b + 10;
    }
    st.overflow = 21;
    s->block_errors = 22; /* the block's own count */
    s->error = -6;
    st.have_server = 1;
    st.server = (server_stats){.requests = 31, .exceptions = 15, .accepted = 32, .refused = 33,
                               .timed_out = 34, .evicted = 35, .bad_frames = 36,
                               .wrong_unit = 37, .clients = 3};
    st.lcm_published = 41;
    st.lcm_send_errors = 42;
    st.lcm_missed_blocks = 43;
    lm_fill_health(&m, s, &st);
    unsigned char *buf = malloc(m.max_encoded);
    CHECK(buf);
    int len = fkf_health_t_encode(buf, 0, (int)m.max_encoded, &m.health);
    CHECK(len > 0);

    fkf_health_t h;
    CHECK(fkf_health_t_decode(buf, 0, len, &h) == len);
    CHECK(h.utime == 1700000000123456LL && h.block == 4711);
    CHECK(h.n_links == (int32_t)cfg->n_links);
    for (uint32_t l = 0; l < cfg->n_links; l++) {
        int64_t b = 1000 * (int64_t)(l + 1);
        CHECK(strcmp(h.link_name[l], cfg->links[l].name) == 0);
        CHECK(h.link_connected[l] == (l == 0));
        CHECK(h.requests[l] == b + 1 && h.responses[l] == b + 2 && h.timeouts[l] == b + 3);
        CHECK(h.exceptions[l] == b + 4 && h.bad_data[l] == b + 5 && h.reconnects[l] == b + 6);
        CHECK(h.samples[l] == b + 7 && h.skipped_polls[l] == b + 9);
        CHECK(h.queue_drops[l] == b + 10); /* the queue's count, not the driver's */
        CHECK(h.exchanges[l] == b + 11 && h.exchange_sum_us[l] == b + 12 &&
              h.exchange_max_us[l] == b + 13); /* microseconds, rounded down */
    }
    CHECK(h.late_samples == 17 && h.overflow_samples == 21 && h.block_errors == 22);
    CHECK(h.block_error == -6);
    /* per-sensor totals of the snapshot, summed */
    CHECK(h.rejected_range == 100 + 101 + 102 + 103);
    CHECK(h.rejected_outlier == 1000 + 2000 + 3000 + 4000);
    CHECK(h.server_requests == 31 && h.server_exceptions == 15);
    CHECK(h.server_clients == 3 && h.server_refused == 33 && h.server_accepted == 32);
    CHECK(h.server_timed_out == 34 && h.server_evicted == 35 && h.server_bad_frames == 36);
    CHECK(h.server_wrong_unit == 37);
    CHECK(h.lcm_published == 41 && h.lcm_send_errors == 42 && h.lcm_missed_blocks == 43);
    fkf_health_t_decode_cleanup(&h);

    /* without a Modbus server its counters are 0, not stale values */
    st.have_server = 0;
    lm_fill_health(&m, s, &st);
    len = fkf_health_t_encode(buf, 0, (int)m.max_encoded, &m.health);
    CHECK(fkf_health_t_decode(buf, 0, len, &h) == len);
    CHECK(h.server_requests == 0 && h.server_exceptions == 0 && h.server_refused == 0);
    CHECK(h.server_accepted == 0 && h.server_timed_out == 0 && h.server_evicted == 0);
    CHECK(h.server_bad_frames == 0 && h.server_wrong_unit == 0);
    fkf_health_t_decode_cleanup(&h);
    free(buf);
    lm_free(&m);
    snap_free(s);
}

static void test_samples_round_trip(void)
{
    lm_msgs m;
    fkfd_snapshot *s = hand_made();
    CHECK(s && lm_init(&m, cfg, 5) == 0);
    fkfd_sample in[6] = {
        {.t_ns = 472000000000LL, .sensor = 0, .value = 1.5},
        {.t_ns = 472000000001LL, .sensor = 3, .value = -2.25},
        {.t_ns = 472050000000LL, .sensor = 1, .value = NAN},
        {.t_ns = 472050000000LL, .sensor = 2, .value = 1e300},
        {.t_ns = 472099999999LL, .sensor = 99, .value = 7}, /* not a sensor: "?" */
        {.t_ns = 472099999999LL, .sensor = 0, .value = 8},  /* beyond capacity: cut */
    };
    lm_fill_samples(&m, s, in, 6);
    unsigned char *buf = malloc(m.max_encoded);
    CHECK(buf);
    int len = fkf_samples_t_encode(buf, 0, (int)m.max_encoded, &m.samples);
    CHECK(len > 0);
    fkf_samples_t d;
    CHECK(fkf_samples_t_decode(buf, 0, len, &d) == len);
    CHECK(d.utime == 1700000000123456LL && d.block_index == 4720 && d.n == 5);
    for (int i = 0; i < 4; i++) {
        CHECK(d.t_ns[i] == in[i].t_ns);
        CHECK(strcmp(d.sensor[i], cfg->sensors[in[i].sensor].name) == 0);
        CHECK(memcmp(&d.value[i], &in[i].value, sizeof(double)) == 0); /* NaN too */
    }
    CHECK(strcmp(d.sensor[4], "?") == 0);
    fkf_samples_t_decode_cleanup(&d);

    /* replay time: no wall clock, utime 0 */
    s->wall_time = 0;
    lm_fill_samples(&m, s, in, 0);
    len = fkf_samples_t_encode(buf, 0, (int)m.max_encoded, &m.samples);
    CHECK(fkf_samples_t_decode(buf, 0, len, &d) == len);
    CHECK(d.utime == 0 && d.n == 0);
    fkf_samples_t_decode_cleanup(&d);
    free(buf);
    lm_free(&m);
    snap_free(s);
}

/* The encode buffer holds the worst case: every slot of a full block
 * taken by the sensor with the longest name. */
static void test_largest_message_fits(void)
{
    lm_msgs m;
    fkfd_snapshot *s = hand_made();
    const uint32_t cap = 200;
    CHECK(s && lm_init(&m, cfg, cap) == 0);
    fkfd_sample *in = calloc(cap, sizeof *in);
    CHECK(in);
    for (uint32_t i = 0; i < cap; i++)
        in[i] = (fkfd_sample){.t_ns = i, .sensor = 3, .value = i};
    lm_fill_samples(&m, s, in, cap);
    CHECK(fkf_samples_t_encoded_size(&m.samples) == (int)m.max_encoded);
    unsigned char *buf = malloc(m.max_encoded);
    CHECK(buf);
    CHECK(fkf_samples_t_encode(buf, 0, (int)m.max_encoded, &m.samples) == (int)m.max_encoded);
    CHECK(fkf_samples_t_encode(buf, 0, (int)m.max_encoded - 1, &m.samples) < 0);
    lm_fill_estimate(&m, s);
    CHECK(fkf_estimate_t_encoded_size(&m.est) <= (int)m.max_encoded);
    CHECK(lm_memory(cfg, cap) > cap * (8 + 8 + sizeof(char *)));
    free(buf);
    free(in);
    lm_free(&m);
    snap_free(s);
}

/* A plant with common factors: their names, estimates and sds (last:
 * it replaces the shared test plant). */
static void test_estimate_common(void)
{
    cfg = tp_load("states = ( { name = \"x\"; }, { name = \"T\"; } );\n"
                  "links = ( { name = \"l\"; type = \"tcp\"; } );\n"
                  "sensors = ( { name = \"A\"; link = \"l\"; address = 0; sigma = 1;\n"
                  "  measures = { x = 1; }; } );\n"
                  "common = ( { name = \"leg\"; sensors = [\"A\"]; sigma = 1; },\n"
                  "           { name = \"k\"; sensors = [\"A\"]; times = \"T\"; sigma = 1; } );\n"
                  "lcm = { enabled = true; url = \"memq://\"; };\n");
    CHECK(cfg);
    lm_msgs m;
    fkfd_snapshot *s = hand_made();
    CHECK(s && lm_init(&m, cfg, 8) == 0);
    s->n_common = 2;
    s->common[0] = 0.375;
    s->common_sd[0] = 0.0625;
    s->common[1] = -0.5;
    s->common_sd[1] = 0.125;
    lm_fill_estimate(&m, s);
    unsigned char *buf = malloc(m.max_encoded);
    CHECK(buf);
    int len = fkf_estimate_t_encode(buf, 0, (int)m.max_encoded, &m.est);
    CHECK(len > 0 && len == fkf_estimate_t_encoded_size(&m.est));
    fkf_estimate_t e;
    CHECK(fkf_estimate_t_decode(buf, 0, len, &e) == len);
    CHECK(e.n_common == 2 && strcmp(e.common_name[0], "leg") == 0 &&
          strcmp(e.common_name[1], "k") == 0);
    CHECK(e.common[0] == 0.375 && e.common_sd[0] == 0.0625 && e.common[1] == -0.5 &&
          e.common_sd[1] == 0.125);
    CHECK(strcmp(e.sensor_name[0], "A") == 0 && e.corrected[0] == s->sensors[0].corrected);
    fkf_estimate_t_decode_cleanup(&e);
    free(buf);
    lm_free(&m);
    snap_free(s);
}

int main(void)
{
    cfg = lcmplant_config("enabled = true; url = \"memq://\"; publish_samples = true;");
    if (!cfg)
        return 1;
    UNIT_RUN(test_estimate_round_trip);
    UNIT_RUN(test_health_round_trip);
    UNIT_RUN(test_samples_round_trip);
    UNIT_RUN(test_largest_message_fits);
    UNIT_RUN(test_estimate_common);
    return unit_summary("test_lcm_msg");
}
