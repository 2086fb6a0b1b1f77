/*
 * plant.h - the simulated plant behind tools/plantsim: the truth (states,
 * sensor calibrations, failures, link outages) and the Modbus servers that
 * serve it.  What the parts of the program (main.c, plant_conf.c,
 * plant_model.c, plant_serve.c) share.
 */
#ifndef PLANT_H
#define PLANT_H

#include "clock.h"
#include "config.h"
#include "modbus/modbus_decode.h"
#include "modbus/modbus_poll.h"

#include <modbus/modbus.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdint.h>
#include <stdio.h>

#define PLANT_TICK_NS 10000000LL /* the simulation step, 10 ms */
#define PLANT_TRUTH_TICKS 10     /* a truth row every 0.1 s */
#define PLANT_CLIENTS 16         /* TCP clients per link */

enum plant_fail {
    PLANT_FAIL_NONE = 0,
    PLANT_FAIL_STUCK,
    PLANT_FAIL_NAN,
    PLANT_FAIL_VALUE,
    PLANT_FAIL_SPIKE, /* +- value with probability prob per tick */
    PLANT_FAIL_STEP   /* its bias steps by value for the window: a real
                         calibration change (the truth's bias follows) */
};

/* What a link's device does wrong in a fault window (plant_serve.c) */
enum plant_link_fault {
    PLANT_LF_NONE = 0,
    PLANT_LF_STOP,      /* reads requests, never answers; connections stay */
    PLANT_LF_EXCEPTION, /* answers every read with exception `arg` */
    PLANT_LF_GARBAGE,   /* answers with malformed replies, three kinds in turn */
    PLANT_LF_SLOW       /* answers after `arg` seconds */
};
#define PLANT_LINK_FAULTS 8

typedef struct plant_fault {
    enum plant_link_fault mode;
    double start, end; /* s of plant_time */
    double arg;        /* exception code, or delay (s) */
} plant_fault;

/* mean + rate t + amplitude sin(2 pi t / period) + a random walk */
typedef struct plant_state {
    double mean, amplitude, period, walk_sd; /* walk_sd: per sqrt(s) */
    double rate;                             /* a ramp, per s */
    double walk, value;
} plant_state;

typedef struct plant_sensor {
    /* the truth */
    double bias, drift, gain; /* unit, unit/s, fraction */
    double noise_sd, spike_prob, spike_size;
    enum plant_fail fail;
    double fail_start, fail_duration, fail_value;
    double fail_prob; /* PLANT_FAIL_SPIKE */
    double step;      /* PLANT_FAIL_STEP: the bias step now (0 outside its window) */
    /* how it is served */
    mbd_format format;
    unsigned n_regs;
    int mirror; /* also under the other function code: nothing else is there */
    /* this tick */
    double true_value, reading, served, stuck;
    int failing;
    uint16_t regs[2];
} plant_sensor;

typedef struct plant_link {
    double outage_start, outage_duration; /* duration 0: no outage */
    plant_fault faults[PLANT_LINK_FAULTS];
    unsigned n_faults;
    unsigned garbage_kind;                /* the next malformed reply's kind */
    char rtu_device[CFG_PATH_MAX];        /* our end of a pty pair; "" = make one */
    double path_delay;                    /* s, --path-delay: half each way */
    pthread_mutex_t lock;                 /* the maps: ticks write, replies read */
    modbus_mapping_t *map[256];           /* per unit id; NULL: not answered */
    /* TCP: the listener; RTU: our end of the line */
    int fd;
    int pty_slave;               /* RTU with our own pty: the slave, kept open */
    char pty_link[CFG_PATH_MAX]; /* the symlink we made to it, removed at exit */
} plant_link;

typedef struct plant {
    const fkfd_config *cfg;
    plant_state states[CFG_MAX_STATES];
    plant_sensor *sensors; /* cfg->n_sensors */
    plant_link *links;     /* cfg->n_links */
    uint64_t rng[4];
    uint64_t fail_rng[4];  /* failures' draws: the noise sequence stays the seed's */
    uint64_t tick;         /* ticks done; the model's time is tick * 10 ms */
    int64_t t0_ns;         /* CLOCK_MONOTONIC at tick 0 */
    FILE *truth;
    atomic_int stop;
} plant;

/* plant_conf.c */
int plant_conf_load(plant *p, const char *file, char *err, size_t err_size);
/* --fault NAME:MODE:START:END[:ARG[:PROB]] */
int plant_fault_arg(plant *p, const char *arg, char *err, size_t err_size);

/* plant_model.c */
void plant_seed(plant *p, uint64_t seed);
void plant_step(plant *p);    /* one tick: states, sensors, registers */
void plant_publish(plant *p); /* the registers into the maps */
void plant_truth_header(plant *p);
void plant_truth_row(plant *p, int64_t tick_ns);
void *plant_tick_main(void *p);
double plant_time(const plant *p);

/* plant_serve.c */
int plant_maps_init(plant *p, char *err, size_t err_size);
int plant_open_link(plant *p, uint32_t link, char *err, size_t err_size);
void plant_close_link(plant *p, uint32_t link);
int plant_in_outage(const plant *p, uint32_t link);
/* the link's fault now (PLANT_LF_NONE: none), and its argument */
enum plant_link_fault plant_link_fault_now(const plant *p, uint32_t link, double *arg);
void *plant_tcp_main(void *arg);
void *plant_rtu_main(void *arg);

typedef struct plant_server {
    plant *p;
    uint32_t link;
    pthread_t th;
} plant_server;

#endif
