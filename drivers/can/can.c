/*
 * can.c - the SocketCAN driver (can.h).  The thread owns one CAN_RAW
 * socket: kernel filters from the configured ids (so the thread wakes
 * only for frames it decodes), CAN FD when the link says so, error frames
 * for bus-off, controller problems and restarts, kernel receive
 * timestamps and the receive-queue drop count as ancillary data.  The
 * controller's state (error-active, -warning, -passive, bus-off) follows
 * its error frames; each change of it is logged, being what an operator
 * must see and rare by nature (a burst beyond CAN_STATE_LINES in
 * CAN_STATE_WINDOW_NS goes through the rate limiter), while error frames
 * that change nothing are rate-limited.  The
 * socket is non-blocking and waited on with poll() in CAN_SLICE_MS
 * slices, so the stop flag is seen promptly.  An interface that goes
 * down (ENETDOWN) or away (ENODEV) closes the socket; the thread then
 * retries with bounded backoff and re-binds once the interface is back
 * and up, touching nothing but its own socket.
 */
#include "can.h"

#include "can_decode.h"
#include "clock.h"
#include "linkstats.h"
#include "log.h"

#include <errno.h>
#include <linux/can.h>
#include <linux/can/error.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#define NS_PER_S 1000000000LL
/* frames read per wake-up before looking at the stop flag again */
#define CAN_BATCH 256
/* frames taken by one recvmmsg: one system call (and one reading of the
 * clocks) for what is queued, not three per frame; in user-mode Linux,
 * where each is a trip through ptrace, that set the frame rate */
#define CAN_RX_FRAMES 64
#define CAN_RX_CTRL (CMSG_SPACE(sizeof(struct timespec)) + CMSG_SPACE(sizeof(uint32_t)))

/* recvmmsg's buffers, made once per link (no allocation per frame) */
typedef struct {
    struct mmsghdr mh[CAN_RX_FRAMES];
    struct iovec iov[CAN_RX_FRAMES];
    struct canfd_frame f[CAN_RX_FRAMES];
    char ctrl[CAN_RX_FRAMES][CAN_RX_CTRL];
} can_rx;
/* state changes logged one by one in a window; more go to the limiter */
#define CAN_STATE_LINES 10
#define CAN_STATE_WINDOW_NS (10 * NS_PER_S)

/* the controller's state, from its error frames */
enum can_state { CAN_ST_ACTIVE, CAN_ST_WARNING, CAN_ST_PASSIVE, CAN_ST_BUSOFF };
static const char *const can_state_name[] = {"error-active", "error-warning", "error-passive",
                                             "bus-off"};

typedef struct can_sig {
    uint32_t sensor;
    canid_t id;              /* with CAN_EFF_FLAG if extended */
    cd_signal sig;
    int has_mux;
    cd_signal mux;
    uint32_t mux_value;
} can_sig;

struct can_link {
    char name[CFG_NAME_MAX];
    char ifname[CAN_IFNAME_MAX];
    int fd_frames;
    int64_t reconnect_max_ns;
    fkfd_sink sink;
    uint32_t n_sigs, n_filters;
    can_sig *sigs;
    struct can_filter *filters;
    int sock;
    int ever_bound;          /* the first bind is not a reconnect */
    int down_logged;         /* one log line per outage, not per attempt */
    uint32_t last_ovfl;      /* SO_RXQ_OVFL is cumulative per socket */
    enum can_state state;
    int64_t state_since_ns;
    int64_t state_win_ns;    /* the window of the state lines */
    unsigned state_lines;    /* logged in it */
    log_limit err_lim, state_lim, bad_lim;
    link_counters ctr;       /* no timeouts or skipped polls on CAN */
    can_rx rx;
};

#define can_log(l, level, fmt, ...) LOG_AT(level, "can %s: " fmt, (l)->name, ##__VA_ARGS__)

static int stopped(const atomic_int *stop)
{
    return atomic_load_explicit(stop, memory_order_relaxed) != 0;
}

void *can_init(const cfg_link *cl, const cfg_sensor *const *sensors, uint32_t n, fkfd_sink sink,
               char *err, size_t err_size)
{
    const can_link_cfg *c = can_link_of(cl);
    struct can_link *l = calloc(1, sizeof *l);
    if (!l) {
        snprintf(err, err_size, "link %s: out of memory", cl->name);
        return NULL;
    }
    snprintf(l->name, sizeof l->name, "%s", cl->name);
    snprintf(l->ifname, sizeof l->ifname, "%.*s", (int)sizeof l->ifname - 1, c->interface);
    l->fd_frames = c->fd;
    l->reconnect_max_ns = (int64_t)(cl->reconnect_max * NS_PER_S);
    l->sink = sink;
    l->sock = -1;
    l->sigs = calloc(n ? n : 1, sizeof *l->sigs);
    l->filters = calloc(n ? n : 1, sizeof *l->filters);
    if (!l->sigs || !l->filters) {
        snprintf(err, err_size, "link %s: out of memory", cl->name);
        free(l->sigs);
        free(l->filters);
        free(l);
        return NULL;
    }
    for (uint32_t i = 0; i < n; i++) {
        const can_sensor_cfg *s = can_sensor_of(sensors[i]);
        can_sig *g = &l->sigs[l->n_sigs++];
        g->sensor = sensors[i]->index;
        g->id = s->extended ? (s->can_id & CAN_EFF_MASK) | CAN_EFF_FLAG : s->can_id & CAN_SFF_MASK;
        g->sig = (cd_signal){s->start_bit, s->length, s->byte_order, s->is_signed,
                             sensors[i]->scale, sensors[i]->offset};
        g->has_mux = s->has_mux;
        g->mux = (cd_signal){s->mux.start_bit, s->mux.length, s->mux.byte_order, 0, 1, 0};
        g->mux_value = s->mux.value;
        uint32_t f;
        for (f = 0; f < l->n_filters && l->filters[f].can_id != g->id; f++)
            ;
        if (f == l->n_filters) {
            /* the EFF flag in the mask keeps a standard id from matching
             * an extended one with the same low bits; RTR frames carry no
             * data */
            l->filters[f].can_id = g->id;
            l->filters[f].can_mask = (s->extended ? CAN_EFF_MASK : CAN_SFF_MASK) | CAN_EFF_FLAG |
                                     CAN_RTR_FLAG;
            l->n_filters++;
        }
    }
    return l;
}

/* the interface's index if it exists and is up; 0 with errno otherwise */
static unsigned if_up(int sock, const char *ifname)
{
    struct ifreq ifr;
    unsigned idx = if_nametoindex(ifname);
    if (!idx) {
        errno = ENODEV;
        return 0;
    }
    memset(&ifr, 0, sizeof ifr);
    snprintf(ifr.ifr_name, sizeof ifr.ifr_name, "%s", ifname);
    if (ioctl(sock, SIOCGIFFLAGS, &ifr) < 0)
        return 0;
    if (!(ifr.ifr_flags & IFF_UP)) {
        errno = ENETDOWN;
        return 0;
    }
    return idx;
}

/* 0 bound, or -1 with errno */
static int open_bind(struct can_link *l)
{
    int one = 1, e;
    can_err_mask_t errs = CAN_ERR_BUSOFF | CAN_ERR_CRTL | CAN_ERR_RESTARTED;
    int s = socket(PF_CAN, SOCK_RAW | SOCK_NONBLOCK | SOCK_CLOEXEC, CAN_RAW);
    if (s < 0)
        return -1;
    struct sockaddr_can addr = {.can_family = AF_CAN};
    addr.can_ifindex = (int)if_up(s, l->ifname);
    /* no sensors: an empty filter list receives no data frames */
    if (!addr.can_ifindex ||
        setsockopt(s, SOL_CAN_RAW, CAN_RAW_FILTER, l->n_filters ? l->filters : NULL,
                   (socklen_t)(l->n_filters * sizeof *l->filters)) < 0 ||
        setsockopt(s, SOL_CAN_RAW, CAN_RAW_ERR_FILTER, &errs, sizeof errs) < 0 ||
        (l->fd_frames &&
         setsockopt(s, SOL_CAN_RAW, CAN_RAW_FD_FRAMES, &one, sizeof one) < 0) ||
        setsockopt(s, SOL_SOCKET, SO_TIMESTAMPNS, &one, sizeof one) < 0 ||
        setsockopt(s, SOL_SOCKET, SO_RXQ_OVFL, &one, sizeof one) < 0 ||
        bind(s, (struct sockaddr *)&addr, sizeof addr) < 0) {
        e = errno;
        close(s);
        errno = e;
        return -1;
    }
    l->sock = s;
    l->last_ovfl = 0;
    /* a controller that comes up (again) starts error-active */
    l->state = CAN_ST_ACTIVE;
    l->state_since_ns = clock_mono_ns();
    return 0;
}

static void lose(struct can_link *l, int e)
{
    if (l->sock >= 0)
        close(l->sock);
    l->sock = -1;
    atomic_store(&l->ctr.connected, 0);
    can_log(l, LOG_LVL_WARNING, "interface %s %s, waiting for it", l->ifname,
            e == ENODEV ? "is gone" : e == ENETDOWN ? "went down" : strerror(e));
    l->down_logged = 1;
}

/* The state an error frame reports, or -1 if it reports none (an
 * overflow, a protocol error). */
static int frame_state(canid_t cls, uint8_t crtl)
{
    if (cls & CAN_ERR_BUSOFF) return CAN_ST_BUSOFF;
    if (cls & CAN_ERR_RESTARTED) return CAN_ST_ACTIVE;
    if (!(cls & CAN_ERR_CRTL)) return -1;
    if (crtl & (CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE)) return CAN_ST_PASSIVE;
    if (crtl & (CAN_ERR_CRTL_RX_WARNING | CAN_ERR_CRTL_TX_WARNING)) return CAN_ST_WARNING;
    if (crtl & CAN_ERR_CRTL_ACTIVE) return CAN_ST_ACTIVE;
    return -1;
}

/* "error frame: bus-off controller (class 0x44, controller 0x10)" */
static void describe(char *out, size_t size, canid_t cls, uint8_t crtl)
{
    snprintf(out, size, "error frame:%s%s%s (class 0x%x, controller 0x%02x)",
             cls & CAN_ERR_BUSOFF ? " bus-off" : "", cls & CAN_ERR_CRTL ? " controller" : "",
             cls & CAN_ERR_RESTARTED ? " restarted" : "", (unsigned)cls, (unsigned)crtl);
}

static void set_state(struct can_link *l, enum can_state to, const char *what)
{
    enum can_state from = l->state;
    int64_t now = clock_mono_ns();
    double was = (double)(now - l->state_since_ns) / 1e9;
    l->state = to;
    l->state_since_ns = now;
    atomic_store(&l->ctr.connected, to != CAN_ST_BUSOFF);
    if (now - l->state_win_ns >= CAN_STATE_WINDOW_NS) {
        l->state_win_ns = now;
        l->state_lines = 0;
    }
    int level = to > from ? LOG_LVL_WARNING : LOG_LVL_NOTICE;
    if (l->state_lines++ < CAN_STATE_LINES) {
        LOG_AT(level, "can %s: %s (%s for %.1f s before; %s)", l->name,
               to == CAN_ST_ACTIVE && from == CAN_ST_BUSOFF ? "restarted, error-active"
                                                            : can_state_name[to],
               can_state_name[from], was, what);
    } else {
        pr_limited(&l->state_lim, level, "can %s: %s (%s for %.1f s before; %s; changing often)",
                   l->name, can_state_name[to], can_state_name[from], was, what);
    }
}

static void error_frame(struct can_link *l, const struct canfd_frame *f)
{
    link_count(&l->ctr.exceptions, 1);
    canid_t c = f->can_id & CAN_ERR_MASK;
    uint8_t crtl = f->len > 1 ? f->data[1] : 0;
    char what[96];
    describe(what, sizeof what, c, crtl);
    int to = frame_state(c, crtl);
    if (to >= 0 && (enum can_state)to != l->state)
        set_state(l, (enum can_state)to, what);
    else /* nothing new: the same frame again, or an overflow */
        pr_limited(&l->err_lim, LOG_LVL_WARNING, "can %s: %s, %s", l->name, what,
                   can_state_name[l->state]);
}

static void data_frame(struct can_link *l, const struct canfd_frame *f, int64_t t_ns)
{
    canid_t id = f->can_id & (CAN_EFF_FLAG | ((f->can_id & CAN_EFF_FLAG) ? CAN_EFF_MASK
                                                                         : CAN_SFF_MASK));
    size_t len = f->len > CD_MAX_PAYLOAD ? CD_MAX_PAYLOAD : f->len;
    int bad = 0, good = 0;
    for (uint32_t i = 0; i < l->n_sigs; i++) {
        const can_sig *g = &l->sigs[i];
        double v;
        if (g->id != id)
            continue;
        if (g->has_mux) {
            int m = cd_mux_match(f->data, len, &g->mux, g->mux_value);
            if (m < 0) {
                bad = 1;
                continue;
            }
            if (!m)
                continue;
        }
        if (cd_decode(f->data, len, &g->sig, &v) != CD_OK) {
            bad = 1;
            continue;
        }
        fkfd_sample s = {.t_ns = t_ns, .sensor = g->sensor, .value = v};
        if (l->sink.add_sample(l->sink.ctx, &s) == 0)
            link_count(&l->ctr.samples, 1);
        else
            link_count(&l->ctr.dropped, 1);
        good = 1;
    }
    if (bad) {
        /* counted once per frame: a short frame is one fault, not one per signal */
        link_count(&l->ctr.bad_data, 1);
        pr_limited(&l->bad_lim, LOG_LVL_WARNING, "can %s: frame 0x%X of %zu bytes too short for "
                   "its signals", l->name, (unsigned)(id & CAN_EFF_MASK), len);
    }
    if (good) {
        link_count(&l->ctr.responses, 1);
        /* frames again: the controller is back, whether or not its
         * restart's error frame came through */
        if (l->state == CAN_ST_BUSOFF)
            set_state(l, CAN_ST_ACTIVE, "data frames again, no restart error frame seen");
        atomic_store(&l->ctr.connected, 1);
    }
}

/* Samples carry CLOCK_MONOTONIC (sample.h), but the kernel stamps with
 * CLOCK_REALTIME.  Realtime minus monotonic (off), measured after the
 * frames were taken (at mono), maps the stamp onto the monotonic clock;
 * the microseconds since the stamp are too short for the offset to
 * change, except across a clock step, which then shifts one batch, not
 * the blocks.  Also takes the overflow count the kernel sends along. */
static int64_t frame_time(struct can_link *l, struct msghdr *mh, int64_t mono, int64_t off)
{
    int64_t t = mono;
    for (struct cmsghdr *c = CMSG_FIRSTHDR(mh); c; c = CMSG_NXTHDR(mh, c)) {
        if (c->cmsg_level != SOL_SOCKET)
            continue;
        if (c->cmsg_type == SO_TIMESTAMPNS) {
            struct timespec ts;
            memcpy(&ts, CMSG_DATA(c), sizeof ts);
            int64_t k_mono = (int64_t)ts.tv_sec * NS_PER_S + ts.tv_nsec - off;
            /* never a time in the future or far past: a bad stamp must
             * not move a sample into another block */
            if (k_mono <= mono && k_mono > mono - NS_PER_S)
                t = k_mono;
        } else if (c->cmsg_type == SO_RXQ_OVFL) {
            uint32_t o;
            memcpy(&o, CMSG_DATA(c), sizeof o);
            if (o != l->last_ovfl)
                link_count(&l->ctr.dropped, (uint32_t)(o - l->last_ovfl));
            l->last_ovfl = o;
        }
    }
    return t;
}

/* Read what is queued, CAN_RX_FRAMES a system call.  0, or -1 with errno
 * when the link is lost. */
static int read_frames(struct can_link *l)
{
    can_rx *rx = &l->rx;
    for (int done = 0; done < CAN_BATCH;) {
        for (int k = 0; k < CAN_RX_FRAMES; k++) {
            rx->iov[k] = (struct iovec){&rx->f[k], sizeof rx->f[k]};
            rx->mh[k].msg_hdr = (struct msghdr){.msg_iov = &rx->iov[k], .msg_iovlen = 1,
                                                .msg_control = rx->ctrl[k],
                                                .msg_controllen = sizeof rx->ctrl[k]};
        }
        int got = recvmmsg(l->sock, rx->mh, CAN_RX_FRAMES, MSG_DONTWAIT, NULL);
        if (got < 0) {
            if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR)
                return 0;
            return -1;
        }
        const int64_t mono = clock_mono_ns(), off = clock_wall_ns() - mono;
        for (int k = 0; k < got; k++) {
            struct canfd_frame *f = &rx->f[k];
            const size_t n = rx->mh[k].msg_len;
            const int64_t t = frame_time(l, &rx->mh[k].msg_hdr, mono, off);
            link_count(&l->ctr.requests, 1);
            if (n != CAN_MTU && n != CANFD_MTU) {
                link_count(&l->ctr.bad_data, 1);
                continue;
            }
            if (n == CAN_MTU && f->len > CAN_MAX_DLEN)
                f->len = CAN_MAX_DLEN;   /* classic DLC 9..15 still means 8 bytes */
            if (f->can_id & CAN_ERR_FLAG)
                error_frame(l, f);
            else if (!(f->can_id & CAN_RTR_FLAG))
                data_frame(l, f, t);
        }
        if (got < CAN_RX_FRAMES)
            return 0;   /* the queue is empty: no second call to learn it */
        done += got;
    }
    return 0;
}

void can_run(void *inst, const atomic_int *stop)
{
    struct can_link *l = inst;
    /* whole milliseconds of reconnect_max, as the ceiling always was */
    clock_backoff backoff;
    clock_backoff_init(&backoff, CAN_BACKOFF_MIN_MS * 1000000LL,
                       l->reconnect_max_ns / 1000000 * 1000000);
    while (!stopped(stop)) {
        if (l->sock < 0) {
            if (open_bind(l) < 0) {
                if (!l->down_logged) {
                    can_log(l, LOG_LVL_WARNING, "cannot bind to %s (%s), will retry", l->ifname,
                            strerror(errno));
                    l->down_logged = 1;
                }
                if (clock_sleep_until(clock_mono_ns() + clock_backoff_next(&backoff), stop))
                    break;
                continue;
            }
            if (l->ever_bound)
                link_count(&l->ctr.reconnects, 1);
            l->ever_bound = 1;
            l->down_logged = 0;
            clock_backoff_reset(&backoff);
            atomic_store(&l->ctr.connected, 1);
            can_log(l, LOG_LVL_NOTICE, "listening on %s", l->ifname);
        }
        struct pollfd p = {.fd = l->sock, .events = POLLIN};
        int r = poll(&p, 1, CAN_SLICE_MS);
        if (r < 0 && errno != EINTR) {
            lose(l, errno);
            continue;
        }
        if (r > 0 && read_frames(l) < 0)
            lose(l, errno);
    }
    if (l->sock >= 0)
        close(l->sock);
    l->sock = -1;
    atomic_store(&l->ctr.connected, 0);
}

void can_fini(void *inst)
{
    struct can_link *l = inst;
    if (!l)
        return;
    if (l->sock >= 0)
        close(l->sock);
    free(l->sigs);
    free(l->filters);
    free(l);
}

void can_counters(void *inst, link_stats *out)
{
    struct can_link *l = inst;
    link_counters_get(&l->ctr, out);
}
