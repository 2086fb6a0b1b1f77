/*
 * check.c - `fkfd --check`: a valid configuration's plant, each link and
 * sensor as its bus describes it, the outputs, the warnings and the
 * memory fixed at start-up.
 */
#include "check.h"

#include "assembler.h"
#include "bus.h"
#include "estimator.h"
#include "lcm/lcm_config.h"
#include "lcm/lcmpub.h"
#include "modbus_server/image.h"
#include "modbus_server/mbs_config.h"
#include "modbus_server/regmap.h"
#include "persist.h"
#include "queue.h"
#include "snapshot.h"

#include <stdio.h>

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

int check_print(const fkfd_config *cfg)
{
    char err[CFG_ERROR_MAX], b1[32];
    regmap map;
    if (regmap_build(&map, cfg, err, sizeof err) != 0) {
        fprintf(stderr, "%s: %s\n", cfg->file, err);
        return -1;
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
        printf("  link  %-16s ", l->name);
        bus_of(l)->describe_link(stdout, l);
        printf("\n");
    }
    for (uint32_t i = 0; i < cfg->n_sensors; i++) {
        const cfg_sensor *s = &cfg->sensors[i];
        const cfg_link *l = &cfg->links[s->link];
        printf("  sensor %-15s %s ", s->name, l->name);
        bus_of(l)->describe_sensor(stdout, s, l);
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
    char dir[CFG_PATH_MAX];
    if (persist_dir(cfg, dir, sizeof dir))
        printf("state: %s/fkfd.state, saved every %g s and at stop\n", dir, cfg->save_interval);
    else
        printf("state: not kept across restarts (no state.directory, no $STATE_DIRECTORY)\n");
    const cfg_modbus_server *mbs = mbs_config_of(cfg);
    const cfg_lcm *lcm = lcm_config_of(cfg);
    if (mbs->enabled)
        printf("modbus server: %s:%u unit %u, up to %u clients, %u registers\n", mbs->listen,
               mbs->port, mbs->unit_id, mbs->max_clients, map.n_regs);
    if (lcm->enabled)
        printf("lcm: %s, %s and %s%s%s, up to %u blocks queued\n", lcm->url,
               lcm->estimate_channel, lcm->health_channel,
               lcm->publish_samples ? ", samples on " : " (no samples)",
               lcm->publish_samples ? lcm->samples_channel : "", lcm->queue_blocks);
    for (uint32_t i = 0; i < cfg->n_warnings; i++)
        printf("warning: %s\n", cfg->warnings[i]);

    const size_t est = est_memory(cfg);
    const size_t queues = (size_t)cfg->n_links * sq_memory(cfg->queue_size);
    const size_t blocks = asm_memory(est_block_capacity(cfg));
    const size_t snaps = snap_memory(cfg->n_states, cfg->n_sensors);
    /* the map, and the server's register image encoded through it */
    const size_t mapm = (size_t)map.n_entries * sizeof(rm_entry) +
                        (mbs->enabled ? mbs_image_memory(map.n_regs) : 0);
    const size_t lcmq = lcm->enabled ? lp_memory(cfg) : 0;
    printf("memory (fixed at start-up):\n");
    printf("  estimator      %s\n", mib(est, b1, sizeof b1));
    printf("  sample queues  %s\n", mib(queues, b1, sizeof b1));
    printf("  block buffers  %s\n", mib(blocks, b1, sizeof b1));
    printf("  snapshots      %s\n", mib(snaps, b1, sizeof b1));
    printf("  register map   %s\n", mib(mapm, b1, sizeof b1));
    if (lcm->enabled)
        printf("  lcm queue      %s\n", mib(lcmq, b1, sizeof b1));
    printf("  total          %s\n",
           mib(est + queues + blocks + snaps + mapm + lcmq, b1, sizeof b1));
    regmap_free(&map);
    return 0;
}

