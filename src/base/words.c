/* words.c - see words.h */
#include "words.h"

#include <string.h>

static uint16_t swap_bytes(uint16_t x)
{
    return (uint16_t)((x >> 8) | (x << 8));
}

void words_put_u32(uint16_t *dst, uint32_t v, enum word_order order)
{
    uint16_t hi = (uint16_t)(v >> 16), lo = (uint16_t)v;
    switch (order) {
    case WORD_ABCD: dst[0] = hi; dst[1] = lo; break;
    case WORD_CDAB: dst[0] = lo; dst[1] = hi; break;
    case WORD_BADC: dst[0] = swap_bytes(hi); dst[1] = swap_bytes(lo); break;
    case WORD_DCBA: dst[0] = swap_bytes(lo); dst[1] = swap_bytes(hi); break;
    }
}

uint32_t words_get_u32(const uint16_t *src, enum word_order order)
{
    uint16_t hi = 0, lo = 0;
    switch (order) {
    case WORD_ABCD: hi = src[0]; lo = src[1]; break;
    case WORD_CDAB: lo = src[0]; hi = src[1]; break;
    case WORD_BADC: hi = swap_bytes(src[0]); lo = swap_bytes(src[1]); break;
    case WORD_DCBA: lo = swap_bytes(src[0]); hi = swap_bytes(src[1]); break;
    }
    return ((uint32_t)hi << 16) | lo;
}

void words_put_f32(uint16_t *dst, float v, enum word_order order)
{
    uint32_t bits;
    memcpy(&bits, &v, sizeof bits);
    words_put_u32(dst, bits, order);
}

float words_get_f32(const uint16_t *src, enum word_order order)
{
    uint32_t bits = words_get_u32(src, order);
    float v;
    memcpy(&v, &bits, sizeof v);
    return v;
}

const char *word_order_name(enum word_order w)
{
    static const char *const names[] = {"ABCD", "CDAB", "BADC", "DCBA"};
    return (unsigned)w < sizeof names / sizeof names[0] ? names[w] : "?";
}
