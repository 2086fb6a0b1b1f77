/*
 * daemon.c - live running: one thread per bus link, the estimator thread
 * (block loop on CLOCK_MONOTONIC), the Modbus server thread, the LCM
 * publisher thread; the main thread handles signals, writes the state
 * file and talks to systemd.  SIGHUP re-reads the configuration and, when
 * it is valid, starts again with it from what the running one learnt
 * (the same code as a start from the state file).
 */
#include "daemon.h"

#include "blockloop.h"
#include "bus.h"
#include "clock.h"
#include "csv/csvio.h"
#include "footprint.h"
#include "journal/journal.h"
#include "lcm/lcm_config.h"
#include "lcm/lcmpub.h"
#include "log.h"
#include "modbus_server/mbs_config.h"
#include "modbus_server/mbserver.h"
#include "queue.h"
#include "modbus_server/regmap.h"
#include "persist.h"
#include "rotate.h"
#include "schema.h"
#include "snapshot.h"

#include <errno.h>
#include <fcntl.h>
#include <inttypes.h>
#include <math.h>
#include <pthread.h>
#include <signal.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <systemd/sd-daemon.h>
#include <time.h>
#include <unistd.h>

typedef struct link_thread {
    const fkfd_bus *bus;
    void *inst;
    sample_queue queue;
    pthread_t thread;
    int started;
} link_thread;

typedef struct daemon_state {
    const fkfd_config *cfg;
    atomic_int stop;
    link_thread links[CFG_MAX_LINKS];
    regmap map;
    snap_pub *pub;
    mbs_server *server;
    pthread_t server_thread, est_thread;
    int server_started, est_started;
    int server_inherited;       /* serving a socket from systemd (fkfd.socket) */
    block_loop *bl;
    lp_publisher *lp;           /* NULL: LCM off */
    jw *journal;                /* the estimator thread's (pub_publish) */
    persist *persist;
    FILE *record;
    int64_t t0_ns;
    _Atomic int64_t heartbeat_ns; /* estimator loop's last pass */
    _Atomic uint64_t published;
    _Atomic uint64_t passes;    /* the estimator loop's, done */
    /* the block loop's counters, copied by the estimator thread (the
     * block loop itself belongs to that thread alone) */
    _Atomic uint64_t late, overflow, block_errors;
} daemon_state;

/* ---- outputs of the block loop: the published snapshot, the Modbus
 * server's register image, LCM ---- */

static fkfd_snapshot *pub_begin(void *ctx)
{
    daemon_state *d = ctx;
    return snap_back(d->pub);
}

/* A link's samples lost: a driver's `dropped` counts what its sink (this
 * queue) refused and what was lost before it (CAN: the kernel's socket
 * queue); a queue's own count may be ahead of the driver's copy. */
static uint64_t link_dropped(link_thread *lt, const link_stats *c)
{
    uint64_t q = atomic_load(&lt->queue.dropped);
    return c->dropped > q ? c->dropped : q;
}

/* CLOCK_REALTIME - CLOCK_MONOTONIC, the wall clock read between two
 * monotonic reads (a preemption between them moves it by their gap, far
 * below a step) */
static int64_t clock_offset_ns(void)
{
    int64_t m0 = clock_mono_ns(), wall = clock_wall_ns(), m1 = clock_mono_ns();
    return wall - (m0 + (m1 - m0) / 2);
}

/* On the estimator thread, every block: the links' counters and the
 * clock into the snapshot, the journal's look at it, then the outputs. */
static void pub_publish(void *ctx, fkfd_snapshot *snap, const asm_block *block)
{
    daemon_state *d = ctx;
    uint64_t drops = 0;
    snap->n_links = d->cfg->n_links;
    for (uint32_t i = 0; i < d->cfg->n_links; i++) {
        link_stats *c = &snap->links[i];
        d->links[i].bus->counters(d->links[i].inst, c);
        c->dropped = link_dropped(&d->links[i], c);
        drops += c->dropped;
    }
    snap->queue_drops = drops;
    snap->clock_steps = jw_clock(d->journal, clock_offset_ns(), snap->time);
    jw_block(d->journal, snap);
    if (d->server)
        mbs_publish(d->server, snap);
    snap_publish(d->pub);
    atomic_fetch_add(&d->published, 1);
    /* snap is the front buffer now: readers copy it, but only this thread
     * writes either buffer, and not before the next block */
    if (d->lp)
        lp_publish(d->lp, snap, block->samples, block->n);
}

/* --record: every closed block's samples, estimated or not (replaying
 * the record gives the live estimates again), flushed per block so that
 * a killed fkfd leaves every closed block in the file. */
static void record_block(void *ctx, const asm_block *block)
{
    daemon_state *d = ctx;
    csv_write_samples(d->record, d->cfg, block->samples, block->n);
    fflush(d->record);
}

/* fkf.health_t's counters, called on the LCM publisher's thread: the
 * drivers' and the server's counters are made to be read from any
 * thread, the queues' and the block loop's are atomics. */
static void lcm_stats(void *ctx, lm_stats *out)
{
    daemon_state *d = ctx;
    out->n_links = d->cfg->n_links;
    for (uint32_t i = 0; i < d->cfg->n_links; i++) {
        d->links[i].bus->counters(d->links[i].inst, &out->link[i]);
        out->queue_drops[i] = link_dropped(&d->links[i], &out->link[i]);
    }
    out->overflow = atomic_load(&d->overflow);
    if (d->server) {
        out->have_server = 1;
        mbs_stats(d->server, &out->server);
    }
}

/* The drift terms' time now: this run's time base plus the time since t0. */
static double drift_now(const daemon_state *d, int64_t mono_ns)
{
    return est_time_base(bl_estimator(d->bl)) + (double)(mono_ns - d->t0_ns) / 1e9;
}

/* The estimator thread: drain the queues, close blocks when their time
 * comes.  Waking at least every half block, and every EST_DRAIN_NS
 * whatever the block, keeps the queues short; the sleep ends at a stop
 * (within CLOCK_SLICE_NS), so a stop never waits for a long block to
 * close, only for a block being estimated. */
#define EST_DRAIN_NS 100000000LL
static void *est_main(void *arg)
{
    daemon_state *d = arg;
    int64_t drain = llround(d->cfg->block_period * 0.5e9);
    if (drain > EST_DRAIN_NS)
        drain = EST_DRAIN_NS;
    while (!atomic_load(&d->stop)) {
        int64_t wake = d->t0_ns + bl_next_close(d->bl);
        int64_t soon = clock_mono_ns() + drain;
        if (clock_sleep_until(wake < soon ? wake : soon, &d->stop))
            break;
        double wall = clock_wall_s();
        for (uint32_t i = 0; i < d->cfg->n_links; i++) {
            fkfd_sample s;
            while (sq_pop(&d->links[i].queue, &s)) {
                s.t_ns -= d->t0_ns;
                bl_add(d->bl, &s, wall);
            }
        }
        bl_advance(d->bl, clock_mono_ns() - d->t0_ns, wall);
        bl_counters bc;
        bl_counters_get(d->bl, &bc);
        atomic_store(&d->late, bc.late);
        atomic_store(&d->overflow, bc.overflow);
        atomic_store(&d->block_errors, bc.block_errors);
        int64_t now = clock_mono_ns();
        persist_tick(d->persist, bl_estimator(d->bl), now, drift_now(d, now),
                     clock_wall_ns());
        atomic_store(&d->heartbeat_ns, now);
        atomic_fetch_add(&d->passes, 1);
    }
    return NULL;
}

static void *server_main(void *arg)
{
    daemon_state *d = arg;
    mbs_run(d->server, &d->stop);
    return NULL;
}

struct link_arg {
    link_thread *lt;
    atomic_int *stop;
};

static void *link_thread_main(void *arg)
{
    struct link_arg *la = arg;
    la->lt->bus->run(la->lt->inst, la->stop);
    free(la);
    return NULL;
}

/* name: what `top -H` and ps show (and tools/soak.py counts by), at
 * most 15 characters. */
static int start_thread(pthread_t *t, void *(*fn)(void *), void *arg, const char *name)
{
    /* Eigen's blocked kernels put their buffers on the stack (Makefile,
     * EIGEN_STACK_ALLOCATION_LIMIT): give every thread 16 MiB. */
    pthread_attr_t attr;
    pthread_attr_init(&attr);
    pthread_attr_setstacksize(&attr, 16u << 20);
    int rc = pthread_create(t, &attr, fn, arg);
    pthread_attr_destroy(&attr);
    if (rc == 0) {
        char n[16];
        snprintf(n, sizeof n, "%s", name);
        pthread_setname_np(*t, n);
    }
    return rc;
}

/* Where every sample of this run went, once every thread has ended: a
 * stop ends the block being gathered rather than wait for its end
 * (block_period may be an hour), so its samples, and those still queued,
 * are not estimated (nor recorded: a replay would not have them either).
 * The sum is the links' samples: nothing is lost without a count. */
static void account_samples(daemon_state *d)
{
    uint64_t in = 0, refused = 0, queued = 0;
    for (uint32_t i = 0; i < d->cfg->n_links; i++) {
        link_thread *lt = &d->links[i];
        if (!lt->inst)
            continue;
        link_stats c;
        lt->bus->counters(lt->inst, &c);
        in += c.samples;
        refused += atomic_load(&lt->queue.dropped);
        fkfd_sample s;
        while (sq_pop(&lt->queue, &s))
            queued++;
    }
    bl_counters bc;
    bl_counters_get(d->bl, &bc);
    int64_t open;
    uint64_t left = bl_open_samples(d->bl, &open);
    pr_notice("stop: %" PRIu64 " blocks estimated; of %" PRIu64 " samples from the links %" PRIu64
              " were in closed blocks, %" PRIu64 " late, %" PRIu64 " over block capacity, %" PRIu64
              " in block %lld and after it (not closed: not estimated), %" PRIu64
              " still queued; %" PRIu64 " refused by full queues",
              bc.blocks, in, bc.samples, bc.late, bc.overflow, left, (long long)open, queued,
              refused);
}

/* Stop and free everything.  Once the estimator thread has ended (no
 * block is running), what it learnt is saved: to the state file, and
 * into *image (a reload resumes from it) when image is not NULL. */
static void teardown(daemon_state *d, void **image, size_t *image_len)
{
    atomic_store(&d->stop, 1);
    for (uint32_t i = 0; i < d->cfg->n_links; i++)
        if (d->links[i].inst && d->links[i].bus->wake)
            d->links[i].bus->wake(d->links[i].inst);
    if (d->est_started) {
        pthread_join(d->est_thread, NULL);
        persist_flush(d->persist);
        int64_t now = clock_mono_ns();
        persist_final(d->persist, bl_estimator(d->bl), drift_now(d, now), clock_wall_ns(), image,
                      image_len);
    }
    persist_destroy(d->persist);
    d->persist = NULL;
    /* after the estimator (no more blocks), before the links and the
     * server whose counters it reads: it sends what is queued first */
    lp_destroy(d->lp);
    d->lp = NULL;
    if (d->server_started)
        pthread_join(d->server_thread, NULL);
    for (uint32_t i = 0; i < d->cfg->n_links; i++)
        if (d->links[i].started)
            pthread_join(d->links[i].thread, NULL);
    if (d->est_started)
        account_samples(d);
    for (uint32_t i = 0; i < d->cfg->n_links; i++) {
        link_thread *lt = &d->links[i];
        if (lt->inst)
            lt->bus->fini(lt->inst);
        sq_free(&lt->queue);
    }
    mbs_destroy(d->server);
    bl_destroy(d->bl);
    jw_destroy(d->journal);
    snap_destroy(d->pub);
    regmap_free(&d->map);
    if (d->record)
        fclose(d->record);
}

/* What an operator wants to see at a glance: in `systemctl status` every
 * few seconds, and in the journal every minute. */
static void report_status(daemon_state *d, int to_log)
{
    uint64_t blocks = atomic_load(&d->published), drops = 0, timeouts = 0, reconnects = 0;
    uint64_t samples = 0;
    uint32_t up = 0;
    /* the links down by name: what an operator goes to look at */
    char down[160] = "";
    size_t o = 0;
    for (uint32_t i = 0; i < d->cfg->n_links; i++) {
        link_stats c;
        d->links[i].bus->counters(d->links[i].inst, &c);
        drops += atomic_load(&d->links[i].queue.dropped);
        samples += c.samples;
        timeouts += c.timeouts;
        reconnects += c.reconnects;
        up += c.connected;
        if (!c.connected && o + 4 < sizeof down)
            o += (size_t)snprintf(down + o, sizeof down - o, "%s%s", o ? " " : " (down: ",
                                  d->cfg->links[i].name);
    }
    if (o && o + 1 < sizeof down)
        snprintf(down + o, sizeof down - o, ")");
    /* "STATUS=" and the line in one buffer: sd_notifyf would allocate
     * (vasprintf) every few seconds, the only allocation of a running
     * fkfd (tools/soak.py counts them) */
    char msg[7 + 512], *line = msg + 7;
    const size_t size = sizeof msg - 7;
    memcpy(msg, "STATUS=", 7);
    snprintf(line, size,
             "%" PRIu64 " blocks, %" PRIu64 " samples, links up %u/%u%s, %" PRIu64
             " timeouts, %" PRIu64
             " reconnects, %" PRIu64 " late, %" PRIu64 " over block capacity, %" PRIu64
             " queue drops, %" PRIu64 " blocks not estimated",
             blocks, samples, up, d->cfg->n_links, down, timeouts, reconnects, atomic_load(&d->late),
             atomic_load(&d->overflow), drops, atomic_load(&d->block_errors));
    if (d->lp) {
        lp_counters lc;
        lp_counters_get(d->lp, &lc);
        size_t used = strlen(line);
        snprintf(line + used, size - used, ", %" PRIu64 " blocks not on LCM", lc.missed_blocks);
    }
    sd_notify(0, msg);
    if (to_log)
        pr_info("%s", line);
}

/* One driver instance per link, each with its own sensors and queue. */
static int create_links(daemon_state *d, char *err, size_t err_size)
{
    const fkfd_config *cfg = d->cfg;
    const cfg_sensor **sensors = calloc(cfg->n_sensors ? cfg->n_sensors : 1, sizeof *sensors);
    if (!sensors) {
        snprintf(err, err_size, "out of memory");
        return -1;
    }
    int rc = 0;
    for (uint32_t i = 0; i < cfg->n_links && rc == 0; i++) {
        link_thread *lt = &d->links[i];
        lt->bus = bus_of(&cfg->links[i]);
        if (sq_init(&lt->queue, cfg->queue_size) != 0) {
            snprintf(err, err_size, "out of memory");
            rc = -1;
            break;
        }
        uint32_t n = bus_link_sensors(cfg, i, sensors);
        lt->inst = lt->bus->init(&cfg->links[i], sensors, n, sq_sink(&lt->queue), err, err_size);
        rc = lt->inst ? 0 : -1;
    }
    free(sensors);
    return rc;
}

/* Socket activation (systemd/fkfd.socket): systemd binds the Modbus port
 * (502 needs no capability then) and passes one listening TCP socket.
 * Its fd; -1 without one (the server binds the configured listen/port);
 * -2 with err when what was passed is not one listening TCP socket.
 * sd_listen_fds(1) also unsets LISTEN_*, so nothing started later sees them. */
static int inherited_listener(char *err, size_t err_size)
{
    int n = sd_listen_fds(1);
    if (n == 0)
        return -1;
    if (n < 0) {
        snprintf(err, err_size, "socket activation: %s", strerror(-n));
        return -2;
    }
    if (n != 1 || sd_is_socket_inet(SD_LISTEN_FDS_START, AF_UNSPEC, SOCK_STREAM, 1, 0) <= 0) {
        snprintf(err, err_size,
                 "socket activation: systemd passed %d descriptor(s); fkfd serves exactly one "
                 "listening TCP socket (ListenStream= once in fkfd.socket)", n);
        for (int i = 0; i < n; i++)
            close(SD_LISTEN_FDS_START + i);
        return -2;
    }
    return SD_LISTEN_FDS_START;
}

/* The inherited socket for this start: systemd passes it once, and a
 * reload starts the server again on a copy (the server closes its own). */
static int listener_for_start(char *err, size_t err_size)
{
    static int inherited = -3; /* -3: not asked yet */
    if (inherited == -3)
        inherited = inherited_listener(err, err_size);
    if (inherited < 0)
        return inherited;
    int fd = fcntl(inherited, F_DUPFD_CLOEXEC, 0);
    if (fd < 0)
        snprintf(err, err_size, "socket activation: %s", strerror(errno));
    return fd < 0 ? -2 : fd;
}

/* The estimator's block loop, resumed from r when it has a plan: the
 * checkpoint as it is, or (if the core refuses it) carried over. */
static block_loop *create_loop(daemon_state *d, persist_resume *r, bl_output out, char *err,
                               size_t err_size)
{
    const fkfd_config *cfg = d->cfg;
    if (r->have) {
        block_loop *bl = bl_create(cfg, &r->plan.start, out, err, err_size);
        if (bl || !r->plan.exact)
            return bl;
        pr_warning("state: %s: %s; carrying the calibrations over instead", r->from, err);
        if (persist_resume_without_checkpoint(r, cfg, clock_wall_ns()) == 0 &&
            (bl = bl_create(cfg, &r->plan.start, out, err, err_size)))
            return bl;
        pr_warning("state: %s: %s; starting from the priors", r->from, err);
    }
    return bl_create(cfg, NULL, out, err, err_size);
}

/* Everything fixed at start-up, before any thread: the record (appended
 * to after a reload), the map, the snapshot, the block loop resumed from
 * r, the server, one driver instance per link, LCM, the saves.  -1 with
 * err; teardown frees what was made. */
static int create_all(daemon_state *d, const char *record_path, int reloaded,
                      persist_resume *r, char *err, size_t err_size)
{
    const fkfd_config *cfg = d->cfg;
    char aside[CFG_PATH_MAX + 40] = "";
    if (record_path) {
        /* a reload continues the run's record; a start never truncates
         * an earlier one (rotate.h) */
        if (!reloaded && rotate_aside(record_path, aside, sizeof aside, err, err_size) != 0)
            return -1;
        if (aside[0])
            pr_notice("record: the previous %s kept as %s", record_path, aside);
        d->record = fopen(record_path, reloaded ? "a" : "wx");
        if (!d->record) {
            snprintf(err, err_size, "%s: cannot write: %s", record_path, strerror(errno));
            return -1;
        }
        if (!reloaded)
            csv_write_samples_header(d->record);
    }
    if (regmap_build(&d->map, cfg, err, err_size) != 0)
        return -1;
    d->pub = snap_create(cfg->n_states, cfg->n_sensors);
    d->journal = jw_create(cfg);
    if (!d->pub || !d->journal) {
        snprintf(err, err_size, "out of memory");
        return -1;
    }
    bl_output out = {.begin = pub_begin, .publish = pub_publish,
                     .closed = d->record ? record_block : NULL, .ctx = d};
    d->bl = create_loop(d, r, out, err, err_size);
    if (!d->bl)
        return -1;
    char dir[CFG_PATH_MAX];
    d->persist = persist_create(persist_dir(cfg, dir, sizeof dir), bl_estimator(d->bl),
                                cfg->save_interval);
    if (!d->persist) {
        snprintf(err, err_size, "out of memory");
        return -1;
    }
    const cfg_modbus_server *mbs = mbs_config_of(cfg);
    int lfd = listener_for_start(err, err_size);
    if (lfd == -2)
        return -1;
    if (lfd >= 0 && !mbs->enabled) {
        pr_warning("socket activation: modbus_server is disabled in the configuration, the "
                   "socket from systemd is not served (enable it, or disable fkfd.socket)");
        close(lfd);
        lfd = -1;
    }
    d->server_inherited = lfd >= 0;
    if (mbs->enabled && !(d->server = mbs_create(mbs, &d->map, lfd, err, err_size)))
        return -1;
    if (create_links(d, err, err_size) != 0)
        return -1;
    /* a user who enabled LCM wants it: a URL that does not open stops
     * start-up rather than running without */
    char log[CFG_PATH_MAX];
    if (lcm_config_of(cfg)->enabled &&
        lcm_file_target(lcm_config_of(cfg), log, sizeof log) == LCM_FILE_NEW) {
        /* liblcm's mode=w truncates: keep the earlier log (rotate.h) */
        if (rotate_aside(log, aside, sizeof aside, err, err_size) != 0)
            return -1;
        if (aside[0])
            pr_notice("lcm: the previous log %s kept as %s", log, aside);
    }
    if (lcm_config_of(cfg)->enabled && !(d->lp = lp_create(cfg, lcm_stats, d, err, err_size)))
        return -1;
    return 0;
}

/* The threads: one per link, the server's, the estimator's. */
static int start_threads(daemon_state *d, char *err, size_t err_size)
{
    d->t0_ns = clock_mono_ns();
    atomic_store(&d->heartbeat_ns, d->t0_ns);
    for (uint32_t i = 0; i < d->cfg->n_links; i++) {
        struct link_arg *la = malloc(sizeof *la);
        if (!la) {
            snprintf(err, err_size, "out of memory");
            return -1;
        }
        la->lt = &d->links[i];
        la->stop = &d->stop;
        char name[32];
        snprintf(name, sizeof name, "fkfd-l:%s", d->cfg->links[i].name);
        if (start_thread(&d->links[i].thread, link_thread_main, la, name) != 0) {
            free(la);
            snprintf(err, err_size, "cannot start a thread");
            return -1;
        }
        d->links[i].started = 1;
    }
    if (d->server) {
        if (start_thread(&d->server_thread, server_main, d, "fkfd-mbs") != 0) {
            snprintf(err, err_size, "cannot start a thread");
            return -1;
        }
        d->server_started = 1;
    }
    if (start_thread(&d->est_thread, est_main, d, "fkfd-est") != 0) {
        snprintf(err, err_size, "cannot start a thread");
        return -1;
    }
    d->est_started = 1;
    return 0;
}

static void log_running(const daemon_state *d)
{
    const fkfd_config *cfg = d->cfg;
    const cfg_modbus_server *mbs = mbs_config_of(cfg);
    const cfg_lcm *lcm = lcm_config_of(cfg);
    pr_notice("running: %u states, %u sensors on %u links, block %.3f s", cfg->n_states,
              cfg->n_sensors, cfg->n_links, cfg->block_period);
    if (d->server)
        pr_notice("modbus server on %s%s, unit %u, %u registers", mbs_address(d->server),
                  d->server_inherited ? " (socket from systemd)" : "", mbs->unit_id,
                  d->map.n_regs);
    if (d->lp)
        pr_notice("lcm: %s on %s, %s%s%s, up to %u blocks queued", lcm->url,
                  lcm->estimate_channel, lcm->health_channel, lcm->publish_samples ? ", " : "",
                  lcm->publish_samples ? lcm->samples_channel : "", lcm->queue_blocks);
}

/* SIGHUP: the configuration file again.  1 with it in next when it is
 * valid (and fits memory_budget, as at start); an invalid one is logged,
 * and the running one goes on. */
static int reload_config(const fkfd_config *cur, fkfd_config *next, int allow_large)
{
    char err[CFG_ERROR_MAX];
    pr_notice("reload: reading %s", cur->file);
    if (config_load(next, cur->schema, cur->file, err, sizeof err) != 0 ||
        footprint_admit(next, allow_large, err, sizeof err) != 0) {
        pr_err("reload: %s; keeping the running configuration", err);
        return 0;
    }
    for (uint32_t i = 0; i < next->n_warnings; i++)
        pr_warning("%s", next->warnings[i]);
    return 1;
}

/* READY (sd_notify) comes with the first estimated block, if that closes
 * within READY_WAIT_NS of the start; a longer first block (block_period =
 * 3600) would keep systemd waiting beyond its start timeout, so then it
 * comes as soon as the estimator loop has run once: every thread runs, the
 * server serves (busy until the first block), the block is being
 * gathered.  A first block that is not estimated does not hold it up
 * beyond READY_WAIT_NS either. */
#define READY_WAIT_NS 5000000000LL
static int64_t first_close_ns(const daemon_state *d)
{
    /* the assembler's first block, [0, T), closes at T + grace after t0 */
    return llround((d->cfg->block_period + d->cfg->grace) * 1e9);
}

static int ready_now(daemon_state *d, int64_t now)
{
    if (atomic_load(&d->published) > 0)
        return 1;
    if (atomic_load(&d->passes) == 0)
        return 0;
    return first_close_ns(d) > READY_WAIT_NS || now - d->t0_ns >= READY_WAIT_NS;
}

/* The main thread until a signal to stop (SIGTERM, SIGINT: returns 0)
 * or a valid new configuration (SIGHUP: returns 1 with it in *next).
 * Signals, readiness, watchdog, status, the state file's writes.  The
 * watchdog is fed only while the estimator loop is alive. */
static int main_loop(daemon_state *d, const sigset_t *sigs, fkfd_config *next, int allow_large)
{
    uint64_t wd_usec = 0;
    const int watchdog = sd_watchdog_enabled(0, &wd_usec) > 0;
    const int64_t limit = llround(d->cfg->block_period * 1e9) * 4 + 1000000000LL;
    int ready = 0;
    int64_t last_status = 0, last_log = clock_mono_ns();
    for (;;) {
        struct timespec tmo = {0, 100000000};
        int sig = sigtimedwait(sigs, NULL, &tmo);
        if (sig == SIGTERM || sig == SIGINT) {
            pr_notice("signal %d: stopping", sig);
            return 0;
        }
        if (sig == SIGHUP && reload_config(d->cfg, next, allow_large))
            return 1;
        persist_flush(d->persist);
        int64_t now = clock_mono_ns();
        if (!ready && ready_now(d, now)) {
            if (!atomic_load(&d->published))
                pr_notice("ready: serving; the first block closes %.0f s after the start",
                          (double)first_close_ns(d) / 1e9);
            sd_notify(0, "READY=1");
            ready = 1;
        }
        if (watchdog && now - atomic_load(&d->heartbeat_ns) < limit)
            sd_notify(0, "WATCHDOG=1");
        if (now - last_status > 5000000000LL) {
            int to_log = now - last_log > 60000000000LL;
            report_status(d, to_log);
            last_status = now;
            if (to_log)
                last_log = now;
        }
    }
}

int daemon_run(const fkfd_config *cfg, const char *record_path, int allow_large, char *err,
               size_t err_size)
{
    static daemon_state st;
    /* a reload's configuration: the next one is read into the other */
    static fkfd_config spare[2];
    daemon_state *d = &st;

    /* Signals are taken by the main thread alone (sigtimedwait). */
    sigset_t sigs;
    sigemptyset(&sigs);
    sigaddset(&sigs, SIGTERM);
    sigaddset(&sigs, SIGINT);
    sigaddset(&sigs, SIGHUP);
    pthread_sigmask(SIG_BLOCK, &sigs, NULL);
    signal(SIGPIPE, SIG_IGN);

    void *image = NULL;
    size_t image_len = 0;
    const fkfd_config *prev = cfg;
    for (int reloaded = 0;; reloaded = 1) {
        memset(d, 0, sizeof *d);
        d->cfg = cfg;
        atomic_init(&d->stop, 0);
        persist_resume r;
        char dir[CFG_PATH_MAX];
        if (image) {
            persist_resume_from_image(&r, image, image_len, "the running configuration", cfg,
                                      clock_wall_ns());
            image = NULL; /* r owns it */
        } else if (persist_dir(cfg, dir, sizeof dir)) {
            persist_resume_from_dir(&r, dir, cfg, clock_wall_ns());
        } else {
            memset(&r, 0, sizeof r);
            pr_notice("state: no state directory (state.directory, $STATE_DIRECTORY): "
                      "nothing is kept across restarts");
        }
        if (reloaded && r.have)
            pr_notice("reload: %u sensors kept, %u added, %u removed", r.plan.kept,
                      r.plan.added, r.plan.removed);
        int rc = create_all(d, record_path, reloaded, &r, err, err_size);
        persist_resume_free(&r);
        if (rc == 0)
            rc = start_threads(d, err, err_size);
        if (rc != 0 && reloaded && cfg != prev) {
            /* valid, but it does not run here (a port taken, a URL that
             * does not open): back to the one that ran, from its state */
            pr_err("reload: %s; going back to the running configuration", err);
            teardown(d, NULL, NULL);
            cfg = prev;
            continue;
        }
        if (rc != 0) {
            teardown(d, NULL, NULL);
            return -1;
        }
        prev = cfg;
        log_running(d);
        /* the one neither running nor the previous */
        fkfd_config *next = cfg == &spare[0] ? &spare[1] : &spare[0];
        if (!main_loop(d, &sigs, next, allow_large)) {
            sd_notify(0, "STOPPING=1");
            teardown(d, NULL, NULL);
            return 0;
        }
        /* what the running configuration learnt carries into the next */
        sd_notify(0, "RELOADING=1");
        teardown(d, &image, &image_len);
        cfg = next;
    }
}
