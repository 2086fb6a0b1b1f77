/*
 * modbus_decode.h - register words <-> engineering value for one sensor:
 * engineering = raw * scale + offset, raw an unsigned or signed 16/32-bit
 * integer or an IEEE float32 in the sensor's word order (base/words.h).
 *
 * The encoder exists for the simulated plant and for tests; the daemon
 * only decodes.
 */
#ifndef FKFD_MODBUS_DECODE_H
#define FKFD_MODBUS_DECODE_H

#include "config.h"
#include "modbus_conf.h"
#include "words.h"

#include <stdint.h>

/* How a sensor's value sits in its registers; copied out of cfg_sensor so
 * that a driver does not keep the (large) configuration alive. */
typedef struct mbd_format {
    enum mb_reg_type type;
    enum word_order order; /* 32-bit types only */
    double scale, offset;
} mbd_format;

void mbd_format_of(mbd_format *f, const cfg_sensor *s);

/* Registers a value of this type occupies: 1 or 2; 0 for an unknown type. */
unsigned mbd_reg_count(enum mb_reg_type type);

/* The raw number in regs[0..count-1], before scale and offset. */
double mbd_raw(const uint16_t *regs, enum mb_reg_type type, enum word_order order);

/* raw * scale + offset.  NaN and infinities in a float32 come through as
 * they are: range checks are the caller's business. */
double mbd_decode(const uint16_t *regs, const mbd_format *f);

/* The inverse.  Integer types: raw = round((value - offset) / scale),
 * clamped to the type's range; NaN becomes the type's maximum (what many
 * devices serve as "invalid").  float32: (value - offset) / scale, rounded
 * to float.  Returns 0, or -1 when the value had to be clamped or was NaN
 * for an integer type. */
int mbd_encode(uint16_t *regs, const mbd_format *f, double value);

#endif
