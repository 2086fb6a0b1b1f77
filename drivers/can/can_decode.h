/*
 * can_decode.h - a signal out of a CAN or CAN FD payload, in DBC's bit
 * numbering (can_byte_order in can_conf.h), and the multiplexor test.
 * Pure functions: the driver and the tests use the same code.
 */
#ifndef FKFD_DRIVERS_CAN_DECODE_H
#define FKFD_DRIVERS_CAN_DECODE_H

#include <stddef.h>
#include <stdint.h>

#define CD_MAX_PAYLOAD 64      /* CAN FD */

typedef struct cd_signal {
    uint16_t start_bit;        /* intel: LSB; motorola: MSB (DBC sawtooth) */
    uint8_t length;            /* 1..64 */
    uint8_t byte_order;        /* enum can_byte_order */
    int is_signed;
    double factor, offset;
} cd_signal;

enum { CD_OK = 0, CD_EBOUNDS = -1, CD_EINVAL = -2 };

/* The raw bits of sig in data[0..len): CD_EBOUNDS if any bit lies past
 * the received length (a bad frame), CD_EINVAL for a bad signal. */
int cd_extract(const uint8_t *data, size_t len, const cd_signal *sig, uint64_t *raw);
/* raw, sign-extended if signed, times factor plus offset. */
double cd_scale(const cd_signal *sig, uint64_t raw);
/* cd_extract then cd_scale. */
int cd_decode(const uint8_t *data, size_t len, const cd_signal *sig, double *value);
/* 1 if the multiplexor field (factor/offset unused) equals value, 0 if
 * not, CD_EBOUNDS if it lies past the frame. */
int cd_mux_match(const uint8_t *data, size_t len, const cd_signal *mux, uint64_t value);

#endif
