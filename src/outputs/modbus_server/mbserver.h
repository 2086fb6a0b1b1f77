/*
 * mbserver.h - fkfd's Modbus TCP server: serves the register image of the
 * latest published block (image.h, its own, encoded through the register
 * map), read-only.
 *
 * The framing is our own (MBAP over non-blocking sockets and poll), not
 * libmodbus' modbus_receive: that one stalls the whole loop on a partial
 * request, and libmodbus 3.1.6 waits with select(), where a descriptor
 * >= FD_SETSIZE (1024) aborts the process (../shared/design/platform-facts.md).
 * One thread runs the loop (mbs_run); every client gets an input buffer,
 * so a client that sends a request byte by byte delays nobody else.
 *
 * What is answered:
 *   - FC 4 (input registers) and FC 3 (holding registers) read the same
 *     map.  Quantity 1..125, else exception 3 (ILLEGAL DATA VALUE); a
 *     range outside the map, exception 2 (ILLEGAL DATA ADDRESS).  All the
 *     registers of one reply come from one block (one mbs_image_read).
 *   - Before the first block is published, reads get exception 6 (SERVER
 *     DEVICE BUSY): there is nothing true to serve yet, and zeros would
 *     look like measurements to a client that does not check the block
 *     counter.  Busy means "ask again later" to every Modbus master.
 *   - Every other function code, every write included, gets exception 1
 *     (ILLEGAL FUNCTION).
 *   - Only requests for the configured unit id are answered; the others
 *     get no reply at all (counted), as a serial-line slave ignores frames
 *     for another address.  A master configured for the wrong unit sees a
 *     timeout instead of another device's data.
 *
 * Connections: at most max_clients.  When every slot is taken, a new
 * client is served all the same: the client that has gone longest
 * without a complete request is closed to make room (counted as evicted;
 * mbusd and chrony's command socket do the same), so that idle or slowly
 * polling connections can never lock every new client out.  Only with
 * max_clients 0, or out of descriptors, is a client refused (accepted and
 * closed at once, counted).  A client without a complete request for
 * idle_timeout seconds (> 0) is closed.
 *
 * The server's own counters (server_stats) are also served, live, in the
 * map's header block (regmap.h): a read there gets them as they are when
 * it is answered, the block's values around them as published.  A frame with protocol id != 0 or an MBAP
 * length outside [2, 254] closes the client (a bad frame: nothing after it
 * can be trusted to be aligned).  Replies go out with a non-blocking send;
 * a client whose socket does not take a whole reply (it stopped reading)
 * is closed rather than allowed to block the loop.
 */
#ifndef FKFD_MBSERVER_H
#define FKFD_MBSERVER_H

#include "config.h"
#include "mbs_config.h"
#include "regmap.h"
#include "snapshot.h"
#include "stats.h"

#include <stdatomic.h>
#include <stddef.h>
#include <stdint.h>

typedef struct mbs_server mbs_server;

/* Clients served at once, at most (each costs a 260-byte buffer). */
#define MBS_MAX_CLIENTS 4096

/* A struct tag, not a typedef: the name is also the function below. */
struct mbs_counters {
    uint64_t requests;          /* complete, well-framed requests (any unit id) */
    uint64_t replies;           /* normal (non-exception) replies */
    uint64_t exc_function;      /* exception 1: function code not served */
    uint64_t exc_address;       /* exception 2: range outside the map */
    uint64_t exc_value;         /* exception 3: bad quantity or PDU length */
    uint64_t exc_busy;          /* exception 6: no block published yet */
    uint64_t wrong_unit;        /* requests for another unit id (not answered) */
    uint64_t bad_frames;        /* protocol id or length wrong: client closed */
    uint64_t clients_accepted;
    uint64_t clients_refused;   /* max_clients 0, or out of descriptors */
    uint64_t clients_timed_out; /* idle_timeout without a complete request */
    uint64_t clients_evicted;   /* the longest idle, closed to make room for a new one */
    uint64_t clients_unwritable;/* socket would not take a reply: closed */
    uint64_t clients_closed;    /* closed by the peer or on a socket error */
    uint32_t clients_now;
};

/* Create the server.  listen_fd -1: listen on cfg->listen (a numeric
 * IPv4 address; empty means any) and cfg->port (0: an ephemeral port, see
 * mbs_port).  listen_fd >= 0: serve that socket instead, one already bound
 * and listening (TCP over IPv4 or IPv6: socket activation, where systemd
 * binds port 502 for an fkfd without capabilities); cfg->listen and
 * cfg->port are not used then.  The server owns listen_fd from the call
 * on (closed by mbs_destroy, or here on failure) and makes it
 * non-blocking.  map: the register map served (addresses
 * [0, map->n_regs)), which must outlive the server.  Returns NULL and a
 * message in err on failure. */
mbs_server *mbs_create(const cfg_modbus_server *cfg, const regmap *map, int listen_fd,
                       char *err, size_t err_size);
/* The estimator thread, once per estimated block: encode it into the
 * server's register image and serve it from the next request on.  Never
 * waits for a client; allocates nothing. */
void mbs_publish(mbs_server *s, const fkfd_snapshot *snap);
/* The server loop, the body of its own thread: returns within about
 * 100 ms once *stop is non-zero.  Clients stay connected until
 * mbs_destroy. */
void mbs_run(mbs_server *s, const atomic_int *stop);
/* After mbs_run has returned (or if it never ran). */
void mbs_destroy(mbs_server *s);
/* A consistent-enough copy of the counters, from any thread. */
void mbs_counters(mbs_server *s, struct mbs_counters *out);
/* The same counters as the neutral server_stats (exceptions of every
 * kind summed), as LCM health and the map's header report them. */
void mbs_stats(mbs_server *s, server_stats *out);
/* The bound TCP port. */
int mbs_port(mbs_server *s);
/* The bound address as text, "a.b.c.d:port" or "[v6]:port", for the log. */
const char *mbs_address(mbs_server *s);

#endif
