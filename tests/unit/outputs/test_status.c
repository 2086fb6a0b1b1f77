/*
 * test_status.c - `fkfd --status` (status.h) against the real Modbus
 * server: mbs_create on an ephemeral 127.0.0.1 port, a hand-filled
 * snapshot published, then the reader's parsed values (register by
 * register, in a non-default word order and unit id) and the printed table
 * (states, sensors, status words).  The errors, each named with the peer:
 * connection refused, busy before the first block, a map of another size,
 * another unit id (no reply), and from a small fake server of our own: a
 * foreign magic, another map version, a block published during every read
 * (never settles) and during one read only (settles on the second).
 * Every wait is bounded.
 */
#include "modbus_server/mbserver.h"
#include "modbus_server/status.h"
#include "testplant.h"
#include "unit.h"

#include <arpa/inet.h>
#include <math.h>
#include <netinet/in.h>
#include <poll.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <unistd.h>

/* The plant: two states, a reference, a sensor with bias and drift, one
 * with bias and gain; optionally a fourth sensor (a map of another size). */
static const fkfd_config *load_plant(int extra_sensor, unsigned unit_id)
{
    return tp_load(
        "states = ( { name = \"level\"; unit = \"m\"; },\n"
        "           { name = \"temp\"; unit = \"degC\"; } );\n"
        "links = ( { name = \"l\"; type = \"tcp\"; } );\n"
        "sensors = (\n"
        "  { name = \"LT1\"; unit = \"m\"; link = \"l\"; address = 0; sigma = 0.005;\n"
        "    measures = { level = 1.0; }; reference = true; },\n"
        "  { name = \"LT2\"; unit = \"m\"; link = \"l\"; address = 2; sigma = 0.01;\n"
        "    measures = { level = 1.0; }; bias = 0.2; drift = 0.001; },\n"
        "  { name = \"TT1\"; unit = \"degC\"; link = \"l\"; address = 4; sigma = 0.2;\n"
        "    measures = { temp = 1.0; }; bias = 5.0; gain = 0.01; }%s\n"
        ");\n"
        "modbus_server = { listen = \"127.0.0.1\"; unit_id = %u; word_order = \"CDAB\"; };\n",
        extra_sensor ? ",\n  { name = \"TT2\"; unit = \"degC\"; link = \"l\"; address = 6; "
                       "sigma = 0.2;\n    measures = { temp = 1.0; }; bias = 5.0; }"
                     : "",
        unit_id);
}

/* Values a float holds exactly where it matters for equality checks; the
 * reader's doubles are the registers' floats. */
static void fill(fkfd_snapshot *s)
{
    s->block = 1234;
    s->wall_time = 1700000000.25; /* 2023-11-14 22:13:20.250 UTC */
    s->status = 2;                /* forecast only */
    s->rows_used = 2;
    s->rows_rejected = 1;
    s->rows_skipped = 0;
    s->chi2 = 3.5;
    s->block_errors = 5;
    s->late_samples = 11;
    s->queue_drops = 12;
    s->overflow_samples = 13;
    s->clock_steps = 2;
    /* the link is down: what a SCADA must see */
    s->n_links = 1;
    s->links[0] = (link_stats){.requests = 100, .responses = 90, .timeouts = 7,
                               .exceptions = 1, .bad_data = 2, .reconnects = 3,
                               .samples = 180, .dropped = 12, .skipped = 4,
                               .exchanges = 90, .exchange_sum_ns = 90 * 12345000LL,
                               .exchange_max_ns = 48100000, .connected = 0};
    s->s[0] = 2.0412;
    s->s_sd[0] = 0.0021;
    s->s[1] = 60.125;
    s->s_sd[1] = 0.08;
    for (uint32_t i = 0; i < s->n_states * s->n_states; i++)
        s->cov_s[i] = 1e-4;
    snap_sensor *a = &s->sensors[0], *b = &s->sensors[1], *c = &s->sensors[2];
    *a = (snap_sensor){.raw = 2.04, .corrected = 2.0412, .corrected_sd = 0.005, .w = 0.98,
                       .reconciled = 2.0408, .reconciled_sd = 0.0031, .status = 0, .rows = 1};
    /* stale: served as its reconciled value */
    *b = (snap_sensor){.raw = 2.1, .corrected = 2.0398, .corrected_sd = 0.0021, .bias = 0.0542,
                       .bias_sd = 0.0024, .drift = 1.5e-5, .drift_sd = 3.0e-6, .w = -0.82,
                       .reconciled = 2.0398, .reconciled_sd = 0.0021,
                       .status = SENSOR_STALE | SENSOR_NO_DATA | SENSOR_SUBSTITUTED, .rows = 0};
    *c = (snap_sensor){.raw = 61.7, .corrected = 60.2, .corrected_sd = 0.2, .bias = 1.51,
                       .reconciled = 60.125, .reconciled_sd = 0.08,
                       .bias_sd = 0.59, .gain = 0.0021, .gain_sd = 0.0096, .w = 4.25,
                       .status = SENSOR_REJECTED | SENSOR_FAULTY | SENSOR_OUT_OF_RANGE,
                       .rows = 1};
}

/* ---- the real server ---- */

typedef struct served {
    regmap map;
    mbs_server *srv;
    pthread_t th;
    atomic_int stop;
    int running;
} served;

static void *server_thread(void *arg)
{
    served *s = arg;
    mbs_run(s->srv, &s->stop);
    return NULL;
}

/* The server of cfg's map on an ephemeral port; snap published if given. */
static int serve(served *s, const fkfd_config *cfg, const fkfd_snapshot *snap)
{
    char err[256];
    memset(s, 0, sizeof *s);
    if (regmap_build(&s->map, cfg, err, sizeof err) != 0)
        return -1;
    cfg_modbus_server mbs = *mbs_config_of(cfg);
    mbs.port = 0;
    s->srv = mbs_create(&mbs, &s->map, -1, err, sizeof err);
    if (!s->srv) {
        printf("    %s\n", err);
        regmap_free(&s->map);
        return -1;
    }
    if (snap)
        mbs_publish(s->srv, snap);
    atomic_store(&s->stop, 0);
    if (pthread_create(&s->th, NULL, server_thread, s) != 0) {
        mbs_destroy(s->srv);
        regmap_free(&s->map);
        return -1;
    }
    s->running = 1;
    return 0;
}

static void unserve(served *s)
{
    if (!s->running)
        return;
    atomic_store(&s->stop, 1);
    pthread_join(s->th, NULL);
    mbs_destroy(s->srv);
    regmap_free(&s->map);
    s->running = 0;
}

/* ---- a fake server: any image, FC 4 only, one client ---- */

typedef struct fake {
    int listen_fd, port;
    uint16_t regs[1024];
    uint32_t n_regs;
    uint16_t block_at, trailer_at;  /* where the block counters are */
    enum word_order order;
    int bump_requests;             /* publish a block after each of the first N replies */
    pthread_t th;
} fake;

static void put_block(fake *f, uint32_t block)
{
    words_put_u32(f->regs + f->block_at, block, f->order);
    words_put_u32(f->regs + f->trailer_at, block, f->order);
}

static int recv_n(int fd, uint8_t *buf, size_t n)
{
    size_t got = 0;
    while (got < n) {
        struct pollfd p = {.fd = fd, .events = POLLIN};
        if (poll(&p, 1, 3000) != 1)
            return -1;
        ssize_t r = recv(fd, buf + got, n - got, 0);
        if (r <= 0)
            return -1;
        got += (size_t)r;
    }
    return 0;
}

static void *fake_thread(void *arg)
{
    fake *f = arg;
    struct pollfd p = {.fd = f->listen_fd, .events = POLLIN};
    if (poll(&p, 1, 3000) != 1)
        return NULL;
    int fd = accept(f->listen_fd, NULL, NULL);
    if (fd < 0)
        return NULL;
    uint8_t req[12], rsp[9 + 250];
    uint32_t block = words_get_u32(f->regs + f->block_at, f->order);
    for (int n = 0; recv_n(fd, req, sizeof req) == 0; n++) {
        unsigned addr = (unsigned)req[8] << 8 | req[9], qty = (unsigned)req[10] << 8 | req[11];
        memcpy(rsp, req, 7);
        if (req[7] != 4 || qty < 1 || qty > 125 || addr + qty > f->n_regs) {
            rsp[5] = 3;
            rsp[7] = (uint8_t)(req[7] | 0x80);
            rsp[8] = 2;
            send(fd, rsp, 9, MSG_NOSIGNAL);
            continue;
        }
        rsp[4] = (uint8_t)((3 + 2 * qty) >> 8);
        rsp[5] = (uint8_t)(3 + 2 * qty);
        rsp[7] = 4;
        rsp[8] = (uint8_t)(2 * qty);
        for (unsigned i = 0; i < qty; i++) {
            rsp[9 + 2 * i] = (uint8_t)(f->regs[addr + i] >> 8);
            rsp[10 + 2 * i] = (uint8_t)f->regs[addr + i];
        }
        send(fd, rsp, 9 + 2 * qty, MSG_NOSIGNAL);
        if (n < f->bump_requests)
            put_block(f, ++block);
    }
    close(fd);
    return NULL;
}

/* A fake serving map's encoding of snap, then edited by the caller
 * before fake_start. */
static int fake_init(fake *f, const regmap *map, const fkfd_snapshot *snap)
{
    memset(f, 0, sizeof *f);
    if (map->n_regs > sizeof f->regs / sizeof f->regs[0])
        return -1;
    f->n_regs = map->n_regs;
    f->order = map->word_order;
    regmap_encode(map, snap, f->regs, f->n_regs);
    for (uint32_t i = 0; i < map->n_entries; i++) {
        if (map->entries[i].field == RM_BLOCK)
            f->block_at = map->entries[i].address;
        if (map->entries[i].field == RM_TRAILER_BLOCK)
            f->trailer_at = map->entries[i].address;
    }
    f->listen_fd = socket(AF_INET, SOCK_STREAM, 0);
    struct sockaddr_in sa = {.sin_family = AF_INET};
    sa.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    socklen_t len = sizeof sa;
    if (f->listen_fd < 0 || bind(f->listen_fd, (struct sockaddr *)&sa, sizeof sa) != 0 ||
        listen(f->listen_fd, 1) != 0 ||
        getsockname(f->listen_fd, (struct sockaddr *)&sa, &len) != 0) {
        if (f->listen_fd >= 0)
            close(f->listen_fd);
        return -1;
    }
    f->port = ntohs(sa.sin_port);
    return 0;
}

static int fake_start(fake *f)
{
    return pthread_create(&f->th, NULL, fake_thread, f);
}

static void fake_stop(fake *f)
{
    pthread_join(f->th, NULL);
    close(f->listen_fd);
}

/* ---- text ---- */

/* The line of text that starts with prefix, into line; 0 if none. */
static int line_of(const char *text, const char *prefix, char *line, size_t size)
{
    size_t n = strlen(prefix);
    for (const char *p = text; p && *p; p = strchr(p, '\n') ? strchr(p, '\n') + 1 : NULL)
        if (strncmp(p, prefix, n) == 0) {
            const char *end = strchr(p, '\n');
            size_t len = end ? (size_t)(end - p) : strlen(p);
            snprintf(line, size, "%.*s", (int)(len < size ? len : size - 1), p);
            return 1;
        }
    printf("    no line starting '%s' in:\n%s", prefix, text);
    return 0;
}

/* The words appear in line in this order (NULL-terminated list). */
static int in_order(const char *line, ...)
{
    va_list ap;
    va_start(ap, line);
    const char *p = line, *w;
    while ((w = va_arg(ap, const char *))) {
        const char *q = strstr(p, w);
        if (!q) {
            printf("    '%s' not found (in order) in: %s\n", w, line);
            va_end(ap);
            return 0;
        }
        p = q + strlen(w);
    }
    va_end(ap);
    return 1;
}

static mbs_status st; /* 100 kB: not on the stack */

static void test_reads_and_prints_a_block(void)
{
    const fkfd_config *cfg = load_plant(0, 3);
    CHECK(cfg);
    fkfd_snapshot *snap = snap_alloc(cfg->n_states, cfg->n_sensors);
    CHECK(snap);
    fill(snap);
    served sv;
    if (serve(&sv, cfg, snap) != 0) {
        snap_free(snap);
        CHECK(!"server started");
    }
    char err[512] = "";
    int rc = mbs_status_read(cfg, &sv.map, "127.0.0.1", (uint16_t)mbs_port(sv.srv), 2.0, &st,
                             err, sizeof err);
    /* the whole of --status, to a memory stream, on the same server */
    char *text = NULL, *run_text = NULL;
    size_t text_len = 0, run_len = 0;
    FILE *run_out = open_memstream(&run_text, &run_len);
    char arg[32], run_err[512] = "";
    snprintf(arg, sizeof arg, "127.0.0.1:%d", mbs_port(sv.srv));
    int run_rc = run_out ? mbs_status_run(cfg, arg, run_out, run_err, sizeof run_err) : -1;
    if (run_out)
        fclose(run_out);
    unserve(&sv);
    if (rc == 0) {
        FILE *out = open_memstream(&text, &text_len);
        if (out) {
            mbs_status_print(cfg, &st, snap->wall_time + 1.5, out);
            fclose(out);
        }
    }
    if (rc)
        printf("    %s\n", err);
    int ok = rc == 0;
    ok = ok && st.magic == REGMAP_MAGIC && st.version == REGMAP_VERSION && st.reads == 1;
    ok = ok && st.block == 1234 && st.trailer_block == 1234;
    ok = ok && st.time_s == 1700000000u && st.time_ms == 250 && st.status == 2;
    ok = ok && st.n_states == 2 && st.n_sensors == 3 && st.rows_used == 2 &&
         st.rows_rejected == 1 && st.rows_skipped == 0 && st.chi2 == 3.5;
    /* flags: a sensor stale (1), one faulty (2), one out of range (4), one
     * substituted (16) */
    ok = ok && st.flags == 23;
    for (uint32_t i = 0; ok && i < 2; i++)
        ok = st.state[i] == (float)snap->s[i] && st.state_sd[i] == (float)snap->s_sd[i];
    for (uint32_t j = 0; ok && j < 3; j++) {
        const snap_sensor *e = &snap->sensors[j];
        const mbs_status_sensor *g = &st.sensors[j];
        ok = g->corrected == (float)e->corrected && g->corrected_sd == (float)e->corrected_sd &&
             g->raw == (float)e->raw && g->bias == (float)e->bias &&
             g->bias_sd == (float)e->bias_sd && g->drift == (float)e->drift &&
             g->drift_sd == (float)e->drift_sd && g->gain == (float)e->gain &&
             g->gain_sd == (float)e->gain_sd && g->w == (float)e->w && g->status == e->status &&
             g->rows == e->rows && g->reconciled == (float)e->reconciled &&
             g->reconciled_sd == (float)e->reconciled_sd;
        if (!ok)
            printf("    sensor %u decoded wrong\n", (unsigned)j);
    }
    char line[256];
    ok = ok && text && run_rc == MBS_STATUS_OK;
    if (ok)
        printf("%s", text);
    /* the block line: peer, counter, UTC time, age; status in words */
    ok = ok && line_of(text, "fkfd at 127.0.0.1:", line, sizeof line) &&
         in_order(line, "block 1234, 2023-11-14 22:13:20.250 UTC (1.5 s ago)", NULL);
    ok = ok && line_of(text, "status: ", line, sizeof line) &&
         strcmp(line, "status: forecast only; rows used 2, rejected 1, skipped 0; chi2 3.50") == 0;
    /* the core's refusals and the server's counters as they were when the
     * header was read: this client only, the first */
    ok = ok && st.block_errors == 5 && st.error == 0;
    ok = ok && st.n_links == 1 && st.late == 11 && st.dropped == 12 && st.overflow == 13 &&
         st.clock_steps == 2;
    const mbs_status_link *l = &st.links[0];
    ok = ok && l->connected == 0 && l->requests == 100 && l->responses == 90 &&
         l->timeouts == 7 && l->exceptions == 1 && l->bad_data == 2 && l->reconnects == 3 &&
         l->samples == 180 && l->dropped == 12 && l->skipped == 4 && l->exchanges == 90 &&
         l->exchange_mean_us == 12345 && l->exchange_max_us == 48100;
    ok = ok && line_of(text, "samples lost", line, sizeof line) &&
         strcmp(line, "samples lost since start: 12 dropped by the links, 11 late, 13 over "
                      "block capacity; wall-clock steps: 2") == 0;
    ok = ok && line_of(text, "links: ", line, sizeof line) &&
         strcmp(line, "links: 0 of 1 up") == 0;
    ok = ok && line_of(text, "  l  ", line, sizeof line) &&
         strcmp(line, "  l  DOWN  180 samples, 12 dropped; 100 requests, 90 replies, 7 "
                      "timeouts, 1 exceptions, 2 bad data, 3 reconnects, 4 polls skipped; 90 "
                      "exchanges, mean 12.3 ms, max 48.1 ms") == 0;
    ok = ok && line_of(text, "blocks not estimated", line, sizeof line) &&
         strcmp(line, "blocks not estimated since start: 5") == 0;
    ok = ok && line_of(text, "modbus server: ", line, sizeof line) &&
         strcmp(line, "modbus server: 1 clients connected; 1 accepted, 0 refused, 0 closed "
                      "idle, 0 closed to make room; 0 bad frames, 0 requests for another unit "
                      "id, 0 answered with an exception") == 0;
    /* states: value +- sd aligned on the point, units */
    ok = ok && line_of(text, "state ", line, sizeof line) &&
         in_order(line, "value +- sd", "unit", NULL);
    ok = ok && line_of(text, "level", line, sizeof line) &&
         strcmp(line, "level   2.0412 +- 0.0021  m") == 0;
    ok = ok && line_of(text, "temp", line, sizeof line) &&
         strcmp(line, "temp   60.125  +- 0.080   degC") == 0;
    /* sensors: columns, the terms configured or "-", w, the status words */
    ok = ok && line_of(text, "sensor ", line, sizeof line) &&
         in_order(line, "unit", "corrected +- sd", "reconciled +- sd", "offset now +- sd",
                  "drift +- sd (/s)",
                  "gain +- sd", "w", "status", NULL);
    ok = ok && line_of(text, "LT1 ", line, sizeof line) &&
         in_order(line, " m ", "2.0412 +- 0.0050", "2.0408 +- 0.0031", "reference", " - ", " - ",
                  "0.98", "ok", NULL);
    ok = ok && line_of(text, "LT2 ", line, sizeof line) &&
         in_order(line, " m ", "2.0398 +- 0.0021", "2.0398 +- 0.0021", "0.0542 +- 0.0024",
                  "1.50e-05 +- 3.00e-06", " - ", "-0.82", "stale, no data, substituted", NULL);
    ok = ok && line_of(text, "TT1 ", line, sizeof line) &&
         in_order(line, " degC ", "60.20", "+- 0.20", "60.125", "+- 0.080", "1.51", "+- 0.59", " - ",
                  "0.0021 +- 0.0096", "4.25", "rejected, faulty, out of range", NULL);
    /* --status's own run: the same table from the same block */
    ok = ok && run_text && strncmp(run_text, "fkfd at ", 8) == 0 &&
         strstr(run_text, "\nLT2 ") && strstr(run_text, "stale, no data");
    if (run_rc != MBS_STATUS_OK)
        printf("    run: %s\n", run_err);
    free(text);
    free(run_text);
    snap_free(snap);
    CHECK(ok);
}

static void test_words(void)
{
    char b[96];
    CHECK(strcmp(mbs_status_block_words(0), "ok") == 0);
    CHECK(strcmp(mbs_status_block_words(1), "degraded") == 0);
    CHECK(strcmp(mbs_status_block_words(2), "forecast only") == 0);
    CHECK(strcmp(mbs_status_block_words(3), "inconsistent") == 0);
    CHECK(strcmp(mbs_status_block_words(4), "not estimated") == 0);
    CHECK(strcmp(mbs_status_block_words(9), "unknown") == 0);
    CHECK(strcmp(mbs_status_sensor_words(0, b, sizeof b), "ok") == 0);
    CHECK(strcmp(mbs_status_sensor_words(31, b, sizeof b),
                 "stale, rejected, faulty, out of range, no data") == 0);
    CHECK(strcmp(mbs_status_sensor_words(8 | 256, b, sizeof b), "out of range, bits 0x100") == 0);
    CHECK(strcmp(mbs_status_sensor_words(2 | 32 | 128, b, sizeof b),
                 "rejected, substituted, bias step") == 0);
    CHECK(strcmp(mbs_status_sensor_words(64, b, sizeof b), "re-admitted") == 0);
    CHECK(strcmp(mbs_status_sensor_words(1 | 32, b, sizeof b), "stale, substituted") == 0);
}

static void test_address(void)
{
    const fkfd_config *cfg = load_plant(0, 1);
    CHECK(cfg);
    char host[64], err[256];
    uint16_t port = 0;
    CHECK(mbs_status_address(cfg, NULL, host, sizeof host, &port, err, sizeof err) == 0);
    CHECK(strcmp(host, "127.0.0.1") == 0 && port == 1502);
    CHECK(mbs_status_address(cfg, "10.1.2.3:502", host, sizeof host, &port, err,
                             sizeof err) == 0);
    CHECK(strcmp(host, "10.1.2.3") == 0 && port == 502);
    CHECK(mbs_status_address(cfg, ":1600", host, sizeof host, &port, err, sizeof err) == 0);
    CHECK(strcmp(host, "127.0.0.1") == 0 && port == 1600);
    CHECK(mbs_status_address(cfg, "plc", host, sizeof host, &port, err, sizeof err) == 0);
    CHECK(strcmp(host, "plc") == 0 && port == 1502);
    CHECK(mbs_status_address(cfg, "h:0", host, sizeof host, &port, err, sizeof err) ==
          MBS_STATUS_BAD_ADDRESS);
    CHECK(strcmp(err, "--status h:0: '0' is not a TCP port (1..65535)") == 0);
    CHECK(mbs_status_address(cfg, "h:70000", host, sizeof host, &port, err, sizeof err) ==
          MBS_STATUS_BAD_ADDRESS);
    CHECK(mbs_status_address(cfg, "h:15x", host, sizeof host, &port, err, sizeof err) ==
          MBS_STATUS_BAD_ADDRESS);
    CHECK(mbs_status_address(cfg, "h:", host, sizeof host, &port, err, sizeof err) ==
          MBS_STATUS_BAD_ADDRESS);

    /* a server on every address is read on loopback; a disabled one not at all */
    cfg = tp_load("states = ( { name = \"x\"; } );\n"
                  "links = ( { name = \"l\"; type = \"tcp\"; } );\n"
                  "sensors = ( { name = \"S\"; link = \"l\"; address = 0; sigma = 1.0;\n"
                  "    measures = { x = 1.0; }; reference = true; } );\n"
                  "modbus_server = { listen = \"0.0.0.0\"; port = 1700; };\n");
    CHECK(cfg);
    CHECK(mbs_status_address(cfg, NULL, host, sizeof host, &port, err, sizeof err) == 0);
    CHECK(strcmp(host, "127.0.0.1") == 0 && port == 1700);
    cfg = tp_load("states = ( { name = \"x\"; } );\n"
                  "links = ( { name = \"l\"; type = \"tcp\"; } );\n"
                  "sensors = ( { name = \"S\"; link = \"l\"; address = 0; sigma = 1.0;\n"
                  "    measures = { x = 1.0; }; reference = true; } );\n"
                  "modbus_server = { enabled = false; };\n");
    CHECK(cfg);
    CHECK(mbs_status_address(cfg, NULL, host, sizeof host, &port, err, sizeof err) ==
          MBS_STATUS_NO_MAP);
    CHECK(strstr(err, "modbus_server.enabled is false"));
    CHECK(mbs_status_address(cfg, "127.0.0.1:1502", host, sizeof host, &port, err,
                             sizeof err) == 0);
}

/* The error of a read of cfg's map from 127.0.0.1:port, "" if it read. */
static const char *read_error(const fkfd_config *cfg, int port, double timeout)
{
    static char err[512];
    regmap map;
    err[0] = '\0';
    if (regmap_build(&map, cfg, err, sizeof err) != 0)
        return err;
    if (mbs_status_read(cfg, &map, "127.0.0.1", (uint16_t)port, timeout, &st, err,
                        sizeof err) == 0)
        err[0] = '\0';
    regmap_free(&map);
    return err;
}

static int expect(const char *got, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

static int expect(const char *got, const char *fmt, ...)
{
    char want[512];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(want, sizeof want, fmt, ap);
    va_end(ap);
    if (strcmp(got, want) == 0)
        return 1;
    printf("    got:  %s\n    want: %s\n", got, want);
    return 0;
}

static void test_refused(void)
{
    const fkfd_config *cfg = load_plant(0, 1);
    CHECK(cfg);
    /* bound, never listening: every connect to it is refused */
    int fd = socket(AF_INET, SOCK_STREAM, 0);
    struct sockaddr_in sa = {.sin_family = AF_INET};
    sa.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    socklen_t len = sizeof sa;
    CHECK(fd >= 0);
    int ok = bind(fd, (struct sockaddr *)&sa, sizeof sa) == 0 &&
             getsockname(fd, (struct sockaddr *)&sa, &len) == 0;
    int port = ntohs(sa.sin_port);
    ok = ok && expect(read_error(cfg, port, 2.0), "127.0.0.1:%d: connection refused", port);
    close(fd);
    CHECK(ok);
}

static void test_busy_before_the_first_block(void)
{
    const fkfd_config *cfg = load_plant(0, 1);
    CHECK(cfg);
    served sv;
    CHECK(serve(&sv, cfg, NULL) == 0);
    int port = mbs_port(sv.srv);
    int ok = expect(read_error(cfg, port, 2.0),
                    "127.0.0.1:%d: exception 6 (server busy: no block estimated yet)", port);
    unserve(&sv);
    CHECK(ok);
}

static void test_map_of_another_size(void)
{
    /* the server has a fourth sensor; the reader's configuration has not */
    const fkfd_config *cfg = load_plant(1, 1);
    CHECK(cfg);
    fkfd_snapshot *snap = snap_alloc(cfg->n_states, cfg->n_sensors);
    CHECK(snap);
    served sv;
    if (serve(&sv, cfg, snap) != 0) {
        snap_free(snap);
        CHECK(!"server started");
    }
    const uint32_t server_regs = sv.map.n_regs;
    const int port = mbs_port(sv.srv);
    cfg = load_plant(0, 1);
    int ok = cfg != NULL;
    ok = ok && expect(read_error(cfg, port, 2.0),
                      "127.0.0.1:%d: the map has %u registers (2 states, 4 sensors, 1 links), "
                      "this configuration gives %u (2 states, 3 sensors, 1 links): a different "
                      "configuration?",
                      port, (unsigned)server_regs, (unsigned)(server_regs - REGMAP_SENSOR_REGS));
    unserve(&sv);
    snap_free(snap);
    CHECK(ok);
}

static void test_another_unit_id_gets_no_reply(void)
{
    const fkfd_config *cfg = load_plant(0, 1);
    CHECK(cfg);
    fkfd_snapshot *snap = snap_alloc(cfg->n_states, cfg->n_sensors);
    CHECK(snap);
    served sv;
    if (serve(&sv, cfg, snap) != 0) {
        snap_free(snap);
        CHECK(!"server started");
    }
    const int port = mbs_port(sv.srv);
    cfg = load_plant(0, 9);
    int ok = cfg && expect(read_error(cfg, port, 0.3),
                           "127.0.0.1:%d: no reply within 0.3 s (is unit id 9 the server's?)",
                           port);
    unserve(&sv);
    snap_free(snap);
    CHECK(ok);
}

/* A fake of cfg's map with edit applied; the read's error ("" if none). */
static const char *fake_read(const fkfd_config *cfg, void (*edit)(fake *), int bump)
{
    static fake f;
    static char err[512];
    regmap map;
    fkfd_snapshot *snap = snap_alloc(cfg->n_states, cfg->n_sensors);
    snprintf(err, sizeof err, "test setup failed");
    if (!snap)
        return err;
    if (regmap_build(&map, cfg, err, sizeof err) != 0) {
        snap_free(snap);
        return err;
    }
    fill(snap);
    if (fake_init(&f, &map, snap) == 0) {
        f.bump_requests = bump;
        if (edit)
            edit(&f);
        if (fake_start(&f) == 0) {
            char e[512];
            if (mbs_status_read(cfg, &map, "127.0.0.1", (uint16_t)f.port, 2.0, &st, e,
                                sizeof e) == 0)
                e[0] = '\0';
            fake_stop(&f);
            snprintf(err, sizeof err, "%s", e);
        } else
            close(f.listen_fd);
    }
    regmap_free(&map);
    snap_free(snap);
    return err;
}

/* the message after "127.0.0.1:PORT: " (the fake's port is its own) */
static const char *after_peer(const char *e)
{
    const char *p = strstr(e, ": ");
    return p ? p + 2 : e;
}

static void bad_magic(fake *f)
{
    f->regs[0] = 0x1234;
}

static void bad_version(fake *f)
{
    f->regs[1] = 1;
}

static void test_fake_servers(void)
{
    const fkfd_config *cfg = load_plant(0, 1);
    CHECK(cfg);
    const char *e = fake_read(cfg, bad_magic, 0);
    CHECK(strncmp(e, "127.0.0.1:", 10) == 0);
    CHECK(expect(after_peer(e), "not an fkfd map (magic 0x1234, expected 0x464B)"));
    e = fake_read(cfg, bad_version, 0);
    CHECK(expect(after_peer(e), "map version 1, expected 4"));
    /* a block published after every reply: header and trailer never agree */
    e = fake_read(cfg, NULL, 1000);
    CHECK(expect(after_peer(e),
                 "no consistent block in 5 reads of the map: a block was published during "
                 "each (the last: header block 1242, trailer block 1243)"));
    /* one published during the first read only: the second read is one block */
    e = fake_read(cfg, NULL, 1);
    CHECK(expect(e, "%s", ""));
    CHECK(st.reads == 2 && st.block == 1235 && st.trailer_block == 1235);
    CHECK(st.sensors[2].gain == (float)0.0021);
}

/* A block the core refused: the status says so, with the core's reason,
 * and the count. */
/* Common factors: their registers at the end of the map (before the
 * trailer), read back and printed after the states. */
static void test_common_factors(void)
{
    const fkfd_config *cfg = tp_load(
        "states = ( { name = \"P\"; unit = \"bar\"; }, { name = \"T\"; } );\n"
        "links = ( { name = \"l\"; type = \"tcp\"; } );\n"
        "sensors = (\n"
        "  { name = \"REF\"; link = \"l\"; address = 0; sigma = 0.01; measures = { P = 1.0; };\n"
        "    reference = true; },\n"
        "  { name = \"PT1\"; unit = \"bar\"; link = \"l\"; address = 2; sigma = 0.01;\n"
        "    measures = { P = 1.0; }; }\n"
        ");\n"
        "common = ( { name = \"leg\"; sensors = [\"PT1\"]; sigma = 0.5; unit = \"bar\"; },\n"
        "           { name = \"k\"; sensors = [\"PT1\"]; times = \"T\"; sigma = 0.01; } );\n"
        "modbus_server = { listen = \"127.0.0.1\"; };\n");
    CHECK(cfg);
    regmap map;
    char err[512] = "";
    CHECK(regmap_build(&map, cfg, err, sizeof err) == 0);
    const rm_entry *last = &map.entries[map.n_entries - 1];
    const rm_entry *leg = &map.entries[map.n_entries - 5], *k_sd = &map.entries[map.n_entries - 2];
    CHECK(strcmp(last->name, "trailer.block") == 0 && strcmp(leg->name, "common.leg") == 0 &&
          strcmp(k_sd->name, "common.k.sd") == 0 && strcmp(leg->unit, "bar") == 0);
    CHECK(map.n_regs == regmap_size(2, 2, 1) + 2 * REGMAP_COMMON_REGS);
    CHECK(leg->address + 4 * 2 == last->address);
    regmap_free(&map);

    fkfd_snapshot *snap = snap_alloc(cfg->n_states, cfg->n_sensors);
    CHECK(snap);
    snap->block = 7;
    snap->n_links = 1;
    snap->n_common = 2;
    snap->common[0] = 0.375;
    snap->common_sd[0] = 0.0625;
    snap->common[1] = 0.5;
    snap->common_sd[1] = 0.25;
    snap->sensors[1].bias = 0.375;
    snap->sensors[1].bias_sd = 0.0625;
    served sv;
    if (serve(&sv, cfg, snap) != 0) {
        snap_free(snap);
        CHECK(!"server started");
        return;
    }
    int rc = mbs_status_read(cfg, &sv.map, "127.0.0.1", (uint16_t)mbs_port(sv.srv), 2.0, &st,
                             err, sizeof err);
    unserve(&sv);
    snap_free(snap);
    if (rc)
        printf("    %s\n", err);
    CHECK(rc == 0);
    CHECK(st.common[0] == 0.375 && st.common_sd[0] == 0.0625 && st.common[1] == 0.5 &&
          st.common_sd[1] == 0.25);
    char *text = NULL, line[256];
    size_t len = 0;
    FILE *out = open_memstream(&text, &len);
    CHECK(out);
    mbs_status_print(cfg, &st, 0, out);
    fclose(out);
    int ok = line_of(text, "common factor", line, sizeof line) &&
             in_order(line, "common factor", "value +- sd", "unit", NULL) &&
             line_of(text, "leg ", line, sizeof line) && in_order(line, "0.375", "bar", NULL) &&
             line_of(text, "k ", line, sizeof line) && in_order(line, "0.5", NULL) &&
             line_of(text, "PT1", line, sizeof line) && in_order(line, "0.375", NULL);
    if (!ok)
        printf("%s", text);
    free(text);
    CHECK(ok);
}

static void test_prints_a_block_not_estimated(void)
{
    const fkfd_config *cfg = load_plant(0, 1);
    CHECK(cfg);
    memset(&st, 0, sizeof st);
    snprintf(st.peer, sizeof st.peer, "127.0.0.1:1502");
    st.status = SNAP_STATUS_FAILED;
    st.error = 6;
    st.block_errors = 42;
    st.srv_clients = 2;
    st.srv_accepted = 9;
    st.srv_refused = 1;
    st.srv_timed_out = 3;
    st.srv_evicted = 4;
    st.srv_bad_frames = 5;
    st.srv_wrong_unit = 6;
    st.srv_exceptions = 7;
    char *text = NULL;
    size_t len = 0;
    FILE *out = open_memstream(&text, &len);
    CHECK(out);
    mbs_status_print(cfg, &st, 0, out);
    fclose(out);
    char line[256];
    int ok = line_of(text, "status: ", line, sizeof line) &&
             in_order(line, "status: not estimated (the core refused the block: result would "
                      "not be finite; block not applied); rows used 0", NULL);
    ok = ok && line_of(text, "blocks not estimated", line, sizeof line) &&
         strcmp(line, "blocks not estimated since start: 42") == 0;
    ok = ok && line_of(text, "modbus server: ", line, sizeof line) &&
         strcmp(line, "modbus server: 2 clients connected; 9 accepted, 1 refused, 3 closed "
                      "idle, 4 closed to make room; 5 bad frames, 6 requests for another unit "
                      "id, 7 answered with an exception") == 0;
    if (!ok)
        printf("%s", text);
    free(text);
    CHECK(ok);
}

int main(void)
{
    UNIT_RUN(test_reads_and_prints_a_block);
    UNIT_RUN(test_words);
    UNIT_RUN(test_prints_a_block_not_estimated);
    UNIT_RUN(test_common_factors);
    UNIT_RUN(test_address);
    UNIT_RUN(test_refused);
    UNIT_RUN(test_busy_before_the_first_block);
    UNIT_RUN(test_map_of_another_size);
    UNIT_RUN(test_another_unit_id_gets_no_reply);
    UNIT_RUN(test_fake_servers);
    return unit_summary("test_status");
}
