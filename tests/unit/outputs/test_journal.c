/*
 * test_journal.c - what the journal hears of the blocks (journal.h): a
 * sensor's status changes in words, flapping held to a few lines a
 * minute, a link's drops beginning and ending, wall-clock steps with
 * their size, and no line when nothing changed.  fkfd's stderr is
 * caught in a file.
 */
#include "journal/journal.h"
#include "log.h"
#include "snapshot.h"
#include "testplant.h"
#include "unit.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

static const fkfd_config *plant(void)
{
    return tp_load(
        "states = ( { name = \"level\"; unit = \"m\"; } );\n"
        "links = ( { name = \"a\"; type = \"tcp\"; }, { name = \"q\"; type = \"tcp\"; } );\n"
        "queue_size = 16;\n"
        "sensors = (\n"
        "  { name = \"LT1\"; link = \"a\"; address = 0; sigma = 0.01;\n"
        "    measures = { level = 1.0; }; reference = true; },\n"
        "  { name = \"LT2\"; link = \"q\"; address = 0; sigma = 0.01;\n"
        "    measures = { level = 1.0; }; bias = 0.1; } );\n");
}

/* ---- stderr into a file, read back ---- */

static FILE *caught;
static int saved_fd = -1;

static void catch_begin(void)
{
    fflush(stderr);
    caught = tmpfile();
    saved_fd = dup(2);
    dup2(fileno(caught), 2);
}

/* What was written since catch_begin (static, until the next call). */
static const char *catch_end(void)
{
    static char text[65536];
    fflush(stderr);
    dup2(saved_fd, 2);
    close(saved_fd);
    rewind(caught);
    size_t n = fread(text, 1, sizeof text - 1, caught);
    text[n] = '\0';
    fclose(caught);
    return text;
}

static unsigned count(const char *text, const char *what)
{
    unsigned n = 0;
    for (const char *p = text; (p = strstr(p, what)); p += strlen(what))
        n++;
    return n;
}

typedef struct run {
    jw *w;
    fkfd_snapshot *s;
    uint64_t block;
} run;

static int run_begin(run *r, const fkfd_config *cfg)
{
    r->w = cfg ? jw_create(cfg) : NULL;
    r->s = cfg ? snap_alloc(cfg->n_states, cfg->n_sensors) : NULL;
    r->block = 0;
    if (r->s)
        r->s->n_links = cfg->n_links;
    return r->w && r->s;
}

static void run_end(run *r)
{
    jw_destroy(r->w);
    snap_free(r->s);
}

/* The next block (0.1 s later), with the sensors' status words and the
 * links' dropped counters as they are in r->s. */
static void step(run *r)
{
    r->s->block = ++r->block;
    r->s->time = 0.1 * (double)r->block;
    jw_block(r->w, r->s);
}

static void test_sensor_changes_in_words(void)
{
    run r;
    CHECK(run_begin(&r, plant()));
    catch_begin();
    step(&r);
    r.s->sensors[1].status = SENSOR_NO_DATA; /* not said: a slow sensor has it */
    step(&r);
    r.s->sensors[1].status = SENSOR_REJECTED;
    step(&r);
    r.s->sensors[1].status = SENSOR_REJECTED | SENSOR_FAULTY | SENSOR_NO_DATA;
    step(&r);
    step(&r); /* no change: no line */
    r.s->sensors[1].status = SENSOR_OK;
    step(&r);
    r.s->sensors[0].status = SENSOR_OUT_OF_RANGE;
    step(&r);
    r.s->sensors[0].status = SENSOR_STALE;
    step(&r);
    const char *t = catch_end();
    printf("%s", t);
    run_end(&r);
    CHECK(strstr(t, "sensor LT2: ok -> rejected as an outlier\n"));
    CHECK(strstr(t, "sensor LT2: rejected as an outlier -> rejected as an outlier, faulty "
                    "(rejected block after block)\n"));
    CHECK(strstr(t, "sensor LT2: rejected as an outlier, faulty (rejected block after block) "
                    "-> ok\n"));
    CHECK(strstr(t, "sensor LT1: ok -> out of range (implausible or not finite)\n"));
    CHECK(strstr(t, "sensor LT1: out of range (implausible or not finite) -> stale (no sample "
                    "for stale_after)\n"));
    CHECK(count(t, "\n") == 5 && !strstr(t, "no data"));
}

/* A sensor rejected every other block for five minutes: JW_BURST lines
 * in each minute, then a summary, never one per change. */
static void test_flapping_sensor_is_held(void)
{
    run r;
    CHECK(run_begin(&r, plant()));
    catch_begin();
    for (int b = 0; b < 3000; b++) {
        r.s->sensors[1].status = b % 2 ? SENSOR_REJECTED : SENSOR_OK;
        step(&r);
    }
    r.s->sensors[1].status = SENSOR_OK;
    for (int b = 0; b < 700; b++) /* quiet for 70 s: the last summary comes */
        step(&r);
    const char *t = catch_end();
    run_end(&r);
    unsigned lines = count(t, "\n"), summaries = count(t, "more status changes in the last");
    printf("    %u lines, %u summaries for 1500 changes:\n%.600s", lines, summaries, t);
    CHECK(lines == count(t, "sensor LT2: "));
    /* five windows and the quiet one: at most JW_BURST + 1 lines each */
    CHECK(lines >= 6 && lines <= 6 * (JW_BURST + 1));
    CHECK(summaries >= 1 && strstr(t, "(rejected as an outlier among them), now ok"));
    CHECK(strstr(t, "; 597 changes before it in 60 s not said\n"));
}

/* Issue 10's stuck sensor: rejected, back, rejected (the window's lines
 * spent), then faulty: that is said all the same, once. */
static void test_trouble_is_said_past_the_burst(void)
{
    run r;
    CHECK(run_begin(&r, plant()));
    catch_begin();
    for (int b = 0; b < 6; b++) {
        r.s->sensors[1].status = b % 2 ? SENSOR_OK : SENSOR_REJECTED;
        step(&r);
    }
    r.s->sensors[1].status = SENSOR_REJECTED | SENSOR_FAULTY;
    step(&r);
    r.s->sensors[1].status = SENSOR_OK;
    step(&r);
    r.s->sensors[1].status = SENSOR_REJECTED | SENSOR_FAULTY; /* said once this window */
    step(&r);
    const char *t = catch_end();
    printf("%s", t);
    run_end(&r);
    CHECK(strstr(t, "sensor LT2: ok -> rejected as an outlier, faulty (rejected block after "
                    "block); 3 changes before it in 1 s not said\n"));
    CHECK(count(t, "faulty") == 1 && count(t, "\n") == 4);
}

static void test_link_drops_begin_and_end(void)
{
    run r;
    CHECK(run_begin(&r, plant()));
    catch_begin();
    for (int b = 0; b < 10; b++)
        step(&r);
    for (int b = 0; b < 20; b++) { /* 5 a block for 2 s */
        r.s->links[1].dropped += 5;
        step(&r);
    }
    for (int b = 0; b < 100; b++) /* then none for 10 s */
        step(&r);
    const char *t = catch_end();
    printf("%s", t);
    run_end(&r);
    CHECK(strstr(t, "link q: dropping samples: 5 lost (its queue of 16 is full"));
    CHECK(strstr(t, "link q: no samples dropped for 5 s: 100 lost in the 1.9 s before (100 "
                  "since start)\n"));
    CHECK(count(t, "\n") == 2 && !strstr(t, "link a"));
}

static void test_wall_clock_steps(void)
{
    run r;
    CHECK(run_begin(&r, plant()));
    catch_begin();
    int64_t off = 1700000000LL * 1000000000LL;
    uint64_t steps = 0;
    for (int b = 0; b < 100; b++) /* NTP's slew, 500 ppm of 0.1 s: no step */
        steps += jw_clock(r.w, off += 50000, 0.1 * b);
    uint64_t before = steps;
    steps = jw_clock(r.w, off += 3600LL * 1000000000LL, 10.0);
    CHECK(jw_clock(r.w, off, 10.1) == 1);
    steps = jw_clock(r.w, off -= 7200LL * 1000000000LL, 12.0);
    uint64_t small = jw_clock(r.w, off += 999000000LL, 12.1); /* within 1 s: not a step */
    const char *t = catch_end();
    printf("%s", t);
    run_end(&r);
    CHECK(before == 0 && steps == 2 && small == 2);
    CHECK(strstr(t, "wall clock stepped by +3600.000 s: blocks go on on the monotonic clock"));
    CHECK(strstr(t, "wall clock stepped by -7200.000 s: "));
    CHECK(count(t, "\n") == 2);
}

int main(void)
{
    log_level = LOG_LVL_INFO;
    UNIT_RUN(test_sensor_changes_in_words);
    UNIT_RUN(test_flapping_sensor_is_held);
    UNIT_RUN(test_trouble_is_said_past_the_burst);
    UNIT_RUN(test_link_drops_begin_and_end);
    UNIT_RUN(test_wall_clock_steps);
    return unit_summary("test_journal");
}
