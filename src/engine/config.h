/*
 * config.h - fkfd's configuration: parsed and checked into these structs
 * before anything is created (chrony conf.c, linuxptp config.c).  Every
 * error names file, line, key and reason.
 */
#ifndef FKFD_CONFIG_H
#define FKFD_CONFIG_H

#include <stddef.h>
#include <stdint.h>

#define CFG_NAME_MAX 48
#define CFG_UNIT_MAX 16
#define CFG_PATH_MAX 256
#define CFG_MAX_STATES 64
#define CFG_MAX_LINKS 64
#define CFG_MAX_SENSORS 1024
/* common factors (calibration terms shared by sensors), and how many of
 * them one sensor may be a member of (its row's terms: TERMS_MAX) */
#define CFG_MAX_COMMON 64
#define CFG_SENSOR_COMMON_MAX 4
/* Most |entry| of dynamics: a state multiplied by more per block leaves
 * what any sensor can measure (the core's FKF_MAX_MAGNITUDE, 1e12) within
 * two blocks, and 1e300 overflows the first step's A C A'. */
#define CFG_MAX_DYNAMICS 1e6
#define CFG_MAX_SECTIONS 4
#define CFG_ERROR_MAX 512
/* Room for a bus's own part of a link, of a sensor, and for an output's
 * group (cfg_bus.link_size, .sensor_size, cfg_section.size must fit). */
#define CFG_BUS_LINK_MAX 512
#define CFG_BUS_SENSOR_MAX 192
#define CFG_SECTION_MAX 1024

struct cfg_bus;
struct cfg_schema;
struct cfg_section;

typedef struct cfg_state {
    char name[CFG_NAME_MAX];
    char unit[CFG_UNIT_MAX];
    double initial;            /* x0 */
    double initial_sigma;      /* sqrt(P0) diagonal */
    double process_noise;      /* random walk: variance grows by
                                  process_noise^2 * block_period per block */
} cfg_state;

/* A link: the engine's part; what its bus needs is in bus_data, laid out
 * and read by the bus alone. */
typedef struct cfg_link {
    char name[CFG_NAME_MAX];
    uint32_t type;             /* index into the schema's link types */
    const struct cfg_bus *bus;
    uint32_t bus_type;         /* index into bus->types */
    double reconnect_max;      /* s, exponential backoff ceiling */
    int line;                  /* where it was configured */
    _Alignas(16) unsigned char bus_data[CFG_BUS_LINK_MAX];
} cfg_link;

/* A sensor: the plant model's part (what it measures, how well, its
 * calibration terms); how its bus reads it is in bus_data. */
typedef struct cfg_sensor {
    char name[CFG_NAME_MAX];
    char unit[CFG_UNIT_MAX];
    uint32_t index;            /* in cfg->sensors: the sample's sensor */
    uint32_t link;             /* index into links */
    double scale, offset;      /* engineering = raw * scale + offset */
    double sigma;              /* noise sd, engineering units */
    double h[CFG_MAX_STATES];  /* the state combination it measures */
    int reference;             /* trusted: no calibration terms */
    double bias_sigma;         /* prior sd; 0: no bias term */
    double drift_sigma;        /* prior sd of the drift rate (unit/s); 0: none */
    double gain_sigma;         /* prior sd of the span error; 0: none */
    /* random walk of each term, its unit per sqrt(s) (drift: unit/s per
     * sqrt(s)); 0: constant.  Variance per block: walk^2 * block_period */
    double bias_walk, drift_walk, gain_walk;
    double range_min, range_max;
    double stale_after;        /* s without a sample: stale */
    double sample_period;      /* s between its samples, as its bus delivers them */
    /* calibration columns in the core, -1 if absent */
    int bias_col, drift_col, gain_col;
    /* the common factors it is a member of (indices into cfg->common) */
    uint32_t n_common;
    uint16_t common[CFG_SENSOR_COMMON_MAX];
    int line;
    _Alignas(16) unsigned char bus_data[CFG_BUS_SENSOR_MAX];
} cfg_sensor;

/* A common factor: one calibration parameter in several sensors' rows.
 * Without `times` it is an offset shared by its members (F = 1); with it,
 * a coefficient times a state or another sensor's quantity (F = g s, g
 * the state's unit vector or that sensor's h; the core's
 * FKF_TERM_PRODUCT, linearised at the forecast). */
typedef struct cfg_common {
    char name[CFG_NAME_MAX];
    char unit[CFG_UNIT_MAX];
    char times[CFG_NAME_MAX];  /* "": a common offset */
    double sigma;              /* prior sd (prior mean 0) */
    double walk;               /* random walk, unit per sqrt(s); 0: constant */
    int times_state, times_sensor; /* what times names, -1 */
    double g[CFG_MAX_STATES];  /* the combination it multiplies (times given) */
    uint32_t n_members;
    int col;                   /* its calibration column */
    int line;
} cfg_common;

typedef struct fkfd_config {
    char file[CFG_PATH_MAX];
    double block_period;       /* T, s */
    double grace;              /* s after a block's end before it closes */
    uint32_t queue_size;       /* samples per driver queue */
    uint32_t memory_budget;    /* MiB fixed at start-up at most (footprint.h) */
    /* calibration */
    uint32_t window;           /* blocks; 0: use forgetting */
    double forgetting;
    double snoop_threshold;
    uint32_t snoop_max_iter;
    uint32_t fault_blocks;
    uint32_t readmit_blocks;   /* misclosures tested for a step; 0: no search */
    int reweight;
    /* what fkfd learnt, kept across restarts (statefile.h) */
    char state_dir[CFG_PATH_MAX];  /* "": $STATE_DIRECTORY, or none */
    double save_interval;          /* s */
    /* plant */
    uint32_t n_states, n_links, n_sensors;
    cfg_state states[CFG_MAX_STATES];
    double A[CFG_MAX_STATES * CFG_MAX_STATES]; /* n x n row-major, compact
                                                  (A[i * n_states + j]), per block */
    cfg_link links[CFG_MAX_LINKS];
    cfg_sensor sensors[CFG_MAX_SENSORS];
    uint32_t n_common;
    cfg_common common[CFG_MAX_COMMON];
    uint32_t n_cal;            /* calibration columns (0 if all sensors are
                                  references; the estimator then keeps one
                                  unused column) */
    /* the outputs' groups, in the schema's order (config_section) */
    _Alignas(16) unsigned char section_data[CFG_MAX_SECTIONS][CFG_SECTION_MAX];
    const struct cfg_schema *schema;
    /* not errors, but worth a line in the log (e.g. a calibration term
     * no sensor can ever observe) */
    uint32_t n_warnings;
    char warnings[16][CFG_ERROR_MAX];
    /* combinations of calibration terms no data can determine (observe.c),
     * each in a warning; -1: not checked */
    int obs_undetermined;
} fkfd_config;

/* Read and check FILE against schema (cfg_schema.h: the buses and the
 * outputs' groups).  On error returns -1 and writes "FILE:LINE: KEY:
 * reason" into err. */
int config_load(fkfd_config *cfg, const struct cfg_schema *schema, const char *file, char *err,
                size_t err_size);
/* Same, from a string (tests); name is used in messages. */
int config_load_string(fkfd_config *cfg, const struct cfg_schema *schema, const char *text,
                       const char *name, char *err, size_t err_size);

/* Print every key with its type, default and range (the tables). */
void config_print_keys(void *stream, const struct cfg_schema *schema);
/* The same keys as the manual page fkfd.conf(5), in roff (fkfd --keys=man);
 * version goes into its header. */
void config_print_keys_man(void *stream, const struct cfg_schema *schema, const char *version);

/* Why a file with `template = true;` (the installed template) is refused:
 * "FILE:LINE: template: " CFG_TEMPLATE_REASON. */
#define CFG_TEMPLATE_REASON                                                                        \
    "this is fkfd's template configuration: describe your plant (README, \"Running in "          \
    "production\") and delete this line"

int config_state_index(const fkfd_config *cfg, const char *name);
int config_link_index(const fkfd_config *cfg, const char *name);
int config_sensor_index(const fkfd_config *cfg, const char *name);
int config_common_index(const fkfd_config *cfg, const char *name);
/* An output's group as parsed (its defaults if absent from the file);
 * NULL if the schema has no such section. */
const void *config_section(const fkfd_config *cfg, const struct cfg_section *sec);

#endif
