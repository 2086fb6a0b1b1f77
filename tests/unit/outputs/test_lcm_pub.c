/*
 * test_lcm_pub.c - the LCM publisher thread and its queue, in process
 * only (memq:// and file:// URLs, never a network): every block's three
 * messages reach a subscriber in order; a full queue drops and counts
 * blocks while lp_publish keeps returning at once; stopping sends what
 * is queued; a URL LCM cannot open is an error; a udpm group without a
 * route says so (in a private network namespace of a child).
 */
#include "lcm/lcmpub.h"
#include "lcm/lcm_config.h"
#include "lcmplant.h"
#include "unit.h"

#include <errno.h>
#include <lcm/eventlog.h>
#include <pthread.h>
#include <sched.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

static int64_t mono_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

/* What a subscriber saw, in arrival order. */
#define MAX_SEEN 600
typedef struct seen {
    int n;
    char type[MAX_SEEN];   /* 'e', 'h', 's' */
    int64_t block[MAX_SEEN]; /* estimate, health: block; samples: block_index */
    int64_t extra[MAX_SEEN]; /* health: lcm_published; samples: n */
    double first[MAX_SEEN];  /* estimate: state[0]; samples: value[0] */
    int64_t missed[MAX_SEEN];
} seen;

static void on_estimate(const lcm_recv_buf_t *rb, const char *ch, const fkf_estimate_t *m,
                        void *u)
{
    seen *s = u;
    (void)rb, (void)ch;
    if (s->n < MAX_SEEN) {
        s->type[s->n] = 'e';
        s->block[s->n] = m->block;
        s->first[s->n++] = m->n_states ? m->state[0] : 0;
    }
}

static void on_health(const lcm_recv_buf_t *rb, const char *ch, const fkf_health_t *m, void *u)
{
    seen *s = u;
    (void)rb, (void)ch;
    if (s->n < MAX_SEEN) {
        s->type[s->n] = 'h';
        s->block[s->n] = m->block;
        s->extra[s->n] = m->lcm_published;
        s->missed[s->n++] = m->lcm_missed_blocks;
    }
}

static void on_samples(const lcm_recv_buf_t *rb, const char *ch, const fkf_samples_t *m,
                       void *u)
{
    seen *s = u;
    (void)rb, (void)ch;
    if (s->n < MAX_SEEN) {
        s->type[s->n] = 's';
        s->block[s->n] = m->block_index;
        s->extra[s->n] = m->n;
        s->first[s->n++] = m->n ? m->value[0] : 0;
    }
}

typedef struct subs {
    lcm_t *lcm;
    fkf_estimate_t_subscription_t *e;
    fkf_health_t_subscription_t *h;
    fkf_samples_t_subscription_t *s;
} subs;

static subs subscribe(lcm_t *lcm, const fkfd_config *cfg, seen *s)
{
    subs u = {lcm, fkf_estimate_t_subscribe(lcm, lcm_config_of(cfg)->estimate_channel, on_estimate, s),
              fkf_health_t_subscribe(lcm, lcm_config_of(cfg)->health_channel, on_health, s),
              fkf_samples_t_subscribe(lcm, lcm_config_of(cfg)->samples_channel, on_samples, s)};
    return u;
}

static void unsubscribe(subs u)
{
    fkf_estimate_t_unsubscribe(u.lcm, u.e);
    fkf_health_t_unsubscribe(u.lcm, u.h);
    fkf_samples_t_unsubscribe(u.lcm, u.s);
}

/* Handle messages until `want` arrived or 10 s passed. */
static void receive(lcm_t *lcm, seen *s, int want)
{
    int64_t end = mono_ns() + 10000000000LL;
    while (s->n < want && mono_ns() < end)
        lcm_handle_timeout(lcm, 100);
}

/* Block i of a test run: block counter i + 1, on the time axis at i + 5
 * (they differ, as after a restored checkpoint), i % 4 samples. */
static void make_block(fkfd_snapshot *snap, fkfd_sample *smp, uint32_t *n, int i)
{
    snap->block = (uint64_t)i + 1;
    snap->block_index = i + 5;
    snap->time = (i + 6) * 0.1;
    snap->wall_time = 1700000000.0 + i;
    snap->s[0] = i * 0.5;
    *n = (uint32_t)(i % 4);
    for (uint32_t j = 0; j < *n; j++)
        smp[j] = (fkfd_sample){.t_ns = (i + 5) * 100000000LL + j, .sensor = j, .value = i + j};
}

static int stats_calls;
static void count_stats(void *ctx, lm_stats *out)
{
    (void)ctx;
    out->n_links = 2;
    out->overflow = 77;
    __atomic_add_fetch(&stats_calls, 1, __ATOMIC_SEQ_CST);
}

static void test_memq_every_block_in_order(void)
{
    const fkfd_config *cfg =
        lcmplant_config("enabled = true; url = \"memq://\"; publish_samples = true; "
                        "queue_blocks = 64;");
    char err[256];
    static seen s;
    memset(&s, 0, sizeof s);
    CHECK(cfg);
    lp_publisher *p = lp_create(cfg, count_stats, NULL, err, sizeof err);
    if (!p)
        printf("    %s\n", err);
    CHECK(p);
    subs u = subscribe(lp_lcm(p), cfg, &s);
    fkfd_snapshot *snap = snap_alloc(cfg->n_states, cfg->n_sensors);
    fkfd_sample smp[8];
    uint32_t n;
    enum { BLOCKS = 50 };
    for (int i = 0; i < BLOCKS; i++) {
        make_block(snap, smp, &n, i);
        CHECK(lp_publish(p, snap, smp, n) == 0);
        if (i % 10 == 9) /* let the subscriber keep up with the queue */
            receive(lp_lcm(p), &s, 3 * (i + 1));
    }
    receive(lp_lcm(p), &s, 3 * BLOCKS);
    CHECK(s.n == 3 * BLOCKS);
    for (int i = 0; i < BLOCKS; i++) {
        CHECK(s.type[3 * i] == 'e' && s.block[3 * i] == i + 1 && s.first[3 * i] == i * 0.5);
        CHECK(s.type[3 * i + 1] == 'h' && s.block[3 * i + 1] == i + 1);
        /* sent before this health: three per earlier block, and its estimate */
        CHECK(s.extra[3 * i + 1] == 3 * i + 1 && s.missed[3 * i + 1] == 0);
        CHECK(s.type[3 * i + 2] == 's' && s.block[3 * i + 2] == i + 5);
        CHECK(s.extra[3 * i + 2] == i % 4);
        if (i % 4)
            CHECK(s.first[3 * i + 2] == i);
    }
    lp_counters c;
    lp_counters_get(p, &c);
    CHECK(c.published == 3 * BLOCKS && c.send_errors == 0 && c.missed_blocks == 0);
    CHECK(stats_calls == BLOCKS);
    unsubscribe(u);
    lp_destroy(p);
    snap_free(snap);
}

/* A stats callback that stalls the publisher thread until released. */
static struct {
    pthread_mutex_t lock;
    pthread_cond_t cond;
    int entered, released, stall;
} gate = {PTHREAD_MUTEX_INITIALIZER, PTHREAD_COND_INITIALIZER, 0, 0, 0};

static void stalling_stats(void *ctx, lm_stats *out)
{
    (void)ctx, (void)out;
    pthread_mutex_lock(&gate.lock);
    if (gate.stall) {
        gate.entered = 1;
        pthread_cond_broadcast(&gate.cond);
        struct timespec until;
        clock_gettime(CLOCK_REALTIME, &until);
        until.tv_sec += 10; /* bounded even if the test fails first */
        while (!gate.released)
            if (pthread_cond_timedwait(&gate.cond, &gate.lock, &until) != 0)
                break;
        gate.stall = 0;
    }
    pthread_mutex_unlock(&gate.lock);
}

static void test_full_queue_drops_never_blocks(void)
{
    const fkfd_config *cfg =
        lcmplant_config("enabled = true; url = \"memq://\"; queue_blocks = 4;");
    char err[256];
    static seen s;
    memset(&s, 0, sizeof s);
    CHECK(cfg);
    gate.stall = 1;
    lp_publisher *p = lp_create(cfg, stalling_stats, NULL, err, sizeof err);
    CHECK(p);
    subs u = subscribe(lp_lcm(p), cfg, &s);
    fkfd_snapshot *snap = snap_alloc(cfg->n_states, cfg->n_sensors);
    fkfd_sample smp[8];
    uint32_t n;

    /* block 1: the publisher takes it and stalls in the middle of it */
    make_block(snap, smp, &n, 0);
    CHECK(lp_publish(p, snap, smp, n) == 0);
    pthread_mutex_lock(&gate.lock);
    struct timespec until;
    clock_gettime(CLOCK_REALTIME, &until);
    until.tv_sec += 10;
    while (!gate.entered && pthread_cond_timedwait(&gate.cond, &gate.lock, &until) == 0)
        ;
    int entered = gate.entered;
    pthread_mutex_unlock(&gate.lock);
    CHECK(entered);

    /* blocks 2..21 while it is stalled: 3 fit beside the one it holds,
     * 17 are dropped, and no call waits */
    int accepted = 0, dropped = 0;
    int64_t slowest = 0;
    for (int i = 1; i <= 20; i++) {
        make_block(snap, smp, &n, i);
        int64_t t = mono_ns();
        int rc = lp_publish(p, snap, smp, n);
        t = mono_ns() - t;
        slowest = t > slowest ? t : slowest;
        accepted += rc == 0;
        dropped += rc != 0;
    }
    lp_counters c;
    lp_counters_get(p, &c);
    printf("    slowest lp_publish while stalled: %.1f us\n", slowest / 1e3);
    CHECK(accepted == 3 && dropped == 17 && c.missed_blocks == 17);
    CHECK(c.published == 1); /* block 1's estimate, before the stall */
    CHECK(slowest < 20000000); /* 20 ms: immediate, with room for a loaded sanitizer run */

    pthread_mutex_lock(&gate.lock);
    gate.released = 1;
    pthread_cond_broadcast(&gate.cond);
    pthread_mutex_unlock(&gate.lock);
    receive(lp_lcm(p), &s, 8);
    CHECK(s.n == 8); /* no samples: publish_samples is off */
    static const int64_t want[4] = {1, 2, 3, 4};
    for (int b = 0; b < 4; b++) {
        CHECK(s.type[2 * b] == 'e' && s.block[2 * b] == want[b]);
        CHECK(s.type[2 * b + 1] == 'h' && s.block[2 * b + 1] == want[b]);
        CHECK(s.missed[2 * b + 1] == 17);
    }
    /* the queue works again once the publisher caught up */
    make_block(snap, smp, &n, 21);
    CHECK(lp_publish(p, snap, smp, n) == 0);
    receive(lp_lcm(p), &s, 10);
    CHECK(s.n == 10 && s.block[8] == 22);
    unsubscribe(u);
    lp_destroy(p);
    snap_free(snap);
}

/* lp_destroy sends every queued block before it returns: a logger gets
 * the last blocks of a run.  Also: the file:// provider writes a log. */
static void test_stop_sends_what_is_queued(void)
{
    const char *dir = lcmplant_tmpdir();
    char path[128], group[256], err[256];
    CHECK(dir);
    snprintf(path, sizeof path, "%s/stop.lcmlog", dir);
    snprintf(group, sizeof group,
             "enabled = true; url = \"file://%s?mode=w\"; publish_samples = true; "
             "queue_blocks = 32;",
             path);
    const fkfd_config *cfg = lcmplant_config(group);
    CHECK(cfg);
    lp_publisher *p = lp_create(cfg, NULL, NULL, err, sizeof err);
    CHECK(p);
    fkfd_snapshot *snap = snap_alloc(cfg->n_states, cfg->n_sensors);
    fkfd_sample smp[8];
    uint32_t n;
    for (int i = 0; i < 30; i++) {
        make_block(snap, smp, &n, i);
        CHECK(lp_publish(p, snap, smp, n) == 0);
    }
    lp_destroy(p);
    snap_free(snap);

    lcm_eventlog_t *log = lcm_eventlog_create(path, "r");
    CHECK(log);
    int events = 0, order_ok = 1;
    const char *want[3] = {"FKF_ESTIMATE", "FKF_HEALTH", "FKF_SAMPLES"};
    lcm_eventlog_event_t *ev;
    while ((ev = lcm_eventlog_read_next_event(log))) {
        order_ok &= strcmp(ev->channel, want[events % 3]) == 0;
        events++;
        lcm_eventlog_free_event(ev);
    }
    lcm_eventlog_destroy(log);
    unlink(path);
    rmdir(dir);
    CHECK(events == 90 && order_ok);
}

static void test_url_that_does_not_open(void)
{
    char err[256];
    const fkfd_config *cfg = lcmplant_config(
        "enabled = true; url = \"file:///nonexistent-fkfd-dir/x.lcmlog?mode=w\";");
    CHECK(cfg);
    lp_publisher *p = lp_create(cfg, NULL, NULL, err, sizeof err);
    CHECK(p == NULL);
    CHECK(strstr(err, "lcm.url \"file:///nonexistent-fkfd-dir/x.lcmlog?mode=w\": LCM does not "
                      "open it"));
}

/* A host without a route to the udpm group (here: a private network
 * namespace, only lo, down): one line saying what to add; with the route
 * added, LCM opens.  In a child, so that the namespace is its alone. */
static int no_route_child(void)
{
    char err[256];
    if (unshare(CLONE_NEWNET) != 0) {
        printf("    unshare(CLONE_NEWNET): %s (needs root)\n", strerror(errno));
        return 1;
    }
    const fkfd_config *cfg = lcmplant_config("enabled = true; url = \"udpm://?ttl=0\";");
    if (!cfg || lp_create(cfg, NULL, NULL, err, sizeof err) != NULL)
        return 2;
    if (strcmp(err, "lcm: no route to the multicast group 239.255.76.67: add one, e.g. "
                    "`ip route add 224.0.0.0/4 dev lo`") != 0) {
        printf("    got: %s\n", err);
        return 3;
    }
    cfg = lcmplant_config("enabled = true; url = \"udpm://239.255.1.2:7700?ttl=0\";");
    if (!cfg || lp_create(cfg, NULL, NULL, err, sizeof err) != NULL ||
        !strstr(err, "no route to the multicast group 239.255.1.2: "))
        return 4;
    /* the README's line (and lo up, with multicast) */
    if (system("ip link set lo up && ip link set lo multicast on && "
               "ip route add 224.0.0.0/4 dev lo") != 0)
        return 5;
    lp_publisher *p = lp_create(cfg, NULL, NULL, err, sizeof err);
    if (!p) {
        printf("    with the route: %s\n", err);
        return 6;
    }
    lp_destroy(p);
    return 0;
}

static void test_udpm_without_a_route(void)
{
    fflush(stdout);
    pid_t pid = fork();
    CHECK(pid >= 0);
    if (pid == 0) {
        int rc = no_route_child();
        fflush(stdout);
        _exit(rc);
    }
    int status = 0;
    CHECK(waitpid(pid, &status, 0) == pid);
    if (!WIFEXITED(status) || WEXITSTATUS(status) != 0)
        printf("    child: status %d\n", status);
    CHECK(WIFEXITED(status) && WEXITSTATUS(status) == 0);
}

int main(void)
{
    UNIT_RUN(test_memq_every_block_in_order);
    UNIT_RUN(test_full_queue_drops_never_blocks);
    UNIT_RUN(test_stop_sends_what_is_queued);
    UNIT_RUN(test_url_that_does_not_open);
    UNIT_RUN(test_udpm_without_a_route);
    return unit_summary("test_lcm_pub");
}
