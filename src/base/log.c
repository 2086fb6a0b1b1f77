/* log.c - see log.h */
#include "log.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

int log_level = LOG_LVL_INFO;
static int journal; /* stderr goes to journald: use <N> priority prefixes */

void log_init(void)
{
    journal = getenv("JOURNAL_STREAM") != NULL;
}

void log_msg(int level, const char *fmt, ...)
{
    char line[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(line, sizeof line, fmt, ap);
    va_end(ap);
    if (journal)
        fprintf(stderr, "<%d>%s\n", level, line);
    else
        fprintf(stderr, "fkfd: %s\n", line);
}

int log_limit_pass(log_limit *lim, int64_t interval_ns, uint32_t *suppressed)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    int64_t now = (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
    if (lim->last_ns && now - lim->last_ns < interval_ns) {
        lim->suppressed++;
        return 0;
    }
    *suppressed = lim->suppressed;
    lim->suppressed = 0;
    lim->last_ns = now;
    return 1;
}
