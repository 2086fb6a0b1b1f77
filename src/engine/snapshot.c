/*
 * snapshot.c - see snapshot.h.
 *
 * Two buffers: the front one is what readers see, the back one belongs to
 * the single writer.  The writer fills the back buffer without any lock
 * (nobody else touches it), and snap_publish swaps the two under the
 * mutex.  Readers copy out of the front buffer while holding the same
 * mutex, so a swap can never happen in the middle of a copy, and the
 * buffer the writer gets back after a swap has no reader left in it.
 *
 * Every size is fixed at creation: a publisher with its two buffers is
 * one allocation, laid out by the code that snap_memory() measures
 * (arena.h), and nothing is allocated after start-up.
 */
#include "snapshot.h"

#include "clock.h"

#include <errno.h>
#include <pthread.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

struct snap_pub {
    pthread_mutex_t lock;
    pthread_cond_t published;   /* signalled by every snap_publish */
    fkfd_snapshot *buf[2];
    int front;                  /* index of the readers' buffer */
    uint64_t block;             /* front buffer's block counter; 0: none yet */
    uint32_t n_states, n_sensors;
};

fkfd_snapshot *snap_layout(arena *a, uint32_t n_states, uint32_t n_sensors)
{
    fkfd_snapshot *s = arena_array(a, fkfd_snapshot, 1);
    double *st = arena_array(a, double, n_states);
    double *sd = arena_array(a, double, n_states);
    /* n x n as n rows of n: the product's overflow is the arena's to see */
    double *cov = arena_take(a, n_states, (size_t)n_states * sizeof(double), _Alignof(double));
    snap_sensor *sensors = arena_array(a, snap_sensor, n_sensors);
    if (!arena_placing(a))
        return NULL;
    s->n_states = n_states;
    s->n_sensors = n_sensors;
    s->s = st;
    s->s_sd = sd;
    s->cov_s = cov;
    s->sensors = sensors;
    return s;
}

typedef struct snap_shape {
    uint32_t n, k;
    fkfd_snapshot *snap; /* snap_layout_one's */
    snap_pub *pub;       /* pub_layout's */
} snap_shape;

static void snap_layout_one(arena *a, void *ctx)
{
    snap_shape *sh = ctx;
    sh->snap = snap_layout(a, sh->n, sh->k);
}

fkfd_snapshot *snap_alloc(uint32_t n_states, uint32_t n_sensors)
{
    snap_shape sh = {n_states, n_sensors, NULL, NULL};
    /* the struct is the first piece: snap_free frees the allocation */
    return arena_alloc(snap_layout_one, &sh, NULL) ? sh.snap : NULL;
}

void snap_free(fkfd_snapshot *s)
{
    free(s);
}

/* Copy src's contents into dst, keeping dst's own array pointers and
 * sizes; arrays are copied as far as both hold them, the rest of dst's
 * arrays is zeroed (a dst of another shape still gets no stale data). */
static void copy_contents(fkfd_snapshot *dst, const fkfd_snapshot *src, uint32_t n, uint32_t k)
{
    fkfd_snapshot keep = *dst;
    *dst = *src;
    dst->s = keep.s;
    dst->s_sd = keep.s_sd;
    dst->cov_s = keep.cov_s;
    dst->sensors = keep.sensors;
    dst->n_states = keep.n_states;
    dst->n_sensors = keep.n_sensors;

    uint32_t cn = n < keep.n_states ? n : keep.n_states;
    uint32_t ck = k < keep.n_sensors ? k : keep.n_sensors;
    memset(dst->s, 0, (size_t)keep.n_states * sizeof(double));
    memset(dst->s_sd, 0, (size_t)keep.n_states * sizeof(double));
    memset(dst->cov_s, 0, (size_t)keep.n_states * keep.n_states * sizeof(double));
    memcpy(dst->s, src->s, (size_t)cn * sizeof(double));
    memcpy(dst->s_sd, src->s_sd, (size_t)cn * sizeof(double));
    /* the covariance is row-major n x n: copy row by row when shapes differ */
    for (uint32_t i = 0; i < cn; i++)
        memcpy(dst->cov_s + (size_t)i * keep.n_states, src->cov_s + (size_t)i * n,
               (size_t)cn * sizeof(double));
    memset(dst->sensors, 0, (size_t)keep.n_sensors * sizeof(snap_sensor));
    memcpy(dst->sensors, src->sensors, (size_t)ck * sizeof(snap_sensor));
}

void snap_assign(fkfd_snapshot *dst, const fkfd_snapshot *src)
{
    copy_contents(dst, src, src->n_states, src->n_sensors);
}

size_t snap_size(uint32_t n_states, uint32_t n_sensors)
{
    snap_shape sh = {n_states, n_sensors, NULL, NULL};
    return arena_size_of(snap_layout_one, &sh);
}

/* The publisher, then its two buffers. */
static void pub_layout(arena *a, void *ctx)
{
    snap_shape *sh = ctx;
    snap_pub *p = arena_array(a, snap_pub, 1);
    fkfd_snapshot *b0 = snap_layout(a, sh->n, sh->k);
    fkfd_snapshot *b1 = snap_layout(a, sh->n, sh->k);
    sh->pub = NULL;
    if (!arena_placing(a))
        return;
    p->buf[0] = b0;
    p->buf[1] = b1;
    sh->pub = p;
}

snap_pub *snap_create(uint32_t n_states, uint32_t n_sensors)
{
    snap_shape sh = {n_states, n_sensors, NULL, NULL};
    if (!arena_alloc(pub_layout, &sh, NULL))
        return NULL;
    snap_pub *p = sh.pub;
    pthread_condattr_t ca;
    if (pthread_condattr_init(&ca)) {
        free(p);
        return NULL;
    }
    /* snap_wait's deadline must not jump with the wall clock */
    int bad = pthread_condattr_setclock(&ca, CLOCK_MONOTONIC);
    if (!bad)
        bad = pthread_cond_init(&p->published, &ca);
    pthread_condattr_destroy(&ca);
    if (bad) {
        free(p);
        return NULL;
    }
    if (pthread_mutex_init(&p->lock, NULL)) {
        pthread_cond_destroy(&p->published);
        free(p);
        return NULL;
    }
    p->n_states = n_states;
    p->n_sensors = n_sensors;
    return p;
}

void snap_destroy(snap_pub *p)
{
    if (!p)
        return;
    pthread_cond_destroy(&p->published);
    pthread_mutex_destroy(&p->lock);
    free(p);
}

/* Only the writer changes `front`, so reading it here without the lock
 * is reading its own write. */
fkfd_snapshot *snap_back(snap_pub *p)
{
    return p->buf[!p->front];
}

void snap_publish(snap_pub *p)
{
    fkfd_snapshot *fresh = p->buf[!p->front];
    /* The shape belongs to the publisher: a writer that changed these
     * fields must not make readers copy past the arrays. */
    fresh->n_states = p->n_states;
    fresh->n_sensors = p->n_sensors;

    pthread_mutex_lock(&p->lock);
    p->front = !p->front;
    p->block = fresh->block;
    pthread_mutex_unlock(&p->lock);
    pthread_cond_broadcast(&p->published);

    /* Start the next back buffer as a copy of what was just published, so
     * a field the writer does not refill every block (counters, a sensor
     * without rows) carries the latest value rather than one two blocks
     * old.  No lock: readers only read the front buffer, and the back
     * buffer is the writer's alone. */
    copy_contents(p->buf[!p->front], fresh, p->n_states, p->n_sensors);
}

uint64_t snap_copy(snap_pub *p, fkfd_snapshot *dst)
{
    pthread_mutex_lock(&p->lock);
    copy_contents(dst, p->buf[p->front], p->n_states, p->n_sensors);
    uint64_t block = p->block;
    pthread_mutex_unlock(&p->lock);
    return block;
}

/* timeout_ms < 0 waits without a limit; 0 only looks. */
uint64_t snap_wait(snap_pub *p, uint64_t seen, int timeout_ms)
{
    /* the condition variable waits on CLOCK_MONOTONIC (snap_create) */
    int64_t until = clock_mono_ns() + (timeout_ms > 0 ? (int64_t)timeout_ms * 1000000 : 0);
    struct timespec deadline = {.tv_sec = until / CLOCK_NS_PER_S,
                                .tv_nsec = until % CLOCK_NS_PER_S};
    pthread_mutex_lock(&p->lock);
    /* loop: wake-ups can be spurious, and a broadcast may precede ours */
    while (p->block <= seen && timeout_ms != 0) {
        int rc = timeout_ms < 0 ? pthread_cond_wait(&p->published, &p->lock)
                                : pthread_cond_timedwait(&p->published, &p->lock, &deadline);
        if (rc == ETIMEDOUT)
            break;
    }
    uint64_t block = p->block;
    pthread_mutex_unlock(&p->lock);
    return block;
}

size_t snap_memory(uint32_t n_states, uint32_t n_sensors)
{
    snap_shape sh = {n_states, n_sensors, NULL, NULL};
    return arena_size_of(pub_layout, &sh);
}
