/*
 * test_words.c - word orders against bytes written out by hand: 1.0f is
 * 0x3F800000 (A=3F B=80 C=00 D=00), 0x11223344 has A=11 B=22 C=33 D=44.
 */
#include "unit.h"
#include "words.h"

#include <math.h>

static void test_u32_orders(void)
{
    uint16_t r[2];
    words_put_u32(r, 0x11223344u, WORD_ABCD);
    CHECK(r[0] == 0x1122 && r[1] == 0x3344);
    words_put_u32(r, 0x11223344u, WORD_CDAB);
    CHECK(r[0] == 0x3344 && r[1] == 0x1122);
    words_put_u32(r, 0x11223344u, WORD_BADC);
    CHECK(r[0] == 0x2211 && r[1] == 0x4433);
    words_put_u32(r, 0x11223344u, WORD_DCBA);
    CHECK(r[0] == 0x4433 && r[1] == 0x2211);
    for (int o = WORD_ABCD; o <= WORD_DCBA; o++) {
        words_put_u32(r, 0xDEADBEEFu, (enum word_order)o);
        CHECK(words_get_u32(r, (enum word_order)o) == 0xDEADBEEFu);
    }
}

static void test_f32_orders(void)
{
    uint16_t r[2];
    words_put_f32(r, 1.0f, WORD_ABCD);
    CHECK(r[0] == 0x3F80 && r[1] == 0x0000);
    words_put_f32(r, 1.0f, WORD_CDAB);
    CHECK(r[0] == 0x0000 && r[1] == 0x3F80);
    words_put_f32(r, 1.0f, WORD_BADC);
    CHECK(r[0] == 0x803F && r[1] == 0x0000);
    words_put_f32(r, 1.0f, WORD_DCBA);
    CHECK(r[0] == 0x0000 && r[1] == 0x803F);
    for (int o = WORD_ABCD; o <= WORD_DCBA; o++) {
        words_put_f32(r, -123.456f, (enum word_order)o);
        CHECK(words_get_f32(r, (enum word_order)o) == -123.456f);
        words_put_f32(r, NAN, (enum word_order)o);
        CHECK(isnan(words_get_f32(r, (enum word_order)o)));
    }
}

int main(void)
{
    UNIT_RUN(test_u32_orders);
    UNIT_RUN(test_f32_orders);
    return unit_summary("test_words");
}
