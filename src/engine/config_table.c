/*
 * config_table.c - every configuration key with its type, default and
 * range.  The parser (config.c) and config_print_keys() both read these
 * tables and nothing else, so the documentation cannot disagree with what
 * is accepted (linuxptp config.c).  conf/fkfd.conf sets every key listed
 * here; tests/unit/test_config.c checks that in both directions.
 */
#include "config_priv.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#define INF HUGE_VAL
#define AT(type, field) offsetof(type, field), sizeof(((type *)0)->field)
#define CODE 0, 0 /* stored by code, not by the generic parser */
#define STR_(x) #x
#define STR(x) STR_(x)

static const cfg_key calibration_keys[] = {
    {"window", CK_INT, 0, "600", 600, 0, 1e7, NULL, NULL, AT(fkfd_config, window), NULL,
     "moving window of the calibration, in blocks; 0: use forgetting instead"},
    {"forgetting", CK_FLOAT, CK_MIN_OPEN, "0.999", 0.999, 0, 1, NULL, NULL,
     AT(fkfd_config, forgetting), NULL,
     "forgetting factor per block, used only when window = 0"},
    {"snoop_threshold", CK_FLOAT, 0, "3.29", 3.29, 0, 100, NULL, NULL,
     AT(fkfd_config, snoop_threshold), NULL,
     "|w| above this rejects a measurement as an outlier (3.29: alpha 0.001); 0: off"},
    {"snoop_max_iter", CK_INT, 0, "5", 5, 0, 1000, NULL, NULL, AT(fkfd_config, snoop_max_iter),
     NULL, "most measurements rejected per block"},
    {"fault_blocks", CK_INT, 0, "10", 10, 0, 1e6, NULL, NULL, AT(fkfd_config, fault_blocks), NULL,
     "a sensor rejected in this many consecutive blocks is flagged faulty"},
    {"reweight", CK_BOOL, 0, "false", 0, 0, 0, NULL, NULL, AT(fkfd_config, reweight), NULL,
     "scale each sensor's variance by its estimated variance factor"},
};

static const cfg_key state_keys[] = {
    /* a letter first: states are keys of measures, and libconfig keys
     * cannot start with "_" (config_plant.c checks it) */
    {"name", CK_STRING, CK_REQUIRED | CK_IDENT, NULL, 0, 0, 0,
     "[A-Za-z][A-Za-z0-9_]*, < " STR(CFG_NAME_MAX) " chars", NULL, AT(cfg_state, name), NULL,
     "state name, unique; used in output columns and measures"},
    {"unit", CK_STRING, 0, "", 0, 0, 0, NULL, NULL, AT(cfg_state, unit), NULL,
     "engineering unit, for display only"},
    {"initial", CK_FLOAT, 0, "0", 0, -INF, INF, NULL, NULL, AT(cfg_state, initial), NULL,
     "initial estimate x0"},
    {"initial_sigma", CK_FLOAT, CK_MIN_OPEN, "1000", 1000, 0, INF, NULL, NULL,
     AT(cfg_state, initial_sigma), NULL, "standard deviation of the initial estimate"},
    {"process_noise", CK_FLOAT, 0, "0.01", 0.01, 0, INF, NULL, NULL,
     AT(cfg_state, process_noise), NULL,
     "random walk, unit per sqrt(s): variance grows by process_noise^2 * block_period per block"},
};

static const cfg_key link_keys[] = {
    {"name", CK_STRING, CK_REQUIRED | CK_IDENT, NULL, 0, 0, 0, NULL, NULL, AT(cfg_link, name),
     NULL, "link name, unique; sensors refer to it"},
    {"type", CK_ENUM, CK_REQUIRED, NULL, 0, 0, 0, NULL, "tcp|rtu|can", AT(cfg_link, type), NULL,
     "Modbus TCP, Modbus RTU (serial) or CAN (SocketCAN)"},
    {"host", CK_STRING, CK_TCP | CK_NONEMPTY, "127.0.0.1", 0, 0, 0, NULL, NULL,
     AT(cfg_link, host), NULL, "tcp only: address of the Modbus TCP server"},
    {"port", CK_INT, CK_TCP, "502", 502, 1, 65535, NULL, NULL, AT(cfg_link, port), NULL,
     "tcp only: TCP port"},
    {"device", CK_STRING, CK_RTU | CK_REQUIRED | CK_NONEMPTY, NULL, 0, 0, 0, NULL, NULL,
     AT(cfg_link, device), NULL, "rtu only: serial device, e.g. /dev/ttyUSB0"},
    {"baud", CK_INT, CK_RTU | CK_CHOICES, "19200", 19200, 1200, 115200, NULL,
     "1200|2400|4800|9600|19200|38400|57600|115200", AT(cfg_link, baud), NULL,
     "rtu only: bits per second"},
    {"parity", CK_ENUM, CK_RTU | CK_LETTER, "N", 0, 0, 0, NULL, "N|E|O", AT(cfg_link, parity),
     NULL, "rtu only: none, even or odd"},
    {"data_bits", CK_INT, CK_RTU | CK_CHOICES, "8", 8, 7, 8, NULL, "7|8",
     AT(cfg_link, data_bits), NULL, "rtu only: data bits per character"},
    {"stop_bits", CK_INT, CK_RTU | CK_CHOICES, "1", 1, 1, 2, NULL, "1|2",
     AT(cfg_link, stop_bits), NULL, "rtu only: stop bits"},
    {"interface", CK_STRING, CK_CAN | CK_REQUIRED | CK_NONEMPTY, NULL, 0, 0, 0, NULL, NULL,
     AT(cfg_link, interface), NULL, "can only: network interface, e.g. can0 or vcan0"},
    {"fd", CK_BOOL, CK_CAN, "false", 0, 0, 0, NULL, NULL, AT(cfg_link, fd), NULL,
     "can only: also receive CAN FD frames (payloads up to 64 bytes)"},
    {"dbc", CK_STRING, CK_CAN | CK_NONEMPTY, "", 0, 0, 0, "a path", NULL, CODE, NULL,
     "can only: DBC file for sensors given by message and signal (relative: to this file's "
     "folder)"},
    {"unit_id", CK_INT, CK_TCP | CK_RTU, "1", 1, 0, 247, NULL, NULL, AT(cfg_link, unit_id), NULL,
     "Modbus unit (slave) id; the default for the link's sensors"},
    {"poll_period", CK_FLOAT, CK_TCP | CK_RTU | CK_DERIVED, "block_period", 0, 0.001, 3600, NULL, NULL,
     AT(cfg_link, poll_period), NULL, "seconds between polls of the link's sensors"},
    {"timeout", CK_FLOAT, CK_TCP | CK_RTU | CK_DERIVED, "0.5*poll_period", 0, 0.001, 60, NULL, NULL,
     AT(cfg_link, timeout), NULL, "response timeout, seconds (the default is at most 60)"},
    {"reconnect_max", CK_FLOAT, 0, "10", 10, 0.01, 3600, NULL, NULL,
     AT(cfg_link, reconnect_max), NULL, "ceiling of the exponential reconnect backoff, seconds"},
    {"max_gap", CK_INT, CK_TCP | CK_RTU, "8", 8, 0, 124, NULL, NULL, AT(cfg_link, max_gap), NULL,
     "unused registers one coalesced read may span between sensors"},
};

static const cfg_key sensor_keys[] = {
    {"name", CK_STRING, CK_REQUIRED | CK_IDENT, NULL, 0, 0, 0, NULL, NULL,
     AT(cfg_sensor, name), NULL, "sensor name (tag), unique; used in replay input and output"},
    {"link", CK_STRING, CK_REQUIRED, NULL, 0, 0, 0, "a link's name", NULL, CODE, NULL,
     "the link it is polled over"},
    {"unit_id", CK_INT, CK_TCP | CK_RTU | CK_DERIVED, "the link's", 0, 0, 247, NULL, NULL,
     AT(cfg_sensor, unit_id), NULL, "Modbus unit id of the device"},
    {"function", CK_INT, CK_TCP | CK_RTU | CK_CHOICES, "4", 4, 3, 4, NULL, "3|4", AT(cfg_sensor, function), NULL,
     "3: holding registers, 4: input registers"},
    {"address", CK_INT, CK_TCP | CK_RTU | CK_REQUIRED, NULL, 0, 0, 65535, NULL, NULL, AT(cfg_sensor, address),
     NULL, "first register, 0-based PDU address"},
    {"type", CK_ENUM, CK_TCP | CK_RTU, "float32", CFG_FLOAT32, 0, 0, NULL, "uint16|int16|uint32|int32|float32",
     AT(cfg_sensor, type), NULL, "how the raw value sits in the registers (32-bit: 2 registers)"},
    {"word_order", CK_ENUM, CK_TCP | CK_RTU, "ABCD", WORD_ABCD, 0, 0, NULL, "ABCD|CDAB|BADC|DCBA",
     AT(cfg_sensor, word_order), NULL, "byte order of 32-bit types, A most significant"},
    {"scale", CK_FLOAT, CK_NONZERO, "1", 1, -INF, INF, "!= 0", NULL, AT(cfg_sensor, scale), NULL,
     "engineering value = raw * scale + offset"},
    {"offset", CK_FLOAT, 0, "0", 0, -INF, INF, NULL, NULL, AT(cfg_sensor, offset), NULL,
     "engineering value = raw * scale + offset"},
    {"unit", CK_STRING, 0, "", 0, 0, 0, NULL, NULL, AT(cfg_sensor, unit), NULL,
     "engineering unit, for display only"},
    {"sigma", CK_FLOAT, CK_REQUIRED | CK_MIN_OPEN, NULL, 0, 0, INF, NULL, NULL,
     AT(cfg_sensor, sigma), NULL, "noise standard deviation, engineering units"},
    {"measures", CK_MAP, CK_REQUIRED, NULL, 0, 0, 0, "{ state = coefficient; ... }", NULL, CODE,
     NULL, "what it measures: sum of coefficient * state (the row h)"},
    {"reference", CK_BOOL, 0, "false", 0, 0, 0, NULL, NULL, AT(cfg_sensor, reference), NULL,
     "trusted: no calibration terms (bias, drift, gain must be absent or 0)"},
    {"bias", CK_FLOAT, 0, "0", 0, 0, INF, NULL, NULL, AT(cfg_sensor, bias_sigma), NULL,
     "prior sd of a constant offset, engineering units; 0: no bias term"},
    {"drift", CK_FLOAT, 0, "0", 0, 0, INF, NULL, NULL, AT(cfg_sensor, drift_sigma), NULL,
     "prior sd of a drift rate, engineering units per second; 0: no drift term"},
    {"gain", CK_FLOAT, 0, "0", 0, 0, INF, NULL, NULL, AT(cfg_sensor, gain_sigma), NULL,
     "prior sd of the span error, a fraction (0.01 = 1 %); 0: no gain term"},
    {"range", CK_ARRAY, 0, "[-1e30, 1e30]", 0, 0, 0, "[min, max], min < max", NULL, CODE, NULL,
     "values outside are discarded as implausible"},
    {"stale_after", CK_FLOAT, CK_DERIVED, "3*poll_period", 0, 0.001, 86400, NULL, NULL,
     AT(cfg_sensor, stale_after), NULL,
     "seconds without a sample before it is marked stale (can: default 3*period)"},
    /* CAN: either can_id, start_bit, length (...) or message and signal */
    {"can_id", CK_INT, CK_CAN, NULL, 0, 0, 0x1FFFFFFF, "0..0x7FF, ext 0x1FFFFFFF", NULL,
     AT(cfg_sensor, can_id), NULL, "can only: message id (required unless message is given)"},
    {"extended", CK_BOOL, CK_CAN, "false", 0, 0, 0, NULL, NULL, AT(cfg_sensor, extended), NULL,
     "can only: can_id is a 29-bit extended id"},
    {"start_bit", CK_INT, CK_CAN, NULL, 0, 0, 511, NULL, NULL, AT(cfg_sensor, start_bit), NULL,
     "can only: DBC start bit (intel: LSB, motorola: MSB); required unless message"},
    {"length", CK_INT, CK_CAN, NULL, 0, 1, 64, NULL, NULL, AT(cfg_sensor, length), NULL,
     "can only: signal length in bits; required unless message"},
    {"byte_order", CK_ENUM, CK_CAN, "intel", CFG_INTEL, 0, 0, NULL, "intel|motorola",
     AT(cfg_sensor, byte_order), NULL,
     "can only: intel little-endian (DBC @1), motorola big-endian (DBC @0)"},
    {"signed", CK_BOOL, CK_CAN, "false", 0, 0, 0, NULL, NULL, AT(cfg_sensor, is_signed), NULL,
     "can only: the raw value is two's complement"},
    {"mux", CK_GROUP, CK_CAN, NULL, 0, 0, 0, NULL, NULL, CODE, &cfg_mux_table,
     "can only: present only in frames whose multiplexor holds value"},
    {"message", CK_STRING, CK_CAN | CK_IDENT, "", 0, 0, 0, NULL, NULL,
     AT(cfg_sensor, message), NULL,
     "can only: message name in the link's dbc (then can_id ... scale, offset come from it)"},
    {"signal", CK_STRING, CK_CAN | CK_IDENT, "", 0, 0, 0, NULL, NULL,
     AT(cfg_sensor, signal), NULL, "can only: signal name in that message"},
    {"period", CK_FLOAT, CK_CAN | CK_DERIVED, "block_period", 0, 0.001, 3600, NULL, NULL,
     AT(cfg_sensor, period), NULL, "can only: expected seconds between the messages"},
};

static const cfg_key mux_keys[] = {
    {"start_bit", CK_INT, CK_REQUIRED, NULL, 0, 0, 511, NULL, NULL, AT(cfg_can_mux, start_bit),
     NULL, "start bit of the multiplexor signal"},
    {"length", CK_INT, CK_REQUIRED, NULL, 0, 1, 32, NULL, NULL, AT(cfg_can_mux, length), NULL,
     "its length in bits"},
    {"byte_order", CK_ENUM, 0, "intel", CFG_INTEL, 0, 0, NULL, "intel|motorola",
     AT(cfg_can_mux, byte_order), NULL, "its byte order"},
    {"value", CK_INT, CK_REQUIRED, NULL, 0, 0, 4294967295.0, NULL, NULL, AT(cfg_can_mux, value),
     NULL, "the multiplexor value that selects this signal"},
};

static const cfg_key modbus_keys[] = {
    {"enabled", CK_BOOL, 0, "true", 1, 0, 0, NULL, NULL, AT(cfg_modbus_server, enabled), NULL,
     "serve the results as Modbus registers"},
    {"listen", CK_STRING, CK_IPV4, "127.0.0.1", 0, 0, 0, NULL, NULL,
     AT(cfg_modbus_server, listen), NULL, "IPv4 address to listen on (0.0.0.0: all)"},
    {"port", CK_INT, 0, "1502", 1502, 1, 65535, NULL, NULL, AT(cfg_modbus_server, port), NULL,
     "TCP port"},
    {"unit_id", CK_INT, 0, "1", 1, 0, 247, NULL, NULL, AT(cfg_modbus_server, unit_id), NULL,
     "unit id it answers to"},
    {"max_clients", CK_INT, 0, "16", 16, 1, 1000, NULL, NULL, AT(cfg_modbus_server, max_clients),
     NULL, "most simultaneous client connections"},
    {"idle_timeout", CK_FLOAT, 0, "60", 60, 0.1, 86400, NULL, NULL,
     AT(cfg_modbus_server, idle_timeout), NULL, "seconds before an idle client is dropped"},
    {"word_order", CK_ENUM, 0, "ABCD", WORD_ABCD, 0, 0, NULL, "ABCD|CDAB|BADC|DCBA",
     AT(cfg_modbus_server, word_order), NULL, "word order of the served 32-bit values"},
};

/* LCM channel names (config_lcm.c checks them) */
#define CHANNEL "printable, no spaces, < " STR(CFG_NAME_MAX) " chars, distinct"

static const cfg_key lcm_keys[] = {
    {"enabled", CK_BOOL, 0, "false", 0, 0, 0, NULL, NULL, AT(cfg_lcm, enabled), NULL,
     "publish every block's estimate and health (and samples) on LCM"},
    {"url", CK_STRING, CK_NONEMPTY, "udpm://239.255.76.67:7667?ttl=0", 0, 0, 0,
     "udpm://, file://PATH?mode=w|a, memq://", NULL, AT(cfg_lcm, url), NULL,
     "LCM provider URL; a udpm ttl > 0 (warned) sends beyond this host"},
    {"estimate_channel", CK_STRING, CK_NONEMPTY, "FKF_ESTIMATE", 0, 0, 0, CHANNEL, NULL,
     AT(cfg_lcm, estimate_channel), NULL, "channel of fkf.estimate_t, one per block"},
    {"health_channel", CK_STRING, CK_NONEMPTY, "FKF_HEALTH", 0, 0, 0, CHANNEL, NULL,
     AT(cfg_lcm, health_channel), NULL, "channel of fkf.health_t (counters), one per block"},
    {"samples_channel", CK_STRING, CK_NONEMPTY, "FKF_SAMPLES", 0, 0, 0, CHANNEL, NULL,
     AT(cfg_lcm, samples_channel), NULL,
     "channel of fkf.samples_t, the block's samples (what --replay reads from a log)"},
    {"publish_samples", CK_BOOL, 0, "false", 0, 0, 0, NULL, NULL, AT(cfg_lcm, publish_samples),
     NULL, "also publish each block's samples on samples_channel"},
    {"queue_blocks", CK_INT, 0, "16", 16, 1, 4096, NULL, NULL, AT(cfg_lcm, queue_blocks), NULL,
     "blocks the publisher may lag behind the estimator; more are dropped and counted"},
};

#define TABLE(var, path, keys) const cfg_table var = {path, keys, sizeof keys / sizeof keys[0]}
TABLE(cfg_calibration_table, "calibration.", calibration_keys);
TABLE(cfg_state_table, "states[].", state_keys);
TABLE(cfg_link_table, "links[].", link_keys);
TABLE(cfg_sensor_table, "sensors[].", sensor_keys);
TABLE(cfg_mux_table, "sensors[].mux.", mux_keys);
TABLE(cfg_modbus_table, "modbus_server.", modbus_keys);
TABLE(cfg_lcm_table, "lcm.", lcm_keys);

static const cfg_key top_keys[] = {
    {"block_period", CK_FLOAT, 0, "0.1", 0.1, 0.001, 3600, NULL, NULL,
     AT(fkfd_config, block_period), NULL, "length T of a time block, seconds"},
    {"grace", CK_FLOAT, CK_DERIVED, "0.25*block_period", 0, 0, INF, "[0, block_period)", NULL,
     AT(fkfd_config, grace), NULL, "seconds after a block's end before it is closed"},
    {"queue_size", CK_INT, 0, "4096", 4096, 16, 1048576, NULL, NULL,
     AT(fkfd_config, queue_size), NULL, "samples each driver queue holds (fixed at start)"},
    {"calibration", CK_GROUP, 0, NULL, 0, 0, 0, NULL, NULL, CODE, &cfg_calibration_table,
     "how the calibration is estimated"},
    {"states", CK_LIST, CK_REQUIRED | CK_LATE, NULL, 0, 0, 0,
     "1.." STR(CFG_MAX_STATES) " groups", NULL, CODE, &cfg_state_table,
     "the process states"},
    {"dynamics", CK_ARRAY, 0, "identity", 0, 0, 0, "n*n numbers", NULL, CODE, NULL,
     "per-block transition matrix A, row-major (n = number of states)"},
    {"links", CK_LIST, CK_REQUIRED | CK_LATE, NULL, 0, 0, 0,
     "1.." STR(CFG_MAX_LINKS) " groups", NULL, CODE, &cfg_link_table,
     "the Modbus connections polled and the CAN interfaces listened to"},
    {"sensors", CK_LIST, CK_REQUIRED | CK_LATE, NULL, 0, 0, 0,
     "1.." STR(CFG_MAX_SENSORS) " groups", NULL, CODE,
     &cfg_sensor_table, "the measurements"},
    {"modbus_server", CK_GROUP, 0, NULL, 0, 0, 0, NULL, NULL, CODE, &cfg_modbus_table,
     "the Modbus TCP server that publishes the results"},
    {"lcm", CK_GROUP, 0, NULL, 0, 0, 0, NULL, NULL, CODE, &cfg_lcm_table,
     "publishing on LCM (lcm-spy, lcm-logger)"},
};
TABLE(cfg_top_table, "", top_keys);

int cfg_key_index(const cfg_table *t, const char *name)
{
    for (size_t i = 0; i < t->n; i++)
        if (strcmp(t->keys[i].name, name) == 0)
            return (int)i;
    return -1;
}

static const char *type_word(const cfg_key *k)
{
    switch (k->type) {
    case CK_FLOAT: return "float";
    case CK_INT: return "int";
    case CK_BOOL: return "bool";
    case CK_STRING: return "string";
    case CK_ENUM: return "string";
    case CK_GROUP: return "group";
    case CK_LIST: return "list";
    case CK_ARRAY: return "array";
    case CK_MAP: return "group";
    }
    return "?";
}

static void range_text(const cfg_key *k, char *buf, size_t size)
{
    char a[32], b[32];
    if (k->range_text) {
        snprintf(buf, size, "%s", k->range_text);
    } else if (k->choices) {
        snprintf(buf, size, "%s", k->choices);
    } else if (k->type == CK_STRING) {
        if (k->flags & CK_IDENT)
            snprintf(buf, size, "[A-Za-z_][A-Za-z0-9_]*, < %zu chars", k->size);
        else if (k->flags & CK_IPV4)
            snprintf(buf, size, "IPv4 address");
        else
            snprintf(buf, size, "< %zu chars", k->size);
    } else if (k->type == CK_FLOAT || k->type == CK_INT) {
        if (k->min == -INF && k->max == INF)
            snprintf(buf, size, "any");
        else if (k->max == INF)
            snprintf(buf, size, "%s %s", k->flags & CK_MIN_OPEN ? ">" : ">=",
                     cfg_num(k->min, a, sizeof a));
        else
            snprintf(buf, size, "%c%s, %s%c", k->flags & CK_MIN_OPEN ? '(' : '[',
                     cfg_num(k->min, a, sizeof a), cfg_num(k->max, b, sizeof b),
                     k->flags & CK_MAX_OPEN ? ')' : ']');
    } else if (k->type == CK_BOOL) {
        snprintf(buf, size, "true|false");
    } else {
        snprintf(buf, size, "-");
    }
}

static void print_table(FILE *f, const cfg_table *t, const char *prefix)
{
    for (size_t i = 0; i < t->n; i++) {
        const cfg_key *k = &t->keys[i];
        char path[96], def[48], range[64];
        snprintf(path, sizeof path, "%s%s", prefix, k->name);
        if (k->flags & CK_REQUIRED)
            snprintf(def, sizeof def, "(required)");
        else if (!k->def_text)
            snprintf(def, sizeof def, "-");
        else if ((k->type == CK_STRING || k->type == CK_ENUM) && !(k->flags & CK_DERIVED))
            snprintf(def, sizeof def, "\"%s\"", k->def_text);
        else
            snprintf(def, sizeof def, "%s", k->def_text);
        range_text(k, range, sizeof range);
        fprintf(f, "%-28s %-7s %-18s %-24s  %s\n", path, type_word(k), def, range, k->desc);
        if (k->type == CK_MAP)
            fprintf(f, "%-28s %-7s %-18s %-24s  %s\n", strcat(path, ".<state>"), "float",
                    "-", "any, a state's name", "coefficient of that state");
        if (k->sub) {
            char sub[96];
            snprintf(sub, sizeof sub, "%s%s%s", prefix, k->name, k->type == CK_LIST ? "[]." : ".");
            print_table(f, k->sub, sub);
        }
    }
}

void config_print_keys(void *stream)
{
    FILE *f = stream;
    fprintf(f, "# fkfd configuration keys (libconfig syntax); name[] is a list of groups\n");
    fprintf(f, "%-28s %-7s %-18s %-24s  %s\n", "# key", "type", "default", "range",
            "description");
    print_table(f, &cfg_top_table, "");
}

const char *config_reg_type_name(enum cfg_reg_type t)
{
    static const char *const names[] = {"uint16", "int16", "uint32", "int32", "float32"};
    return (unsigned)t < sizeof names / sizeof names[0] ? names[t] : "?";
}

unsigned config_reg_count(enum cfg_reg_type t)
{
    switch (t) {
    case CFG_UINT16:
    case CFG_INT16: return 1;
    case CFG_UINT32:
    case CFG_INT32:
    case CFG_FLOAT32: return 2;
    }
    return 0;
}
