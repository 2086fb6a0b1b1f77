/*
 * test_modbus_poll.c - the real Modbus driver against real servers inside
 * this process: a libmodbus TCP server on an ephemeral 127.0.0.1 port
 * (which can go silent, slow, away and back) and a libmodbus RTU server
 * on a pseudo-terminal.  Every wait is bounded; a driver thread that does
 * not end in time fails the run rather than hanging it.
 */
#include "drvsink.h"
#include "unit.h"

#include "modbus/modbus_poll.h"
#include "modbus/modbus_report.h"
#include "testplant.h"
#include "words.h"

#include <arpa/inet.h>
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <netinet/in.h>
#include <poll.h>
#include <pthread.h>
#include <signal.h>
#include <stdarg.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/prctl.h>
#include <sys/resource.h>
#include <sys/select.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

static uint32_t sink_count(uint32_t sensor)
{
    uint32_t c = 0;
    pthread_mutex_lock(&ds_sink.lock);
    for (uint32_t i = 0; i < ds_sink.n; i++) c += ds_sink.s[i].sensor == sensor;
    pthread_mutex_unlock(&ds_sink.lock);
    return c;
}

/* ---- a Modbus TCP server thread ---- */

enum srv_mode { SRV_NORMAL, SRV_SILENT, SRV_SLOW, SRV_DOWN };

#define SRV_CLIENTS 4

typedef struct tcp_server {
    uint16_t port;
    _Atomic int mode;
    atomic_int stop;
    _Atomic int accepted;
    int slow_ms;
    _Atomic int latency_ms; /* before every reply, as a real device takes */
    _Atomic int late_ms;    /* before the next reply only, instead */
    /* the last request's arrival and the moment before its reply is
     * written (CLOCK_MONOTONIC): the driver sent the request before the one
     * and read the reply after the other */
    _Atomic int64_t got_ns, sent_ns;
    pthread_t th;
    pthread_mutex_t lock; /* the mapping */
    modbus_mapping_t *map;
} tcp_server;

static int listen_on(uint16_t port, uint16_t *bound)
{
    int fd = socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
    if (fd < 0) return -1;
    int one = 1;
    setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
    struct sockaddr_in a = {.sin_family = AF_INET, .sin_port = htons(port)};
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (bind(fd, (struct sockaddr *)&a, sizeof a) < 0 || listen(fd, 4) < 0) {
        close(fd);
        return -1;
    }
    socklen_t len = sizeof a;
    getsockname(fd, (struct sockaddr *)&a, &len);
    if (bound) *bound = ntohs(a.sin_port);
    return fd;
}

static void *tcp_server_main(void *p)
{
    tcp_server *sv = p;
    modbus_t *ctx = modbus_new_tcp("127.0.0.1", sv->port);
    int lfd = -1, cfd[SRV_CLIENTS];
    uint8_t q[MODBUS_TCP_MAX_ADU_LENGTH];
    for (int i = 0; i < SRV_CLIENTS; i++) cfd[i] = -1;
    modbus_set_indication_timeout(ctx, 0, 200000);
    modbus_set_byte_timeout(ctx, 0, 50000);

    while (!atomic_load(&sv->stop)) {
        int mode = atomic_load(&sv->mode);
        if (mode == SRV_DOWN) {
            if (lfd >= 0) close(lfd);
            lfd = -1;
            for (int i = 0; i < SRV_CLIENTS; i++)
                if (cfd[i] >= 0) close(cfd[i]), cfd[i] = -1;
            ds_sleep_ms(5);
            continue;
        }
        if (lfd < 0 && (lfd = listen_on(sv->port, NULL)) < 0) {
            ds_sleep_ms(5);
            continue;
        }
        struct pollfd pf[1 + SRV_CLIENTS];
        pf[0] = (struct pollfd){.fd = lfd, .events = POLLIN};
        for (int i = 0; i < SRV_CLIENTS; i++) pf[1 + i] = (struct pollfd){cfd[i], POLLIN, 0};
        if (poll(pf, 1 + SRV_CLIENTS, 10) <= 0) continue;
        if (pf[0].revents & POLLIN) {
            int fd = accept4(lfd, NULL, NULL, SOCK_CLOEXEC);
            int slot = -1;
            for (int i = 0; i < SRV_CLIENTS; i++)
                if (cfd[i] < 0) slot = i;
            if (fd >= 0 && slot >= 0) {
                cfd[slot] = fd;
                atomic_fetch_add(&sv->accepted, 1);
            } else if (fd >= 0) {
                close(fd);
            }
        }
        for (int i = 0; i < SRV_CLIENTS; i++) {
            if (cfd[i] < 0 || !(pf[1 + i].revents & (POLLIN | POLLHUP | POLLERR))) continue;
            modbus_set_socket(ctx, cfd[i]);
            int rc = modbus_receive(ctx, q);
            if (rc < 0) {
                close(cfd[i]);
                cfd[i] = -1;
                continue;
            }
            if (rc == 0 || mode == SRV_SILENT) continue;
            atomic_store(&sv->got_ns, ds_mono_ns());
            if (mode == SRV_SLOW) ds_sleep_ms(sv->slow_ms);
            int late = atomic_exchange(&sv->late_ms, 0);
            ds_sleep_ms(late ? late : atomic_load(&sv->latency_ms));
            pthread_mutex_lock(&sv->lock);
            atomic_store(&sv->sent_ns, ds_mono_ns());
            modbus_reply(ctx, q, rc, sv->map);
            pthread_mutex_unlock(&sv->lock);
        }
    }
    if (lfd >= 0) close(lfd);
    for (int i = 0; i < SRV_CLIENTS; i++)
        if (cfd[i] >= 0) close(cfd[i]);
    modbus_free(ctx); /* does not close the socket it was lent */
    return NULL;
}

/* holding registers 100..109, input registers 200..203; all else is an
 * illegal address */
static int tcp_server_start(tcp_server *sv)
{
    memset(sv, 0, sizeof *sv);
    pthread_mutex_init(&sv->lock, NULL);
    sv->map = modbus_mapping_new_start_address(0, 0, 0, 0, 100, 10, 200, 4);
    if (!sv->map) return -1;
    int fd = listen_on(0, &sv->port);
    if (fd < 0) return -1;
    close(fd); /* the thread listens again on the same port */
    return pthread_create(&sv->th, NULL, tcp_server_main, sv) == 0 ? 0 : -1;
}

static void tcp_server_stop(tcp_server *sv)
{
    atomic_store(&sv->stop, 1);
    pthread_join(sv->th, NULL);
    modbus_mapping_free(sv->map);
    pthread_mutex_destroy(&sv->lock);
}

/* The same server in a child process, with a descriptor table of its own
 * (the test may fill this one); mode, stop and accepted are shared.  Fork
 * it before the test starts threads.  NULL on error. */
static tcp_server *tcp_server_fork(pid_t *pid, void (*fill)(tcp_server *))
{
    tcp_server *sv =
        mmap(NULL, sizeof *sv, PROT_READ | PROT_WRITE, MAP_SHARED | MAP_ANONYMOUS, -1, 0);
    if (sv == MAP_FAILED) return NULL;
    memset(sv, 0, sizeof *sv);
    pthread_mutex_init(&sv->lock, NULL); /* the child's alone */
    sv->map = modbus_mapping_new_start_address(0, 0, 0, 0, 100, 10, 200, 4);
    int fd = sv->map ? listen_on(0, &sv->port) : -1;
    if (fd < 0) return NULL;
    close(fd);
    fill(sv);
    fflush(NULL);
    if ((*pid = fork()) == 0) {
        prctl(PR_SET_PDEATHSIG, SIGKILL); /* a test that dies takes it along */
        tcp_server_main(sv);
        _exit(0);
    }
    return *pid > 0 ? sv : NULL;
}

static void tcp_server_reap(tcp_server *sv, pid_t pid)
{
    atomic_store(&sv->stop, 1);
    int st = 0;
    for (int i = 0; i < 300 && waitpid(pid, &st, WNOHANG) == 0; i++) ds_sleep_ms(10);
    if (waitpid(pid, &st, WNOHANG) == 0) {
        kill(pid, SIGKILL);
        waitpid(pid, &st, 0);
    }
    modbus_mapping_free(sv->map);
    munmap(sv, sizeof *sv);
}

/* ---- the driver on its thread ---- */

typedef struct drv_thread {
    const fkfd_bus *bus;
    void *inst;
    atomic_int stop;
    pthread_t th;
    link_stats final; /* as run() left them */
    uint64_t skipped;
} drv_thread;

static void *drv_main(void *p)
{
    drv_thread *d = p;
    d->bus->run(d->inst, &d->stop);
    return NULL;
}

/* The link's driver, made as the daemon makes it (tp_link_init), and
 * then (drv_go) on its own thread.  The configuration must stay as it is
 * until drv_stop. */
static int drv_init(drv_thread *d, const fkfd_config *cfg, uint32_t link)
{
    char err[256];
    fkfd_sink s = {.add_sample = ds_add, .ctx = NULL};
    memset(d, 0, sizeof *d);
    d->bus = tp_bus(cfg, link);
    if (d->bus != &bus_modbus) {
        printf("    link %u is not a Modbus link\n", (unsigned)link);
        return -1;
    }
    d->inst = tp_link_init(cfg, link, s, err, sizeof err);
    if (!d->inst) {
        printf("    init: %s\n", err);
        return -1;
    }
    return 0;
}

static int drv_go(drv_thread *d)
{
    return pthread_create(&d->th, NULL, drv_main, d) == 0 ? 0 : -1;
}

static int drv_start(drv_thread *d, const fkfd_config *cfg, uint32_t link)
{
    return drv_init(d, cfg, link) == 0 ? drv_go(d) : -1;
}

/* Stop the driver as the daemon does (the flag, then the bus's wake);
 * returns how long run() took to return, in seconds.  A driver that takes
 * more than 3 s ends the whole test run: better a failure than a hang. */
static double drv_stop(drv_thread *d)
{
    int64_t t0 = ds_mono_ns();
    atomic_store(&d->stop, 1);
    if (d->bus->wake) d->bus->wake(d->inst);
    struct timespec dl;
    clock_gettime(CLOCK_REALTIME, &dl);
    dl.tv_sec += 3;
    if (pthread_timedjoin_np(d->th, NULL, &dl) != 0) {
        printf("    driver did not stop within 3 s\n");
        fflush(stdout);
        _exit(2);
    }
    double took = (double)(ds_mono_ns() - t0) / 1e9;
    d->bus->counters(d->inst, &d->final);
    d->skipped = d->final.skipped;
    d->bus->fini(d->inst);
    return took;
}

static link_stats counters(drv_thread *d)
{
    link_stats c;
    d->bus->counters(d->inst, &c);
    return c;
}

/* wait for cond (an expression) at most ms milliseconds */
#define WAIT_FOR(cond, ms)                                                                         \
    do {                                                                                           \
        int64_t until_ = ds_mono_ns() + (int64_t)(ms) * 1000000LL;                                 \
        while (!(cond) && ds_mono_ns() < until_) ds_sleep_ms(5);                                   \
    } while (0)

/* ---- configurations ---- */

/* A plant written as configuration text and read by the real parser
 * (testplant.h): one state, the links and sensors added in order, then
 * load_plant().  A link or sensor's number is its index in the
 * configuration (the sample's sensor). */
typedef struct plan_link {
    int rtu;
    char device[64];
    uint16_t port;
    uint8_t unit;
    uint32_t baud;
    double period, timeout, reconnect_max;
    double latency; /* written only if not 0 */
} plan_link;

typedef struct plan_sensor {
    uint32_t link;
    int unit; /* -1: the link's */
    uint8_t fc;
    uint16_t addr;
    enum mb_reg_type type;
    enum word_order order;
    double scale, offset;
} plan_sensor;

static struct {
    uint32_t n_links, n_sensors;
    plan_link l[4];
    plan_sensor s[8];
} plant;

static void new_plant(void)
{
    memset(&plant, 0, sizeof plant);
}

static uint32_t add_link(uint16_t port, double period, double timeout, double reconnect_max)
{
    if (plant.n_links == 4) abort(); /* the test's own bug, not input */
    plant.l[plant.n_links] = (plan_link){.port = port, .unit = 1, .period = period,
                                         .timeout = timeout, .reconnect_max = reconnect_max};
    return plant.n_links++;
}

static uint32_t add_rtu_link(const char *device, uint32_t baud, uint8_t unit, double period,
                             double timeout, double reconnect_max)
{
    uint32_t i = add_link(0, period, timeout, reconnect_max);
    plant.l[i].rtu = 1;
    plant.l[i].baud = baud;
    plant.l[i].unit = unit;
    snprintf(plant.l[i].device, sizeof plant.l[i].device, "%s", device);
    return i;
}

static uint32_t add_sensor(uint32_t link, uint8_t fc, uint16_t addr, enum mb_reg_type type,
                           enum word_order order, double scale, double offset)
{
    if (plant.n_sensors == 8) abort();
    plant.s[plant.n_sensors] =
        (plan_sensor){link, -1, fc, addr, type, order, scale, offset};
    return plant.n_sensors++;
}

/* The plant as parsed; NULL (and the parser's message printed) if the
 * text does not load.  Every link has max_gap 4; every sensor sigma 1 and
 * is a reference. */
static fkfd_config *load_plant(void)
{
    tp_begin();
    tp_put("states = ( { name = \"x\"; } );\nlinks = (\n");
    for (uint32_t i = 0; i < plant.n_links; i++) {
        const plan_link *l = &plant.l[i];
        tp_put("  { name = \"test%u\"; ", (unsigned)i);
        if (l->rtu)
            tp_put("type = \"rtu\"; device = \"%s\"; baud = %u; parity = \"N\";\n"
                   "    data_bits = 8; stop_bits = 1;", l->device, (unsigned)l->baud);
        else
            tp_put("type = \"tcp\"; host = \"127.0.0.1\"; port = %u;", (unsigned)l->port);
        if (l->latency != 0) tp_put(" latency = %.17g;", l->latency);
        tp_put(" unit_id = %u;\n    poll_period = %.17g; timeout = %.17g; reconnect_max = %.17g;"
               " max_gap = 4; }%s\n",
               (unsigned)l->unit, l->period, l->timeout, l->reconnect_max,
               i + 1 < plant.n_links ? "," : "");
    }
    tp_put(");\nsensors = (\n");
    for (uint32_t i = 0; i < plant.n_sensors; i++) {
        const plan_sensor *s = &plant.s[i];
        tp_put("  { name = \"s%u\"; link = \"test%u\"; ", (unsigned)i, (unsigned)s->link);
        if (s->unit >= 0) tp_put("unit_id = %d; ", s->unit);
        tp_put("function = %u; address = %u; type = \"%s\";\n"
               "    word_order = \"%s\"; scale = %.17g; offset = %.17g; sigma = 1.0;\n"
               "    measures = { x = 1.0; }; reference = true; }%s\n",
               (unsigned)s->fc, (unsigned)s->addr, mb_reg_type_name(s->type),
               word_order_name(s->order), s->scale, s->offset, i + 1 < plant.n_sensors ? "," : "");
    }
    tp_put(");\n");
    return tp_end();
}

/* the values served in the standard mapping */
static void fill_map(tcp_server *sv)
{
    pthread_mutex_lock(&sv->lock);
    uint16_t *h = sv->map->tab_registers, *in = sv->map->tab_input_registers;
    words_put_f32(h + 0, -2.5f, WORD_ABCD);      /* 100,101 */
    h[2] = (uint16_t)(int16_t)-123;             /* 102 */
    words_put_u32(h + 4, 70000u, WORD_CDAB);     /* 104,105 */
    in[0] = 5000;                               /* 200 */
    pthread_mutex_unlock(&sv->lock);
}

/* ---- tests ---- */

static void test_samples_values_and_period(void)
{
    tcp_server sv;
    CHECK(tcp_server_start(&sv) == 0);
    fill_map(&sv);
    new_plant();
    uint32_t other = add_link(1, 1, 1, 1); /* never started */
    uint32_t link = add_link(sv.port, 0.05, 0.5, 1);
    uint32_t s_other = add_sensor(other, 3, 103, MB_UINT16, WORD_ABCD, 1, 0);
    uint32_t s_f = add_sensor(link, 3, 100, MB_FLOAT32, WORD_ABCD, 1, 0);
    uint32_t s_i = add_sensor(link, 3, 102, MB_INT16, WORD_ABCD, 0.1, 0);
    uint32_t s_u = add_sensor(link, 3, 104, MB_UINT32, WORD_CDAB, 0.001, -10);
    uint32_t s_in = add_sensor(link, 4, 200, MB_UINT16, WORD_ABCD, 0.01, 1);
    fkfd_config *c = load_plant();
    CHECK(c);
    ds_reset(0);

    drv_thread d;
    int64_t t_start = ds_mono_ns();
    CHECK(drv_start(&d, c, link) == 0);
    WAIT_FOR(sink_count(s_in) >= 12, 3000);
    link_stats mid = counters(&d);
    double took = drv_stop(&d);
    int64_t t_end = ds_mono_ns();
    tcp_server_stop(&sv);

    CHECK(mid.connected == 1);
    CHECK(took < 0.2);
    CHECK(sink_count(s_other) == 0);
    uint32_t nf = sink_count(s_f);
    CHECK(nf >= 12);
    CHECK(sink_count(s_i) == nf && sink_count(s_u) == nf);
    /* two reads per cycle: holding 100..105 and input 200 */
    const link_stats *k = &d.final;
    CHECK(k->requests == k->responses && k->requests == nf + sink_count(s_in));
    CHECK(k->timeouts == 0 && k->exceptions == 0 && k->bad_data == 0);
    CHECK(k->reconnects == 0 && k->dropped == 0 && k->connected == 0);

    int64_t prev[CFG_MAX_SENSORS] = {0}, first = 0, last = 0;
    uint32_t cycles = 0;
    for (uint32_t i = 0; i < ds_sink.n; i++) {
        const fkfd_sample *s = &ds_sink.s[i];
        CHECK(s->t_ns >= t_start && s->t_ns <= t_end);
        CHECK(s->t_ns >= prev[s->sensor]);
        prev[s->sensor] = s->t_ns;
        if (s->sensor == s_f) {
            CHECK(s->value == -2.5);
            if (cycles == 0) first = s->t_ns;
            if (cycles > 0) {
                double dt = (double)(s->t_ns - last) / 1e9;
                CHECK(dt > 0.01 && dt < 0.2);
            }
            last = s->t_ns;
            cycles++;
        } else if (s->sensor == s_i) {
            CHECK_CLOSE(s->value, -12.3, 1e-12);
        } else if (s->sensor == s_u) {
            CHECK_CLOSE(s->value, 60.0, 1e-12);
        } else if (s->sensor == s_in) {
            CHECK_CLOSE(s->value, 51.0, 1e-12);
        } else {
            CHECK(!"a sample for a sensor that is not on this link");
        }
    }
    /* on the absolute schedule, cycles (polled or skipped) are exactly one
     * period apart: no drift, whatever each read took */
    CHECK(d.final.samples == ds_sink.n);
    double span = (double)(last - first) / 1e9;
    CHECK(fabs(span - (double)(cycles - 1 + d.skipped) * 0.05) < 0.02);
}

/* A sample's stamp is the middle of its exchange, less the link's
 * latency; the exchange is counted with its time.  The server answers one
 * request (a poll period far longer than the test) after a known delay;
 * the driver sent the request before the server had it and read the reply
 * after the server sent it, so the stamp's exchange [t - x/2, t + x/2]
 * (x: the exchange time the link counted) must enclose the server's
 * [got, sent], whatever the machine's speed.  A stamp at the reply's
 * arrival puts that window's start a half delay after the server had the
 * request. */
static void stamp_case(double latency)
{
    const int delay_ms = 120;
    tcp_server sv;
    CHECK(tcp_server_start(&sv) == 0);
    fill_map(&sv);
    atomic_store(&sv.latency_ms, delay_ms);
    /* listening before the driver's first connect: the next one would
     * come a poll period later */
    int up = 0;
    for (int i = 0; i < 300 && !up; i++) {
        int fd = socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
        struct sockaddr_in a = {.sin_family = AF_INET, .sin_port = htons(sv.port)};
        a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
        up = fd >= 0 && connect(fd, (struct sockaddr *)&a, sizeof a) == 0;
        if (fd >= 0) close(fd);
        if (!up) ds_sleep_ms(10);
    }
    CHECK(up);
    new_plant();
    uint32_t link = add_link(sv.port, 100, 5, 100);
    plant.l[link].latency = latency;
    uint32_t s_f = add_sensor(link, 3, 100, MB_FLOAT32, WORD_ABCD, 1, 0);
    fkfd_config *c = load_plant();
    CHECK(c);
    ds_reset(0);

    drv_thread d;
    CHECK(drv_start(&d, c, link) == 0);
    WAIT_FOR(sink_count(s_f) >= 1, 5000);
    link_stats k = counters(&d);
    drv_stop(&d);
    int64_t got = atomic_load(&sv.got_ns), sent = atomic_load(&sv.sent_ns);
    tcp_server_stop(&sv);

    CHECK(sink_count(s_f) == 1);
    CHECK(k.exchanges == 1 && k.responses == 1);
    if (sink_count(s_f) != 1) return;
    CHECK(k.exchange_sum_ns == k.exchange_max_ns);
    int64_t x = (int64_t)k.exchange_sum_ns;
    CHECK(x >= (int64_t)delay_ms * 1000000 && sent - got >= (int64_t)delay_ms * 1000000);
    int64_t t = ds_sink.s[0].t_ns + (int64_t)(latency * 1e9); /* the latency taken off */
    /* 1 ns: x / 2 rounded down */
    if (!(t - x / 2 <= got && t + x / 2 + 1 >= sent))
        printf("    latency %g s: stamp %+.3f ms, exchange %.3f ms from the server's "
               "request arrival (%.3f ms to its reply)\n",
               latency, (double)(t - got) / 1e6, (double)x / 1e6, (double)(sent - got) / 1e6);
    CHECK(t - x / 2 <= got);
    CHECK(t + x / 2 + 1 >= sent);
}

static void test_stamp_middle_of_exchange(void)
{
    stamp_case(0);
    stamp_case(0.04);
    stamp_case(-0.25);
}

static void test_silent_server_times_out(void)
{
    tcp_server sv;
    CHECK(tcp_server_start(&sv) == 0);
    fill_map(&sv);
    atomic_store(&sv.mode, SRV_SILENT);
    new_plant();
    uint32_t link = add_link(sv.port, 0.05, 0.1, 0.2);
    add_sensor(link, 3, 100, MB_FLOAT32, WORD_ABCD, 1, 0);
    add_sensor(link, 4, 200, MB_UINT16, WORD_ABCD, 1, 0);
    fkfd_config *c = load_plant();
    CHECK(c);
    ds_reset(0);

    drv_thread d;
    CHECK(drv_start(&d, c, link) == 0);
    /* three timeouts in a row on TCP: the connection is given up and made
     * again (the server accepts the new one) */
    WAIT_FOR(counters(&d).reconnects >= 1, 3000);
    link_stats k = counters(&d);
    double took = drv_stop(&d);
    int accepted = atomic_load(&sv.accepted);
    tcp_server_stop(&sv);

    CHECK(k.timeouts >= MB_TCP_TIMEOUTS_RECONNECT);
    CHECK(k.reconnects >= 1 && accepted >= 2);
    CHECK(k.responses == 0 && k.samples == 0 && ds_sink.n == 0);
    /* one timeout per cycle, not one per request: the second read of a
     * silent unit is not even sent (one request may be in flight) */
    CHECK(k.requests == k.timeouts || k.requests == k.timeouts + 1);
    CHECK(took < 0.3);
}

static void test_server_gone_and_back(void)
{
    tcp_server sv;
    CHECK(tcp_server_start(&sv) == 0);
    fill_map(&sv);
    new_plant();
    uint32_t link = add_link(sv.port, 0.05, 0.2, 0.2);
    uint32_t s = add_sensor(link, 3, 100, MB_FLOAT32, WORD_ABCD, 1, 0);
    fkfd_config *c = load_plant();
    CHECK(c);
    ds_reset(0);

    drv_thread d;
    CHECK(drv_start(&d, c, link) == 0);
    WAIT_FOR(sink_count(s) >= 5, 3000);
    CHECK(sink_count(s) >= 5);
    CHECK(counters(&d).connected == 1);

    atomic_store(&sv.mode, SRV_DOWN);
    WAIT_FOR(counters(&d).connected == 0, 3000);
    link_stats down = counters(&d);
    ds_sleep_ms(400); /* several refused reconnects, with backoff */
    uint32_t during = sink_count(s);
    link_stats later = counters(&d);

    atomic_store(&sv.mode, SRV_NORMAL);
    WAIT_FOR(sink_count(s) >= during + 5, 3000);
    link_stats back = counters(&d);
    drv_stop(&d);
    tcp_server_stop(&sv);

    CHECK(down.connected == 0);
    CHECK(later.samples == down.samples); /* nothing while it was away */
    CHECK(later.reconnects == 0);
    CHECK(sink_count(s) >= during + 5);
    CHECK(back.connected == 1 && back.reconnects == 1);
}

static void test_exception_counted(void)
{
    tcp_server sv;
    CHECK(tcp_server_start(&sv) == 0);
    fill_map(&sv);
    new_plant();
    uint32_t link = add_link(sv.port, 0.05, 0.5, 1);
    uint32_t good = add_sensor(link, 3, 100, MB_FLOAT32, WORD_ABCD, 1, 0);
    uint32_t bad = add_sensor(link, 3, 150, MB_UINT16, WORD_ABCD, 1, 0); /* not mapped */
    fkfd_config *c = load_plant();
    CHECK(c);
    ds_reset(0);

    drv_thread d;
    CHECK(ds_log_begin() == 0);
    CHECK(drv_start(&d, c, link) == 0);
    WAIT_FOR(counters(&d).exceptions >= 5, 3000);
    link_stats k = counters(&d);
    drv_stop(&d);
    const char *log = ds_log_end();
    tcp_server_stop(&sv);

    CHECK(k.exceptions >= 5);
    /* in the journal once, in full: a minute passes before the counts */
    CHECK(ds_count(log, "modbus test0: unit 1 function 3 address 150 (1 register): "
                        "exception 2 (Illegal data address)\n") == 1);
    CHECK(k.timeouts == 0 && k.bad_data == 0 && k.reconnects == 0 && k.connected == 1);
    CHECK(sink_count(bad) == 0);
    CHECK(sink_count(good) >= 4);
}

static void test_overrun_skips_cycles(void)
{
    tcp_server sv;
    CHECK(tcp_server_start(&sv) == 0);
    fill_map(&sv);
    sv.slow_ms = 120;
    atomic_store(&sv.mode, SRV_SLOW);
    new_plant();
    uint32_t link = add_link(sv.port, 0.05, 0.5, 1);
    uint32_t s = add_sensor(link, 3, 100, MB_FLOAT32, WORD_ABCD, 1, 0);
    fkfd_config *c = load_plant();
    CHECK(c);
    ds_reset(0);

    drv_thread d;
    CHECK(drv_start(&d, c, link) == 0);
    WAIT_FOR(sink_count(s) >= 4, 3000);
    link_stats k = counters(&d);
    uint64_t skipped = k.skipped;
    drv_stop(&d);
    tcp_server_stop(&sv);

    CHECK(sink_count(s) >= 4);
    CHECK(k.timeouts == 0);
    /* a 120 ms reply in a 50 ms period: two cycles skipped each time, and
     * the next read starts on the schedule (150 ms apart), not at once */
    CHECK(skipped >= 2 * (sink_count(s) - 1));
    for (uint32_t i = 1; i < ds_sink.n; i++) {
        double dt = (double)(ds_sink.s[i].t_ns - ds_sink.s[i - 1].t_ns) / 1e9;
        CHECK(dt > 0.12);
    }
}

static void test_dropped_counted(void)
{
    tcp_server sv;
    CHECK(tcp_server_start(&sv) == 0);
    fill_map(&sv);
    new_plant();
    uint32_t link = add_link(sv.port, 0.05, 0.5, 1);
    add_sensor(link, 3, 100, MB_FLOAT32, WORD_ABCD, 1, 0);
    add_sensor(link, 3, 102, MB_INT16, WORD_ABCD, 1, 0);
    fkfd_config *c = load_plant();
    CHECK(c);
    ds_reset(1);

    drv_thread d;
    CHECK(drv_start(&d, c, link) == 0);
    WAIT_FOR(counters(&d).dropped >= 6, 3000);
    drv_stop(&d);
    tcp_server_stop(&sv);
    const link_stats *k = &d.final;
    CHECK(k->dropped >= 6 && k->samples == 0 && k->dropped == 2 * k->responses);
    ds_reset(0);
}

static void test_stop_is_prompt(void)
{
    tcp_server sv;
    CHECK(tcp_server_start(&sv) == 0);
    fill_map(&sv);
    new_plant();
    drv_thread d;

    /* asleep between polls of a long period */
    uint32_t link = add_link(sv.port, 5.0, 0.5, 10);
    uint32_t s = add_sensor(link, 3, 100, MB_FLOAT32, WORD_ABCD, 1, 0);
    fkfd_config *c = load_plant();
    CHECK(c);
    ds_reset(0);
    CHECK(drv_start(&d, c, link) == 0);
    WAIT_FOR(sink_count(s) >= 1, 3000);
    ds_sleep_ms(100);
    CHECK(drv_stop(&d) < 0.25);

    /* waiting for a reply that never comes: at most one timeout (the
     * plant is loaded again: the driver that had the last one has ended) */
    atomic_store(&sv.mode, SRV_SILENT);
    plant.l[link].period = 0.05;
    plant.l[link].timeout = 0.3;
    CHECK((c = load_plant()));
    CHECK(drv_start(&d, c, link) == 0);
    WAIT_FOR(counters(&d).requests >= 1, 3000);
    CHECK(drv_stop(&d) < 0.5);

    /* backing off from a server that is not there */
    atomic_store(&sv.mode, SRV_DOWN);
    ds_sleep_ms(50);
    plant.l[link].period = 1.0;
    plant.l[link].timeout = 0.5;
    CHECK((c = load_plant()));
    CHECK(drv_start(&d, c, link) == 0);
    ds_sleep_ms(300);
    CHECK(counters(&d).connected == 0);
    CHECK(drv_stop(&d) < 0.25);
    tcp_server_stop(&sv);
}

/* A device that takes the connection and never answers, with a 30 s
 * response timeout: a stop must not wait for it (issue 10, defect 9). */
static void test_stop_wakes_a_hung_device(void)
{
    tcp_server sv;
    CHECK(tcp_server_start(&sv) == 0);
    atomic_store(&sv.mode, SRV_SILENT);
    new_plant();
    uint32_t link = add_link(sv.port, 1.0, 30.0, 10);
    add_sensor(link, 3, 100, MB_FLOAT32, WORD_ABCD, 1, 0);
    fkfd_config *c = load_plant();
    CHECK(c);
    ds_reset(0);

    drv_thread d;
    CHECK(drv_start(&d, c, link) == 0);
    WAIT_FOR(counters(&d).requests >= 1, 3000);
    ds_sleep_ms(200); /* inside libmodbus's wait for the reply */
    link_stats k = counters(&d);
    double took = drv_stop(&d); /* more than 3 s ends the run */
    tcp_server_stop(&sv);

    printf("    stopped in %.3f s, a reply awaited for up to 30 s\n", took);
    CHECK(k.connected == 1 && k.requests == 1 && k.timeouts == 0);
    CHECK(took < 2.0);
}

/* A plant that accepts connections and never answers: connecting is no
 * success, the backoff grows to its ceiling instead of reconnecting at
 * once (issue 10, defect 10: ~2 reconnects a second). */
static void test_frozen_plant_backs_off(void)
{
    tcp_server sv;
    CHECK(tcp_server_start(&sv) == 0);
    atomic_store(&sv.mode, SRV_SILENT);
    new_plant();
    const double period = 0.02, ceiling = 1.0;
    uint32_t link = add_link(sv.port, period, period, ceiling);
    add_sensor(link, 3, 100, MB_FLOAT32, WORD_ABCD, 1, 0);
    fkfd_config *c = load_plant();
    CHECK(c);
    ds_reset(0);

    drv_thread d;
    int64_t t0 = ds_mono_ns();
    CHECK(drv_start(&d, c, link) == 0);
    ds_sleep_ms(3000);
    link_stats k = counters(&d);
    double elapsed = (double)(ds_mono_ns() - t0) / 1e9;
    drv_stop(&d);
    int accepted = atomic_load(&sv.accepted);
    tcp_server_stop(&sv);

    /* between two connections the driver waits at least its backoff: the
     * poll period, doubled each time up to the ceiling.  A bound, not a
     * speed: a slow machine only makes fewer. */
    uint64_t most = 0;
    for (double wait = period, sum = wait; sum <= elapsed; sum += wait) {
        most++;
        wait = fmin(2 * wait, ceiling);
    }
    printf("    %llu reconnects in %.2f s (at most %llu with backoff), %d accepted\n",
           (unsigned long long)k.reconnects, elapsed, (unsigned long long)most, accepted);
    CHECK(k.reconnects >= 2);
    CHECK(k.reconnects <= most);
    CHECK(k.responses == 0 && k.timeouts >= MB_TCP_TIMEOUTS_RECONNECT * k.reconnects);
}

static void test_init_refuses_bad_links(void)
{
    char err[256];
    fkfd_sink s = {.add_sample = ds_add};
    new_plant();
    uint32_t link = add_link(1502, 0.1, 0.5, 1);
    uint32_t only = add_sensor(link, 3, 100, MB_UINT16, WORD_ABCD, 1, 0);
    fkfd_config *c = load_plant();
    CHECK(c);
    CHECK(tp_link_init(c, link + 1, s, err, sizeof err) == NULL); /* no such link */
    /* Edited after the parse, which refuses both (poll_period below 0.001,
     * a function other than 3 or 4): the driver checks them again. */
    mb_link_edit(&c->links[link])->poll_period = 0;
    CHECK(tp_link_init(c, link, s, err, sizeof err) == NULL);
    CHECK(strstr(err, "poll_period") != NULL);
    mb_link_edit(&c->links[link])->poll_period = 0.1;
    mb_link_edit(&c->links[link])->latency = 11; /* the parse refuses it too */
    CHECK(tp_link_init(c, link, s, err, sizeof err) == NULL);
    CHECK(strstr(err, "latency 11 s") != NULL);
    mb_link_edit(&c->links[link])->latency = 0;
    mb_link_edit(&c->links[link])->poll_period = 0.1;
    mb_sensor_edit(&c->sensors[only])->function = 5;
    CHECK(tp_link_init(c, link, s, err, sizeof err) == NULL);

    /* a serial link: unit 0 is broadcast there, nobody answers a read */
    new_plant();
    link = add_rtu_link("/dev/null", 9600, 1, 0.1, 0.5, 1);
    only = add_sensor(link, 3, 100, MB_UINT16, WORD_ABCD, 1, 0);
    /* (the parse refuses it, modbus_bus.c: edited after, as above) */
    CHECK((c = load_plant()));
    mb_sensor_edit(&c->sensors[only])->unit_id = 0;
    CHECK(tp_link_init(c, link, s, err, sizeof err) == NULL);
    CHECK(strstr(err, "unit id") != NULL);
    plant.s[only].unit = 7;
    CHECK((c = load_plant()));
    void *inst = tp_link_init(c, link, s, err, sizeof err);
    CHECK(inst != NULL);
    tp_bus(c, link)->fini(inst);
    fkfd_sink none = {0};
    CHECK(tp_link_init(c, link, none, err, sizeof err) == NULL);
}

/* ---- Modbus RTU over a pseudo-terminal ---- */

typedef struct rtu_server {
    int master, slave_keep;
    char path[64];
    atomic_int stop;
    _Atomic int latency_ms, late_ms; /* as the TCP server's */
    pthread_t th;
    modbus_mapping_t *map;
} rtu_server;

static modbus_t *rtu_ctx(int fd)
{
    /* the device name is never opened: the context is lent our pty */
    modbus_t *ctx = modbus_new_rtu("/dev/null", 19200, 'N', 8, 1);
    modbus_set_socket(ctx, fd);
    modbus_set_slave(ctx, 7);
    modbus_set_indication_timeout(ctx, 0, 200000);
    modbus_set_byte_timeout(ctx, 0, 50000);
    return ctx;
}

static void *rtu_server_main(void *p)
{
    rtu_server *sv = p;
    modbus_t *ctx = rtu_ctx(sv->master);
    uint8_t q[MODBUS_RTU_MAX_ADU_LENGTH];
    while (!atomic_load(&sv->stop)) {
        struct pollfd pf = {.fd = sv->master, .events = POLLIN};
        if (poll(&pf, 1, 10) <= 0) continue;
        int rc = modbus_receive(ctx, q);
        if (rc > 0) {
            int late = atomic_exchange(&sv->late_ms, 0);
            ds_sleep_ms(late ? late : atomic_load(&sv->latency_ms));
            modbus_reply(ctx, q, rc, sv->map);
        } else if (rc == 0) {
            /* a request for another unit: libmodbus now expects that
             * unit's reply and would swallow the next request; there is
             * no other unit on this bus, so start afresh */
            modbus_free(ctx);
            ctx = rtu_ctx(sv->master);
        } else {
            ds_sleep_ms(5);
        }
    }
    modbus_free(ctx);
    return NULL;
}

static int rtu_server_start(rtu_server *sv)
{
    memset(sv, 0, sizeof *sv);
    sv->master = posix_openpt(O_RDWR | O_NOCTTY | O_CLOEXEC);
    if (sv->master < 0 || grantpt(sv->master) < 0 || unlockpt(sv->master) < 0) return -1;
    if (ptsname_r(sv->master, sv->path, sizeof sv->path) != 0) return -1;
    /* keep the slave side open and raw, so that the master never sees a
     * hang-up between driver connections and nothing is echoed */
    sv->slave_keep = open(sv->path, O_RDWR | O_NOCTTY | O_CLOEXEC);
    if (sv->slave_keep < 0) return -1;
    struct termios t;
    tcgetattr(sv->slave_keep, &t);
    cfmakeraw(&t);
    tcsetattr(sv->slave_keep, TCSANOW, &t);
    sv->map = modbus_mapping_new_start_address(0, 0, 0, 0, 100, 10, 200, 4);
    if (!sv->map) return -1;
    return pthread_create(&sv->th, NULL, rtu_server_main, sv) == 0 ? 0 : -1;
}

static void rtu_server_stop(rtu_server *sv)
{
    atomic_store(&sv->stop, 1);
    pthread_join(sv->th, NULL);
    modbus_mapping_free(sv->map);
    close(sv->slave_keep);
    close(sv->master);
}

static void test_rtu_over_pty(void)
{
    rtu_server sv;
    CHECK(rtu_server_start(&sv) == 0);
    words_put_f32(sv.map->tab_registers + 2, 21.75f, WORD_BADC); /* 102,103 */
    words_put_u32(sv.map->tab_input_registers, (uint32_t)-5000, WORD_DCBA); /* 200,201 */

    new_plant();
    uint32_t link = add_rtu_link(sv.path, 19200, 7, 0.05, 0.1, 1);
    uint32_t f = add_sensor(link, 3, 102, MB_FLOAT32, WORD_BADC, 1, 0);
    uint32_t i = add_sensor(link, 4, 200, MB_INT32, WORD_DCBA, 0.01, 0);
    /* unit 9 is not on the bus: its reads time out, the link stays up */
    uint32_t ghost = add_sensor(link, 3, 100, MB_UINT16, WORD_ABCD, 1, 0);
    plant.s[ghost].unit = 9;
    fkfd_config *c = load_plant();
    CHECK(c);
    ds_reset(0);

    drv_thread d;
    CHECK(drv_start(&d, c, link) == 0);
    WAIT_FOR(sink_count(i) >= 5 && counters(&d).timeouts >= 4, 3000);
    link_stats k = counters(&d);
    drv_stop(&d);
    rtu_server_stop(&sv);

    CHECK(sink_count(f) >= 5 && sink_count(i) >= 5);
    CHECK(sink_count(ghost) == 0);
    CHECK(k.timeouts >= 4 && k.reconnects == 0 && k.connected == 1 && k.bad_data == 0);
    for (uint32_t n = 0; n < ds_sink.n; n++) {
        if (ds_sink.s[n].sensor == f) CHECK(ds_sink.s[n].value == 21.75);
        if (ds_sink.s[n].sensor == i) CHECK_CLOSE(ds_sink.s[n].value, -50.0, 1e-12);
    }
}

/* A device that answers in 10 ms, and once in 80 ms (timeout 50 ms,
 * period 100 ms: before the next request), then once in 130 ms (after
 * it, if the machine keeps time).  Neither late reply may be read as the answer to the next request:
 * libmodbus's flush at the timeout takes only what has arrived, and the
 * poller stayed one reply behind for good (every read bad data: the
 * previous reply's transaction id), the fault scenario's slow link
 * (issue 10). */
static void test_late_reply_resyncs_tcp(void)
{
    tcp_server sv;
    CHECK(tcp_server_start(&sv) == 0);
    fill_map(&sv);
    atomic_store(&sv.latency_ms, 10);
    new_plant();
    uint32_t link = add_link(sv.port, 0.1, 0.05, 1);
    uint32_t s = add_sensor(link, 3, 100, MB_FLOAT32, WORD_ABCD, 1, 0);
    fkfd_config *c = load_plant();
    CHECK(c);
    ds_reset(0);

    drv_thread d;
    CHECK(ds_log_begin() == 0);
    CHECK(drv_start(&d, c, link) == 0);
    WAIT_FOR(sink_count(s) >= 3, 3000);
    atomic_store(&sv.late_ms, 80); /* seen before the next request */
    WAIT_FOR(counters(&d).timeouts >= 1, 3000);
    uint32_t at = sink_count(s);
    WAIT_FOR(sink_count(s) >= at + 5 || counters(&d).bad_data >= 5, 5000);
    link_stats a = counters(&d);
    atomic_store(&sv.late_ms, 130); /* read by the next request: its id is wrong */
    WAIT_FOR(counters(&d).timeouts >= 2, 3000);
    uint32_t at2 = sink_count(s);
    WAIT_FOR(sink_count(s) >= at2 + 5 || counters(&d).bad_data >= 5, 5000);
    link_stats k = counters(&d);
    drv_stop(&d);
    const char *log = ds_log_end();
    tcp_server_stop(&sv);

    printf("    after the late replies: %u, %u samples, %llu bad replies, %llu timeouts\n",
           at2 - at, sink_count(s) - at2, (unsigned long long)k.bad_data,
           (unsigned long long)k.timeouts);
    CHECK(sink_count(s) >= at + 5 && a.bad_data == 0 && a.timeouts == 1);
    /* the second: one bad reply (the stale one, or late as the first if
     * the next request came late), then in step again */
    CHECK(sink_count(s) >= at2 + 5 && k.bad_data <= 1 && k.timeouts <= 3);
    CHECK(k.reconnects == 0);
    /* said, with what; a second late reply within a minute is counted
     * for the next line, not said again (a bad reply is news) */
    CHECK(ds_count(log, "modbus test0: unit 1 function 3 address 100 (2 registers): reply later "
                        "than the 50 ms timeout") == 1);
    CHECK(ds_count(log, "modbus test0: replies good again after ") >= 1);
    for (uint32_t i = 0; i < ds_sink.n; i++) CHECK(ds_sink.s[i].value == -2.5);
}

/* The same on a serial line, where no transaction id tells a late reply
 * from the next one: taken for the next request's answer, it gave that
 * sensor the other register's values, and the link stayed behind. */
static void test_late_reply_resyncs_rtu(void)
{
    rtu_server sv;
    CHECK(rtu_server_start(&sv) == 0);
    words_put_f32(sv.map->tab_registers + 2, 21.75f, WORD_BADC);            /* 102,103 */
    words_put_u32(sv.map->tab_input_registers, (uint32_t)-5000, WORD_DCBA); /* 200,201 */
    atomic_store(&sv.latency_ms, 20);

    new_plant();
    uint32_t link = add_rtu_link(sv.path, 19200, 7, 0.05, 0.1, 1);
    uint32_t f = add_sensor(link, 3, 102, MB_FLOAT32, WORD_BADC, 1, 0);
    uint32_t i = add_sensor(link, 4, 200, MB_INT32, WORD_DCBA, 0.01, 0);
    fkfd_config *c = load_plant();
    CHECK(c);
    ds_reset(0);

    drv_thread d;
    CHECK(drv_start(&d, c, link) == 0);
    WAIT_FOR(sink_count(i) >= 3, 3000);
    atomic_store(&sv.late_ms, 150);
    WAIT_FOR(counters(&d).timeouts >= 1, 3000);
    uint32_t at = sink_count(i);
    WAIT_FOR(sink_count(i) >= at + 10 || counters(&d).bad_data >= 10, 5000);
    link_stats k = counters(&d);
    drv_stop(&d);
    rtu_server_stop(&sv);

    printf("    after the late reply: %u samples, %llu bad replies, %llu timeouts\n",
           sink_count(i) - at, (unsigned long long)k.bad_data, (unsigned long long)k.timeouts);
    CHECK(sink_count(i) >= at + 10 && sink_count(f) >= at + 10);
    CHECK(k.bad_data == 0 && k.timeouts == 1);
    for (uint32_t n = 0; n < ds_sink.n; n++) {
        if (ds_sink.s[n].sensor == f) CHECK(ds_sink.s[n].value == 21.75);
        if (ds_sink.s[n].sensor == i) CHECK_CLOSE(ds_sink.s[n].value, -50.0, 1e-12);
    }
}

/* A plant that accepts connections and does not answer, then answers:
 * one line when the link went down and one when it replied again, with
 * the attempts in between, not a pair of lines per attempt (issue 10). */
static void test_outage_logged_once(void)
{
    tcp_server sv;
    CHECK(tcp_server_start(&sv) == 0);
    fill_map(&sv);
    new_plant();
    uint32_t link = add_link(sv.port, 0.02, 0.02, 0.05);
    uint32_t s = add_sensor(link, 3, 100, MB_FLOAT32, WORD_ABCD, 1, 0);
    fkfd_config *c = load_plant();
    CHECK(c);
    ds_reset(0);

    drv_thread d;
    CHECK(drv_start(&d, c, link) == 0);
    WAIT_FOR(sink_count(s) >= 2, 3000);
    /* from here: the server thread may not have listened yet when the
     * driver first tried, which is an outage of its own */
    CHECK(ds_log_begin() == 0);
    atomic_store(&sv.mode, SRV_SILENT);
    WAIT_FOR(counters(&d).reconnects >= 3, 5000);
    atomic_store(&sv.mode, SRV_NORMAL);
    uint32_t at = sink_count(s);
    WAIT_FOR(sink_count(s) >= at + 2, 3000);
    link_stats k = counters(&d);
    drv_stop(&d);
    const char *log = ds_log_end();
    tcp_server_stop(&sv);

    CHECK(k.reconnects >= 3 && sink_count(s) >= at + 2);
    CHECK(ds_count(log, "modbus test0: connection lost (") == 1);
    CHECK(ds_count(log, "modbus test0: connected") == 0); /* not on every attempt */
    CHECK(ds_count(log, "modbus test0: replying again after ") == 1);
    CHECK(strstr(log, " connection attempts\n") != NULL);
}

/* The journal lines of reply failures, on the report's own clock: the
 * first in full, then counts at most once a minute, a line when clean
 * again; a fault that comes and goes is counted, not repeated. */
static void test_report_rate_limited(void)
{
    const int64_t S = 1000000000LL;
    mb_report r;
    memset(&r, 0, sizeof r);
    CHECK(ds_log_begin() == 0);
    /* comes and goes: the first episode shown, the next four counted */
    mbr_trouble(&r, "t", 1 * S, MB_TR_EXCEPTION, "unit 1 function 3 address 7 (1 register): "
                                                 "exception 2 (Illegal data address)");
    mbr_clean(&r, "t", 2 * S);
    for (int i = 0; i < 4; i++) {
        mbr_trouble(&r, "t", (3 + 2 * i) * S, MB_TR_EXCEPTION, "x");
        mbr_clean(&r, "t", (4 + 2 * i) * S);
    }
    mbr_clean(&r, "t", 61 * S); /* not yet a minute since the last line */
    mbr_clean(&r, "t", 62 * S);
    mbr_clean(&r, "t", 63 * S);
    /* lasts: a line at its start, one a minute later, one for a new kind */
    mbr_trouble(&r, "t", 100 * S, MB_TR_EXCEPTION, "exc at 100");
    for (int i = 0; i < 50; i++) mbr_trouble(&r, "t", 101 * S + i * S, MB_TR_EXCEPTION, "y");
    mbr_trouble(&r, "t", 161 * S, MB_TR_EXCEPTION, "exc at 161");
    mbr_trouble(&r, "t", 162 * S, MB_TR_LATE, "late at 162");
    mbr_trouble(&r, "t", 162 * S, MB_TR_LATE, "z");
    mbr_clean(&r, "t", 163 * S);
    const char *log = ds_log_end();

    CHECK(ds_count(log, "\n") == 7);
    CHECK(ds_count(log, "modbus t: unit 1 function 3 address 7 (1 register): exception 2 "
                        "(Illegal data address)\n") == 1);
    CHECK(ds_count(log, "modbus t: replies good again after 1.0 s\n") == 1);
    CHECK(ds_count(log, "modbus t: 4 exceptions in the last 60 s, each time good again") == 1);
    CHECK(ds_count(log, "modbus t: exc at 100\n") == 1);
    CHECK(ds_count(log, "modbus t: still failing after 61 s: 51 exceptions in the last 61 s; "
                        "latest: exc at 161\n") == 1);
    CHECK(ds_count(log, "modbus t: late at 162\n") == 1);
    CHECK(ds_count(log, "modbus t: replies good again after 63.0 s (since the last line: "
                        "1 late reply)\n") == 1);
}

/* ---- descriptors past FD_SETSIZE (issue 10, defect 1) ---- */

/* Every free descriptor up to past FD_SETSIZE taken, as in a daemon that
 * serves ~1000 clients with a raised RLIMIT_NOFILE. */
#define FILL_TO (FD_SETSIZE + 64)

typedef struct fd_fill {
    int n, fd[FILL_TO + 1];
    struct rlimit old;
} fd_fill;

static int fill_fds(fd_fill *f)
{
    f->n = 0;
    if (getrlimit(RLIMIT_NOFILE, &f->old) < 0) return -1;
    struct rlimit r = f->old;
    if (r.rlim_cur < FILL_TO + 256) r.rlim_cur = FILL_TO + 256;
    if (r.rlim_cur > r.rlim_max || setrlimit(RLIMIT_NOFILE, &r) < 0) {
        printf("    cannot raise RLIMIT_NOFILE to %llu (hard limit %llu)\n",
               (unsigned long long)r.rlim_cur, (unsigned long long)r.rlim_max);
        return -1;
    }
    int fd = open("/dev/null", O_RDONLY | O_CLOEXEC);
    while (fd >= 0 && f->n <= FILL_TO) {
        f->fd[f->n++] = fd;
        if (fd >= FILL_TO) return 0;
        fd = fcntl(fd, F_DUPFD_CLOEXEC, 0); /* the lowest free one */
    }
    return -1;
}

static void unfill_fds(fd_fill *f)
{
    for (int i = 0; i < f->n; i++) close(f->fd[i]);
    f->n = 0;
    setrlimit(RLIMIT_NOFILE, &f->old);
}

static int file_has(int fd, const char *what)
{
    char buf[16384];
    ssize_t n = pread(fd, buf, sizeof buf - 1, 0);
    if (n < 0) return 0;
    buf[n] = 0;
    return strstr(buf, what) != NULL;
}

static void test_descriptors_past_fd_setsize(void)
{
    /* the TCP plant in a process of its own: its descriptors stay low */
    pid_t pid;
    tcp_server *sv = tcp_server_fork(&pid, fill_map);
    CHECK(sv != NULL);
    if (!sv) return;
    rtu_server rs;
    CHECK(rtu_server_start(&rs) == 0);
    words_put_f32(rs.map->tab_registers + 2, 21.75f, WORD_BADC);
    new_plant();
    uint32_t tl = add_link(sv->port, 0.05, 0.5, 0.2);
    uint32_t ts = add_sensor(tl, 3, 100, MB_FLOAT32, WORD_ABCD, 1, 0);
    uint32_t rl = add_rtu_link(rs.path, 19200, 7, 0.05, 0.1, 0.2);
    uint32_t rsn = add_sensor(rl, 3, 102, MB_FLOAT32, WORD_BADC, 1, 0);
    fkfd_config *c = load_plant();
    CHECK(c);
    ds_reset(0);
    char log_path[] = "/tmp/test_modbus_poll.XXXXXX";
    int log_fd = mkstemp(log_path);
    CHECK(log_fd >= 0);
    unlink(log_path);

    /* made while descriptors are low, as the daemon makes its links */
    drv_thread dt, dr, late;
    CHECK(drv_init(&dt, c, tl) == 0 && drv_init(&dr, c, rl) == 0);
    fd_fill fill;
    CHECK(fill_fds(&fill) == 0);
    printf("    %d descriptors taken, up to %d\n", fill.n, fill.fd[fill.n - 1]);
    CHECK(drv_go(&dt) == 0 && drv_go(&dr) == 0);
    WAIT_FOR(sink_count(ts) >= 3 && sink_count(rsn) >= 3, 3000);
    CHECK(sink_count(ts) >= 3 && sink_count(rsn) >= 3);

    /* the plant restarts: a new connection, every low descriptor taken */
    atomic_store(&sv->mode, SRV_DOWN);
    WAIT_FOR(!counters(&dt).connected, 3000);
    CHECK(!counters(&dt).connected);
    atomic_store(&sv->mode, SRV_NORMAL);
    uint32_t before = sink_count(ts);
    WAIT_FOR(sink_count(ts) >= before + 3, 3000);
    CHECK(sink_count(ts) >= before + 3);
    CHECK(counters(&dt).reconnects == 1 && counters(&dt).connected);

    /* a link made when no low descriptor is free (the others keep theirs):
     * it says so, naming the link, and connects once one is */
    int saved_err = dup(2);
    CHECK(saved_err >= 0 && dup2(log_fd, 2) == 2);
    CHECK(drv_init(&late, c, tl) == 0);
    CHECK(drv_go(&late) == 0);
    ds_sleep_ms(300);
    link_stats k = counters(&late);
    close(fill.fd[0]); /* the lowest taken: below FD_SETSIZE */
    fill.fd[0] = fill.fd[--fill.n];
    WAIT_FOR(counters(&late).samples >= 3, 3000);
    drv_stop(&late);
    drv_stop(&dt);
    drv_stop(&dr);
    dup2(saved_err, 2);
    close(saved_err);
    CHECK(k.connected == 0 && k.samples == 0);
    CHECK(file_has(log_fd, "modbus test0: cannot connect (no descriptor below FD_SETSIZE"));
    CHECK(late.final.samples >= 3);
    CHECK(dr.final.reconnects == 0 && dr.final.bad_data == 0 && dr.final.samples >= 3);

    unfill_fds(&fill);
    close(log_fd);
    rtu_server_stop(&rs);
    tcp_server_reap(sv, pid);
}

int main(void)
{
    UNIT_RUN(test_samples_values_and_period);
    UNIT_RUN(test_stamp_middle_of_exchange);
    UNIT_RUN(test_silent_server_times_out);
    UNIT_RUN(test_server_gone_and_back);
    UNIT_RUN(test_exception_counted);
    UNIT_RUN(test_overrun_skips_cycles);
    UNIT_RUN(test_dropped_counted);
    UNIT_RUN(test_stop_is_prompt);
    UNIT_RUN(test_stop_wakes_a_hung_device);
    UNIT_RUN(test_frozen_plant_backs_off);
    UNIT_RUN(test_init_refuses_bad_links);
    UNIT_RUN(test_rtu_over_pty);
    UNIT_RUN(test_late_reply_resyncs_tcp);
    UNIT_RUN(test_late_reply_resyncs_rtu);
    UNIT_RUN(test_outage_logged_once);
    UNIT_RUN(test_report_rate_limited);
    UNIT_RUN(test_descriptors_past_fd_setsize);
    return unit_summary("test_modbus_poll");
}
