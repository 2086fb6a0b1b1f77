/*
 * test_config.c - the configuration parser against hand-written files:
 * defaults, the shipped conf files, h[] and calibration columns, the exact
 * message of every error class, observability warnings, and the key
 * table against conf/fkfd.conf in both directions (so that the documented
 * file and the parser cannot drift apart).  Runs from the repository root.
 */
#include "cfg_schema.h"
#include "config.h"
#include "lcm/lcm_config.h"
#include "modbus/modbus_decode.h"
#include "modbus_server/mbs_config.h"
#include "schema.h"
#include "unit.h"

#include <ctype.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

static fkfd_config *cfg; /* about 1 MB: not on the stack */
static char err[CFG_ERROR_MAX];

static int load(const char *text)
{
    err[0] = 0;
    return config_load_string(cfg, fkfd_schema(), text, "t.conf", err, sizeof err);
}

/* A small valid plant with slots whose line numbers are fixed (each slot
 * is appended to its line, or is a line of its own):
 *   top 2, state 4 (level), link 8 (plc1, tcp), rtu 9 (bus1), s2 15
 *   (inside FT102, which starts on line 14), s3 16 (a further sensor,
 *   starting with a comma), end 18. */
struct slots {
    const char *top, *state, *link, *rtu, *s2, *s3, *end;
};

static int load_base(struct slots s)
{
    static char text[4096];
#define S(x) ((x) ? (x) : "")
    snprintf(text, sizeof text,
             "# the base plant\n"                                                 /* 1 */
             "%s\n"                                                               /* 2 */
             "states = (\n"                                                       /* 3 */
             "  { name = \"level\"; %s },\n"                                      /* 4 */
             "  { name = \"flow\"; }\n"                                           /* 5 */
             ");\n"                                                               /* 6 */
             "links = (\n"                                                        /* 7 */
             "  { name = \"plc1\"; type = \"tcp\"; %s },\n"                       /* 8 */
             "  { name = \"bus1\"; type = \"rtu\"; device = \"/dev/ttyS0\"; %s }\n" /* 9 */
             ");\n"                                                               /* 10 */
             "sensors = (\n"                                                      /* 11 */
             "  { name = \"LT101\"; link = \"plc1\"; address = 0; sigma = 0.01;\n" /* 12 */
             "    measures = { level = 1.0; }; reference = true; },\n"            /* 13 */
             "  { name = \"FT102\"; link = \"plc1\"; address = 10; sigma = 0.5;\n" /* 14 */
             "    measures = { flow = 1.0; }; reference = true; %s }\n"           /* 15 */
             "%s\n"                                                               /* 16 */
             ");\n"                                                               /* 17 */
             "%s\n",                                                              /* 18 */
             S(s.top), S(s.state), S(s.link), S(s.rtu), S(s.s2), S(s.s3), S(s.end));
#undef S
    return load(text);
}
#define BASE(...) load_base((struct slots){__VA_ARGS__})

/* One more sensor on line 16, the text given after its name */
#define S3(rest) ", { name = \"LT103\"; " rest " }"
#define LT103 "link = \"plc1\"; address = 20; sigma = 0.01; measures = { level = 1.0; }; "

#define EXPECT_ERR(call, want)                                                                     \
    do {                                                                                           \
        int rc_ = (call);                                                                          \
        if (rc_ != -1 || strcmp(err, want) != 0) {                                                 \
            printf("    rc %d\n    got:  %s\n    want: %s\n", rc_, err, want);                     \
            CHECK(!"error message");                                                               \
        }                                                                                          \
    } while (0)

#define EXPECT_OK(call)                                                                            \
    do {                                                                                           \
        int rc_ = (call);                                                                          \
        if (rc_ != 0)                                                                              \
            printf("    unexpected error: %s\n", err);                                             \
        CHECK(rc_ == 0);                                                                           \
    } while (0)

/* Is the link of that type ("tcp", "rtu", "can")? */
static int link_is(const cfg_link *l, const char *type)
{
    return l->bus && strcmp(l->bus->types[l->bus_type].name, type) == 0;
}

static int has_warning(const char *text)
{
    for (uint32_t i = 0; i < cfg->n_warnings; i++)
        if (strstr(cfg->warnings[i], text))
            return 1;
    return 0;
}

static const cfg_sensor *sensor(const char *name)
{
    for (uint32_t i = 0; i < cfg->n_sensors; i++)
        if (strcmp(cfg->sensors[i].name, name) == 0)
            return &cfg->sensors[i];
    return NULL;
}

/* ---- defaults ---------------------------------------------------------- */

static void test_base_loads_clean(void)
{
    EXPECT_OK(BASE(0));
    CHECK(cfg->n_warnings == 0);
    CHECK(cfg->n_states == 2 && cfg->n_links == 2 && cfg->n_sensors == 2);
    CHECK(strcmp(cfg->file, "t.conf") == 0);
    CHECK(cfg->links[0].line == 8 && cfg->links[1].line == 9);
    CHECK(cfg->sensors[0].line == 12 && cfg->sensors[1].line == 14);
    CHECK(config_state_index(cfg, "flow") == 1 && config_state_index(cfg, "temp") == -1);
    CHECK(config_link_index(cfg, "bus1") == 1 && config_link_index(cfg, "plc") == -1);
}

static void test_defaults(void)
{
    EXPECT_OK(load("states = ( { name = \"x\"; } );\n"
                   "links = ( { name = \"l\"; type = \"tcp\"; },\n"
                   "          { name = \"r\"; type = \"rtu\"; device = \"/dev/ttyS1\"; } );\n"
                   "sensors = ( { name = \"s\"; link = \"l\"; address = 7; sigma = 2;\n"
                   "              measures = { x = 1.0; }; reference = true; } );\n"));
    CHECK(cfg->block_period == 0.1);
    CHECK_CLOSE(cfg->grace, 0.025, 1e-15);
    CHECK(cfg->queue_size == 4096);
    CHECK(cfg->window == 600 && cfg->forgetting == 1.0 && cfg->snoop_threshold == 3.29);
    CHECK(cfg->snoop_max_iter == 5 && cfg->fault_blocks == 10 && cfg->reweight == 0);
    CHECK(cfg->readmit_blocks == 10);
    const cfg_state *st = &cfg->states[0];
    CHECK(strcmp(st->unit, "") == 0 && st->initial == 0 && st->initial_sigma == 1000);
    CHECK(st->process_noise == 0.01);
    CHECK(cfg->A[0] == 1.0);
    const cfg_link *l = &cfg->links[0];
    const mb_link_cfg *lm = mb_link_of(l);
    CHECK(link_is(l, "tcp") && strcmp(lm->host, "127.0.0.1") == 0 && lm->port == 502);
    CHECK(lm->unit_id == 1 && lm->poll_period == 0.1 && lm->timeout == 0.05);
    CHECK(l->reconnect_max == 10 && lm->max_gap == 8 && l->line == 2);
    const cfg_link *r = &cfg->links[1];
    const mb_link_cfg *rm = mb_link_of(r);
    CHECK(link_is(r, "rtu") && strcmp(rm->device, "/dev/ttyS1") == 0);
    CHECK(rm->baud == 19200 && rm->parity == 'N' && rm->data_bits == 8 && rm->stop_bits == 1);
    CHECK(rm->unit_id == 1 && r->line == 3);
    const cfg_sensor *s = &cfg->sensors[0];
    const mb_sensor_cfg *sm = mb_sensor_of(s);
    CHECK(s->link == 0 && sm->unit_id == 1 && sm->function == 4 && sm->address == 7);
    CHECK(sm->type == MB_FLOAT32 && sm->word_order == WORD_ABCD);
    CHECK(s->scale == 1 && s->offset == 0 && strcmp(s->unit, "") == 0 && s->sigma == 2);
    CHECK(s->reference == 1 && s->bias_sigma == 0 && s->drift_sigma == 0 && s->gain_sigma == 0);
    CHECK(s->bias_col == -1 && s->drift_col == -1 && s->gain_col == -1);
    CHECK(s->range_min == -1e30 && s->range_max == 1e30);
    CHECK_CLOSE(s->stale_after, 0.3, 1e-15);
    CHECK(s->h[0] == 1.0 && s->line == 4);
    CHECK(cfg->n_cal == 0);
    const cfg_modbus_server *m = mbs_config_of(cfg);
    CHECK(m->enabled == 1 && strcmp(m->listen, "127.0.0.1") == 0 && m->port == 1502);
    CHECK(m->unit_id == 1 && m->max_clients == 16 && m->idle_timeout == 60);
    CHECK(m->word_order == WORD_ABCD);
    const cfg_lcm *lc = lcm_config_of(cfg);
    CHECK(lc->enabled == 0 && strcmp(lc->url, "udpm://239.255.76.67:7667?ttl=0") == 0);
    CHECK(strcmp(lc->estimate_channel, "FKF_ESTIMATE") == 0);
    CHECK(strcmp(lc->health_channel, "FKF_HEALTH") == 0);
    CHECK(strcmp(lc->samples_channel, "FKF_SAMPLES") == 0);
    CHECK(lc->publish_samples == 0 && lc->queue_blocks == 16);
}

/* Defaults taken from other keys follow them, and stay in their range. */
static void test_derived_defaults(void)
{
    EXPECT_OK(BASE(.top = "block_period = 2;", .link = "unit_id = 9;",
                   .rtu = "poll_period = 200; unit_id = 3;",
                   .s3 = S3("link = \"bus1\"; address = 0; sigma = 1; measures = { level = 1; }; "
                            "bias = 0.1;")));
    CHECK(cfg->block_period == 2.0 && cfg->grace == 0.5);
    const mb_link_cfg *l0 = mb_link_of(&cfg->links[0]), *l1 = mb_link_of(&cfg->links[1]);
    CHECK(l0->poll_period == 2.0 && l0->timeout == 1.0);
    CHECK(l1->poll_period == 200 && l1->timeout == 4); /* rtu: at most 4 s (a stop waits) */
    CHECK(mb_sensor_of(sensor("LT101"))->unit_id == 9 && sensor("LT101")->stale_after == 6.0);
    CHECK(mb_sensor_of(sensor("LT103"))->unit_id == 3 && sensor("LT103")->stale_after == 600);
    /* given values win over the derived ones */
    EXPECT_OK(BASE(.top = "grace = 0.01;", .link = "poll_period = 0.5; timeout = 0.2;",
                   .s2 = "unit_id = 4; stale_after = 9;"));
    CHECK(cfg->grace == 0.01 && mb_link_of(&cfg->links[0])->timeout == 0.2);
    CHECK(mb_sensor_of(sensor("FT102"))->unit_id == 4 && sensor("FT102")->stale_after == 9);
    CHECK(sensor("LT101")->stale_after == 1.5);
}

/* An int where a float is expected, an int64 where an int is. */
static void test_number_types(void)
{
    EXPECT_OK(BASE(.top = "queue_size = 100000L; grace = 0;", .state = "initial = 3;",
                   .link = "port = 1502L;"));
    CHECK(cfg->queue_size == 100000 && cfg->grace == 0 && cfg->states[0].initial == 3.0);
    CHECK(mb_link_of(&cfg->links[0])->port == 1502);
}

/* ---- the shipped files ------------------------------------------------- */

static void test_fkfd_conf_loads(void)
{
    int rc = config_load(cfg, fkfd_schema(), "conf/fkfd.conf", err, sizeof err);
    if (rc)
        printf("    %s\n", err);
    CHECK(rc == 0);
    for (uint32_t i = 0; i < cfg->n_warnings; i++)
        printf("    warning: %s\n", cfg->warnings[i]);
    CHECK(cfg->n_warnings == 0);
    CHECK(strcmp(cfg->file, "conf/fkfd.conf") == 0);
    CHECK(cfg->n_links == 3 && link_is(&cfg->links[0], "tcp") &&
          link_is(&cfg->links[1], "rtu") && link_is(&cfg->links[2], "can"));
    /* the second sensor has every calibration term */
    const cfg_sensor *s = &cfg->sensors[1];
    CHECK(s->bias_col == 0 && s->drift_col == 1 && s->gain_col == 2 && cfg->n_cal == 6);
    /* the common factor's column is after the sensors' own */
    CHECK(cfg->n_common == 1 && cfg->common[0].col == 5 && cfg->common[0].times_state == 0);
}

/* The installed template: refused at its line before anything else, even
 * before an error further down; template = false is the default. */
static void test_template_refused(void)
{
    EXPECT_ERR(BASE(.top = "template = true;"),
               "t.conf:2: template: this is fkfd's template configuration: describe your plant "
               "(README, \"Running in production\") and delete this line");
    EXPECT_ERR(BASE(.top = "template = true;", .end = "colour = 1;"),
               "t.conf:2: template: " CFG_TEMPLATE_REASON);
    EXPECT_ERR(BASE(.end = "template = true;"), "t.conf:18: template: " CFG_TEMPLATE_REASON);
    EXPECT_OK(BASE(.top = "template = false;"));
    EXPECT_ERR(BASE(.top = "template = 1;"), "t.conf:2: template: expected a bool (true or false), got an int");
}

static void test_demo_conf(void)
{
    int rc = config_load(cfg, fkfd_schema(), "conf/demo.conf", err, sizeof err);
    if (rc)
        printf("    %s\n", err);
    CHECK(rc == 0);
    for (uint32_t i = 0; i < cfg->n_warnings; i++)
        printf("    warning: %s\n", cfg->warnings[i]);
    CHECK(cfg->n_warnings == 0);
    CHECK(cfg->block_period == 0.1 && cfg->window == 0 && cfg->forgetting == 1.0);
    CHECK(cfg->n_states == 3 && config_state_index(cfg, "level") == 0 &&
          config_state_index(cfg, "flow") == 1 && config_state_index(cfg, "temp") == 2);
    CHECK(cfg->n_links == 3);
    const cfg_link *p1 = &cfg->links[config_link_index(cfg, "plc1")];
    const cfg_link *p2 = &cfg->links[config_link_index(cfg, "plc2")];
    const cfg_link *r1 = &cfg->links[config_link_index(cfg, "rtu1")];
    const mb_link_cfg *m1 = mb_link_of(p1), *m2 = mb_link_of(p2), *mr = mb_link_of(r1);
    CHECK(link_is(p1, "tcp") && strcmp(m1->host, "127.0.0.1") == 0 && m1->port == 15020);
    CHECK(link_is(p2, "tcp") && strcmp(m2->host, "127.0.0.1") == 0 && m2->port == 15021);
    CHECK(link_is(r1, "rtu") && strcmp(mr->device, "/tmp/fkfd-demo-rtu") == 0);
    CHECK(mr->baud == 19200 && mr->data_bits == 8 && mr->parity == 'N' && mr->stop_bits == 1);
    CHECK(mr->unit_id == 7);
    const cfg_modbus_server *mbs = mbs_config_of(cfg);
    CHECK(mbs->enabled && strcmp(mbs->listen, "127.0.0.1") == 0 && mbs->port == 15502);
    CHECK(lcm_config_of(cfg)->enabled && lcm_config_of(cfg)->publish_samples);
    /* the demo writes its LCM into a log file: it sends nothing on a network */
    CHECK(strcmp(lcm_config_of(cfg)->url, "file://build/demo/fkfd.lcmlog?mode=w") == 0);
    CHECK(cfg->n_sensors >= 8 && cfg->n_sensors <= 10);

    /* per state: one reference, at least two biased sensors; some drift */
    static const double sig_lo[3] = {0.005, 0.5, 0.1}, sig_hi[3] = {0.02, 1.0, 0.3};
    int refs[3] = {0}, biased[3] = {0}, drifts = 0, links_used[3] = {0};
    int f32_abcd = 0, f32_cdab = 0, i16_001 = 0, u32_0001 = 0, fc3 = 0, fc4 = 0;
    for (uint32_t i = 0; i < cfg->n_sensors; i++) {
        const cfg_sensor *s = &cfg->sensors[i];
        int k = -1, nz = 0;
        for (uint32_t j = 0; j < cfg->n_states; j++)
            if (s->h[j] != 0) {
                k = (int)j;
                nz++;
            }
        CHECK(nz == 1 && s->h[k] == 1.0);
        CHECK(s->sigma >= sig_lo[k] && s->sigma <= sig_hi[k]);
        refs[k] += s->reference;
        biased[k] += s->bias_col >= 0;
        drifts += s->drift_col >= 0;
        links_used[s->link]++;
        CHECK(s->reference || s->bias_col >= 0);
        f32_abcd += mb_sensor_of(s)->type == MB_FLOAT32 && mb_sensor_of(s)->word_order == WORD_ABCD;
        f32_cdab += mb_sensor_of(s)->type == MB_FLOAT32 && mb_sensor_of(s)->word_order == WORD_CDAB;
        i16_001 += mb_sensor_of(s)->type == MB_INT16 && s->scale == 0.01;
        u32_0001 += mb_sensor_of(s)->type == MB_UINT32 && s->scale == 0.001;
        fc3 += mb_sensor_of(s)->function == 3;
        fc4 += mb_sensor_of(s)->function == 4;
        if (s->link == (uint32_t)config_link_index(cfg, "rtu1"))
            CHECK(mb_sensor_of(s)->unit_id == 7);
    }
    for (int k = 0; k < 3; k++)
        CHECK(refs[k] == 1 && biased[k] >= 2);
    CHECK(drifts >= 1 && drifts <= 2);
    CHECK(links_used[0] && links_used[1] && links_used[2]);
    CHECK(f32_abcd && f32_cdab && i16_001 && u32_0001 && fc3 && fc4);
}

/* ---- h[] and calibration columns --------------------------------------- */

static void test_h_and_columns(void)
{
    EXPECT_OK(load("states = ( { name = \"a\"; }, { name = \"b\"; }, { name = \"c\"; } );\n"
                   "dynamics = [1.0, 0.1, 0.0,  0.0, 1.0, 0.0,  0.0, 0.0, 0.5];\n"
                   "links = ( { name = \"l\"; type = \"tcp\"; } );\n"
                   "sensors = (\n"
                   " { name = \"s0\"; link = \"l\"; address = 0; sigma = 1;\n"
                   "   measures = { a = 1.0; b = -0.5; }; bias = 1; gain = 0.01; },\n"
                   " { name = \"s1\"; link = \"l\"; address = 2; sigma = 1;\n"
                   "   measures = { a = 1; }; reference = true; },\n"
                   " { name = \"s2\"; link = \"l\"; address = 4; sigma = 1;\n"
                   "   measures = { b = 2.5; }; drift = 0.001; bias = 0; },\n"
                   " { name = \"s3\"; link = \"l\"; address = 6; sigma = 1;\n"
                   "   measures = { c = 1; }; bias = 1; drift = 1; gain = 1; },\n"
                   " { name = \"s4\"; link = \"l\"; address = 8; sigma = 1;\n"
                   "   measures = { b = 1; c = 1; }; reference = true; bias = 0.0; }\n"
                   ");\n"));
    const cfg_sensor *s = cfg->sensors;
    CHECK(s[0].h[0] == 1.0 && s[0].h[1] == -0.5 && s[0].h[2] == 0);
    CHECK(s[1].h[0] == 1.0 && s[1].h[1] == 0 && s[1].h[2] == 0);
    CHECK(s[2].h[0] == 0 && s[2].h[1] == 2.5 && s[2].h[2] == 0);
    CHECK(s[4].h[0] == 0 && s[4].h[1] == 1 && s[4].h[2] == 1);
    CHECK(s[0].bias_col == 0 && s[0].drift_col == -1 && s[0].gain_col == 1);
    CHECK(s[1].bias_col == -1 && s[1].drift_col == -1 && s[1].gain_col == -1);
    CHECK(s[2].bias_col == -1 && s[2].drift_col == 2 && s[2].gain_col == -1);
    CHECK(s[3].bias_col == 3 && s[3].drift_col == 4 && s[3].gain_col == 5);
    CHECK(s[4].bias_col == -1 && s[4].reference);
    CHECK(cfg->n_cal == 6);
    CHECK(s[0].bias_sigma == 1 && s[0].gain_sigma == 0.01 && s[2].drift_sigma == 0.001);
    /* dynamics: row-major n x n */
    CHECK(cfg->A[0] == 1.0 && cfg->A[1] == 0.1 && cfg->A[2] == 0.0);
    CHECK(cfg->A[3] == 0.0 && cfg->A[4] == 1.0 && cfg->A[8] == 0.5);
}

static void test_dynamics_default_and_list(void)
{
    EXPECT_OK(BASE(0));
    CHECK(cfg->A[0] == 1 && cfg->A[1] == 0 && cfg->A[2] == 0 && cfg->A[3] == 1);
    /* a list may mix ints and floats (an array may not: libconfig) */
    EXPECT_OK(BASE(.top = "dynamics = (1, 0.5, 0, 1);"));
    CHECK(cfg->A[0] == 1 && cfg->A[1] == 0.5 && cfg->A[2] == 0 && cfg->A[3] == 1);
}

static void test_sensor_fields(void)
{
    EXPECT_OK(BASE(.s3 = S3("link = \"bus1\"; unit_id = 5; function = 3; address = 300; "
                            "type = \"int32\"; word_order = \"DCBA\"; scale = -0.5; "
                            "offset = 4; unit = \"bar\"; sigma = 0.2; measures = { flow = 1; }; "
                            "drift = 0.01; range = [-5.0, 5.5]; stale_after = 2;"),
                   .rtu = "baud = 9600; parity = \"E\"; data_bits = 7; stop_bits = 2;"));
    const cfg_sensor *s = sensor("LT103");
    CHECK(s);
    const mb_sensor_cfg *sm = mb_sensor_of(s);
    CHECK(s->link == 1 && sm->unit_id == 5 && sm->function == 3 && sm->address == 300);
    CHECK(sm->type == MB_INT32 && sm->word_order == WORD_DCBA && s->scale == -0.5);
    CHECK(s->offset == 4 && strcmp(s->unit, "bar") == 0 && s->sigma == 0.2);
    CHECK(s->drift_col == 0 && s->range_min == -5 && s->range_max == 5.5);
    CHECK(s->stale_after == 2 && s->line == 16);
    const cfg_link *r = &cfg->links[1];
    const mb_link_cfg *rm = mb_link_of(r);
    CHECK(rm->baud == 9600 && rm->parity == 'E' && rm->data_bits == 7 && rm->stop_bits == 2);
}

static void test_names_and_counts(void)
{
    CHECK(strcmp(mb_reg_type_name(MB_UINT16), "uint16") == 0);
    CHECK(strcmp(mb_reg_type_name(MB_FLOAT32), "float32") == 0);
    CHECK(strcmp(word_order_name(WORD_CDAB), "CDAB") == 0);
    CHECK(strcmp(word_order_name(WORD_DCBA), "DCBA") == 0);
    CHECK(mbd_reg_count(MB_UINT16) == 1 && mbd_reg_count(MB_INT16) == 1);
    CHECK(mbd_reg_count(MB_UINT32) == 2 && mbd_reg_count(MB_INT32) == 2);
    CHECK(mbd_reg_count(MB_FLOAT32) == 2);
    CHECK(strcmp(mb_reg_type_name((enum mb_reg_type)99), "?") == 0);
}

/* ---- errors: exact messages -------------------------------------------- */

static void test_err_unknown_keys(void)
{
    EXPECT_ERR(BASE(.top = "blok_period = 1.0;"),
               "t.conf:2: blok_period: unknown key (did you mean \"block_period\"?)");
    EXPECT_ERR(BASE(.top = "colour = 1;"), "t.conf:2: colour: unknown key");
    EXPECT_ERR(BASE(.top = "calibration = { windw = 5; };"),
               "t.conf:2: calibration.windw: unknown key (did you mean \"window\"?)");
    EXPECT_ERR(BASE(.state = "noise = 1;"), "t.conf:4: states.level.noise: unknown key");
    EXPECT_ERR(BASE(.link = "hostname = \"x\";"),
               "t.conf:8: links.plc1.hostname: unknown key");
    EXPECT_ERR(BASE(.s2 = "sigmaa = 1.0;"),
               "t.conf:15: sensors.FT102.sigmaa: unknown key (did you mean \"sigma\"?)");
    EXPECT_ERR(BASE(.end = "modbus_server = { enable = true; };"),
               "t.conf:18: modbus_server.enable: unknown key (did you mean \"enabled\"?)");
    /* keys are case-sensitive */
    EXPECT_ERR(BASE(.s2 = "Unit = \"m\";"),
               "t.conf:15: sensors.FT102.Unit: unknown key (did you mean \"unit\"?)");
}

static void test_err_link_type_keys(void)
{
    EXPECT_ERR(BASE(.link = "device = \"/dev/ttyS0\";"),
               "t.conf:8: links.plc1.device: key not valid for a tcp link");
    EXPECT_ERR(BASE(.rtu = "port = 502;"),
               "t.conf:9: links.bus1.port: key not valid for an rtu link");
    EXPECT_ERR(BASE(.rtu = "host = \"10.0.0.1\";"),
               "t.conf:9: links.bus1.host: key not valid for an rtu link");
    EXPECT_ERR(load("states = ( { name = \"x\"; } );\n"
                    "links = ( { name = \"r\";\n"
                    "            type = \"rtu\"; } );\n"
                    "sensors = ();\n"),
               "t.conf:2: links.r.device: missing required key");
    EXPECT_ERR(BASE(.link = "type = \"udp\";"),
               "t.conf:8: syntax error: duplicate setting name");
    EXPECT_ERR(load("states = ( { name = \"x\"; } );\n"
                    "links = ( { name = \"u\"; type = \"udp\"; } );\n"),
               "t.conf:2: links.u.type: must be one of \"tcp\", \"rtu\", \"can\" (got \"udp\")");
}

static void test_err_types(void)
{
    EXPECT_ERR(BASE(.top = "queue_size = 100.0;"),
               "t.conf:2: queue_size: expected an int, got a float (100)");
    EXPECT_ERR(BASE(.s2 = "offset = \"x\";"),
               "t.conf:15: sensors.FT102.offset: expected a float, got a string");
    EXPECT_ERR(BASE(.s2 = "unit = 5;"),
               "t.conf:15: sensors.FT102.unit: expected a string, got an int");
    EXPECT_ERR(BASE(.end = "modbus_server = { enabled = 1; };"),
               "t.conf:18: modbus_server.enabled: expected a bool (true or false), got an int");
    EXPECT_ERR(BASE(.top = "calibration = 5;"),
               "t.conf:2: calibration: expected a group { ... }, got an int");
    EXPECT_ERR(load("states = { name = \"x\"; };\n"),
               "t.conf:1: states: expected a list of groups ( { ... }, ... ), got a group");
    EXPECT_ERR(load("states = ( 1 );\n"),
               "t.conf:1: states.[0]: expected a group { ... }, got an int");
    EXPECT_ERR(BASE(.top = "dynamics = 1.0;"),
               "t.conf:2: dynamics: expected an array [ ... ], got a float");
    EXPECT_ERR(BASE(.s2 = "measures2 = 1;"),
               "t.conf:15: sensors.FT102.measures2: unknown key (did you mean \"measures\"?)");
    EXPECT_ERR(BASE(.s3 = S3("link = \"plc1\"; address = 20; sigma = 1; measures = 1.0; "
                             "bias = 1;")),
               "t.conf:16: sensors.LT103.measures: expected a group { ... }, got a float");
    EXPECT_ERR(BASE(.s3 = S3("link = \"plc1\"; address = 20; sigma = 1; "
                             "measures = { level = \"1\"; }; bias = 1;")),
               "t.conf:16: sensors.LT103.measures.level: expected a float, got a string");
    EXPECT_ERR(BASE(.top = "dynamics = (1.0, \"0\", 0.0, 1.0);"),
               "t.conf:2: dynamics.[1]: expected a float, got a string");
}

static void test_err_ranges(void)
{
    EXPECT_ERR(BASE(.link = "port = 70000;"),
               "t.conf:8: links.plc1.port: out of range [1, 65535] (got 70000)");
    EXPECT_ERR(BASE(.s3 = S3("link = \"plc1\"; address = 20; sigma = -1; "
                             "measures = { level = 1; }; bias = 1;")),
               "t.conf:16: sensors.LT103.sigma: out of range [1e-12, 1e+12] (got -1)");
    EXPECT_ERR(BASE(.state = "initial_sigma = 0;"),
               "t.conf:4: states.level.initial_sigma: out of range [1e-12, 1e+12] (got 0)");
    EXPECT_ERR(BASE(.state = "process_noise = -0.5;"),
               "t.conf:4: states.level.process_noise: out of range [0, 1e+12] (got -0.5)");
    EXPECT_ERR(BASE(.top = "calibration = { window = -1; };"),
               "t.conf:2: calibration.window: out of range [0, 10000000] (got -1)");
    EXPECT_ERR(BASE(.top = "calibration = { readmit_blocks = 1; };"),
               "t.conf:2: calibration.readmit_blocks: must be 0 (off) or in [2, 100000] (got 1)");
    EXPECT_ERR(BASE(.top = "calibration = { forgetting = 0; };"),
               "t.conf:2: calibration.forgetting: out of range (0, 1] (got 0)");
    EXPECT_ERR(BASE(.top = "calibration = { forgetting = 1.5; };"),
               "t.conf:2: calibration.forgetting: out of range (0, 1] (got 1.5)");
    EXPECT_ERR(BASE(.top = "block_period = 0.0005;"),
               "t.conf:2: block_period: out of range [0.001, 3600] (got 0.0005)");
    EXPECT_ERR(BASE(.top = "grace = 0.1;"),
               "t.conf:2: grace: out of range [0, block_period = 0.1) (got 0.1)");
    EXPECT_ERR(BASE(.top = "queue_size = 8;"),
               "t.conf:2: queue_size: out of range [16, 1048576] (got 8)");
    EXPECT_ERR(BASE(.link = "unit_id = 248;"),
               "t.conf:8: links.plc1.unit_id: out of range [0, 247] (got 248)");
    EXPECT_ERR(BASE(.link = "max_gap = 125;"),
               "t.conf:8: links.plc1.max_gap: out of range [0, 124] (got 125)");
    EXPECT_ERR(BASE(.link = "timeout = 61;"),
               "t.conf:8: links.plc1.timeout: out of range [0.001, 60] (got 61)");
    EXPECT_ERR(BASE(.s2 = "scale = 0;"), "t.conf:15: sensors.FT102.scale: must not be 0");
    EXPECT_ERR(BASE(.s2 = "address = 70000;"),
               "t.conf:15: syntax error: duplicate setting name");
    EXPECT_ERR(BASE(.s3 = S3("link = \"plc1\"; address = 65536; sigma = 1; "
                             "measures = { level = 1; }; bias = 1;")),
               "t.conf:16: sensors.LT103.address: out of range [0, 65535] (got 65536)");
    EXPECT_ERR(BASE(.s3 = S3("link = \"plc1\"; address = 65535; sigma = 1; "
                             "measures = { level = 1; }; bias = 1;")),
               "t.conf:16: sensors.LT103.address: a float32 takes registers 65535-65536, past "
               "the last (65535)");
    EXPECT_OK(BASE(.s3 = S3("link = \"plc1\"; address = 65535; type = \"uint16\"; sigma = 1; "
                            "measures = { level = 1; }; bias = 1;")));
    EXPECT_ERR(BASE(.s3 = S3(LT103 "bias = -0.1;")),
               "t.conf:16: sensors.LT103.bias: must be 0 (off) or in [1e-12, 1e+12] (got -0.1)");
    EXPECT_ERR(BASE(.end = "modbus_server = { max_clients = 0; };"),
               "t.conf:18: modbus_server.max_clients: out of range [1, 1000] (got 0)");
    EXPECT_ERR(BASE(.s3 = S3(LT103 "bias = 1; stale_after = 0;")),
               "t.conf:16: sensors.LT103.stale_after: out of range [0.001, 86400] (got 0)");
}

/* The lcm group: every key's default and one error each, and the URL
 * policy (src/outputs/lcm/lcm_config.c): nothing beyond this host unless a ttl says so. */
static void test_lcm_keys(void)
{
    EXPECT_OK(BASE(.end = "lcm = { enabled = true; url = \"file:///tmp/x.lcmlog?mode=w\";\n"
                          "  estimate_channel = \"E\"; health_channel = \"plant1.H\";\n"
                          "  samples_channel = \"S\"; publish_samples = true;\n"
                          "  queue_blocks = 4096; };"));
    const cfg_lcm *lc = lcm_config_of(cfg);
    CHECK(lc->enabled == 1 && strcmp(lc->url, "file:///tmp/x.lcmlog?mode=w") == 0);
    CHECK(strcmp(lc->estimate_channel, "E") == 0 && strcmp(lc->health_channel, "plant1.H") == 0);
    CHECK(strcmp(lc->samples_channel, "S") == 0 && lc->publish_samples == 1);
    CHECK(lc->queue_blocks == 4096 && cfg->n_warnings == 0);
    EXPECT_OK(BASE(.end = "lcm = { url = \"memq://\"; queue_blocks = 1; };"));
    CHECK(lcm_config_of(cfg)->queue_blocks == 1 && lcm_config_of(cfg)->enabled == 0);
    EXPECT_OK(BASE(.end = "lcm = { url = \"udpm://\"; };"));
    EXPECT_OK(BASE(.end = "lcm = { url = \"udpm://239.1.2.3?recv_buf_size=65536&ttl=0\"; };"));
    EXPECT_OK(BASE(.end = "lcm = { url = \"file://rel.log?mode=a\"; };"));

    /* one error per key */
    EXPECT_ERR(BASE(.end = "lcm = { enabled = 1; };"),
               "t.conf:18: lcm.enabled: expected a bool (true or false), got an int");
    EXPECT_ERR(BASE(.end = "lcm = { url = \"tcpq://10.0.0.1:7700\"; };"),
               "t.conf:18: lcm.url: provider \"tcpq\" not accepted: udpm:// (ttl=0 stays on "
               "this host), file://PATH?mode=w or memq://");
    EXPECT_ERR(BASE(.end = "lcm = { estimate_channel = \"\"; };"),
               "t.conf:18: lcm.estimate_channel: must not be empty");
    EXPECT_ERR(BASE(.end = "lcm = { health_channel = \"FKF_ESTIMATE\"; };"),
               "t.conf:18: lcm.health_channel: same channel as lcm.estimate_channel (each "
               "message type needs its own)");
    EXPECT_ERR(BASE(.end = "lcm = { samples_channel = \"FKF SAMPLES\"; };"),
               "t.conf:18: lcm.samples_channel: a channel name has printable characters and no "
               "spaces");
    EXPECT_ERR(BASE(.end = "lcm = { publish_samples = \"yes\"; };"),
               "t.conf:18: lcm.publish_samples: expected a bool (true or false), got a string");
    EXPECT_ERR(BASE(.end = "lcm = { queue_blocks = 0; };"),
               "t.conf:18: lcm.queue_blocks: out of range [1, 4096] (got 0)");
    EXPECT_ERR(BASE(.end = "lcm = { queue_blocks = 4097; };"),
               "t.conf:18: lcm.queue_blocks: out of range [1, 4096] (got 4097)");
    EXPECT_ERR(BASE(.end = "lcm = { enable = true; };"),
               "t.conf:18: lcm.enable: unknown key (did you mean \"enabled\"?)");

    /* the URL policy */
    EXPECT_ERR(BASE(.end = "lcm = { url = \"\"; };"), "t.conf:18: lcm.url: must not be empty");
    EXPECT_ERR(BASE(.end = "lcm = { url = \"239.255.76.67:7667\"; };"),
               "t.conf:18: lcm.url: expected PROVIDER://..., e.g. "
               "\"udpm://239.255.76.67:7667?ttl=0\" (got \"239.255.76.67:7667\")");
    EXPECT_ERR(BASE(.end = "lcm = { url = \"mpudpm://239.255.76.67:7667\"; };"),
               "t.conf:18: lcm.url: provider \"mpudpm\" not accepted: udpm:// (ttl=0 stays on "
               "this host), file://PATH?mode=w or memq://");
    EXPECT_ERR(BASE(.end = "lcm = { url = \"udpm://10.1.2.3:7667?ttl=0\"; };"),
               "t.conf:18: lcm.url: udpm address must be an IPv4 multicast address, 224.0.0.0 "
               "to 239.255.255.255 (got \"10.1.2.3\")");
    EXPECT_ERR(BASE(.end = "lcm = { url = \"udpm://:7667\"; };"),
               "t.conf:18: lcm.url: udpm port without an address (udpm://ADDR:PORT)");
    EXPECT_ERR(BASE(.end = "lcm = { url = \"udpm://239.255.76.67:0\"; };"),
               "t.conf:18: lcm.url: udpm port must be 1..65535 (got \"0\")");
    EXPECT_ERR(BASE(.end = "lcm = { url = \"udpm://239.255.76.67:7667?ttl=256\"; };"),
               "t.conf:18: lcm.url: udpm ttl must be 0..255 (got \"256\")");
    EXPECT_ERR(BASE(.end = "lcm = { url = \"udpm://239.255.76.67:7667?ttl=\"; };"),
               "t.conf:18: lcm.url: udpm ttl must be 0..255 (got \"\")");
    EXPECT_ERR(BASE(.end = "lcm = { url = "
                           "\"udpm://239.255.76.67:7667?ttl=0&transmit_only=true\"; };"),
               "t.conf:18: lcm.url: unknown udpm option \"transmit_only\" (ttl, recv_buf_size)");
    EXPECT_ERR(BASE(.end = "lcm = { url = \"file:///tmp/x.lcmlog\"; };"),
               "t.conf:18: lcm.url: file:// needs ?mode=w or ?mode=a (without it LCM opens the "
               "log for reading)");
    EXPECT_ERR(BASE(.end = "lcm = { url = \"file://?mode=w\"; };"),
               "t.conf:18: lcm.url: file:// needs a path, e.g. "
               "file:///var/log/fkfd.lcmlog?mode=w");
    EXPECT_ERR(BASE(.end = "lcm = { url = \"file:///x?mode=r\"; };"),
               "t.conf:18: lcm.url: unknown file option \"mode=r\" (mode=w or mode=a)");
    EXPECT_ERR(BASE(.end = "lcm = { url = \"memq://x\"; };"),
               "t.conf:18: lcm.url: memq:// takes no address or options");

    /* a ttl > 0 is the user's to choose: accepted, and warned about when
     * LCM is on */
    EXPECT_OK(
        BASE(.end = "lcm = { enabled = true; url = \"udpm://239.255.76.67:7667?ttl=1\"; };"));
    CHECK(cfg->n_warnings == 1);
    CHECK(strcmp(cfg->warnings[0], "t.conf:18: lcm.url: ttl=1: LCM messages leave this host "
                                   "for the network (ttl=0 keeps them on it)") == 0);
    EXPECT_OK(BASE(.end = "lcm = { url = \"udpm://239.255.76.67:7667?ttl=1\"; };"));
    CHECK(cfg->n_warnings == 0);
}

static void test_err_choices(void)
{
    EXPECT_ERR(BASE(.rtu = "baud = 1234;"),
               "t.conf:9: links.bus1.baud: must be one of 1200, 2400, 4800, 9600, 19200, 38400, "
               "57600, 115200 (got 1234)");
    EXPECT_ERR(BASE(.rtu = "parity = \"X\";"),
               "t.conf:9: links.bus1.parity: must be one of \"N\", \"E\", \"O\" (got \"X\")");
    EXPECT_ERR(BASE(.rtu = "data_bits = 9;"),
               "t.conf:9: links.bus1.data_bits: must be one of 7, 8 (got 9)");
    EXPECT_ERR(BASE(.rtu = "stop_bits = 0;"),
               "t.conf:9: links.bus1.stop_bits: must be one of 1, 2 (got 0)");
    EXPECT_ERR(BASE(.s2 = "function = 6;"),
               "t.conf:15: sensors.FT102.function: must be one of 3, 4 (got 6)");
    EXPECT_ERR(BASE(.s2 = "type = \"float64\";"),
               "t.conf:15: sensors.FT102.type: must be one of \"uint16\", \"int16\", \"uint32\", "
               "\"int32\", \"float32\" (got \"float64\")");
    EXPECT_ERR(BASE(.s2 = "word_order = \"abcd\";"),
               "t.conf:15: sensors.FT102.word_order: must be one of \"ABCD\", \"CDAB\", "
               "\"BADC\", \"DCBA\" (got \"abcd\")");
    EXPECT_ERR(BASE(.end = "modbus_server = { listen = \"localhost\"; };"),
               "t.conf:18: modbus_server.listen: expected an IPv4 address such as 127.0.0.1 "
               "(got \"localhost\")");
}

static void test_err_missing(void)
{
    EXPECT_ERR(BASE(.s3 = S3("link = \"plc1\"; address = 20; measures = { level = 1; }; "
                             "bias = 1;")),
               "t.conf:16: sensors.LT103.sigma: missing required key");
    EXPECT_ERR(BASE(.s3 = S3("address = 20; sigma = 1; measures = { level = 1; }; bias = 1;")),
               "t.conf:16: sensors.LT103.link: missing required key");
    EXPECT_ERR(BASE(.s3 = ", { link = \"plc1\"; address = 20; }"),
               "t.conf:16: sensors.[2].name: missing required key");
    EXPECT_ERR(BASE(.s3 = S3("link = \"plc1\"; sigma = 1; measures = { level = 1; };")),
               "t.conf:16: sensors.LT103.address: missing required key");
    EXPECT_ERR(BASE(.s3 = S3("link = \"plc1\"; address = 20; sigma = 1; bias = 1;")),
               "t.conf:16: sensors.LT103.measures: missing required key");
    EXPECT_ERR(load(""), "t.conf:1: states: missing required key");
    EXPECT_ERR(load("\n\nstates = ( { name = \"x\"; } );\n"),
               "t.conf:1: links: missing required key");
    EXPECT_ERR(load("states = ( { unit = \"m\"; } );\n"),
               "t.conf:1: states.[0].name: missing required key");
    EXPECT_ERR(load("states = ( { name = \"x\"; } );\n"
                    "links = ( { name = \"l\"; } );\n"),
               "t.conf:2: links.l.type: missing required key");
}

static void test_err_names(void)
{
    EXPECT_ERR(BASE(.s3 = ", { name = \"1abc\"; }"),
               "t.conf:16: sensors.[2].name: must be a name: a letter or _, then letters, digits "
               "or _ (got \"1abc\")");
    EXPECT_ERR(BASE(.s3 = ", { name = \"a.b\"; }"),
               "t.conf:16: sensors.[2].name: must be a name: a letter or _, then letters, digits "
               "or _ (got \"a.b\")");
    EXPECT_ERR(BASE(.s3 = ", { name = \"\"; }"),
               "t.conf:16: sensors.[2].name: must be a name: a letter or _, then letters, digits "
               "or _ (got \"\")");
    /* control characters never break the one-line message */
    EXPECT_ERR(BASE(.s3 = ", { name = \"a\\nb\"; }"),
               "t.conf:16: sensors.[2].name: must be a name: a letter or _, then letters, digits "
               "or _ (got \"a?b\")");
    EXPECT_ERR(BASE(.s3 = S3(LT103 "bias = 1; unit = \"abcdefghijklmnopqrst\";")),
               "t.conf:16: sensors.LT103.unit: too long: 20 characters (at most 15)");
    EXPECT_ERR(load("states = ( { name = \"_x\"; } );\n"),
               "t.conf:1: states._x.name: must start with a letter: it is used as a key in "
               "measures");
    EXPECT_OK(BASE(.s3 = ", { name = \"_LT103\"; " LT103 "bias = 1; }"));
}

static void test_err_duplicates(void)
{
    EXPECT_ERR(BASE(.s3 = ", { name = \"LT101\"; " LT103 "bias = 1; }"),
               "t.conf:16: sensors.LT101.name: duplicate name (first at line 12)");
    EXPECT_ERR(load("states = ( { name = \"x\"; },\n"
                    "           { name = \"x\"; } );\n"),
               "t.conf:2: states.x.name: duplicate name (first at line 1)");
    EXPECT_ERR(load("states = ( { name = \"x\"; } );\n"
                    "links = ( { name = \"l\"; type = \"tcp\"; },\n"
                    "          { name = \"l\"; type = \"rtu\"; device = \"/dev/x\"; } );\n"),
               "t.conf:3: links.l.name: duplicate name (first at line 2)");
}

static void test_err_references(void)
{
    EXPECT_ERR(BASE(.s3 = S3("link = \"plc3\"; address = 20; sigma = 1; "
                             "measures = { level = 1; }; bias = 1;")),
               "t.conf:16: sensors.LT103.link: unknown link \"plc3\" (links: plc1, bus1)");
    EXPECT_ERR(BASE(.s3 = S3("link = \"plc1\"; address = 20; sigma = 1; "
                             "measures = { levl = 1.0; }; bias = 1;")),
               "t.conf:16: sensors.LT103.measures.levl: unknown state \"levl\" "
               "(states: level, flow)");
    EXPECT_ERR(BASE(.s3 = S3("link = \"plc1\"; address = 20; sigma = 1; measures = { }; "
                             "bias = 1;")),
               "t.conf:16: sensors.LT103.measures: empty: give at least one state = coefficient");
    EXPECT_ERR(BASE(.s3 = S3("link = \"plc1\"; address = 20; sigma = 1; "
                             "measures = { level = 0; flow = 0.0; }; bias = 1;")),
               "t.conf:16: sensors.LT103.measures: every coefficient is 0: it would measure "
               "nothing");
}

static void test_err_calibration_terms(void)
{
    EXPECT_ERR(BASE(.s2 = "bias = 0.5;"),
               "t.conf:15: sensors.FT102.bias: must be absent or 0 for a reference sensor "
               "(got 0.5)");
    EXPECT_ERR(BASE(.s2 = "gain = 0.01;"),
               "t.conf:15: sensors.FT102.gain: must be absent or 0 for a reference sensor "
               "(got 0.01)");
    EXPECT_OK(BASE(.s2 = "bias = 0.0; drift = 0;"));
    EXPECT_ERR(BASE(.s3 = S3(LT103)),
               "t.conf:16: sensors.LT103: no calibration terms: give bias, drift or gain prior "
               "sigmas, make it a member of a common factor, or reference = true");
    EXPECT_ERR(BASE(.s3 = S3(LT103 "reference = false; bias = 0;")),
               "t.conf:16: sensors.LT103: no calibration terms: give bias, drift or gain prior "
               "sigmas, make it a member of a common factor, or reference = true");
}

/* ---- common factors ---------------------------------------------------- */

/* LT103 (line 16) has a bias; LT104 nothing of its own: the common
 * factors on line 18 give it its term */
#define COMMON_S3                                                                                  \
    S3(LT103 "bias = 1; }, { name = \"LT104\"; link = \"plc1\"; address = 30; sigma = 0.01; "     \
             "measures = { level = 1.0; flow = 0.5; };")
#define COMMON(...) BASE(.s3 = COMMON_S3, .end = "common = (" __VA_ARGS__ ");")

static void test_common_parsed(void)
{
    EXPECT_OK(COMMON("{ name = \"leg\"; sensors = [\"LT103\", \"LT104\"]; sigma = 0.5; "
                     "unit = \"m\"; },"
                     "{ name = \"amb\"; sensors = [\"LT104\"]; times = \"flow\"; sigma = 0.01; },"
                     "{ name = \"via\"; sensors = [\"LT103\"]; times = \"LT104\"; "
                     "sigma = 0.02; }"));
    CHECK(cfg->n_common == 3);
    const cfg_common *leg = &cfg->common[0], *amb = &cfg->common[1], *via = &cfg->common[2];
    CHECK(leg->n_members == 2 && leg->times_state < 0 && leg->times_sensor < 0);
    CHECK(strcmp(leg->unit, "m") == 0 && leg->sigma == 0.5 && leg->line == 18);
    CHECK(amb->times_state == 1 && amb->g[0] == 0 && amb->g[1] == 1);
    /* a sensor's quantity: its h */
    CHECK(via->times_sensor == 3 && via->g[0] == 1.0 && via->g[1] == 0.5);
    /* columns: the sensors' own first (LT103's bias), then the factors */
    const cfg_sensor *s3 = sensor("LT103"), *s4 = sensor("LT104");
    CHECK(s3->bias_col == 0 && s4->bias_col < 0 && cfg->n_cal == 4);
    CHECK(leg->col == 1 && amb->col == 2 && via->col == 3);
    CHECK(s3->n_common == 2 && s3->common[0] == 0 && s3->common[1] == 2);
    CHECK(s4->n_common == 2 && s4->common[0] == 0 && s4->common[1] == 1);
    /* none: nothing changes */
    EXPECT_OK(BASE(.end = "common = ();"));
    CHECK(cfg->n_common == 0);
}

static void test_err_common(void)
{
    EXPECT_ERR(COMMON("{ name = \"leg\"; sensors = [\"LT103\", \"LT105\"]; sigma = 0.5; }"),
               "t.conf:18: common.leg.sensors.[1]: unknown sensor \"LT105\" (sensors: LT101, "
               "FT102, LT103, LT104)");
    EXPECT_ERR(COMMON("{ name = \"leg\"; sensors = [\"LT103\", \"LT104\", \"LT103\"]; "
                      "sigma = 0.5; }"),
               "t.conf:18: common.leg.sensors.[2]: sensor LT103 twice in this group");
    EXPECT_ERR(COMMON("{ name = \"leg\"; sensors = []; sigma = 0.5; }"),
               "t.conf:18: common.leg.sensors: empty: give at least one sensor");
    EXPECT_ERR(COMMON("{ name = \"leg\"; sigma = 0.5; }"),
               "t.conf:18: common.leg.sensors: missing required key");
    EXPECT_ERR(COMMON("{ name = \"leg\"; sensors = [\"LT103\"]; }"),
               "t.conf:18: common.leg.sigma: missing required key");
    EXPECT_ERR(COMMON("{ name = \"leg\"; sensors = [\"LT103\"]; sigma = 0; }"),
               "t.conf:18: common.leg.sigma: out of range [1e-12, 1e+12] (got 0)");
    EXPECT_ERR(COMMON("{ name = \"leg\"; sensors = [\"LT103\"]; sigam = 1; }"),
               "t.conf:18: common.leg.sigam: unknown key (did you mean \"sigma\"?)");
    EXPECT_ERR(COMMON("{ name = \"leg\"; sensors = [1, 2]; sigma = 0.5; }"),
               "t.conf:18: common.leg.sensors.[0]: expected a sensor's name (a string), got an "
               "int");
    EXPECT_ERR(COMMON("{ name = \"leg\"; sensors = [\"LT101\"]; sigma = 0.5; }"),
               "t.conf:18: common.leg.sensors.[0]: sensor LT101 is a reference (trusted, no "
               "calibration terms): it cannot be a member");
    /* names: output columns beside states and sensors */
    EXPECT_ERR(COMMON("{ name = \"LT103\"; sensors = [\"LT104\"]; sigma = 0.5; }"),
               "t.conf:18: common.LT103.name: LT103 is a sensor's name (line 16)");
    EXPECT_ERR(COMMON("{ name = \"flow\"; sensors = [\"LT104\"]; sigma = 0.5; }"),
               "t.conf:18: common.flow.name: flow is a state's name (line 5)");
    EXPECT_ERR(COMMON("{ name = \"leg\"; sensors = [\"LT104\"]; sigma = 0.5; },\n"
                      "{ name = \"leg\"; sensors = [\"LT103\"]; sigma = 0.5; }"),
               "t.conf:19: common.leg.name: duplicate name (first at line 18)");
    EXPECT_ERR(COMMON("{ name = \"9leg\"; sensors = [\"LT104\"]; sigma = 0.5; }"),
               "t.conf:18: common.[0].name: must be a name: a letter or _, then letters, digits "
               "or _ (got \"9leg\")");
    EXPECT_ERR(COMMON("{ name = \"k\"; sensors = [\"LT104\"]; times = \"temp\"; sigma = 0.5; }"),
               "t.conf:18: common.k.times: unknown state or sensor \"temp\"");
    EXPECT_ERR(BASE(.s3 = COMMON_S3, .end = "common = { name = \"leg\"; };"),
               "t.conf:18: common: expected a list of groups ( { ... }, ... ), got a group");
    EXPECT_ERR(COMMON("\"leg\""),
               "t.conf:18: common.[0]: expected a group { ... }, got a string");
    /* a sensor in more common factors than its row holds */
    EXPECT_ERR(COMMON("{ name = \"a\"; sensors = [\"LT104\"]; sigma = 1; },"
                      "{ name = \"b\"; sensors = [\"LT104\"]; sigma = 1; },"
                      "{ name = \"c\"; sensors = [\"LT104\"]; sigma = 1; },"
                      "{ name = \"d\"; sensors = [\"LT104\"]; sigma = 1; },"
                      "{ name = \"e\"; sensors = [\"LT104\"]; sigma = 1; }"),
               "t.conf:18: common.e.sensors.[0]: sensor LT104 is in more than 4 common factors");
    /* a walking factor needs the memory that does not assume it constant */
    EXPECT_ERR(COMMON("{ name = \"leg\"; sensors = [\"LT103\", \"LT104\"]; sigma = 0.5; "
                      "walk = 0.01; }"),
               "t.conf:18: common.leg.walk: random-walk terms need calibration.window = 0 (a "
               "moving window of 600 blocks assumes every term constant): set "
               "calibration.window = 0 and calibration.forgetting = 1 (or < 1 for extra fading "
               "memory)");
    EXPECT_OK(BASE(.top = "calibration = { window = 0; };", .s3 = COMMON_S3,
                   .end = "common = ({ name = \"leg\"; sensors = [\"LT103\", \"LT104\"]; "
                          "sigma = 0.5; walk = 0.01; });"));
    CHECK(cfg->common[0].walk == 0.01);
    EXPECT_ERR(COMMON("{ name = \"leg\"; sensors = [\"LT104\"]; sigma = 0.5; walk = -1; }"),
               "t.conf:18: common.leg.walk: out of range [0, 1e+10] (got -1)");
    /* LT104 has no term of its own and is in no common factor */
    EXPECT_ERR(COMMON("{ name = \"leg\"; sensors = [\"LT103\"]; sigma = 0.5; }"),
               "t.conf:16: sensors.LT104: no calibration terms: give bias, drift or gain prior "
               "sigmas, make it a member of a common factor, or reference = true");
}

/* A member on a line of its own is named at that line. */
static void test_err_common_member_line(void)
{
    EXPECT_ERR(COMMON("{ name = \"leg\";\n sensors = [\"LT103\",\n \"LT107\"];\n sigma = 0.5; }"),
               "t.conf:20: common.leg.sensors.[1]: unknown sensor \"LT107\" (sensors: LT101, "
               "FT102, LT103, LT104)");
}

/* What the data can never determine, for common factors too. */
static void test_warn_common(void)
{
    /* A and B on one leg against a reference, A with an ambient
     * sensitivity (k times T, measured by TA): all seen */
    const char *plant = "states = ( { name = \"x\"; }, { name = \"T\"; } );\n"   /* 1 */
                        "links = ( { name = \"l\"; type = \"tcp\"; } );\n"        /* 2 */
                        "sensors = (\n"                                           /* 3 */
                        "  { name = \"R\"; link = \"l\"; address = 0; sigma = 1;\n" /* 4 */
                        "    measures = { x = 1; }; reference = true; },\n"       /* 5 */
                        "  { name = \"TA\"; link = \"l\"; address = 2; sigma = 1;\n" /* 6 */
                        "    measures = { T = 1; }; reference = true; },\n"       /* 7 */
                        "  { name = \"A\"; link = \"l\"; address = 4; sigma = 1;\n" /* 8 */
                        "    measures = { x = 1; }; %s },\n"                      /* 9 */
                        "  { name = \"B\"; link = \"l\"; address = 6; sigma = 1;\n" /* 10 */
                        "    measures = { x = 1; }; }\n"                          /* 11 */
                        ");\n"                                                    /* 12 */
                        "common = (\n"                                            /* 13 */
                        "  { name = \"leg\"; sensors = [\"A\", \"B\"]; sigma = 1; },\n" /* 14 */
                        "  { name = \"k\"; sensors = [\"A\"]; times = \"T\"; sigma = 1; }\n"
                        /* 15 */
                        ");\n";
    char text[2048];
    snprintf(text, sizeof text, plant, "drift = 0.1;");
    EXPECT_OK(load(text));
    for (uint32_t i = 0; i < cfg->n_warnings; i++)
        printf("    warning: %s\n", cfg->warnings[i]);
    CHECK(cfg->n_warnings == 0);
    snprintf(text, sizeof text, plant, "bias = 1;");
    EXPECT_OK(load(text));
    /* A's bias beside the leg: B pins the leg, so A's bias is seen too */
    CHECK(cfg->n_warnings == 0);
    /* without the reference on x (R has a bias now) the leg and R's bias
     * are seen only as their difference, said in one warning */
    char *r = strstr(text, "reference = true; },\n  { name = \"TA\"");
    CHECK(r);
    memcpy(r, "bias = 1;        ", 17);
    EXPECT_OK(load(text));
    CHECK(cfg->n_warnings == 1);
    CHECK(has_warning("t.conf:4: sensors: R.bias and leg: only their difference can be "
                      "determined; their common offset stays at its prior"));
    /* A's bias is A - B, less the product; the product is seen through TA */
    CHECK(!has_warning("A.bias") && !has_warning(" k"));
}

/* Random-walk terms: a walk needs its term and calibration.window = 0;
 * the error names the walk key's line and says what to set. */
static void test_walk_terms(void)
{
    EXPECT_ERR(BASE(.top = "calibration = { window = 0; };",
                    .s3 = S3(LT103 "bias = 0.1; drift_walk = 1e-7;")),
               "t.conf:16: sensors.LT103.drift_walk: walks a drift term the sensor does not "
               "have: set drift (its prior sd) too, or remove drift_walk");
    EXPECT_ERR(BASE(.s2 = "gain_walk = 1e-6;"),
               "t.conf:15: sensors.FT102.gain_walk: walks a gain term the sensor does not "
               "have: set gain (its prior sd) too, or remove gain_walk");
    EXPECT_ERR(BASE(.s3 = S3(LT103 "bias = 0.1; bias_walk = 1e-5;")),
               "t.conf:16: sensors.LT103.bias_walk: random-walk terms need calibration.window "
               "= 0 (a moving window of 600 blocks assumes every term constant): set "
               "calibration.window = 0 and calibration.forgetting = 1 (or < 1 for extra fading "
               "memory)");
    EXPECT_ERR(BASE(.s3 = S3(LT103 "bias = 0.1; bias_walk = -1e-5;")),
               "t.conf:16: sensors.LT103.bias_walk: out of range [0, 1e+10] (got -1e-05)");
    EXPECT_OK(BASE(.s3 = S3(LT103 "bias = 0.1; bias_walk = 0.0; drift_walk = 0;")));
    EXPECT_OK(BASE(.top = "calibration = { window = 0; forgetting = 1.0; };",
                   .s3 = S3(LT103 "bias = 0.1; drift = 1e-6; bias_walk = 2e-5; "
                                  "drift_walk = 3e-9;")));
    const cfg_sensor *s = sensor("LT103");
    CHECK(s && s->bias_walk == 2e-5 && s->drift_walk == 3e-9 && s->gain_walk == 0);
}

static void test_err_overlap(void)
{
    EXPECT_ERR(BASE(.s3 = S3("link = \"plc1\"; address = 1; sigma = 1; "
                             "measures = { level = 1; }; bias = 1;")),
               "t.conf:16: sensors.LT103.address: registers 1-2 overlap sensor LT101 (line 12)");
    EXPECT_ERR(BASE(.s3 = S3("link = \"plc1\"; address = 11; type = \"int16\"; sigma = 1; "
                             "measures = { level = 1; }; bias = 1;")),
               "t.conf:16: sensors.LT103.address: register 11 overlaps sensor FT102 (line 14)");
    /* another function, unit id or link: other registers */
    EXPECT_OK(BASE(.s3 = S3("link = \"plc1\"; address = 1; function = 3; sigma = 1; "
                            "measures = { level = 1; }; bias = 1;")));
    EXPECT_OK(BASE(.s3 = S3("link = \"plc1\"; address = 1; unit_id = 2; sigma = 1; "
                            "measures = { level = 1; }; bias = 1;")));
    EXPECT_OK(BASE(.s3 = S3("link = \"bus1\"; address = 1; sigma = 1; "
                            "measures = { level = 1; }; bias = 1;")));
    /* adjacent is not overlapping */
    EXPECT_OK(BASE(.s3 = S3("link = \"plc1\"; address = 2; sigma = 1; "
                            "measures = { level = 1; }; bias = 1;")));
}

static void test_err_lists_and_arrays(void)
{
    EXPECT_ERR(load("states = ();\n"), "t.conf:1: states: empty: give at least one state");
    EXPECT_ERR(BASE(.top = "dynamics = [1.0, 0.0, 0.0];"),
               "t.conf:2: dynamics: expected 4 numbers (2 x 2 states, row-major), got 3");
    EXPECT_ERR(BASE(.top = "dynamics = [1.0, 0.0, 0.0, 1.0, 0.0];"),
               "t.conf:2: dynamics: expected 4 numbers (2 x 2 states, row-major), got 5");
    EXPECT_ERR(BASE(.s3 = S3(LT103 "bias = 1; range = [5.0, 1.0];")),
               "t.conf:16: sensors.LT103.range: min must be < max (got [5, 1])");
    EXPECT_ERR(BASE(.s3 = S3(LT103 "bias = 1; range = [1.0];")),
               "t.conf:16: sensors.LT103.range: expected [min, max], two numbers");
    EXPECT_ERR(BASE(.s3 = S3(LT103 "bias = 1; range = (0, \"x\");")),
               "t.conf:16: sensors.LT103.range: expected [min, max], two numbers");
    EXPECT_OK(BASE(.s3 = S3(LT103 "bias = 1; range = (0, 2.5);")));

    /* too many states */
    char *text = malloc(8192);
    CHECK(text);
    size_t o = (size_t)sprintf(text, "states = (\n");
    for (int i = 0; i <= CFG_MAX_STATES; i++)
        o += (size_t)sprintf(text + o, "%s{ name = \"s%d\"; }", i ? ", " : "", i);
    sprintf(text + o, "\n);\n");
    int rc = load(text);
    free(text);
    EXPECT_ERR(rc, "t.conf:1: states: too many states: 65 (at most 64)");
}

static void test_err_syntax_and_files(void)
{
    EXPECT_ERR(load("a = ;\n"), "t.conf:1: syntax error: syntax error");
    EXPECT_ERR(load("\nrange = [0, 5.5];\n"),
               "t.conf:2: syntax error: mismatched element type in array (write all numbers of "
               "an [ array ] alike, e.g. [0.0, 5.5], or use a ( list ))");
    EXPECT_ERR(config_load(cfg, fkfd_schema(), "/nonexistent/fkfd.conf", err, sizeof err),
               "/nonexistent/fkfd.conf: cannot read: No such file or directory");
    EXPECT_ERR(config_load(cfg, fkfd_schema(), "conf", err, sizeof err),
               "conf: cannot read: Is a directory");

    /* a real file: FILE is the path as given, LINE the file's own */
    char dir[] = "/tmp/test_config.XXXXXX", path[64], part[64];
    CHECK(mkdtemp(dir));
    snprintf(path, sizeof path, "%s/plant.conf", dir);
    snprintf(part, sizeof part, "%s/sensors.conf", dir);
    FILE *f = fopen(path, "w");
    CHECK(f);
    fprintf(f, "# plant\n"
               "states = ( { name = \"x\"; } );\n"
               "links = ( { name = \"l\"; type = \"tcp\"; port = 0; } );\n");
    fclose(f);
    int rc = config_load(cfg, fkfd_schema(), path, err, sizeof err);
    char want[160];
    snprintf(want, sizeof want, "%s:3: links.l.port: out of range [1, 65535] (got 0)", path);
    EXPECT_ERR(rc, want);

    /* @include is relative to the including file, not to the cwd */
    f = fopen(path, "w");
    CHECK(f);
    fprintf(f, "states = ( { name = \"x\"; } );\n"
               "links = ( { name = \"l\"; type = \"tcp\"; } );\n"
               "@include \"sensors.conf\"\n");
    fclose(f);
    f = fopen(part, "w");
    CHECK(f);
    fprintf(f, "sensors = ( { name = \"s\"; link = \"l\"; address = 0;\n"
               "  sigma = 1; measures = { x = 1; }; reference = true; } );\n");
    fclose(f);
    rc = config_load(cfg, fkfd_schema(), path, err, sizeof err);
    if (rc)
        printf("    %s\n", err);
    CHECK(rc == 0 && cfg->n_sensors == 1);
    f = fopen(part, "w");
    CHECK(f);
    fprintf(f, "sensors = ( { name = \"s\"; link = \"l\"; address = 0;\n"
               "  sigma = 0; measures = { x = 1; }; reference = true; } );\n");
    fclose(f);
    EXPECT_ERR(config_load(cfg, fkfd_schema(), path, err, sizeof err),
               "sensors.conf:2: sensors.s.sigma: out of range [1e-12, 1e+12] (got 0)");
    unlink(part);
    unlink(path);
    rmdir(dir);
}

static void write_file(const char *path, const char *text)
{
    FILE *f = fopen(path, "w");
    if (f) {
        fputs(text, f);
        fclose(f);
    }
}

#define PLANT_HEAD                                                                                 \
    "states = ( { name = \"x\"; } );\n"                                                          \
    "links = ( { name = \"l\"; type = \"tcp\"; } );\n"
#define ONE_SENSOR                                                                                 \
    "sensors = ( { name = \"s\"; link = \"l\"; address = 0;\n"                                  \
    "  sigma = 1; measures = { x = 1; }; reference = true; } );\n"

/* @include is expanded by fkfd (cfg_source.c): libconfig exited the
 * process on "" or a folder, never found an absolute path and leaked on a
 * syntax error in an included file.  Each test in a fresh folder. */
static char inc_dir[64], inc_main[96], inc_part[96], inc_sub[96], inc_a[96], inc_b[96];

static int inc_begin(void)
{
    snprintf(inc_dir, sizeof inc_dir, "/tmp/test_config_inc.XXXXXX");
    if (!mkdtemp(inc_dir))
        return -1;
    snprintf(inc_main, sizeof inc_main, "%s/plant.conf", inc_dir);
    snprintf(inc_part, sizeof inc_part, "%s/part.conf", inc_dir);
    snprintf(inc_sub, sizeof inc_sub, "%s/sub", inc_dir);
    snprintf(inc_a, sizeof inc_a, "%s/sub/a.conf", inc_dir);
    snprintf(inc_b, sizeof inc_b, "%s/sub/b.conf", inc_dir);
    return mkdir(inc_sub, 0700);
}

static void inc_end(void)
{
    unlink(inc_a);
    unlink(inc_b);
    rmdir(inc_sub);
    unlink(inc_part);
    unlink(inc_main);
    rmdir(inc_dir);
}

static int inc_load(void)
{
    return config_load(cfg, fkfd_schema(), inc_main, err, sizeof err);
}

static void test_include_refusals(void)
{
    char want[256];
    CHECK(inc_begin() == 0);
    /* "" and a folder: an error naming the line, not an exit */
    write_file(inc_main, PLANT_HEAD "@include \"\"\n" ONE_SENSOR);
    snprintf(want, sizeof want, "%s:3: @include: empty file name", inc_main);
    EXPECT_ERR(inc_load(), want);
    write_file(inc_main, PLANT_HEAD "  @include \"sub\"\n" ONE_SENSOR);
    snprintf(want, sizeof want, "%s:3: @include: cannot read \"sub\": Is a directory", inc_main);
    EXPECT_ERR(inc_load(), want);
    write_file(inc_main, PLANT_HEAD "@include \"missing.conf\"\n" ONE_SENSOR);
    snprintf(want, sizeof want,
             "%s:3: @include: cannot read \"missing.conf\": No such file or directory",
             inc_main);
    EXPECT_ERR(inc_load(), want);
    /* a file that includes itself */
    write_file(inc_main, PLANT_HEAD "@include \"part.conf\"\n");
    write_file(inc_part, "# me again\n@include \"part.conf\"\n");
    EXPECT_ERR(inc_load(), "part.conf:2: @include: \"part.conf\": nested too deep (at most 10 "
                           "levels; does it include itself?)");
    /* a NUL byte, included or in the file itself */
    FILE *f = fopen(inc_part, "w");
    CHECK(f);
    fwrite("a = 1;\n\0b = 2;\n", 1, 16, f);
    fclose(f);
    EXPECT_ERR(inc_load(), "part.conf:2: (file): contains a NUL byte: not a configuration file");
    f = fopen(inc_main, "w");
    CHECK(f);
    fwrite("# x\n\0", 1, 5, f);
    fclose(f);
    snprintf(want, sizeof want, "%s:2: (file): contains a NUL byte: not a configuration file",
             inc_main);
    EXPECT_ERR(inc_load(), want);
    inc_end();
}

static void test_include_absolute(void)
{
    char text[512], want[256];
    CHECK(inc_begin() == 0);
    write_file(inc_part, ONE_SENSOR);
    snprintf(text, sizeof text, PLANT_HEAD "@include \"%s\"\n", inc_part);
    write_file(inc_main, text);
    int rc = inc_load();
    if (rc)
        printf("    %s\n", err);
    CHECK(rc == 0 && cfg->n_sensors == 1);
    /* the lines after it are the including file's own */
    snprintf(text, sizeof text, PLANT_HEAD "@include \"%s\"\nblock_period = 0;\n", inc_part);
    write_file(inc_main, text);
    snprintf(want, sizeof want, "%s:4: block_period: out of range [0.001, 3600] (got 0)",
             inc_main);
    EXPECT_ERR(inc_load(), want);
    inc_end();
}

/* its own file and line (and, under ASan, no leak) */
static void test_include_syntax_error(void)
{
    CHECK(inc_begin() == 0);
    write_file(inc_part, "sensors = (\n  { name = = \"s\"; } );\n");
    write_file(inc_main, PLANT_HEAD "@include \"part.conf\"\n");
    EXPECT_ERR(inc_load(), "part.conf:2: syntax error: syntax error");
    inc_end();
}

/* nested: relative to the including file's folder */
static void test_include_nested(void)
{
    CHECK(inc_begin() == 0);
    write_file(inc_main, PLANT_HEAD "@include \"sub/a.conf\"\n");
    write_file(inc_a, "@include \"b.conf\"\n");
    write_file(inc_b, "sensors = ( { name = \"s\"; link = \"l\"; address = 0;\n"
                      "  sigma = -1; measures = { x = 1; }; reference = true; } );\n");
    EXPECT_ERR(inc_load(), "b.conf:2: sensors.s.sigma: out of range [1e-12, 1e+12] (got -1)");
    inc_end();
}

/* @include in a comment or a string is text, not an include */
static void test_include_in_comment_or_string(void)
{
    char want[256];
    CHECK(inc_begin() == 0);
    write_file(inc_main, PLANT_HEAD "/*\n@include \"\"\n*/\n" ONE_SENSOR
                         "lcm = { url = \"udpm://239.255.76.67:7667?ttl=0\n@include \\\"x\\\"\"; "
                         "};\n");
    int rc = inc_load();
    snprintf(want, sizeof want, "%s:8: lcm.url:", inc_main);
    if (!(rc == 0 || strncmp(err, want, strlen(want)) == 0))
        printf("    %s\n", err);
    CHECK(rc == 0 || strncmp(err, want, strlen(want)) == 0);
    inc_end();
}

/* A unit goes as is into --check and the register map: libconfig turns
 * "\x1b" into an escape character, which is refused there. */
static void test_err_unit_control_characters(void)
{
    EXPECT_ERR(BASE(.state = "unit = \"m\\x1b[2J\";"),
               "t.conf:4: states.level.unit: control character 0x1b in \"m?[2J\"");
    EXPECT_ERR(BASE(.s2 = "unit = \"m\\n\";"),
               "t.conf:15: sensors.FT102.unit: control character 0x0a in \"m?\"");
    /* UTF-8 is not a control character */
    EXPECT_OK(BASE(.state = "unit = \"\xc2\xb0" "C\";"));
    CHECK(strcmp(cfg->states[0].unit, "\xc2\xb0" "C") == 0);
}

/* libconfig 1.5 takes a string left open as the rest of the file: the
 * keys after it vanish without an error (and its buffer leaked). */
static void test_err_unterminated_string_or_comment(void)
{
    /* a typo that libconfig parsed "fine", leaking (ASan finds it) */
    EXPECT_ERR(load("sensors = ( { link = \"l\";\n  namLT103\";\n  unit = \"m\"; } );\n"),
               "t.conf:3: (string): a string opened here is not closed by the end of the file");
    EXPECT_ERR(load("states = ( { name = \"x\"; } );\n"
                    "links = ( { name = \"l\"; type = \"tcp\"; } );\n"
                    "block_per\"iod = 0.1;\n"
                    "sensors = ( { name = s; } );\n"),
               "t.conf:3: (string): a string opened here is not closed by the end of the file");
    EXPECT_ERR(load("queue_size = 32;\nlcm = { url = \"udpm://239.255.76.67:7667; };\n"),
               "t.conf:2: (string): a string opened here is not closed by the end of the file");
    EXPECT_ERR(load("queue_size = 32;\n\n/* the plant\nstates = ();\n"),
               "t.conf:3: (comment): a /* comment opened here is not closed by the end of "
               "the file");
}

/* libconfig 1.5's parser leaked the string of a syntax error's token (a
 * SIGHUP with such a file lost memory each time; ASan finds it): fkfd
 * checks the grammar first, with libconfig's message and line. */
static void test_err_syntax_checked_first(void)
{
    EXPECT_ERR(load("queue_size = 32 \"x\";\n"), "t.conf:1: syntax error: syntax error");
    EXPECT_ERR(load("\nstates \"x\";\n"), "t.conf:2: syntax error: syntax error");
    EXPECT_ERR(load("lcm = { \"x\" };\n"), "t.conf:1: syntax error: syntax error");
    /* the line is where the offending token ends, as libconfig says */
    EXPECT_ERR(load("a = \"x\"\n\nb \"multi\nline\";\n"), "t.conf:4: syntax error: syntax error");
    EXPECT_ERR(load("a = [1, 2\n"), "t.conf:2: syntax error: syntax error");
    EXPECT_ERR(load("a = @;\n"), "t.conf:1: syntax error: syntax error");
    /* what is fine: no terminators, ':' for '=', strings next to each other,
     * the number forms, TRUE */
    EXPECT_ERR(load("a : \"x\" \"y\" b = ( 1, 2L, 0x1F, -.5, 1e3, TRUE, [], (), {} ), c = {}\n"),
               "t.conf:1: a: unknown key");
    /* nesting is bounded */
    char deep[1024];
    size_t o = (size_t)snprintf(deep, sizeof deep, "a = ");
    for (int i = 0; i < 300; i++)
        deep[o++] = '(';
    deep[o] = 0;
    EXPECT_ERR(load(deep), "t.conf:1: syntax error: nested too deep");
}

/* libconfig 1.5 wraps an int literal beyond 32 bits (4294967312 reads as
 * 16): refused, with the key it is given to. */
static void test_err_int_literal_wraps(void)
{
    EXPECT_ERR(load("queue_size = 4294967312;\n"),
               "t.conf:1: queue_size: 4294967312 does not fit in a 32-bit int: write "
               "4294967312L for a 64-bit one");
    EXPECT_ERR(load("\nlcm = { queue_blocks = -2147483649; };\n"),
               "t.conf:2: queue_blocks: -2147483649 does not fit in a 32-bit int: write "
               "-2147483649L for a 64-bit one");
    EXPECT_ERR(load("calibration = { window = 0x100000258; };\n"),
               "t.conf:1: window: 0x100000258 does not fit in a 32-bit int: write 0x100000258L "
               "for a 64-bit one");
    EXPECT_ERR(load("queue_size = 99999999999999999999L;\n"),
               "t.conf:1: queue_size: 99999999999999999999 does not fit in a 64-bit int");
    /* with L it is an int64, and the range check speaks */
    EXPECT_ERR(load("queue_size = 4294967312L;\n"),
               "t.conf:1: queue_size: out of range [16, 1048576] (got 4294967312)");
    /* names with digits, floats and strings are not ints */
    EXPECT_ERR(load("block_period = 1e99999999999;\n"),
               "t.conf:1: block_period: out of range [0.001, 3600] (got inf)");
}

/* Dots that are not a number ("..", "..." in code, as a mangled comment
 * leaves them) hung the source scan: it did not move past them (the fuzz
 * corpus' found_11_dots_hang).  The alarm turns a hang into a failure. */
static void test_err_dots_are_not_a_number(void)
{
    alarm(10);
    EXPECT_ERR(load("a = ...;\n"), "t.conf:1: syntax error: syntax error");
    EXPECT_ERR(load("\nstates = ( { ... }, { .. } );\n"), "t.conf:2: syntax error: syntax error");
    EXPECT_ERR(load("x = [ .e ];\n"), "t.conf:1: syntax error: syntax error");
    alarm(0);
}

/* A combination of states that the dynamics loses, with no process noise
 * on it, is predicted exactly: the core then refuses every block as not
 * positive definite (the fuzz corpus' found_8_zero_dynamics_row_no_noise). */
static void test_err_dynamics_predicts_exactly(void)
{
    EXPECT_ERR(BASE(.top = "dynamics = [0.0, 0.0, 0.0, 1.0];", .state = "process_noise = 0.0;"),
               "t.conf:2: dynamics: state level is predicted with no uncertainty (its row, with "
               "the rows before it, leaves nothing for it and its process_noise is 0): give "
               "states.level.process_noise > 0 or change the row");
    /* process noise on what the dynamics loses makes it a model: on the
     * state itself, or (equal rows) on the other one */
    EXPECT_OK(BASE(.top = "dynamics = [0.0, 0.0, 0.0, 1.0];", .state = "process_noise = 0.1;"));
    EXPECT_OK(BASE(.top = "dynamics = [1.0, 1.0, 1.0, 1.0];", .state = "process_noise = 0.0;"));
    EXPECT_OK(BASE(.top = "dynamics = [0.9, 0.1, 0.0, 1.0];", .state = "process_noise = 0.0;"));
}

/* A config_load with a NULL or zero-size error buffer still fails cleanly. */
static void test_err_no_buffer(void)
{
    CHECK(config_load_string(cfg, fkfd_schema(), "a = ;", "x", NULL, 0) == -1);
    CHECK(config_load_string(cfg, fkfd_schema(), "states = ();", "x", err, 0) == -1);
    CHECK(config_load(cfg, fkfd_schema(), "/nonexistent", NULL, 0) == -1);
}

/* ---- warnings ---------------------------------------------------------- */

static void test_warn_unobservable_bias(void)
{
    /* FT1 alone on flow: its bias and the flow cannot be told apart */
    EXPECT_OK(load("states = ( { name = \"level\"; }, { name = \"flow\"; } );\n"
                   "links = ( { name = \"l\"; type = \"tcp\"; } );\n"
                   "sensors = (\n"
                   "  { name = \"LT1\"; link = \"l\"; address = 0; sigma = 1;\n"
                   "    measures = { level = 1; }; reference = true; },\n"
                   "  { name = \"FT1\"; link = \"l\"; address = 2; sigma = 1;\n"
                   "    measures = { flow = 1; }; bias = 1; }\n"
                   ");\n"));
    CHECK(cfg->n_warnings == 1);
    CHECK(strcmp(cfg->warnings[0],
                 "t.conf:6: sensors: FT1.bias cannot be determined: it stays at its prior sigma "
                 "1") == 0);
    CHECK(cfg->obs_undetermined == 1);
}

static void test_warn_relative_only(void)
{
    /* two biased sensors, no reference: only their difference is known */
    EXPECT_OK(load("states = ( { name = \"x\"; } );\n"
                   "links = ( { name = \"l\"; type = \"tcp\"; } );\n"
                   "sensors = (\n"
                   "  { name = \"A\"; link = \"l\"; address = 0; sigma = 1;\n"
                   "    measures = { x = 1; }; bias = 1; },\n"
                   "  { name = \"B\"; link = \"l\"; address = 2; sigma = 1;\n"
                   "    measures = { x = 1; }; bias = 1; drift = 0.1; }\n"
                   ");\n"));
    /* the drift difference is seen: A has none, so B's drift is absolute */
    CHECK(cfg->n_warnings == 1);
    CHECK(strcmp(cfg->warnings[0],
                 "t.conf:4: sensors: A.bias and B.bias: only their difference can be "
                 "determined; their common offset stays at its prior") == 0);
    CHECK(!has_warning("B.drift"));
}

static void test_warn_none_through_dynamics(void)
{
    /* y follows x (a first-order lag), x is referenced: Y's bias is
     * determined through the dynamics (the check without them warned) */
    EXPECT_OK(load("states = ( { name = \"x\"; }, { name = \"y\"; } );\n"
                   "dynamics = [1.0, 0.0, 0.1, 0.9];\n"
                   "links = ( { name = \"l\"; type = \"tcp\"; } );\n"
                   "sensors = (\n"
                   "  { name = \"X\"; link = \"l\"; address = 0; sigma = 1;\n"
                   "    measures = { x = 1; }; reference = true; },\n"
                   "  { name = \"Y\"; link = \"l\"; address = 2; sigma = 1;\n"
                   "    measures = { y = 1; }; bias = 1; }\n"
                   ");\n"));
    for (uint32_t i = 0; i < cfg->n_warnings; i++)
        printf("    warning: %s\n", cfg->warnings[i]);
    CHECK(cfg->n_warnings == 0 && cfg->obs_undetermined == 0);
}

static void test_warn_none_when_observable(void)
{
    /* bias, drift and gain against a reference; a bias on a combination
     * of states that references pin down, with coefficients of very
     * different size (one tolerance must fit them all) */
    EXPECT_OK(load("states = ( { name = \"a\"; }, { name = \"b\"; } );\n"
                   "links = ( { name = \"l\"; type = \"tcp\"; } );\n"
                   "sensors = (\n"
                   "  { name = \"RA\"; link = \"l\"; address = 0; sigma = 1;\n"
                   "    measures = { a = 1; }; reference = true; },\n"
                   "  { name = \"RB\"; link = \"l\"; address = 2; sigma = 1;\n"
                   "    measures = { b = 1e-3; }; reference = true; },\n"
                   "  { name = \"S\"; link = \"l\"; address = 4; sigma = 1;\n"
                   "    measures = { a = 1; }; bias = 1; drift = 1; gain = 1; },\n"
                   "  { name = \"D\"; link = \"l\"; address = 6; sigma = 1;\n"
                   "    measures = { a = 1000; b = -1; }; bias = 1; }\n"
                   ");\n"));
    for (uint32_t i = 0; i < cfg->n_warnings; i++)
        printf("    warning: %s\n", cfg->warnings[i]);
    CHECK(cfg->n_warnings == 0);
}

static void test_warn_unmeasured_state(void)
{
    EXPECT_OK(load("states = ( { name = \"a\"; },\n"
                   "           { name = \"b\"; } );\n"
                   "links = ( { name = \"l\"; type = \"tcp\"; } );\n"
                   "sensors = ( { name = \"RA\"; link = \"l\"; address = 0; sigma = 1;\n"
                   "    measures = { a = 1; }; reference = true; } );\n"));
    CHECK(cfg->n_warnings == 1);
    CHECK(strcmp(cfg->warnings[0],
                 "t.conf:2: states.b: no sensor measures it: only its forecast will be served") ==
          0);
}

/* n sensors, each with a bias, all on one state; with_ref adds a reference */
static char *many_sensors(int n, int n_states, int with_ref)
{
    char *text = malloc((size_t)n * 160 + (size_t)n_states * 40 + 512);
    if (!text)
        return NULL;
    size_t o = (size_t)sprintf(text, "states = (");
    for (int k = 0; k < n_states; k++)
        o += (size_t)sprintf(text + o, "%s{ name = \"x%d\"; }", k ? ", " : "", k);
    o += (size_t)sprintf(text + o, ");\nlinks = ( { name = \"l\"; type = \"tcp\"; } );\n"
                                   "sensors = (\n");
    if (with_ref)
        o += (size_t)sprintf(text + o, "{ name = \"R\"; link = \"l\"; address = 0; sigma = 1; "
                                       "measures = { x0 = 1; }; reference = true; },\n");
    for (int i = 0; i < n; i++)
        o += (size_t)sprintf(text + o,
                             "%s{ name = \"S%d\"; link = \"l\"; address = %d; sigma = 1; "
                             "measures = { x%d = 1; }; bias = 1; }\n",
                             i ? "," : "", i, 2 + 2 * i, i % n_states);
    sprintf(text + o, ");\n");
    return text;
}

static void test_warn_limits(void)
{
    /* 1000 sensors with a reference: checked (a group per sensor), all
     * observable */
    char *text = many_sensors(1000, 1, 1);
    CHECK(text);
    int rc = load(text);
    free(text);
    EXPECT_OK(rc);
    CHECK(cfg->n_cal == 1000 && cfg->n_warnings == 0 && cfg->obs_undetermined == 0);
    /* 20 unobservable biases: 15 shown, the last slot counts the rest */
    text = many_sensors(20, 20, 0);
    CHECK(text);
    rc = load(text);
    free(text);
    EXPECT_OK(rc);
    CHECK(cfg->n_warnings == 16 && cfg->obs_undetermined == 20);
    CHECK(strstr(cfg->warnings[0], "sensors: S0.bias cannot be determined"));
    CHECK(strstr(cfg->warnings[14], "sensors: S14.bias cannot be determined"));
    CHECK(strcmp(cfg->warnings[15], "t.conf: 5 more warnings not shown") == 0);
}

/* ---- the key table against conf/fkfd.conf ------------------------------ */

#define MAX_KEYS 256
typedef char keyname[96];

static int add_key(keyname *keys, int n, const char *k)
{
    for (int i = 0; i < n; i++)
        if (strcmp(keys[i], k) == 0)
            return n;
    if (n < MAX_KEYS) {
        size_t l = strlen(k) < sizeof keys[0] ? strlen(k) : sizeof keys[0] - 1;
        memcpy(keys[n], k, l);
        keys[n++][l] = 0;
    }
    return n;
}

/* Every setting of a libconfig text, as config_print_keys() names it:
 * "calibration.window", "states[].name", "sensors[].measures.<state>".
 * A small scanner: comments, strings, names followed by = or :, and the
 * nesting of { } (group), ( ) (list, "[]") and [ ] (array, skipped). */
static int conf_keys(const char *p, keyname *keys)
{
    char stack[16][64], pending[64] = "", path[256], word[64];
    int depth = 0, n = 0;
    while (*p) {
        if (*p == '#' || (p[0] == '/' && p[1] == '/')) {
            while (*p && *p != '\n')
                p++;
        } else if (p[0] == '/' && p[1] == '*') {
            const char *e = strstr(p + 2, "*/");
            p = e ? e + 2 : p + strlen(p);
        } else if (*p == '"') {
            for (p++; *p && *p != '"'; p++)
                if (*p == '\\' && p[1])
                    p++;
            if (*p)
                p++;
        } else if (isalpha((unsigned char)*p)) {
            size_t l = 0;
            while ((isalnum((unsigned char)*p) || *p == '_' || *p == '-') && l + 1 < sizeof word)
                word[l++] = *p++;
            word[l] = 0;
            const char *q = p;
            while (*q == ' ' || *q == '\t' || *q == '\n')
                q++;
            if (*q == '=' || *q == ':') {
                path[0] = 0;
                for (int i = 0; i < depth; i++)
                    if (stack[i][0])
                        strcat(strcat(path, stack[i]), ".");
                if (strcmp(path, "sensors[].measures.") == 0)
                    snprintf(word, sizeof word, "<state>");
                strcat(path, word);
                n = add_key(keys, n, path);
                snprintf(pending, sizeof pending, "%s", word);
                p = q + 1;
            }
        } else {
            if (*p == '{' && depth < 16)
                snprintf(stack[depth++], sizeof stack[0], "%s", pending);
            else if (*p == '(' && depth < 16)
                snprintf(stack[depth++], sizeof stack[0], "%s[]", pending);
            else if (*p == '[')
                while (*p && *p != ']')
                    p++;
            else if ((*p == '}' || *p == ')') && depth > 0)
                depth--;
            if (!isspace((unsigned char)*p))
                pending[0] = 0;
            if (*p)
                p++;
        }
    }
    return n;
}

static char *slurp(const char *path)
{
    FILE *f = fopen(path, "r");
    if (!f)
        return NULL;
    char *buf = malloc(1 << 20);
    size_t n = buf ? fread(buf, 1, (1 << 20) - 1, f) : 0;
    fclose(f);
    if (buf)
        buf[n] = 0;
    return buf;
}

static void test_print_keys_matches_fkfd_conf(void)
{
    static keyname file_keys[MAX_KEYS], table_keys[MAX_KEYS];
    char *conf = slurp("conf/fkfd.conf");
    CHECK(conf);
    int nf = conf_keys(conf, file_keys);
    free(conf);
    CHECK(nf > 50);

    char *out = NULL;
    size_t len = 0;
    FILE *f = open_memstream(&out, &len);
    CHECK(f);
    config_print_keys(f, fkfd_schema());
    fclose(f);
    int nt = 0;
    for (char *line = strtok(out, "\n"); line; line = strtok(NULL, "\n")) {
        char first[96];
        if (line[0] == '#' || sscanf(line, "%95s", first) != 1)
            continue;
        nt = add_key(table_keys, nt, first);
    }
    free(out);

    int missing = 0;
    for (int i = 0; i < nf; i++)
        if (add_key(table_keys, nt, file_keys[i]) != nt) {
            printf("    conf/fkfd.conf sets %s, which the key table lacks\n", file_keys[i]);
            missing++;
        }
    for (int i = 0; i < nt; i++)
        if (add_key(file_keys, nf, table_keys[i]) != nf) {
            printf("    the key table has %s, which conf/fkfd.conf does not document\n",
                   table_keys[i]);
            missing++;
        }
    CHECK(missing == 0);
    CHECK(nt == nf);
}

static void test_print_keys_columns(void)
{
    char *out = NULL;
    size_t len = 0;
    FILE *f = open_memstream(&out, &len);
    CHECK(f);
    config_print_keys(f, fkfd_schema());
    fclose(f);
    /* type, default and range of a few keys, as the parser applies them */
    CHECK(strstr(out, "\nlinks[].port ") && strstr(out, "502") && strstr(out, "[1, 65535]"));
    const char *g = strstr(out, "\ngrace ");
    CHECK(g && strstr(g, "0.25*block_period") && strstr(g, "[0, block_period)"));
    const char *fg = strstr(out, "\ncalibration.forgetting ");
    CHECK(fg && strstr(fg, " 1 ") && strstr(fg, "(0, 1]"));
    const char *s = strstr(out, "\nsensors[].sigma ");
    CHECK(s && strstr(s, "(required)") && strstr(s, "> 0"));
    free(out);
}

int main(void)
{
    cfg = malloc(sizeof *cfg);
    if (!cfg)
        return 1;
    UNIT_RUN(test_base_loads_clean);
    UNIT_RUN(test_defaults);
    UNIT_RUN(test_derived_defaults);
    UNIT_RUN(test_number_types);
    UNIT_RUN(test_fkfd_conf_loads);
    UNIT_RUN(test_template_refused);
    UNIT_RUN(test_demo_conf);
    UNIT_RUN(test_h_and_columns);
    UNIT_RUN(test_dynamics_default_and_list);
    UNIT_RUN(test_sensor_fields);
    UNIT_RUN(test_names_and_counts);
    UNIT_RUN(test_err_unknown_keys);
    UNIT_RUN(test_err_link_type_keys);
    UNIT_RUN(test_err_types);
    UNIT_RUN(test_err_ranges);
    UNIT_RUN(test_lcm_keys);
    UNIT_RUN(test_err_choices);
    UNIT_RUN(test_err_missing);
    UNIT_RUN(test_err_names);
    UNIT_RUN(test_err_duplicates);
    UNIT_RUN(test_err_references);
    UNIT_RUN(test_err_calibration_terms);
    UNIT_RUN(test_common_parsed);
    UNIT_RUN(test_err_common);
    UNIT_RUN(test_err_common_member_line);
    UNIT_RUN(test_warn_common);
    UNIT_RUN(test_walk_terms);
    UNIT_RUN(test_err_overlap);
    UNIT_RUN(test_err_lists_and_arrays);
    UNIT_RUN(test_err_syntax_and_files);
    UNIT_RUN(test_include_refusals);
    UNIT_RUN(test_include_absolute);
    UNIT_RUN(test_include_syntax_error);
    UNIT_RUN(test_include_nested);
    UNIT_RUN(test_include_in_comment_or_string);
    UNIT_RUN(test_err_int_literal_wraps);
    UNIT_RUN(test_err_dots_are_not_a_number);
    UNIT_RUN(test_err_dynamics_predicts_exactly);
    UNIT_RUN(test_err_unit_control_characters);
    UNIT_RUN(test_err_unterminated_string_or_comment);
    UNIT_RUN(test_err_syntax_checked_first);
    UNIT_RUN(test_err_no_buffer);
    UNIT_RUN(test_warn_unobservable_bias);
    UNIT_RUN(test_warn_relative_only);
    UNIT_RUN(test_warn_none_when_observable);
    UNIT_RUN(test_warn_none_through_dynamics);
    UNIT_RUN(test_warn_unmeasured_state);
    UNIT_RUN(test_warn_limits);
    UNIT_RUN(test_print_keys_matches_fkfd_conf);
    UNIT_RUN(test_print_keys_columns);
    free(cfg);
    return unit_summary("test_config");
}
