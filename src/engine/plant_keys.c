/*
 * plant_keys.c - the engine's own keys: the top level, calibration, the
 * states and the bus-independent part of links and sensors.  The buses'
 * keys are in drivers/<bus>/, the outputs' groups in src/outputs/.
 * conf/fkfd.conf sets every key; tests/unit/app/test_config.c checks that
 * in both directions.
 */
#include "cfg_ctx.h"
#include "fkf.h" /* the core's limits: what it refuses, the configuration refuses first */

#include <stdbool.h>
#include <string.h>

static const cfg_key calibration_keys[] = {
    KEY_INT("window", 600, 0, 1e7, 0, CK_AT(fkfd_config, window),
            "moving window of the calibration, in blocks; 0: use forgetting instead"),
    KEY_FLOAT("forgetting", 1, 0, 1, CK_MIN_OPEN, CK_AT(fkfd_config, forgetting),
              "forgetting factor per block, used only when window = 0 (1: no forgetting, "
              "infinite memory, as the core's default)"),
    KEY_FLOAT("snoop_threshold", 3.29, 0, 100, 0, CK_AT(fkfd_config, snoop_threshold),
              "|w| above this rejects a measurement as an outlier (3.29: alpha 0.001); 0: off"),
    KEY_INT("snoop_max_iter", 5, 0, 1000, 0, CK_AT(fkfd_config, snoop_max_iter),
            "most measurements rejected per block"),
    KEY_INT("fault_blocks", 10, 0, 1e6, 0, CK_AT(fkfd_config, fault_blocks),
            "a sensor rejected in this many consecutive blocks is flagged faulty"),
    KEY_INT("readmit_blocks", 10, 2, FKF_MAX_READMIT_BLOCKS, CK_OFF_OR_MIN,
            CK_AT(fkfd_config, readmit_blocks),
            "a rejected sensor whose last this many rejected blocks show one offset with its own "
            "noise has stepped: its bias is re-opened (forgetting only); 0: no step search"),
    KEY_BOOL("reweight", false, 0, CK_AT(fkfd_config, reweight),
             "scale each sensor's variance by its estimated variance factor"),
};

static const cfg_key state_keys[] = {
    /* a letter first: states are keys of measures, and libconfig keys
     * cannot start with "_" (plant.c checks it) */
    KEY_NEED("name", CK_STRING, CK_IDENT, CK_AT(cfg_state, name),
             "state name, unique; used in output columns and measures",
             .range_text = "[A-Za-z][A-Za-z0-9_]*, < " CK_STR(CFG_NAME_MAX) " chars"),
    KEY_STRING("unit", "", CK_TEXT, CK_AT(cfg_state, unit), "engineering unit, for display only"),
    /* magnitudes within the core's FKF_MAX_MAGNITUDE and sigmas within
     * [FKF_MIN_SIGMA, FKF_MAX_MAGNITUDE]: beyond, the squares and
     * products of a step overflow or underflow and every block fails */
    KEY_FLOAT("initial", 0, -FKF_MAX_MAGNITUDE, FKF_MAX_MAGNITUDE, 0, CK_AT(cfg_state, initial),
              "initial estimate x0"),
    KEY_FLOAT("initial_sigma", 1000, FKF_MIN_SIGMA, FKF_MAX_MAGNITUDE, 0,
              CK_AT(cfg_state, initial_sigma), "standard deviation of the initial estimate"),
    KEY_FLOAT("process_noise", 0.01, 0, FKF_MAX_MAGNITUDE, 0, CK_AT(cfg_state, process_noise),
              "random walk, unit per sqrt(s): variance grows by process_noise^2 * block_period "
              "per block"),
};

/* links[] and sensors[]: the engine's keys; each bus adds its own, and
 * .order places them all in one list (cfg_merge) */
static const cfg_key link_keys[] = {
    KEY_NEED("name", CK_STRING, CK_IDENT, CK_AT(cfg_link, name),
             "link name, unique; sensors refer to it", .order = 10),
    /* choices and description come from the buses' link types */
    KEY_NEED("type", CK_ENUM, CK_LINK_TYPE, CK_AT(cfg_link, type), NULL, .order = 20),
    KEY_FLOAT("reconnect_max", 10, 0.01, 3600, 0, CK_AT(cfg_link, reconnect_max),
              "ceiling of the exponential reconnect backoff, seconds", .order = 160),
};

static const cfg_key sensor_keys[] = {
    KEY_NEED("name", CK_STRING, CK_IDENT, CK_AT(cfg_sensor, name),
             "sensor name (tag), unique; used in replay input and output", .order = 10),
    KEY_NEED("link", CK_STRING, 0, CK_CODE, "the link it is polled over",
             .range_text = "a link's name", .order = 20),
    /* a value beyond FKF_MAX_MAGNITUDE is never used by the core */
    KEY_FLOAT("scale", 1, -FKF_MAX_MAGNITUDE, FKF_MAX_MAGNITUDE, CK_NONZERO,
              CK_AT(cfg_sensor, scale), "engineering value = raw * scale + offset",
              .range_text = "[-1e+12, 1e+12], != 0", .order = 80),
    KEY_FLOAT("offset", 0, -FKF_MAX_MAGNITUDE, FKF_MAX_MAGNITUDE, 0, CK_AT(cfg_sensor, offset),
              "engineering value = raw * scale + offset", .order = 90),
    KEY_STRING("unit", "", CK_TEXT, CK_AT(cfg_sensor, unit), "engineering unit, for display only",
               .order = 100),
    /* the core skips every row whose sigma is outside this (FKF_ROW_SIGMA) */
    KEY_NEED("sigma", CK_FLOAT, 0, CK_AT(cfg_sensor, sigma),
             "noise standard deviation, engineering units", .min = FKF_MIN_SIGMA,
             .max = FKF_MAX_MAGNITUDE, .order = 110),
    KEY_NEED("measures", CK_MAP, 0, CK_CODE,
             "what it measures: sum of coefficient * state (the row h)",
             .range_text = "{ state = coefficient; ... }", .order = 120),
    KEY_BOOL("reference", false, 0, CK_AT(cfg_sensor, reference),
             "trusted: no calibration terms (bias, drift, gain must be absent or 0)", .order = 130),
    KEY_FLOAT("bias", 0, FKF_MIN_SIGMA, FKF_MAX_MAGNITUDE, CK_OFF_OR_MIN,
              CK_AT(cfg_sensor, bias_sigma),
              "prior sd of a constant offset, engineering units; 0: no bias term", .order = 140),
    KEY_FLOAT("drift", 0, FKF_MIN_SIGMA, FKF_MAX_MAGNITUDE, CK_OFF_OR_MIN,
              CK_AT(cfg_sensor, drift_sigma),
              "prior sd of a drift rate, engineering units per second; 0: no drift term",
              .order = 150),
    KEY_FLOAT("gain", 0, FKF_MIN_SIGMA, FKF_MAX_MAGNITUDE, CK_OFF_OR_MIN,
              CK_AT(cfg_sensor, gain_sigma),
              "prior sd of the span error, a fraction (0.01 = 1 %); 0: no gain term", .order = 160),
    /* random walks: a variance q^2 T per block, within the core's bound
     * (FKF_MAX_MAGNITUDE^2) for any block_period up to an hour */
    KEY_FLOAT("bias_walk", 0, 0, 1e10, 0, CK_AT(cfg_sensor, bias_walk),
              "random walk of the bias, engineering units per sqrt(s): its variance grows by "
              "bias_walk^2 * block_period per block; 0: constant (needs bias and "
              "calibration.window = 0)",
              .order = 165),
    KEY_FLOAT("drift_walk", 0, 0, 1e10, 0, CK_AT(cfg_sensor, drift_walk),
              "random walk of the drift rate, engineering units per second per sqrt(s); 0: "
              "constant (needs drift and calibration.window = 0)",
              .order = 166),
    KEY_FLOAT("gain_walk", 0, 0, 1e10, 0, CK_AT(cfg_sensor, gain_walk),
              "random walk of the span error, a fraction per sqrt(s); 0: constant (needs gain "
              "and calibration.window = 0)",
              .order = 167),
    KEY_NEST("range", CK_ARRAY, 0, NULL, "values outside are discarded as implausible",
             .def_text = "[-1e30, 1e30]", .range_text = "[min, max], min < max", .order = 170),
    /* the default is 3 sample periods of the sensor's bus (plant.c); the
     * buses add their notes to the description (cfg_merge) */
    KEY_DERIVED("stale_after", CK_FLOAT, "3*poll_period", 0.001, 86400, 0,
                CK_AT(cfg_sensor, stale_after),
                "seconds without a sample before it is marked stale", .order = 180),
};

/* common[]: calibration terms shared by several sensors (cfg_common.c) */
static const cfg_key common_keys[] = {
    KEY_NEED("name", CK_STRING, CK_IDENT, CK_AT(cfg_common, name),
             "name of the common factor, unique among states, sensors and common factors; "
             "its output columns"),
    KEY_NEED("sensors", CK_ARRAY, 0, CK_CODE,
             "the member sensors: the factor is added to each one's reading",
             .range_text = "[\"sensor\", ...], 1.." CK_STR(CFG_MAX_SENSORS) " names"),
    KEY_STRING("times", "", 0, CK_AT(cfg_common, times),
               "\"\": a common offset (F = 1); a state's or a sensor's name: a coefficient times "
               "that state or that sensor's measured quantity h s (F = its value at the forecast)",
               .range_text = "\"\", a state or a sensor"),
    KEY_NEED("sigma", CK_FLOAT, 0, CK_AT(cfg_common, sigma),
             "prior sd of the factor (prior mean 0): the members' unit, or their unit per unit "
             "of times", .min = FKF_MIN_SIGMA, .max = FKF_MAX_MAGNITUDE),
    KEY_FLOAT("walk", 0, 0, 1e10, 0, CK_AT(cfg_common, walk),
              "random walk of the factor, its unit per sqrt(s): its variance grows by walk^2 * "
              "block_period per block; 0: constant (a walk needs calibration.window = 0)"),
    KEY_STRING("unit", "", CK_TEXT, CK_AT(cfg_common, unit), "unit, for display only"),
};

/* what fkfd learnt, kept across restarts (statefile.h) */
static const cfg_key state_dir_keys[] = {
    KEY_STRING("directory", "", 0, CK_AT(fkfd_config, state_dir),
               "folder of fkfd.state and fkfd.state.prev; \"\": $STATE_DIRECTORY "
               "(systemd's StateDirectory=), or nothing kept"),
    KEY_FLOAT("save_interval", 60, 0.1, 86400, 0, CK_AT(fkfd_config, save_interval),
              "seconds between saves (and one at stop)"),
};

const cfg_table cfg_calibration_table = CK_TABLE(calibration_keys);
const cfg_table cfg_state_dir_table = CK_TABLE(state_dir_keys);
const cfg_table cfg_state_table = CK_TABLE(state_keys);
const cfg_table cfg_link_table = CK_TABLE(link_keys);
const cfg_table cfg_sensor_table = CK_TABLE(sensor_keys);
const cfg_table cfg_common_table = CK_TABLE(common_keys);

static const cfg_key top_keys[] = {
    /* config.c refuses a file with template = true before anything else */
    KEY_BOOL("template", false, 0, CK_CODE,
             "true only in the installed template (/etc/fkfd/fkfd.conf): fkfd refuses to run "
             "until the plant is described and this line deleted"),
    KEY_FLOAT("block_period", 0.1, 0.001, 3600, 0, CK_AT(fkfd_config, block_period),
              "length T of a time block, seconds"),
    KEY_DERIVED("grace", CK_FLOAT, "0.25*block_period", 0, INF, 0, CK_AT(fkfd_config, grace),
                "seconds after a block's end before it is closed",
                .range_text = "[0, block_period)"),
    KEY_INT("queue_size", 4096, 16, 1048576, 0, CK_AT(fkfd_config, queue_size),
            "samples each driver queue holds (fixed at start)"),
    /* src/app/footprint.c applies it: --check, the start and a reload */
    KEY_INT("memory_budget", 1024, 1, 16777216, 0, CK_AT(fkfd_config, memory_budget),
            "MiB that fkfd may fix at start-up at most (estimator, state captures, queues, "
            "buffers): a configuration that needs more is refused by --check and at start "
            "(--allow-large runs it anyway)"),
    KEY_NEST("calibration", CK_GROUP, 0, &cfg_calibration_table,
             "how the calibration is estimated"),
    KEY_NEST("states", CK_LIST, CK_REQUIRED | CK_LATE, &cfg_state_table, "the process states",
             .range_text = "1.." CK_STR(CFG_MAX_STATES) " groups"),
    KEY_NEST("dynamics", CK_ARRAY, 0, NULL,
             "per-block transition matrix A, row-major (n = number of states)",
             .def_text = "identity", .range_text = "n*n numbers"),
    /* the description is the buses' (cfg_merge) */
    KEY_NEST("links", CK_LIST, CK_REQUIRED | CK_LATE, &cfg_link_table, NULL,
             .range_text = "1.." CK_STR(CFG_MAX_LINKS) " groups"),
    KEY_NEST("sensors", CK_LIST, CK_REQUIRED | CK_LATE, &cfg_sensor_table, "the measurements",
             .range_text = "1.." CK_STR(CFG_MAX_SENSORS) " groups"),
    KEY_NEST("common", CK_LIST, 0, &cfg_common_table,
             "common factors: calibration terms shared by several sensors",
             .def_text = "()", .range_text = "0.." CK_STR(CFG_MAX_COMMON) " groups"),
    KEY_NEST("state", CK_GROUP, 0, &cfg_state_dir_table,
             "the calibration kept across restarts"),
};

const cfg_table cfg_top_table = CK_TABLE(top_keys);

int cfg_key_index(const cfg_table *t, const char *name)
{
    for (size_t i = 0; i < t->n; i++)
        if (strcmp(t->keys[i].name, name) == 0)
            return (int)i;
    return -1;
}
