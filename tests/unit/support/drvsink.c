/* drvsink.c - see drvsink.h */
#include "drvsink.h"

#include "clock.h"

#include <errno.h>
#include <time.h>

ds_recorder ds_sink = {.lock = PTHREAD_MUTEX_INITIALIZER};

/* the drivers' own clock, so that test and driver times compare */
int64_t ds_mono_ns(void)
{
    return clock_mono_ns();
}

void ds_sleep_ms(int ms)
{
    struct timespec ts = {ms / 1000, (long)(ms % 1000) * 1000000L};
    while (nanosleep(&ts, &ts) < 0 && errno == EINTR) {
    }
}

int ds_add(void *ctx, const fkfd_sample *s)
{
    (void)ctx;
    pthread_mutex_lock(&ds_sink.lock);
    int rc = -1;
    if (!ds_sink.refuse && ds_sink.n < DS_MAX_SAMPLES) {
        ds_sink.s[ds_sink.n++] = *s;
        rc = 0;
    }
    pthread_mutex_unlock(&ds_sink.lock);
    return rc;
}

void ds_reset(int refuse)
{
    pthread_mutex_lock(&ds_sink.lock);
    ds_sink.n = 0;
    ds_sink.refuse = refuse;
    pthread_mutex_unlock(&ds_sink.lock);
}
