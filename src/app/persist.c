/* persist.c - see persist.h */
#include "persist.h"

#include "clock.h"
#include "log.h"
#include "statefile.h"

#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

const char *persist_dir(const fkfd_config *cfg, char *buf, size_t size)
{
    if (cfg->state_dir[0]) {
        snprintf(buf, size, "%s", cfg->state_dir);
        return buf;
    }
    const char *env = getenv("STATE_DIRECTORY");
    if (!env || !*env)
        return NULL;
    /* systemd lists one folder per StateDirectory= entry, colon-separated */
    size_t n = strcspn(env, ":");
    snprintf(buf, size, "%.*s", (int)n, env);
    return buf;
}

static void describe(const persist_resume *r)
{
    const carry *c = &r->plan;
    if (c->exact)
        pr_notice("state: restored %u sensors from %s (saved %.0f s ago; states forecast over "
                  "%llu blocks)",
                  c->kept, r->from, c->gap_s, (unsigned long long)c->start.gap_blocks);
    else
        pr_notice("state: carried over %s (saved %.0f s ago, another configuration): %u "
                  "sensors kept, %u added, %u removed; %u states kept",
                  r->from, c->gap_s, c->kept, c->added, c->removed, c->states_kept);
}

static int plan(persist_resume *r, const fkfd_config *cfg, int64_t wall_now_ns, int exact)
{
    char err[256];
    carry_free(&r->plan);
    if (carry_plan(cfg, &r->img, wall_now_ns, exact, &r->plan, err, sizeof err) != 0) {
        pr_err("state: %s: %s; starting from the priors", r->from, err);
        return -1;
    }
    r->have = 1;
    describe(r);
    return 0;
}

/* 0 and r's image set, or -1 with why */
static int take(persist_resume *r, void *buf, size_t len, char *err, size_t err_size)
{
    if (sf_parse(buf, len, &r->img, err, err_size) != 0) {
        free(buf);
        return -1;
    }
    r->buf = buf;
    r->len = len;
    return 0;
}

void persist_resume_from_dir(persist_resume *r, const char *dir, const fkfd_config *cfg,
                             int64_t wall_now_ns)
{
    static const char *const names[] = {SF_NAME, SF_PREV_NAME};
    char err[512];
    memset(r, 0, sizeof *r);
    for (int i = 0; i < 2; i++) {
        void *buf;
        size_t len;
        snprintf(r->from, sizeof r->from, "%s/%s", dir, names[i]);
        if (sf_read(r->from, SF_MAX_FILE, &buf, &len, err, sizeof err) != 0) {
            /* a missing newest file is normal after a crash between renames */
            if (i == 0)
                pr_info("state: %s", err);
            continue;
        }
        if (take(r, buf, len, err, sizeof err) != 0) {
            pr_warning("state: %s refused: %s", r->from, err);
            continue;
        }
        plan(r, cfg, wall_now_ns, 1);
        return;
    }
    pr_notice("state: none usable in %s: starting from the priors", dir);
}

void persist_resume_from_image(persist_resume *r, void *buf, size_t len, const char *what,
                               const fkfd_config *cfg, int64_t wall_now_ns)
{
    char err[256];
    memset(r, 0, sizeof *r);
    snprintf(r->from, sizeof r->from, "%s", what);
    if (take(r, buf, len, err, sizeof err) != 0) {
        pr_err("state: %s: %s; starting from the priors", what, err);
        return;
    }
    plan(r, cfg, wall_now_ns, 1);
}

int persist_resume_without_checkpoint(persist_resume *r, const fkfd_config *cfg,
                                      int64_t wall_now_ns)
{
    r->have = 0;
    return plan(r, cfg, wall_now_ns, 0);
}

void persist_resume_free(persist_resume *r)
{
    carry_free(&r->plan);
    free(r->buf);
    memset(r, 0, sizeof *r);
}

struct persist {
    char dir[CFG_PATH_MAX];
    int on;                    /* a folder is set */
    int64_t interval_ns, next_ns;
    void *buf;
    size_t size;
    _Atomic int full;          /* 1: captured, the main thread's to write */
    int current_checked;       /* the newest file on disk is known: ours, or checked */
    int current_good;
    log_limit lim;
};

persist *persist_create(const char *dir, const estimator *e, double interval_s)
{
    persist *p = calloc(1, sizeof *p);
    if (!p)
        return NULL;
    p->on = dir != NULL;
    if (dir)
        snprintf(p->dir, sizeof p->dir, "%s", dir);
    p->interval_ns = (int64_t)(interval_s * 1e9);
    p->next_ns = clock_mono_ns() + p->interval_ns;
    p->size = est_save_size(e);
    if (p->on && !(p->buf = malloc(p->size))) {
        free(p);
        return NULL;
    }
    return p;
}

void persist_destroy(persist *p)
{
    if (!p)
        return;
    free(p->buf);
    free(p);
}

void persist_tick(persist *p, const estimator *e, int64_t mono_now_ns, double drift_now,
                  int64_t wall_now_ns)
{
    if (!p->on || mono_now_ns < p->next_ns || atomic_load(&p->full))
        return;
    p->next_ns = mono_now_ns + p->interval_ns;
    int rc = est_save(e, drift_now, wall_now_ns, p->buf, p->size);
    if (rc != 0) {
        pr_limited(&p->lim, LOG_LVL_ERR, "state: not saved: %s", fkf_strerror(rc));
        return;
    }
    atomic_store(&p->full, 1);
}

/* Is the newest file on disk one to keep as the previous?  Only a file
 * that parses: rotating a damaged one over .prev would lose the last good
 * state, the one the next start falls back to. */
static int current_is_good(persist *p)
{
    if (p->current_checked)
        return p->current_good;
    char path[CFG_PATH_MAX + 32], err[CFG_PATH_MAX + 128];
    snprintf(path, sizeof path, "%s/%s", p->dir, SF_NAME);
    void *buf;
    size_t len;
    sf_image img;
    p->current_good = sf_read(path, SF_MAX_FILE, &buf, &len, err, sizeof err) == 0 &&
                      sf_parse(buf, len, &img, err, sizeof err) == 0;
    free(buf);
    p->current_checked = 1;
    return p->current_good;
}

static void write_image(persist *p, const void *buf, size_t len)
{
    char err[CFG_PATH_MAX + 128];
    if (sf_write(p->dir, buf, len, current_is_good(p), err, sizeof err) != 0) {
        pr_limited(&p->lim, LOG_LVL_ERR, "state: %s", err);
        p->current_checked = 0;  /* what is on disk now: look again */
        return;
    }
    p->current_checked = p->current_good = 1;
    pr_debug("state: saved %s/%s (%zu bytes)", p->dir, SF_NAME, len);
}

void persist_flush(persist *p)
{
    if (!atomic_load(&p->full))
        return;
    write_image(p, p->buf, p->size);
    atomic_store(&p->full, 0);
}

int persist_final(persist *p, const estimator *e, double drift_now, int64_t wall_now_ns,
                  void **image, size_t *len)
{
    /* the estimator thread has ended: its capture buffer is free (a
     * pending capture was flushed), and a reload takes it over */
    void *buf = p->buf ? p->buf : malloc(p->size);
    p->buf = NULL;
    if (!buf) {
        pr_err("state: not saved at stop: out of memory");
        return -1;
    }
    int rc = est_save(e, drift_now, wall_now_ns, buf, p->size);
    if (rc != 0) {
        pr_err("state: not saved at stop: %s", fkf_strerror(rc));
        free(buf);
        return -1;
    }
    if (p->on) {
        write_image(p, buf, p->size);
        pr_notice("state: saved %s/%s at stop", p->dir, SF_NAME);
    }
    if (image) {
        *image = buf;
        *len = p->size;
    } else {
        free(buf);
    }
    return 0;
}
