/*
 * fuzz_csv.c - the samples CSV of `fkfd --replay` (src/app/csv_in.c), then
 * the whole replay of it (replay.c: the block loop and the estimator, the
 * estimates written to /dev/null).
 *
 * Checked: the reader gives only configured sensors; an error names the
 * file and a line of the input, and "too long" only for a line of more
 * than 511 bytes; a last line reads the same without its '\n' as with it;
 * csv_parse_time accepts only a number and reads back what
 * csv_format_time wrote for it; the replay ends within libFuzzer's
 * -timeout (a time jump must not make it estimate every empty block up
 * to it, issue 10 defect 3; fuzz_span in fuzz.h leaves out inputs that
 * are merely long) with 0 or an error.
 */
#include "fuzz.h"

#include "csv_in.h"
#include "quote.h"
#include "replay.h"

#include <ctype.h>
#include <math.h>

int LLVMFuzzerInitialize(int *argc, char ***argv);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerInitialize(int *argc, char ***argv)
{
    (void)argc, (void)argv;
    fuzz_init();
    fuzz_plant();
    return 0;
}

/* The number of lines of the input (a last one without '\n' counts). */
static unsigned long count_lines(const uint8_t *data, size_t size)
{
    unsigned long n = 0;
    for (size_t i = 0; i < size; i++)
        n += data[i] == '\n';
    return n + (size && data[size - 1] != '\n');
}

/* "fuzz.csv:LINE: " with 1 <= LINE <= lines (one more for a line the
 * reader counts past the end). */
static void check_where(const char *err, unsigned long lines)
{
    char *end;
    FUZZ_CHECK(strncmp(err, "fuzz.csv:", 9) == 0, "error without the file: %s", err);
    unsigned long line = strtoul(err + 9, &end, 10);
    FUZZ_CHECK(end != err + 9 && *end == ':' && line >= 1 && line <= lines + 1,
               "error without a line of the input (%lu lines): %s", lines, err);
}

/* Every line's first field as a time field alone: a time is a number,
 * and what csv_format_time writes for it reads back the same. */
static void check_times(const uint8_t *data, size_t size)
{
    char field[64], back[64];
    for (size_t at = 0; at < size;) {
        size_t n = 0;
        while (at + n < size && n + 1 < sizeof field && data[at + n] != '\n' &&
               data[at + n] != ',')
            n++;
        memcpy(field, data + at, n);
        field[n] = 0;
        int64_t ns, again;
        if (csv_parse_time(field, &ns) == 0) {
            int digit = 0;
            for (const char *p = field; *p; p++)
                digit |= isdigit((unsigned char)*p);
            FUZZ_CHECK(digit, "\"%s\" read as a time (%lld ns)", field, (long long)ns);
            csv_format_time(back, sizeof back, ns);
            FUZZ_CHECK(csv_parse_time(back, &again) == 0 && again == ns,
                       "\"%s\": %lld ns, written \"%s\", read back differently", field,
                       (long long)ns, back);
        }
        const uint8_t *nl = memchr(data + at, '\n', size - at);
        at = nl ? (size_t)(nl - data) + 1 : size;
    }
}

/* Bytes in line `line` (1-based) of the input, without its '\n'. */
static size_t line_length(const uint8_t *data, size_t size, unsigned long line)
{
    size_t at = 0;
    for (unsigned long l = 1; l < line && at < size; l++) {
        const uint8_t *nl = memchr(data + at, '\n', size - at);
        at = nl ? (size_t)(nl - data) + 1 : size;
    }
    const uint8_t *nl = at < size ? memchr(data + at, '\n', size - at) : NULL;
    return (nl ? (size_t)(nl - data) : size) - at;
}

typedef struct csv_result {
    int rc;                    /* csv_in_open's, then csv_in_next's last */
    uint64_t samples;
    fuzz_span span;
    char err[CFG_ERROR_MAX];
} csv_result;

/* The reader alone, from memory. */
static void read_all(const fkfd_config *cfg, const uint8_t *data, size_t size, csv_result *out)
{
    static const char empty[1];
    FILE *f = fmemopen(size ? (void *)data : (void *)empty, size ? size : 1, "r");
    if (!f)
        abort();
    if (!size)
        fgetc(f); /* an empty file: fmemopen wants at least one byte */
    csv_in_reader r;
    out->samples = 0;
    out->err[0] = 0;
    out->span = (fuzz_span){llround(cfg->block_period * 1e9), 0, 0};
    out->rc = csv_in_open(&r, f, "fuzz.csv", cfg, out->err, sizeof out->err);
    if (out->rc == 0) {
        fkfd_sample s;
        while ((out->rc = csv_in_next(&r, &s, out->err, sizeof out->err)) == 1) {
            FUZZ_CHECK(s.sensor < cfg->n_sensors && s.pad == 0, "sensor %u", s.sensor);
            fuzz_span_add(&out->span, s.t_ns);
            out->samples++;
        }
    }
    fclose(f);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    const fkfd_config *cfg = fuzz_plant();
    const unsigned long lines = count_lines(data, size);
    char err[CFG_ERROR_MAX];
    check_times(data, size);

    static csv_result res, with_nl;
    read_all(cfg, data, size, &res);
    fuzz_say("%llu samples up to %lld ns (%llu blocks to replay), %s",
             (unsigned long long)res.samples, (long long)res.span.last_ns,
             (unsigned long long)res.span.blocks, res.rc ? res.err : "the end");
    if (res.rc < 0) {
        check_where(res.err, lines);
        /* "too long" only for a line longer than the 511 characters that
         * the reader's 512 bytes hold: not for a NUL in a short one, nor
         * for a 511-character last line (issue 10, defect 11) */
        char *reason;
        unsigned long line = strtoul(res.err + 9, &reason, 10);
        if (strncmp(reason, ": line too long", 15) == 0)
            FUZZ_CHECK(line_length(data, size, line) > 511, "line %lu of %zu bytes: %s", line,
                       line_length(data, size, line), res.err);
    }
    /* a last line without its '\n' reads as with it (defect 11: a
     * 511-character last line was refused as too long) */
    if (size && data[size - 1] != '\n') {
        uint8_t *copy = malloc(size + 1);
        if (!copy)
            abort();
        memcpy(copy, data, size);
        copy[size] = '\n';
        read_all(cfg, copy, size + 1, &with_nl);
        free(copy);
        FUZZ_CHECK(res.rc == with_nl.rc && res.samples == with_nl.samples &&
                       strcmp(res.err, with_nl.err) == 0,
                   "without the last '\\n': %llu samples, %s; with it: %llu samples, %s",
                   (unsigned long long)res.samples, res.rc ? res.err : "the end",
                   (unsigned long long)with_nl.samples, with_nl.rc ? with_nl.err : "the end");
    }

    /* the replay, from a file as fkfd --replay reads one */
    if (res.span.blocks > FUZZ_REPLAY_BLOCKS) {
        fuzz_say("not replayed: %llu blocks", (unsigned long long)res.span.blocks);
        return 0;
    }
    err[0] = 0;
    if (replay_run(cfg, fuzz_file(data, size), "/dev/null", err, sizeof err) != 0)
        FUZZ_CHECK(err[0], "replay failed without a reason");
    fuzz_say("replay: %s", err[0] ? err : "done");
    return 0;
}
