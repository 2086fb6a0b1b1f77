/* log.c - see log.h */
#include "log.h"

#include "clock.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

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
    int64_t now = clock_mono_ns();
    if (lim->last_ns && now - lim->last_ns < interval_ns) {
        lim->suppressed++;
        return 0;
    }
    *suppressed = lim->suppressed;
    lim->suppressed = 0;
    lim->last_ns = now;
    return 1;
}
