/*
 * test_dbc.c - the BO_/SG_ parser on the shipped conf/demo.dbc and on one
 * malformed line at a time (each error names file and line).
 */
#include "unit.h"

#include "can/can_decode.h"
#include "can/can_conf.h"
#include "can/dbc.h"

#include <math.h>
#include <string.h>

static char err[256];

static void test_demo_dbc(void)
{
    dbc_file *d = dbc_load("conf/demo.dbc", err, sizeof err);
    if (!d)
        printf("    %s\n", err);
    CHECK(d);
    CHECK(d->n_messages == 3 && d->n_signals == 7);
    int tl = dbc_message_index(d, "TankLevel"), pf = dbc_message_index(d, "PumpFlow"),
        ta = dbc_message_index(d, "TankAux");
    CHECK(tl == 0 && pf == 1 && ta == 2 && dbc_message_index(d, "Nope") == -1);
    CHECK(d->messages[tl].id == 0x100 && !d->messages[tl].extended && d->messages[tl].dlc == 8);
    CHECK(d->messages[pf].id == 0x200 && d->messages[pf].extended);
    const dbc_signal *lv = &d->signals[dbc_signal_index(d, (uint32_t)tl, "Level")];
    CHECK(lv->start_bit == 0 && lv->length == 16 && lv->byte_order == CAN_INTEL &&
          !lv->is_signed && lv->factor == 0.001 && lv->offset == 0 && !strcmp(lv->unit, "m"));
    const dbc_signal *pr = &d->signals[dbc_signal_index(d, (uint32_t)pf, "Pressure")];
    CHECK(pr->start_bit == 23 && pr->byte_order == CAN_MOTOROLA && pr->is_signed &&
          pr->factor == 0.1 && pr->offset == -10 && pr->min == -3286.8 && pr->max == 3266.7);
    CHECK(dbc_signal_index(d, (uint32_t)tl, "Pressure") == -1);
    int mx = dbc_multiplexor(d, (uint32_t)ta);
    CHECK(mx >= 0 && !strcmp(d->signals[mx].name, "Channel") && d->signals[mx].mux == 1);
    const dbc_signal *t2 = &d->signals[dbc_signal_index(d, (uint32_t)ta, "Temperature2")];
    CHECK(t2->mux == 2 && t2->mux_value == 1 && t2->is_signed && t2->length == 32);
    CHECK(dbc_multiplexor(d, (uint32_t)tl) == -1);
    /* a frame decoded through the DBC's numbers: Pressure = 0xFC18 */
    const uint8_t f[8] = {0x12, 0x34, 0xFC, 0x18};
    cd_signal s = {pr->start_bit, pr->length, pr->byte_order, pr->is_signed, pr->factor,
                   pr->offset};
    double v;
    CHECK(cd_decode(f, 8, &s, &v) == CD_OK);
    CHECK_CLOSE(v, -110.0, 1e-12);
    dbc_free(d);
}

#define BO "BO_ 100 M: 8 N\n"

static void expect_err(const char *text, const char *want)
{
    dbc_file *d = dbc_parse(text, "t.dbc", err, sizeof err);
    if (d || strcmp(err, want)) {
        printf("    got:  %s\n    want: %s\n", d ? "(parsed)" : err, want);
        unit_fail(__FILE__, __LINE__, want);
    }
    dbc_free(d);
}

static void test_errors(void)
{
    expect_err("BO_ x M: 8 N\n", "t.dbc:1: BO_: expected the message id (a number)");
    expect_err("\n\nBO_ 100 : 8 N\n", "t.dbc:3: BO_: expected the message name (< 64 chars)");
    expect_err("BO_ 100 M 8 N\n", "t.dbc:1: BO_ M: expected ':' after the name");
    expect_err("BO_ 100 M: 65 N\n", "t.dbc:1: BO_ M: expected the length in bytes (0..64)");
    expect_err("BO_ 2048 M: 8 N\n",
               "t.dbc:1: BO_: id 2048 out of range for a standard (bit 31 marks extended) id");
    expect_err(BO "BO_ 100 P: 8 N\n", "t.dbc:2: BO_ P: duplicate id 100 (message M, line 1)");
    expect_err(" SG_ A : 0|8@1+ (1,0) [0|1] \"\" N\n", "t.dbc:1: SG_: signal before any BO_ message");
    expect_err(BO " SG_ A : 0|8@2+ (1,0) [0|1] \"\" N\n",
               "t.dbc:2: SG_ A: expected '@1' (intel) or '@0' (motorola)");
    expect_err(BO " SG_ A : 0|0@1+ (1,0) [0|1] \"\" N\n",
               "t.dbc:2: SG_ A: expected '|' and the length in bits (1..64)");
    expect_err(BO " SG_ A : 0|8@1x (1,0) [0|1] \"\" N\n",
               "t.dbc:2: SG_ A: expected '+' (unsigned) or '-' (signed) after @1");
    expect_err(BO " SG_ A : 0|8@1+ (1;0) [0|1] \"\" N\n",
               "t.dbc:2: SG_ A: expected (factor,offset)");
    expect_err(BO " SG_ A : 0|8@1+ (0,0) [0|1] \"\" N\n",
               "t.dbc:2: SG_ A: factor must be nonzero and within [-1e+12, 1e+12] (got 0)");
    expect_err(BO " SG_ A : 0|8@1+ (1,0) 0|1 \"\" N\n", "t.dbc:2: SG_ A: expected [min|max]");
    expect_err(BO " SG_ A : 0|8@1+ (1,0) [0|1] \"m N\n", "t.dbc:2: SG_ A: unterminated unit string");
    expect_err(BO " SG_ A x : 0|8@1+ (1,0) [0|1] \"\" N\n",
               "t.dbc:2: SG_ A: bad multiplexer indicator \"x\" (M or m<k>)");
    expect_err(BO " SG_ A m1M : 0|8@1+ (1,0) [0|1] \"\" N\n",
               "t.dbc:2: SG_ A: extended multiplexing (m1M) is not supported");
    expect_err(BO " SG_ A : 64|8@1+ (1,0) [0|1] \"\" N\n",
               "t.dbc:2: SG_ A: start bit 64 outside message M (8 bytes)");
    expect_err(BO " SG_ A : 0|8@1+ (1,0) [0|1] \"\" N\n SG_ A : 8|8@1+ (1,0) [0|1] \"\" N\n",
               "t.dbc:3: SG_ A: duplicate signal in message M");
}

/* strtod reads nan and inf: a factor or offset the filter cannot use is
 * refused at its line, as is a magnitude beyond what a sensor's scale takes */
static void test_factor_offset_finite(void)
{
    expect_err(BO " SG_ A : 0|8@1+ (nan,0) [0|1] \"\" N\n",
               "t.dbc:2: SG_ A: factor must be nonzero and within [-1e+12, 1e+12] (got nan)");
    expect_err(BO " SG_ A : 0|8@1+ (-inf,0) [0|1] \"\" N\n",
               "t.dbc:2: SG_ A: factor must be nonzero and within [-1e+12, 1e+12] (got -inf)");
    expect_err(BO " SG_ A : 0|8@1+ (1e13,0) [0|1] \"\" N\n",
               "t.dbc:2: SG_ A: factor must be nonzero and within [-1e+12, 1e+12] (got 1e+13)");
    expect_err(BO " SG_ A : 0|8@1+ (1,NAN) [0|1] \"\" N\n",
               "t.dbc:2: SG_ A: offset must be within [-1e+12, 1e+12] (got nan)");
    expect_err(BO " SG_ A : 0|8@1+ (1,infinity) [0|1] \"\" N\n",
               "t.dbc:2: SG_ A: offset must be within [-1e+12, 1e+12] (got inf)");
    expect_err(BO " SG_ A : 0|8@1+ (1,0) [nan|1] \"\" N\n",
               "t.dbc:2: SG_ A: [min|max] must be numbers (got nan)");
    /* the extremes are taken */
    dbc_file *d = dbc_parse(BO " SG_ A : 0|8@1+ (-1e12,1e12) [-inf|inf] \"\" N\n", "t.dbc", err,
                            sizeof err);
    CHECK(d && d->signals[0].factor == -1e12 && d->signals[0].offset == 1e12);
    dbc_free(d);
}

/* A signal must lie inside its message, every bit in its byte order. */
static void test_signal_inside_message(void)
{
    expect_err(BO " SG_ A : 60|8@1+ (1,0) [0|1] \"\" N\n",
               "t.dbc:2: SG_ A: bits 60, 8 long (intel), extend past message M (8 bytes)");
    expect_err("BO_ 100 M: 2 N\n SG_ A : 8|16@1+ (1,0) [0|1] \"\" N\n",
               "t.dbc:2: SG_ A: bits 8, 16 long (intel), extend past message M (2 bytes)");
    /* motorola: from bit 7 of byte 0 down, 16 bits reach byte 1; from byte 1 they do not fit */
    dbc_file *d = dbc_parse("BO_ 100 M: 2 N\n SG_ A : 7|16@0+ (1,0) [0|1] \"\" N\n", "t.dbc",
                            err, sizeof err);
    if (!d)
        printf("    %s\n", err);
    CHECK(d);
    dbc_free(d);
    expect_err("BO_ 100 M: 2 N\n SG_ A : 15|16@0+ (1,0) [0|1] \"\" N\n",
               "t.dbc:2: SG_ A: bits 15, 16 long (motorola), extend past message M (2 bytes)");
    /* 64 bits: exactly a classic frame */
    d = dbc_parse(BO " SG_ A : 0|64@1+ (1,0) [0|1] \"\" N\n", "t.dbc", err, sizeof err);
    CHECK(d);
    dbc_free(d);
}

/* A unit is shown by --check and the register map: no control characters. */
static void test_unit_control_characters(void)
{
    expect_err(BO " SG_ A : 0|8@1+ (1,0) [0|1] \"m\x1b[2J\" N\n",
               "t.dbc:2: SG_ A: control character 0x1b in the unit");
    expect_err(BO " SG_ A : 0|8@1+ (1,0) [0|1] \"\tm\" N\n",
               "t.dbc:2: SG_ A: control character 0x09 in the unit");
    /* bytes of UTF-8 are fine: "\xc2\xb0C" */
    dbc_file *d =
        dbc_parse(BO " SG_ A : 0|8@1+ (1,0) [0|1] \"\xc2\xb0" "C\" N\n", "t.dbc", err, sizeof err);
    CHECK(d && !strcmp(d->signals[0].unit, "\xc2\xb0" "C"));
    dbc_free(d);
}

static void test_ignores_other_lines(void)
{
    dbc_file *d = dbc_parse("VERSION \"x\"\nBU_: A B\n" BO
                            " SG_ A : 0|8@1+ (1e-3,-2.5) [0|1] \"degC\" N,X\n"
                            "CM_ BO_ 100 \"BO_ in a comment\";\nBA_ \"x\" 1;\nBO_TX_BU_ 100 : A;\n",
                            "t.dbc", err, sizeof err);
    if (!d)
        printf("    %s\n", err);
    CHECK(d && d->n_messages == 1 && d->n_signals == 1);
    CHECK(d->signals[0].factor == 1e-3 && d->signals[0].offset == -2.5);
    dbc_free(d);
    CHECK(!dbc_load("/nonexistent.dbc", err, sizeof err));
    CHECK(!strcmp(err, "/nonexistent.dbc: cannot read: No such file or directory"));
}

int main(void)
{
    UNIT_RUN(test_demo_dbc);
    UNIT_RUN(test_errors);
    UNIT_RUN(test_factor_offset_finite);
    UNIT_RUN(test_signal_inside_message);
    UNIT_RUN(test_unit_control_characters);
    UNIT_RUN(test_ignores_other_lines);
    return unit_summary("test_dbc");
}
