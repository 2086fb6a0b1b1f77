/*
 * lcmpub.c - see lcmpub.h.
 *
 * The queue is single-producer (the estimator thread), single-consumer
 * (the publisher thread): a ring of slots with two counters.  The
 * producer owns slot head % n until it advances head, the consumer owns
 * slot tail % n until it advances tail, so a slot's contents are never
 * touched by both; the counters' release/acquire order makes the copy
 * visible before the index.  The consumer keeps its slot while it sends,
 * so "full" means queue_blocks blocks not yet sent.  A semaphore wakes
 * the consumer: sem_post never blocks, which is why it, and not a
 * condition variable with its mutex, sits on the estimator's path.
 */
#include "lcmpub.h"
#include "lcm_config.h"

#include "estimator.h"
#include "log.h"

#include <errno.h>
#include <inttypes.h>
#include <pthread.h>
#include <semaphore.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct lp_slot {
    fkfd_snapshot *snap;    /* no register image */
    fkfd_sample *samples;   /* the block's, up to cap */
    uint32_t n;
} lp_slot;

struct lp_publisher {
    const fkfd_config *cfg;
    lcm_t *lcm;
    lp_slot *slots;
    uint32_t n_slots, cap;
    _Atomic uint64_t head;  /* blocks queued (producer) */
    _Atomic uint64_t tail;  /* blocks sent (consumer) */
    sem_t wake;
    int sem_ok;
    atomic_int stop;
    pthread_t thread;
    int started;
    _Atomic uint64_t published, send_errors, missed;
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
    p->stats.lcm_missed_blocks = atomic_load(&p->missed);
    /* told here, not where blocks are dropped: that is the estimator's
     * thread, which must not spend time on logging */
    if (p->stats.lcm_missed_blocks > p->missed_told) {
        pr_limited(&p->miss_limit, LOG_LVL_WARNING,
                   "lcm: %" PRIu64 " blocks not published so far: the publisher fell %u "
                   "blocks behind (lcm.queue_blocks)",
                   p->stats.lcm_missed_blocks, p->n_slots);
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
        uint64_t t = atomic_load_explicit(&p->tail, memory_order_relaxed);
        if (t == atomic_load_explicit(&p->head, memory_order_acquire)) {
            /* stop only when empty: a logger gets every queued block */
            if (atomic_load(&p->stop))
                break;
            while (sem_wait(&p->wake) != 0 && errno == EINTR)
                ;
            continue;
        }
        send_block(p, &p->slots[t % p->n_slots]);
        atomic_store_explicit(&p->tail, t + 1, memory_order_release);
    }
    return NULL;
}

static void free_all(lp_publisher *p)
{
    if (p->slots)
        for (uint32_t i = 0; i < p->n_slots; i++) {
            snap_free(p->slots[i].snap);
            free(p->slots[i].samples);
        }
    free(p->slots);
    free(p->buf);
    lm_free(&p->msgs);
    if (p->lcm)
        lcm_destroy(p->lcm);
    if (p->sem_ok)
        sem_destroy(&p->wake);
    free(p);
}

lp_publisher *lp_create(const fkfd_config *cfg, lp_stats_fn stats, void *ctx, char *err,
                        size_t err_size)
{
    lp_publisher *p = calloc(1, sizeof *p);
    if (!p) {
        snprintf(err, err_size, "out of memory");
        return NULL;
    }
    p->cfg = cfg;
    p->stats_fn = stats;
    p->stats_ctx = ctx;
    p->n_slots = lcm_config_of(cfg)->queue_blocks ? lcm_config_of(cfg)->queue_blocks : 1;
    p->cap = est_block_capacity(cfg);
    atomic_init(&p->head, 0);
    atomic_init(&p->tail, 0);
    atomic_init(&p->stop, 0);
    atomic_init(&p->published, 0);
    atomic_init(&p->send_errors, 0);
    atomic_init(&p->missed, 0);
    p->sem_ok = sem_init(&p->wake, 0, 0) == 0;
    p->slots = calloc(p->n_slots, sizeof *p->slots);
    int bad = !p->sem_ok || !p->slots || lm_init(&p->msgs, cfg, p->cap) != 0;
    for (uint32_t i = 0; !bad && i < p->n_slots; i++) {
        p->slots[i].snap = snap_alloc(cfg->n_states, cfg->n_sensors);
        p->slots[i].samples = calloc(p->cap ? p->cap : 1, sizeof(fkfd_sample));
        bad = !p->slots[i].snap || !p->slots[i].samples;
    }
    if (!bad) {
        p->buf_size = p->msgs.max_encoded;
        p->buf = malloc(p->buf_size ? p->buf_size : 1);
        bad = !p->buf;
    }
    if (bad) {
        snprintf(err, err_size, "lcm: out of memory (%u queue slots)", p->n_slots);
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
    uint64_t h = atomic_load_explicit(&p->head, memory_order_relaxed);
    if (h - atomic_load_explicit(&p->tail, memory_order_acquire) >= p->n_slots) {
        atomic_fetch_add(&p->missed, 1);
        return -1;
    }
    lp_slot *s = &p->slots[h % p->n_slots];
    snap_assign(s->snap, snap);
    s->n = n < p->cap ? n : p->cap;
    if (s->n)
        memcpy(s->samples, samples, (size_t)s->n * sizeof *samples);
    atomic_store_explicit(&p->head, h + 1, memory_order_release);
    sem_post(&p->wake);
    return 0;
}

void lp_counters_get(lp_publisher *p, lp_counters *out)
{
    out->published = atomic_load(&p->published);
    out->send_errors = atomic_load(&p->send_errors);
    out->missed_blocks = atomic_load(&p->missed);
}

lcm_t *lp_lcm(lp_publisher *p)
{
    return p->lcm;
}

size_t lp_memory(const fkfd_config *cfg)
{
    const uint32_t slots = lcm_config_of(cfg)->queue_blocks ? lcm_config_of(cfg)->queue_blocks : 1;
    const uint32_t cap = est_block_capacity(cfg);
    /* the encode buffer's size depends on the names: measure it */
    lm_msgs m;
    size_t enc = 0;
    if (lm_init(&m, cfg, cap) == 0) {
        enc = m.max_encoded;
        lm_free(&m);
    }
    return sizeof(lp_publisher) + (size_t)slots * (sizeof(lp_slot) + snap_size(cfg->n_states,
                                                                                cfg->n_sensors) +
                                                   (size_t)cap * sizeof(fkfd_sample)) +
           lm_memory(cfg, cap) + enc;
}
