/*
 * fuzz_lcmlog.c - an LCM log for `fkfd --replay` (src/app/lcmlog.c: the
 * event headers, the fkf.samples_t payloads), then the whole replay of it
 * (the estimates written to /dev/null).
 *
 * Inputs that do not start with the LCM log sync word are not logs to
 * fkfd (replay reads them as CSV, fuzz_csv's business): skipped.
 * Checked: the reader gives only configured sensors and counts that add
 * up; an error names the file; a corrupt event header (a data length of
 * 0x7fffffff, issue 10 defect 2) is an error, not a crash or a 2 GiB
 * allocation; the replay ends within -timeout (defect 3; fuzz_span in
 * fuzz.h leaves out inputs that are merely long) with 0 or an error.
 */
#include "fuzz.h"

#include "lcmlog.h"
#include "replay.h"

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

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static const uint8_t sync[4] = {0xED, 0xA1, 0xDA, 0x01};
    if (size < sizeof sync || memcmp(data, sync, sizeof sync) != 0)
        return 0;
    const fkfd_config *cfg = fuzz_plant();
    const char *path = fuzz_file(data, size);
    char err[CFG_ERROR_MAX];
    FUZZ_CHECK(ll_is_log(path), "a log not told as one");

    /* the reader alone */
    ll_reader *r = ll_open(path, cfg, err, sizeof err);
    FUZZ_CHECK(r, "a readable file refused: %s", err);
    fkfd_sample s;
    int rc;
    uint64_t n = 0;
    fuzz_span span = {llround(cfg->block_period * 1e9), 0, 0};
    while ((rc = ll_next(r, &s, err, sizeof err)) == 1) {
        FUZZ_CHECK(s.sensor < cfg->n_sensors && s.pad == 0, "sensor %u", s.sensor);
        fuzz_span_add(&span, s.t_ns);
        n++;
    }
    if (rc < 0)
        FUZZ_CHECK(strncmp(err, path, strlen(path)) == 0, "error without the file: %s", err);
    ll_counts c;
    ll_counts_get(r, &c);
    fuzz_say("%llu samples up to %lld ns (%llu blocks to replay), %s", (unsigned long long)n,
             (long long)span.last_ns, (unsigned long long)span.blocks, rc ? err : "the end");
    FUZZ_CHECK(c.samples == n && c.sample_events + c.ignored <= c.events &&
                   c.events <= size / 28,
               "counts: %llu samples (%llu given), %llu + %llu of %llu events",
               (unsigned long long)c.samples, (unsigned long long)n,
               (unsigned long long)c.sample_events, (unsigned long long)c.ignored,
               (unsigned long long)c.events);
    ll_close(r);

    /* the replay */
    if (span.blocks > FUZZ_REPLAY_BLOCKS) {
        fuzz_say("not replayed: %llu blocks", (unsigned long long)span.blocks);
        return 0;
    }
    err[0] = 0;
    if (replay_run(cfg, path, "/dev/null", err, sizeof err) != 0)
        FUZZ_CHECK(err[0], "replay failed without a reason");
    return 0;
}
