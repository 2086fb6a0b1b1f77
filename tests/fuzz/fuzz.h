/*
 * fuzz.h - what the libFuzzer targets of tests/fuzz share (README there):
 * quiet logging, an input as a file for the readers that take a path,
 * invariant checks, and the small plant the replay and Modbus targets
 * use.  Header only: each target is one object.
 */
#ifndef FKFD_FUZZ_H
#define FKFD_FUZZ_H

#include "config.h"
#include "log.h"
#include "schema.h"

#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <unistd.h>

/* Log only errors unless FKFD_FUZZ_LOG is set (a replay logs a summary
 * line per run: millions of them in a campaign). */
static inline void fuzz_init(void)
{
    log_level = getenv("FKFD_FUZZ_LOG") ? LOG_LVL_DEBUG : LOG_LVL_ERR - 1;
}

/* data as a file, for the readers that take a path; its path.  A memfd,
 * opened by that path through /proc/self/fd: no file is left behind by a
 * run that crashes (and libFuzzer's fork mode crashes many).  One file
 * per process, rewritten by each call.  An input that cannot be written
 * is the harness's failure, not the target's. */
static inline const char *fuzz_file(const uint8_t *data, size_t size)
{
    static int fd = -1;
    static char path[32];
    if (fd < 0) {
        fd = memfd_create("fkfd-fuzz", MFD_CLOEXEC);
        if (fd < 0) {
            perror("fuzz: memfd_create");
            abort();
        }
        snprintf(path, sizeof path, "/proc/self/fd/%d", fd);
    }
    size_t done = 0;
    if (ftruncate(fd, 0) != 0)
        abort();
    while (done < size) {
        ssize_t w = pwrite(fd, data + done, size - done, (off_t)done);
        if (w <= 0) {
            perror("fuzz: memfd");
            abort();
        }
        done += (size_t)w;
    }
    return path;
}

/* data as a NUL-terminated string (malloc'd): the parsers read text.  A
 * NUL inside the input ends the text there, as it would for them. */
static inline char *fuzz_text(const uint8_t *data, size_t size)
{
    char *t = malloc(size + 1);
    if (!t)
        abort();
    memcpy(t, data, size);
    t[size] = 0;
    return t;
}

/* With FKFD_FUZZ_LOG set, what became of an input (running a corpus by
 * hand: which reproducer is refused, and why). */
static inline void fuzz_say(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
static inline void fuzz_say(const char *fmt, ...)
{
    static int on = -1;
    if (on < 0)
        on = getenv("FKFD_FUZZ_LOG") != NULL;
    if (!on)
        return;
    va_list ap;
    va_start(ap, fmt);
    fputs("fuzz: ", stderr);
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
    va_end(ap);
}

/* An invariant of the code under test does not hold: report it the way
 * the sanitizers do, so that libFuzzer saves the input. */
#define FUZZ_CHECK(cond, ...)                                                                      \
    do {                                                                                           \
        if (!(cond)) {                                                                             \
            fprintf(stderr, "fuzz: %s:%d: %s: ", __FILE__, __LINE__, #cond);                       \
            fprintf(stderr, __VA_ARGS__);                                                          \
            fputc('\n', stderr);                                                                   \
            abort();                                                                               \
        }                                                                                          \
    } while (0)

/* How much a replay of some samples costs, in blocks, so that the
 * replay targets can leave out what is merely long: the block loop
 * estimates every block from t = 0 to the last sample, about 60 us each
 * under ASan.  A gap of more than FUZZ_GAP_BLOCKS counts as one block:
 * replay must skip such a gap as one counted gap (issue 10, defect 3),
 * so that an input with one is always replayed, and one that still takes
 * every empty block times out.  Smaller gaps count in full; inputs of
 * more than FUZZ_REPLAY_BLOCKS are not replayed (a few seconds each: a
 * timeout there would be a slow input, not a defect). */
#define FUZZ_GAP_BLOCKS 10000
#define FUZZ_REPLAY_BLOCKS 20000

typedef struct fuzz_span {
    int64_t period_ns;         /* the block period */
    int64_t last_ns;           /* the latest sample time so far (0: t0) */
    uint64_t blocks;
} fuzz_span;

static inline void fuzz_span_add(fuzz_span *sp, int64_t t_ns)
{
    if (t_ns <= sp->last_ns)
        return; /* late, or in a block already counted */
    const uint64_t gap = ((uint64_t)t_ns - (uint64_t)sp->last_ns) / (uint64_t)sp->period_ns;
    sp->blocks += gap > FUZZ_GAP_BLOCKS ? 1 : gap;
    sp->last_ns = t_ns;
}

/* The replay and Modbus targets' plant (that of tests/unit/support/lcmplant.c): two
 * states, four sensors L0, L1, T0, T1 on two links, biases, a drift, a
 * gain, a range; LCM samples on the default channel FKF_SAMPLES. */
static inline const fkfd_config *fuzz_plant(void)
{
    static const char plant[] =
        "block_period = 0.1;\n"
        "states = ( { name = \"level\"; initial_sigma = 10.0; process_noise = 0.01; },\n"
        "           { name = \"temp\"; initial = 50.0; initial_sigma = 100.0;\n"
        "             process_noise = 0.05; } );\n"
        "dynamics = [1.0, 0.0, 0.0, 1.0];\n"
        "links = ( { name = \"a\"; type = \"tcp\"; port = 15990; },\n"
        "          { name = \"b\"; type = \"tcp\"; port = 15991; poll_period = 0.05; } );\n"
        "sensors = (\n"
        "  { name = \"L0\"; link = \"a\"; address = 0; sigma = 0.01; measures = { level = 1.0; };\n"
        "    reference = true; },\n"
        "  { name = \"L1\"; link = \"b\"; address = 0; sigma = 0.02; measures = { level = 1.0; };\n"
        "    bias = 0.5; drift = 0.001; },\n"
        "  { name = \"T0\"; link = \"a\"; address = 2; sigma = 0.1; measures = { temp = 1.0; };\n"
        "    reference = true; range = [0.0, 100.0]; },\n"
        "  { name = \"T1\"; link = \"b\"; address = 2; sigma = 0.2; measures = { temp = 1.0; };\n"
        "    bias = 5.0; gain = 0.05; }\n"
        ");\n"
        "modbus_server = { enabled = false; };\n"
        "lcm = { publish_samples = true; };\n";
    /* parsed once (static: an fkfd_config is about a megabyte) */
    static fkfd_config cfg;
    static int loaded;
    char err[CFG_ERROR_MAX];
    if (!loaded) {
        if (config_load_string(&cfg, fkfd_schema(), plant, "fuzz-plant.conf", err,
                               sizeof err) != 0) {
            fprintf(stderr, "fuzz: the plant does not load: %s\n", err);
            abort();
        }
        loaded = 1;
    }
    return &cfg;
}

#endif
