/*
 * words.h - 32-bit values in two 16-bit Modbus registers, in each of the
 * four word/byte orders.  Done from the IEEE bits here because the float
 * setters of Debian's libmodbus 3.1.6 are wrong (platform-facts.md).
 *
 * Bytes A B C D, A the most significant.  Register 0 holds the first two
 * bytes on the wire: ABCD -> reg0 = AB, reg1 = CD; CDAB -> CD, AB;
 * BADC -> BA, DC; DCBA -> DC, BA.
 */
#ifndef FKFD_WORDS_H
#define FKFD_WORDS_H

#include "config.h"

#include <stdint.h>

void words_put_u32(uint16_t *dst, uint32_t v, enum cfg_word_order order);
uint32_t words_get_u32(const uint16_t *src, enum cfg_word_order order);
void words_put_f32(uint16_t *dst, float v, enum cfg_word_order order);
float words_get_f32(const uint16_t *src, enum cfg_word_order order);

#endif
