/*
 * plant_serve.c - the plant's Modbus servers: one thread per link, a
 * register map per unit id that the link's sensors use, FC 3 and FC 4
 * answered from it (each sensor also mirrored under the other function
 * code where no other sensor sits), every other function refused with an
 * exception, unit ids no sensor uses left unanswered like an absent
 * device.  TCP binds loopback addresses only.  RTU runs on a pty: its own
 * (the link's device path becomes a symlink to the slave side) or one end
 * of a pair someone else made (socat), given as the link's rtu_device.
 * A link in one of its fault windows (plant file `faults`, --fault)
 * answers as a sick device does: not at all, with an exception, with
 * malformed replies, or late.
 */
#include "plant.h"

#include <arpa/inet.h>
#include <errno.h>
#include <fcntl.h>
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <stdlib.h>
#include <string.h>
#include <sys/select.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

static void nap_ms(int ms)
{
    struct timespec ts = {0, (long)ms * 1000000L};
    nanosleep(&ts, NULL);
}

int plant_maps_init(plant *p, char *err, size_t err_size)
{
    const fkfd_config *cfg = p->cfg;
    for (uint32_t k = 0; k < cfg->n_links; k++) {
        plant_link *l = &p->links[k];
        pthread_mutex_init(&l->lock, NULL);
        for (unsigned u = 0; u < 256; u++) {
            uint32_t lo = 65536, hi = 0;
            for (uint32_t i = 0; i < cfg->n_sensors; i++) {
                const cfg_sensor *cs = &cfg->sensors[i];
                const mb_sensor_cfg *c = mb_sensor_of(cs);
                if (cs->link != k || c->unit_id != u) continue;
                if (c->function != 3 && c->function != 4) {
                    snprintf(err, err_size, "sensor %s: function %u is not 3 or 4", cs->name,
                             (unsigned)c->function);
                    return -1;
                }
                if (c->address < lo) lo = c->address;
                if (c->address + p->sensors[i].n_regs > hi) hi = c->address + p->sensors[i].n_regs;
            }
            if (hi == 0) continue;
            /* one span for both tables: addresses between sensors read as 0,
             * beyond them are an illegal address */
            l->map[u] = modbus_mapping_new_start_address(0, 0, 0, 0, lo, hi - lo, lo, hi - lo);
            if (!l->map[u]) {
                snprintf(err, err_size, "link %s unit %u: no memory for the map",
                         cfg->links[k].name, u);
                return -1;
            }
        }
    }
    for (uint32_t i = 0; i < cfg->n_sensors; i++) {
        const mb_sensor_cfg *a = mb_sensor_of(&cfg->sensors[i]);
        p->sensors[i].mirror = 1;
        for (uint32_t j = 0; j < cfg->n_sensors; j++) {
            const mb_sensor_cfg *b = mb_sensor_of(&cfg->sensors[j]);
            if (cfg->sensors[j].link != cfg->sensors[i].link || b->unit_id != a->unit_id ||
                b->function == a->function)
                continue;
            if (b->address < a->address + p->sensors[i].n_regs &&
                a->address < b->address + p->sensors[j].n_regs)
                p->sensors[i].mirror = 0;
        }
    }
    return 0;
}

int plant_in_outage(const plant *p, uint32_t link)
{
    const plant_link *l = &p->links[link];
    if (!(l->outage_duration > 0)) return 0;
    double t = plant_time(p);
    return t >= l->outage_start && t < l->outage_start + l->outage_duration;
}

/* ---- TCP ---- */

static int is_loopback(const struct sockaddr *sa)
{
    if (sa->sa_family == AF_INET)
        return ntohl(((const struct sockaddr_in *)sa)->sin_addr.s_addr) >> 24 == 127;
    if (sa->sa_family == AF_INET6) {
        const struct in6_addr *a = &((const struct sockaddr_in6 *)sa)->sin6_addr;
        return IN6_IS_ADDR_LOOPBACK(a) || (IN6_IS_ADDR_V4MAPPED(a) && a->s6_addr[12] == 127);
    }
    return 0;
}

static int tcp_listen(const cfg_link *c, char *err, size_t err_size)
{
    const mb_link_cfg *m = mb_link_of(c);
    struct addrinfo hints = {.ai_family = AF_UNSPEC, .ai_socktype = SOCK_STREAM,
                             .ai_flags = AI_NUMERICSERV};
    struct addrinfo *ai = NULL;
    char port[8];
    snprintf(port, sizeof port, "%u", (unsigned)m->port);
    int rc = m->host[0] ? getaddrinfo(m->host, port, &hints, &ai) : EAI_NONAME;
    if (rc != 0) {
        snprintf(err, err_size, "link %s: host \"%s\": %s", c->name, m->host, gai_strerror(rc));
        return -1;
    }
    if (!is_loopback(ai->ai_addr)) {
        snprintf(err, err_size, "link %s: %s is not a loopback address; the simulator serves "
                 "loopback only", c->name, m->host);
        freeaddrinfo(ai);
        return -1;
    }
    int fd = socket(ai->ai_family, SOCK_STREAM | SOCK_CLOEXEC, 0), one = 1;
    if (fd >= 0) setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
    if (fd < 0 || bind(fd, ai->ai_addr, ai->ai_addrlen) < 0 || listen(fd, 16) < 0) {
        snprintf(err, err_size, "link %s: cannot listen on %s:%u: %s", c->name, m->host,
                 (unsigned)m->port, strerror(errno));
        if (fd >= 0) close(fd);
        fd = -1;
    }
    freeaddrinfo(ai);
    return fd;
}

enum plant_link_fault plant_link_fault_now(const plant *p, uint32_t link, double *arg)
{
    const plant_link *l = &p->links[link];
    if (!l->n_faults) return PLANT_LF_NONE;
    double t = plant_time(p);
    for (unsigned i = 0; i < l->n_faults; i++)
        if (t >= l->faults[i].start && t < l->faults[i].end) {
            *arg = l->faults[i].arg;
            return l->faults[i].mode;
        }
    return PLANT_LF_NONE;
}

/* one log line when a link's fault begins or ends */
static void fault_log(const plant *p, uint32_t link, enum plant_link_fault *was)
{
    static const char *const names[] = {"none", "stop", "exception", "garbage", "slow"};
    double arg = 0;
    enum plant_link_fault now = plant_link_fault_now(p, link, &arg);
    if (now == *was) return;
    if (now == PLANT_LF_NONE)
        fprintf(stderr, "plantsim: %s: fault %s over at t=%.1f s\n", p->cfg->links[link].name,
                names[*was], plant_time(p));
    else
        fprintf(stderr, "plantsim: %s: fault %s (%g) from t=%.1f s\n", p->cfg->links[link].name,
                names[now], arg, plant_time(p));
    *was = now;
}

static uint16_t crc16(const uint8_t *b, int n);

/* A reply PDU of our own making, framed as the request was: hdr 7 is
 * TCP (MBAP header), 1 RTU (unit id, CRC after).  bad_frame: the TCP
 * transaction id or the RTU CRC is wrong. */
static void send_pdu(modbus_t *ctx, const uint8_t *q, int hdr, const uint8_t *pdu, int n,
                     int bad_frame)
{
    uint8_t b[MODBUS_TCP_MAX_ADU_LENGTH];
    int len = 0;
    if (hdr == 7) {
        unsigned tid = (unsigned)(q[0] << 8 | q[1]) + (bad_frame ? 1 : 0);
        b[len++] = (uint8_t)(tid >> 8);
        b[len++] = (uint8_t)tid;
        b[len++] = 0;
        b[len++] = 0;
        b[len++] = (uint8_t)((n + 1) >> 8);
        b[len++] = (uint8_t)(n + 1);
        b[len++] = q[6];
    } else {
        b[len++] = q[0];
    }
    memcpy(b + len, pdu, (size_t)n);
    len += n;
    if (hdr != 7) {
        uint16_t crc = crc16(b, len) ^ (bad_frame ? 0x5A5A : 0);
        b[len++] = (uint8_t)crc;
        b[len++] = (uint8_t)(crc >> 8);
    }
    int fd = modbus_get_socket(ctx);
    ssize_t w = hdr == 7 ? send(fd, b, (size_t)len, MSG_NOSIGNAL) : write(fd, b, (size_t)len);
    (void)w; /* a client that went away: nothing to do */
}

/* Malformed replies, three kinds in turn, each well framed so that the
 * client reads exactly it: one register short; the other read function's
 * code; the wrong transaction id (TCP) or CRC (RTU). */
static void send_garbage(plant_link *l, modbus_t *ctx, const uint8_t *q, int hdr)
{
    uint8_t pdu[2 + 2 * 125];
    unsigned count = (unsigned)(q[hdr + 3] << 8 | q[hdr + 4]), kind = l->garbage_kind++ % 3;
    if (count > 125) count = 125;
    if (kind == 0 && count > 0) count--;
    pdu[0] = kind == 1 ? (q[hdr] == 3 ? 4 : 3) : q[hdr];
    pdu[1] = (uint8_t)(2 * count);
    memset(pdu + 2, 0x55, 2 * count);
    send_pdu(ctx, q, hdr, pdu, 2 + (int)(2 * count), kind == 2);
}

/* the slow device's wait, in slices that see the stop flag */
static void slow_wait(plant *p, double s)
{
    for (int ms = (int)(s * 1000); ms > 0 && !atomic_load(&p->stop); ms -= 10)
        nap_ms(ms < 10 ? ms : 10);
}

/* A link with a transport delay (--path-delay D: a gateway, a radio
 * link): the request reaches the device D/2 after it came, the device
 * reads its registers then, and the reply takes D/2 more.  So the values
 * are those of the exchange's middle, as fkfd stamps them, and a stamp at
 * the reply's arrival would be D/2 late.  The registers are copied at the
 * middle and replied from the copy. */
static void delayed_reply(plant *p, plant_link *l, modbus_t *ctx, const uint8_t *q, int len,
                          modbus_mapping_t *m)
{
    slow_wait(p, l->path_delay / 2);
    modbus_mapping_t view = *m;
    size_t nh = (size_t)m->nb_registers, ni = (size_t)m->nb_input_registers;
    uint16_t *regs = malloc((nh + ni + 1) * sizeof *regs); /* a test tool: a reply's worth */
    if (!regs) return;
    pthread_mutex_lock(&l->lock);
    memcpy(regs, m->tab_registers, nh * sizeof *regs);
    memcpy(regs + nh, m->tab_input_registers, ni * sizeof *regs);
    pthread_mutex_unlock(&l->lock);
    view.tab_registers = regs;
    view.tab_input_registers = regs + nh;
    slow_wait(p, l->path_delay / 2);
    modbus_reply(ctx, q, len, &view);
    free(regs);
}

/* One request: unit ids we do not have stay silent, like an absent
 * device; a link in a fault window answers as that fault does. */
static void answer(plant *p, uint32_t link, modbus_t *ctx, const uint8_t *q, int len, int hdr)
{
    plant_link *l = &p->links[link];
    modbus_mapping_t *m = l->map[q[hdr - 1]];
    if (!m) return;
    double arg = 0;
    enum plant_link_fault f = plant_link_fault_now(p, link, &arg);
    if (f == PLANT_LF_STOP) return;
    if (f == PLANT_LF_SLOW) slow_wait(p, arg);
    if ((q[hdr] == 3 || q[hdr] == 4) && f == PLANT_LF_EXCEPTION) {
        uint8_t pdu[2] = {(uint8_t)(q[hdr] | 0x80), (uint8_t)arg};
        send_pdu(ctx, q, hdr, pdu, 2, 0);
        return;
    }
    if ((q[hdr] == 3 || q[hdr] == 4) && f == PLANT_LF_GARBAGE) {
        send_garbage(l, ctx, q, hdr);
        return;
    }
    if (l->path_delay > 0 && (q[hdr] == 3 || q[hdr] == 4)) {
        delayed_reply(p, l, ctx, q, len, m);
        return;
    }
    pthread_mutex_lock(&l->lock);
    if (q[hdr] == 3 || q[hdr] == 4)
        modbus_reply(ctx, q, len, m);
    else
        modbus_reply_exception(ctx, q, MODBUS_EXCEPTION_ILLEGAL_FUNCTION);
    pthread_mutex_unlock(&l->lock);
}

static void close_all(int *cl, int *lfd)
{
    for (int i = 0; i < PLANT_CLIENTS; i++)
        if (cl[i] >= 0) close(cl[i]), cl[i] = -1;
    if (*lfd >= 0) close(*lfd);
    *lfd = -1;
}

static void tcp_accept(const cfg_link *c, int lfd, int *cl)
{
    int fd = accept4(lfd, NULL, NULL, SOCK_CLOEXEC), slot = -1;
    if (fd < 0) return;
    for (int i = 0; i < PLANT_CLIENTS && slot < 0; i++)
        if (cl[i] < 0) slot = i;
    /* libmodbus select()s on the socket: nothing at or past FD_SETSIZE */
    if (slot < 0 || fd >= FD_SETSIZE) {
        fprintf(stderr, "plantsim: %s: refusing a client (%s)\n", c->name,
                slot < 0 ? "too many" : "descriptor past FD_SETSIZE");
        close(fd);
        return;
    }
    int one = 1;
    /* a client that stops reading must not hold the map's lock for long */
    struct timeval tv = {0, 100000};
    setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
    setsockopt(fd, SOL_SOCKET, SO_SNDTIMEO, &tv, sizeof tv);
    cl[slot] = fd;
}

void *plant_tcp_main(void *arg)
{
    plant_server *sv = arg;
    plant *p = sv->p;
    plant_link *l = &p->links[sv->link];
    const cfg_link *c = &p->cfg->links[sv->link];
    /* a backend, never connected */
    modbus_t *ctx = modbus_new_tcp("127.0.0.1", mb_link_of(c)->port);
    int cl[PLANT_CLIENTS], down = 0, relisten_logged = 0;
    enum plant_link_fault fault = PLANT_LF_NONE;
    uint8_t q[MODBUS_TCP_MAX_ADU_LENGTH];
    char err[256];

    for (int i = 0; i < PLANT_CLIENTS; i++) cl[i] = -1;
    if (!ctx) {
        fprintf(stderr, "plantsim: %s: no Modbus context\n", c->name);
        return NULL;
    }
    /* one slow or partial request must not stall the others for long */
    modbus_set_indication_timeout(ctx, 0, 200000);
    modbus_set_byte_timeout(ctx, 0, 50000);

    while (!atomic_load(&p->stop)) {
        int out = plant_in_outage(p, sv->link);
        fault_log(p, sv->link, &fault);
        if (out && !down) {
            close_all(cl, &l->fd);
            fprintf(stderr, "plantsim: %s: outage at t=%.1f s: listener and clients closed\n",
                    c->name, plant_time(p));
            down = 1;
        }
        if (down && !out) {
            l->fd = tcp_listen(c, err, sizeof err);
            if (l->fd < 0) {
                if (!relisten_logged++) fprintf(stderr, "plantsim: %s, retrying\n", err);
                nap_ms(50);
                continue;
            }
            fprintf(stderr, "plantsim: %s: back at t=%.1f s\n", c->name, plant_time(p));
            down = relisten_logged = 0;
        }
        if (down) {
            nap_ms(10);
            continue;
        }

        struct pollfd pf[1 + PLANT_CLIENTS];
        pf[0] = (struct pollfd){.fd = l->fd, .events = POLLIN};
        for (int i = 0; i < PLANT_CLIENTS; i++) pf[1 + i] = (struct pollfd){cl[i], POLLIN, 0};
        if (poll(pf, 1 + PLANT_CLIENTS, 20) <= 0) continue;
        if (pf[0].revents & POLLIN) tcp_accept(c, l->fd, cl);
        for (int i = 0; i < PLANT_CLIENTS; i++) {
            if (cl[i] < 0 || !(pf[1 + i].revents & (POLLIN | POLLHUP | POLLERR))) continue;
            modbus_set_socket(ctx, cl[i]);
            int rc = modbus_receive(ctx, q);
            if (rc < 0) { /* gone, or garbage: either way this client is done */
                close(cl[i]);
                cl[i] = -1;
            } else if (rc > 0) {
                answer(p, sv->link, ctx, q, rc, modbus_get_header_length(ctx));
            }
        }
    }
    close_all(cl, &l->fd);
    modbus_free(ctx); /* it does not own the sockets it was lent */
    return NULL;
}

/* ---- RTU ---- */

static uint16_t crc16(const uint8_t *b, int n)
{
    uint16_t crc = 0xFFFF;
    for (int i = 0; i < n; i++) {
        crc ^= b[i];
        for (int k = 0; k < 8; k++) crc = crc & 1 ? (uint16_t)((crc >> 1) ^ 0xA001) : crc >> 1;
    }
    return crc;
}

static modbus_t *rtu_ctx(const cfg_link *link, int fd)
{
    const mb_link_cfg *c = mb_link_of(link);
    /* the device name is never opened: the context is lent our end */
    modbus_t *ctx = modbus_new_rtu(c->device[0] ? c->device : "pty", (int)c->baud,
                                   c->parity ? c->parity : 'N', c->data_bits ? c->data_bits : 8,
                                   c->stop_bits ? c->stop_bits : 1);
    if (!ctx) return NULL;
    modbus_set_socket(ctx, fd);
    modbus_set_slave(ctx, c->unit_id);
    modbus_set_indication_timeout(ctx, 0, 200000);
    modbus_set_byte_timeout(ctx, 0, 50000);
    return ctx;
}

static int set_raw(int fd)
{
    struct termios t;
    if (tcgetattr(fd, &t) < 0) return -1;
    cfmakeraw(&t);
    return tcsetattr(fd, TCSANOW, &t);
}

static int make_pty(plant_link *l, const cfg_link *link, char *err, size_t err_size)
{
    const char *device = mb_link_of(link)->device;
    struct stat st;
    char slave[128];
    if (lstat(device, &st) == 0) {
        if (!S_ISLNK(st.st_mode)) {
            snprintf(err, err_size, "link %s: %s exists and is not a symlink: not replacing it",
                     link->name, device);
            return -1;
        }
        if (stat(device, &st) == 0) {
            snprintf(err, err_size, "link %s: %s already leads to a terminal (socat?): give its "
                     "other end as --rtu-device %s=PATH, or remove it", link->name, device,
                     link->name);
            return -1;
        }
        unlink(device); /* dangling, from an earlier run */
    }
    int m = posix_openpt(O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
    if (m < 0 || grantpt(m) < 0 || unlockpt(m) < 0 || ptsname_r(m, slave, sizeof slave) != 0) {
        snprintf(err, err_size, "link %s: no pty: %s", link->name, strerror(errno));
        if (m >= 0) close(m);
        return -1;
    }
    /* the slave kept open and raw: the master never sees a hang-up when
     * fkfd closes its end, and nothing is echoed back */
    int s = open(slave, O_RDWR | O_NOCTTY | O_CLOEXEC);
    if (s < 0 || set_raw(s) < 0 || symlink(slave, device) < 0) {
        snprintf(err, err_size, "link %s: %s -> %s: %s", link->name, device, slave,
                 strerror(errno));
        if (s >= 0) close(s);
        close(m);
        return -1;
    }
    l->fd = m;
    l->pty_slave = s;
    snprintf(l->pty_link, sizeof l->pty_link, "%s", device);
    fprintf(stderr, "plantsim: %s: %s -> %s\n", link->name, device, slave);
    return 0;
}

static int open_peer(plant_link *l, const cfg_link *c, char *err, size_t err_size)
{
    int fd = open(l->rtu_device, O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
    if (fd < 0 || set_raw(fd) < 0) {
        snprintf(err, err_size, "link %s: %s: %s", c->name, l->rtu_device, strerror(errno));
        if (fd >= 0) close(fd);
        return -1;
    }
    l->fd = fd;
    return 0;
}

int plant_open_link(plant *p, uint32_t link, char *err, size_t err_size)
{
    plant_link *l = &p->links[link];
    const cfg_link *c = &p->cfg->links[link];
    if (c->bus_type == MB_TCP) {
        l->fd = tcp_listen(c, err, err_size);
        return l->fd < 0 ? -1 : 0;
    }
    return l->rtu_device[0] ? open_peer(l, c, err, err_size) : make_pty(l, c, err, err_size);
}

void plant_close_link(plant *p, uint32_t link)
{
    plant_link *l = &p->links[link];
    if (l->fd >= 0) close(l->fd);
    if (l->pty_slave >= 0) close(l->pty_slave);
    l->fd = l->pty_slave = -1;
    if (l->pty_link[0]) unlink(l->pty_link);
    l->pty_link[0] = 0;
    for (unsigned u = 0; u < 256; u++) {
        if (l->map[u]) modbus_mapping_free(l->map[u]);
        l->map[u] = NULL;
    }
}

void *plant_rtu_main(void *arg)
{
    plant_server *sv = arg;
    plant *p = sv->p;
    plant_link *l = &p->links[sv->link];
    const cfg_link *c = &p->cfg->links[sv->link];
    modbus_t *rx = rtu_ctx(c, l->fd);
    uint8_t q[MODBUS_RTU_MAX_ADU_LENGTH];
    int hup_logged = 0, was_out = 0;
    enum plant_link_fault fault = PLANT_LF_NONE;

    if (!rx) {
        fprintf(stderr, "plantsim: %s: no Modbus context\n", c->name);
        return NULL;
    }
    while (!atomic_load(&p->stop)) {
        int out = plant_in_outage(p, sv->link);
        if (out != was_out)
            fprintf(stderr, "plantsim: %s: %s at t=%.1f s\n", c->name,
                    out ? "outage, not replying" : "replying again", plant_time(p));
        was_out = out;
        fault_log(p, sv->link, &fault);

        struct pollfd pf = {.fd = l->fd, .events = POLLIN};
        if (poll(&pf, 1, 20) <= 0) continue;
        if (!(pf.revents & POLLIN)) {
            /* the other end of someone else's pty pair has gone */
            if (!hup_logged++) fprintf(stderr, "plantsim: %s: line hung up\n", c->name);
            nap_ms(50);
            continue;
        }
        int rc = modbus_receive(rx, q);
        if (rc > 0) {
            if (!out) answer(p, sv->link, rx, q, rc, 1);
        } else if (rc == 0) {
            /* For a unit id other than the context's, libmodbus returns 0
             * with the frame read, and then expects that unit's reply and
             * would swallow the next request as it.  We may be that unit
             * (a bus with several); either way start a fresh context. */
            if (!out && (q[1] == 3 || q[1] == 4) && crc16(q, 6) == (q[6] | q[7] << 8))
                answer(p, sv->link, rx, q, 8, 1);
            modbus_free(rx);
            rx = rtu_ctx(c, l->fd);
            if (!rx) break;
        } else if (errno == ETIMEDOUT) {
            modbus_flush(rx); /* half a frame */
        } else if (errno != EMBBADCRC) {
            nap_ms(10);
        }
    }
    if (rx) modbus_free(rx);
    return NULL;
}
