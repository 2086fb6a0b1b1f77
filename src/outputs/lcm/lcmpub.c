/*
 * lcmpub.c - see lcmpub.h.
 *
 * The queue is the base SPSC ring (ring.h) of queue_blocks slots, from
 * the estimator thread to the publisher thread.  A block is copied into
 * its slot in place (write_slot, commit); the publisher sends straight
 * from the slot and keeps it while it sends (read_slot, release), so
 * "full" means queue_blocks blocks not yet sent.  A semaphore wakes the
 * consumer: sem_post never blocks, which is why it, and not a condition
 * variable with its mutex, sits on the estimator's path.
 *
 * The publisher, the ring's slots, every slot's snapshot and samples and
 * the encode buffer are one allocation, laid out by lp_layout (arena.h),
 * which lp_memory measures.
 */
#include "lcmpub.h"
#include "lcm_config.h"

#include "arena.h"
#include "estimator.h"
#include "log.h"
#include "ring.h"

#include <arpa/inet.h>
#include <errno.h>
#include <inttypes.h>
#include <netinet/in.h>
#include <pthread.h>
#include <semaphore.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <unistd.h>

typedef struct lp_slot {
    fkfd_snapshot *snap;    /* no register image */
    fkfd_sample *samples;   /* the block's, up to cap */
    uint32_t n;
} lp_slot;

struct lp_publisher {
    const fkfd_config *cfg;
    lcm_t *lcm;
    spsc_ring queue;        /* of lp_slot; its dropped: the missed blocks */
    uint32_t cap;
    sem_t wake;
    int sem_ok;
    atomic_int stop;
    pthread_t thread;
    int started;
    _Atomic uint64_t published, send_errors;
    /* the publisher thread's alone */
    lp_stats_fn stats_fn;
    void *stats_ctx;
    lm_stats stats;
    lm_msgs msgs;
    unsigned char *buf;
    size_t buf_size;
    log_limit err_limit, miss_limit;
    uint64_t missed_told;
};

static void send_encoded(lp_publisher *p, const char *channel, const char *type, int len)
{
    if (len < 0 || lcm_publish(p->lcm, channel, p->buf, (unsigned)len) != 0) {
        atomic_fetch_add(&p->send_errors, 1);
        pr_limited(&p->err_limit, LOG_LVL_WARNING, "lcm: %s on %s not sent%s", type, channel,
                   len < 0 ? " (does not encode)" : "");
        return;
    }
    atomic_fetch_add(&p->published, 1);
}

static void send_block(lp_publisher *p, const lp_slot *s)
{
    const cfg_lcm *c = lcm_config_of(p->cfg);
    const int size = (int)p->buf_size;
    lm_fill_estimate(&p->msgs, s->snap);
    send_encoded(p, c->estimate_channel, "fkf.estimate_t",
                 fkf_estimate_t_encode(p->buf, 0, size, &p->msgs.est));

    memset(&p->stats, 0, sizeof p->stats);
    if (p->stats_fn)
        p->stats_fn(p->stats_ctx, &p->stats);
    p->stats.lcm_published = atomic_load(&p->published);
    p->stats.lcm_send_errors = atomic_load(&p->send_errors);
    p->stats.lcm_missed_blocks = atomic_load(&p->queue.dropped);
    /* told here, not where blocks are dropped: that is the estimator's
     * thread, which must not spend time on logging */
    if (p->stats.lcm_missed_blocks > p->missed_told) {
        pr_limited(&p->miss_limit, LOG_LVL_WARNING,
                   "lcm: %" PRIu64 " blocks not published so far: the publisher fell %u "
                   "blocks behind (lcm.queue_blocks)",
                   p->stats.lcm_missed_blocks, p->queue.capacity);
        p->missed_told = p->stats.lcm_missed_blocks;
    }
    lm_fill_health(&p->msgs, s->snap, &p->stats);
    send_encoded(p, c->health_channel, "fkf.health_t",
                 fkf_health_t_encode(p->buf, 0, size, &p->msgs.health));

    if (c->publish_samples) {
        lm_fill_samples(&p->msgs, s->snap, s->samples, s->n);
        send_encoded(p, c->samples_channel, "fkf.samples_t",
                     fkf_samples_t_encode(p->buf, 0, size, &p->msgs.samples));
    }
}

static void *lp_main(void *arg)
{
    lp_publisher *p = arg;
    for (;;) {
        const lp_slot *s = ring_read_slot(&p->queue);
        if (!s) {
            /* stop only when empty: a logger gets every queued block */
            if (atomic_load(&p->stop))
                break;
            while (sem_wait(&p->wake) != 0 && errno == EINTR)
                ;
            continue;
        }
        send_block(p, s);
        ring_release(&p->queue);
    }
    return NULL;
}

static void free_all(lp_publisher *p)
{
    lm_free(&p->msgs);
    if (p->lcm)
        lcm_destroy(p->lcm);
    if (p->sem_ok)
        sem_destroy(&p->wake);
    free(p);
}

typedef struct lp_shape {
    uint32_t n_states, n_sensors, n_slots, cap;
    size_t buf_size;
    lp_publisher *p;
} lp_shape;

static void lp_layout(arena *a, void *ctx)
{
    lp_shape *sh = ctx;
    lp_publisher *p = arena_array(a, lp_publisher, 1);
    spsc_ring measured = {0}; /* ring_layout writes it all; zeroed for cppcheck (uninitvar) */
    spsc_ring *q = p ? &p->queue : &measured;
    ring_layout(q, a, sizeof(lp_slot), sh->n_slots);
    for (uint32_t i = 0; i < sh->n_slots; i++) {
        /* no register image: LCM does not carry it */
        fkfd_snapshot *snap = snap_layout(a, sh->n_states, sh->n_sensors);
        fkfd_sample *samples = arena_array(a, fkfd_sample, sh->cap);
        lp_slot *slot = ring_slot(q, i);
        if (slot && snap) {
            slot->snap = snap;
            slot->samples = samples;
        }
    }
    unsigned char *buf = arena_take(a, sh->buf_size, 1, 1);
    sh->p = NULL;
    if (!arena_placing(a))
        return;
    p->buf = buf;
    p->buf_size = sh->buf_size;
    p->cap = sh->cap;
    sh->p = p;
}

static lp_shape lp_shape_of(const fkfd_config *cfg, size_t buf_size)
{
    const uint32_t slots = lcm_config_of(cfg)->queue_blocks;
    lp_shape sh = {.n_states = cfg->n_states,
                   .n_sensors = cfg->n_sensors,
                   .n_slots = slots ? slots : 1,
                   .cap = est_block_capacity(cfg),
                   .buf_size = buf_size};
    return sh;
}

/* LCM 1.3.1's lcm_create fails without a word when the kernel has no route
 * to a udpm group (a host without a default route).  Ask the kernel first,
 * as a send would: connect() of a UDP socket to the group looks the route
 * up and sends nothing.  1, with the group's address, when there is none. */
static int udpm_no_route(const char *url, char *group, size_t size)
{
    static const char scheme[] = "udpm://";
    char addr[INET_ADDRSTRLEN] = "239.255.76.67"; /* LCM's defaults */
    long port = 7667;
    if (strncmp(url, scheme, sizeof scheme - 1) != 0)
        return 0;
    const char *p = url + sizeof scheme - 1;
    size_t n = strcspn(p, ":?");
    if (n >= sizeof addr)
        return 0;
    if (n) {
        memcpy(addr, p, n);
        addr[n] = 0;
    }
    if (p[n] == ':')
        port = strtol(p + n + 1, NULL, 10);
    struct sockaddr_in sa = {.sin_family = AF_INET, .sin_port = htons((uint16_t)port)};
    if (inet_pton(AF_INET, addr, &sa.sin_addr) != 1)
        return 0;
    int fd = socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    if (fd < 0)
        return 0;
    int none = connect(fd, (const struct sockaddr *)&sa, sizeof sa) != 0 && errno == ENETUNREACH;
    close(fd);
    snprintf(group, size, "%s", addr);
    return none;
}

lp_publisher *lp_create(const fkfd_config *cfg, lp_stats_fn stats, void *ctx, char *err,
                        size_t err_size)
{
    char group[INET_ADDRSTRLEN];
    if (udpm_no_route(lcm_config_of(cfg)->url, group, sizeof group)) {
        snprintf(err, err_size,
                 "lcm: no route to the multicast group %s: add one, e.g. `ip route add "
                 "224.0.0.0/4 dev lo`",
                 group);
        return NULL;
    }

    /* the messages first: the encode buffer's size depends on the names */
    lm_msgs msgs;
    lp_shape sh = lp_shape_of(cfg, 0);
    int bad = lm_init(&msgs, cfg, sh.cap) != 0;
    if (!bad) {
        sh.buf_size = msgs.max_encoded;
        bad = !arena_alloc(lp_layout, &sh, NULL);
        if (bad)
            lm_free(&msgs);
    }
    if (bad) {
        snprintf(err, err_size, "lcm: out of memory (%u queue slots)", sh.n_slots);
        return NULL;
    }
    lp_publisher *p = sh.p;
    p->cfg = cfg;
    p->stats_fn = stats;
    p->stats_ctx = ctx;
    p->msgs = msgs;
    atomic_init(&p->stop, 0);
    atomic_init(&p->published, 0);
    atomic_init(&p->send_errors, 0);
    p->sem_ok = sem_init(&p->wake, 0, 0) == 0;
    if (!p->sem_ok) {
        snprintf(err, err_size, "lcm: out of memory (%u queue slots)", sh.n_slots);
        free_all(p);
        return NULL;
    }
    p->lcm = lcm_create(lcm_config_of(cfg)->url);
    if (!p->lcm) {
        snprintf(err, err_size,
                 "lcm.url \"%s\": LCM does not open it (lcm_create failed; LCM's own reason, "
                 "if any, is above)",
                 lcm_config_of(cfg)->url);
        free_all(p);
        return NULL;
    }
    if (pthread_create(&p->thread, NULL, lp_main, p) != 0) {
        snprintf(err, err_size, "lcm: cannot start the publisher thread");
        free_all(p);
        return NULL;
    }
    p->started = 1;
    return p;
}

void lp_destroy(lp_publisher *p)
{
    if (!p)
        return;
    if (p->started) {
        atomic_store(&p->stop, 1);
        sem_post(&p->wake);
        pthread_join(p->thread, NULL);
        lp_counters c;
        lp_counters_get(p, &c);
        pr_info("lcm: %" PRIu64 " messages sent, %" PRIu64 " send errors, %" PRIu64
                " blocks missed (publisher behind)",
                c.published, c.send_errors, c.missed_blocks);
    }
    free_all(p);
}

int lp_publish(lp_publisher *p, const fkfd_snapshot *snap, const fkfd_sample *samples,
               uint32_t n)
{
    lp_slot *s = ring_write_slot(&p->queue);
    if (!s)
        return -1; /* the ring counts it: missed_blocks */
    snap_assign(s->snap, snap);
    s->n = n < p->cap ? n : p->cap;
    if (s->n)
        memcpy(s->samples, samples, (size_t)s->n * sizeof *samples);
    ring_commit(&p->queue);
    sem_post(&p->wake);
    return 0;
}

void lp_counters_get(lp_publisher *p, lp_counters *out)
{
    out->published = atomic_load(&p->published);
    out->send_errors = atomic_load(&p->send_errors);
    out->missed_blocks = atomic_load(&p->queue.dropped);
}

lcm_t *lp_lcm(lp_publisher *p)
{
    return p->lcm;
}

size_t lp_memory(const fkfd_config *cfg)
{
    lp_shape sh = lp_shape_of(cfg, 0);
    /* the encode buffer's size depends on the names: measure it */
    lm_msgs m;
    if (lm_init(&m, cfg, sh.cap) == 0) {
        sh.buf_size = m.max_encoded;
        lm_free(&m);
    }
    return arena_size_of(lp_layout, &sh) + lm_memory(cfg, sh.cap);
}
