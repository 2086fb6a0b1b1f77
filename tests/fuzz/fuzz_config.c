/*
 * fuzz_config.c - fkfd's configuration parser with the daemon's schema
 * (src/app/schema.c: every bus, the modbus_server and lcm groups), given
 * the input as a string (config_load_string, as the tests load one) and
 * as a file (config_load, as the daemon does: @include paths are then
 * relative to the file's folder), then what the daemon builds from an accepted
 * configuration: the register map, and, when it is small enough to build
 * here, the block loop and its estimator, run for three blocks (the first
 * with one plausible sample of every sensor).
 *
 * Checked: both ways agree (unless a relative @include is involved); a
 * refused configuration says where ("NAME:LINE: ..."); an
 * accepted one is one fkfd can run: the estimator takes it (issue 10
 * defect 7: values the core refuses must be refused by the parser, with
 * FILE:LINE: KEY), uses every sensor's samples (a sigma the core
 * refuses made a sensor silently unused) and its blocks do not fail
 * (defect 8: a model that cannot be computed is refused at configuration
 * time).  Whether a
 * configuration is too large to run at all is --check's question
 * (defect 6), not this target's: larger than FUZZ_MEMORY, no estimator is
 * built.
 */
#include "fuzz.h"

#include "blockloop.h"
#include "estimator.h"
#include "modbus_server/regmap.h"

#include <math.h>

#define FUZZ_MEMORY (64u << 20)

int LLVMFuzzerInitialize(int *argc, char ***argv);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerInitialize(int *argc, char ***argv)
{
    (void)argc, (void)argv;
    fuzz_init();
    return 0;
}

typedef struct sink {
    fkfd_snapshot *snap;
    uint64_t skipped;          /* rows the core skipped as bad input */
} sink;

static fkfd_snapshot *sink_begin(void *ctx)
{
    return ((sink *)ctx)->snap;
}

static void sink_publish(void *ctx, fkfd_snapshot *snap, const asm_block *block)
{
    (void)block;
    ((sink *)ctx)->skipped += snap->rows_skipped;
}

/* A plausible value of sensor s: inside its range, if it has one. */
static double plausible(const cfg_sensor *s)
{
    if (isfinite(s->range_min) && isfinite(s->range_max))
        return s->range_min / 2 + s->range_max / 2;
    if (isfinite(s->range_min))
        return s->range_min;
    return isfinite(s->range_max) ? s->range_max : 0.0;
}

/* Three blocks, the first with a plausible sample of every sensor: none
 * may fail, and no row of a configured sensor may be skipped as bad input
 * (defect 7: a sensor whose sigma the core refuses was silently never
 * used). */
static void run_blocks(const fkfd_config *cfg)
{
    char err[CFG_ERROR_MAX];
    const uint32_t cap = est_block_capacity(cfg);
    const size_t need = est_memory(cfg) + ASM_RING * asm_memory(cap) +
                        snap_size(cfg->n_states, cfg->n_sensors);
    if (cap == 0 || need > FUZZ_MEMORY)
        return;
    sink sk = {snap_alloc(cfg->n_states, cfg->n_sensors), 0};
    FUZZ_CHECK(sk.snap, "no snapshot of %u states, %u sensors", cfg->n_states, cfg->n_sensors);
    bl_output out = {.begin = sink_begin, .publish = sink_publish, .ctx = &sk};
    err[0] = 0;
    block_loop *bl = bl_create(cfg, NULL, out, err, sizeof err);
    FUZZ_CHECK(bl, "accepted by the parser, refused by the estimator: %s", err);
    const int64_t half = llround(cfg->block_period * 0.5e9);
    for (uint32_t j = 0; j < cfg->n_sensors; j++) {
        fkfd_sample smp = {.t_ns = half, .sensor = j, .value = plausible(&cfg->sensors[j])};
        bl_add(bl, &smp, 0);
    }
    for (int i = 0; i < 3; i++)
        bl_advance(bl, bl_next_close(bl), 0);
    bl_counters c;
    bl_counters_get(bl, &c);
    FUZZ_CHECK(c.block_errors == 0, "accepted by the parser, %llu of %llu blocks failed",
               (unsigned long long)c.block_errors,
               (unsigned long long)(c.blocks + c.block_errors));
    FUZZ_CHECK(sk.skipped == 0, "accepted by the parser, %llu rows skipped as bad input",
               (unsigned long long)sk.skipped);
    bl_destroy(bl);
    snap_free(sk.snap);
}

/* 1 if an @include of the text names a relative path: config_load
 * looks for it next to the file, config_load_string in the working
 * folder, and the two may differ. */
static int relative_include(const char *text)
{
    for (const char *p = text; (p = strstr(p, "@include"));) {
        p += 8;
        while (*p == ' ' || *p == '\t')
            p++;
        if (*p != '"' || p[1] != '/')
            return 1;
    }
    return 0;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static fkfd_config cfg, from_file; /* a megabyte each: not on the stack */
    char err[CFG_ERROR_MAX], file_err[CFG_ERROR_MAX];
    char *text = fuzz_text(data, size);
    /* the tests' way, then the daemon's: the same text from a file */
    int rc = config_load_string(&cfg, fkfd_schema(), text, "fuzz.conf", err, sizeof err);
    int file_rc = config_load(&from_file, fkfd_schema(), fuzz_file(data, size),
                              file_err, sizeof file_err);
    fuzz_say("string: %s; file: %s", rc ? err : "accepted", file_rc ? file_err : "accepted");
    if (!relative_include(text))
        FUZZ_CHECK(rc == file_rc, "from a string %s, from a file %s",
                   rc ? err : "accepted", file_rc ? file_err : "accepted");
    free(text);
    /* libconfig names an included file itself */
    if (rc != 0)
        FUZZ_CHECK(err[0] && strchr(err, ':'), "refused without saying where: \"%s\"", err);
    if (file_rc != 0)
        FUZZ_CHECK(file_err[0] && strchr(file_err, ':'), "refused without saying where: \"%s\"",
                   file_err);
    for (int i = 0; i < 2; i++) {
        const fkfd_config *c = i ? &from_file : &cfg;
        if ((i ? file_rc : rc) != 0)
            continue;
        regmap map;
        if (regmap_build(&map, c, err, sizeof err) == 0)
            regmap_free(&map);
        run_blocks(c);
    }
    return 0;
}

/* libconfig 1.5 (Debian 12) leaks its lexer's string buffers on a
 * syntax error (no %destructor in its grammar): 1 byte for `""` alone.
 * The library's, not fkfd's, and the daemon exits after a syntax error;
 * without this every campaign would end on its first such input.  Only
 * those allocation sites are suppressed (libconfig has no frame pointers:
 * the innermost of its frames is all LeakSanitizer sees), so a leak
 * anywhere else in libconfig (issue 10, defect 11: on a syntax error in
 * an included file) is still found. */
const char *__lsan_default_suppressions(void);
const char *__lsan_default_suppressions(void)
{
    return "leak:libconfig_yylex\nleak:strbuf_append\n";
}
