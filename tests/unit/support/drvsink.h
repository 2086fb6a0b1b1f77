/*
 * drvsink.h - for the driver tests: a monotonic clock, a sleep, and a sink
 * that records every sample a driver delivers, in order (optionally
 * refusing them, as a full queue would).
 */
#ifndef DRVSINK_H
#define DRVSINK_H

#include "sample.h"

#include <pthread.h>
#include <stdint.h>

#define DS_MAX_SAMPLES 4096

typedef struct ds_recorder {
    pthread_mutex_t lock;
    int refuse;
    uint32_t n;
    fkfd_sample s[DS_MAX_SAMPLES];
} ds_recorder;

extern ds_recorder ds_sink;

int64_t ds_mono_ns(void);
void ds_sleep_ms(int ms);
/* fkfd_sink.add_sample: records into ds_sink; -1 if refusing or full */
int ds_add(void *ctx, const fkfd_sample *s);
void ds_reset(int refuse);

/* The journal (stderr, which log.c writes unbuffered) into a file from
 * ds_log_begin to ds_log_end, which returns it (at most DS_LOG_MAX - 1
 * bytes, NUL-terminated; static, valid until the next ds_log_end) and
 * puts stderr back; "" if it could not be captured. */
#define DS_LOG_MAX 65536
int ds_log_begin(void);
const char *ds_log_end(void);
/* how many times what occurs in text */
unsigned ds_count(const char *text, const char *what);

#endif
