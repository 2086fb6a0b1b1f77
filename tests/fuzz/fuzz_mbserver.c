/*
 * fuzz_mbserver.c - the Modbus TCP server's request path
 * (src/outputs/modbus_server/mbserver.c: MBAP framing, answer, the
 * register image).
 *
 * The seam: that path is static inside the server's poll loop
 * (serve_input, answer), so the input goes where a client's bytes go, a
 * TCP connection on 127.0.0.1 to a real server (mbs_create, mbs_run on
 * its own thread) serving the fuzz plant's real register map.  Byte 0 of
 * the input picks the server: even, one with a published block (the
 * register image of a filled snapshot, encoded through regmap); odd, one
 * that has published nothing yet (every read: exception 6).  The rest is
 * sent as one client's byte stream, in one write, then the write side is
 * shut: the server answers every complete request, then sees the end and
 * closes, and everything it sent is read until then.  Nothing else of
 * the loop (accepting, idle timeouts, full sockets) is fuzzed here; each
 * input is one connection, closed before the next.
 *
 * Checked: the server closes within 5 s; every reply is a well-formed
 * MBAP frame (protocol 0, its length field the frame's, at most 253
 * bytes of PDU) for the server's unit id, either a read's reply (fc 3 or
 * 4, byte count even and the rest of the frame) or an exception (fc |
 * 0x80, code 1, 2, 3 or 6), and at most one reply per request sent.
 */
#include "fuzz.h"

#include "modbus_server/mbserver.h"
#include "modbus_server/regmap.h"
#include "snapshot.h"

#include <arpa/inet.h>
#include <errno.h>
#include <netinet/in.h>
#include <poll.h>
#include <pthread.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/time.h>

int LLVMFuzzerInitialize(int *argc, char ***argv);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static atomic_int stop;
static regmap map;
static mbs_server *servers[2]; /* 0: a block published, 1: none yet */
static uint8_t unit_id;

static void *serve(void *arg)
{
    mbs_run(arg, &stop);
    return NULL;
}

/* Every value of the snapshot set (some not finite: the encoder takes
 * what the estimator gives). */
static void fill(fkfd_snapshot *s)
{
    s->block = 7;
    s->block_index = 6;
    s->time = 0.7;
    s->wall_time = 1700000000.25;
    s->status = 1;
    s->rows_used = 5;
    s->rows_rejected = 1;
    s->chi2 = 3.5;
    for (uint32_t i = 0; i < s->n_states; i++) {
        s->s[i] = 1.5 + i;
        s->s_sd[i] = i ? NAN : 0.125;
        for (uint32_t j = 0; j < s->n_states; j++)
            s->cov_s[i * s->n_states + j] = i == j ? 0.25 : -1e40;
    }
    for (uint32_t j = 0; j < s->n_sensors; j++) {
        snap_sensor *o = &s->sensors[j];
        o->raw = 10.0 * j;
        o->corrected = 10.0 * j - 0.5;
        o->corrected_sd = 0.01;
        o->reconciled = 10.0 * j - 0.4;
        o->reconciled_sd = 0.02;
        o->bias = j == 1 ? INFINITY : 0.5;
        o->w = -2.0;
        o->status = j % 32;
        o->rows = j + 1;
    }
}

int LLVMFuzzerInitialize(int *argc, char ***argv)
{
    (void)argc, (void)argv;
    char err[CFG_ERROR_MAX];
    fuzz_init();
    signal(SIGPIPE, SIG_IGN);
    const fkfd_config *cfg = fuzz_plant();
    cfg_modbus_server mbs = *mbs_config_of(cfg);
    snprintf(mbs.listen, sizeof mbs.listen, "127.0.0.1");
    mbs.port = 0;
    mbs.max_clients = 4;
    unit_id = mbs.unit_id;
    if (regmap_build(&map, cfg, err, sizeof err) != 0) {
        fprintf(stderr, "fuzz: %s\n", err);
        abort();
    }
    fkfd_snapshot *snap = snap_alloc(cfg->n_states, cfg->n_sensors);
    if (!snap)
        abort();
    fill(snap);
    for (int i = 0; i < 2; i++) {
        pthread_t th;
        servers[i] = mbs_create(&mbs, &map, -1, err, sizeof err);
        if (!servers[i]) {
            fprintf(stderr, "fuzz: %s\n", err);
            abort();
        }
        if (i == 0)
            mbs_publish(servers[i], snap);
        if (pthread_create(&th, NULL, serve, servers[i]) != 0 || pthread_detach(th) != 0)
            abort();
    }
    snap_free(snap);
    return 0;
}

/* The requests a stream of bytes holds, framed as the server frames them
 * (an upper bound on its replies: it stops at a bad header). */
static size_t count_requests(const uint8_t *p, size_t n)
{
    size_t k = 0, off = 0;
    while (n - off >= 7) {
        const unsigned length = (unsigned)p[off + 4] << 8 | p[off + 5];
        if (length < 2 || n - off < 6 + (size_t)length)
            break;
        off += 6 + length;
        k++;
    }
    return k;
}

static void check_replies(const uint8_t *r, size_t n, size_t requests)
{
    size_t off = 0, replies = 0;
    while (off < n) {
        FUZZ_CHECK(n - off >= 9, "a reply of %zu bytes", n - off);
        const uint8_t *h = r + off;
        const unsigned proto = (unsigned)h[2] << 8 | h[3];
        const unsigned length = (unsigned)h[4] << 8 | h[5];
        FUZZ_CHECK(proto == 0 && length >= 3 && length <= 254 && n - off >= 6 + (size_t)length,
                   "reply header: protocol %u, length %u, %zu bytes left", proto, length,
                   n - off);
        FUZZ_CHECK(h[6] == unit_id, "a reply for unit %u", h[6]);
        const uint8_t fc = h[7];
        if (fc & 0x80)
            FUZZ_CHECK(length == 3 && (fc == 0x83 || fc == 0x84 || h[8] == 1) &&
                           (h[8] == 1 || h[8] == 2 || h[8] == 3 || h[8] == 6),
                       "exception fc %#x, code %u, length %u", fc, h[8], length);
        else
            FUZZ_CHECK((fc == 3 || fc == 4) && h[8] >= 2 && h[8] <= 250 && h[8] % 2 == 0 &&
                           length == 3u + h[8],
                       "reply fc %u, byte count %u, length %u", fc, h[8], length);
        off += 6 + length;
        replies++;
    }
    FUZZ_CHECK(replies <= requests, "%zu replies to %zu requests", replies, requests);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size < 1)
        return 0;
    mbs_server *srv = servers[data[0] & 1];
    data++, size--;
    struct sockaddr_in sa = {.sin_family = AF_INET, .sin_port = htons(mbs_port(srv))};
    sa.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    int fd = socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
    struct timeval tv = {5, 0};
    FUZZ_CHECK(fd >= 0 && setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv) == 0 &&
                   setsockopt(fd, SOL_SOCKET, SO_SNDTIMEO, &tv, sizeof tv) == 0,
               "socket: %s", strerror(errno));
    /* libFuzzer's timer (SIGALRM) interrupts a blocking connect, which
     * then completes on its own: wait for that */
    int rc = connect(fd, (struct sockaddr *)&sa, sizeof sa), e = errno;
    if (rc != 0 && e == EINTR) {
        struct pollfd p = {.fd = fd, .events = POLLOUT};
        socklen_t el = sizeof e;
        while ((rc = poll(&p, 1, 5000)) < 0 && errno == EINTR)
            ;
        rc = rc == 1 && getsockopt(fd, SOL_SOCKET, SO_ERROR, &e, &el) == 0 && e == 0 ? 0 : -1;
    }
    FUZZ_CHECK(rc == 0, "cannot connect: %s", strerror(e));
    /* a write the server cut short (a bad frame closes the client) is no
     * error: what it answered before is read all the same */
    size_t sent = 0;
    while (sent < size) {
        ssize_t w = send(fd, data + sent, size - sent, MSG_NOSIGNAL);
        if (w < 0 && errno == EINTR)
            continue;
        if (w <= 0)
            break;
        sent += (size_t)w;
    }
    shutdown(fd, SHUT_WR);
    static uint8_t in[1 << 20];
    size_t got = 0;
    for (;;) {
        ssize_t r = recv(fd, in + got, sizeof in - got, 0);
        if (r < 0 && errno == EINTR)
            continue;
        FUZZ_CHECK(r >= 0 || errno == ECONNRESET, "no end from the server in 5 s: %s",
                   strerror(errno));
        if (r <= 0)
            break;
        got += (size_t)r;
        FUZZ_CHECK(got < sizeof in, "more than %zu bytes of replies", sizeof in);
    }
    close(fd);
    check_replies(in, got, count_requests(data, size));
    return 0;
}
