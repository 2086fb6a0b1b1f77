/*
 * modbus_poll.c - the Modbus client driver: one thread per link, owning the
 * link's only modbus_t (libmodbus contexts are not thread-safe).
 *
 * Every poll_period, on an absolute CLOCK_MONOTONIC schedule, it issues
 * the link's planned reads and turns each good reply into one sample per
 * sensor, timestamped at the middle of its request-reply exchange (less
 * the link's latency; sample_time), whose times it counts.  Errors are
 * counted and never stop the thread.  A late reply, or a request's own
 * reply behind a stale one, must not be read as the answer to the next
 * request (the link would stay one reply behind for good): on TCP a reply
 * that came after a timeout is thrown away before the next request, and
 * after a bad reply (a stale one's transaction id) the link waits, one
 * response timeout at most, for the request's own reply and throws it
 * away (mbfd_drain); a serial line, with no transaction id, waits so after a
 * timeout too.  Exception replies are a live device saying no; anything
 * else drops the connection and reconnects with exponential backoff,
 * which only a reply resets (a plant that accepts connections and never
 * answers is retried ever more slowly, not at once).  The journal gets
 * one line when a link goes down and one when it replies again, and its
 * reply failures through modbus_report.h.  Nothing blocks longer than
 * the response timeout (or a drain's timeout and byte timeout), sleeps
 * and connects are cut into slices so that the stop flag is seen within
 * CLOCK_SLICE_NS, and mb_wake ends a wait for a reply on TCP at once.
 * The descriptor libmodbus sees is kept below FD_SETSIZE (modbus_fd.h).
 */
#include "modbus_poll.h"

#include "clock.h"
#include "linkstats.h"
#include "log.h"
#include "modbus_fd.h"
#include "modbus_report.h"

#include <errno.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* between bytes of one reply: short, since a reply arrives all at once
 * on TCP and back to back on a serial line */
#define MB_BYTE_TIMEOUT_NS 50000000LL
#define NS_PER_S 1000000000LL

struct mb_link {
    char name[CFG_NAME_MAX];
    enum mb_link_type type;
    int64_t period_ns, reconnect_max_ns;
    fkfd_sink sink;
    mb_plan plan;
    modbus_t *ctx;
    mb_fd fd;               /* the descriptor ctx is lent */
    const char *host;       /* the configuration's: it outlives us */
    uint16_t port;
    int64_t timeout_ns, byte_timeout_ns; /* libmodbus's, and a drain's */
    int64_t latency_ns;     /* subtracted from a sample's stamp (sample_time) */
    const mb_request *timed_out; /* TCP: its reply may still come (poll_once) */
    int64_t timed_out_ns;        /* when it was sent */
    int ever_connected;     /* the first connect is not a reconnect */
    int down_logged;        /* in an outage that was logged: one line per outage */
    int64_t down_since_ns;
    unsigned attempts;      /* connects tried since the last reply */
    unsigned timeouts_in_row;
    mb_report report;
    uint16_t regs[MB_MAX_READ];
    link_counters ctr;
};

#define mb_log(l, level, fmt, ...) LOG_AT(level, "modbus %s: " fmt, (l)->name, ##__VA_ARGS__)

static int stopped(const atomic_int *stop)
{
    return atomic_load_explicit(stop, memory_order_relaxed) != 0;
}

enum mb_error_class mb_classify(int errnum)
{
    if (errnum == ETIMEDOUT) return MB_ERR_TIMEOUT;
    if (errnum >= EMBXILFUN && errnum <= EMBXGTAR) return MB_ERR_EXCEPTION;
    if (errnum >= MODBUS_ENOBASE) return MB_ERR_BAD_DATA;
    return MB_ERR_CONNECTION;
}

static void set_timeout(modbus_t *ctx, int (*set)(modbus_t *, uint32_t, uint32_t), int64_t ns)
{
    set(ctx, (uint32_t)(ns / NS_PER_S), (uint32_t)(ns % NS_PER_S / 1000));
}

static modbus_t *new_context(const cfg_link *link, char *err, size_t err_size)
{
    const mb_link_cfg *c = mb_link_of(link);
    modbus_t *ctx;
    if (link->bus_type == MB_TCP) {
        /* only its framing: the connection is ours (mbfd_tcp_connect) */
        char port[8];
        snprintf(port, sizeof port, "%u", (unsigned)c->port);
        ctx = modbus_new_tcp_pi(c->host, port);
    } else {
        ctx = modbus_new_rtu(c->device, (int)c->baud, c->parity, c->data_bits, c->stop_bits);
    }
    if (!ctx && link->bus_type == MB_TCP) {
        snprintf(err, err_size, "link %s: host %s port %u: %s", link->name, c->host,
                 (unsigned)c->port, modbus_strerror(errno));
    } else if (!ctx) {
        snprintf(err, err_size, "link %s: device %s, %u baud, parity %c, %u data, %u stop bits: %s",
                 link->name, c->device, (unsigned)c->baud, c->parity ? c->parity : '?',
                 (unsigned)c->data_bits, (unsigned)c->stop_bits, modbus_strerror(errno));
    }
    return ctx;
}

void *mb_init(const cfg_link *link, const cfg_sensor *const *sensors, uint32_t n, fkfd_sink sink,
              char *err, size_t err_size)
{
    const mb_link_cfg *c = mb_link_of(link);
    if (!sink.add_sample) {
        snprintf(err, err_size, "link %s: no sink", link->name);
        return NULL;
    }
    if (!(c->poll_period > 0) || !(c->timeout > 0) || c->poll_period > 86400 ||
        c->timeout > 3600 || !(c->latency >= -10 && c->latency <= 10)) {
        snprintf(err, err_size,
                 "link %s: poll_period %g s must be in (0, 86400], timeout %g s in (0, 3600], "
                 "latency %g s in [-10, 10]",
                 link->name, c->poll_period, c->timeout, c->latency);
        return NULL;
    }

    struct mb_link *l = calloc(1, sizeof *l);
    if (!l) {
        snprintf(err, err_size, "link %s: out of memory", link->name);
        return NULL;
    }
    snprintf(l->name, sizeof l->name, "%s", link->name);
    /* while descriptors are low: later ones may not be (modbus_fd.h) */
    if (mbfd_init(&l->fd) < 0) {
        snprintf(err, err_size, "link %s: /dev/null: %s", link->name, strerror(errno));
        mb_fini(l);
        return NULL;
    }
    l->host = c->host;
    l->port = c->port;
    l->type = (enum mb_link_type)link->bus_type;
    l->sink = sink;
    l->latency_ns = (int64_t)(c->latency * NS_PER_S);
    l->period_ns = (int64_t)(c->poll_period * NS_PER_S);
    if (l->period_ns < 1000000) l->period_ns = 1000000;
    /* backoff starts at the poll period; a ceiling below it means "retry
     * every poll period" */
    l->reconnect_max_ns = link->reconnect_max > c->poll_period && link->reconnect_max < 86400
                              ? (int64_t)(link->reconnect_max * NS_PER_S)
                              : l->period_ns;

    if (mb_plan_build(&l->plan, link, sensors, n, err, err_size) < 0) {
        mb_fini(l);
        return NULL;
    }
    for (uint32_t i = 0; i < l->plan.n_requests; i++) {
        unsigned u = l->plan.requests[i].unit_id;
        /* 0 is broadcast on a serial line: nobody answers a read to it */
        if (l->type == MB_RTU && (u < 1 || u > 247)) {
            snprintf(err, err_size, "link %s: unit id %u is not 1..247 on a serial link",
                     link->name, u);
            mb_fini(l);
            return NULL;
        }
    }

    l->ctx = new_context(link, err, err_size);
    if (!l->ctx) {
        mb_fini(l);
        return NULL;
    }
    /* we flush and reconnect ourselves, and know why */
    modbus_set_error_recovery(l->ctx, MODBUS_ERROR_RECOVERY_NONE);
    int64_t timeout_ns = (int64_t)(c->timeout * NS_PER_S);
    if (timeout_ns < 1000000) timeout_ns = 1000000; /* libmodbus refuses 0 */
    l->timeout_ns = timeout_ns; /* a connect waits as long (as libmodbus's own would) */
    l->byte_timeout_ns = timeout_ns < MB_BYTE_TIMEOUT_NS ? timeout_ns : MB_BYTE_TIMEOUT_NS;
    set_timeout(l->ctx, modbus_set_response_timeout, timeout_ns);
    set_timeout(l->ctx, modbus_set_byte_timeout, l->byte_timeout_ns);
    return l;
}

static void close_link(struct mb_link *l)
{
    l->timed_out = NULL;
    /* never modbus_close: it would free the slot's number */
    mbfd_park(&l->fd);
    modbus_set_socket(l->ctx, -1);
    atomic_store(&l->ctr.connected, 0);
}

/* An outage begins: said once, however many connects fail or bring no
 * reply before the device answers again (replied). */
static void outage(struct mb_link *l, const char *fmt, const char *why, const atomic_int *stop)
{
    if (l->down_logged) return;
    if (!stopped(stop)) /* mb_wake's shutdown is no lost connection */
        LOG_AT(LOG_LVL_WARNING, fmt, l->name, why);
    l->down_logged = 1;
    l->down_since_ns = clock_mono_ns();
}

static void link_down(struct mb_link *l, const char *why, const atomic_int *stop)
{
    close_link(l);
    l->timeouts_in_row = 0;
    outage(l, "modbus %s: connection lost (%s), reconnecting", why, stop);
}

/* The device answered (a value, an exception, a late reply). */
static void replied(struct mb_link *l)
{
    l->timeouts_in_row = 0;
    if (l->down_logged)
        mb_log(l, LOG_LVL_NOTICE, "replying again after %.1f s down, %u connection attempt%s",
               (double)(clock_mono_ns() - l->down_since_ns) / 1e9, l->attempts,
               l->attempts == 1 ? "" : "s");
    l->down_logged = 0;
    l->attempts = 0;
}

/* The connection, in the link's slot below FD_SETSIZE: libmodbus never
 * sees another descriptor. */
static int connect_link(struct mb_link *l, const atomic_int *stop, char *why, size_t why_size)
{
    int s;
    if (l->type == MB_TCP) {
        s = mbfd_tcp_connect(&l->fd, l->host, l->port, l->timeout_ns, stop, why,
                             why_size);
    } else if (modbus_connect(l->ctx) < 0) {
        snprintf(why, why_size, "%s", modbus_strerror(errno));
        return -1;
    } else {
        /* libmodbus opened the device (no select() in that) */
        s = mbfd_adopt(&l->fd, modbus_get_socket(l->ctx), why, why_size);
    }
    modbus_set_socket(l->ctx, s);
    return s < 0 ? -1 : 0;
}

static int link_up(struct mb_link *l, const atomic_int *stop)
{
    char why[160];
    l->attempts++;
    if (connect_link(l, stop, why, sizeof why) < 0) {
        outage(l, "modbus %s: cannot connect (%s), will retry", why, stop);
        return -1;
    }
    /* bytes left over from before (serial lines keep them) */
    modbus_flush(l->ctx);
    /* in an outage a reconnect is no news (a frozen plant accepts them):
     * the first reply is (replied); the first connect ever is */
    if (l->ever_connected && l->down_logged)
        mb_log(l, LOG_LVL_DEBUG, "connected (attempt %u), waiting for a reply", l->attempts);
    else
        mb_log(l, LOG_LVL_NOTICE, "connected");
    if (l->ever_connected) link_count(&l->ctr.reconnects, 1);
    l->ever_connected = 1;
    l->timeouts_in_row = 0;
    atomic_store(&l->ctr.connected, 1);
    return 0;
}

/* When the values of an exchange from t_req (request about to be sent) to
 * t_rep (reply read) were sampled: the device read them somewhere between,
 * and with nothing known of where, the middle is off by at most half the
 * exchange either way; the reply's own time would be late by all of the
 * reply's way back and the device's time to answer (for a moving process,
 * rate x that of bias against a bus that stamps on arrival, like CAN).
 * The link's latency moves it for a device known to sample elsewhere. */
static int64_t sample_time(const struct mb_link *l, int64_t t_req, int64_t t_rep)
{
    return t_req + (t_rep - t_req) / 2 - l->latency_ns;
}

static void deliver(struct mb_link *l, const mb_request *r, int64_t t_ns)
{
    for (uint32_t k = 0; k < r->n_items; k++) {
        const mb_item *it = &l->plan.items[r->first + k];
        fkfd_sample s = {.t_ns = t_ns,
                         .sensor = it->sensor,
                         .value = mbd_decode(l->regs + it->offset, &it->format)};
        if (l->sink.add_sample(l->sink.ctx, &s) == 0)
            link_count(&l->ctr.samples, 1);
        else
            link_count(&l->ctr.dropped, 1);
    }
}

/* After a bad reply (on a serial line, a timeout too): what the device
 * still sends for that request is read and thrown away (modbus_fd.h,
 * mbfd_drain), for at most a response timeout.  Returns the bytes thrown
 * away (*first_ns: when the first came), -1 if the connection went. */
static int resync(struct mb_link *l, const atomic_int *stop, int64_t *first_ns)
{
    return mbfd_drain(&l->fd, l->type == MB_TCP, l->timeout_ns, l->byte_timeout_ns, stop,
                      first_ns);
}

/* "unit 1 function 3 address 100 (2 registers): " + what */
static void trouble(struct mb_link *l, const mb_request *r, enum mb_trouble kind,
                    const char *fmt, ...) __attribute__((format(printf, 4, 5)));
static void trouble(struct mb_link *l, const mb_request *r, enum mb_trouble kind,
                    const char *fmt, ...)
{
    char what[256];
    int n = snprintf(what, sizeof what, "unit %u function %u address %u (%u register%s): ",
                     (unsigned)r->unit_id, (unsigned)r->function, (unsigned)r->address,
                     (unsigned)r->count, r->count == 1 ? "" : "s");
    va_list ap;
    va_start(ap, fmt);
    if (n > 0 && (size_t)n < sizeof what) vsnprintf(what + n, sizeof what - (size_t)n, fmt, ap);
    va_end(ap);
    mbr_trouble(&l->report, l->name, clock_mono_ns(), kind, what);
}

static double ms(int64_t ns)
{
    return (double)ns / 1e6;
}

/* One pass over the plan.  Returns -1 if the connection was dropped;
 * *any_reply says whether the device answered anything (a value, an
 * exception or a late reply), *clean whether all it said were values. */
static int poll_once(struct mb_link *l, const atomic_int *stop, int *any_reply, int *clean)
{
    /* unit ids that timed out in this pass: their other reads would only
     * time out too, and a dead device on a serial bus must not hold the
     * thread for one timeout per request */
    uint8_t silent[256 / 8] = {0};
    *clean = 1;

    for (uint32_t i = 0; i < l->plan.n_requests; i++) {
        const mb_request *r = &l->plan.requests[i];
        if (stopped(stop)) return 0;
        if (silent[r->unit_id / 8] & (1u << (r->unit_id % 8))) continue;

        /* a TCP request that timed out: a reply that came since is late,
         * not this request's (a later one still is caught by its
         * transaction id: bad data) */
        if (l->timed_out && modbus_flush(l->ctx) > 0) {
            *any_reply = 1;
            replied(l);
            trouble(l, l->timed_out, MB_TR_LATE, "reply later than the %.0f ms timeout "
                    "(within %.0f ms), discarded", ms(l->timeout_ns),
                    ms(clock_mono_ns() - l->timed_out_ns));
        }
        l->timed_out = NULL;

        modbus_set_slave(l->ctx, r->unit_id);
        link_count(&l->ctr.requests, 1);
        int64_t t_req = clock_mono_ns();
        int rc = r->function == 4
                     ? modbus_read_input_registers(l->ctx, r->address, r->count, l->regs)
                     : modbus_read_registers(l->ctx, r->address, r->count, l->regs);
        int e = errno;
        int64_t t_ns = clock_mono_ns(), t_late = 0;
        if (rc == r->count) {
            link_count(&l->ctr.responses, 1);
            link_count_exchange(&l->ctr, t_ns - t_req);
            *any_reply = 1;
            replied(l);
            deliver(l, r, sample_time(l, t_req, t_ns));
            continue;
        }
        if (rc >= 0) e = EMBBADDATA; /* libmodbus checks the count; belt and braces */
        *clean = 0;

        switch (mb_classify(e)) {
        case MB_ERR_TIMEOUT: {
            link_count(&l->ctr.timeouts, 1);
            silent[r->unit_id / 8] |= (uint8_t)(1u << (r->unit_id % 8));
            if (l->type == MB_TCP) {
                /* a late reply is seen before the next request, which
                 * costs no wait: a stopped device is not polled slower */
                l->timed_out = r;
                l->timed_out_ns = t_req;
                if (++l->timeouts_in_row >= MB_TCP_TIMEOUTS_RECONNECT) {
                    link_down(l, "no reply to several requests in a row", stop);
                    return -1;
                }
                break;
            }
            /* a serial line has no transaction id: a late reply would be
             * taken for the next request's, with another register's
             * values, so it is waited for */
            int late = resync(l, stop, &t_late);
            if (late < 0) {
                link_down(l, strerror(errno), stop);
                return -1;
            }
            if (stopped(stop)) return 0;
            if (late > 0) {
                *any_reply = 1;
                replied(l);
                trouble(l, r, MB_TR_LATE, "reply after %.0f ms (timeout %.0f ms), discarded",
                        ms(t_late - t_req), ms(l->timeout_ns));
            } else { /* nothing else would say it: a serial link is never "lost" */
                trouble(l, r, MB_TR_SILENT, "no reply within %.0f ms", ms(l->timeout_ns));
            }
            break;
        }
        case MB_ERR_EXCEPTION:
            link_count(&l->ctr.exceptions, 1);
            *any_reply = 1;
            replied(l);
            trouble(l, r, MB_TR_EXCEPTION, "exception %d (%s)", e - MODBUS_ENOBASE,
                    modbus_strerror(e));
            break;
        case MB_ERR_BAD_DATA: {
            link_count(&l->ctr.bad_data, 1);
            int n = resync(l, stop, &t_late);
            if (n < 0) {
                link_down(l, strerror(errno), stop);
                return -1;
            }
            if (stopped(stop)) return 0;
            trouble(l, r, MB_TR_BAD, "bad reply (%s), discarded%s", modbus_strerror(e),
                    n > 0 ? " with what followed it" : "");
            break;
        }
        case MB_ERR_CONNECTION:
            link_down(l, modbus_strerror(e), stop);
            return -1;
        }
    }
    return 0;
}

void mb_run(void *inst, const atomic_int *stop)
{
    struct mb_link *l = inst;
    int64_t next = clock_mono_ns();
    /* backoff starts at the poll period (mb_init keeps the ceiling above it) */
    clock_backoff backoff;
    clock_backoff_init(&backoff, l->period_ns, l->reconnect_max_ns);

    if (l->plan.n_requests == 0) {
        mb_log(l, LOG_LVL_WARNING, "no sensors, nothing to poll");
        while (!clock_sleep_until(clock_mono_ns() + CLOCK_SLICE_NS, stop)) {
        }
        return;
    }

    while (!stopped(stop)) {
        if (!atomic_load(&l->ctr.connected)) {
            if (clock_sleep_until(next, stop)) break;
            if (link_up(l, stop) < 0) {
                next = clock_mono_ns() + clock_backoff_next(&backoff);
                continue;
            }
            next = clock_mono_ns();
        }

        /* a connection is no success: a frozen plant accepts them and
         * never answers; only a reply starts the backoff again */
        int any_reply = 0, clean = 1;
        int rc = poll_once(l, stop, &any_reply, &clean);
        if (any_reply) clock_backoff_reset(&backoff);
        if (rc == 0 && clean && any_reply) mbr_clean(&l->report, l->name, clock_mono_ns());
        if (rc < 0) {
            next = clock_mono_ns() + clock_backoff_next(&backoff);
            continue;
        }

        /* absolute schedule: no drift; an overrun skips the cycles it
         * ate into rather than bursting to catch up */
        next += l->period_ns;
        int64_t now = clock_mono_ns();
        if (now >= next) {
            int64_t missed = (now - next) / l->period_ns + 1;
            link_count(&l->ctr.skipped, (uint64_t)missed);
            next += missed * l->period_ns;
        }
        if (clock_sleep_until(next, stop)) break;
    }

    close_link(l);
}

void mb_fini(void *inst)
{
    struct mb_link *l = inst;
    if (!l) return;
    if (l->ctx) modbus_free(l->ctx); /* its socket is the slot (or -1) */
    mbfd_fini(&l->fd);
    mb_plan_free(&l->plan);
    free(l);
}

void mb_wake(void *inst)
{
    struct mb_link *l = inst;
    mbfd_wake(&l->fd);
}

void mb_counters(void *inst, link_stats *out)
{
    struct mb_link *l = inst;
    link_counters_get(&l->ctr, out);
}
