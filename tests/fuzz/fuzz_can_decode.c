/*
 * fuzz_can_decode.c - the CAN signal decoder (drivers/can/can_decode.c).
 * An input is a signal's layout and a frame:
 *
 *   bytes 0-1   start bit, little-endian (any value: also past 511)
 *   byte  2     length in bits (any value: also 0 and past 64)
 *   byte  3     bit 0: byte order (0 intel, 1 motorola); bit 1: signed
 *   bytes 4-11  factor, 12-19 offset (IEEE doubles, host order)
 *   bytes 20-27 a multiplexor value
 *   the rest    the frame's payload, of any length (also past 64 bytes)
 *
 * Checked against the definition rather than a second decoder: a bad
 * layout is CD_EINVAL and only that; an Intel signal fits exactly when
 * start + length <= 8 * len; what fits in a short frame decodes the same
 * in the frame zero-padded to 64 bytes; the raw value has length bits; a
 * signed one lies in [-2^(length-1), 2^(length-1)); cd_decode is
 * cd_extract then cd_scale; cd_mux_match compares the raw value.
 */
#include "fuzz.h"

#include "can/can_conf.h"
#include "can/can_decode.h"

#include <math.h>

#define LAYOUT 28

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static int same(double a, double b)
{
    return a == b || (isnan(a) && isnan(b));
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size < LAYOUT)
        return 0;
    cd_signal sig;
    uint64_t muxv;
    sig.start_bit = (uint16_t)(data[0] | data[1] << 8);
    sig.length = data[2];
    sig.byte_order = data[3] & 1 ? CAN_MOTOROLA : CAN_INTEL;
    sig.is_signed = (data[3] >> 1) & 1;
    memcpy(&sig.factor, data + 4, 8);
    memcpy(&sig.offset, data + 12, 8);
    memcpy(&muxv, data + 20, 8);
    /* the frame on the heap, exactly its size: ASan sees a read past it */
    const size_t len = size - LAYOUT;
    uint8_t *frame = malloc(len ? len : 1);
    if (!frame)
        abort();
    memcpy(frame, data + LAYOUT, len);

    uint64_t raw = 0;
    const int rc = cd_extract(frame, len, &sig, &raw);
    const int bad = sig.length < 1 || sig.length > 64 || sig.start_bit >= 8 * CD_MAX_PAYLOAD;
    const size_t bits = 8 * (len < CD_MAX_PAYLOAD ? len : CD_MAX_PAYLOAD);
    FUZZ_CHECK(bad ? rc == CD_EINVAL : rc == CD_OK || rc == CD_EBOUNDS,
               "start %u, length %u: %d", sig.start_bit, sig.length, rc);
    if (!bad && sig.byte_order == CAN_INTEL)
        FUZZ_CHECK((rc == CD_OK) == (sig.start_bit + sig.length <= bits),
                   "intel start %u, length %u in %zu bits: %d", sig.start_bit, sig.length, bits,
                   rc);
    if (rc == CD_OK) {
        FUZZ_CHECK(sig.length == 64 || raw >> sig.length == 0, "raw %llx has more than %u bits",
                   (unsigned long long)raw, sig.length);
        uint8_t padded[CD_MAX_PAYLOAD] = {0};
        uint64_t raw2;
        memcpy(padded, frame, len < sizeof padded ? len : sizeof padded);
        FUZZ_CHECK(cd_extract(padded, sizeof padded, &sig, &raw2) == CD_OK && raw2 == raw,
                   "not the same in the padded frame");
        cd_signal unit = sig;
        unit.factor = 1;
        unit.offset = 0;
        const double r = cd_scale(&unit, raw);
        /* <=, not <: a double rounds 2^64 - 1 up to 2^64 */
        const double half = ldexp(1, sig.length - 1);
        if (sig.is_signed)
            FUZZ_CHECK(r >= -half && r <= half, "signed %u bits: %g", sig.length, r);
        else
            FUZZ_CHECK(r >= 0 && r <= 2 * half, "unsigned %u bits: %g", sig.length, r);
        double v;
        FUZZ_CHECK(cd_decode(frame, len, &sig, &v) == CD_OK && same(v, cd_scale(&sig, raw)),
                   "cd_decode is not cd_extract and cd_scale");
    }
    const int m = cd_mux_match(frame, len, &sig, muxv);
    FUZZ_CHECK(rc == CD_OK ? m == (raw == muxv) : m == rc, "mux match %d, extract %d", m, rc);
    free(frame);
    return 0;
}
