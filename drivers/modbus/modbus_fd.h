/*
 * modbus_fd.h - the one descriptor a Modbus link lends libmodbus.
 *
 * libmodbus waits with select(), and an fd_set holds descriptors below
 * FD_SETSIZE only: a larger one writes past it (glibc's fortified FD_SET
 * aborts the process).  A daemon serving many clients with a raised
 * RLIMIT_NOFILE gets such descriptors, so a link reserves one low slot
 * while descriptors are still low (at init) and every connection is moved
 * into it: TCP sockets are made and connected here (waiting with poll(),
 * which has no such limit), a serial device opened by libmodbus (whose
 * open does not select) is moved before the first read.  Between
 * connections the slot holds /dev/null, so that its number is never free
 * for another thread's open to take, and another thread can shut the
 * connection down at any moment (mbfd_wake) without hitting a stranger.
 */
#ifndef FKFD_MODBUS_FD_H
#define FKFD_MODBUS_FD_H

#include <stdatomic.h>
#include <stddef.h>
#include <stdint.h>

typedef struct mb_fd {
    atomic_int slot;  /* the reserved descriptor, below FD_SETSIZE; -1: none yet */
    int spare;        /* /dev/null: what the slot holds between connections */
} mb_fd;

/* Opens the spare and reserves the slot if a descriptor below FD_SETSIZE
 * is free (if not, mbfd_tcp_connect / mbfd_adopt try again).  -1 with
 * errno if not even the spare opens. */
int mbfd_init(mb_fd *f);
void mbfd_fini(mb_fd *f);

/* Connects to host:port (a name, IPv4 or IPv6) within timeout_ns, in
 * slices that look at *stop, and leaves the connection in the slot.
 * Returns the slot, or -1 with what went wrong in why. */
int mbfd_tcp_connect(mb_fd *f, const char *host, uint16_t port, int64_t timeout_ns,
                     const atomic_int *stop, char *why, size_t why_size);

/* Moves fd (which it closes) into the slot.  Returns the slot, or -1 with
 * why. */
int mbfd_adopt(mb_fd *f, int fd, char *why, size_t why_size);

/* Reads and throws away what arrives on the slot within window_ns: what a
 * device still sends for a request already given up (a late reply, or the
 * request's own reply behind a stale one).  libmodbus's flush takes only
 * what has already arrived, so the next request would read it instead.
 * With mbap (Modbus TCP) it ends as soon as whole MBAP frames are read;
 * otherwise, and for bytes that are no frame, at the first silence of
 * quiet_ns after some bytes.  Never longer than window_ns + quiet_ns; in
 * slices that look at *stop.  Returns the bytes thrown away (*first_ns:
 * when the first came, if any), or -1 with errno if the connection was
 * closed (ECONNRESET) or failed. */
int mbfd_drain(mb_fd *f, int mbap, int64_t window_ns, int64_t quiet_ns, const atomic_int *stop,
               int64_t *first_ns);

/* Closes the connection in the slot (the slot holds /dev/null again). */
void mbfd_park(mb_fd *f);

/* From any thread: a read or a wait on the slot's socket returns now
 * (shutdown(2)).  A serial line is not woken: no unprivileged call wakes
 * a select() on a tty, so a read in flight there ends by its timeout. */
void mbfd_wake(mb_fd *f);

#endif
