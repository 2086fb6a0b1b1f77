/*
 * plantsim - the simulated plant: the truth behind an fkfd configuration,
 * served as Modbus TCP and RTU devices on loopback and ptys.
 *
 *   plantsim -c FKFD.conf -p PLANT.conf [--seed N] [--truth FILE]
 *            [--duration SECONDS] [--rtu-device LINK=PATH]...
 *            [--fault NAME:MODE:START:END[:ARG[:PROB]]]...
 *            [--path-delay LINK=SECONDS]...
 *
 * FKFD.conf gives the links and sensors (where each value sits and how it
 * is scaled); PLANT.conf the truth (format: conf/demo-plant.conf).  A tick
 * thread advances the plant every 10 ms and writes the registers; one
 * thread per link serves them.  --truth writes `time,mono,name,value`
 * every 0.1 s.  --rtu-device names our end of a pty pair made by someone
 * else (socat) for an RTU link; without it plantsim makes its own pty and
 * points the link's device path at it.  --fault adds a fault window (the
 * plant file's `faults` and `failure`, conf/demo-plant.conf): a link
 * that stops answering, answers exceptions, garbage or slowly, or a
 * sensor stuck, NaN, at a value, spiking or with its bias stepped.
 * --path-delay puts a transport delay on a link (a gateway): each request
 * reaches the device SECONDS/2 after it came, the device reads its
 * registers then, the reply takes SECONDS/2 more (plant_serve.c,
 * delayed_reply).  Logs go to stderr; SIGTERM,
 * SIGINT or the end of --duration stop it cleanly (exit 0).
 *
 * This folder is the program: main.c (options, start-up, shutdown), the
 * plant file (plant_conf.c), the model (plant_model.c) and the Modbus
 * servers (plant_serve.c), each compiled on its own and linked together.
 */
#include "plant.h"
#include "schema.h"

#include <errno.h>
#include <getopt.h>
#include <inttypes.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

static void usage(void)
{
    fprintf(stderr, "usage: plantsim -c FKFD.conf -p PLANT.conf [--seed N] [--truth FILE] "
                    "[--duration SECONDS] [--rtu-device LINK=PATH]... "
                    "[--fault NAME:MODE:START:END[:ARG[:PROB]]]... "
                    "[--path-delay LINK=SECONDS]...\n"
                    "  link modes: stop, exception[:CODE], garbage, slow[:DELAY]\n"
                    "  sensor modes: stuck, nan, value:VALUE, spike:SIZE[:PROB], step:SIZE\n");
}

static int rtu_device_arg(plant *p, const char *arg)
{
    const char *eq = strchr(arg, '=');
    char name[CFG_NAME_MAX];
    if (!eq || eq == arg || (size_t)(eq - arg) >= sizeof name || !eq[1]) return -1;
    snprintf(name, sizeof name, "%.*s", (int)(eq - arg), arg);
    int k = config_link_index(p->cfg, name);
    if (k < 0 || p->cfg->links[k].bus_type != MB_RTU ||
        strlen(eq + 1) >= sizeof p->links[k].rtu_device)
        return -1;
    snprintf(p->links[k].rtu_device, sizeof p->links[k].rtu_device, "%s", eq + 1);
    return 0;
}

/* --path-delay LINK=SECONDS, SECONDS in (0, 10] */
static int path_delay_arg(plant *p, const char *arg)
{
    const char *eq = strchr(arg, '=');
    char name[CFG_NAME_MAX], *end;
    if (!eq || eq == arg || (size_t)(eq - arg) >= sizeof name || !eq[1]) return -1;
    snprintf(name, sizeof name, "%.*s", (int)(eq - arg), arg);
    int k = config_link_index(p->cfg, name);
    double d = strtod(eq + 1, &end);
    if (k < 0 || *end || !(d > 0 && d <= 10)) return -1;
    p->links[k].path_delay = d;
    return 0;
}

int main(int argc, char **argv)
{
    static const struct option opts[] = {{"config", required_argument, 0, 'c'},
                                         {"plant", required_argument, 0, 'p'},
                                         {"seed", required_argument, 0, 's'},
                                         {"truth", required_argument, 0, 't'},
                                         {"duration", required_argument, 0, 'd'},
                                         {"rtu-device", required_argument, 0, 'r'},
                                         {"fault", required_argument, 0, 'f'},
                                         {"path-delay", required_argument, 0, 'D'},
                                         {"help", no_argument, 0, 'h'},
                                         {0, 0, 0, 0}};
    const char *conf = NULL, *plant_file = NULL, *truth = NULL;
    const char *rtu_args[CFG_MAX_LINKS], *fault_args[64], *delay_args[CFG_MAX_LINKS];
    int n_rtu = 0, n_fault = 0, n_delay = 0, have_seed = 0, o;
    uint64_t seed = 0;
    double duration = 0;
    char *end;

    while ((o = getopt_long(argc, argv, "c:p:s:t:d:r:f:D:h", opts, NULL)) != -1) {
        switch (o) {
        case 'c': conf = optarg; break;
        case 'p': plant_file = optarg; break;
        case 't': truth = optarg; break;
        case 's':
            errno = 0;
            seed = strtoull(optarg, &end, 0);
            if (errno || *end || !*optarg) {
                fprintf(stderr, "plantsim: --seed %s: not a number\n", optarg);
                return 2;
            }
            have_seed = 1;
            break;
        case 'd':
            duration = strtod(optarg, &end);
            if (*end || !(duration > 0)) {
                fprintf(stderr, "plantsim: --duration %s: not a positive number\n", optarg);
                return 2;
            }
            break;
        case 'r':
            if (n_rtu == CFG_MAX_LINKS) return 2;
            rtu_args[n_rtu++] = optarg;
            break;
        case 'f':
            if (n_fault == (int)(sizeof fault_args / sizeof fault_args[0])) {
                fprintf(stderr, "plantsim: more than 64 --fault\n");
                return 2;
            }
            fault_args[n_fault++] = optarg;
            break;
        case 'D':
            if (n_delay == CFG_MAX_LINKS) return 2;
            delay_args[n_delay++] = optarg;
            break;
        case 'h': usage(); return 0;
        default: usage(); return 2;
        }
    }
    if (!conf || !plant_file || optind != argc) {
        usage();
        return 2;
    }

    static plant p; /* big: the configuration is inside it */
    static fkfd_config cfg;
    char err[CFG_ERROR_MAX + 64];
    int rc = 1;
    if (config_load(&cfg, fkfd_schema(), conf, err, sizeof err) < 0) {
        fprintf(stderr, "plantsim: %s\n", err);
        return 1;
    }
    /* the plant serves registers: a link of another bus has nothing here */
    for (uint32_t k = 0; k < cfg.n_links; k++)
        if (cfg.links[k].bus != &bus_modbus.config) {
            fprintf(stderr, "plantsim: %s:%d: links.%s: only Modbus links are simulated\n",
                    conf, cfg.links[k].line, cfg.links[k].name);
            return 1;
        }
    p.cfg = &cfg;
    p.sensors = calloc(cfg.n_sensors ? cfg.n_sensors : 1, sizeof *p.sensors);
    p.links = calloc(cfg.n_links ? cfg.n_links : 1, sizeof *p.links);
    if (!p.sensors || !p.links) {
        fprintf(stderr, "plantsim: out of memory\n");
        return 1;
    }
    if (plant_conf_load(&p, plant_file, err, sizeof err) < 0) {
        fprintf(stderr, "plantsim: %s\n", err);
        return 1;
    }
    for (int i = 0; i < n_rtu; i++) {
        if (rtu_device_arg(&p, rtu_args[i]) < 0) {
            fprintf(stderr, "plantsim: --rtu-device %s: want RTU_LINK=PATH\n", rtu_args[i]);
            return 2;
        }
    }
    for (int i = 0; i < n_delay; i++) {
        if (path_delay_arg(&p, delay_args[i]) < 0) {
            fprintf(stderr, "plantsim: --path-delay %s: want LINK=SECONDS, a link of the "
                            "configuration and 0 < SECONDS <= 10\n", delay_args[i]);
            return 2;
        }
    }
    /* after the plant file: a sensor's --fault replaces its failure */
    for (int i = 0; i < n_fault; i++) {
        if (plant_fault_arg(&p, fault_args[i], err, sizeof err) < 0) {
            fprintf(stderr, "plantsim: %s\n", err);
            return 2;
        }
    }
    if (!have_seed) {
        int64_t now = clock_wall_ns();
        seed = ((uint64_t)(now / 1000000000) * 1000000007ull) ^ (uint64_t)(now % 1000000000) ^
               ((uint64_t)getpid() << 32);
    }
    fprintf(stderr, "plantsim: seed %" PRIu64 "\n", seed);
    plant_seed(&p, seed);

    /* SIGTERM and SIGINT are taken by sigtimedwait below, in this thread
     * only; SIGPIPE would kill us for a client that went away */
    sigset_t sigs;
    sigemptyset(&sigs);
    sigaddset(&sigs, SIGTERM);
    sigaddset(&sigs, SIGINT);
    pthread_sigmask(SIG_BLOCK, &sigs, NULL);
    signal(SIGPIPE, SIG_IGN);

    uint32_t opened = 0;
    plant_server servers[CFG_MAX_LINKS];
    uint32_t started = 0;
    pthread_t tick;
    int tick_started = 0;

    if (truth) {
        p.truth = fopen(truth, "w");
        if (!p.truth) {
            fprintf(stderr, "plantsim: %s: %s\n", truth, strerror(errno));
            goto out;
        }
        plant_truth_header(&p);
    }
    if (plant_maps_init(&p, err, sizeof err) < 0) {
        fprintf(stderr, "plantsim: %s\n", err);
        goto out;
    }
    for (; opened < cfg.n_links; opened++) {
        if (plant_open_link(&p, opened, err, sizeof err) < 0) {
            fprintf(stderr, "plantsim: %s\n", err);
            goto out;
        }
    }

    /* tick 0 before anyone can read, so that no one sees empty registers */
    p.t0_ns = clock_mono_ns();
    plant_step(&p);
    if (p.truth) plant_truth_row(&p, p.t0_ns);
    plant_publish(&p);

    for (; started < cfg.n_links; started++) {
        plant_server *sv = &servers[started];
        sv->p = &p;
        sv->link = started;
        void *(*fn)(void *) = cfg.links[started].bus_type == MB_TCP ? plant_tcp_main
                                                                      : plant_rtu_main;
        if (pthread_create(&sv->th, NULL, fn, sv) != 0) {
            fprintf(stderr, "plantsim: cannot start a thread\n");
            goto out;
        }
    }
    if (pthread_create(&tick, NULL, plant_tick_main, &p) != 0) {
        fprintf(stderr, "plantsim: cannot start a thread\n");
        goto out;
    }
    tick_started = 1;
    for (uint32_t k = 0; k < cfg.n_links; k++) {
        const cfg_link *c = &cfg.links[k];
        const mb_link_cfg *m = mb_link_of(c);
        if (c->bus_type == MB_TCP)
            fprintf(stderr, "plantsim: %s: tcp %s:%u\n", c->name, m->host, (unsigned)m->port);
        else
            fprintf(stderr, "plantsim: %s: rtu %s unit %u\n", c->name,
                    p.links[k].rtu_device[0] ? p.links[k].rtu_device : m->device,
                    (unsigned)m->unit_id);
    }
    fprintf(stderr, "plantsim: ready: %u states, %u sensors, %u links\n", (unsigned)cfg.n_states,
            (unsigned)cfg.n_sensors, (unsigned)cfg.n_links);

    for (;;) {
        struct timespec wait = {0, 100000000L};
        int sig = sigtimedwait(&sigs, NULL, &wait);
        if (sig == SIGTERM || sig == SIGINT) {
            fprintf(stderr, "plantsim: signal %d, stopping\n", sig);
            break;
        }
        if (duration > 0 && plant_time(&p) >= duration) {
            fprintf(stderr, "plantsim: %.1f s done, stopping\n", duration);
            break;
        }
    }
    rc = 0;

out:
    atomic_store(&p.stop, 1);
    if (tick_started) pthread_join(tick, NULL);
    for (uint32_t k = 0; k < started; k++) pthread_join(servers[k].th, NULL);
    /* every link, opened or not: maps, descriptors, our pty symlinks */
    for (uint32_t k = 0; k < cfg.n_links; k++) plant_close_link(&p, k);
    if (p.truth) fclose(p.truth);
    free(p.sensors);
    free(p.links);
    return rc;
}
