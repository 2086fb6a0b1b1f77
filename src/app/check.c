/*
 * check.c - `fkfd --check`: a valid configuration's plant, each link and
 * sensor as its bus describes it, the outputs, the warnings, the memory
 * fixed at start-up and the time a block's estimation takes.  A
 * configuration that cannot work here is refused: its memory beyond
 * memory_budget (footprint.h), its step beyond a fraction of the block
 * period (steptime.h); each limit has a flag that makes it a warning.
 */
#include "check.h"

#include "bus.h"
#include "estimator.h"
#include "footprint.h"
#include "lcm/lcm_config.h"
#include "modbus_server/mbs_config.h"
#include "modbus_server/regmap.h"
#include "persist.h"
#include "steptime.h"

#include <math.h>
#include <stdio.h>

static void print_terms(const fkfd_config *cfg, const cfg_sensor *s)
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
    if (s->gain_col >= 0) {
        printf("%sgain (prior sd %g)", sep, s->gain_sigma);
        sep = ", ";
    }
    for (uint32_t j = 0; j < s->n_common; j++) {
        printf("%scommon %s", sep, cfg->common[s->common[j]].name);
        sep = ", ";
    }
}

/* A common factor: what it is, in whose rows, its prior. */
static void print_common(const fkfd_config *cfg, const cfg_common *cm)
{
    printf("  common %-15s [%s] ", cm->name, cm->unit);
    if (cm->times_state >= 0)
        printf("coefficient times state %s", cm->times);
    else if (cm->times_sensor >= 0)
        printf("coefficient times sensor %s's h s", cm->times);
    else
        printf("offset");
    printf(" in");
    for (uint32_t i = 0, k = 0; i < cfg->n_sensors; i++)
        for (uint32_t j = 0; j < cfg->sensors[i].n_common; j++)
            if (&cfg->common[cfg->sensors[i].common[j]] == cm)
                printf("%s %s", k++ ? "," : "", cfg->sensors[i].name);
    printf(", prior 0 sd %g (calibration column %d)\n", cm->sigma, cm->col);
}

/* Each random-walk term with what its intensity means: the term's sd
 * grows by walk * sqrt(t) (variance walk^2 t) from what the data say. */
static void print_walks(const fkfd_config *cfg)
{
    int any = 0;
    for (uint32_t i = 0; i < cfg->n_sensors; i++) {
        const cfg_sensor *s = &cfg->sensors[i];
        const char *const name[3] = {"bias", "drift", "gain"};
        const double w[3] = {s->bias_walk, s->drift_walk, s->gain_walk};
        const char *const per[3] = {"", "/s", " (fraction)"};
        for (int j = 0; j < 3; j++) {
            if (w[j] == 0)
                continue;
            if (!any)
                printf("random-walk terms (sd grows by walk * sqrt(t) without data):\n");
            any = 1;
            printf("  %s.%s walks %g%s%s%s per sqrt(s): sd +%.3g per block, +%.3g per hour, "
                   "+%.3g per day, +%.3g per year\n",
                   s->name, name[j], w[j], s->unit[0] ? " " : "", s->unit, per[j],
                   w[j] * sqrt(cfg->block_period),
                   w[j] * sqrt(3600.0), w[j] * sqrt(86400.0), w[j] * sqrt(31557600.0));
        }
    }
    for (uint32_t i = 0; i < cfg->n_common; i++) {
        const cfg_common *cm = &cfg->common[i];
        if (cm->walk == 0)
            continue;
        if (!any)
            printf("random-walk terms (sd grows by walk * sqrt(t) without data):\n");
        any = 1;
        printf("  %s walks %g%s%s per sqrt(s): sd +%.3g per block, +%.3g per hour, "
               "+%.3g per day, +%.3g per year\n",
               cm->name, cm->walk, cm->unit[0] ? " " : "", cm->unit,
               cm->walk * sqrt(cfg->block_period), cm->walk * sqrt(3600.0),
               cm->walk * sqrt(86400.0), cm->walk * sqrt(31557600.0));
    }
}

/* The step's time, when the footprint is within the budget (it makes
 * the estimator).  timed: 1 measured, 0 not (beyond the budget), -1 it
 * could not be (why in err). */
typedef struct step_verdict {
    int timed, slow;
    step_time st;
    char err[2 * CFG_ERROR_MAX];
} step_verdict;

static void time_step(const fkfd_config *cfg, const footprint *fp, step_verdict *v)
{
    v->timed = v->slow = 0;
    if (fp->total > ((size_t)cfg->memory_budget << 20))
        return;
    char why[CFG_ERROR_MAX];
    if (steptime_measure(cfg, &v->st, why, sizeof why) != 0) {
        v->timed = -1;
        snprintf(v->err, sizeof v->err, "%s: the step could not be timed: %s", cfg->file, why);
        return;
    }
    v->timed = 1;
    v->slow = v->st.seconds > v->st.limit;
    snprintf(v->err, sizeof v->err,
             "%s: block_period: a block's estimation takes %.3g s, %.0f %% of the block period "
             "of %g s (at most %.0f %%: the estimator also drains the queues and publishes "
             "within it), so every block would be late: lengthen block_period, use fewer "
             "calibration terms or sensors (--allow-slow runs it anyway)",
             cfg->file, v->st.seconds, 100.0 * v->st.seconds / cfg->block_period,
             cfg->block_period, 100 * STEP_MAX_FRACTION);
}

static void print_step(const fkfd_config *cfg, const step_verdict *v)
{
    if (v->timed == 0) {
        printf("step: not timed (the footprint is beyond memory_budget)\n");
        return;
    }
    if (v->timed < 0)
        return;
    const step_time *st = &v->st;
    printf("step: %.3g ms a block (%u synthetic blocks of %u samples timed), %.3g %% of the "
           "block period (at most %.0f %%)\n",
           st->seconds * 1e3, st->blocks, st->rows, 100.0 * st->seconds / cfg->block_period,
           100 * STEP_MAX_FRACTION);
    if (st->failed)
        printf("warning: %s: a synthetic block was not estimated: %s\n", cfg->file,
               fkf_strerror(st->failed));
}

/* The core's instruction-set variant (fkf_isa): the step above was timed
 * with it, and the daemon runs it. */
static void print_core(void)
{
    const char *isa = fkf_isa();
    if (isa)
        printf("core: %s instruction set\n", isa);
    else
        printf("core: refused: %s\n", fkf_strerror(FKF_EISA));
}

/* What the observability check found (its warnings name each
 * combination): the count, and the references the plant has, since a
 * reference on the states of a combination is what determines it. */
static void print_observability(const fkfd_config *cfg)
{
    if (cfg->n_cal == 0) {
        printf("observability: no calibration terms (references only)\n");
        return;
    }
    if (cfg->obs_undetermined < 0) {
        printf("observability: not checked (see the warning)\n");
        return;
    }
    if (cfg->obs_undetermined == 0) {
        printf("observability: every calibration term can be determined from the data\n");
        return;
    }
    printf("observability: %d combination%s of calibration terms cannot be determined (named "
           "in the warnings); references (reference = true): ",
           cfg->obs_undetermined, cfg->obs_undetermined > 1 ? "s" : "");
    const char *sep = "";
    for (uint32_t i = 0; i < cfg->n_sensors; i++)
        if (cfg->sensors[i].reference) {
            printf("%s%s", sep, cfg->sensors[i].name);
            sep = ", ";
        }
    printf("%s\n", *sep ? "" : "none");
}

/* A limit exceeded: an error, or with its flag a warning. */
static void report_limit(const char *what, int allowed, const char *flag)
{
    if (allowed)
        printf("warning: %s (allowed: %s)\n", what, flag);
    else
        fprintf(stderr, "%s\n", what);
}

static void print_plant(const fkfd_config *cfg)
{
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
        print_terms(cfg, s);
        printf("\n");
    }
    for (uint32_t i = 0; i < cfg->n_common; i++)
        print_common(cfg, &cfg->common[i]);
    print_walks(cfg);
    printf("blocks: %g s, grace %g s, up to %u samples per block\n", cfg->block_period, cfg->grace,
           est_block_capacity(cfg));
    if (cfg->window)
        printf("calibration: moving window of %u blocks (%g s)\n", cfg->window,
               cfg->window * cfg->block_period);
    else if (cfg->forgetting < 1)
        printf("calibration: forgetting factor %g (time constant %g s)\n", cfg->forgetting,
               cfg->block_period / (1 - cfg->forgetting));
    else
        printf("calibration: no forgetting (infinite memory)\n");
    if (!cfg->readmit_blocks || cfg->snoop_threshold <= 0)
        printf("re-admission: no step search; a rejected sensor is used again when it fits\n");
    else if (cfg->window)
        printf("re-admission: no step search with a moving window (readmit_blocks needs "
               "window = 0); a rejected sensor is used again only when it fits its old bias\n");
    else
        printf("re-admission: a rejected sensor's last %u rejected blocks are tested for a step "
               "in its bias, which re-opens it\n", cfg->readmit_blocks);
    char dir[CFG_PATH_MAX];
    if (persist_dir(cfg, dir, sizeof dir))
        printf("state: %s/fkfd.state, saved every %g s and at stop\n", dir, cfg->save_interval);
    else
        printf("state: not kept across restarts (no state.directory, no $STATE_DIRECTORY)\n");
}

int check_print(const fkfd_config *cfg, int allow_large, int allow_slow)
{
    char err[CFG_ERROR_MAX];
    regmap map;
    if (regmap_build(&map, cfg, err, sizeof err) != 0) {
        fprintf(stderr, "%s: %s\n", cfg->file, err);
        return -1;
    }
    footprint fp;
    if (footprint_of(cfg, &fp, err, sizeof err) != 0) {
        fprintf(stderr, "%s\n", err);
        regmap_free(&map);
        return -1;
    }
    /* the limits first: "valid" is said only of what can run here */
    char large[2 * CFG_ERROR_MAX];
    const int is_large = footprint_check(cfg, &fp, large, sizeof large) != 0;
    static step_verdict step;
    time_step(cfg, &fp, &step);
    const int refused = (is_large && !allow_large) || (step.slow && !allow_slow) ||
                        step.timed < 0;
    if (!refused)
        printf("%s: valid\n", cfg->file);
    print_plant(cfg);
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
    print_observability(cfg);
    footprint_print(stdout, &fp);
    print_step(cfg, &step);
    print_core();
    regmap_free(&map);
    fflush(stdout);
    if (is_large)
        report_limit(large, allow_large, "--allow-large");
    if (step.slow)
        report_limit(step.err, allow_slow, "--allow-slow");
    if (step.timed < 0)
        fprintf(stderr, "%s\n", step.err);
    return refused ? -1 : 0;
}
