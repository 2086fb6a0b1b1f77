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
 * Every size is fixed at creation and each buffer is one allocation, so
 * snap_memory() is exact and nothing is allocated after start-up.
 */
#include "snapshot.h"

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

/* a * b + c with overflow detection (sizes come from the configuration). */
static int size_mul_add(size_t a, size_t b, size_t c, size_t *out)
{
    if (b != 0 && a > (SIZE_MAX - c) / b)
        return -1;
    *out = a * b + c;
    return 0;
}

/* Bytes of one snapshot with its arrays, laid out in this order:
 * struct, s, s_sd, cov_s (doubles), sensors.  Each part's size is a
 * multiple of 8, so every array is aligned. */
static int snapshot_bytes(uint32_t n, uint32_t k, size_t *out)
{
    size_t total = sizeof(fkfd_snapshot), nn;
    if (size_mul_add(n, n, 0, &nn) || nn > SIZE_MAX - 2 * (size_t)n)
        return -1;
    if (size_mul_add(nn + 2 * (size_t)n, sizeof(double), total, &total))
        return -1;
    if (size_mul_add(k, sizeof(snap_sensor), total, &total))
        return -1;
    *out = total;
    return 0;
}

fkfd_snapshot *snap_alloc(uint32_t n_states, uint32_t n_sensors)
{
    size_t bytes;
    if (snapshot_bytes(n_states, n_sensors, &bytes))
        return NULL;
    unsigned char *mem = calloc(1, bytes);
    if (!mem)
        return NULL;
    fkfd_snapshot *s = (fkfd_snapshot *)mem;
    double *d = (double *)(mem + sizeof *s);
    s->n_states = n_states;
    s->n_sensors = n_sensors;
    s->s = d;
    s->s_sd = d + n_states;
    s->cov_s = d + 2 * (size_t)n_states;
    s->sensors = (snap_sensor *)(d + 2 * (size_t)n_states + (size_t)n_states * n_states);
    return s;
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
    size_t bytes;
    return snapshot_bytes(n_states, n_sensors, &bytes) ? SIZE_MAX : bytes;
}

snap_pub *snap_create(uint32_t n_states, uint32_t n_sensors)
{
    snap_pub *p = calloc(1, sizeof *p);
    if (!p)
        return NULL;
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
    p->buf[0] = snap_alloc(n_states, n_sensors);
    p->buf[1] = snap_alloc(n_states, n_sensors);
    if (!p->buf[0] || !p->buf[1]) {
        snap_destroy(p);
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
    snap_free(p->buf[0]);
    snap_free(p->buf[1]);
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
    struct timespec deadline;
    clock_gettime(CLOCK_MONOTONIC, &deadline);
    if (timeout_ms > 0) {
        deadline.tv_sec += timeout_ms / 1000;
        deadline.tv_nsec += (long)(timeout_ms % 1000) * 1000000L;
        if (deadline.tv_nsec >= 1000000000L) {
            deadline.tv_sec++;
            deadline.tv_nsec -= 1000000000L;
        }
    }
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
    size_t one;
    if (snapshot_bytes(n_states, n_sensors, &one) || one > (SIZE_MAX - sizeof(snap_pub)) / 2)
        return SIZE_MAX;
    return sizeof(snap_pub) + 2 * one;
}
