/*
 * test_rotate.c - what a start finds at its record or log path is kept:
 * renamed aside to PATH.<its mtime, UTC>, byte for byte, never replacing
 * an earlier rotated copy; nothing to keep (no file, an empty one) is
 * left alone.
 */
#include "rotate.h"
#include "unit.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <fcntl.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

static char dir[64];

static int write_text(const char *path, const char *text)
{
    FILE *f = fopen(path, "w");
    if (!f)
        return -1;
    fputs(text, f);
    return fclose(f);
}

static int holds(const char *path, const char *text)
{
    char buf[256] = "";
    FILE *f = fopen(path, "r");
    if (!f)
        return 0;
    size_t n = fread(buf, 1, sizeof buf - 1, f);
    fclose(f);
    buf[n] = 0;
    return strcmp(buf, text) == 0;
}

static void test_rotate_aside(void)
{
    char path[128], to[256], to1[256], want[256], err[256];
    snprintf(path, sizeof path, "%s/record.csv", dir);

    /* nothing there, or nothing in it: left as it is */
    CHECK(rotate_aside(path, to, sizeof to, err, sizeof err) == 0 && to[0] == 0);
    CHECK(write_text(path, "") == 0);
    CHECK(rotate_aside(path, to, sizeof to, err, sizeof err) == 0 && to[0] == 0);
    CHECK(access(path, F_OK) == 0);

    /* a run's record: aside, named by its last modification */
    CHECK(write_text(path, "time,sensor,value\n0.1,L0,2\n") == 0);
    struct stat st;
    CHECK(stat(path, &st) == 0);
    struct tm tm;
    char stamp[32];
    gmtime_r(&st.st_mtim.tv_sec, &tm);
    strftime(stamp, sizeof stamp, "%Y%m%dT%H%M%SZ", &tm);
    snprintf(want, sizeof want, "%s.%s", path, stamp);
    CHECK(rotate_aside(path, to, sizeof to, err, sizeof err) == 0);
    CHECK(strcmp(to, want) == 0);
    CHECK(access(path, F_OK) != 0 && holds(to, "time,sensor,value\n0.1,L0,2\n"));

    /* the next run's, in the same second: a new name, the first kept */
    CHECK(write_text(path, "time,sensor,value\n0.2,L0,3\n") == 0);
    struct timespec times[2] = {st.st_mtim, st.st_mtim};
    CHECK(utimensat(AT_FDCWD, path, times, 0) == 0);
    CHECK(rotate_aside(path, to1, sizeof to1, err, sizeof err) == 0);
    snprintf(want, sizeof want, "%s.%s.1", path, stamp);
    CHECK(strcmp(to1, want) == 0);
    CHECK(holds(to, "time,sensor,value\n0.1,L0,2\n") && holds(to1, "time,sensor,value\n0.2,L0,3\n"));
    unlink(to);
    unlink(to1);

    /* a folder that cannot be written: an error naming the file */
    if (geteuid() != 0) {
        CHECK(write_text(path, "x\n") == 0);
        CHECK(chmod(dir, 0500) == 0);
        CHECK(rotate_aside(path, to, sizeof to, err, sizeof err) == -1);
        CHECK(strncmp(err, path, strlen(path)) == 0);
        CHECK(chmod(dir, 0700) == 0);
        unlink(path);
    }
}

int main(void)
{
    snprintf(dir, sizeof dir, "/tmp/fkfd-rotate-test-XXXXXX");
    if (!mkdtemp(dir))
        return 1;
    UNIT_RUN(test_rotate_aside);
    char p[128];
    snprintf(p, sizeof p, "%s/record.csv", dir);
    unlink(p);
    rmdir(dir);
    return unit_summary("test_rotate");
}
