/*
 * modbus_bus.c - the Modbus bus in bus.h's table: link types tcp and rtu,
 * their keys (one line each, cfg_keys.h), what the tables cannot say
 * (defaults taken from other keys, registers past the last one, two
 * sensors on the same registers), and --check's description.  The
 * poller itself is modbus_poll.c.
 */
#include "bus.h"
#include "modbus_decode.h"
#include "modbus_poll.h"

#include <stdbool.h>
#include <stdio.h>
#include <string.h>

static const cfg_link_type link_types[] = {
    {"tcp", "a tcp", "Modbus TCP"},
    {"rtu", "an rtu", "Modbus RTU (serial)"},
};

/* .order: the place in links[] / sensors[] among the engine's and the
 * other buses' keys (plant_keys.c) */
/* A correction of a sample's stamp beyond this is a wrong unit (ms for
 * s), not a device: no device answers a poll seconds after sampling. */
#define MB_MAX_LATENCY 10.0

static const cfg_key link_keys[] = {
    KEY_STRING("host", "127.0.0.1", CK_NONEMPTY, CK_AT(mb_link_cfg, host),
               "tcp only: address of the Modbus TCP server", .only = "tcp", .order = 30),
    KEY_INT("port", 502, 1, 65535, 0, CK_AT(mb_link_cfg, port), "tcp only: TCP port",
            .only = "tcp", .order = 40),
    KEY_NEED("device", CK_STRING, CK_NONEMPTY, CK_AT(mb_link_cfg, device),
             "rtu only: serial device, e.g. /dev/ttyUSB0", .only = "rtu", .order = 50),
    KEY_CHOICE("baud", 19200, "1200|2400|4800|9600|19200|38400|57600|115200", 0,
               CK_AT(mb_link_cfg, baud), "rtu only: bits per second", .min = 1200,
               .max = 115200, .only = "rtu", .order = 60),
    KEY_ENUM("parity", "N", "N|E|O", CK_LETTER, CK_AT(mb_link_cfg, parity),
             "rtu only: none, even or odd", .only = "rtu", .order = 70),
    KEY_CHOICE("data_bits", 8, "7|8", 0, CK_AT(mb_link_cfg, data_bits),
               "rtu only: data bits per character", .min = 7, .max = 8, .only = "rtu",
               .order = 80),
    KEY_CHOICE("stop_bits", 1, "1|2", 0, CK_AT(mb_link_cfg, stop_bits), "rtu only: stop bits",
               .min = 1, .max = 2, .only = "rtu", .order = 90),
    KEY_INT("unit_id", 1, 0, 247, 0, CK_AT(mb_link_cfg, unit_id),
            "Modbus unit (slave) id; the default for the link's sensors",
            .range_text = "[0, 247]; rtu [1, 247]", .order = 130),
    KEY_DERIVED("poll_period", CK_FLOAT, "block_period", 0.001, 3600, 0,
                CK_AT(mb_link_cfg, poll_period), "seconds between polls of the link's sensors",
                .order = 140),
    KEY_DERIVED("timeout", CK_FLOAT, "0.5*poll_period", 0.001, 60, 0, CK_AT(mb_link_cfg, timeout),
                "response timeout, seconds (the default is at most 60)", .order = 150),
    KEY_FLOAT("latency", 0, -MB_MAX_LATENCY, MB_MAX_LATENCY, 0, CK_AT(mb_link_cfg, latency),
              "seconds subtracted from a sample's time stamp (the middle of its request-reply "
              "exchange): > 0 for a device that samples before the middle, < 0 after",
              .order = 155),
    KEY_INT("max_gap", 8, 0, 124, 0, CK_AT(mb_link_cfg, max_gap),
            "unused registers one coalesced read may span between sensors", .order = 170),
};

static const cfg_key sensor_keys[] = {
    KEY_DERIVED("unit_id", CK_INT, "the link's", 0, 247, 0, CK_AT(mb_sensor_cfg, unit_id),
                "Modbus unit id of the device", .range_text = "[0, 247]; rtu [1, 247]",
                .order = 30),
    KEY_CHOICE("function", 4, "3|4", 0, CK_AT(mb_sensor_cfg, function),
               "3: holding registers, 4: input registers", .min = 3, .max = 4, .order = 40),
    KEY_NEED("address", CK_INT, 0, CK_AT(mb_sensor_cfg, address),
             "first register, 0-based PDU address", .min = 0, .max = 65535, .order = 50),
    KEY_ENUM("type", "float32", "uint16|int16|uint32|int32|float32", 0,
             CK_AT(mb_sensor_cfg, type),
             "how the raw value sits in the registers (32-bit: 2 registers)", .order = 60),
    KEY_ENUM("word_order", "ABCD", "ABCD|CDAB|BADC|DCBA", 0, CK_AT(mb_sensor_cfg, word_order),
             "byte order of 32-bit types, A most significant", .order = 70),
};

/* 0 is broadcast on a serial line: nobody answers a read to it, and the
 * poller would refuse the link at start (modbus_poll.c) */
static int rtu_unit_0(cfg_ctx *ctx, const config_setting_t *at, const char *path)
{
    char key[128];
    snprintf(key, sizeof key, "%s.unit_id", path);
    return cfg_fail(ctx, at, key,
                    "must be 1..247 on an rtu link (0 is broadcast: no device answers it)");
}

/* A read in flight on a serial line cannot be woken: libmodbus select()s
 * on the tty and retries on EINTR, and nothing else makes a tty readable.
 * A stop waits for it, so its timeout stays well inside systemd's
 * TimeoutStopSec (10 s in systemd/fkfd.service).  A TCP read is woken by
 * shutting its socket down (mb_wake) and may wait up to the key's 60 s. */
#define MB_RTU_MAX_TIMEOUT 4.0

static int parse_link(cfg_ctx *ctx, cfg_link *l, const cfg_seen *seen, const char *path)
{
    mb_link_cfg *c = mb_link_edit(l);
    const double max_timeout = l->bus_type == MB_RTU ? MB_RTU_MAX_TIMEOUT : 60;
    if (l->bus_type == MB_RTU && c->unit_id == 0)
        return rtu_unit_0(ctx, cfg_seen_key(seen, "unit_id"), path);
    if (!cfg_seen_key(seen, "poll_period"))
        c->poll_period = cfg_config(ctx)->block_period;
    if (!cfg_seen_key(seen, "timeout")) {
        /* half the poll period, kept inside the range */
        c->timeout = 0.5 * c->poll_period;
        if (c->timeout > max_timeout) c->timeout = max_timeout;
        if (c->timeout < 0.001) c->timeout = 0.001;
    } else if (c->timeout > max_timeout) {
        char key[128];
        snprintf(key, sizeof key, "%s.timeout", path);
        return cfg_fail(ctx, cfg_seen_key(seen, "timeout"), key,
                        "at most %g s on an rtu link (got %g): a read in flight on a serial "
                        "line cannot be interrupted, and a stop waits for it",
                        MB_RTU_MAX_TIMEOUT, c->timeout);
    }
    return 0;
}

static int parse_sensor(cfg_ctx *ctx, cfg_sensor *s, const config_setting_t *e,
                        const cfg_seen *seen, const char *path)
{
    (void)e;
    const cfg_link *l = &cfg_config(ctx)->links[s->link];
    mb_sensor_cfg *m = mb_sensor_edit(s);
    char key[128];
    if (!cfg_seen_key(seen, "unit_id"))
        m->unit_id = mb_link_of(l)->unit_id;
    else if (l->bus_type == MB_RTU && m->unit_id == 0)
        return rtu_unit_0(ctx, cfg_seen_key(seen, "unit_id"), path);
    s->sample_period = mb_link_of(l)->poll_period;
    unsigned last = (unsigned)m->address + mbd_reg_count(m->type) - 1;
    if (last > 65535) {
        snprintf(key, sizeof key, "%s.address", path);
        return cfg_fail(ctx, cfg_seen_key(seen, "address"), key,
                        "a %s takes registers %u-%u, past the last (65535)",
                        mb_reg_type_name(m->type), (unsigned)m->address, last);
    }
    return 0;
}

static int on_modbus(const fkfd_config *cfg, const cfg_sensor *s)
{
    return cfg->links[s->link].bus == &bus_modbus.config;
}

/* Two sensors of one device on the same registers are a typo, not a
 * plant: each register is read for exactly one sensor. */
static int check_overlaps(cfg_ctx *ctx)
{
    const fkfd_config *cfg = cfg_config(ctx);
    for (uint32_t i = 0; i < cfg->n_sensors; i++) {
        const cfg_sensor *sa = &cfg->sensors[i];
        if (!on_modbus(cfg, sa))
            continue;
        const mb_sensor_cfg *a = mb_sensor_of(sa);
        unsigned a0 = a->address, a1 = a0 + mbd_reg_count(a->type) - 1;
        for (uint32_t j = 0; j < i; j++) {
            const cfg_sensor *sb = &cfg->sensors[j];
            const mb_sensor_cfg *b = mb_sensor_of(sb);
            unsigned b0 = b->address, b1 = b0 + mbd_reg_count(b->type) - 1;
            if (sa->link != sb->link || a->unit_id != b->unit_id || a->function != b->function ||
                a0 > b1 || b0 > a1)
                continue;
            char key[96], regs[32];
            snprintf(key, sizeof key, "sensors.%s.address", sa->name);
            if (a0 == a1)
                snprintf(regs, sizeof regs, "register %u overlaps", a0);
            else
                snprintf(regs, sizeof regs, "registers %u-%u overlap", a0, a1);
            return cfg_fail(ctx, config_setting_get_member(cfg_sensor_setting(ctx, i), "address"),
                            key, "%s sensor %s (line %d)", regs, sb->name, sb->line);
        }
    }
    return 0;
}

static void describe_link(FILE *f, const cfg_link *l)
{
    const mb_link_cfg *c = mb_link_of(l);
    if (l->bus_type == MB_TCP)
        fprintf(f, "tcp %s:%u", c->host, c->port);
    else
        fprintf(f, "rtu %s %u %u%c%u", c->device, c->baud, c->data_bits, c->parity, c->stop_bits);
    fprintf(f, ", unit %u, poll %g s, timeout %g s", c->unit_id, c->poll_period, c->timeout);
    if (c->latency != 0) fprintf(f, ", latency %+g s", c->latency);
}

static void describe_sensor(FILE *f, const cfg_sensor *s, const cfg_link *l)
{
    (void)l;
    const mb_sensor_cfg *m = mb_sensor_of(s);
    fprintf(f, "unit %u FC%u @%u %s", m->unit_id, m->function, m->address,
            mb_reg_type_name(m->type));
    if (mbd_reg_count(m->type) == 2)
        fprintf(f, " %s", word_order_name(m->word_order));
}

const fkfd_bus bus_modbus = {
    .name = "modbus",
    .config =
        {
            .types = link_types,
            .n_types = sizeof link_types / sizeof link_types[0],
            .links_desc = "the Modbus connections polled",
            .link_keys = CK_TABLE(link_keys),
            .sensor_keys = CK_TABLE(sensor_keys),
            .link_size = sizeof(mb_link_cfg),
            .sensor_size = sizeof(mb_sensor_cfg),
            .parse_link = parse_link,
            .parse_sensor = parse_sensor,
            .check = check_overlaps,
        },
    .describe_link = describe_link,
    .describe_sensor = describe_sensor,
    .init = mb_init,
    .run = mb_run,
    .fini = mb_fini,
    .wake = mb_wake,
    .counters = mb_counters,
};
