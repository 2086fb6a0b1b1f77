/*
 * test_csv_in.c - the samples CSV reader (replay's input) on what a
 * damaged or hand-edited file holds: lines at the length limit (the last
 * one without its newline), a NUL byte, times that are no number (".")
 * or negative or beyond int64 nanoseconds; each an error naming
 * FILE:LINE, or read exactly.  And replay over a jump in time: a gap
 * beyond --max-gap is skipped as one, not written block by block.
 */
#include "csv_in.h"
#include "lcmplant.h"
#include "replay.h"
#include "unit.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

static const fkfd_config *cfg;
static char dir[64];

/* Reads text (len bytes, may hold NULs) from memory: the samples in n,
 * then the result of the call that stopped (0 at the end, -1), err set. */
static int read_text(const char *text, size_t len, int *n, fkfd_sample *last, char *err,
                     size_t err_size)
{
    FILE *f = fmemopen((void *)text, len, "r");
    if (!f)
        return -2;
    csv_in_reader r;
    int rc = csv_in_open(&r, f, "in.csv", cfg, err, err_size);
    *n = 0;
    if (rc == 0)
        while ((rc = csv_in_next(&r, last, err, err_size)) == 1)
            (*n)++;
    fclose(f);
    return rc;
}

/* "time,sensor,value" then one line of exactly `chars` characters (the
 * time padded with leading spaces), then `tail` */
static size_t padded(char *buf, int chars, const char *tail)
{
    const char *rest = "1.5,L0,2.25";
    int pad = chars - (int)strlen(rest);
    size_t o = (size_t)sprintf(buf, "time,sensor,value\n");
    memset(buf + o, ' ', (size_t)pad);
    o += (size_t)pad;
    o += (size_t)sprintf(buf + o, "%s%s", rest, tail);
    return o;
}

static void test_line_length_limit(void)
{
    static char buf[2048];
    char err[256];
    fkfd_sample s;
    int n;
    /* 511 characters: the last line, without a newline (was refused as
     * too long), with "\n", with "\r\n", then another line */
    static const char *const tails[] = {"", "\n", "\r\n", "\n2,L0,3\n"};
    for (size_t i = 0; i < sizeof tails / sizeof tails[0]; i++) {
        size_t len = padded(buf, CSV_IN_LINE_MAX, tails[i]);
        int rc = read_text(buf, len, &n, &s, err, sizeof err);
        if (rc != 0)
            printf("    tail %zu: %s\n", i, err);
        CHECK(rc == 0 && n == (i == 3 ? 2 : 1));
        if (i < 3)
            CHECK(s.t_ns == 1500000000LL && s.value == 2.25 && s.sensor == 0);
    }
    /* 512: too long, said with the line */
    for (size_t i = 0; i < 2; i++) {
        size_t len = padded(buf, CSV_IN_LINE_MAX + 1, tails[i]);
        CHECK(read_text(buf, len, &n, &s, err, sizeof err) == -1 && n == 0);
        CHECK(strcmp(err, "in.csv:2: line longer than 511 characters") == 0);
    }
}

static void test_nul_byte(void)
{
    static const char text[] = "time,sensor,value\n1,L0,2\n1.5,L\0000,2.25\n";
    char err[256];
    fkfd_sample s;
    int n;
    /* was: "line too long" */
    CHECK(read_text(text, sizeof text - 1, &n, &s, err, sizeof err) == -1 && n == 1);
    if (strcmp(err, "in.csv:3: a NUL byte at column 6 (not a text file?)") != 0)
        printf("    got %s\n", err);
    CHECK(strcmp(err, "in.csv:3: a NUL byte at column 6 (not a text file?)") == 0);
}

static void test_bad_times(void)
{
    static const struct {
        const char *time, *msg;
    } cases[] = {
        /* "." was read as time 0 */
        {".", "in.csv:2: bad time \".\" (seconds since the start, e.g. 12.5)"},
        {"-", "in.csv:2: bad time \"-\" (seconds since the start, e.g. 12.5)"},
        {"nan", "in.csv:2: bad time \"nan\" (seconds since the start, e.g. 12.5)"},
        {"inf", "in.csv:2: bad time \"inf\" (seconds since the start, e.g. 12.5)"},
        {"1e3", "in.csv:2: bad time \"1e3\" (seconds since the start, e.g. 12.5)"},
        {"-0.5", "in.csv:2: negative time \"-0.5\""},
        {"9999999999",
         "in.csv:2: time \"9999999999\" beyond what int64 nanoseconds hold (292 years)"},
        {"9223372036.854775808",
         "in.csv:2: time \"9223372036.854775808\" beyond what int64 nanoseconds hold (292 "
         "years)"},
    };
    char text[128], err[256];
    fkfd_sample s;
    int n;
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        snprintf(text, sizeof text, "time,sensor,value\n%s,L0,2\n", cases[i].time);
        int rc = read_text(text, strlen(text), &n, &s, err, sizeof err);
        if (rc != -1 || strcmp(err, cases[i].msg) != 0)
            printf("    %s: rc %d, %s\n", cases[i].time, rc, rc ? err : "");
        CHECK(rc == -1 && strcmp(err, cases[i].msg) == 0);
    }
    /* the largest time there is still reads exactly */
    snprintf(text, sizeof text, "time,sensor,value\n9223372036.854775807,L0,2\n");
    CHECK(read_text(text, strlen(text), &n, &s, err, sizeof err) == 0 && n == 1 &&
          s.t_ns == INT64_MAX);
}

static int count_lines(const char *path)
{
    FILE *f = fopen(path, "r");
    int l = 0, ch;
    while (f && (ch = getc(f)) != EOF)
        l += ch == '\n';
    if (f)
        fclose(f);
    return l;
}

/* Data row k (0-based) of the estimates CSV: its time and temp.sd
 * (columns block,time,level,level.sd,temp,temp.sd). */
static int row_at(const char *path, int k, double *time, double *sd)
{
    FILE *f = fopen(path, "r");
    char line[8192];
    int i = -1, ok = 0;
    while (f && fgets(line, sizeof line, f))
        if (i++ == k) {
            char *p = strchr(line, ',');
            *time = strtod(p + 1, &p);
            for (int c = 0; c < 3 && p; c++)
                p = strchr(p + 1, ',');
            *sd = p ? strtod(p + 1, NULL) : NAN;
            ok = p != NULL;
            break;
        }
    if (f)
        fclose(f);
    return ok;
}

/* samples in blocks 0..9, then (jump s later) of L0 alone in 10 blocks
 * more: the temperature is forecast only */
static void write_jump(const char *path, const char *jump_at)
{
    FILE *f = fopen(path, "w");
    fprintf(f, "time,sensor,value\n");
    for (int k = 0; k < 10; k++)
        fprintf(f, "0.%d5,L0,2.0%d\n0.%d6,T0,50.%d\n", k, k, k, k);
    for (int k = 0; k < 10; k++)
        fprintf(f, "%s.%d5,L0,2.1%d\n", jump_at, k, k);
    fclose(f);
}

static void test_gap_skipped(void)
{
    char in[128], out[128], err[512];
    snprintf(in, sizeof in, "%s/jump.csv", dir);
    snprintf(out, sizeof out, "%s/jump_out.csv", dir);
    /* 1e5 s on 0.1 s blocks: a million empty blocks (the unfixed replay
     * wrote every one); 9e9 s: 272 MB in 10 s, ~55 TB in all */
    static const char *const jumps[] = {"100000", "9000000000"};
    for (size_t i = 0; i < 2; i++) {
        write_jump(in, jumps[i]);
        int rc = replay_run(cfg, in, out, err, sizeof err);
        if (rc)
            printf("    %s\n", err);
        CHECK(rc == 0);
        /* header, 10 blocks, the 10 after the gap */
        CHECK(count_lines(out) == 21);
        double t9, sd9, t10, sd10;
        CHECK(row_at(out, 9, &t9, &sd9) && row_at(out, 10, &t10, &sd10));
        CHECK_CLOSE(t9, 1.0, 1e-12);
        CHECK_CLOSE(t10, atof(jumps[i]) + 0.1, 1e-12);
        /* the states forecast over the gap: the temperature's variance
         * grew by the process noise (0.05^2 per second) of the skipped
         * blocks and of block 10 after them, exactly as in as many empty
         * blocks (level and temp are independent here) */
        const double skipped = atof(jumps[i]) * 10 - 10; /* blocks 10 .. jump/T - 1 */
        CHECK_CLOSE(sd10 * sd10, sd9 * sd9 + (skipped + 1) * 0.05 * 0.05 * 0.1, 1e-9);
    }
    /* a gap within --max-gap is replayed block by block, as live */
    write_jump(in, "20");
    CHECK(replay_run(cfg, in, out, err, sizeof err) == 0);
    CHECK(count_lines(out) == 1 + 210);
    double t_live[10], sd_live[10], t, sd;
    for (int k = 0; k < 10; k++)
        CHECK(row_at(out, 200 + k, &t_live[k], &sd_live[k]));
    /* ... and skipped with --max-gap 5: the same states after it */
    replay_opts o;
    replay_opts_default(&o);
    o.max_gap = 5;
    CHECK(replay_run_opts(cfg, in, out, &o, err, sizeof err) == 0);
    CHECK(count_lines(out) == 21);
    for (int k = 0; k < 10; k++) {
        CHECK(row_at(out, 10 + k, &t, &sd));
        CHECK(t == t_live[k]);
        CHECK_CLOSE(sd, sd_live[k], 1e-12);
    }
    /* a time whose block can never close (t_ns near INT64_MAX never
     * ended): refused where it is */
    FILE *f = fopen(in, "w");
    fprintf(f, "time,sensor,value\n0.05,L0,2\n9223372036.8,L0,2\n");
    fclose(f);
    CHECK(replay_run(cfg, in, out, err, sizeof err) == -1);
    char want[256];
    snprintf(want, sizeof want, "%s:3: time 9223372036.800000000 s beyond the last block fkfd "
             "can close (9223372036.600000000 s)", in);
    if (strcmp(err, want) != 0)
        printf("    got  %s\n    want %s\n", err, want);
    CHECK(strcmp(err, want) == 0);
    unlink(in);
    unlink(out);
}

int main(void)
{
    const char *d = lcmplant_tmpdir();
    cfg = lcmplant_config("publish_samples = true;");
    if (!d || !cfg)
        return 1;
    snprintf(dir, sizeof dir, "%s", d);
    UNIT_RUN(test_line_length_limit);
    UNIT_RUN(test_nul_byte);
    UNIT_RUN(test_bad_times);
    UNIT_RUN(test_gap_skipped);
    rmdir(dir);
    return unit_summary("test_csv_in");
}
