/*
 * unit.h - a minimal C test runner.  Each test binary lists its cases in
 * main() with UNIT_RUN and ends with unit_summary(), which prints
 * "N passed, N failed" and returns the exit status.
 */
#ifndef UNIT_H
#define UNIT_H

#include <stdio.h>

extern int unit_failed_now;

void unit_fail(const char *file, int line, const char *what);
void unit_run(const char *name, void (*fn)(void));
int unit_summary(const char *suite);

#define CHECK(cond)                                                                                \
    do {                                                                                           \
        if (!(cond)) {                                                                             \
            unit_fail(__FILE__, __LINE__, #cond);                                                  \
            return;                                                                                \
        }                                                                                          \
    } while (0)

/* |a - b| <= tol * max(1, |a|, |b|) */
#define CHECK_CLOSE(a, b, tol)                                                                     \
    do {                                                                                           \
        double ua_ = (a), ub_ = (b);                                                               \
        double sc_ = fabs(ua_) > fabs(ub_) ? fabs(ua_) : fabs(ub_);                                \
        if (sc_ < 1) sc_ = 1;                                                                      \
        if (!(fabs(ua_ - ub_) <= (tol) * sc_)) {                                                   \
            char m_[256];                                                                          \
            snprintf(m_, sizeof m_, "%s = %.17g vs %s = %.17g", #a, ua_, #b, ub_);                \
            unit_fail(__FILE__, __LINE__, m_);                                                     \
            return;                                                                                \
        }                                                                                          \
    } while (0)

#define UNIT_RUN(fn) unit_run(#fn, fn)

#endif
