/*
 * status.c - see status.h.  A Modbus TCP client of one request at a
 * time: send the 12-byte request, wait for the 7-byte MBAP header and the
 * PDU it announces, check every field against the request.
 */
#include "status.h"

#include "clock.h"
#include "fkf.h"
#include "mbs_config.h"
#include "snapshot.h"
#include "words.h"

#include <arpa/inet.h>
#include <ctype.h>
#include <errno.h>
#include <fcntl.h>
#include <inttypes.h>
#include <math.h>
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <stdarg.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#define READ_MAX 125           /* registers per request: the PDU limit */
#define FC_READ_INPUT 4
#define MBAP_HEADER 7

typedef struct client {
    int fd;
    uint16_t tid;              /* transaction id of the last request */
    uint8_t unit;
    int64_t timeout_ns;
    const char *peer;
    char *err;
    size_t err_size;
} client;

static int fail(const client *c, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

/* "PEER: what", always -1 */
static int fail(const client *c, const char *fmt, ...)
{
    int n = snprintf(c->err, c->err_size, "%s: ", c->peer);
    if (n >= 0 && (size_t)n < c->err_size) {
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(c->err + n, c->err_size - (size_t)n, fmt, ap);
        va_end(ap);
    }
    return -1;
}

/* strerror in the lower case of the messages around it */
static const char *errno_words(int e, char *buf, size_t size)
{
    snprintf(buf, size, "%s", strerror(e));
    if (buf[0] && isupper((unsigned char)buf[0]) && !isupper((unsigned char)buf[1]))
        buf[0] = (char)tolower((unsigned char)buf[0]);
    return buf;
}

static int fail_errno(const client *c, const char *what, int e)
{
    char buf[128];
    if (what)
        return fail(c, "%s: %s", what, errno_words(e, buf, sizeof buf));
    return fail(c, "%s", errno_words(e, buf, sizeof buf));
}

static double seconds(int64_t ns)
{
    return (double)ns / 1e9;
}

/* ---- the address ---- */

int mbs_status_address(const fkfd_config *cfg, const char *arg, char *host, size_t host_size,
                       uint16_t *port, char *err, size_t err_size)
{
    const cfg_modbus_server *mbs = mbs_config_of(cfg);
    if (!mbs) {
        snprintf(err, err_size, "%s: no modbus_server group in this build's schema", cfg->file);
        return MBS_STATUS_NO_MAP;
    }
    if (!arg && !mbs->enabled) {
        snprintf(err, err_size,
                 "%s: modbus_server.enabled is false: this configuration serves no register "
                 "map (give HOST:PORT to read one served elsewhere)", cfg->file);
        return MBS_STATUS_NO_MAP;
    }
    /* a server on every address (or the default) is read on loopback */
    const char *def_host =
        mbs->listen[0] == '\0' || strcmp(mbs->listen, "0.0.0.0") == 0 ? "127.0.0.1" : mbs->listen;
    const char *colon = arg ? strrchr(arg, ':') : NULL;
    size_t host_len = arg ? (colon ? (size_t)(colon - arg) : strlen(arg)) : 0;
    if (host_len == 0)
        snprintf(host, host_size, "%s", def_host);
    else if (host_len < host_size && host_len < 256)
        snprintf(host, host_size, "%.*s", (int)host_len, arg);
    else {
        snprintf(err, err_size, "--status %.40s...: the host name is too long", arg);
        return MBS_STATUS_BAD_ADDRESS;
    }
    *port = mbs->port;
    if (colon) {
        char *end = NULL;
        errno = 0;
        long p = strtol(colon + 1, &end, 10);
        if (!isdigit((unsigned char)colon[1]) || *end != '\0' || errno || p < 1 || p > 65535) {
            snprintf(err, err_size, "--status %s: '%s' is not a TCP port (1..65535)", arg,
                     colon + 1);
            return MBS_STATUS_BAD_ADDRESS;
        }
        *port = (uint16_t)p;
    }
    return MBS_STATUS_OK;
}

/* ---- the connection ---- */

/* Wait for events on c->fd until deadline (CLOCK_MONOTONIC ns): 1 ready,
 * 0 timed out, -1 error (errno). */
static int wait_fd(const client *c, short events, int64_t deadline)
{
    for (;;) {
        int64_t left = deadline - clock_mono_ns();
        if (left <= 0)
            return 0;
        struct pollfd p = {.fd = c->fd, .events = events};
        int rc = poll(&p, 1, (int)((left + 999999) / 1000000));
        if (rc > 0)
            return 1;
        if (rc < 0 && errno != EINTR)
            return -1;
    }
}

static int connect_to(client *c, const char *host, uint16_t port)
{
    struct addrinfo hints = {.ai_family = AF_INET, .ai_socktype = SOCK_STREAM}, *ai = NULL;
    char service[8];
    snprintf(service, sizeof service, "%u", port);
    int rc = getaddrinfo(host, service, &hints, &ai);
    if (rc != 0)
        return fail(c, "cannot resolve '%s': %s", host,
                    rc == EAI_SYSTEM ? strerror(errno) : gai_strerror(rc));
    c->fd = socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
    if (c->fd < 0) {
        int e = errno;
        freeaddrinfo(ai);
        return fail_errno(c, "socket", e);
    }
    /* non-blocking only while connecting, so that the connect has a
     * timeout; every later wait is a poll with a deadline */
    rc = connect(c->fd, ai->ai_addr, ai->ai_addrlen);
    int e = errno;
    freeaddrinfo(ai);
    if (rc != 0 && e != EINPROGRESS)
        return fail_errno(c, NULL, e);
    if (rc != 0) {
        int w = wait_fd(c, POLLOUT, clock_mono_ns() + c->timeout_ns);
        if (w == 0)
            return fail(c, "no connection within %g s", seconds(c->timeout_ns));
        if (w < 0)
            return fail_errno(c, "poll", errno);
        socklen_t len = sizeof e;
        if (getsockopt(c->fd, SOL_SOCKET, SO_ERROR, &e, &len) != 0)
            return fail_errno(c, "getsockopt", errno);
        if (e)
            return fail_errno(c, NULL, e);
    }
    int flags = fcntl(c->fd, F_GETFL);
    if (flags < 0 || fcntl(c->fd, F_SETFL, flags & ~O_NONBLOCK) != 0)
        return fail_errno(c, "fcntl", errno);
    int one = 1;
    setsockopt(c->fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
    return 0;
}

/* Exactly n bytes of the reply, by deadline. */
static int recv_all(client *c, uint8_t *buf, size_t n, int64_t deadline)
{
    size_t got = 0;
    while (got < n) {
        int w = wait_fd(c, POLLIN, deadline);
        if (w == 0)
            return fail(c, "no reply within %g s (is unit id %u the server's?)",
                        seconds(c->timeout_ns), c->unit);
        if (w < 0)
            return fail_errno(c, "poll", errno);
        ssize_t r = recv(c->fd, buf + got, n - got, 0);
        if (r == 0)
            return fail(c, got || n != MBAP_HEADER
                               ? "the server closed the connection in the middle of a reply"
                               : "the server closed the connection (at its max_clients?)");
        if (r < 0) {
            if (errno == EINTR || errno == EAGAIN)
                continue;
            return fail_errno(c, NULL, errno);
        }
        got += (size_t)r;
    }
    return 0;
}

static const char *exception_name(int code)
{
    switch (code) {
    case 1: return "illegal function";
    case 2: return "illegal data address";
    case 3: return "illegal data value";
    case 4: return "server device failure";
    case 5: return "acknowledge";
    case 6: return "server busy";
    case 8: return "memory parity error";
    case 10: return "gateway path unavailable";
    case 11: return "gateway target failed to respond";
    default: return "unknown exception";
    }
}

/* FC 4 of qty registers from addr into out: 0; the exception code (> 0)
 * if the server answered with one; -1 with err on anything else. */
static int read_input(client *c, uint16_t addr, uint16_t qty, uint16_t *out)
{
    c->tid++;
    const uint8_t req[12] = {(uint8_t)(c->tid >> 8), (uint8_t)c->tid, 0, 0, 0, 6, c->unit,
                             FC_READ_INPUT, (uint8_t)(addr >> 8), (uint8_t)addr,
                             (uint8_t)(qty >> 8), (uint8_t)qty};
    size_t sent = 0;
    while (sent < sizeof req) {
        ssize_t w = send(c->fd, req + sent, sizeof req - sent, MSG_NOSIGNAL);
        if (w < 0 && errno == EINTR)
            continue;
        if (w < 0)
            return fail_errno(c, "send", errno);
        sent += (size_t)w;
    }
    const int64_t deadline = clock_mono_ns() + c->timeout_ns;
    uint8_t h[MBAP_HEADER];
    if (recv_all(c, h, sizeof h, deadline))
        return -1;
    const unsigned tid = (unsigned)h[0] << 8 | h[1], proto = (unsigned)h[2] << 8 | h[3];
    const unsigned length = (unsigned)h[4] << 8 | h[5];
    if (proto != 0)
        return fail(c, "not a Modbus TCP reply (protocol id %u)", proto);
    if (length < 3 || length > 254)
        return fail(c, "a reply with MBAP length %u", length);
    uint8_t pdu[253];
    if (recv_all(c, pdu, length - 1, deadline))
        return -1;
    if (tid != c->tid)
        return fail(c, "a reply to transaction %u, expected %u", tid, c->tid);
    if (h[6] != c->unit)
        return fail(c, "a reply from unit id %u, asked unit id %u", h[6], c->unit);
    if (pdu[0] == (FC_READ_INPUT | 0x80))
        return pdu[1] ? pdu[1] : fail(c, "exception 0 (not a Modbus exception code)");
    if (pdu[0] != FC_READ_INPUT)
        return fail(c, "a reply with function code %u to a read of input registers", pdu[0]);
    if (pdu[1] != 2 * qty || length != 3u + 2u * qty)
        return fail(c, "a reply of %u bytes (MBAP length %u) to a read of %u registers", pdu[1],
                    length, qty);
    for (unsigned i = 0; i < qty; i++)
        out[i] = (uint16_t)(pdu[2 + 2 * i] << 8 | pdu[3 + 2 * i]);
    return 0;
}

/* ---- the map ---- */

/* Every entry of map that lies within regs[0, n_regs) into out. */
static void decode(const regmap *map, const uint16_t *regs, uint32_t n_regs, mbs_status *out)
{
    for (uint32_t i = 0; i < map->n_entries; i++) {
        const rm_entry *e = &map->entries[i];
        if ((uint32_t)e->address + e->registers > n_regs)
            continue;
        const uint16_t *r = regs + e->address;
        uint32_t u = 0;
        double f = 0;
        switch ((enum rm_type)e->type) {
        case RM_U16: u = r[0]; break;
        case RM_U32: u = words_get_u32(r, map->word_order); break;
        case RM_F32: f = words_get_f32(r, map->word_order); break;
        }
        mbs_status_sensor *s = e->index < CFG_MAX_SENSORS ? &out->sensors[e->index] : NULL;
        const int st = e->index < CFG_MAX_STATES;
        mbs_status_link *l = e->index < CFG_MAX_LINKS ? &out->links[e->index] : NULL;
        switch ((enum rm_field)e->field) {
        case RM_MAGIC: out->magic = u; break;
        case RM_VERSION: out->version = u; break;
        case RM_BLOCK: out->block = u; break;
        case RM_TIME_S: out->time_s = u; break;
        case RM_TIME_MS: out->time_ms = u; break;
        case RM_STATUS: out->status = u; break;
        case RM_N_STATES: out->n_states = u; break;
        case RM_N_SENSORS: out->n_sensors = u; break;
        case RM_ROWS_USED: out->rows_used = u; break;
        case RM_ROWS_REJECTED: out->rows_rejected = u; break;
        case RM_ROWS_SKIPPED: out->rows_skipped = u; break;
        case RM_FLAGS: out->flags = u; break;
        case RM_CHI2: out->chi2 = f; break;
        case RM_BLOCK_ERRORS: out->block_errors = u; break;
        case RM_ERROR: out->error = u; break;
        case RM_SRV_CLIENTS: out->srv_clients = u; break;
        case RM_SRV_ACCEPTED: out->srv_accepted = u; break;
        case RM_SRV_REFUSED: out->srv_refused = u; break;
        case RM_SRV_TIMED_OUT: out->srv_timed_out = u; break;
        case RM_SRV_EVICTED: out->srv_evicted = u; break;
        case RM_SRV_BAD_FRAMES: out->srv_bad_frames = u; break;
        case RM_SRV_WRONG_UNIT: out->srv_wrong_unit = u; break;
        case RM_SRV_EXCEPTIONS: out->srv_exceptions = u; break;
        case RM_N_LINKS: out->n_links = u; break;
        case RM_LATE: out->late = u; break;
        case RM_DROPPED: out->dropped = u; break;
        case RM_OVERFLOW: out->overflow = u; break;
        case RM_CLOCK_STEPS: out->clock_steps = u; break;
        case RM_STATE: if (st) out->state[e->index] = f; break;
        case RM_STATE_SD: if (st) out->state_sd[e->index] = f; break;
        case RM_S_CORRECTED: if (s) s->corrected = f; break;
        case RM_S_CORRECTED_SD: if (s) s->corrected_sd = f; break;
        case RM_S_RAW: if (s) s->raw = f; break;
        case RM_S_BIAS: if (s) s->bias = f; break;
        case RM_S_BIAS_SD: if (s) s->bias_sd = f; break;
        case RM_S_DRIFT: if (s) s->drift = f; break;
        case RM_S_DRIFT_SD: if (s) s->drift_sd = f; break;
        case RM_S_GAIN: if (s) s->gain = f; break;
        case RM_S_GAIN_SD: if (s) s->gain_sd = f; break;
        case RM_S_W: if (s) s->w = f; break;
        case RM_S_STATUS: if (s) s->status = u; break;
        case RM_S_ROWS: if (s) s->rows = u; break;
        case RM_S_RECONCILED: if (s) s->reconciled = f; break;
        case RM_S_RECONCILED_SD: if (s) s->reconciled_sd = f; break;
        case RM_COV: break;
        case RM_L_CONNECTED: if (l) l->connected = u; break;
        case RM_L_REQUESTS: if (l) l->requests = u; break;
        case RM_L_RESPONSES: if (l) l->responses = u; break;
        case RM_L_TIMEOUTS: if (l) l->timeouts = u; break;
        case RM_L_EXCEPTIONS: if (l) l->exceptions = u; break;
        case RM_L_BAD_DATA: if (l) l->bad_data = u; break;
        case RM_L_RECONNECTS: if (l) l->reconnects = u; break;
        case RM_L_SAMPLES: if (l) l->samples = u; break;
        case RM_L_DROPPED: if (l) l->dropped = u; break;
        case RM_L_SKIPPED: if (l) l->skipped = u; break;
        case RM_L_EXCHANGES: if (l) l->exchanges = u; break;
        case RM_L_EXCHANGE_MEAN: if (l) l->exchange_mean_us = u; break;
        case RM_L_EXCHANGE_MAX: if (l) l->exchange_max_us = u; break;
        case RM_TRAILER_BLOCK: out->trailer_block = u; break;
        case RM_COMMON: if (e->index < CFG_MAX_COMMON) out->common[e->index] = f; break;
        case RM_COMMON_SD: if (e->index < CFG_MAX_COMMON) out->common_sd[e->index] = f; break;
        }
    }
}

/* An exception in answer to a read of [addr, addr + qty): what it means
 * here. */
static int fail_exception(const client *c, int code, uint32_t addr, uint32_t n_regs)
{
    if (code == 6)
        return fail(c, "exception 6 (server busy: no block estimated yet)");
    if (code == 2 && addr == 0)
        return fail(c, "exception 2 (illegal data address): no %d-register header there: not an "
                    "fkfd map?", REGMAP_HEADER_REGS);
    if (code == 2)
        return fail(c, "exception 2 (illegal data address) at register %" PRIu32 ": the map is "
                    "shorter than this configuration's %" PRIu32 " registers: a different "
                    "configuration?", addr, n_regs);
    if (code == 1)
        return fail(c, "exception 1 (illegal function): it serves no input registers: not an "
                    "fkfd map?");
    return fail(c, "exception %d (%s)", code, exception_name(code));
}

/* One read of the whole map into regs: 0, or -1 with err. */
static int read_map(client *c, const fkfd_config *cfg, const regmap *map, uint16_t *regs,
                    mbs_status *out)
{
    const uint32_t n_regs = map->n_regs;
    int rc = read_input(c, 0, REGMAP_HEADER_REGS, regs);
    if (rc)
        return rc < 0 ? -1 : fail_exception(c, rc, 0, n_regs);
    decode(map, regs, REGMAP_HEADER_REGS, out);
    if (out->magic != REGMAP_MAGIC)
        return fail(c, "not an fkfd map (magic 0x%04" PRIX32 ", expected 0x%04X)", out->magic,
                    REGMAP_MAGIC);
    if (out->version != REGMAP_VERSION)
        return fail(c, "map version %" PRIu32 ", expected %d", out->version, REGMAP_VERSION);
    if (out->n_states != cfg->n_states || out->n_sensors != cfg->n_sensors ||
        out->n_links != cfg->n_links)
        return fail(c, "the map has %" PRIu64 " registers (%" PRIu32 " states, %" PRIu32
                    " sensors, %" PRIu32 " links), this configuration gives %" PRIu32 " (%"
                    PRIu32 " states, %" PRIu32 " sensors, %" PRIu32
                    " links): a different configuration?",
                    regmap_size(out->n_states, out->n_sensors, out->n_links), out->n_states,
                    out->n_sensors, out->n_links, n_regs, cfg->n_states, cfg->n_sensors,
                    cfg->n_links);
    for (uint32_t a = REGMAP_HEADER_REGS; a < n_regs; a += READ_MAX) {
        uint32_t qty = n_regs - a < READ_MAX ? n_regs - a : READ_MAX;
        rc = read_input(c, (uint16_t)a, (uint16_t)qty, regs + a);
        if (rc)
            return rc < 0 ? -1 : fail_exception(c, rc, a, n_regs);
    }
    decode(map, regs, n_regs, out);
    return 0;
}

int mbs_status_read(const fkfd_config *cfg, const regmap *map, const char *host, uint16_t port,
                    double timeout_s, mbs_status *out, char *err, size_t err_size)
{
    memset(out, 0, sizeof *out);
    snprintf(out->peer, sizeof out->peer, "%s:%u", host, port);
    const cfg_modbus_server *mbs = mbs_config_of(cfg);
    client c = {.fd = -1, .unit = mbs ? mbs->unit_id : 1, .peer = out->peer, .err = err,
                .err_size = err_size};
    c.timeout_ns = timeout_s > 0 && timeout_s < 3600 ? (int64_t)llround(timeout_s * 1e9)
                                                     : (int64_t)(MBS_STATUS_TIMEOUT * 1e9);
    if (map->n_regs < REGMAP_HEADER_REGS + 2 || map->n_regs > 65536)
        return fail(&c, "a map of %" PRIu32 " registers cannot be read", map->n_regs);
    uint16_t *regs = calloc(map->n_regs, sizeof *regs);
    if (!regs)
        return fail(&c, "out of memory for %" PRIu32 " registers", map->n_regs);
    int rc = connect_to(&c, host, port);
    for (unsigned t = 1; rc == 0 && t <= MBS_STATUS_TRIES; t++) {
        rc = read_map(&c, cfg, map, regs, out);
        if (rc == 0 && out->block == out->trailer_block) {
            out->reads = t;
            break;
        }
        if (rc == 0 && t == MBS_STATUS_TRIES)
            rc = fail(&c, "no consistent block in %d reads of the map: a block was published "
                      "during each (the last: header block %" PRIu32 ", trailer block %" PRIu32
                      ")", MBS_STATUS_TRIES, out->block, out->trailer_block);
    }
    if (c.fd >= 0)
        close(c.fd);
    free(regs);
    return rc == 0 ? 0 : -1;
}

/* ---- the table ---- */

const char *mbs_status_block_words(uint32_t status)
{
    switch (status) {
    case 0: return "ok";
    case 1: return "degraded";
    case 2: return "forecast only";
    case 3: return "inconsistent";
    case SNAP_STATUS_FAILED: return "not estimated";
    default: return "unknown";
    }
}

const char *mbs_status_sensor_words(uint32_t bits, char *buf, size_t size)
{
    static const struct { uint32_t bit; const char *word; } words[] = {
        {SENSOR_STALE, "stale"},         {SENSOR_REJECTED, "rejected"},
        {SENSOR_FAULTY, "faulty"},       {SENSOR_OUT_OF_RANGE, "out of range"},
        {SENSOR_NO_DATA, "no data"},     {SENSOR_SUBSTITUTED, "substituted"},
        {SENSOR_READMITTED, "re-admitted"}, {SENSOR_STEP, "bias step"},
    };
    size_t n = 0;
    buf[0] = '\0';
    uint32_t known = 0;
    for (size_t i = 0; i < sizeof words / sizeof words[0]; i++) {
        known |= words[i].bit;
        if (bits & words[i].bit && n < size)
            n += (size_t)snprintf(buf + n, size - n, "%s%s", n ? ", " : "", words[i].word);
    }
    if (bits & ~known && n < size)
        snprintf(buf + n, size - n, "%sbits 0x%" PRIx32, n ? ", " : "", bits & ~known);
    if (!bits)
        snprintf(buf, size, "ok");
    return buf;
}

/* Decimals that show sd to two significant digits (value to the same
 * place); -1: print both in exponent notation. */
static int decimals(double v, double sd)
{
    if (!isfinite(v) || !isfinite(sd))
        return 4;
    if (sd <= 0)
        return fabs(v) >= 1e7 || (v != 0 && fabs(v) < 1e-4) ? -1 : 4;
    /* a float's 0.01 is 0.00999999977: it still shows as 0.010 */
    int d = 1 - (int)floor(log10(sd) + 1e-6);
    if (d > 6 || fabs(v) >= 1e9 || sd >= 1e9)
        return -1;
    return d < 0 ? 0 : d;
}

static void fmt_num(char *buf, size_t size, double v, int d)
{
    if (!isfinite(v))
        snprintf(buf, size, "%s", isnan(v) ? "nan" : v > 0 ? "inf" : "-inf");
    else if (d < 0)
        snprintf(buf, size, "%.2e", v);
    else
        snprintf(buf, size, "%.*f", d, v);
}

/* A value +- sd cell: its two numbers, or a word in their place (sd ""). */
typedef struct pm {
    char v[32], sd[32];
} pm;

static void fmt_pm(pm *p, double v, double sd)
{
    int d = decimals(v, sd);
    fmt_num(p->v, sizeof p->v, v, d);
    fmt_num(p->sd, sizeof p->sd, sd, d);
}

static void fmt_word(pm *p, const char *word)
{
    snprintf(p->v, sizeof p->v, "%s", word);
    p->sd[0] = '\0';
}

/* A number's width before its decimal point and from it on: the numbers
 * of a column are aligned on the point. */
typedef struct num_w {
    int i, f;
} num_w;

static num_w num_split(const char *s)
{
    const char *dot = strchr(s, '.');
    int n = (int)strlen(s);
    return dot ? (num_w){(int)(dot - s), n - (int)(dot - s)} : (num_w){n, 0};
}

static void num_widen(num_w *w, const char *s)
{
    num_w x = num_split(s);
    if (x.i > w->i)
        w->i = x.i;
    if (x.f > w->f)
        w->f = x.f;
}

static void num_print(FILE *out, const char *s, num_w w)
{
    num_w x = num_split(s);
    fprintf(out, "%*s%s%*s", w.i - x.i, "", s, w.f - x.f, "");
}

static int max_i(int a, int b)
{
    return a > b ? a : b;
}

/* A column of pm cells under a title. */
typedef struct pm_col {
    const char *title;
    num_w v, sd;
    int width;
} pm_col;

static void col_widen(pm_col *c, const pm *p)
{
    if (p->sd[0]) {
        num_widen(&c->v, p->v);
        num_widen(&c->sd, p->sd);
    }
    int numbers = c->v.i + c->v.f + ((c->sd.i + c->sd.f) ? 4 + c->sd.i + c->sd.f : 0);
    c->width = max_i(c->width, max_i(numbers, (int)strlen(c->title)));
    if (!p->sd[0])
        c->width = max_i(c->width, (int)strlen(p->v));
}

static void col_print(FILE *out, const pm *p, const pm_col *c)
{
    if (!p->sd[0]) {
        fprintf(out, "%-*s", c->width, p->v);
        return;
    }
    num_print(out, p->v, c->v);
    fputs(" +- ", out);
    num_print(out, p->sd, c->sd);
    int n = c->v.i + c->v.f + 4 + c->sd.i + c->sd.f;
    if (n < c->width)
        fprintf(out, "%*s", c->width - n, "");
}

static void print_block(const mbs_status *st, double now_s, FILE *out)
{
    fprintf(out, "fkfd at %s: block %" PRIu32 ", ", st->peer, st->block);
    if (st->time_s) {
        time_t t = (time_t)st->time_s;
        struct tm tm;
        char when[32];
        gmtime_r(&t, &tm);
        strftime(when, sizeof when, "%Y-%m-%d %H:%M:%S", &tm);
        fprintf(out, "%s.%03" PRIu32 " UTC", when, st->time_ms);
        double age = now_s - ((double)st->time_s + st->time_ms / 1000.0);
        if (now_s > 0 && age >= -0.5)
            fprintf(out, " (%.1f s ago)", age < 0 ? 0.0 : age);
        else if (now_s > 0)
            fprintf(out, " (%.1f s ahead of this clock)", -age);
    } else {
        fputs("no wall-clock time", out);
    }
    fprintf(out, "\nstatus: %s", mbs_status_block_words(st->status));
    if (st->status == SNAP_STATUS_FAILED)
        fprintf(out, " (the core refused the block: %s)", fkf_strerror(-(int)st->error));
    else if (st->status > 3)
        fprintf(out, " (%" PRIu32 ")", st->status);
    fprintf(out, "; rows used %" PRIu32 ", rejected %" PRIu32 ", skipped %" PRIu32
            "; chi2 %.2f\n", st->rows_used, st->rows_rejected, st->rows_skipped, st->chi2);
    fprintf(out, "blocks not estimated since start: %" PRIu32 "\n", st->block_errors);
    fprintf(out, "modbus server: %" PRIu32 " clients connected; %" PRIu32 " accepted, %" PRIu32
            " refused, %" PRIu32 " closed idle, %" PRIu32 " closed to make room; %" PRIu32
            " bad frames, %" PRIu32 " requests for another unit id, %" PRIu32
            " answered with an exception\n",
            st->srv_clients, st->srv_accepted, st->srv_refused, st->srv_timed_out,
            st->srv_evicted, st->srv_bad_frames, st->srv_wrong_unit, st->srv_exceptions);
    fprintf(out, "samples lost since start: %" PRIu32 " dropped by the links, %" PRIu32
            " late, %" PRIu32 " over block capacity; wall-clock steps: %" PRIu32 "\n",
            st->dropped, st->late, st->overflow, st->clock_steps);
}

/* Up or DOWN first: a link down is what an operator looks for. */
static void print_links(const fkfd_config *cfg, const mbs_status *st, FILE *out)
{
    /* cfg->links holds at most CFG_MAX_LINKS, as st->links */
    const uint32_t n = cfg->n_links;
    uint32_t up = 0;
    for (uint32_t i = 0; i < n; i++)
        up += st->links[i].connected != 0;
    fprintf(out, "links: %" PRIu32 " of %" PRIu32 " up\n", up, n);
    int w = 0;
    for (uint32_t i = 0; i < n; i++) {
        int len = (int)strlen(cfg->links[i].name);
        w = len > w ? len : w;
    }
    for (uint32_t i = 0; i < n; i++) {
        const mbs_status_link *l = &st->links[i];
        fprintf(out, "  %-*s  %-4s  %" PRIu32 " samples, %" PRIu32 " dropped; %" PRIu32
                " requests, %" PRIu32 " replies, %" PRIu32 " timeouts, %" PRIu32
                " exceptions, %" PRIu32 " bad data, %" PRIu32 " reconnects, %" PRIu32
                " polls skipped",
                w, cfg->links[i].name, l->connected ? "up" : "DOWN", l->samples, l->dropped,
                l->requests, l->responses, l->timeouts, l->exceptions, l->bad_data,
                l->reconnects, l->skipped);
        /* a polled link's exchanges (the time its samples' stamps are the
         * middle of); a bus that listens has none */
        if (l->exchanges)
            fprintf(out, "; %" PRIu32 " exchanges, mean %.3g ms, max %.3g ms", l->exchanges,
                    l->exchange_mean_us / 1e3, l->exchange_max_us / 1e3);
        fputc('\n', out);
    }
}

static void print_states(const fkfd_config *cfg, const mbs_status *st, FILE *out)
{
    uint32_t n = cfg->n_states; /* a clamp cppcheck 2.10 reads right (cfg_parse_group) */
    if (n > CFG_MAX_STATES)
        n = CFG_MAX_STATES;
    pm cell[CFG_MAX_STATES];
    pm_col col = {.title = "value +- sd"};
    int name_w = (int)strlen("state"), units = 0;
    for (uint32_t i = 0; i < n; i++) {
        fmt_pm(&cell[i], st->state[i], st->state_sd[i]);
        col_widen(&col, &cell[i]);
        name_w = max_i(name_w, (int)strlen(cfg->states[i].name));
        units |= cfg->states[i].unit[0] != '\0';
    }
    fprintf(out, "\n%-*s  %-*s%s\n", name_w, "state", col.width, col.title,
            units ? "  unit" : "");
    for (uint32_t i = 0; i < n; i++) {
        fprintf(out, "%-*s  ", name_w, cfg->states[i].name);
        col_print(out, &cell[i], &col);
        if (units)
            fprintf(out, "  %s", cfg->states[i].unit);
        fputc('\n', out);
    }
}

/* The common factors, after the states (a plant with some). */
static void print_common(const fkfd_config *cfg, const mbs_status *st, FILE *out)
{
    uint32_t n = cfg->n_common; /* (as in print_states) */
    if (n > CFG_MAX_COMMON)
        n = CFG_MAX_COMMON;
    if (n == 0)
        return;
    pm cell[CFG_MAX_COMMON];
    pm_col col = {.title = "value +- sd"};
    int name_w = (int)strlen("common factor"), units = 0;
    for (uint32_t i = 0; i < n; i++) {
        fmt_pm(&cell[i], st->common[i], st->common_sd[i]);
        col_widen(&col, &cell[i]);
        name_w = max_i(name_w, (int)strlen(cfg->common[i].name));
        units |= cfg->common[i].unit[0] != '\0';
    }
    fprintf(out, "\n%-*s  %-*s%s\n", name_w, "common factor", col.width, col.title,
            units ? "  unit" : "");
    for (uint32_t i = 0; i < n; i++) {
        fprintf(out, "%-*s  ", name_w, cfg->common[i].name);
        col_print(out, &cell[i], &col);
        if (units)
            fprintf(out, "  %s", cfg->common[i].unit);
        fputc('\n', out);
    }
}

static void print_sensors(const fkfd_config *cfg, const mbs_status *st, FILE *out)
{
    uint32_t k = cfg->n_sensors; /* (as in print_states) */
    if (k > CFG_MAX_SENSORS)
        k = CFG_MAX_SENSORS;
    enum { CORR, RECON, OFFSET, DRIFT, GAIN, N_COLS };
    pm_col col[N_COLS] = {{.title = "corrected +- sd"}, {.title = "reconciled +- sd"},
                          {.title = "offset now +- sd"},
                          {.title = "drift +- sd (/s)"}, {.title = "gain +- sd"}};
    pm(*cell)[N_COLS] = calloc(k ? k : 1, sizeof *cell);
    char(*w_txt)[16] = calloc(k ? k : 1, sizeof *w_txt);
    if (!cell || !w_txt) {
        free(cell);
        free(w_txt);
        fputs("(out of memory for the sensor table)\n", out);
        return;
    }
    int name_w = (int)strlen("sensor"), unit_w = 0;
    num_w w_w = {1, 0};
    for (uint32_t j = 0; j < k; j++) {
        const cfg_sensor *cs = &cfg->sensors[j];
        const mbs_status_sensor *s = &st->sensors[j];
        fmt_pm(&cell[j][CORR], s->corrected, s->corrected_sd);
        fmt_pm(&cell[j][RECON], s->reconciled, s->reconciled_sd);
        if (cs->reference)
            fmt_word(&cell[j][OFFSET], "reference");
        else if (cs->bias_col >= 0 || cs->drift_col >= 0 || cs->n_common)
            fmt_pm(&cell[j][OFFSET], s->bias, s->bias_sd);
        else
            fmt_word(&cell[j][OFFSET], "-");
        if (cs->drift_col >= 0)
            fmt_pm(&cell[j][DRIFT], s->drift, s->drift_sd);
        else
            fmt_word(&cell[j][DRIFT], "-");
        if (cs->gain_col >= 0)
            fmt_pm(&cell[j][GAIN], s->gain, s->gain_sd);
        else
            fmt_word(&cell[j][GAIN], "-");
        for (int f = 0; f < N_COLS; f++)
            col_widen(&col[f], &cell[j][f]);
        if (isfinite(s->w))
            snprintf(w_txt[j], sizeof w_txt[j], "%.2f", s->w);
        else
            snprintf(w_txt[j], sizeof w_txt[j], "-");
        num_widen(&w_w, w_txt[j]);
        name_w = max_i(name_w, (int)strlen(cs->name));
        unit_w = max_i(unit_w, (int)strlen(cs->unit));
    }
    /* a column's words ("-") may have been measured before its numbers */
    for (uint32_t j = 0; j < k; j++)
        for (int f = 0; f < N_COLS; f++)
            col_widen(&col[f], &cell[j][f]);
    if (unit_w)
        unit_w = max_i(unit_w, (int)strlen("unit"));
    const int ww = w_w.i + w_w.f;

    fprintf(out, "\n%-*s", name_w, "sensor");
    if (unit_w)
        fprintf(out, "  %-*s", unit_w, "unit");
    for (int f = 0; f < N_COLS; f++)
        fprintf(out, "  %-*s", col[f].width, col[f].title);
    fprintf(out, "  %*s  status\n", ww, "w");
    for (uint32_t j = 0; j < k; j++) {
        char words[96];
        fprintf(out, "%-*s", name_w, cfg->sensors[j].name);
        if (unit_w)
            fprintf(out, "  %-*s", unit_w, cfg->sensors[j].unit);
        for (int f = 0; f < N_COLS; f++) {
            fputs("  ", out);
            col_print(out, &cell[j][f], &col[f]);
        }
        fputs("  ", out);
        num_print(out, w_txt[j], w_w);
        fprintf(out, "  %s\n",
                mbs_status_sensor_words(st->sensors[j].status, words, sizeof words));
    }
    free(cell);
    free(w_txt);
}

void mbs_status_print(const fkfd_config *cfg, const mbs_status *st, double now_s, FILE *out)
{
    print_block(st, now_s, out);
    print_links(cfg, st, out);
    print_states(cfg, st, out);
    print_common(cfg, st, out);
    print_sensors(cfg, st, out);
}

int mbs_status_run(const fkfd_config *cfg, const char *arg, FILE *out, char *err,
                   size_t err_size)
{
    char host[256];
    uint16_t port;
    int rc = mbs_status_address(cfg, arg, host, sizeof host, &port, err, err_size);
    if (rc != MBS_STATUS_OK)
        return rc;
    regmap map;
    char why[CFG_ERROR_MAX];
    if (regmap_build(&map, cfg, why, sizeof why) != 0) {
        snprintf(err, err_size, "%s: %s", cfg->file, why);
        return MBS_STATUS_NO_MAP;
    }
    mbs_status *st = malloc(sizeof *st);
    if (!st) {
        regmap_free(&map);
        snprintf(err, err_size, "out of memory");
        return MBS_STATUS_FAILED;
    }
    rc = mbs_status_read(cfg, &map, host, port, MBS_STATUS_TIMEOUT, st, err, err_size);
    if (rc == 0)
        mbs_status_print(cfg, st, clock_wall_s(), out);
    free(st);
    regmap_free(&map);
    return rc == 0 ? MBS_STATUS_OK : MBS_STATUS_FAILED;
}
