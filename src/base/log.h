/*
 * log.h - logging to stderr (journald under systemd).  The level is
 * checked before the arguments are evaluated; formats are checked by the
 * compiler; recurring bus errors use the rate-limited form (linuxptp
 * print.h).
 */
#ifndef FKFD_LOG_H
#define FKFD_LOG_H

#include <stdint.h>

enum { LOG_LVL_ERR = 3, LOG_LVL_WARNING = 4, LOG_LVL_NOTICE = 5, LOG_LVL_INFO = 6, LOG_LVL_DEBUG = 7 };

extern int log_level;

void log_init(void);
void log_msg(int level, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

#define LOG_AT(level, ...)                                                                         \
    do {                                                                                           \
        if (log_level >= (level))                                                                  \
            log_msg((level), __VA_ARGS__);                                                         \
    } while (0)
#define pr_err(...) LOG_AT(LOG_LVL_ERR, __VA_ARGS__)
#define pr_warning(...) LOG_AT(LOG_LVL_WARNING, __VA_ARGS__)
#define pr_notice(...) LOG_AT(LOG_LVL_NOTICE, __VA_ARGS__)
#define pr_info(...) LOG_AT(LOG_LVL_INFO, __VA_ARGS__)
#define pr_debug(...) LOG_AT(LOG_LVL_DEBUG, __VA_ARGS__)

/* At most one message per interval for one recurring condition; the next
 * one says how many were suppressed. */
typedef struct log_limit {
    int64_t last_ns;
    uint32_t suppressed;
} log_limit;

int log_limit_pass(log_limit *lim, int64_t interval_ns, uint32_t *suppressed);

#define pr_limited(lim, level, fmt, ...)                                                           \
    do {                                                                                           \
        uint32_t sup_;                                                                             \
        if (log_level >= (level) && log_limit_pass((lim), 10000000000LL, &sup_))                   \
            log_msg((level), fmt " (%u similar suppressed)", ##__VA_ARGS__, sup_);                 \
    } while (0)

#endif
