/*
 * test_can_decode.c - signals out of hand-computed payloads: both byte
 * orders (DBC numbering), signed values, 64-bit signals, CAN FD lengths,
 * frames too short for a signal, the multiplexor test.
 */
#include "unit.h"

#include "can/can_decode.h"
#include "can/can_conf.h"

#include <math.h>
#include <string.h>

static uint64_t raw_of(const uint8_t *d, size_t len, uint16_t start, uint8_t n, uint8_t order,
                       int *rc)
{
    cd_signal s = {start, n, order, 0, 1, 0};
    uint64_t v = 0xDEAD;
    *rc = cd_extract(d, len, &s, &v);
    return v;
}

static void test_intel(void)
{
    const uint8_t d[8] = {0x34, 0x12, 0xA0, 0xBC};
    int rc;
    CHECK(raw_of(d, 8, 0, 16, CAN_INTEL, &rc) == 0x1234 && rc == CD_OK);
    /* bits 20..31: the high nibble of byte 2, then byte 3 */
    CHECK(raw_of(d, 8, 20, 12, CAN_INTEL, &rc) == 0xBCA && rc == CD_OK);
    CHECK(raw_of(d, 8, 4, 1, CAN_INTEL, &rc) == 1 && rc == CD_OK);
    CHECK(raw_of(d, 8, 0, 4, CAN_INTEL, &rc) == 0x4 && rc == CD_OK);
}

static void test_motorola(void)
{
    const uint8_t d[8] = {0x12, 0x34, 0xAB, 0xC0, 0x0A, 0xBC};
    int rc;
    /* start = MSB: bit 7 of byte 0, on through byte 1 */
    CHECK(raw_of(d, 8, 7, 16, CAN_MOTOROLA, &rc) == 0x1234 && rc == CD_OK);
    /* byte 2 whole, then the high nibble of byte 3 */
    CHECK(raw_of(d, 8, 23, 12, CAN_MOTOROLA, &rc) == 0xABC && rc == CD_OK);
    /* the low nibble of byte 4 (bits 35..32), then byte 5 */
    CHECK(raw_of(d, 8, 35, 12, CAN_MOTOROLA, &rc) == 0xABC && rc == CD_OK);
}

static void test_signed_and_scale(void)
{
    const uint8_t d[8] = {0, 0, 0x18, 0xFC, 0xFC, 0x18};
    cd_signal in = {16, 16, CAN_INTEL, 1, 0.01, 0};
    cd_signal mo = {39, 16, CAN_MOTOROLA, 1, 0.1, -10};
    cd_signal un = {16, 16, CAN_INTEL, 0, 1, 0};
    cd_signal four = {28, 4, CAN_INTEL, 1, 1, 0}; /* 0xF: -1 */
    double v;
    CHECK(cd_decode(d, 8, &in, &v) == CD_OK);
    CHECK_CLOSE(v, -10.0, 1e-12);              /* 0xFC18 = -1000 */
    CHECK(cd_decode(d, 8, &mo, &v) == CD_OK);
    CHECK_CLOSE(v, -110.0, 1e-12);             /* -1000 * 0.1 - 10 */
    CHECK(cd_decode(d, 8, &un, &v) == CD_OK && v == 64536.0);
    CHECK(cd_decode(d, 8, &four, &v) == CD_OK && v == -1.0);
}

static void test_64_bit(void)
{
    const uint8_t d[8] = {1, 2, 3, 4, 5, 6, 7, 8};
    const uint8_t ff[8] = {0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF};
    cd_signal s = {0, 64, CAN_INTEL, 1, 1, 0};
    double v;
    int rc;
    CHECK(raw_of(d, 8, 0, 64, CAN_INTEL, &rc) == 0x0807060504030201ull && rc == CD_OK);
    CHECK(raw_of(d, 8, 7, 64, CAN_MOTOROLA, &rc) == 0x0102030405060708ull && rc == CD_OK);
    CHECK(cd_decode(ff, 8, &s, &v) == CD_OK && v == -1.0);
    s.is_signed = 0;
    CHECK(cd_decode(ff, 8, &s, &v) == CD_OK && v == 18446744073709551615.0);
}

static void test_fd_and_bounds(void)
{
    uint8_t d[64];
    memset(d, 0, sizeof d);
    d[60] = 0x78, d[61] = 0x56, d[62] = 0x34, d[63] = 0x12;
    int rc;
    CHECK(raw_of(d, 64, 480, 32, CAN_INTEL, &rc) == 0x12345678 && rc == CD_OK);
    /* motorola MSB at bit 7 of byte 60 */
    CHECK(raw_of(d, 64, 487, 32, CAN_MOTOROLA, &rc) == 0x78563412 && rc == CD_OK);
    raw_of(d, 62, 480, 32, CAN_INTEL, &rc);
    CHECK(rc == CD_EBOUNDS);
    raw_of(d, 8, 480, 32, CAN_INTEL, &rc);
    CHECK(rc == CD_EBOUNDS);
    /* one bit past a classic frame, either way */
    raw_of(d, 8, 56, 9, CAN_INTEL, &rc);
    CHECK(rc == CD_EBOUNDS);
    raw_of(d, 8, 56, 8, CAN_INTEL, &rc);
    CHECK(rc == CD_OK);
    raw_of(d, 8, 63, 9, CAN_MOTOROLA, &rc);
    CHECK(rc == CD_EBOUNDS);
    raw_of(d, 0, 0, 1, CAN_INTEL, &rc);
    CHECK(rc == CD_EBOUNDS);
    /* a bad signal is not a bad frame */
    raw_of(d, 64, 0, 0, CAN_INTEL, &rc);
    CHECK(rc == CD_EINVAL);
    raw_of(d, 64, 0, 65, CAN_INTEL, &rc);
    CHECK(rc == CD_EINVAL);
    raw_of(d, 64, 512, 1, CAN_INTEL, &rc);
    CHECK(rc == CD_EINVAL);
}

static void test_mux(void)
{
    const uint8_t d0[8] = {0x00, 0x10, 0x27, 0, 0};
    const uint8_t d1[8] = {0x01, 0x10, 0x27, 0, 0};
    cd_signal mux = {0, 8, CAN_INTEL, 0, 1, 0};
    CHECK(cd_mux_match(d0, 8, &mux, 0) == 1);
    CHECK(cd_mux_match(d1, 8, &mux, 0) == 0);
    CHECK(cd_mux_match(d1, 8, &mux, 1) == 1);
    CHECK(cd_mux_match(d1, 0, &mux, 1) == CD_EBOUNDS);
}

int main(void)
{
    UNIT_RUN(test_intel);
    UNIT_RUN(test_motorola);
    UNIT_RUN(test_signed_and_scale);
    UNIT_RUN(test_64_bit);
    UNIT_RUN(test_fd_and_bounds);
    UNIT_RUN(test_mux);
    return unit_summary("test_can_decode");
}
