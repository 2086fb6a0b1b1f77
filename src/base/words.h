/*
 * words.h - 32-bit values in two 16-bit Modbus registers, in each of the
 * four word/byte orders.  Done from the IEEE bits here because the float
 * setters of Debian's libmodbus 3.1.6 are wrong: in Debian's 3.1.6
 * modbus_set_float_abcd writes BADC, _badc ABCD, _cdab DCBA, _dcba CDAB.
 *
 * Bytes A B C D, A the most significant.  Register 0 holds the first two
 * bytes on the wire: ABCD -> reg0 = AB, reg1 = CD; CDAB -> CD, AB;
 * BADC -> BA, DC; DCBA -> DC, BA.
 */
#ifndef FKFD_WORDS_H
#define FKFD_WORDS_H

#include <stdint.h>

/* Byte order of a 32-bit value over two registers: A is the most
 * significant byte.  ABCD: high word first, big-endian bytes. */
enum word_order { WORD_ABCD = 0, WORD_CDAB, WORD_BADC, WORD_DCBA };

/* "ABCD", ...; "?" for a value outside the enum. */
const char *word_order_name(enum word_order w);

void words_put_u32(uint16_t *dst, uint32_t v, enum word_order order);
uint32_t words_get_u32(const uint16_t *src, enum word_order order);
void words_put_f32(uint16_t *dst, float v, enum word_order order);
float words_get_f32(const uint16_t *src, enum word_order order);

#endif
