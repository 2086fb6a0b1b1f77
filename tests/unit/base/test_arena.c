/*
 * test_arena.c - measure, then place: the placed layout takes exactly the
 * measured bytes, every piece is aligned for its type, and a placing arena
 * too small for its layout says so instead of handing out memory past its
 * end.
 */
#include "arena.h"
#include "unit.h"

#include <stdint.h>
#include <stdlib.h>
#include <string.h>

/* a layout of awkward sizes: each piece's alignment differs from the
 * previous piece's end */
typedef struct pieces {
    size_t n;
    char *c;        /* n chars */
    double *d;      /* n */
    uint16_t *h;    /* n + 1 */
    void *line;     /* 64-aligned, 3 bytes */
    int32_t *i;     /* n */
    long double *q; /* 2 */
} pieces;

static void lay(arena *a, void *ctx)
{
    pieces *p = ctx;
    p->c = arena_array(a, char, p->n);
    p->d = arena_array(a, double, p->n);
    p->h = arena_array(a, uint16_t, p->n + 1);
    p->line = arena_take(a, 3, 1, 64);
    p->i = arena_array(a, int32_t, p->n);
    p->q = arena_array(a, long double, 2);
}

static int aligned(const void *p, size_t a)
{
    return ((uintptr_t)p & (a - 1)) == 0;
}

static void test_measure_equals_place(void)
{
    for (size_t n = 0; n < 40; n++) {
        pieces p = {.n = n};
        arena m;
        arena_measure(&m);
        lay(&m, &p);
        CHECK(!arena_placing(&m));
        CHECK(p.c == NULL && p.d == NULL && p.q == NULL); /* nothing to write to */
        size_t want = arena_used(&m);
        CHECK(want == arena_size_of(lay, &p));
        CHECK(want >= n * (1 + 8 + 2 + 4) + 2 + 3 + 2 * sizeof(long double));

        size_t got = 0;
        unsigned char *mem = arena_alloc(lay, &p, &got);
        CHECK(mem != NULL && got == want);
        CHECK((void *)p.c == (void *)mem); /* the first piece is the allocation */
        CHECK(aligned(p.d, _Alignof(double)) && aligned(p.h, _Alignof(uint16_t)));
        CHECK(aligned(p.line, 64) && aligned(p.i, _Alignof(int32_t)));
        CHECK(aligned(p.q, _Alignof(long double)));
        /* in order, inside, not overlapping; zeroed */
        CHECK((unsigned char *)p.d >= (unsigned char *)p.c + n);
        CHECK((unsigned char *)p.h >= (unsigned char *)(p.d + n));
        CHECK((unsigned char *)p.line >= (unsigned char *)(p.h + n + 1));
        CHECK((unsigned char *)p.i >= (unsigned char *)p.line + 3);
        CHECK((unsigned char *)p.q >= (unsigned char *)(p.i + n));
        CHECK((unsigned char *)(p.q + 2) == mem + got);
        for (size_t k = 0; k < got; k++)
            CHECK(mem[k] == 0);
        memset(mem, 0xA5, got); /* ASan: all of it is ours */
        free(mem);
    }
}

static void test_overflow_is_an_error(void)
{
    pieces p = {.n = 10};
    size_t need = arena_size_of(lay, &p);
    /* guard bytes behind the room each arena below is given */
    unsigned char *mem = NULL;
    CHECK(posix_memalign((void **)&mem, ARENA_MAX_ALIGN, need + 128) == 0);
    memset(mem, 0x5A, need + 128);

    /* one byte short: the last piece is refused, nothing is handed out
     * past the end */
    arena a;
    arena_place(&a, mem, need - 1);
    lay(&a, &p);
    CHECK(!arena_placing(&a) && arena_used(&a) == SIZE_MAX);
    CHECK(p.c == (char *)mem && p.i != NULL && p.q == NULL);
    /* once over, every further take is refused */
    CHECK(arena_take(&a, 1, 1, 1) == NULL);

    /* a base off ARENA_MAX_ALIGN: padding is counted from the address, so
     * every piece is still aligned; given the measured size only, such a
     * layout may not fit, and is then refused, never misplaced */
    for (size_t off = 1; off < 64; off += 3) {
        arena_place(&a, mem + off, need + 64 - off);
        lay(&a, &p);
        CHECK(arena_placing(&a));
        CHECK(aligned(p.d, _Alignof(double)) && aligned(p.line, 64));
        CHECK(aligned(p.q, _Alignof(long double)));
        CHECK((unsigned char *)(p.q + 2) <= mem + need + 64);
        arena_place(&a, mem + off, need);
        lay(&a, &p);
        CHECK(arena_placing(&a) ? (unsigned char *)(p.q + 2) <= mem + off + need : p.q == NULL);
    }
    for (size_t k = need + 64; k < need + 128; k++)
        CHECK(mem[k] == 0x5A);
    free(mem);

    /* sizes that overflow size_t: measured as SIZE_MAX, never allocated */
    arena m;
    arena_measure(&m);
    CHECK(arena_take(&m, SIZE_MAX / 2, 4, 1) == NULL);
    CHECK(arena_used(&m) == SIZE_MAX);
    arena_measure(&m);
    arena_take(&m, 1, 8, 8);
    CHECK(arena_take(&m, 1, SIZE_MAX - 4, 1) == NULL && arena_used(&m) == SIZE_MAX);
    pieces huge = {.n = SIZE_MAX / 4};
    CHECK(arena_size_of(lay, &huge) == SIZE_MAX);
    CHECK(arena_alloc(lay, &huge, NULL) == NULL);
}

static void nothing(arena *a, void *ctx)
{
    (void)a;
    (void)ctx;
}

static void test_empty_layout(void)
{
    CHECK(arena_size_of(nothing, NULL) == 0);
    size_t got = 1;
    void *mem = arena_alloc(nothing, NULL, &got);
    CHECK(mem != NULL && got == 0);
    free(mem);
}

int main(void)
{
    UNIT_RUN(test_measure_equals_place);
    UNIT_RUN(test_overflow_is_an_error);
    UNIT_RUN(test_empty_layout);
    return unit_summary("test_arena");
}
