/* footprint.c - see footprint.h */
#include "footprint.h"

#include "assembler.h"
#include "estimator.h"
#include "lcm/lcm_config.h"
#include "lcm/lcmpub.h"
#include "log.h"
#include "modbus_server/image.h"
#include "modbus_server/mbs_config.h"
#include "modbus_server/regmap.h"
#include "persist.h"
#include "queue.h"
#include "snapshot.h"

#include <stdint.h>
#include <unistd.h>

static size_t add(size_t a, size_t b)
{
    return a > SIZE_MAX - b ? SIZE_MAX : a + b;
}

static size_t mul(size_t a, size_t b)
{
    return b && a > SIZE_MAX / b ? SIZE_MAX : a * b;
}

const char *footprint_bytes(size_t bytes, char *buf, size_t size)
{
    static const char *const unit[] = {"MiB", "GiB", "TiB", "PiB", "EiB"};
    if (bytes == SIZE_MAX) {
        snprintf(buf, size, "more than can be counted");
        return buf;
    }
    if (bytes < 1024 * 1024) {
        snprintf(buf, size, "%.1f KiB", (double)bytes / 1024.0);
        return buf;
    }
    double v = (double)bytes / (1024.0 * 1024.0);
    int u = 0;
    while (v >= 1024.0 && u < 4) {
        v /= 1024.0;
        u++;
    }
    snprintf(buf, size, "%.2f %s", v, unit[u]);
    return buf;
}

int footprint_of(const fkfd_config *cfg, footprint *fp, char *err, size_t err_size)
{
    regmap map;
    char why[CFG_ERROR_MAX];
    if (regmap_build(&map, cfg, why, sizeof why) != 0) {
        snprintf(err, err_size, "%s: %s", cfg->file, why);
        return -1;
    }
    const cfg_modbus_server *mbs = mbs_config_of(cfg);
    const cfg_lcm *lcm = lcm_config_of(cfg);
    char dir[CFG_PATH_MAX];
    size_t est = est_memory(cfg), image = est_save_size_of(cfg);
    *fp = (footprint){
        /* 0: beyond what size_t counts (est_memory, est_save_size_of) */
        .estimator = est ? est : SIZE_MAX,
        .state_image = image ? image : SIZE_MAX,
        .state_kept = persist_dir(cfg, dir, sizeof dir) != NULL,
        .queues = mul(cfg->n_links, sq_memory(cfg->queue_size)),
        .blocks = asm_memory(est_block_capacity(cfg)),
        .snapshots = snap_memory(cfg->n_states, cfg->n_sensors),
        /* the map, and the server's register image encoded through it */
        .map = (size_t)map.n_entries * sizeof(rm_entry) +
               (mbs->enabled ? mbs_image_memory(map.n_regs) : 0),
        .lcm = lcm->enabled ? lp_memory(cfg) : 0,
    };
    regmap_free(&map);
    /* the estimator thread captures into its own buffer, and the file
     * read at start (or a reload's image) is there at the same time */
    fp->state_capture = fp->state_kept ? fp->state_image : 0;
    const size_t parts[] = {fp->estimator, fp->state_capture, fp->state_image, fp->queues,
                            fp->blocks, fp->snapshots, fp->map, fp->lcm};
    fp->total = 0;
    for (size_t i = 0; i < sizeof parts / sizeof parts[0]; i++)
        fp->total = add(fp->total, parts[i]);
    return 0;
}

void footprint_print(FILE *f, const footprint *fp)
{
    char b[32];
    fprintf(f, "memory (fixed at start-up):\n");
    fprintf(f, "  estimator      %s\n", footprint_bytes(fp->estimator, b, sizeof b));
    if (fp->state_kept)
        fprintf(f, "  state capture  %s\n", footprint_bytes(fp->state_capture, b, sizeof b));
    fprintf(f, "  state image    %s (%s)\n", footprint_bytes(fp->state_image, b, sizeof b),
            fp->state_kept ? "the file read at start, or a reload's" : "a reload's");
    fprintf(f, "  sample queues  %s\n", footprint_bytes(fp->queues, b, sizeof b));
    fprintf(f, "  block buffers  %s\n", footprint_bytes(fp->blocks, b, sizeof b));
    fprintf(f, "  snapshots      %s\n", footprint_bytes(fp->snapshots, b, sizeof b));
    fprintf(f, "  register map   %s\n", footprint_bytes(fp->map, b, sizeof b));
    if (fp->lcm)
        fprintf(f, "  lcm queue      %s\n", footprint_bytes(fp->lcm, b, sizeof b));
    fprintf(f, "  total          %s\n", footprint_bytes(fp->total, b, sizeof b));
}

/* What makes the estimator (or the state images, which are most of it)
 * as large as it is, in the configuration's words. */
static void estimator_why(const fkfd_config *cfg, char *buf, size_t size)
{
    const uint32_t m = cfg->n_cal ? cfg->n_cal : 1;
    if (cfg->window)
        snprintf(buf, size, "calibration.window = %u blocks of %u calibration terms", cfg->window,
                 m);
    else
        snprintf(buf, size, "%u calibration terms, up to %u rows a block", m,
                 est_block_capacity(cfg));
}

int footprint_check(const fkfd_config *cfg, const footprint *fp, char *err, size_t err_size)
{
    const size_t budget = (size_t)cfg->memory_budget << 20;
    if (fp->total <= budget)
        return 0;
    char tot[32], part[32], mach[32], why[128], phys[64] = "";
    const long pages = sysconf(_SC_PHYS_PAGES), page = sysconf(_SC_PAGESIZE);
    if (pages > 0 && page > 0)
        snprintf(phys, sizeof phys, "; this machine has %s",
                 footprint_bytes(mul((size_t)pages, (size_t)page), mach, sizeof mach));
    footprint_bytes(fp->total, tot, sizeof tot);
    estimator_why(cfg, why, sizeof why);
    /* the estimator, or its checkpoint twice (captured, and read at start) */
    const size_t images = add(fp->state_capture, fp->state_image);
    const int est_most = fp->estimator >= images;
    footprint_bytes(est_most ? fp->estimator : images, part, sizeof part);
    snprintf(err, err_size,
             "%s: memory_budget: fkfd would fix %s at start-up, beyond memory_budget = %u MiB%s; "
             "%s %s (%s): shorten calibration.window, use fewer calibration terms, or raise "
             "memory_budget (--allow-large runs it anyway)",
             cfg->file, tot, cfg->memory_budget, phys,
             est_most ? "the estimator takes" : "the state images (its checkpoint) take", part,
             why);
    return -1;
}

int footprint_admit(const fkfd_config *cfg, int allow, char *err, size_t err_size)
{
    footprint fp;
    if (footprint_of(cfg, &fp, err, err_size) != 0)
        return -1;
    if (footprint_check(cfg, &fp, err, err_size) == 0)
        return 0;
    if (!allow)
        return -1;
    pr_warning("%s (allowed: --allow-large)", err);
    return 0;
}
