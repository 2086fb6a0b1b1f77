/* unit.c - the runner behind unit.h. */
#include "unit.h"

int unit_failed_now;
static int passed, failed;

void unit_fail(const char *file, int line, const char *what)
{
    unit_failed_now = 1;
    printf("    %s:%d: check failed: %s\n", file, line, what);
}

void unit_run(const char *name, void (*fn)(void))
{
    unit_failed_now = 0;
    fn();
    if (unit_failed_now) {
        failed++;
        printf("FAIL %s\n", name);
    } else {
        passed++;
        printf("ok   %s\n", name);
    }
    fflush(stdout);
}

int unit_summary(const char *suite)
{
    printf("%s: %d passed, %d failed\n", suite, passed, failed);
    return failed ? 1 : 0;
}
