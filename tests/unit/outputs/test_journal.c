/*
 * test_journal.c - what the journal hears of the blocks (journal.h): a
 * sensor's status changes in words with their figures (w, value, limits),
 * entering and leaving each state, re-admissions and steps, flapping held
 * to a few lines a minute, a link's drops beginning and ending, wall-clock
 * steps with their size, no line when nothing changed, and no allocation
 * per block.  fkfd's stderr is caught in a file.
 */
#include "journal/journal.h"
#include "log.h"
#include "snapshot.h"
#include "testplant.h"
#include "unit.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

/* Allocations counted (test_no_allocation_per_block): alloc_count.h,
 * not under ASan (the plain build runs the check). */
#include "alloc_count.h"

static const fkfd_config *plant(void)
{
    return tp_load(
        "states = ( { name = \"level\"; unit = \"m\"; } );\n"
        "links = ( { name = \"a\"; type = \"tcp\"; }, { name = \"q\"; type = \"tcp\"; } );\n"
        "queue_size = 16;\n"
        "sensors = (\n"
        "  { name = \"LT1\"; link = \"a\"; address = 0; sigma = 0.01; unit = \"m\";\n"
        "    range = [0.0, 10.0]; stale_after = 0.5;\n"
        "    measures = { level = 1.0; }; reference = true; },\n"
        "  { name = \"LT2\"; link = \"q\"; address = 0; sigma = 0.01; unit = \"m\";\n"
        "    measures = { level = 1.0; }; bias = 0.1; } );\n"
        "calibration = { fault_blocks = 4; };\n");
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
    r->s->block_index = (int64_t)r->block - 1;
    r->s->time = 0.1 * (double)r->block;
    jw_block(r->w, r->s);
}

/* A minute without change: the rate limit's window is new. */
static void quiet(run *r)
{
    for (int b = 0; b < 610; b++)
        step(r);
}

/* One sensor's figures for the next block. */
static void figures(run *r, uint32_t j, uint32_t status, double raw, double w)
{
    snap_sensor *v = &r->s->sensors[j];
    v->status = status;
    if (status & SENSOR_OUT_OF_RANGE) { /* the raw value is the last one in range */
        v->range_value = raw;
        return;
    }
    v->raw = raw;
    v->w = w;
}

/* Every state entered and left, each once, with its figures; the
 * one-block events when they are set; warnings for new trouble. */
static void test_sensor_changes_in_words(void)
{
    run r;
    for (int pass = 0; pass < 2; pass++) {
        /* pass 1: only the warnings */
        log_level = pass ? LOG_LVL_WARNING : LOG_LVL_INFO;
        CHECK(run_begin(&r, plant()));
        catch_begin();
        step(&r);
        figures(&r, 1, SENSOR_NO_DATA, 81.2, 0); /* not said: a slow sensor has it */
        step(&r);
        figures(&r, 1, SENSOR_REJECTED, 81.2, 7.34);
        step(&r);
        figures(&r, 1, SENSOR_REJECTED | SENSOR_FAULTY | SENSOR_NO_DATA, 81.25, -8.06);
        step(&r);
        step(&r); /* no change: no line */
        figures(&r, 1, SENSOR_REJECTED | SENSOR_FAULTY | SENSOR_SUBSTITUTED, 81.3, 8.1);
        r.s->sensors[1].corrected = 80.125;
        r.s->sensors[1].corrected_sd = 0.0312;
        step(&r);
        quiet(&r);
        figures(&r, 1, SENSOR_READMITTED, 80.3, 0.82);
        step(&r);
        figures(&r, 1, SENSOR_STEP, 80.4, 0.5);
        r.s->sensors[1].bias = 0.52;
        r.s->sensors[1].bias_sd = 0.1;
        step(&r);
        figures(&r, 1, SENSOR_OK, 80.4, 0.5); /* the events are over: no line */
        step(&r);
        quiet(&r);
        figures(&r, 1, SENSOR_REJECTED, 85, 4.0); /* rejected, used again without re-admission */
        step(&r);
        figures(&r, 1, SENSOR_OK, 80.5, 0.1);
        step(&r);
        quiet(&r);
        figures(&r, 1, SENSOR_OUT_OF_RANGE, NAN, 0); /* no range configured */
        step(&r);
        figures(&r, 1, SENSOR_OK, 80.5, 0.1);
        step(&r);
        figures(&r, 0, SENSOR_OUT_OF_RANGE, 50, 0);
        step(&r);
        figures(&r, 0, SENSOR_STALE, 2.5, 0);
        step(&r);
        for (int b = 0; b < 9; b++)
            step(&r);
        figures(&r, 0, SENSOR_OK, 2.625, 0.3);
        step(&r);
        const char *t = catch_end();
        printf("%s", t);
        run_end(&r);
        const char *warnings[] = {
            "fkfd: sensor LT2: faulty (rejected 4 blocks in a row; w = -8.1, value 81.25 m)\n",
            "fkfd: sensor LT2: step in its bias found: bias now 0.52 m +- 0.1, its uncertainty "
            "re-opened\n",
            "fkfd: sensor LT2: out of range (value nan: not finite)\n",
            "fkfd: sensor LT1: out of range (value 50 m, plausible [0, 10] m)\n",
            "fkfd: sensor LT1: stale (no sample for 0.5 s, last value 2.5 m); back in range "
            "after 1 block (value 2.5 m)\n",
        };
        const char *notices[] = {
            "fkfd: sensor LT2: rejected (w = 7.3, value 81.2 m)\n",
            "fkfd: sensor LT2: substituted (served 80.125 m +- 0.0312, the estimate from the "
            "other sensors)\n",
            "fkfd: sensor LT2: re-admitted: used again after 614 blocks (w = 0.8, value 80.3 m); "
            "its own value served again after 611 blocks\n",
            "fkfd: sensor LT2: rejected (w = 4.0, value 85 m)\n",
            "fkfd: sensor LT2: used again after 1 block (w = 0.1, value 80.5 m)\n",
            "fkfd: sensor LT2: back in range after 1 block (value 80.5 m)\n",
            "fkfd: sensor LT1: samples again after 1.0 s stale (value 2.625 m)\n",
        };
        size_t nw = sizeof warnings / sizeof *warnings, nn = sizeof notices / sizeof *notices;
        for (size_t i = 0; i < nw; i++)
            CHECK(count(t, warnings[i]) == 1);
        for (size_t i = 0; i < nn; i++)
            CHECK(count(t, notices[i]) == (pass ? 0u : 1u));
        CHECK(count(t, "\n") == nw + (pass ? 0 : nn) && !strstr(t, "no data"));
    }
    log_level = LOG_LVL_INFO;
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
    /* per window: the burst, and the end of the last rejection said */
    CHECK(strstr(t, "; 596 changes before it in 60 s not said\n"));
}

/* Issue 10's stuck sensor: rejected, back, rejected (the window's lines
 * spent), then faulty: that is said all the same, once; and its coming
 * back after it too (issue 11: test_faults saw the journal leave a
 * sensor faulty that had recovered, the line swallowed by the limit). */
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
    CHECK(strstr(t, "sensor LT2: faulty (rejected 4 blocks in a row; w = 0.0, value 0 m); "
                    "2 changes before it in 1 s not said\n"));
    CHECK(strstr(t, "sensor LT2: faulty (rejected 4 blocks in a row; w = 0.0, value 0 m); "
                    "2 changes before it in 1 s not said\n"
                    "fkfd: sensor LT2: used again after 1 block"));
    /* the second faulty is not said again in the window, so neither is
     * its end: bounded */
    CHECK(count(t, "faulty") == 1 && count(t, "\n") == 6);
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

/* Every kind of line, for thousands of blocks: nothing allocated (the
 * estimator thread calls jw_block; the soak test counts allocations). */
static void test_no_allocation_per_block(void)
{
    run r;
    CHECK(run_begin(&r, plant()));
    static const uint32_t cycle[] = {
        SENSOR_OK, SENSOR_REJECTED, SENSOR_REJECTED | SENSOR_FAULTY,
        SENSOR_REJECTED | SENSOR_FAULTY | SENSOR_SUBSTITUTED, SENSOR_READMITTED, SENSOR_STEP,
        SENSOR_OUT_OF_RANGE | SENSOR_SUBSTITUTED, SENSOR_STALE | SENSOR_SUBSTITUTED, SENSOR_OK};
    const int n = (int)(sizeof cycle / sizeof *cycle);
    catch_begin();
    for (int b = 0; b < 4000; b++) {
#if ALLOC_COUNT
        if (b == 200) /* stdio's first uses are behind */
            counting = 1;
#endif
        figures(&r, 0, cycle[(b / 3) % n] & ~(uint32_t)SENSOR_STEP, b % 2 ? NAN : 5.0, 0.5 * b);
        figures(&r, 1, cycle[(b / 7) % n], 80 + 0.01 * b, -0.3 * b);
        r.s->links[1].dropped += (uint64_t)(b % 50 < 10);
        step(&r);
        jw_clock(r.w, (int64_t)(b / 500) * 2000000000LL, r.s->time);
    }
#if ALLOC_COUNT
    counting = 0;
    long got = allocations;
#endif
    const char *t = catch_end();
    run_end(&r);
    unsigned lines = count(t, "\n");
    printf("    %u lines in 4000 blocks\n", lines);
    /* the rate limit: per sensor, link and the clock at most JW_BURST + 1
     * lines a minute (7 minutes), and the trouble not yet said (4 kinds) */
    CHECK(lines > 20 && lines <= 4 * 7 * (JW_BURST + 1 + 4));
#if ALLOC_COUNT
    printf("    %ld allocations\n", got);
    CHECK(got == 0);
#endif
}

int main(void)
{
    log_level = LOG_LVL_INFO;
    UNIT_RUN(test_sensor_changes_in_words);
    UNIT_RUN(test_flapping_sensor_is_held);
    UNIT_RUN(test_trouble_is_said_past_the_burst);
    UNIT_RUN(test_link_drops_begin_and_end);
    UNIT_RUN(test_wall_clock_steps);
    UNIT_RUN(test_no_allocation_per_block);
    return unit_summary("test_journal");
}
