/*
 * test_mbserver.c - the Modbus server's counters as the neutral
 * server_stats that fkf.health_t reports (mbs_stats): a real server on an
 * ephemeral 127.0.0.1 port and a raw socket client, one request of every
 * kind (busy before the first block, a write, a bad quantity, a range
 * outside the map, another unit id, a good read) and one client too many,
 * which is served: the longest idle is closed to make room (evicted), in
 * the order of their last requests, and the map's header shows the
 * server's counters as they are.  max_clients 0 refuses every client.
 * And socket activation: a listening socket made here (IPv4 and IPv6
 * loopback, blocking, as systemd passes one) given to mbs_create is the
 * one served, whatever the configured address; anything else is refused.
 * Every wait is bounded.
 */
#include "modbus_server/mbserver.h"
#include "testplant.h"
#include "unit.h"

#include <arpa/inet.h>
#include <errno.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>
#include <stdio.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

static atomic_int stop;

static void *server_thread(void *arg)
{
    mbs_run(arg, &stop);
    return NULL;
}

/* The loopback address of family (AF_INET or AF_INET6), port */
static socklen_t loopback(int family, int port, struct sockaddr_storage *ss)
{
    memset(ss, 0, sizeof *ss);
    if (family == AF_INET6) {
        struct sockaddr_in6 *a = (struct sockaddr_in6 *)ss;
        a->sin6_family = AF_INET6;
        a->sin6_port = htons((uint16_t)port);
        a->sin6_addr = in6addr_loopback;
        return sizeof *a;
    }
    struct sockaddr_in *a = (struct sockaddr_in *)ss;
    a->sin_family = AF_INET;
    a->sin_port = htons((uint16_t)port);
    a->sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    return sizeof *a;
}

static int connect_family(int family, int port)
{
    struct sockaddr_storage ss;
    socklen_t len = loopback(family, port, &ss);
    int fd = socket(family, SOCK_STREAM, 0);
    if (fd >= 0 && connect(fd, (struct sockaddr *)&ss, len) != 0) {
        close(fd);
        return -1;
    }
    return fd;
}

static int connect_to(int port)
{
    return connect_family(AF_INET, port);
}

/* A socket as systemd's socket units pass one: bound to the loopback
 * address of family on an ephemeral port, listening, blocking.  Its
 * port in *port; -1 if it cannot be made. */
static int listening_socket(int family, int *port)
{
    struct sockaddr_storage ss;
    socklen_t len = loopback(family, 0, &ss);
    int fd = socket(family, SOCK_STREAM, 0);
    if (fd < 0 || bind(fd, (struct sockaddr *)&ss, len) != 0 || listen(fd, 16) != 0 ||
        getsockname(fd, (struct sockaddr *)&ss, &len) != 0) {
        if (fd >= 0)
            close(fd);
        return -1;
    }
    *port = ntohs(family == AF_INET6 ? ((struct sockaddr_in6 *)&ss)->sin6_port
                                     : ((struct sockaddr_in *)&ss)->sin_port);
    return fd;
}

/* Bytes of one reply, 0 if the peer closed, -1 after 2 s without one. */
static int recv_reply(int fd, uint8_t *buf, size_t size)
{
    struct pollfd p = {.fd = fd, .events = POLLIN};
    if (poll(&p, 1, 2000) != 1)
        return -1;
    ssize_t n = recv(fd, buf, size, 0);
    return n < 0 ? -1 : (int)n;
}

/* One request (FC, then 4 bytes: address and quantity or value) for
 * `unit`; the reply's function code byte, or -1 without a reply. */
static int ask(int fd, uint8_t unit, uint8_t fc, unsigned a, unsigned b, uint8_t *rsp)
{
    uint8_t req[12] = {0, 1, 0, 0, 0, 6, unit, fc, (uint8_t)(a >> 8), (uint8_t)a,
                       (uint8_t)(b >> 8), (uint8_t)b};
    if (send(fd, req, sizeof req, MSG_NOSIGNAL) != (ssize_t)sizeof req)
        return -1;
    if (unit != 1)
        return -1;
    int n = recv_reply(fd, rsp, 260);
    return n >= 9 ? rsp[7] : -1;
}

static void pause_ms(long ms)
{
    struct timespec t = {ms / 1000, (ms % 1000) * 1000000L};
    nanosleep(&t, NULL);
}

static void test_stats_of_every_request(void)
{
    /* port 0: an ephemeral port (mbs_port) */
    const fkfd_config *cfg = tp_load(
        "states = ( { name = \"level\"; } );\n"
        "links = ( { name = \"l\"; type = \"tcp\"; } );\n"
        "sensors = ( { name = \"LT101\"; link = \"l\"; address = 0; sigma = 1.0;\n"
        "              measures = { level = 1.0; }; reference = true; } );\n"
        "modbus_server = { listen = \"127.0.0.1\"; unit_id = 1; max_clients = 1; "
        "word_order = \"ABCD\"; };\n");
    CHECK(cfg);
    cfg_modbus_server mbs = *mbs_config_of(cfg);
    mbs.port = 0;
    regmap map;
    char err[256];
    CHECK(regmap_build(&map, cfg, err, sizeof err) == 0);
    mbs_server *srv = mbs_create(&mbs, &map, -1, err, sizeof err);
    fkfd_snapshot *snap = snap_alloc(1, 1);
    CHECK(srv && snap);
    server_stats st;
    mbs_stats(srv, &st);
    CHECK(st.requests == 0 && st.exceptions == 0 && st.refused == 0 && st.clients == 0);

    atomic_store(&stop, 0);
    pthread_t th;
    CHECK(pthread_create(&th, NULL, server_thread, srv) == 0);
    int fd = connect_to(mbs_port(srv));
    uint8_t rsp[260];
    int ok = fd >= 0;
    ok = ok && ask(fd, 1, 4, 0, 1, rsp) == 0x84 && rsp[8] == 6; /* busy: no block yet */
    snap->block = 1;
    mbs_publish(srv, snap);
    ok = ok && ask(fd, 1, 6, 0, 1, rsp) == 0x86 && rsp[8] == 1;          /* a write */
    ok = ok && ask(fd, 1, 4, 0, 0, rsp) == 0x84 && rsp[8] == 3;          /* quantity 0 */
    ok = ok && ask(fd, 1, 4, map.n_regs, 1, rsp) == 0x84 && rsp[8] == 2; /* past the map */
    ask(fd, 9, 4, 0, 1, rsp);                                            /* not answered */
    ok = ok && ask(fd, 1, 3, 0, 2, rsp) == 3 && rsp[9] == 0x46 && rsp[10] == 0x4B;

    /* one client too many: served, the other one closed to make room */
    int fd2 = ok ? connect_to(mbs_port(srv)) : -1;
    ok = ok && fd2 >= 0 && ask(fd2, 1, 4, 0, 1, rsp) == 4 && recv_reply(fd, rsp, sizeof rsp) == 0;
    mbs_stats(srv, &st);
    atomic_store(&stop, 1);
    pthread_join(th, NULL);
    if (fd >= 0)
        close(fd);
    if (fd2 >= 0)
        close(fd2);
    mbs_destroy(srv);
    snap_free(snap);
    regmap_free(&map);
    CHECK(ok);
    CHECK(st.requests == 7);   /* the other unit id's too */
    CHECK(st.exceptions == 4); /* busy, function, value, address */
    CHECK(st.wrong_unit == 1 && st.bad_frames == 0 && st.timed_out == 0);
    CHECK(st.refused == 0 && st.evicted == 1 && st.accepted == 2 && st.clients == 1);
}

/* Register i of a read reply */
static unsigned reg(const uint8_t *rsp, unsigned i)
{
    return (unsigned)rsp[9 + 2 * i] << 8 | rsp[10 + 2 * i];
}

/* The server's counters in the header (registers 19..33, ABCD): clients,
 * accepted, refused, timed out, evicted, bad frames, wrong unit,
 * exceptions.  0, or -1 without a reply. */
static int header_counters(int fd, unsigned out[8])
{
    uint8_t rsp[260];
    if (ask(fd, 1, 4, 19, 15, rsp) != 4 || rsp[8] != 30)
        return -1;
    out[0] = reg(rsp, 0);
    for (unsigned i = 1; i < 8; i++)
        out[i] = reg(rsp, 2 * i - 1) << 16 | reg(rsp, 2 * i);
    return 0;
}

/* Every slot held by idle clients (idle_timeout 60 s): a new client is
 * served all the same, and the client that has gone longest without a
 * request is closed for it; one that asks keeps its slot. */
static void test_full_server_evicts_the_longest_idle(void)
{
    const fkfd_config *cfg = tp_load(
        "states = ( { name = \"level\"; } );\n"
        "links = ( { name = \"l\"; type = \"tcp\"; } );\n"
        "sensors = ( { name = \"LT101\"; link = \"l\"; address = 0; sigma = 1.0;\n"
        "              measures = { level = 1.0; }; reference = true; } );\n"
        "modbus_server = { listen = \"127.0.0.1\"; max_clients = 4; idle_timeout = 60.0; "
        "word_order = \"ABCD\"; };\n");
    CHECK(cfg);
    cfg_modbus_server mbs = *mbs_config_of(cfg);
    mbs.port = 0;
    regmap map;
    char err[256];
    CHECK(regmap_build(&map, cfg, err, sizeof err) == 0);
    mbs_server *srv = mbs_create(&mbs, &map, -1, err, sizeof err);
    fkfd_snapshot *snap = snap_alloc(1, 1);
    CHECK(srv && snap);
    snap->block = 1;
    mbs_publish(srv, snap);
    atomic_store(&stop, 0);
    pthread_t th;
    CHECK(pthread_create(&th, NULL, server_thread, srv) == 0);

    enum { A, B, C, D, E, F, N };
    int fd[N];
    uint8_t rsp[260];
    int ok = 1;
    /* A, B, C, D take every slot, each asking once, in that order */
    for (int i = 0; i < N; i++)
        fd[i] = -1;
    for (int i = A; i <= D && ok; i++)
        ok = (fd[i] = connect_to(mbs_port(srv))) >= 0 && ask(fd[i], 1, 4, 0, 1, rsp) == 4;
    ok = ok && ask(fd[A], 1, 4, 0, 1, rsp) == 4; /* B is the longest idle now */
    int e_served = ok && (fd[E] = connect_to(mbs_port(srv))) >= 0 &&
                   ask(fd[E], 1, 4, 0, 1, rsp) == 4;
    int b_closed = e_served && recv_reply(fd[B], rsp, sizeof rsp) == 0;
    /* C, D, A, E by their last request; A and D ask: C, E, A, D */
    ok = ok && e_served && b_closed && ask(fd[A], 1, 4, 0, 1, rsp) == 4 &&
         ask(fd[D], 1, 4, 0, 1, rsp) == 4;
    int f_served = ok && (fd[F] = connect_to(mbs_port(srv))) >= 0 &&
                   ask(fd[F], 1, 4, 0, 1, rsp) == 4;
    int c_closed = f_served && recv_reply(fd[C], rsp, sizeof rsp) == 0;
    unsigned h[8] = {0};
    int counted = c_closed && header_counters(fd[E], h) == 0;
    int others = counted && ask(fd[A], 1, 3, 0, 1, rsp) == 3 && ask(fd[D], 1, 3, 0, 1, rsp) == 3;
    atomic_store(&stop, 1);
    pthread_join(th, NULL);
    server_stats st;
    mbs_stats(srv, &st);
    for (int i = 0; i < N; i++)
        if (fd[i] >= 0)
            close(fd[i]);
    mbs_destroy(srv);
    snap_free(snap);
    regmap_free(&map);
    if (!e_served || !f_served)
        fprintf(stderr, "  a new client was not served with every slot taken (E %d, F %d)\n",
                e_served, f_served);
    CHECK(ok && e_served && b_closed && f_served && c_closed && counted && others);
    /* the header, as read by E: 4 connected, 6 accepted, 2 evicted */
    CHECK(h[0] == 4 && h[1] == 6 && h[2] == 0 && h[3] == 0 && h[4] == 2);
    CHECK(h[5] == 0 && h[6] == 0 && h[7] == 0);
    CHECK(st.evicted == 2 && st.refused == 0 && st.accepted == 6 && st.clients == 4);
}

/* max_clients 0: nobody to make room from, every client refused (its
 * connection closed at once, not left in the backlog), counted. */
static void test_no_slots_refuses(void)
{
    const fkfd_config *cfg = tp_load("%s",
        "states = ( { name = \"level\"; } );\n"
        "links = ( { name = \"l\"; type = \"tcp\"; } );\n"
        "sensors = ( { name = \"LT101\"; link = \"l\"; address = 0; sigma = 1.0;\n"
        "              measures = { level = 1.0; }; reference = true; } );\n"
        "modbus_server = { listen = \"127.0.0.1\"; };\n");
    CHECK(cfg);
    cfg_modbus_server mbs = *mbs_config_of(cfg);
    mbs.port = 0;
    mbs.max_clients = 0;
    regmap map;
    char err[256];
    CHECK(regmap_build(&map, cfg, err, sizeof err) == 0);
    mbs_server *srv = mbs_create(&mbs, &map, -1, err, sizeof err);
    CHECK(srv);
    atomic_store(&stop, 0);
    pthread_t th;
    CHECK(pthread_create(&th, NULL, server_thread, srv) == 0);
    uint8_t rsp[260];
    int ok = 1;
    for (int i = 0; i < 2 && ok; i++) {
        int fd = connect_to(mbs_port(srv));
        ok = fd >= 0 && recv_reply(fd, rsp, sizeof rsp) == 0;
        if (fd >= 0)
            close(fd);
    }
    server_stats st;
    for (int i = 0; ok && i < 200; i++) { /* counted just after the close */
        mbs_stats(srv, &st);
        if (st.refused == 2)
            break;
        pause_ms(10);
    }
    atomic_store(&stop, 1);
    pthread_join(th, NULL);
    mbs_stats(srv, &st);
    mbs_destroy(srv);
    regmap_free(&map);
    CHECK(ok);
    CHECK(st.refused == 2 && st.accepted == 0 && st.evicted == 0 && st.clients == 0);
}

static const char *const plant_text =
    "states = ( { name = \"level\"; } );\n"
    "links = ( { name = \"l\"; type = \"tcp\"; } );\n"
    "sensors = ( { name = \"LT101\"; link = \"l\"; address = 0; sigma = 1.0;\n"
    "              measures = { level = 1.0; }; reference = true; } );\n"
    "modbus_server = { listen = \"127.0.0.1\"; unit_id = 1; word_order = \"ABCD\"; };\n";

/* An inherited listening socket of family: served (a read gets the
 * published block), reported by mbs_port and mbs_address, made
 * non-blocking; the configured address and port are not touched (an
 * address that would not parse and a port nothing listens on). */
static void inherited_served(int family, const char *host)
{
    const fkfd_config *cfg = tp_load("%s", plant_text);
    CHECK(cfg);
    cfg_modbus_server mbs = *mbs_config_of(cfg);
    snprintf(mbs.listen, sizeof mbs.listen, "not an address");
    mbs.port = 1;
    regmap map;
    char err[256];
    CHECK(regmap_build(&map, cfg, err, sizeof err) == 0);
    int port = 0;
    int lfd = listening_socket(family, &port);
    CHECK(lfd >= 0);
    mbs_server *srv = mbs_create(&mbs, &map, lfd, err, sizeof err);
    fkfd_snapshot *snap = snap_alloc(1, 1);
    CHECK(srv && snap);
    char want[64];
    snprintf(want, sizeof want, family == AF_INET6 ? "[%s]:%d" : "%s:%d", host, port);
    int ok = mbs_port(srv) == port && strcmp(mbs_address(srv), want) == 0 &&
             (fcntl(lfd, F_GETFL) & O_NONBLOCK);
    snap->block = 1;
    mbs_publish(srv, snap);
    atomic_store(&stop, 0);
    pthread_t th;
    CHECK(pthread_create(&th, NULL, server_thread, srv) == 0);
    int fd = ok ? connect_family(family, port) : -1;
    uint8_t rsp[260];
    /* "FK": the first register of the map's header */
    ok = ok && fd >= 0 && ask(fd, 1, 3, 0, 2, rsp) == 3 && rsp[9] == 0x46 && rsp[10] == 0x4B;
    /* a second client on the same socket: accept keeps going after EAGAIN */
    int fd2 = ok ? connect_family(family, port) : -1;
    ok = ok && fd2 >= 0 && ask(fd2, 1, 4, 0, 1, rsp) == 4;
    if (!ok)
        fprintf(stderr, "  %s: address %s, want %s\n", host, mbs_address(srv), want);
    atomic_store(&stop, 1);
    pthread_join(th, NULL);
    /* after the loop: a reply is counted once it has been sent */
    struct mbs_counters c;
    mbs_counters(srv, &c);
    if (fd >= 0)
        close(fd);
    if (fd2 >= 0)
        close(fd2);
    mbs_destroy(srv);
    snap_free(snap);
    regmap_free(&map);
    CHECK(ok);
    CHECK(c.clients_accepted == 2 && c.replies == 2);
}

static void test_inherited_listener_ipv4(void)
{
    inherited_served(AF_INET, "127.0.0.1");
}

static void test_inherited_listener_ipv6(void)
{
    inherited_served(AF_INET6, "::1");
}

/* Not a listening TCP socket: refused with a message, and closed (the
 * server owns what it was given). */
static void test_inherited_not_listening(void)
{
    const fkfd_config *cfg = tp_load("%s", plant_text);
    CHECK(cfg);
    cfg_modbus_server mbs = *mbs_config_of(cfg);
    regmap map;
    char err[256];
    CHECK(regmap_build(&map, cfg, err, sizeof err) == 0);
    int kinds[] = {SOCK_STREAM, SOCK_DGRAM}; /* bound, not listening; UDP */
    int ok = 1;
    for (int i = 0; i < 2; i++) {
        struct sockaddr_storage ss;
        socklen_t len = loopback(AF_INET, 0, &ss);
        int fd = socket(AF_INET, kinds[i], 0);
        ok = ok && fd >= 0 && bind(fd, (struct sockaddr *)&ss, len) == 0;
        err[0] = '\0';
        mbs_server *srv = mbs_create(&mbs, &map, fd, err, sizeof err);
        ok = ok && !srv && strstr(err, "not a listening TCP socket") &&
             fcntl(fd, F_GETFD) == -1 && errno == EBADF;
        mbs_destroy(srv);
    }
    regmap_free(&map);
    CHECK(ok);
}

int main(void)
{
    UNIT_RUN(test_stats_of_every_request);
    UNIT_RUN(test_full_server_evicts_the_longest_idle);
    UNIT_RUN(test_no_slots_refuses);
    UNIT_RUN(test_inherited_listener_ipv4);
    UNIT_RUN(test_inherited_listener_ipv6);
    UNIT_RUN(test_inherited_not_listening);
    return unit_summary("test_mbserver");
}
