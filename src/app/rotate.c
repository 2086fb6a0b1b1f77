/* rotate.c - see rotate.h */
#include "rotate.h"

#include <errno.h>
#include <stdio.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

int rotate_aside(const char *path, char *to, size_t to_size, char *err, size_t err_size)
{
    struct stat st;
    to[0] = 0;
    if (stat(path, &st) != 0) {
        if (errno == ENOENT)
            return 0;
        snprintf(err, err_size, "%s: %s", path, strerror(errno));
        return -1;
    }
    if (!S_ISREG(st.st_mode) || st.st_size == 0)
        return 0; /* nothing to keep (a FIFO or /dev/null is written as it is) */
    struct tm tm;
    char stamp[32];
    time_t t = st.st_mtim.tv_sec;
    if (!gmtime_r(&t, &tm) || strftime(stamp, sizeof stamp, "%Y%m%dT%H%M%SZ", &tm) == 0)
        snprintf(stamp, sizeof stamp, "%lld", (long long)t);
    for (unsigned i = 0; i < 1000; i++) {
        int n = i ? snprintf(to, to_size, "%s.%s.%u", path, stamp, i)
                  : snprintf(to, to_size, "%s.%s", path, stamp);
        if (n < 0 || (size_t)n >= to_size) {
            snprintf(err, err_size, "%s: name too long to rotate", path);
            return -1;
        }
        /* link, then unlink: a name that is taken is never replaced
         * (rename would) */
        if (link(path, to) == 0) {
            if (unlink(path) != 0) {
                snprintf(err, err_size, "%s: rotated to %s but not removed: %s", path, to,
                         strerror(errno));
                return -1;
            }
            return 0;
        }
        if (errno == EEXIST)
            continue;
        /* no hard links here (vfat...): rename to a name that is free */
        if (errno == EPERM || errno == EOPNOTSUPP || errno == EXDEV) {
            if (access(to, F_OK) == 0)
                continue;
            if (rename(path, to) == 0)
                return 0;
        }
        snprintf(err, err_size, "%s: cannot rotate to %s: %s", path, to, strerror(errno));
        return -1;
    }
    snprintf(err, err_size, "%s: cannot rotate: 1000 rotated copies with its time stamp", path);
    return -1;
}
