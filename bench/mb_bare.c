/*
 * mb_bare.c - the bare libmodbus server loop the daemon benchmark compares
 * fkfd's Modbus server with: one thread, select() over the listening
 * socket and every client, modbus_receive and modbus_reply on a fixed
 * mapping of the same size as fkfd's map (input and holding registers),
 * nothing published, nothing locked.  What libmodbus itself costs, the
 * ceiling for fkfd's server on the same machine.
 *
 *   mb_bare PORT NREGS        127.0.0.1:PORT; prints "ready" once listening;
 *                             runs until SIGTERM or SIGINT, then prints
 *                             "served N requests"
 */
#include <modbus.h>

#include <errno.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/select.h>
#include <sys/socket.h>
#include <unistd.h>

static volatile sig_atomic_t stop;

static void on_signal(int sig)
{
    (void)sig;
    stop = 1;
}

int main(int argc, char **argv)
{
    if (argc != 3) {
        fprintf(stderr, "usage: %s PORT NREGS\n", argv[0]);
        return 2;
    }
    int port = atoi(argv[1]), nregs = atoi(argv[2]);
    if (port < 1 || port > 65535 || nregs < 1 || nregs > 65535) {
        fprintf(stderr, "%s: PORT 1..65535, NREGS 1..65535\n", argv[0]);
        return 2;
    }
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigaction(SIGTERM, &sa, NULL);
    sigaction(SIGINT, &sa, NULL);
    signal(SIGPIPE, SIG_IGN);

    modbus_t *ctx = modbus_new_tcp("127.0.0.1", port);
    modbus_mapping_t *map = ctx ? modbus_mapping_new(0, 0, nregs, nregs) : NULL;
    if (!map) {
        fprintf(stderr, "%s: %s\n", argv[0], modbus_strerror(errno));
        return 1;
    }
    for (int i = 0; i < nregs; i++)
        map->tab_input_registers[i] = map->tab_registers[i] = (uint16_t)i;
    int lsock = modbus_tcp_listen(ctx, 64);
    if (lsock < 0) {
        fprintf(stderr, "%s: listen on 127.0.0.1:%d: %s\n", argv[0], port, modbus_strerror(errno));
        return 1;
    }
    printf("ready\n");
    fflush(stdout);

    fd_set all;
    FD_ZERO(&all);
    FD_SET(lsock, &all);
    int maxfd = lsock;
    unsigned long long served = 0;
    uint8_t query[MODBUS_TCP_MAX_ADU_LENGTH];
    while (!stop) {
        fd_set rd = all;
        struct timeval tv = {0, 200000};
        int n = select(maxfd + 1, &rd, NULL, NULL, &tv);
        if (n < 0) {
            if (errno == EINTR) continue;
            perror("select");
            return 1;
        }
        for (int fd = 0; fd <= maxfd && n > 0; fd++) {
            if (!FD_ISSET(fd, &rd)) continue;
            n--;
            if (fd == lsock) {
                int c = accept(lsock, NULL, NULL);
                /* select() cannot watch a descriptor >= FD_SETSIZE */
                if (c >= FD_SETSIZE) close(c);
                else if (c >= 0) {
                    FD_SET(c, &all);
                    if (c > maxfd) maxfd = c;
                }
                continue;
            }
            modbus_set_socket(ctx, fd);
            int rc = modbus_receive(ctx, query);
            if (rc > 0) {
                modbus_reply(ctx, query, rc, map);
                served++;
            } else if (rc < 0) {
                close(fd);
                FD_CLR(fd, &all);
            }
        }
    }
    printf("served %llu requests\n", served);
    close(lsock);
    modbus_mapping_free(map);
    modbus_free(ctx);
    return 0;
}
