/* drvsink.c - see drvsink.h */
#include "drvsink.h"

#include "clock.h"

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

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

static int log_fd = -1, saved_err = -1;

int ds_log_begin(void)
{
    char path[] = "/tmp/drvsink-log.XXXXXX";
    fflush(stderr);
    log_fd = mkstemp(path);
    if (log_fd < 0) return -1;
    unlink(path);
    saved_err = dup(2);
    if (saved_err < 0 || dup2(log_fd, 2) != 2) {
        close(log_fd);
        log_fd = -1;
        return -1;
    }
    return 0;
}

const char *ds_log_end(void)
{
    static char text[DS_LOG_MAX];
    text[0] = 0;
    if (log_fd < 0) return text;
    fflush(stderr);
    dup2(saved_err, 2);
    close(saved_err);
    ssize_t n = pread(log_fd, text, sizeof text - 1, 0);
    text[n > 0 ? n : 0] = 0;
    close(log_fd);
    log_fd = saved_err = -1;
    fputs(text, stderr); /* still seen when a check fails */
    return text;
}

unsigned ds_count(const char *text, const char *what)
{
    unsigned n = 0;
    for (const char *p = strstr(text, what); p; p = strstr(p + 1, what)) n++;
    return n;
}
