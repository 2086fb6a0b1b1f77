/*
 * mb_load.c - the daemon benchmark's Modbus client (bench/daemon_bench.py),
 * libmodbus in C so that the client is not what limits the figures.
 *
 *   mb_load read PORT NREGS CLIENTS SECONDS
 *       CLIENTS threads, one connection each, read the whole map (input
 *       registers 0..NREGS-1, function 4, in requests of at most 125) as
 *       fast as they can for SECONDS; prints
 *       "reads N seconds S rate R errors E" (full-map reads, all clients)
 *   mb_load watch PORT ADDR SECONDS
 *       one client polls the uint32 at input registers ADDR, ADDR+1 (high
 *       word first) as fast as it can; prints "block B T" (T: CLOCK_REALTIME
 *       in microseconds when the new value was first read) for every
 *       change, then "polls N seconds S"
 * 127.0.0.1, unit 1.  Exit 0 when it ran; 1 when it could not connect.
 */
#include <modbus.h>

#include <errno.h>
#include <pthread.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

static int port, nregs;
static double seconds;
static double t_end;

static double mono(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static modbus_t *connect_client(void)
{
    modbus_t *c = modbus_new_tcp("127.0.0.1", port);
    if (!c) return NULL;
    modbus_set_slave(c, 1);
    modbus_set_response_timeout(c, 1, 0);
    if (modbus_connect(c) < 0) {
        modbus_free(c);
        return NULL;
    }
    return c;
}

typedef struct worker {
    pthread_t th;
    unsigned long long reads, errors;
    int failed;
} worker;

static void *reader(void *arg)
{
    worker *w = arg;
    uint16_t *regs = malloc(sizeof *regs * (size_t)nregs);
    modbus_t *c = connect_client();
    if (!c || !regs) {
        w->failed = 1;
        free(regs);
        return NULL;
    }
    while (mono() < t_end) {
        int ok = 1;
        for (int a = 0; a < nregs && ok; a += 125) {
            int k = nregs - a < 125 ? nregs - a : 125;
            if (modbus_read_input_registers(c, a, k, regs + a) != k) ok = 0;
        }
        if (ok) {
            w->reads++;
            continue;
        }
        w->errors++;
        if (errno != EMBXSBUSY) { /* a broken connection: a new one */
            modbus_close(c);
            modbus_free(c);
            c = connect_client();
            if (!c) {
                w->failed = 1;
                break;
            }
        }
    }
    if (c) {
        modbus_close(c);
        modbus_free(c);
    }
    free(regs);
    return NULL;
}

static int run_read(int clients)
{
    worker *w = calloc((size_t)clients, sizeof *w);
    if (!w) return 1;
    double t0 = mono();
    t_end = t0 + seconds;
    for (int i = 0; i < clients; i++)
        pthread_create(&w[i].th, NULL, reader, &w[i]);
    unsigned long long reads = 0, errors = 0;
    int failed = 0;
    for (int i = 0; i < clients; i++) {
        pthread_join(w[i].th, NULL);
        reads += w[i].reads;
        errors += w[i].errors;
        failed += w[i].failed;
    }
    double dt = mono() - t0;
    printf("reads %llu seconds %.3f rate %.1f errors %llu failed_clients %d\n", reads, dt,
           (double)reads / dt, errors, failed);
    free(w);
    return failed == clients;
}

static int run_watch(int addr)
{
    modbus_t *c = connect_client();
    if (!c) {
        fprintf(stderr, "mb_load: cannot connect to 127.0.0.1:%d\n", port);
        return 1;
    }
    double t0 = mono();
    t_end = t0 + seconds;
    uint32_t last = 0;
    unsigned long long polls = 0;
    while (mono() < t_end) {
        uint16_t r[2];
        if (modbus_read_input_registers(c, addr, 2, r) != 2) continue;
        polls++;
        uint32_t v = (uint32_t)r[0] << 16 | r[1];
        if (v != last) {
            struct timespec ts;
            clock_gettime(CLOCK_REALTIME, &ts);
            printf("block %u %lld\n", v, (long long)ts.tv_sec * 1000000 + ts.tv_nsec / 1000);
            last = v;
        }
    }
    printf("polls %llu seconds %.3f\n", polls, mono() - t0);
    modbus_close(c);
    modbus_free(c);
    return 0;
}

int main(int argc, char **argv)
{
    if (argc == 6 && !strcmp(argv[1], "read")) {
        port = atoi(argv[2]);
        nregs = atoi(argv[3]);
        int clients = atoi(argv[4]);
        seconds = atof(argv[5]);
        if (nregs < 1 || nregs > 65535 || clients < 1 || clients > 256 || !(seconds > 0)) {
            fprintf(stderr, "mb_load read: NREGS 1..65535, CLIENTS 1..256, SECONDS > 0\n");
            return 2;
        }
        return run_read(clients);
    }
    if (argc == 5 && !strcmp(argv[1], "watch")) {
        port = atoi(argv[2]);
        int addr = atoi(argv[3]);
        seconds = atof(argv[4]);
        if (addr < 0 || addr > 65534 || !(seconds > 0)) {
            fprintf(stderr, "mb_load watch: ADDR 0..65534, SECONDS > 0\n");
            return 2;
        }
        return run_watch(addr);
    }
    fprintf(stderr, "usage: %s read PORT NREGS CLIENTS SECONDS | watch PORT ADDR SECONDS\n", argv[0]);
    return 2;
}
