/*
 * mbserver.c - see mbserver.h.  One poll() loop over the listening socket
 * and the clients; every socket non-blocking, every client with its own
 * input buffer, so no client can hold the loop.
 */
#include "mbserver.h"

#include "image.h"
#include "clock.h"
#include "log.h"

#include <arpa/inet.h>
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <unistd.h>

#define MBAP_HEADER 7          /* transaction, protocol, length (2 each), unit */
#define MBAP_MIN_LENGTH 2      /* unit id + function code */
#define MBAP_MAX_LENGTH 254    /* unit id + the 253-byte PDU limit */
#define ADU_MAX (6 + MBAP_MAX_LENGTH)
#define READ_MAX_QUANTITY 125  /* 250 data bytes: the PDU limit */
#define POLL_MS 100            /* how often *stop and idle clients are looked at */
#define ACCEPTS_PER_WAKE 64    /* a connection storm cannot starve the clients */

enum {
    EXC_ILLEGAL_FUNCTION = 1,
    EXC_ILLEGAL_ADDRESS = 2,
    EXC_ILLEGAL_VALUE = 3,
    EXC_BUSY = 6
};

typedef struct mbs_client {
    int fd;                    /* -1: free slot */
    uint16_t len;              /* bytes in in[] */
    int64_t last_request_ns;   /* connect, or the last complete request */
    char peer[INET6_ADDRSTRLEN + 8]; /* a.b.c.d:port or [v6]:port, for the log */
    uint8_t in[ADU_MAX];
} mbs_client;

struct mbs_server {
    mbs_image *image;
    const regmap *map;         /* for the live counters of the header */
    int listen_fd;
    int spare_fd;              /* given up to accept-and-close when out of fds */
    int port;
    char address[INET6_ADDRSTRLEN + 8]; /* the bound address, for the log */
    uint8_t unit_id;
    uint32_t n_regs;
    uint32_t max_clients;
    int64_t idle_ns;           /* 0: no idle timeout */
    int64_t accept_pause_until_ns;
    mbs_client *clients;       /* max_clients slots */
    struct pollfd *pfd;        /* 1 + max_clients */
    uint32_t *pfd_slot;        /* pfd[i + 1] belongs to clients[pfd_slot[i]] */
    log_limit refuse_log, bad_log, slow_log, evict_log;

    /* written by the loop only, read by mbs_counters from any thread */
    atomic_uint_fast64_t requests, replies, exc_function, exc_address, exc_value, exc_busy,
        wrong_unit, bad_frames, accepted, refused, timed_out, evicted, unwritable, closed;
    atomic_uint_fast32_t clients_now;
};

static void count(atomic_uint_fast64_t *c)
{
    atomic_fetch_add_explicit(c, 1, memory_order_relaxed);
}

/* "a.b.c.d:port" or "[v6]:port" of an IPv4 or IPv6 socket address */
static void format_address(const struct sockaddr_storage *ss, char *out, size_t size)
{
    char ip[INET6_ADDRSTRLEN] = "?";
    if (ss->ss_family == AF_INET6) {
        const struct sockaddr_in6 *a = (const struct sockaddr_in6 *)ss;
        inet_ntop(AF_INET6, &a->sin6_addr, ip, sizeof ip);
        snprintf(out, size, "[%s]:%u", ip, ntohs(a->sin6_port));
    } else {
        const struct sockaddr_in *a = (const struct sockaddr_in *)ss;
        inet_ntop(AF_INET, &a->sin_addr, ip, sizeof ip);
        snprintf(out, size, "%s:%u", ip, ntohs(a->sin_port));
    }
}

static int sockopt_int(int fd, int name)
{
    int v = -1;
    socklen_t len = sizeof v;
    return getsockopt(fd, SOL_SOCKET, name, &v, &len) < 0 ? -1 : v;
}

/* An inherited socket (socket activation) must be a listening TCP
 * socket of IPv4 or IPv6; it is made non-blocking (accept_clients accepts
 * until EAGAIN) and close-on-exec.  0, or -1 with err. */
static int adopt_listener(int fd, char *err, size_t err_size)
{
    struct sockaddr_storage ss;
    socklen_t sl = sizeof ss;
    if (sockopt_int(fd, SO_TYPE) != SOCK_STREAM || sockopt_int(fd, SO_ACCEPTCONN) != 1 ||
        sockopt_int(fd, SO_PROTOCOL) != IPPROTO_TCP ||
        getsockname(fd, (struct sockaddr *)&ss, &sl) < 0 ||
        (ss.ss_family != AF_INET && ss.ss_family != AF_INET6)) {
        snprintf(err, err_size, "modbus server: descriptor %d is not a listening TCP socket", fd);
        return -1;
    }
    int fl = fcntl(fd, F_GETFL);
    if (fl < 0 || fcntl(fd, F_SETFL, fl | O_NONBLOCK) < 0 || fcntl(fd, F_SETFD, FD_CLOEXEC) < 0) {
        snprintf(err, err_size, "modbus server: descriptor %d: %s", fd, strerror(errno));
        return -1;
    }
    return 0;
}

/* A socket of its own on cfg->listen:cfg->port.  The fd, or -1 with err. */
static int open_listener(const cfg_modbus_server *cfg, char *err, size_t err_size)
{
    struct sockaddr_in sa;
    memset(&sa, 0, sizeof sa);
    sa.sin_family = AF_INET;
    sa.sin_port = htons(cfg->port);
    sa.sin_addr.s_addr = htonl(INADDR_ANY);
    if (cfg->listen[0] != '\0' && inet_pton(AF_INET, cfg->listen, &sa.sin_addr) != 1) {
        snprintf(err, err_size, "modbus server: listen address '%s' is not a numeric IPv4 address",
                 cfg->listen);
        return -1;
    }
    int fd = socket(AF_INET, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
    int one = 1;
    if (fd < 0 || setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one) < 0 ||
        bind(fd, (struct sockaddr *)&sa, sizeof sa) < 0 || listen(fd, SOMAXCONN) < 0) {
        snprintf(err, err_size, "modbus server: listen on %s:%u: %s",
                 cfg->listen[0] ? cfg->listen : "0.0.0.0", cfg->port, strerror(errno));
        if (fd >= 0)
            close(fd);
        return -1;
    }
    return fd;
}

mbs_server *mbs_create(const cfg_modbus_server *cfg, const regmap *map, int listen_fd,
                       char *err, size_t err_size)
{
    const uint32_t n_regs = map->n_regs;
    mbs_server *s = NULL;
    if (cfg->max_clients > MBS_MAX_CLIENTS)
        snprintf(err, err_size, "modbus server: max_clients %u is more than %d", cfg->max_clients,
                 MBS_MAX_CLIENTS);
    else if (n_regs == 0 || n_regs > 65536)
        snprintf(err, err_size, "modbus server: a map of %u registers cannot be served", n_regs);
    else if (!(s = calloc(1, sizeof *s)))
        snprintf(err, err_size, "modbus server: out of memory");
    if (!s) {
        if (listen_fd >= 0) /* owned from the call on */
            close(listen_fd);
        return NULL;
    }
    s->listen_fd = listen_fd;
    s->map = map;
    s->spare_fd = -1;
    s->unit_id = cfg->unit_id;
    s->n_regs = n_regs;
    s->max_clients = cfg->max_clients;
    /* not positive, NaN or absurdly long: no idle timeout */
    if (cfg->idle_timeout > 0 && cfg->idle_timeout < 1e9)
        s->idle_ns = (int64_t)llround(cfg->idle_timeout * 1e9);
    /* +1 each so that max_clients == 0 (refuse everyone) is no special case */
    s->clients = calloc((size_t)s->max_clients + 1, sizeof *s->clients);
    if (s->clients) /* before any failure: mbs_destroy closes fds >= 0 */
        for (uint32_t i = 0; i < s->max_clients; i++)
            s->clients[i].fd = -1;
    s->pfd = calloc((size_t)s->max_clients + 1, sizeof *s->pfd);
    s->pfd_slot = calloc((size_t)s->max_clients + 1, sizeof *s->pfd_slot);
    s->image = mbs_image_create(map);
    if (!s->clients || !s->pfd || !s->pfd_slot || !s->image) {
        snprintf(err, err_size, "modbus server: out of memory for %u clients", s->max_clients);
        mbs_destroy(s);
        return NULL;
    }

    if (listen_fd >= 0 ? adopt_listener(listen_fd, err, err_size) != 0
                       : (s->listen_fd = open_listener(cfg, err, err_size)) < 0) {
        mbs_destroy(s);
        return NULL;
    }
    struct sockaddr_storage ss;
    socklen_t sl = sizeof ss;
    if (getsockname(s->listen_fd, (struct sockaddr *)&ss, &sl) < 0) {
        snprintf(err, err_size, "modbus server: getsockname: %s", strerror(errno));
        mbs_destroy(s);
        return NULL;
    }
    s->port = ntohs(ss.ss_family == AF_INET6 ? ((struct sockaddr_in6 *)&ss)->sin6_port
                                             : ((struct sockaddr_in *)&ss)->sin_port);
    format_address(&ss, s->address, sizeof s->address);
    /* Out of descriptors, a pending connection would keep the listening
     * socket readable forever; this one is closed to accept and close it. */
    s->spare_fd = open("/dev/null", O_RDONLY | O_CLOEXEC);
    return s;
}

void mbs_destroy(mbs_server *s)
{
    if (!s)
        return;
    if (s->clients)
        for (uint32_t i = 0; i < s->max_clients; i++)
            if (s->clients[i].fd >= 0)
                close(s->clients[i].fd);
    if (s->listen_fd >= 0)
        close(s->listen_fd);
    if (s->spare_fd >= 0)
        close(s->spare_fd);
    free(s->clients);
    free(s->pfd);
    free(s->pfd_slot);
    mbs_image_destroy(s->image);
    free(s);
}

void mbs_publish(mbs_server *s, const fkfd_snapshot *snap)
{
    mbs_image_publish(s->image, snap);
}

int mbs_port(mbs_server *s)
{
    return s->port;
}

const char *mbs_address(mbs_server *s)
{
    return s->address;
}

void mbs_counters(mbs_server *s, struct mbs_counters *out)
{
#define GET(x) atomic_load_explicit(&s->x, memory_order_relaxed)
    out->requests = GET(requests);
    out->replies = GET(replies);
    out->exc_function = GET(exc_function);
    out->exc_address = GET(exc_address);
    out->exc_value = GET(exc_value);
    out->exc_busy = GET(exc_busy);
    out->wrong_unit = GET(wrong_unit);
    out->bad_frames = GET(bad_frames);
    out->clients_accepted = GET(accepted);
    out->clients_refused = GET(refused);
    out->clients_timed_out = GET(timed_out);
    out->clients_evicted = GET(evicted);
    out->clients_unwritable = GET(unwritable);
    out->clients_closed = GET(closed);
    out->clients_now = (uint32_t)GET(clients_now);
#undef GET
}

void mbs_stats(mbs_server *s, server_stats *out)
{
    struct mbs_counters c;
    mbs_counters(s, &c);
    *out = (server_stats){
        .requests = c.requests,
        .exceptions = c.exc_function + c.exc_address + c.exc_value + c.exc_busy,
        .accepted = c.clients_accepted,
        .refused = c.clients_refused,
        .timed_out = c.clients_timed_out,
        .evicted = c.clients_evicted,
        .bad_frames = c.bad_frames,
        .wrong_unit = c.wrong_unit,
        .clients = c.clients_now,
    };
}

static void drop_client(mbs_server *s, mbs_client *c, atomic_uint_fast64_t *why)
{
    close(c->fd);
    c->fd = -1;
    c->len = 0;
    atomic_fetch_sub_explicit(&s->clients_now, 1, memory_order_relaxed);
    count(why);
}

/* The whole reply in one non-blocking send, or the client goes: a
 * client that does not read its replies must not stall everyone else,
 * and half a reply would desynchronise it anyway. */
static int send_reply(mbs_server *s, mbs_client *c, const uint8_t *buf, size_t n)
{
    ssize_t w;
    do
        w = send(c->fd, buf, n, MSG_NOSIGNAL | MSG_DONTWAIT);
    while (w < 0 && errno == EINTR);
    if (w == (ssize_t)n)
        return 0;
    if (w >= 0 || errno == EAGAIN || errno == EWOULDBLOCK) {
        pr_limited(&s->slow_log, LOG_LVL_NOTICE,
                   "modbus server: %s does not read its replies, closed", c->peer);
        drop_client(s, c, &s->unwritable);
    } else
        drop_client(s, c, &s->closed);
    return -1;
}

static void put16(uint8_t *p, unsigned v)
{
    p[0] = (uint8_t)(v >> 8);
    p[1] = (uint8_t)v;
}

static int send_exception(mbs_server *s, mbs_client *c, const uint8_t *req, int code)
{
    uint8_t rsp[9];
    memcpy(rsp, req, 4);        /* transaction and protocol id */
    put16(rsp + 4, 3);
    rsp[6] = req[6];
    rsp[7] = (uint8_t)(req[7] | 0x80);
    rsp[8] = (uint8_t)code;
    switch (code) {
    case EXC_ILLEGAL_FUNCTION: count(&s->exc_function); break;
    case EXC_ILLEGAL_ADDRESS: count(&s->exc_address); break;
    case EXC_ILLEGAL_VALUE: count(&s->exc_value); break;
    default: count(&s->exc_busy); break;
    }
    return send_reply(s, c, rsp, sizeof rsp);
}

/* One complete ADU of `n` bytes.  Returns -1 if the client was closed. */
static int answer(mbs_server *s, mbs_client *c, const uint8_t *req, size_t n)
{
    count(&s->requests);
    /* Another unit id gets silence, the serial-line convention (a slave
     * ignores frames addressed to another): a master set up for the wrong
     * device sees timeouts, never this device's data as if it were that
     * one's.  libmodbus' modbus_reply would answer any unit id over TCP. */
    if (req[6] != s->unit_id) {
        count(&s->wrong_unit);
        return 0;
    }
    const uint8_t *pdu = req + MBAP_HEADER;
    const size_t pdu_len = n - MBAP_HEADER;
    const uint8_t fc = pdu[0];
    if (fc != 3 && fc != 4)
        return send_exception(s, c, req, EXC_ILLEGAL_FUNCTION);
    if (pdu_len != 5)
        return send_exception(s, c, req, EXC_ILLEGAL_VALUE);
    const uint32_t addr = (uint32_t)pdu[1] << 8 | pdu[2];
    const uint32_t qty = (uint32_t)pdu[3] << 8 | pdu[4];
    /* the order of the Modbus specification's checks: quantity, then range */
    if (qty < 1 || qty > READ_MAX_QUANTITY)
        return send_exception(s, c, req, EXC_ILLEGAL_VALUE);
    if (addr + qty > s->n_regs)
        return send_exception(s, c, req, EXC_ILLEGAL_ADDRESS);

    uint16_t regs[READ_MAX_QUANTITY];
    uint64_t block;
    /* one call: every register of the reply from the same block */
    if (mbs_image_read(s->image, addr, qty, regs, &block) != 0)
        return send_exception(s, c, req, EXC_BUSY);
    if (addr < REGMAP_HEADER_REGS) {
        /* the server's counters as they are now, this request counted */
        server_stats st;
        mbs_stats(s, &st);
        regmap_encode_server(s->map, &st, addr, qty, regs);
    }

    uint8_t rsp[9 + 2 * READ_MAX_QUANTITY];
    memcpy(rsp, req, 4);
    put16(rsp + 4, 3 + 2 * qty);
    rsp[6] = req[6];
    rsp[7] = fc;
    rsp[8] = (uint8_t)(2 * qty);
    for (uint32_t i = 0; i < qty; i++)
        put16(rsp + 9 + 2 * i, regs[i]);
    if (send_reply(s, c, rsp, 9 + 2 * qty))
        return -1;
    count(&s->replies);
    return 0;
}

/* Answer every complete request in the buffer; keep a partial one. */
static void serve_input(mbs_server *s, mbs_client *c, int64_t now)
{
    size_t off = 0;
    while (c->len - off >= MBAP_HEADER) {
        const uint8_t *h = c->in + off;
        unsigned proto = (unsigned)h[2] << 8 | h[3];
        unsigned length = (unsigned)h[4] << 8 | h[5];
        /* checked on the header alone, before waiting for the body: a
         * garbage length must not make us wait for bytes never coming */
        if (proto != 0 || length < MBAP_MIN_LENGTH || length > MBAP_MAX_LENGTH) {
            count(&s->bad_frames);
            pr_limited(&s->bad_log, LOG_LVL_NOTICE,
                       "modbus server: %s sent a bad frame (protocol %u, length %u), closed",
                       c->peer, proto, length);
            drop_client(s, c, &s->closed);
            return;
        }
        size_t total = 6 + (size_t)length;
        if (c->len - off < total)
            break;
        c->last_request_ns = now;
        if (answer(s, c, h, total))
            return;
        off += total;
    }
    if (off) {
        memmove(c->in, c->in + off, c->len - off);
        c->len = (uint16_t)(c->len - off);
    }
}

static void read_client(mbs_server *s, mbs_client *c, int64_t now)
{
    /* At most one buffer's worth per wake-up, so a client streaming
     * requests gets its turn like the others and no more.  The buffer
     * never stays full: a full one holds a complete (maximal) ADU. */
    ssize_t r;
    do
        r = recv(c->fd, c->in + c->len, sizeof c->in - c->len, 0);
    while (r < 0 && errno == EINTR);
    if (r == 0 || (r < 0 && errno != EAGAIN && errno != EWOULDBLOCK)) {
        drop_client(s, c, &s->closed);
        return;
    }
    if (r < 0)
        return;
    c->len = (uint16_t)(c->len + r);
    serve_input(s, c, now);
}

/* A free slot, or the one of the client that has gone longest without a
 * complete request, closed to make room: every slot held by idle or
 * slowly polling clients must not lock every new client out (16 idle
 * connections would for idle_timeout, one request each every while for
 * good).  A client that polls keeps its slot as long as others are more
 * idle than it.  NULL only with max_clients 0. */
static mbs_client *free_slot(mbs_server *s, int64_t now)
{
    mbs_client *oldest = NULL;
    for (uint32_t k = 0; k < s->max_clients; k++) {
        mbs_client *c = &s->clients[k];
        if (c->fd < 0)
            return c;
        if (!oldest || c->last_request_ns < oldest->last_request_ns)
            oldest = c;
    }
    if (oldest) {
        pr_limited(&s->evict_log, LOG_LVL_NOTICE,
                   "modbus server: %u clients connected; %s, idle %.1f s, closed to make room "
                   "for a new one", s->max_clients, oldest->peer,
                   (double)(now - oldest->last_request_ns) / 1e9);
        drop_client(s, oldest, &s->evicted);
    }
    return oldest;
}

static void accept_clients(mbs_server *s, int64_t now)
{
    for (int i = 0; i < ACCEPTS_PER_WAKE; i++) {
        struct sockaddr_storage peer; /* IPv6 too: an inherited socket may be */
        socklen_t peer_len = sizeof peer;
        int fd = accept4(s->listen_fd, (struct sockaddr *)&peer, &peer_len,
                         SOCK_NONBLOCK | SOCK_CLOEXEC);
        if (fd < 0) {
            if (errno == EINTR || errno == ECONNABORTED)
                continue;
            if (errno == EMFILE || errno == ENFILE) {
                count(&s->refused);
                pr_limited(&s->refuse_log, LOG_LVL_WARNING,
                           "modbus server: out of file descriptors, refusing a client");
                if (s->spare_fd >= 0) {
                    close(s->spare_fd);
                    fd = accept(s->listen_fd, NULL, NULL);
                    if (fd >= 0)
                        close(fd);
                    s->spare_fd = open("/dev/null", O_RDONLY | O_CLOEXEC);
                } else {
                    /* nothing to close: stop polling the listener a while */
                    s->accept_pause_until_ns = now + 100000000LL;
                }
            }
            return; /* EAGAIN: no more pending; anything else: next wake-up */
        }
        mbs_client *c = free_slot(s, now);
        if (!c) {
            /* max_clients 0: accepted and closed at once, so that the
             * client sees the close instead of hanging in the backlog */
            close(fd);
            count(&s->refused);
            pr_limited(&s->refuse_log, LOG_LVL_WARNING,
                       "modbus server: max_clients is %u, refusing a client", s->max_clients);
            continue;
        }
        int one = 1;
        /* replies are single small segments: do not wait for an ACK */
        setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
        c->fd = fd;
        c->len = 0;
        c->last_request_ns = now;
        format_address(&peer, c->peer, sizeof c->peer);
        pr_debug("modbus server: client %s connected", c->peer);
        count(&s->accepted);
        atomic_fetch_add_explicit(&s->clients_now, 1, memory_order_relaxed);
    }
}

void mbs_run(mbs_server *s, const atomic_int *stop)
{
    while (!atomic_load(stop)) {
        int64_t now = clock_mono_ns();
        nfds_t n = 0;
        int listening = now >= s->accept_pause_until_ns;
        s->pfd[0].fd = listening ? s->listen_fd : -1;
        s->pfd[0].events = POLLIN;
        s->pfd[0].revents = 0;
        for (uint32_t k = 0; k < s->max_clients; k++)
            if (s->clients[k].fd >= 0) {
                s->pfd[n + 1].fd = s->clients[k].fd;
                s->pfd[n + 1].events = POLLIN;
                s->pfd[n + 1].revents = 0;
                s->pfd_slot[n++] = k;
            }
        int rc = poll(s->pfd, n + 1, POLL_MS);
        if (rc < 0 && errno != EINTR) {
            pr_err("modbus server: poll: %s", strerror(errno));
            /* a pause, not a spin, until whatever broke poll() passes */
            clock_sleep_until(clock_mono_ns() + POLL_MS * 1000000LL, stop);
            continue;
        }
        now = clock_mono_ns();
        for (nfds_t i = 0; rc > 0 && i < n; i++) {
            mbs_client *c = &s->clients[s->pfd_slot[i]];
            short ev = s->pfd[i + 1].revents;
            /* POLLHUP with data still unread: read it, recv says 0 after */
            if (ev & (POLLIN | POLLHUP | POLLERR))
                read_client(s, c, now);
        }
        if (rc > 0 && (s->pfd[0].revents & POLLIN))
            accept_clients(s, now);
        if (s->idle_ns)
            for (uint32_t k = 0; k < s->max_clients; k++) {
                mbs_client *c = &s->clients[k];
                if (c->fd >= 0 && now - c->last_request_ns > s->idle_ns) {
                    pr_debug("modbus server: client %s idle, closed", c->peer);
                    drop_client(s, c, &s->timed_out);
                }
            }
    }
}
