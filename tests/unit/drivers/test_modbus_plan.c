/*
 * test_modbus_plan.c - request coalescing and register decoding of the
 * Modbus driver, against plans and register words worked out by hand.
 */
#include "unit.h"

#include "modbus/modbus_poll.h"
#include "testplant.h"
#include "words.h"

#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdlib.h>
#include <string.h>

/* The plant of a case, written out as configuration text and read by the
 * real parser (testplant.h): one state, n_links tcp links link0, link1,
 * ... with one max_gap, and the sensors added in order (s0, s1, ...: a
 * sensor's number is its index in the configuration, the item's sensor). */
#define PLAN_MAX_SENSORS 200
typedef struct plan_sensor {
    uint32_t link;
    uint8_t unit, fc;
    uint16_t addr;
    enum mb_reg_type type;
} plan_sensor;

static struct {
    uint32_t n_links, max_gap, n;
    plan_sensor s[PLAN_MAX_SENSORS];
} plant;

static void new_plant(uint32_t n_links, uint32_t max_gap)
{
    plant.n_links = n_links;
    plant.max_gap = max_gap;
    plant.n = 0;
}

static uint32_t add_sensor(uint32_t link, uint8_t unit, uint8_t fc, uint16_t addr,
                           enum mb_reg_type type)
{
    if (plant.n == PLAN_MAX_SENSORS) abort(); /* the test's own bug, not input */
    plant.s[plant.n] = (plan_sensor){link, unit, fc, addr, type};
    return plant.n++;
}

/* The plant as parsed; NULL (and the parser's message printed) if the
 * text does not load. */
static fkfd_config *load_plant(void)
{
    tp_begin();
    tp_put("states = ( { name = \"x\"; } );\nlinks = (\n");
    for (uint32_t i = 0; i < plant.n_links; i++)
        tp_put("  { name = \"link%u\"; type = \"tcp\"; host = \"127.0.0.1\"; port = 1502;\n"
               "    unit_id = 1; poll_period = 0.1; timeout = 0.5; reconnect_max = 2.0;\n"
               "    max_gap = %u; }%s\n",
               (unsigned)i, (unsigned)plant.max_gap, i + 1 < plant.n_links ? "," : "");
    tp_put(");\nsensors = (\n");
    for (uint32_t i = 0; i < plant.n; i++) {
        const plan_sensor *s = &plant.s[i];
        tp_put("  { name = \"s%u\"; link = \"link%u\"; unit_id = %u; function = %u; address = %u;\n"
               "    type = \"%s\"; word_order = \"ABCD\"; scale = 1.0; offset = 0.0; sigma = 1.0;\n"
               "    measures = { x = 1.0; }; reference = true; }%s\n",
               (unsigned)i, (unsigned)s->link, (unsigned)s->unit, (unsigned)s->fc,
               (unsigned)s->addr, mb_reg_type_name(s->type), i + 1 < plant.n ? "," : "");
    }
    tp_put(");\n");
    return tp_end();
}

/* The plan of one link, from the link's own sensors as the driver gets
 * them (bus_link_sensors, as the daemon and tp_link_init do). */
static int plan_link(mb_plan *p, const fkfd_config *c, uint32_t link, char *err,
                     size_t err_size)
{
    static const cfg_sensor *mine[CFG_MAX_SENSORS];
    uint32_t n = bus_link_sensors(c, link, mine);
    return mb_plan_build(p, &c->links[link], mine, n, err, err_size);
}

/* the request in plan p that carries sensor i, or NULL */
static const mb_request *request_of(const mb_plan *p, uint32_t sensor, uint16_t *offset)
{
    for (uint32_t r = 0; r < p->n_requests; r++)
        for (uint32_t k = 0; k < p->requests[r].n_items; k++) {
            const mb_item *it = &p->items[p->requests[r].first + k];
            if (it->sensor == sensor) {
                if (offset) *offset = it->offset;
                return &p->requests[r];
            }
        }
    return NULL;
}

static void test_plan_gaps(void)
{
    /* max_gap 2: 10,11 | gap 2 | 14 -> one read 10..14; 18 is 3 past 15 */
    new_plant(1, 2);
    uint32_t a = add_sensor(0, 1, 3, 14, MB_UINT16);
    uint32_t b = add_sensor(0, 1, 3, 10, MB_UINT16);
    uint32_t d = add_sensor(0, 1, 3, 18, MB_UINT16);
    uint32_t e = add_sensor(0, 1, 3, 11, MB_INT16);
    fkfd_config *c = load_plant();
    CHECK(c);
    mb_plan p;
    char err[128];
    CHECK(plan_link(&p, c, 0, err, sizeof err) == 0);
    CHECK(p.n_requests == 2 && p.n_items == 4);
    CHECK(p.requests[0].address == 10 && p.requests[0].count == 5);
    CHECK(p.requests[0].n_items == 3);
    CHECK(p.requests[1].address == 18 && p.requests[1].count == 1);
    uint16_t off;
    CHECK(request_of(&p, b, &off) == &p.requests[0] && off == 0);
    CHECK(request_of(&p, e, &off) == &p.requests[0] && off == 1);
    CHECK(request_of(&p, a, &off) == &p.requests[0] && off == 4);
    CHECK(request_of(&p, d, &off) == &p.requests[1] && off == 0);
    mb_plan_free(&p);

    /* max_gap 0: only touching registers merge */
    plant.max_gap = 0;
    CHECK((c = load_plant()));
    CHECK(mb_link_of(&c->links[0])->max_gap == 0);
    CHECK(plan_link(&p, c, 0, err, sizeof err) == 0);
    CHECK(p.n_requests == 3);
    CHECK(p.requests[0].address == 10 && p.requests[0].count == 2);
    mb_plan_free(&p);

    /* a gap of exactly max_gap merges, one more does not */
    plant.max_gap = 3;
    CHECK((c = load_plant()));
    CHECK(plan_link(&p, c, 0, err, sizeof err) == 0);
    CHECK(p.n_requests == 1 && p.requests[0].address == 10 && p.requests[0].count == 9);
    mb_plan_free(&p);
}

static void test_plan_125_limit(void)
{
    /* float32 every 2 registers from 0: 62 fit in 124, the 63rd (124,125)
     * would make 126 */
    new_plant(1, 10);
    for (uint16_t a = 0; a < 200; a += 2) add_sensor(0, 1, 4, a, MB_FLOAT32);
    fkfd_config *c = load_plant();
    CHECK(c);
    mb_plan p;
    char err[128];
    CHECK(plan_link(&p, c, 0, err, sizeof err) == 0);
    CHECK(p.n_requests == 2);
    CHECK(p.requests[0].address == 0 && p.requests[0].count == 124);
    CHECK(p.requests[0].n_items == 62);
    CHECK(p.requests[1].address == 124 && p.requests[1].count == 76);
    CHECK(p.requests[1].n_items == 38);
    for (uint32_t r = 0; r < p.n_requests; r++) CHECK(p.requests[r].count <= MB_MAX_READ);
    mb_plan_free(&p);

    /* uint16 at 0..124 is exactly 125; 125 starts a new read */
    new_plant(1, 0);
    for (uint16_t a = 0; a < 126; a++) add_sensor(0, 1, 3, a, MB_UINT16);
    CHECK((c = load_plant()));
    CHECK(plan_link(&p, c, 0, err, sizeof err) == 0);
    CHECK(p.n_requests == 2 && p.requests[0].count == 125 && p.requests[1].address == 125);
    mb_plan_free(&p);

    /* a big gap allowed by max_gap still obeys 125: the largest the key
     * allows (124) ... */
    new_plant(1, 124);
    add_sensor(0, 1, 3, 0, MB_UINT16);
    add_sensor(0, 1, 3, 124, MB_UINT16);
    add_sensor(0, 1, 3, 125, MB_UINT16);
    CHECK((c = load_plant()));
    CHECK(plan_link(&p, c, 0, err, sizeof err) == 0);
    CHECK(p.n_requests == 2 && p.requests[0].count == 125 && p.requests[1].address == 125);
    mb_plan_free(&p);
    /* ... and, edited after the parse (which refuses it), a max_gap of
     * 1000 */
    mb_link_edit(&c->links[0])->max_gap = 1000;
    CHECK(plan_link(&p, c, 0, err, sizeof err) == 0);
    CHECK(p.n_requests == 2 && p.requests[0].count == 125 && p.requests[1].address == 125);
    mb_plan_free(&p);
}

static void test_plan_units_functions_apart(void)
{
    new_plant(1, 10);
    uint32_t h1 = add_sensor(0, 1, 3, 100, MB_UINT16);
    uint32_t i1 = add_sensor(0, 1, 4, 101, MB_UINT16);
    uint32_t h2 = add_sensor(0, 2, 3, 102, MB_UINT16);
    uint32_t h1b = add_sensor(0, 1, 3, 103, MB_UINT16);
    fkfd_config *c = load_plant();
    CHECK(c);
    mb_plan p;
    char err[128];
    CHECK(plan_link(&p, c, 0, err, sizeof err) == 0);
    CHECK(p.n_requests == 3);
    const mb_request *r = request_of(&p, h1, NULL);
    CHECK(r && r->unit_id == 1 && r->function == 3 && r->address == 100 && r->count == 4);
    CHECK(request_of(&p, h1b, NULL) == r);
    r = request_of(&p, i1, NULL);
    CHECK(r && r->unit_id == 1 && r->function == 4 && r->address == 101 && r->count == 1);
    r = request_of(&p, h2, NULL);
    CHECK(r && r->unit_id == 2 && r->function == 3 && r->address == 102 && r->count == 1);
    mb_plan_free(&p);
}

static void test_plan_32bit_and_overlap(void)
{
    /* a float32 at 10 covers 10,11; a uint16 at 12 touches it; an int32 at
     * 11 overlaps it (two views of one register are allowed) */
    new_plant(1, 0);
    uint32_t f = add_sensor(0, 1, 3, 10, MB_FLOAT32);
    uint32_t u = add_sensor(0, 1, 3, 12, MB_UINT16);
    uint32_t i = add_sensor(0, 1, 3, 30, MB_INT32); /* moved to 11 below */
    uint32_t far = add_sensor(0, 1, 3, 14, MB_UINT32);
    fkfd_config *c = load_plant();
    CHECK(c);
    /* Edited after the parse: the configuration refuses two sensors on
     * one register (modbus_bus.c's overlap check), but the plan is built
     * for whatever sensors it is given and must keep overlapping ones in
     * one read. */
    mb_sensor_edit(&c->sensors[i])->address = 11;
    mb_plan p;
    char err[128];
    uint16_t off;
    CHECK(plan_link(&p, c, 0, err, sizeof err) == 0);
    CHECK(p.n_requests == 2);
    CHECK(p.requests[0].address == 10 && p.requests[0].count == 3);
    CHECK(request_of(&p, f, &off) == &p.requests[0] && off == 0);
    CHECK(request_of(&p, i, &off) == &p.requests[0] && off == 1);
    CHECK(request_of(&p, u, &off) == &p.requests[0] && off == 2);
    CHECK(request_of(&p, far, &off) == &p.requests[1] && off == 0);
    CHECK(p.requests[1].address == 14 && p.requests[1].count == 2);
    mb_plan_free(&p);

    /* a 32-bit value at 65534 ends at 65535: allowed; at 65535 it is not */
    new_plant(1, 0);
    add_sensor(0, 1, 3, 65534, MB_FLOAT32);
    CHECK((c = load_plant()));
    CHECK(plan_link(&p, c, 0, err, sizeof err) == 0);
    CHECK(p.n_requests == 1 && p.requests[0].count == 2);
    mb_plan_free(&p);
    uint32_t last = add_sensor(0, 1, 3, 0, MB_UINT32); /* moved to 65535 below */
    CHECK((c = load_plant()));
    /* Edited after the parse, which refuses registers past 65535: the
     * plan checks them again. */
    mb_sensor_edit(&c->sensors[last])->address = 65535;
    CHECK(plan_link(&p, c, 0, err, sizeof err) == -1);
    CHECK(strstr(err, "s1") != NULL);
    CHECK(p.requests == NULL && p.n_requests == 0);
}

static void test_plan_other_links_and_errors(void)
{
    new_plant(3, 10);
    add_sensor(1, 1, 3, 0, MB_UINT16);
    uint32_t mine = add_sensor(0, 1, 3, 5, MB_UINT16);
    add_sensor(2, 1, 3, 6, MB_UINT16);
    fkfd_config *c = load_plant();
    CHECK(c);
    CHECK(tp_bus(c, 0) == &bus_modbus);
    mb_plan p;
    char err[128];
    CHECK(plan_link(&p, c, 0, err, sizeof err) == 0);
    /* the item names the sensor by its index in the configuration, not by
     * its place among the link's sensors */
    CHECK(p.n_requests == 1 && p.n_items == 1 && p.items[0].sensor == mine);
    CHECK(p.requests[0].address == 5);
    mb_plan_free(&p);

    /* a link with no sensors plans nothing, and that is not an error */
    plant.s[mine].link = 1;
    CHECK((c = load_plant()));
    CHECK(plan_link(&p, c, 0, err, sizeof err) == 0);
    CHECK(p.n_requests == 0 && p.n_items == 0);
    mb_plan_free(&p);

    /* a link that does not exist has no driver instance */
    fkfd_sink sink = {0};
    CHECK(tp_bus(c, 3) == NULL);
    CHECK(tp_link_init(c, 3, sink, err, sizeof err) == NULL);
    /* Edited after the parse, which accepts only functions 3 and 4 and
     * the register types by name: the plan checks them again. */
    mb_sensor_edit(&c->sensors[mine])->function = 6;
    CHECK(plan_link(&p, c, 1, err, sizeof err) == -1);
    CHECK(strstr(err, "function 6") != NULL);
    mb_sensor_edit(&c->sensors[mine])->function = 3;
    mb_sensor_edit(&c->sensors[mine])->type = (enum mb_reg_type)42;
    CHECK(plan_link(&p, c, 1, err, sizeof err) == -1);
}

static double dec(const uint16_t *r, enum mb_reg_type t, enum word_order o, double scale,
                  double offset)
{
    mbd_format f = {.type = t, .order = o, .scale = scale, .offset = offset};
    return mbd_decode(r, &f);
}

static void test_decode_16bit(void)
{
    uint16_t r[1] = {0xFFFE};
    CHECK(dec(r, MB_UINT16, WORD_ABCD, 1, 0) == 65534);
    CHECK(dec(r, MB_INT16, WORD_ABCD, 1, 0) == -2);
    /* word order means nothing to one register */
    CHECK(dec(r, MB_INT16, WORD_DCBA, 1, 0) == -2);
    r[0] = 0x8000;
    CHECK(dec(r, MB_INT16, WORD_ABCD, 1, 0) == -32768);
    r[0] = 0x7FFF;
    CHECK(dec(r, MB_INT16, WORD_ABCD, 1, 0) == 32767);
    /* engineering = raw * scale + offset: -2 * 0.1 + 20 */
    r[0] = 0xFFFE;
    CHECK_CLOSE(dec(r, MB_INT16, WORD_ABCD, 0.1, 20), 19.8, 1e-12);
    r[0] = 1234;
    CHECK_CLOSE(dec(r, MB_UINT16, WORD_ABCD, 0.01, -5), 7.34, 1e-12);
    CHECK(mbd_reg_count(MB_UINT16) == 1 && mbd_reg_count(MB_INT16) == 1);
}

static void test_decode_32bit_orders(void)
{
    /* 0x11223344 = 287454020; as int32 0xFFFFFFFE = -2 */
    uint16_t abcd[2] = {0x1122, 0x3344}, cdab[2] = {0x3344, 0x1122};
    uint16_t badc[2] = {0x2211, 0x4433}, dcba[2] = {0x4433, 0x2211};
    CHECK(dec(abcd, MB_UINT32, WORD_ABCD, 1, 0) == 287454020.0);
    CHECK(dec(cdab, MB_UINT32, WORD_CDAB, 1, 0) == 287454020.0);
    CHECK(dec(badc, MB_UINT32, WORD_BADC, 1, 0) == 287454020.0);
    CHECK(dec(dcba, MB_UINT32, WORD_DCBA, 1, 0) == 287454020.0);
    /* read in the wrong order it is another number */
    CHECK(dec(abcd, MB_UINT32, WORD_CDAB, 1, 0) == (double)0x33441122u);

    uint16_t m2_abcd[2] = {0xFFFF, 0xFFFE}, m2_cdab[2] = {0xFFFE, 0xFFFF};
    uint16_t m2_badc[2] = {0xFFFF, 0xFEFF}, m2_dcba[2] = {0xFEFF, 0xFFFF};
    CHECK(dec(m2_abcd, MB_INT32, WORD_ABCD, 1, 0) == -2);
    CHECK(dec(m2_cdab, MB_INT32, WORD_CDAB, 1, 0) == -2);
    CHECK(dec(m2_badc, MB_INT32, WORD_BADC, 1, 0) == -2);
    CHECK(dec(m2_dcba, MB_INT32, WORD_DCBA, 1, 0) == -2);
    CHECK(dec(m2_abcd, MB_UINT32, WORD_ABCD, 1, 0) == 4294967294.0);
    CHECK_CLOSE(dec(m2_abcd, MB_INT32, WORD_ABCD, 0.5, 1), 0.0, 1e-15);

    /* -2.5f = 0xC0200000: A=C0 B=20 C=00 D=00 */
    uint16_t f_abcd[2] = {0xC020, 0x0000}, f_cdab[2] = {0x0000, 0xC020};
    uint16_t f_badc[2] = {0x20C0, 0x0000}, f_dcba[2] = {0x0000, 0x20C0};
    CHECK(dec(f_abcd, MB_FLOAT32, WORD_ABCD, 1, 0) == -2.5);
    CHECK(dec(f_cdab, MB_FLOAT32, WORD_CDAB, 1, 0) == -2.5);
    CHECK(dec(f_badc, MB_FLOAT32, WORD_BADC, 1, 0) == -2.5);
    CHECK(dec(f_dcba, MB_FLOAT32, WORD_DCBA, 1, 0) == -2.5);
    CHECK(dec(f_abcd, MB_FLOAT32, WORD_ABCD, 2, 10) == 5.0);
    /* 123.456f = 0x42F6E979 */
    uint16_t g[2] = {0xE979, 0x42F6};
    CHECK(dec(g, MB_FLOAT32, WORD_CDAB, 1, 0) == (double)123.456f);
    CHECK(mbd_reg_count(MB_FLOAT32) == 2 && mbd_reg_count(MB_INT32) == 2);
}

static void test_decode_nan_passes(void)
{
    /* a device's NaN or infinity is delivered, not filtered, here */
    uint16_t nan_r[2] = {0x7FC0, 0x0000}, inf_r[2] = {0xFF80, 0x0000};
    CHECK(isnan(dec(nan_r, MB_FLOAT32, WORD_ABCD, 1, 0)));
    CHECK(isnan(dec(nan_r, MB_FLOAT32, WORD_ABCD, 2, 5)));
    double v = dec(inf_r, MB_FLOAT32, WORD_ABCD, 1, 0);
    CHECK(isinf(v) && v < 0);
}

static void test_encode_round_trip(void)
{
    uint16_t r[2];
    mbd_format f = {.type = MB_INT16, .order = WORD_ABCD, .scale = 0.1, .offset = 0};
    CHECK(mbd_encode(r, &f, -12.34) == 0);
    CHECK(r[0] == (uint16_t)(int16_t)-123);
    CHECK_CLOSE(mbd_decode(r, &f), -12.3, 1e-12);
    /* clamped to the type's range */
    CHECK(mbd_encode(r, &f, 1e9) == -1 && r[0] == 0x7FFF);
    CHECK(mbd_encode(r, &f, -1e9) == -1 && r[0] == 0x8000);
    CHECK(mbd_encode(r, &f, NAN) == -1 && r[0] == 0x7FFF);
    f.type = MB_UINT16;
    CHECK(mbd_encode(r, &f, -1) == -1 && r[0] == 0);

    for (int o = WORD_ABCD; o <= WORD_DCBA; o++) {
        f = (mbd_format){.type = MB_INT32, .order = (enum word_order)o, .scale = 0.001,
                         .offset = 100};
        CHECK(mbd_encode(r, &f, 42.5) == 0);
        CHECK_CLOSE(mbd_decode(r, &f), 42.5, 1e-12);
        f.type = MB_UINT32;
        CHECK(mbd_encode(r, &f, 4e6) == 0);
        CHECK_CLOSE(mbd_decode(r, &f), 4e6, 1e-12);
        f.type = MB_FLOAT32;
        f.scale = 1;
        f.offset = 0;
        CHECK(mbd_encode(r, &f, -2.5) == 0);
        uint16_t want[2];
        words_put_f32(want, -2.5f, (enum word_order)o);
        CHECK(r[0] == want[0] && r[1] == want[1]);
        CHECK(mbd_encode(r, &f, NAN) == 0 && isnan(mbd_decode(r, &f)));
        CHECK(mbd_encode(r, &f, 1e300) == -1 && isinf(mbd_decode(r, &f)));
    }
}

static void test_classify(void)
{
    CHECK(mb_classify(ETIMEDOUT) == MB_ERR_TIMEOUT);
    CHECK(mb_classify(EMBXILADD) == MB_ERR_EXCEPTION);
    CHECK(mb_classify(EMBXILFUN) == MB_ERR_EXCEPTION);
    CHECK(mb_classify(EMBXGTAR) == MB_ERR_EXCEPTION);
    CHECK(mb_classify(EMBBADCRC) == MB_ERR_BAD_DATA);
    CHECK(mb_classify(EMBBADDATA) == MB_ERR_BAD_DATA);
    CHECK(mb_classify(EMBBADSLAVE) == MB_ERR_BAD_DATA);
    CHECK(mb_classify(EMBBADEXC) == MB_ERR_BAD_DATA);
    CHECK(mb_classify(ECONNRESET) == MB_ERR_CONNECTION);
    CHECK(mb_classify(EPIPE) == MB_ERR_CONNECTION);
    CHECK(mb_classify(EBADF) == MB_ERR_CONNECTION);
    CHECK(mb_classify(ECONNREFUSED) == MB_ERR_CONNECTION);
}

int main(void)
{
    UNIT_RUN(test_plan_gaps);
    UNIT_RUN(test_plan_125_limit);
    UNIT_RUN(test_plan_units_functions_apart);
    UNIT_RUN(test_plan_32bit_and_overlap);
    UNIT_RUN(test_plan_other_links_and_errors);
    UNIT_RUN(test_decode_16bit);
    UNIT_RUN(test_decode_32bit_orders);
    UNIT_RUN(test_decode_nan_passes);
    UNIT_RUN(test_encode_round_trip);
    UNIT_RUN(test_classify);
    return unit_summary("test_modbus_plan");
}
