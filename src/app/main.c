/*
 * main.c - fkfd's command line: run in the foreground (systemd style),
 * or check a configuration, print the register map, or replay samples.
 */
#include "check.h"
#include "config.h"
#include "daemon.h"
#include "footprint.h"
#include "log.h"
#include "modbus_server/regmap.h"
#include "modbus_server/status.h"
#include "replay.h"
#include "schema.h"
#include "state_show.h"

#include <getopt.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define FKFD_VERSION "0.1.0"

enum { EXIT_CONFIG = 1, EXIT_USAGE = 2, EXIT_RUNTIME = 3, EXIT_STATUS = 4 };

static void usage(FILE *f)
{
    fputs("usage: fkfd -c FILE [options]\n"
          "  -c, --config FILE       configuration (libconfig; see conf/fkfd.conf)\n"
          "      --check             validate, print the plant, the memory footprint and\n"
          "                          a block's estimation time (timed on synthetic blocks);\n"
          "                          refuse a footprint beyond memory_budget and a step\n"
          "                          beyond half the block period\n"
          "      --allow-large       a footprint beyond memory_budget is a warning, not an\n"
          "                          error (--check, running, --replay)\n"
          "      --allow-slow        with --check: a slow step is a warning, not an error\n"
          "      --register-map      print the Modbus register map as CSV\n"
          "      --keys[=man]        print every configuration key with default and range\n"
          "                          (=man: as the manual page fkfd.conf(5), in roff)\n"
          "      --status [HOST:PORT]\n"
          "                          read a running fkfd's register map, print it as a table\n"
          "                          (default: modbus_server's listen address and port)\n"
          "      --replay IN         estimate recorded samples: a CSV (time,sensor,value)\n"
          "                          or an LCM log with fkf.samples_t ...\n"
          "      --output OUT.csv    ... into this file (one row per block)\n"
          "      --output-covariance replay: each row also carries the full covariance of\n"
          "                          states and calibration terms (cov:<a>:<b> columns)\n"
          "      --max-gap SECONDS   replay: a stretch without samples longer than this is\n"
          "                          skipped as one gap, said and counted (default 3600)\n"
          "      --record FILE       while running, also record the estimated samples\n"
          "      --state [FILE]      print what a state file holds (default: the state\n"
          "                          folder's fkfd.state) and what a start would restore\n"
          "  -v, --verbose           debug logging;  -q, --quiet: warnings and errors only\n"
          "  -V, --version           print the version\n"
          "exit status: 0 ok, 1 configuration error, 2 usage, 3 runtime error,\n"
          "  4 --status could not read the server's map (the message says why)\n",
          f);
}

int main(int argc, char **argv)
{
    enum { OPT_CHECK = 256, OPT_MAP, OPT_KEYS, OPT_REPLAY, OPT_OUTPUT, OPT_RECORD, OPT_STATE,
           OPT_STATUS, OPT_MAX_GAP, OPT_ALLOW_LARGE, OPT_ALLOW_SLOW,
           OPT_OUTPUT_COV };
    static const struct option opts[] = {
        {"config", required_argument, NULL, 'c'},  {"check", no_argument, NULL, OPT_CHECK},
        {"register-map", no_argument, NULL, OPT_MAP}, {"keys", optional_argument, NULL, OPT_KEYS},
        {"replay", required_argument, NULL, OPT_REPLAY},
        {"output", required_argument, NULL, OPT_OUTPUT},
        {"max-gap", required_argument, NULL, OPT_MAX_GAP},
        {"output-covariance", no_argument, NULL, OPT_OUTPUT_COV},
        {"record", required_argument, NULL, OPT_RECORD},
        {"state", optional_argument, NULL, OPT_STATE},
        {"status", optional_argument, NULL, OPT_STATUS},
        {"allow-large", no_argument, NULL, OPT_ALLOW_LARGE},
        {"allow-slow", no_argument, NULL, OPT_ALLOW_SLOW},
        {"verbose", no_argument, NULL, 'v'},      {"quiet", no_argument, NULL, 'q'},
        {"version", no_argument, NULL, 'V'},      {"help", no_argument, NULL, 'h'},
        {NULL, 0, NULL, 0}};
    const char *file = NULL, *replay_in = NULL, *replay_out = NULL, *record = NULL;
    const char *state_file = NULL, *status_at = NULL;
    int do_check = 0, do_map = 0, do_state = 0, do_status = 0, max_gap_set = 0, opt;
    int allow_large = 0, allow_slow = 0;
    replay_opts ropt;
    replay_opts_default(&ropt);
    log_init();
    while ((opt = getopt_long(argc, argv, "c:vqVh", opts, NULL)) != -1) {
        switch (opt) {
        case 'c': file = optarg; break;
        case OPT_CHECK: do_check = 1; break;
        case OPT_MAP: do_map = 1; break;
        case OPT_KEYS:
            if (!optarg)
                config_print_keys(stdout, fkfd_schema());
            else if (strcmp(optarg, "man") == 0)
                config_print_keys_man(stdout, fkfd_schema(), FKFD_VERSION);
            else {
                usage(stderr);
                return EXIT_USAGE;
            }
            return 0;
        case OPT_REPLAY: replay_in = optarg; break;
        case OPT_OUTPUT: replay_out = optarg; break;
        case OPT_MAX_GAP: {
            char *end;
            ropt.max_gap = strtod(optarg, &end);
            if (end == optarg || *end || !(ropt.max_gap >= 0 && ropt.max_gap <= 1e9)) {
                fprintf(stderr, "--max-gap \"%s\": seconds, 0 to 1e9\n", optarg);
                return EXIT_USAGE;
            }
            max_gap_set = 1;
            break;
        }
        case OPT_OUTPUT_COV: ropt.output_covariance = 1; break;
        case OPT_RECORD: record = optarg; break;
        case OPT_STATE: do_state = 1; state_file = optarg; break;
        case OPT_STATUS: do_status = 1; status_at = optarg; break;
        case OPT_ALLOW_LARGE: allow_large = 1; break;
        case OPT_ALLOW_SLOW: allow_slow = 1; break;
        case 'v': log_level = LOG_LVL_DEBUG; break;
        case 'q': log_level = LOG_LVL_WARNING; break;
        case 'V': printf("fkfd %s\n", FKFD_VERSION); return 0;
        case 'h': usage(stdout); return 0;
        default: usage(stderr); return EXIT_USAGE;
        }
    }
    /* --status HOST:PORT and --state FILE as well as --status=HOST:PORT */
    if (do_status && !status_at && optind == argc - 1)
        status_at = argv[optind++];
    if (do_state && !state_file && optind == argc - 1)
        state_file = argv[optind++];
    const int modes = do_check + do_map + do_state + do_status + (replay_in != NULL);
    if (optind < argc || !file || (replay_in && !replay_out) || (replay_out && !replay_in) ||
        modes > 1 || (record && modes) || ((max_gap_set || ropt.output_covariance) && !replay_in) ||
        (allow_slow && !do_check) || (allow_large && (do_map || do_state || do_status))) {
        usage(stderr);
        return EXIT_USAGE;
    }

    static fkfd_config cfg;
    char err[CFG_ERROR_MAX];
    if (config_load(&cfg, fkfd_schema(), file, err, sizeof err) != 0) {
        fprintf(stderr, "%s\n", err);
        return EXIT_CONFIG;
    }
    if (do_check)
        return check_print(&cfg, allow_large, allow_slow) == 0 ? 0 : EXIT_CONFIG;
    if (do_status) {
        int rc = mbs_status_run(&cfg, status_at, stdout, err, sizeof err);
        if (rc != MBS_STATUS_OK)
            fprintf(stderr, "%s\n", err);
        return rc == MBS_STATUS_OK ? 0 : rc == MBS_STATUS_BAD_ADDRESS ? EXIT_USAGE
                                    : rc == MBS_STATUS_NO_MAP   ? EXIT_CONFIG
                                                                : EXIT_STATUS;
    }
    for (uint32_t i = 0; i < cfg.n_warnings; i++)
        pr_warning("%s", cfg.warnings[i]);
    if (do_state)
        return state_show(&cfg, state_file) == 0 ? 0 : EXIT_RUNTIME;
    if (do_map) {
        regmap map;
        if (regmap_build(&map, &cfg, err, sizeof err) != 0) {
            fprintf(stderr, "%s: %s\n", file, err);
            return EXIT_CONFIG;
        }
        regmap_print_csv(&map, stdout);
        regmap_free(&map);
        return 0;
    }
    /* what --check refuses does not start either: before anything large */
    if (footprint_admit(&cfg, allow_large, err, sizeof err) != 0) {
        fprintf(stderr, "%s\n", err);
        return EXIT_CONFIG;
    }
    if (replay_in) {
        if (replay_run_opts(&cfg, replay_in, replay_out, &ropt, err, sizeof err) != 0) {
            fprintf(stderr, "%s\n", err);
            return EXIT_RUNTIME;
        }
        return 0;
    }
    if (daemon_run(&cfg, record, allow_large, err, sizeof err) != 0) {
        pr_err("%s", err);
        return EXIT_RUNTIME;
    }
    return 0;
}
