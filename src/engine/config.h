/*
 * config.h - fkfd's configuration: parsed and checked into these structs
 * before anything is created (chrony conf.c, linuxptp config.c).  Every
 * error names file, line, key and reason.
 */
#ifndef FKFD_CONFIG_H
#define FKFD_CONFIG_H

#include "words.h"

#include <stddef.h>
#include <stdint.h>

#define CFG_NAME_MAX 48
#define CFG_UNIT_MAX 16
#define CFG_PATH_MAX 256
#define CFG_MAX_STATES 64
#define CFG_MAX_LINKS 64
#define CFG_MAX_SENSORS 1024
#define CFG_ERROR_MAX 512

enum cfg_link_type { CFG_LINK_TCP = 0, CFG_LINK_RTU = 1, CFG_LINK_CAN = 2 };

/* Bit numbering of a CAN signal, as in DBC files: intel is little-endian
 * (start = least significant bit), motorola big-endian (start = most
 * significant bit, in DBC's sawtooth numbering). */
enum cfg_byte_order { CFG_INTEL = 0, CFG_MOTOROLA = 1 };

/* The multiplexor of a multiplexed CAN signal: the signal is in a frame
 * only when the multiplexor field holds value. */
typedef struct cfg_can_mux {
    uint16_t start_bit;
    uint8_t length;
    uint8_t byte_order;        /* enum cfg_byte_order */
    uint32_t value;
} cfg_can_mux;

#define CFG_IFNAME_MAX 16      /* IFNAMSIZ */

/* How a value sits in Modbus registers. */
enum cfg_reg_type {
    CFG_UINT16 = 0,
    CFG_INT16,
    CFG_UINT32,
    CFG_INT32,
    CFG_FLOAT32
};

typedef struct cfg_state {
    char name[CFG_NAME_MAX];
    char unit[CFG_UNIT_MAX];
    double initial;            /* x0 */
    double initial_sigma;      /* sqrt(P0) diagonal */
    double process_noise;      /* random walk: variance grows by
                                  process_noise^2 * block_period per block */
} cfg_state;

typedef struct cfg_link {
    char name[CFG_NAME_MAX];
    enum cfg_link_type type;
    char host[CFG_NAME_MAX];   /* TCP */
    uint16_t port;
    char device[CFG_PATH_MAX]; /* RTU */
    uint32_t baud;
    char parity;               /* 'N', 'E', 'O' */
    uint8_t data_bits, stop_bits;
    uint8_t unit_id;
    double poll_period;        /* s */
    double timeout;            /* s, response timeout */
    double reconnect_max;      /* s, exponential backoff ceiling */
    uint32_t max_gap;          /* registers a coalesced read may skip */
    char interface[CFG_IFNAME_MAX]; /* CAN: network interface, e.g. vcan0 */
    int fd;                    /* CAN: accept CAN FD frames */
    char dbc[CFG_PATH_MAX];    /* CAN: DBC file, resolved against the config's
                                  folder; "" if none */
    int line;                  /* where it was configured */
} cfg_link;

typedef struct cfg_sensor {
    char name[CFG_NAME_MAX];
    char unit[CFG_UNIT_MAX];
    uint32_t link;             /* index into links */
    uint8_t unit_id;           /* defaults to the link's */
    uint8_t function;          /* 3 holding, 4 input */
    uint16_t address;          /* 0-based PDU address */
    enum cfg_reg_type type;
    enum word_order word_order;
    double scale, offset;      /* engineering = raw * scale + offset */
    double sigma;              /* noise sd, engineering units */
    double h[CFG_MAX_STATES];  /* the state combination it measures */
    int reference;             /* trusted: no calibration terms */
    double bias_sigma;         /* prior sd; 0: no bias term */
    double drift_sigma;        /* prior sd of the drift rate (unit/s); 0: none */
    double gain_sigma;         /* prior sd of the span error; 0: none */
    double range_min, range_max;
    double stale_after;        /* s without a sample: stale */
    /* CAN (on a link of type can); from the DBC when message/signal are set */
    uint32_t can_id;
    int extended;              /* 29-bit id */
    uint16_t start_bit;        /* DBC numbering, see cfg_byte_order */
    uint8_t length;            /* bits, 1..64 */
    uint8_t byte_order;        /* enum cfg_byte_order */
    int is_signed;
    int has_mux;
    cfg_can_mux mux;
    char message[CFG_NAME_MAX], signal[CFG_NAME_MAX]; /* DBC names, "" if none */
    double period;             /* s, expected message period */
    /* calibration columns in the core, -1 if absent */
    int bias_col, drift_col, gain_col;
    int line;
} cfg_sensor;

typedef struct cfg_modbus_server {
    int enabled;
    char listen[CFG_NAME_MAX];
    uint16_t port;
    uint8_t unit_id;
    uint32_t max_clients;
    double idle_timeout;       /* s */
    enum word_order word_order;
} cfg_modbus_server;

/* LCM publishing (lcmpub.h).  The URL is checked by config_lcm.c: fkfd
 * sends nothing beyond this host unless the user asks for it with a ttl. */
typedef struct cfg_lcm {
    int enabled;
    char url[CFG_PATH_MAX];    /* udpm://, file://...?mode=w|a, memq:// */
    char estimate_channel[CFG_NAME_MAX];
    char health_channel[CFG_NAME_MAX];
    char samples_channel[CFG_NAME_MAX];
    int publish_samples;
    uint32_t queue_blocks;     /* blocks the publisher may lag behind */
} cfg_lcm;

typedef struct fkfd_config {
    char file[CFG_PATH_MAX];
    double block_period;       /* T, s */
    double grace;              /* s after a block's end before it closes */
    uint32_t queue_size;       /* samples per driver queue */
    /* calibration */
    uint32_t window;           /* blocks; 0: use forgetting */
    double forgetting;
    double snoop_threshold;
    uint32_t snoop_max_iter;
    uint32_t fault_blocks;
    int reweight;
    /* plant */
    uint32_t n_states, n_links, n_sensors;
    cfg_state states[CFG_MAX_STATES];
    double A[CFG_MAX_STATES * CFG_MAX_STATES]; /* n x n row-major, compact
                                                  (A[i * n_states + j]), per block */
    cfg_link links[CFG_MAX_LINKS];
    cfg_sensor sensors[CFG_MAX_SENSORS];
    uint32_t n_cal;            /* calibration columns (0 if all sensors are
                                  references; the estimator then keeps one
                                  unused column) */
    cfg_modbus_server modbus;
    cfg_lcm lcm;
    /* not errors, but worth a line in the log (e.g. a calibration term
     * no sensor can ever observe) */
    uint32_t n_warnings;
    char warnings[16][CFG_ERROR_MAX];
} fkfd_config;

/* Read and check FILE.  On error returns -1 and writes
 * "FILE:LINE: KEY: reason" into err. */
int config_load(fkfd_config *cfg, const char *file, char *err, size_t err_size);
/* Same, from a string (tests); name is used in messages. */
int config_load_string(fkfd_config *cfg, const char *text, const char *name, char *err,
                       size_t err_size);

/* Print every key with its type, default and range (the table). */
void config_print_keys(void *stream);

int config_state_index(const fkfd_config *cfg, const char *name);
int config_link_index(const fkfd_config *cfg, const char *name);
int config_sensor_index(const fkfd_config *cfg, const char *name);

const char *config_reg_type_name(enum cfg_reg_type t);
/* Registers a value of this type occupies. */
unsigned config_reg_count(enum cfg_reg_type t);

#endif
