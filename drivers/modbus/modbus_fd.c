/*
 * modbus_fd.c - the Modbus link's descriptor slot (modbus_fd.h says why).
 */
#include "modbus_fd.h"

#include "clock.h"

#include <errno.h>
#include <fcntl.h>
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <stdio.h>
#include <string.h>
#include <sys/select.h>
#include <sys/socket.h>
#include <unistd.h>

int mbfd_init(mb_fd *f)
{
    atomic_init(&f->slot, -1);
    f->spare = open("/dev/null", O_RDONLY | O_CLOEXEC);
    if (f->spare < 0) return -1;
    int s = fcntl(f->spare, F_DUPFD_CLOEXEC, 0);
    if (s >= FD_SETSIZE) close(s);
    else if (s >= 0) atomic_store(&f->slot, s);
    return 0;
}

void mbfd_fini(mb_fd *f)
{
    int s = atomic_load(&f->slot);
    if (s >= 0) close(s);
    if (f->spare >= 0) close(f->spare);
    atomic_store(&f->slot, -1);
    f->spare = -1;
}

/* The slot, reserved now if none was free below FD_SETSIZE before. */
static int slot_of(mb_fd *f, char *why, size_t why_size)
{
    int s = atomic_load(&f->slot);
    if (s >= 0) return s;
    s = fcntl(f->spare, F_DUPFD_CLOEXEC, 0);
    if (s >= 0 && s < FD_SETSIZE) {
        atomic_store(&f->slot, s);
        return s;
    }
    if (s >= 0) close(s);
    snprintf(why, why_size, "no descriptor below FD_SETSIZE (%d) is free for libmodbus's select()",
             FD_SETSIZE);
    return -1;
}

static int move_to_slot(mb_fd *f, int fd, int slot, char *why, size_t why_size)
{
    int rc = dup3(fd, slot, O_CLOEXEC);
    int e = errno;
    close(fd);
    if (rc < 0) {
        snprintf(why, why_size, "dup3 into descriptor %d: %s", slot, strerror(e));
        mbfd_park(f);
        return -1;
    }
    return slot;
}

/* A non-blocking connect, waited for in slices; 0 or an errno. */
static int connect_within(int s, const struct addrinfo *ai, int64_t timeout_ns,
                          const atomic_int *stop)
{
    if (connect(s, ai->ai_addr, ai->ai_addrlen) == 0) return 0;
    if (errno != EINPROGRESS) return errno;
    const int64_t deadline = clock_mono_ns() + timeout_ns;
    for (;;) {
        if (stop && atomic_load(stop)) return ECANCELED;
        int64_t left = deadline - clock_mono_ns();
        if (left <= 0) return ETIMEDOUT;
        if (left > CLOCK_SLICE_NS) left = CLOCK_SLICE_NS;
        struct pollfd p = {.fd = s, .events = POLLOUT};
        int n = poll(&p, 1, (int)((left + 999999) / 1000000));
        if (n < 0 && errno != EINTR) return errno;
        if (n > 0) {
            int e = 0;
            socklen_t len = sizeof e;
            return getsockopt(s, SOL_SOCKET, SO_ERROR, &e, &len) < 0 ? errno : e;
        }
    }
}

int mbfd_tcp_connect(mb_fd *f, const char *host, uint16_t port, int64_t timeout_ns,
                     const atomic_int *stop, char *why, size_t why_size)
{
    int slot = slot_of(f, why, why_size);
    if (slot < 0) return -1;

    struct addrinfo hints = {.ai_socktype = SOCK_STREAM, .ai_flags = AI_NUMERICSERV}, *list;
    char service[8];
    snprintf(service, sizeof service, "%u", (unsigned)port);
    int rc = getaddrinfo(host, service, &hints, &list);
    if (rc != 0) {
        snprintf(why, why_size, "%s: %s", host, gai_strerror(rc));
        return -1;
    }
    int err = EADDRNOTAVAIL;
    for (const struct addrinfo *ai = list; ai; ai = ai->ai_next) {
        /* non-blocking, as libmodbus makes its own: its reads select first */
        int s = socket(ai->ai_family, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, ai->ai_protocol);
        if (s < 0) {
            err = errno;
            continue;
        }
        int one = 1;
        setsockopt(s, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
        err = connect_within(s, ai, timeout_ns, stop);
        if (err == 0) {
            freeaddrinfo(list);
            return move_to_slot(f, s, slot, why, why_size);
        }
        close(s);
        if (err == ECANCELED) break;
    }
    freeaddrinfo(list);
    snprintf(why, why_size, "%s", err == ECANCELED ? "stopping" : strerror(err));
    return -1;
}

int mbfd_adopt(mb_fd *f, int fd, char *why, size_t why_size)
{
    int slot = slot_of(f, why, why_size);
    if (slot < 0) {
        close(fd);
        return -1;
    }
    return move_to_slot(f, fd, slot, why, why_size);
}

/* whole MBAP frames at the front of buf (length field: the bytes after
 * it) are dropped; returns what is left, the start of one not yet whole */
static size_t drop_mbap_frames(uint8_t *buf, size_t have)
{
    for (;;) {
        if (have < 6) return have;
        size_t len = 6 + (size_t)(buf[4] << 8 | buf[5]);
        if (have < len) return have;
        memmove(buf, buf + len, have - len);
        have -= len;
    }
}

int mbfd_drain(mb_fd *f, int mbap, int64_t window_ns, int64_t quiet_ns, const atomic_int *stop,
               int64_t *first_ns)
{
    int s = atomic_load(&f->slot);
    if (s < 0) return 0;
    uint8_t buf[512]; /* two TCP ADUs: the start of a frame not yet whole */
    size_t have = 0;
    int total = 0;
    const int64_t end = clock_mono_ns() + window_ns, last = end + quiet_ns;
    int64_t quiet_end = 0;
    for (;;) {
        if (stop && atomic_load(stop)) return total;
        int64_t until = total ? (quiet_end < last ? quiet_end : last) : end;
        int64_t left = until - clock_mono_ns();
        if (left <= 0) return total;
        if (left > CLOCK_SLICE_NS) left = CLOCK_SLICE_NS;
        struct pollfd p = {.fd = s, .events = POLLIN};
        int n = poll(&p, 1, (int)((left + 999999) / 1000000));
        if (n < 0 && errno != EINTR) return -1;
        if (n <= 0) continue;
        ssize_t r = read(s, buf + have, sizeof buf - have);
        if (r == 0) errno = ECONNRESET;
        if (r < 0 && (errno == EAGAIN || errno == EINTR)) continue;
        if (r <= 0) return -1;
        if (!total && first_ns) *first_ns = clock_mono_ns();
        total += (int)r;
        have += (size_t)r;
        quiet_end = clock_mono_ns() + quiet_ns;
        if (mbap && (have = drop_mbap_frames(buf, have)) == 0) return total;
        if (have == sizeof buf) have = 0; /* no frame is that long: not one */
    }
}

void mbfd_park(mb_fd *f)
{
    int s = atomic_load(&f->slot);
    /* replacing the file closes the connection and keeps the number */
    if (s >= 0) dup3(f->spare, s, O_CLOEXEC);
}

void mbfd_wake(mb_fd *f)
{
    int s = atomic_load(&f->slot);
    if (s >= 0) shutdown(s, SHUT_RDWR); /* ENOTSOCK on /dev/null or a tty: nothing to wake */
}
