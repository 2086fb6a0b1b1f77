/*
 * test_config_can.c - CAN links and sensors in the configuration: the
 * keys of each link type refused on the other, signals given bit by bit
 * or from a DBC file (resolved against the config's folder), defaults,
 * and the errors (FILE:LINE: KEY: reason; DBCFILE:LINE: reason).
 */
#include "testplant.h"
#include "unit.h"

#include "can/can.h"
#include "config.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

static fkfd_config *cfg;
/* the buses' keys alone: the outputs' groups are not this layer's */
static const cfg_bus *buses[BUS_MAX];
static cfg_schema schema = {buses, 0, NULL, 0};
static char err[CFG_ERROR_MAX];

#define HEAD                                                                                       \
    "states = ( { name = \"x\"; } );\n"                                                             \
    "links = ( { name = \"m\"; type = \"tcp\"; },\n"                                                \
    "          { name = \"c\"; type = \"can\"; interface = \"vcan0\"; } );\n"
#define SENSOR(rest) "sensors = ( { name = \"S\"; sigma = 1.0; measures = { x = 1.0; }; " \
                     "reference = true;\n" rest " } );\n"

static int load(const char *text)
{
    return config_load_string(cfg, &schema, text, "t.conf", err, sizeof err);
}

#define EXPECT_ERR(call, want)                                                                     \
    do {                                                                                           \
        int rc_ = (call);                                                                          \
        if (rc_ == 0 || strcmp(err, want)) {                                                       \
            printf("    rc %d\n    got:  %s\n    want: %s\n", rc_, err, want);                      \
            CHECK(!"error message");                                                               \
        }                                                                                          \
    } while (0)

#define EXPECT_OK(call)                                                                            \
    do {                                                                                           \
        if ((call) != 0) {                                                                         \
            printf("    %s\n", err);                                                               \
            CHECK(!"loads");                                                                       \
        }                                                                                          \
    } while (0)

static void test_given_signal(void)
{
    EXPECT_OK(load("block_period = 0.2;\n" HEAD
                   SENSOR("link = \"c\"; can_id = 0x1ABCDEF; extended = true; start_bit = 7;\n"
                          "length = 12; byte_order = \"motorola\"; signed = true; scale = 0.5;\n"
                          "mux = { start_bit = 56; length = 4; value = 3; };")));
    const cfg_link *l = &cfg->links[1];
    const can_link_cfg *lc = can_link_of(l);
    CHECK(l->bus == &bus_can.config && !strcmp(lc->interface, "vcan0") && !lc->fd && !lc->dbc[0]);
    const cfg_sensor *s = &cfg->sensors[0];
    const can_sensor_cfg *c = can_sensor_of(s);
    CHECK(c->can_id == 0x1ABCDEF && c->extended && c->start_bit == 7 && c->length == 12);
    CHECK(c->byte_order == CAN_MOTOROLA && c->is_signed && s->scale == 0.5 && s->offset == 0);
    CHECK(c->has_mux && c->mux.start_bit == 56 && c->mux.length == 4 && c->mux.value == 3 &&
          c->mux.byte_order == CAN_INTEL);
    CHECK(c->period == 0.2 && s->stale_after == 3 * 0.2 + 0 * c->period);
    EXPECT_OK(load(HEAD SENSOR("link = \"c\"; can_id = 5; start_bit = 0; length = 8; "
                               "period = 1.5;")));
    c = can_sensor_of(&cfg->sensors[0]);
    CHECK(!c->has_mux && c->byte_order == CAN_INTEL);
    CHECK(c->period == 1.5 && cfg->sensors[0].stale_after == 4.5);
}

static void test_keys_per_link_type(void)
{
    EXPECT_ERR(load("states = ( { name = \"x\"; } );\n"
                    "links = ( { name = \"c\"; type = \"can\"; interface = \"vcan0\";\n"
                    "            host = \"1.2.3.4\"; } );\n"),
               "t.conf:3: links.c.host: key not valid for a can link");
    EXPECT_ERR(load("states = ( { name = \"x\"; } );\n"
                    "links = ( { name = \"c\"; type = \"can\"; interface = \"vcan0\";\n"
                    "            poll_period = 1; } );\n"),
               "t.conf:3: links.c.poll_period: key not valid for a can link");
    EXPECT_ERR(load("states = ( { name = \"x\"; } );\n"
                    "links = ( { name = \"m\"; type = \"tcp\"; fd = true; } );\n"),
               "t.conf:2: links.m.fd: key not valid for a tcp link");
    EXPECT_ERR(load("states = ( { name = \"x\"; } );\n"
                    "links = ( { name = \"c\"; type = \"can\"; } );\n"),
               "t.conf:2: links.c.interface: missing required key");
    EXPECT_ERR(load("states = ( { name = \"x\"; } );\n"
                    "links = ( { name = \"c\"; type = \"can\"; interface = \"a_very_long_name\"; } );\n"),
               "t.conf:2: links.c.interface: too long: 16 characters (at most 15)");
    EXPECT_ERR(load(HEAD SENSOR("link = \"c\"; address = 3;")),
               "t.conf:5: sensors.S.address: key not valid for a can link");
    EXPECT_ERR(load(HEAD SENSOR("link = \"m\"; address = 3; can_id = 3;")),
               "t.conf:5: sensors.S.can_id: key not valid for a tcp link");
}

static void test_signal_errors(void)
{
    EXPECT_ERR(load(HEAD SENSOR("link = \"c\"; start_bit = 0; length = 8;")),
               "t.conf:4: sensors.S.can_id: missing required key (or give message and signal)");
    EXPECT_ERR(load(HEAD SENSOR("link = \"c\"; can_id = 0x800; start_bit = 0; length = 8;")),
               "t.conf:5: sensors.S.can_id: 0x800 is above 0x7FF, the largest standard id "
               "(extended = true for 29 bits)");
    EXPECT_ERR(load(HEAD SENSOR("link = \"c\"; can_id = 0x20000000; extended = true; "
                                "start_bit = 0; length = 8;")),
               "t.conf:5: sensors.S.can_id: out of range [0, 536870911] (got 536870912)");
    EXPECT_ERR(load(HEAD SENSOR("link = \"c\"; can_id = 1; start_bit = 60; length = 8;")),
               "t.conf:5: sensors.S.start_bit: bits 60, 8 long, do not fit in a classic CAN "
               "frame (8 bytes; fd = true on the link for more)");
    EXPECT_ERR(load(HEAD SENSOR("link = \"c\"; can_id = 1; start_bit = 0; length = 65;")),
               "t.conf:5: sensors.S.length: out of range [1, 64] (got 65)");
    EXPECT_ERR(load(HEAD SENSOR("link = \"c\"; can_id = 1; start_bit = 0; length = 8;\n"
                                "mux = { start_bit = 8; length = 2; value = 4; };")),
               "t.conf:6: sensors.S.mux.value: 4 does not fit in 2 bits");
    EXPECT_ERR(load(HEAD SENSOR("link = \"c\"; can_id = 1; start_bit = 0; length = 8;\n"
                                "mux = { start_bit = 8; value = 1; };")),
               "t.conf:6: sensors.S.mux.length: missing required key");
    EXPECT_ERR(load(HEAD SENSOR("link = \"c\"; message = \"M\"; signal = \"s\";")),
               "t.conf:5: sensors.S.message: link c has no dbc file");
    EXPECT_ERR(load(HEAD SENSOR("link = \"c\"; message = \"M\";")),
               "t.conf:5: sensors.S.signal: missing: message and signal go together");
}

static void test_dbc_sensors(void)
{
    /* conf/fkfd.conf names demo.dbc relative to its own folder */
    /* the whole file, with its outputs' groups: fkfd's schema */
    const fkfd_config *full = tp_load_file("conf/fkfd.conf");
    CHECK(full);
    int c = config_link_index(full, "can1"), s = config_sensor_index(full, "LT103");
    CHECK(c >= 0 && s >= 0 && !strcmp(can_link_of(&full->links[c])->dbc, "conf/demo.dbc"));
    const cfg_sensor *x = &full->sensors[s];
    const can_sensor_cfg *xc = can_sensor_of(x);
    CHECK(xc->can_id == 0x100 && !xc->extended && xc->start_bit == 0 && xc->length == 16);
    CHECK(x->scale == 0.001 && x->offset == 0 && !strcmp(x->unit, "m") && !xc->has_mux);

    char dir[] = "/tmp/fkfd-cfgcan-XXXXXX", path[128];
    CHECK(mkdtemp(dir));
    snprintf(path, sizeof path, "%s/p.conf", dir);
    FILE *f = fopen(path, "w");
    CHECK(f);
    fprintf(f, "states = ( { name = \"x\"; } );\n"
               "links = ( { name = \"c\"; type = \"can\"; interface = \"vcan0\";\n"
               "            dbc = \"../../%s/conf/demo.dbc\"; } );\n"
               "sensors = (\n"
               " { name = \"P\"; link = \"c\"; message = \"PumpFlow\"; signal = \"Pressure\";\n"
               "   sigma = 1.0; measures = { x = 1.0; }; reference = true; },\n"
               " { name = \"L\"; link = \"c\"; message = \"TankAux\"; signal = \"Level2\";\n"
               "   unit = \"mm\"; sigma = 1.0; measures = { x = 1.0; }; reference = true; } );\n",
            getcwd(path + 64, 64) ? path + 64 : ".");
    fclose(f);
    snprintf(path, sizeof path, "%s/p.conf", dir);
    EXPECT_OK(config_load(cfg, &schema, path, err, sizeof err));
    const cfg_sensor *p = &cfg->sensors[0], *l = &cfg->sensors[1];
    const can_sensor_cfg *pc = can_sensor_of(p), *lc = can_sensor_of(l);
    CHECK(pc->can_id == 0x200 && pc->extended && pc->byte_order == CAN_MOTOROLA && pc->is_signed);
    CHECK(p->scale == 0.1 && p->offset == -10 && !strcmp(p->unit, "kPa"));
    CHECK(lc->has_mux && lc->mux.start_bit == 0 && lc->mux.length == 8 && lc->mux.value == 0);
    CHECK(!strcmp(l->unit, "mm") && lc->is_signed && lc->length == 32);
    unlink(path);
    rmdir(dir);
}

static void test_dbc_errors(void)
{
    char dir[] = "/tmp/fkfd-cfgcan-XXXXXX", conf[96], dbc[96], want[256];
    CHECK(mkdtemp(dir));
    snprintf(conf, sizeof conf, "%s/p.conf", dir);
    snprintf(dbc, sizeof dbc, "%s/bad.dbc", dir);
    FILE *f = fopen(dbc, "w");
    CHECK(f);
    fputs("VERSION \"\"\n\nBO_ 256 M: 8 N\n SG_ s : 0|8@1+ (1,0) [0|1] \"\" N\n"
          " SG_ t : 0|8@3+ (1,0) [0|1] \"\" N\n", f);
    fclose(f);
    f = fopen(conf, "w");
    CHECK(f);
    fputs("states = ( { name = \"x\"; } );\n"
          "links = ( { name = \"c\"; type = \"can\"; interface = \"vcan0\"; dbc = \"bad.dbc\"; } );\n"
          "sensors = ( { name = \"S\"; link = \"c\"; message = \"M\"; signal = \"s\";\n"
          "   sigma = 1.0; measures = { x = 1.0; }; reference = true; } );\n", f);
    fclose(f);
    snprintf(want, sizeof want, "%s:5: SG_ t: expected '@1' (intel) or '@0' (motorola)", dbc);
    EXPECT_ERR(config_load(cfg, &schema, conf, err, sizeof err), want);
    /* fixed: now the names are looked up */
    f = fopen(dbc, "w");
    CHECK(f);
    fputs("BO_ 256 M: 8 N\n SG_ s : 0|8@1+ (1,0) [0|1] \"\" N\n", f);
    fclose(f);
    EXPECT_OK(config_load(cfg, &schema, conf, err, sizeof err));
    f = fopen(conf, "w");
    CHECK(f);
    fputs("states = ( { name = \"x\"; } );\n"
          "links = ( { name = \"c\"; type = \"can\"; interface = \"vcan0\"; dbc = \"bad.dbc\"; } );\n"
          "sensors = ( { name = \"S\"; link = \"c\"; message = \"M\"; signal = \"q\";\n"
          "   sigma = 1.0; measures = { x = 1.0; }; reference = true; start_bit = 3; } );\n", f);
    fclose(f);
    snprintf(want, sizeof want, "%s:4: sensors.S.start_bit: not allowed with message and signal "
             "(the dbc gives it)", conf);
    EXPECT_ERR(config_load(cfg, &schema, conf, err, sizeof err), want);
    unlink(conf);
    unlink(dbc);
    rmdir(dir);
}

/* n sensors on link c, sensor i on id i % ids; the text in a heap buffer */
static char *many_ids(unsigned n, unsigned ids)
{
    size_t size = 256 + (size_t)n * 160, o;
    char *t = malloc(size);
    if (!t)
        return NULL;
    o = (size_t)snprintf(t, size, HEAD "sensors = (\n");
    for (unsigned i = 0; i < n; i++)
        o += (size_t)snprintf(t + o, size - o,
                              "%s{ name = \"S%u\"; link = \"c\"; can_id = %u; start_bit = %u; "
                              "length = 8; sigma = 1.0; measures = { x = 1.0; }; reference = true; }\n",
                              i ? "," : "", i, i % ids, 8 * (i / ids));
    snprintf(t + o, size - o, ");\n");
    return t;
}

/* The driver gives the kernel one filter per id, and setsockopt refuses
 * more than CAN_RAW_FILTER_MAX (512): the link would never bind. */
static void test_too_many_ids(void)
{
    char *t = many_ids(512, 512);
    CHECK(t);
    int rc = load(t);
    free(t);
    EXPECT_OK(rc);
    CHECK(cfg->n_sensors == 512);
    /* more sensors than ids: each id counts once */
    t = many_ids(1000, 512);
    CHECK(t);
    rc = load(t);
    free(t);
    EXPECT_OK(rc);
    /* sensor S512 (line 4 + 512) brings the 513th id */
    t = many_ids(513, 513);
    CHECK(t);
    rc = load(t);
    free(t);
    EXPECT_ERR(rc, "t.conf:517: sensors.S512.can_id: link c would listen to more than 512 CAN "
                   "ids, the most one SocketCAN socket filters (CAN_RAW_FILTER_MAX): give the "
                   "other ids a link of their own");
}

int main(void)
{
    cfg = calloc(1, sizeof *cfg);
    if (!cfg)
        return 1;
    for (size_t i = 0; i < bus_count && i < BUS_MAX; i++)
        buses[schema.n_buses++] = &bus_table[i]->config;
    UNIT_RUN(test_given_signal);
    UNIT_RUN(test_keys_per_link_type);
    UNIT_RUN(test_signal_errors);
    UNIT_RUN(test_dbc_sensors);
    UNIT_RUN(test_dbc_errors);
    UNIT_RUN(test_too_many_ids);
    free(cfg);
    return unit_summary("test_config_can");
}
