/*
 * test_persist.c - the daemon's saves keep the last good state: a newest
 * file that is damaged (and was refused at start) is replaced without
 * being rotated over .prev, so that a crash before the next save still
 * finds a good state (the CI failure of test_crash_loop, seed 20261215
 * round 80: a truncated fkfd.state became .prev, a SIGKILL between the
 * renames left only it); a good newest file does become .prev.
 */
#include "estimator.h"
#include "persist.h"
#include "statefile.h"
#include "testplant.h"
#include "unit.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

static const char plant[] =
    "block_period = 0.1;\n"
    "states = ( { name = \"level\"; initial_sigma = 10.0; process_noise = 0.01; } );\n"
    "links = ( { name = \"l\"; type = \"tcp\"; } );\n"
    "sensors = (\n"
    "  { name = \"REF\"; link = \"l\"; address = 0; sigma = 0.01; measures = { level = 1.0; };\n"
    "    reference = true; },\n"
    "  { name = \"B\"; link = \"l\"; address = 2; sigma = 0.02; measures = { level = 1.0; };\n"
    "    bias = 1.0; }\n"
    ");\n";

static void put(const char *dir, const char *name, const void *data, size_t len)
{
    char path[128];
    snprintf(path, sizeof path, "%s/%s", dir, name);
    FILE *f = fopen(path, "wb");
    if (f) {
        fwrite(data, 1, len, f);
        fclose(f);
    }
}

/* 1 when DIR/NAME holds a state file that parses, with its saved_wall_ns */
static int good(const char *dir, const char *name, int64_t *wall)
{
    char path[128], err[256];
    snprintf(path, sizeof path, "%s/%s", dir, name);
    void *buf;
    size_t len;
    sf_image img;
    int ok = sf_read(path, SF_MAX_FILE, &buf, &len, err, sizeof err) == 0 &&
             sf_parse(buf, len, &img, err, sizeof err) == 0;
    if (ok)
        *wall = img.h->saved_wall_ns;
    free(buf);
    return ok;
}

static void final_save(const char *dir, estimator *e, int64_t wall)
{
    persist *p = persist_create(dir, e, 60.0);
    if (p)
        persist_final(p, e, 0.0, wall, NULL, NULL);
    persist_destroy(p);
}

static void test_damaged_newest_is_not_kept(void)
{
    const fkfd_config *cfg = tp_load("%s", plant);
    CHECK(cfg);
    char err[256], dir[] = "/tmp/fkfd-persist-XXXXXX";
    CHECK(mkdtemp(dir));
    estimator *e = est_create(cfg, NULL, err, sizeof err);
    CHECK(e);
    int64_t wall = 0;

    /* two good saves: the first becomes .prev */
    final_save(dir, e, 1000);
    final_save(dir, e, 2000);
    CHECK(good(dir, SF_NAME, &wall) && wall == 2000);
    CHECK(good(dir, SF_PREV_NAME, &wall) && wall == 1000);

    /* the newest damaged (as a crash or a bad disk leaves it): the next
     * save replaces it and .prev, the last good one, stays */
    put(dir, SF_NAME, "FKFDSTAT truncated", 18);
    final_save(dir, e, 3000);
    CHECK(good(dir, SF_NAME, &wall) && wall == 3000);
    CHECK(good(dir, SF_PREV_NAME, &wall) && wall == 1000);

    /* that save is good: the one after keeps it */
    final_save(dir, e, 4000);
    CHECK(good(dir, SF_PREV_NAME, &wall) && wall == 3000);
    CHECK(good(dir, SF_NAME, &wall) && wall == 4000);

    char path[128];
    const char *names[] = {SF_NAME, SF_PREV_NAME};
    for (int i = 0; i < 2; i++) {
        snprintf(path, sizeof path, "%s/%s", dir, names[i]);
        CHECK(unlink(path) == 0);
    }
    /* no temporary file is left behind */
    CHECK(rmdir(dir) == 0);
    est_destroy(e);
}

int main(void)
{
    UNIT_RUN(test_damaged_newest_is_not_kept);
    return unit_summary("persist");
}
