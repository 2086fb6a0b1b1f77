/*
 * can_decode.c - bit by bit rather than with shifts of 64-bit words:
 * Motorola signals in DBC numbering zigzag across bytes, and at most 64
 * iterations per signal cost nothing next to a syscall per frame.
 */
#include "can_decode.h"

#include "can_conf.h"

/* Motorola: from a bit to the next less significant one in DBC's
 * sawtooth numbering (bit 7 of byte n is 8n+7; after bit 0 of a byte
 * comes bit 7 of the next byte). */
static unsigned moto_next(unsigned pos)
{
    return pos % 8 == 0 ? pos + 15 : pos - 1;
}

int cd_extract(const uint8_t *data, size_t len, const cd_signal *sig, uint64_t *raw)
{
    uint64_t v = 0;
    if (sig->length < 1 || sig->length > 64 || sig->start_bit >= 8 * CD_MAX_PAYLOAD)
        return CD_EINVAL;
    if (len > CD_MAX_PAYLOAD)
        len = CD_MAX_PAYLOAD;
    unsigned pos = sig->start_bit;
    for (unsigned i = 0; i < sig->length; i++) {
        if (pos >= 8 * len)
            return CD_EBOUNDS;
        uint64_t bit = (data[pos / 8] >> (pos % 8)) & 1u;
        if (sig->byte_order == CAN_MOTOROLA) {
            v = (v << 1) | bit;    /* most significant first */
            pos = moto_next(pos);
        } else {
            v |= bit << i;         /* least significant first */
            pos++;
        }
    }
    *raw = v;
    return CD_OK;
}

double cd_scale(const cd_signal *sig, uint64_t raw)
{
    double r;
    if (sig->is_signed) {
        /* two's complement of length bits, without shifting into the sign */
        if (sig->length < 64 && (raw >> (sig->length - 1)) & 1u)
            raw |= ~0ull << sig->length;
        r = (double)(int64_t)raw;
    } else {
        r = (double)raw;
    }
    return r * sig->factor + sig->offset;
}

int cd_decode(const uint8_t *data, size_t len, const cd_signal *sig, double *value)
{
    uint64_t raw;
    int rc = cd_extract(data, len, sig, &raw);
    if (rc == CD_OK)
        *value = cd_scale(sig, raw);
    return rc;
}

int cd_mux_match(const uint8_t *data, size_t len, const cd_signal *mux, uint64_t value)
{
    uint64_t raw;
    int rc = cd_extract(data, len, mux, &raw);
    return rc < 0 ? rc : raw == value;
}
