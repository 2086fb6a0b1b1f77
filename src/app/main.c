/*
 * main.c - fkfd's command line: run in the foreground (systemd style),
 * or check a configuration, print the register map, or replay samples.
 */
#include "assembler.h"
#include "config.h"
#include "daemon.h"
#include "estimator.h"
#include "modbus_server/image.h"
#include "lcmpub.h"
#include "log.h"
#include "queue.h"
#include "regmap.h"
#include "replay.h"
#include "snapshot.h"

#include <getopt.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define FKFD_VERSION "0.1.0"

enum { EXIT_CONFIG = 1, EXIT_USAGE = 2, EXIT_RUNTIME = 3 };

static void usage(FILE *f)
{
    fputs("usage: fkfd -c FILE [options]\n"
          "  -c, --config FILE       configuration (libconfig; see conf/fkfd.conf)\n"
          "      --check             validate, print the plant and the memory footprint\n"
          "      --register-map      print the Modbus register map as CSV\n"
          "      --keys              print every configuration key with default and range\n"
          "      --replay IN         estimate recorded samples: a CSV (time,sensor,value)\n"
          "                          or an LCM log with fkf.samples_t ...\n"
          "      --output OUT.csv    ... into this file (one row per block)\n"
          "      --record FILE       while running, also record the estimated samples\n"
          "  -v, --verbose           debug logging;  -q, --quiet: warnings and errors only\n"
          "  -V, --version           print the version\n",
          f);
}

static const char *mib(size_t bytes, char *buf, size_t size)
{
    if (bytes < 1024 * 1024)
        snprintf(buf, size, "%.1f KiB", (double)bytes / 1024.0);
    else
        snprintf(buf, size, "%.2f MiB", (double)bytes / (1024.0 * 1024.0));
    return buf;
}

static void print_terms(const cfg_sensor *s)
{
    if (s->reference) {
        printf("reference");
        return;
    }
    const char *sep = "";
    if (s->bias_col >= 0) {
        printf("bias (prior sd %g)", s->bias_sigma);
        sep = ", ";
    }
    if (s->drift_col >= 0) {
        printf("%sdrift (prior sd %g/s)", sep, s->drift_sigma);
        sep = ", ";
    }
    if (s->gain_col >= 0)
        printf("%sgain (prior sd %g)", sep, s->gain_sigma);
}

static int check(const fkfd_config *cfg)
{
    char err[CFG_ERROR_MAX], b1[32];
    regmap map;
    if (regmap_build(&map, cfg, err, sizeof err) != 0) {
        fprintf(stderr, "%s: %s\n", cfg->file, err);
        return EXIT_CONFIG;
    }
    printf("%s: valid\n", cfg->file);
    printf("plant: %u states, %u links, %u sensors, %u calibration parameters\n", cfg->n_states,
           cfg->n_links, cfg->n_sensors, cfg->n_cal);
    for (uint32_t i = 0; i < cfg->n_states; i++)
        printf("  state %-16s [%s] initial %g sd %g, process noise %g/sqrt(s)\n",
               cfg->states[i].name, cfg->states[i].unit, cfg->states[i].initial,
               cfg->states[i].initial_sigma, cfg->states[i].process_noise);
    for (uint32_t i = 0; i < cfg->n_links; i++) {
        const cfg_link *l = &cfg->links[i];
        if (l->type == CFG_LINK_CAN) {
            printf("  link  %-16s can %s%s%s%s\n", l->name, l->interface, l->fd ? " fd" : "",
                   l->dbc[0] ? ", dbc " : "", l->dbc);
            continue;
        }
        if (l->type == CFG_LINK_TCP)
            printf("  link  %-16s tcp %s:%u", l->name, l->host, l->port);
        else
            printf("  link  %-16s rtu %s %u %u%c%u", l->name, l->device, l->baud, l->data_bits,
                   l->parity, l->stop_bits);
        printf(", unit %u, poll %g s, timeout %g s\n", l->unit_id, l->poll_period, l->timeout);
    }
    for (uint32_t i = 0; i < cfg->n_sensors; i++) {
        const cfg_sensor *s = &cfg->sensors[i];
        if (cfg->links[s->link].type == CFG_LINK_CAN) {
            printf("  sensor %-15s %s id 0x%X%s bits %u|%u %s %s", s->name,
                   cfg->links[s->link].name, s->can_id, s->extended ? " ext" : "", s->start_bit,
                   s->length, s->byte_order ? "motorola" : "intel",
                   s->is_signed ? "signed" : "unsigned");
            if (s->has_mux)
                printf(" mux %u|%u=%u", s->mux.start_bit, s->mux.length, s->mux.value);
            if (s->message[0])
                printf(" (%s.%s)", s->message, s->signal);
            printf(", period %g s", s->period);
        } else {
            printf("  sensor %-15s %s unit %u FC%u @%u %s", s->name, cfg->links[s->link].name,
                   s->unit_id, s->function, s->address, config_reg_type_name(s->type));
        }
        if (cfg->links[s->link].type != CFG_LINK_CAN && config_reg_count(s->type) == 2)
            printf(" %s", word_order_name(s->word_order));
        if (s->scale != 1 || s->offset != 0)
            printf(" x %g %+g", s->scale, s->offset);
        printf(", sigma %g %s: ", s->sigma, s->unit);
        print_terms(s);
        printf("\n");
    }
    printf("blocks: %g s, grace %g s, up to %u samples per block\n", cfg->block_period, cfg->grace,
           est_block_capacity(cfg));
    if (cfg->window)
        printf("calibration: moving window of %u blocks (%g s)\n", cfg->window,
               cfg->window * cfg->block_period);
    else
        printf("calibration: forgetting factor %g (time constant %g s)\n", cfg->forgetting,
               cfg->forgetting < 1 ? cfg->block_period / (1 - cfg->forgetting) : 0.0);
    if (cfg->modbus.enabled)
        printf("modbus server: %s:%u unit %u, up to %u clients, %u registers\n",
               cfg->modbus.listen, cfg->modbus.port, cfg->modbus.unit_id,
               cfg->modbus.max_clients, map.n_regs);
    if (cfg->lcm.enabled)
        printf("lcm: %s, %s and %s%s%s, up to %u blocks queued\n", cfg->lcm.url,
               cfg->lcm.estimate_channel, cfg->lcm.health_channel,
               cfg->lcm.publish_samples ? ", samples on " : " (no samples)",
               cfg->lcm.publish_samples ? cfg->lcm.samples_channel : "", cfg->lcm.queue_blocks);
    for (uint32_t i = 0; i < cfg->n_warnings; i++)
        printf("warning: %s\n", cfg->warnings[i]);

    const size_t est = est_memory(cfg);
    const size_t queues = (size_t)cfg->n_links * sq_memory(cfg->queue_size);
    const size_t blocks = asm_memory(est_block_capacity(cfg));
    const size_t snaps = snap_memory(cfg->n_states, cfg->n_sensors);
    /* the map, and the server's register image encoded through it */
    const size_t mapm = (size_t)map.n_entries * sizeof(rm_entry) +
                        (cfg->modbus.enabled ? mbs_image_memory(map.n_regs) : 0);
    const size_t lcm = cfg->lcm.enabled ? lp_memory(cfg) : 0;
    printf("memory (fixed at start-up):\n");
    printf("  estimator      %s\n", mib(est, b1, sizeof b1));
    printf("  sample queues  %s\n", mib(queues, b1, sizeof b1));
    printf("  block buffers  %s\n", mib(blocks, b1, sizeof b1));
    printf("  snapshots      %s\n", mib(snaps, b1, sizeof b1));
    printf("  register map   %s\n", mib(mapm, b1, sizeof b1));
    if (cfg->lcm.enabled)
        printf("  lcm queue      %s\n", mib(lcm, b1, sizeof b1));
    printf("  total          %s\n",
           mib(est + queues + blocks + snaps + mapm + lcm, b1, sizeof b1));
    regmap_free(&map);
    return 0;
}

int main(int argc, char **argv)
{
    enum { OPT_CHECK = 256, OPT_MAP, OPT_KEYS, OPT_REPLAY, OPT_OUTPUT, OPT_RECORD };
    static const struct option opts[] = {
        {"config", required_argument, NULL, 'c'},  {"check", no_argument, NULL, OPT_CHECK},
        {"register-map", no_argument, NULL, OPT_MAP}, {"keys", no_argument, NULL, OPT_KEYS},
        {"replay", required_argument, NULL, OPT_REPLAY},
        {"output", required_argument, NULL, OPT_OUTPUT},
        {"record", required_argument, NULL, OPT_RECORD},
        {"verbose", no_argument, NULL, 'v'},      {"quiet", no_argument, NULL, 'q'},
        {"version", no_argument, NULL, 'V'},      {"help", no_argument, NULL, 'h'},
        {NULL, 0, NULL, 0}};
    const char *file = NULL, *replay_in = NULL, *replay_out = NULL, *record = NULL;
    int do_check = 0, do_map = 0, opt;
    log_init();
    while ((opt = getopt_long(argc, argv, "c:vqVh", opts, NULL)) != -1) {
        switch (opt) {
        case 'c': file = optarg; break;
        case OPT_CHECK: do_check = 1; break;
        case OPT_MAP: do_map = 1; break;
        case OPT_KEYS: config_print_keys(stdout); return 0;
        case OPT_REPLAY: replay_in = optarg; break;
        case OPT_OUTPUT: replay_out = optarg; break;
        case OPT_RECORD: record = optarg; break;
        case 'v': log_level = LOG_LVL_DEBUG; break;
        case 'q': log_level = LOG_LVL_WARNING; break;
        case 'V': printf("fkfd %s\n", FKFD_VERSION); return 0;
        case 'h': usage(stdout); return 0;
        default: usage(stderr); return EXIT_USAGE;
        }
    }
    if (optind < argc || !file || (replay_in && !replay_out) || (replay_out && !replay_in) ||
        (do_check + do_map + (replay_in != NULL) > 1) || (record && (do_check || do_map || replay_in))) {
        usage(stderr);
        return EXIT_USAGE;
    }

    static fkfd_config cfg;
    char err[CFG_ERROR_MAX];
    if (config_load(&cfg, file, err, sizeof err) != 0) {
        fprintf(stderr, "%s\n", err);
        return EXIT_CONFIG;
    }
    if (do_check)
        return check(&cfg);
    for (uint32_t i = 0; i < cfg.n_warnings; i++)
        pr_warning("%s", cfg.warnings[i]);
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
    if (replay_in) {
        if (replay_run(&cfg, replay_in, replay_out, err, sizeof err) != 0) {
            fprintf(stderr, "%s\n", err);
            return EXIT_RUNTIME;
        }
        return 0;
    }
    if (daemon_run(&cfg, record, err, sizeof err) != 0) {
        pr_err("%s", err);
        return EXIT_RUNTIME;
    }
    return 0;
}
