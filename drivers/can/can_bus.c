/*
 * can_bus.c - the CAN bus in bus.h's table: link type can, its keys (one
 * line each, cfg_keys.h) and --check's description.  The checks a table
 * cannot express (DBC files, signals that fit a frame) are can_conf.c,
 * the SocketCAN driver itself can.c.
 */
#include "can.h"

#include <stdbool.h>
#include <stdio.h>

static const cfg_link_type link_types[] = {
    {"can", "a can", "CAN (SocketCAN)"},
};

/* .order: the place in links[] / sensors[] among the engine's and the
 * other buses' keys (plant_keys.c) */
static const cfg_key link_keys[] = {
    KEY_NEED("interface", CK_STRING, CK_NONEMPTY, CK_AT(can_link_cfg, interface),
             "can only: network interface, e.g. can0 or vcan0", .order = 100),
    KEY_BOOL("fd", false, 0, CK_AT(can_link_cfg, fd),
             "can only: also receive CAN FD frames (payloads up to 64 bytes)", .order = 110),
    KEY_STRING("dbc", "", CK_NONEMPTY, CK_CODE,
               "can only: DBC file for sensors given by message and signal (relative: to this "
               "file's folder)",
               .range_text = "a path", .order = 120),
};

/* either can_id, start_bit, length (...) or message and signal */
static const cfg_key sensor_keys[] = {
    {.name = "can_id", .type = CK_INT, .min = 0, .max = 0x1FFFFFFF,
     .range_text = "0..0x7FF, ext 0x1FFFFFFF", CK_AT(can_sensor_cfg, can_id),
     .desc = "can only: message id (required unless message is given)", .order = 190},
    KEY_BOOL("extended", false, 0, CK_AT(can_sensor_cfg, extended),
             "can only: can_id is a 29-bit extended id", .order = 200),
    {.name = "start_bit", .type = CK_INT, .min = 0, .max = 511, CK_AT(can_sensor_cfg, start_bit),
     .desc = "can only: DBC start bit (intel: LSB, motorola: MSB); required unless message",
     .order = 210},
    {.name = "length", .type = CK_INT, .min = 1, .max = 64, CK_AT(can_sensor_cfg, length),
     .desc = "can only: signal length in bits; required unless message", .order = 220},
    KEY_ENUM("byte_order", "intel", "intel|motorola", 0, CK_AT(can_sensor_cfg, byte_order),
             "can only: intel little-endian (DBC @1), motorola big-endian (DBC @0)",
             .order = 230),
    KEY_BOOL("signed", false, 0, CK_AT(can_sensor_cfg, is_signed),
             "can only: the raw value is two's complement", .order = 240),
    KEY_NEST("mux", CK_GROUP, 0, &can_mux_table,
             "can only: present only in frames whose multiplexor holds value", .order = 250),
    KEY_STRING("message", "", CK_IDENT, CK_AT(can_sensor_cfg, message),
               "can only: message name in the link's dbc (then can_id ... scale, offset come "
               "from it)",
               .order = 260),
    KEY_STRING("signal", "", CK_IDENT, CK_AT(can_sensor_cfg, signal),
               "can only: signal name in that message", .order = 270),
    KEY_DERIVED("period", CK_FLOAT, "block_period", 0.001, 3600, 0, CK_AT(can_sensor_cfg, period),
                "can only: expected seconds between the messages", .order = 280),
};

static void describe_link(FILE *f, const cfg_link *l)
{
    const can_link_cfg *c = can_link_of(l);
    fprintf(f, "can %s%s%s%s", c->interface, c->fd ? " fd" : "", c->dbc[0] ? ", dbc " : "",
            c->dbc);
}

static void describe_sensor(FILE *f, const cfg_sensor *cs, const cfg_link *l)
{
    (void)l;
    const can_sensor_cfg *s = can_sensor_of(cs);
    fprintf(f, "id 0x%X%s bits %u|%u %s %s", s->can_id, s->extended ? " ext" : "", s->start_bit,
            s->length, s->byte_order ? "motorola" : "intel", s->is_signed ? "signed" : "unsigned");
    if (s->has_mux)
        fprintf(f, " mux %u|%u=%u", s->mux.start_bit, s->mux.length, s->mux.value);
    if (s->message[0])
        fprintf(f, " (%s.%s)", s->message, s->signal);
    fprintf(f, ", period %g s", s->period);
}

const fkfd_bus bus_can = {
    .name = "can",
    .config =
        {
            .types = link_types,
            .n_types = sizeof link_types / sizeof link_types[0],
            .links_desc = "the CAN interfaces listened to",
            .link_keys = CK_TABLE(link_keys),
            .sensor_keys = CK_TABLE(sensor_keys),
            .link_size = sizeof(can_link_cfg),
            .sensor_size = sizeof(can_sensor_cfg),
            .stale_note = "can: default 3*period",
            .parse_link = can_parse_link,
            .parse_sensor = can_parse_sensor,
            .load_end = can_load_end,
        },
    .describe_link = describe_link,
    .describe_sensor = describe_sensor,
    .init = can_init,
    .run = can_run,
    .fini = can_fini,
    .counters = can_counters,
};
