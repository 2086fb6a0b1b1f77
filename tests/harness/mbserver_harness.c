/*
 * mbserver_harness.c - the Modbus server alone, on 127.0.0.1, serving
 * synthetic blocks, for tests/integration/test_mbserver.py.
 *
 *   mbserver_harness [options] [CONFIG]
 *     -p PORT     TCP port (0: ephemeral; default 0)
 *     -P MS       publish a new block every MS milliseconds (default 5)
 *     -D MS       publish the first block only after MS ms (default 0)
 *     -n N, -k K  states and sensors of the built-in plant (default 3, 4)
 *     -c N        max_clients (default 16)
 *     -t S        idle_timeout in seconds (default 5)
 *     -u ID       unit id (default 1)
 *     -w ORDER    ABCD, CDAB, BADC or DCBA (default ABCD)
 *     -m          print the register map as CSV and exit
 *   Without CONFIG the plant and the server settings are written out as
 *   configuration text and read by fkfd's parser, as fkfd reads its file
 *   (so -c, -t and -u take what the modbus_server keys take).
 *   CONFIG: an fkfd configuration file for the plant and the server
 *   settings instead (the options given still override it; the address
 *   is always 127.0.0.1).
 *
 * Prints "port N", "regs N", "unit N" and "order ORDER" (flushed) once
 * listening and, without
 * -D, once block 1 is published; runs until
 * SIGTERM or SIGINT, then prints "counter NAME VALUE" lines.
 *
 * Block b (1, 2, ...) is synthetic so that a client can tell which block
 * every register of a reply came from: the float32 at address a is
 * (float)(b + a / 1000.0); header and trailer hold b; the uint16 fields
 * and counters are functions of b (see fill_block); the server.* header fields are
 * the server's live counters.
 */
#include "clock.h"
#include "config.h"
#include "modbus_server/mbserver.h"
#include "modbus_server/regmap.h"
#include "schema.h"
#include "snapshot.h"

#include <errno.h>
#include <pthread.h>
#include <signal.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

static atomic_int stop;

static void on_signal(int sig)
{
    (void)sig;
    atomic_store(&stop, 1);
}

/* The built-in plant as configuration text (malloc'd; NULL: out of
 * memory): n states x0.. and k sensors S101.. (each a float32 reference
 * on one Modbus link, never polled here), and the modbus_server group
 * of the options. */
static char *builtin_plant(uint32_t n, uint32_t k, long clients, double idle, long unit,
                           const char *order)
{
    static const char *const units[] = {"m", "m3/h", "degC", "bar"};
    char *text = NULL;
    size_t len = 0;
    FILE *f = open_memstream(&text, &len);
    if (!f)
        return NULL;
    fprintf(f, "states = (\n");
    for (uint32_t i = 0; i < n; i++)
        fprintf(f, "  { name = \"x%u\"; unit = \"%s\"; }%s\n", (unsigned)i, units[i % 4],
                i + 1 < n ? "," : "");
    fprintf(f, ");\nlinks = ( { name = \"plant\"; type = \"tcp\"; } );\nsensors = (\n");
    for (uint32_t j = 0; j < k; j++)
        fprintf(f,
                "  { name = \"S%u\"; unit = \"%s\"; link = \"plant\"; address = %u; sigma = 1.0;\n"
                "    measures = { x%u = 1.0; }; reference = true; }%s\n",
                (unsigned)(101 + j), units[j % 4], (unsigned)(2 * j), (unsigned)(j % n),
                j + 1 < k ? "," : "");
    fprintf(f,
            ");\nmodbus_server = {\n  enabled = true;\n  listen = \"127.0.0.1\";\n"
            "  max_clients = %ld;\n  idle_timeout = %.17g;\n  unit_id = %ld;\n"
            "  word_order = \"%s\";\n};\n",
            clients >= 0 ? clients : 16, idle >= 0 ? idle : 5.0, unit >= 0 ? unit : 1,
            order ? order : "ABCD");
    if (fclose(f) != 0) {
        free(text);
        return NULL;
    }
    return text;
}

/* The inverse of regmap_encode for the synthetic values: each float field
 * gets b + address / 1000. */
static void set_float(fkfd_snapshot *s, const rm_entry *e, double v)
{
    snap_sensor *o = e->index < s->n_sensors ? &s->sensors[e->index] : NULL;
    switch ((enum rm_field)e->field) {
    case RM_CHI2: s->chi2 = v; break;
    case RM_STATE: s->s[e->index] = v; break;
    case RM_STATE_SD: s->s_sd[e->index] = v; break;
    case RM_COV: s->cov_s[(size_t)e->index * s->n_states + e->index2] = v; break;
    case RM_S_CORRECTED: o->corrected = v; break;
    case RM_S_CORRECTED_SD: o->corrected_sd = v; break;
    case RM_S_RAW: o->raw = v; break;
    case RM_S_BIAS: o->bias = v; break;
    case RM_S_BIAS_SD: o->bias_sd = v; break;
    case RM_S_DRIFT: o->drift = v; break;
    case RM_S_DRIFT_SD: o->drift_sd = v; break;
    case RM_S_GAIN: o->gain = v; break;
    case RM_S_GAIN_SD: o->gain_sd = v; break;
    case RM_S_W: o->w = v; break;
    case RM_S_RECONCILED: o->reconciled = v; break;
    case RM_S_RECONCILED_SD: o->reconciled_sd = v; break;
    default: break;
    }
}

static void fill_block(const regmap *map, fkfd_snapshot *s, uint64_t b)
{
    s->block = b;
    s->wall_time = 1700000000.0 + (double)b + 0.25;
    s->status = (uint32_t)(b % 4);
    s->rows_used = (uint32_t)((b * 3) % 65536);
    s->rows_rejected = (uint32_t)((b * 5) % 65536);
    s->rows_skipped = (uint32_t)((b * 7) % 65536);
    s->block_errors = b * 11;
    s->error = -(int32_t)(b % 12);
    s->late_samples = b * 13;
    s->queue_drops = b * 17;
    s->overflow_samples = b * 19;
    s->clock_steps = b % 5;
    /* every link: its counters b times 23, 29, ... (LINK_FACTORS in
     * test_mbserver.py; the exchange times' mean and max too), up in odd
     * blocks */
    s->n_links = map->n_links;
    for (uint32_t i = 0; i < map->n_links && i < CFG_MAX_LINKS; i++)
        s->links[i] = (link_stats){.requests = b * 23, .responses = b * 29,
                                   .timeouts = b * 31, .exceptions = b * 37,
                                   .bad_data = b * 41, .reconnects = b * 43, .samples = b * 47,
                                   .dropped = b * 53, .skipped = b * 59,
                                   .exchanges = b * 61,
                                   /* mean 67 b us, max 71 b us */
                                   .exchange_sum_ns = b * 61 * 67 * b * 1000,
                                   .exchange_max_ns = b * 71 * 1000,
                                   .connected = (uint32_t)(b % 2)};
    for (uint32_t j = 0; j < s->n_sensors; j++) {
        s->sensors[j].status = (uint32_t)((b + j) % 64); /* 32: substituted */
        s->sensors[j].rows = (uint32_t)((b + j) % 65536);
    }
    for (uint32_t i = 0; i < map->n_entries; i++)
        if (map->entries[i].type == RM_F32)
            set_float(s, &map->entries[i], (double)b + map->entries[i].address / 1000.0);
}

static int parse_order(const char *s, enum word_order *wo)
{
    static const char *const names[] = {"ABCD", "CDAB", "BADC", "DCBA"};
    for (int i = 0; i < 4; i++)
        if (strcmp(s, names[i]) == 0) {
            *wo = (enum word_order)i;
            return 0;
        }
    return -1;
}


static void *server_thread(void *arg)
{
    mbs_run(arg, &stop);
    return NULL;
}

static void usage(void)
{
    fprintf(stderr, "usage: mbserver_harness [-p PORT] [-P MS] [-D MS] [-n N] [-k K] [-c N] "
                    "[-t S] [-u ID] [-w ORDER] [-m] [CONFIG]\n");
    exit(2);
}

int main(int argc, char **argv)
{
    long port = 0, period = 5, delay = 0, n = 3, k = 4, clients = -1, unit = -1;
    double idle = -1;
    const char *order = NULL;
    int csv = 0, opt;
    while ((opt = getopt(argc, argv, "p:P:D:n:k:c:t:u:w:m")) != -1) {
        switch (opt) {
        case 'p': port = strtol(optarg, NULL, 10); break;
        case 'P': period = strtol(optarg, NULL, 10); break;
        case 'D': delay = strtol(optarg, NULL, 10); break;
        case 'n': n = strtol(optarg, NULL, 10); break;
        case 'k': k = strtol(optarg, NULL, 10); break;
        case 'c': clients = strtol(optarg, NULL, 10); break;
        case 't': idle = strtod(optarg, NULL); break;
        case 'u': unit = strtol(optarg, NULL, 10); break;
        case 'w': order = optarg; break;
        case 'm': csv = 1; break;
        default: usage();
        }
    }
    if (port < 0 || port > 65535 || period < 1 || delay < 0 || n < 0 || n > CFG_MAX_STATES ||
        k < 0 || k > CFG_MAX_SENSORS || clients > MBS_MAX_CLIENTS || unit > 255 ||
        optind < argc - 1)
        usage();

    static fkfd_config cfg; /* large: not on the stack */
    char err[CFG_ERROR_MAX];
    enum word_order wo = WORD_ABCD;
    if (order && parse_order(order, &wo))
        usage();
    if (optind < argc) {
        if (config_load(&cfg, fkfd_schema(), argv[optind], err, sizeof err) != 0) {
            fprintf(stderr, "mbserver_harness: %s\n", err);
            return 1;
        }
        /* the options given override the file (edited after the parse:
         * the map and the server both read the group) */
        cfg_modbus_server *over = (cfg_modbus_server *)mbs_config_of(&cfg);
        if (clients >= 0)
            over->max_clients = (uint32_t)clients;
        if (idle >= 0)
            over->idle_timeout = idle;
        if (unit >= 0)
            over->unit_id = (uint8_t)unit;
        if (order)
            over->word_order = wo;
    } else {
        /* the parser wants at least one state and one sensor */
        char *text = builtin_plant(n ? (uint32_t)n : 1, k ? (uint32_t)k : 1, clients, idle,
                                   unit, order);
        if (!text) {
            fprintf(stderr, "mbserver_harness: out of memory\n");
            return 1;
        }
        int loaded = config_load_string(&cfg, fkfd_schema(), text, "mbserver_harness.conf",
                                        err, sizeof err);
        free(text);
        if (loaded != 0) {
            fprintf(stderr, "mbserver_harness: %s\n", err);
            return 1;
        }
        /* -n 0, -k 0: an empty map (edited after the parse, which refuses
         * a plant without states or sensors) */
        cfg.n_states = (uint32_t)n;
        cfg.n_sensors = (uint32_t)k;
    }
    /* What no configuration says: port 0 is an ephemeral port (the key
     * starts at 1), and tests talk to loopback only. */
    cfg_modbus_server mbs = *mbs_config_of(&cfg);
    snprintf(mbs.listen, sizeof mbs.listen, "127.0.0.1");
    mbs.port = (uint16_t)port;

    regmap map;
    if (regmap_build(&map, &cfg, err, sizeof err) != 0) {
        fprintf(stderr, "mbserver_harness: %s\n", err);
        return 1;
    }
    if (csv) {
        regmap_print_csv(&map, stdout);
        regmap_free(&map);
        return 0;
    }
    /* the daemon's way: fill a snapshot, hand it to the server */
    fkfd_snapshot *snap = snap_alloc(cfg.n_states, cfg.n_sensors);
    if (!snap) {
        fprintf(stderr, "mbserver_harness: out of memory\n");
        regmap_free(&map);
        return 1;
    }
    mbs_server *srv = mbs_create(&mbs, &map, -1, err, sizeof err);
    if (!srv) {
        /* freed: LeakSanitizer reports a start-up error's leak (san run) */
        fprintf(stderr, "mbserver_harness: %s\n", err);
        snap_free(snap);
        regmap_free(&map);
        return 1;
    }

    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGTERM, &sa, NULL);
    sigaction(SIGINT, &sa, NULL);
    signal(SIGPIPE, SIG_IGN);

    /* signals go to this thread, whose sleep they must interrupt: the
     * server thread is created with them blocked */
    sigset_t sigs, old;
    sigemptyset(&sigs);
    sigaddset(&sigs, SIGTERM);
    sigaddset(&sigs, SIGINT);
    pthread_sigmask(SIG_BLOCK, &sigs, &old);
    pthread_t th;
    int rc = pthread_create(&th, NULL, server_thread, srv);
    pthread_sigmask(SIG_SETMASK, &old, NULL);
    if (rc != 0) {
        fprintf(stderr, "mbserver_harness: cannot start the server thread\n");
        return 1;
    }
    /* Without -D the first block is out before the port is announced: a
     * test's first read must not race it (and get "busy"). */
    uint64_t b = 1;
    int64_t next = clock_mono_ns();
    if (delay == 0) {
        fill_block(&map, snap, b++);
        mbs_publish(srv, snap);
        next += (int64_t)period * 1000000;
    } else {
        next += (int64_t)delay * 1000000;
    }
    static const char *const orders[] = {"ABCD", "CDAB", "BADC", "DCBA"};
    printf("port %d\nregs %u\nunit %u\norder %s\n", mbs_port(srv), map.n_regs,
           mbs.unit_id, orders[mbs.word_order]);
    fflush(stdout);

    for (clock_sleep_until(next, &stop); !atomic_load(&stop); b++) {
        fill_block(&map, snap, b);
        mbs_publish(srv, snap);
        next += (int64_t)period * 1000000;
        clock_sleep_until(next, &stop);
    }

    pthread_join(th, NULL);
    struct mbs_counters c;
    mbs_counters(srv, &c);
    printf("counter requests %llu\ncounter replies %llu\ncounter exc_function %llu\n"
           "counter exc_address %llu\ncounter exc_value %llu\ncounter exc_busy %llu\n"
           "counter wrong_unit %llu\ncounter bad_frames %llu\ncounter clients_accepted %llu\n"
           "counter clients_refused %llu\ncounter clients_timed_out %llu\n"
           "counter clients_unwritable %llu\ncounter clients_closed %llu\n"
           "counter clients_evicted %llu\ncounter clients_now %u\n",
           (unsigned long long)c.requests, (unsigned long long)c.replies,
           (unsigned long long)c.exc_function, (unsigned long long)c.exc_address,
           (unsigned long long)c.exc_value, (unsigned long long)c.exc_busy,
           (unsigned long long)c.wrong_unit, (unsigned long long)c.bad_frames,
           (unsigned long long)c.clients_accepted, (unsigned long long)c.clients_refused,
           (unsigned long long)c.clients_timed_out, (unsigned long long)c.clients_unwritable,
           (unsigned long long)c.clients_closed, (unsigned long long)c.clients_evicted,
           c.clients_now);
    fflush(stdout);
    mbs_destroy(srv);
    snap_free(snap);
    regmap_free(&map);
    return 0;
}
