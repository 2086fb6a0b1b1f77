/*
 * test_mbserver.c - the Modbus server's counters as the neutral
 * server_stats that fkf.health_t reports (mbs_stats): a real server on an
 * ephemeral 127.0.0.1 port and a raw socket client, one request of every
 * kind (busy before the first block, a write, a bad quantity, a range
 * outside the map, another unit id, a good read) and one client too many.
 * Every wait is bounded.
 */
#include "modbus_server/mbserver.h"
#include "testplant.h"
#include "unit.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

static atomic_int stop;

static void *server_thread(void *arg)
{
    mbs_run(arg, &stop);
    return NULL;
}

static int connect_to(int port)
{
    int fd = socket(AF_INET, SOCK_STREAM, 0);
    struct sockaddr_in sa = {.sin_family = AF_INET, .sin_port = htons((uint16_t)port)};
    sa.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (fd >= 0 && connect(fd, (struct sockaddr *)&sa, sizeof sa) != 0) {
        close(fd);
        return -1;
    }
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
    mbs_server *srv = mbs_create(&mbs, &map, err, sizeof err);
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

    /* one client too many: accepted and closed at once */
    int fd2 = ok ? connect_to(mbs_port(srv)) : -1;
    ok = ok && fd2 >= 0 && recv_reply(fd2, rsp, sizeof rsp) == 0;
    for (int i = 0; ok && i < 200; i++) { /* counted just after the close */
        mbs_stats(srv, &st);
        if (st.refused)
            break;
        pause_ms(10);
    }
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
    CHECK(st.requests == 6);   /* the other unit id's too */
    CHECK(st.exceptions == 4); /* busy, function, value, address */
    CHECK(st.refused == 1 && st.clients == 1);
}

int main(void)
{
    UNIT_RUN(test_stats_of_every_request);
    return unit_summary("test_mbserver");
}
