/*
 * test_clock.c - the one clock: sleep_until keeps its absolute deadline,
 * and a stop flag set from another thread ends it within one slice; the
 * reconnect backoff doubles from its minimum up to its ceiling and starts
 * again after a success.
 */
#include "clock.h"
#include "unit.h"

#include <pthread.h>
#include <time.h>

#define MS 1000000LL

static void test_clocks_run(void)
{
    int64_t a = clock_mono_ns(), b = clock_mono_ns();
    CHECK(a > 0 && b >= a);
    /* the wall clock is past 2020 and agrees with its nanosecond form */
    double w = clock_wall_s();
    CHECK(w > 1.5e9);
    double wn = (double)clock_wall_ns() * 1e-9;
    CHECK(wn - w >= 0 && wn - w < 1.0);
}

static void test_sleep_until_deadline(void)
{
    atomic_int stop;
    atomic_init(&stop, 0);
    int64_t t0 = clock_mono_ns();
    CHECK(clock_sleep_until(t0 + 120 * MS, &stop) == 0);
    int64_t t1 = clock_mono_ns();
    CHECK(t1 - t0 >= 120 * MS);
    CHECK(t1 - t0 < 120 * MS + 2 * CLOCK_SLICE_NS);
    /* without a flag: one sleep to the deadline */
    t0 = clock_mono_ns();
    CHECK(clock_sleep_until(t0 + 30 * MS, NULL) == 0);
    CHECK(clock_mono_ns() - t0 >= 30 * MS);
    /* a deadline in the past returns at once */
    t0 = clock_mono_ns();
    CHECK(clock_sleep_until(t0 - 1000 * MS, &stop) == 0);
    CHECK(clock_mono_ns() - t0 < CLOCK_SLICE_NS);
}

struct setter {
    atomic_int *stop;
    int64_t delay_ns, set_at;
};

static void *set_stop(void *arg)
{
    struct setter *s = arg;
    clock_sleep_until(clock_mono_ns() + s->delay_ns, NULL);
    s->set_at = clock_mono_ns();
    atomic_store(s->stop, 1);
    return NULL;
}

static void test_sleep_until_stop(void)
{
    atomic_int stop;
    atomic_init(&stop, 1);
    /* already set: no sleep at all */
    int64_t t0 = clock_mono_ns();
    CHECK(clock_sleep_until(t0 + 10000 * MS, &stop) == 1);
    CHECK(clock_mono_ns() - t0 < CLOCK_SLICE_NS);

    /* set while sleeping toward a deadline 10 s away: seen within a
     * slice (and some scheduling slack), long before the deadline */
    atomic_store(&stop, 0);
    struct setter s = {&stop, 80 * MS, 0};
    pthread_t th;
    CHECK(pthread_create(&th, NULL, set_stop, &s) == 0);
    t0 = clock_mono_ns();
    int rc = clock_sleep_until(t0 + 10000 * MS, &stop);
    int64_t t1 = clock_mono_ns();
    pthread_join(th, NULL);
    CHECK(rc == 1);
    CHECK(t1 >= s.set_at);
    CHECK(t1 - s.set_at <= CLOCK_SLICE_NS + 50 * MS);
}

static void test_backoff(void)
{
    clock_backoff b;
    clock_backoff_init(&b, 50 * MS, 300 * MS);
    CHECK(clock_backoff_next(&b) == 50 * MS);
    CHECK(clock_backoff_next(&b) == 100 * MS);
    CHECK(clock_backoff_next(&b) == 200 * MS);
    CHECK(clock_backoff_next(&b) == 300 * MS); /* 400 capped */
    CHECK(clock_backoff_next(&b) == 300 * MS);
    clock_backoff_reset(&b);
    CHECK(clock_backoff_next(&b) == 50 * MS);
    CHECK(clock_backoff_next(&b) == 100 * MS);

    /* a ceiling below the minimum: every try after the minimum */
    clock_backoff_init(&b, 50 * MS, 10 * MS);
    CHECK(clock_backoff_next(&b) == 50 * MS);
    CHECK(clock_backoff_next(&b) == 50 * MS);

    /* a ceiling that is not a power-of-two multiple is reached exactly */
    clock_backoff_init(&b, 1, 5);
    CHECK(clock_backoff_next(&b) == 1);
    CHECK(clock_backoff_next(&b) == 2);
    CHECK(clock_backoff_next(&b) == 4);
    CHECK(clock_backoff_next(&b) == 5);

    /* a day's ceiling in nanoseconds does not overflow on the way */
    clock_backoff_init(&b, 1, INT64_MAX);
    for (int i = 0; i < 100; i++)
        CHECK(clock_backoff_next(&b) > 0);
    CHECK(clock_backoff_next(&b) == INT64_MAX);
}

int main(void)
{
    UNIT_RUN(test_clocks_run);
    UNIT_RUN(test_sleep_until_deadline);
    UNIT_RUN(test_sleep_until_stop);
    UNIT_RUN(test_backoff);
    return unit_summary("test_clock");
}
