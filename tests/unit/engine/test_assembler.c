/*
 * test_assembler.c - samples into blocks: floor((t - t0)/T) also before
 * t0, late samples, several open blocks, full blocks, sorted output; and
 * the sample CSV's time field read back to the nanosecond.
 */
#include "assembler.h"
#include "quote.h"
#include "queue.h"
#include "unit.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define MS 1000000LL

static fkfd_sample smp(int64_t t, uint32_t sensor, double v)
{
    fkfd_sample s = {.t_ns = t, .sensor = sensor, .value = v};
    return s;
}

static void test_block_index_is_floor(void)
{
    assembler a;
    CHECK(asm_init(&a, 100 * MS, 20 * MS, 8) == 0);
    CHECK(asm_index(&a, 0) == 0);
    CHECK(asm_index(&a, 100 * MS - 1) == 0);
    CHECK(asm_index(&a, 100 * MS) == 1);
    CHECK(asm_index(&a, -1) == -1);
    CHECK(asm_index(&a, -100 * MS) == -1);
    CHECK(asm_index(&a, -100 * MS - 1) == -2);
    CHECK(asm_close_time(&a) == 120 * MS);
    asm_free(&a);
}

static void test_late_ahead_full(void)
{
    assembler a;
    CHECK(asm_init(&a, 100 * MS, 20 * MS, 2) == 0);
    fkfd_sample s = smp(-5, 0, 1);
    CHECK(asm_add(&a, &s) == ASM_LATE);
    s = smp(50 * MS, 0, 1);
    CHECK(asm_add(&a, &s) == ASM_OK);
    CHECK(asm_add(&a, &s) == ASM_OK);
    CHECK(asm_add(&a, &s) == ASM_FULL);
    s = smp(350 * MS, 1, 2); /* block 3: still in the ring */
    CHECK(asm_add(&a, &s) == ASM_OK);
    s = smp(400 * MS, 1, 2); /* block 4: ahead */
    CHECK(asm_add(&a, &s) == ASM_AHEAD);
    const asm_block *b = asm_take(&a);
    CHECK(b->index == 0 && b->n == 2);
    asm_next(&a);
    CHECK(asm_add(&a, &s) == ASM_OK);
    s = smp(99 * MS, 0, 1); /* block 0 is closed now */
    CHECK(asm_add(&a, &s) == ASM_LATE);
    CHECK(a.late == 2 && a.overflow == 1);
    for (int k = 1; k <= 4; k++) {
        b = asm_take(&a);
        CHECK(b->index == k);
        CHECK(b->n == (k >= 3 ? 1u : 0u));
        asm_next(&a);
    }
    asm_free(&a);
}

static void test_block_sorted_by_time_then_sensor(void)
{
    assembler a;
    CHECK(asm_init(&a, 100 * MS, 0, 8) == 0);
    fkfd_sample in[5] = {smp(30, 2, 1), smp(10, 3, 1), smp(30, 1, 1), smp(10, 0, 5),
                         smp(10, 0, 4)};
    for (int i = 0; i < 5; i++)
        CHECK(asm_add(&a, &in[i]) == ASM_OK);
    const asm_block *b = asm_take(&a);
    CHECK(b->n == 5);
    CHECK(b->samples[0].t_ns == 10 && b->samples[0].sensor == 0);
    CHECK(b->samples[1].t_ns == 10 && b->samples[1].sensor == 0);
    CHECK(b->samples[2].sensor == 3 && b->samples[3].sensor == 1 && b->samples[4].sensor == 2);
    /* the order of equal (time, sensor) pairs does not depend on arrival */
    assembler a2;
    CHECK(asm_init(&a2, 100 * MS, 0, 8) == 0);
    for (int i = 4; i >= 0; i--)
        CHECK(asm_add(&a2, &in[i]) == ASM_OK);
    const asm_block *b2 = asm_take(&a2);
    CHECK(memcmp(b->samples, b2->samples, 5 * sizeof(fkfd_sample)) == 0);
    asm_free(&a);
    asm_free(&a2);
}

/* A large block (many links interleaved, repeated times and sensors) in
 * the same order as a reference sort, whatever the arrival order: the
 * block sort is allocation-free (no glibc qsort) and must still be exact. */
static int ref_order(const void *pa, const void *pb)
{
    const fkfd_sample *x = pa, *y = pb;
    if (x->t_ns != y->t_ns)
        return x->t_ns < y->t_ns ? -1 : 1;
    if (x->sensor != y->sensor)
        return x->sensor < y->sensor ? -1 : 1;
    return memcmp(&x->value, &y->value, sizeof x->value);
}

static void test_large_block_sorted(void)
{
    enum { N = 5000 };
    static fkfd_sample in[N], ref[N];
    uint64_t rng = 20261215;
    for (int i = 0; i < N; i++) {
        rng = rng * 6364136223846793005ULL + 1442695040888963407ULL;
        in[i] = smp((int64_t)(rng >> 40) % 997, (uint32_t)(rng >> 20) % 7,
                    (double)((rng >> 8) % 5));
    }
    memcpy(ref, in, sizeof in);
    qsort(ref, N, sizeof ref[0], ref_order);
    for (int rev = 0; rev < 2; rev++) {
        assembler a;
        CHECK(asm_init(&a, 100 * MS, 0, N) == 0);
        for (int i = 0; i < N; i++)
            CHECK(asm_add(&a, &in[rev ? N - 1 - i : i]) == ASM_OK);
        const asm_block *b = asm_take(&a);
        CHECK(b->n == N);
        int same = 1;
        for (int i = 0; i < N; i++)
            same &= ref_order(&b->samples[i], &ref[i]) == 0;
        if (!same)
            printf("    seed 20261215: block order differs from the reference\n");
        CHECK(same);
        asm_free(&a);
    }
}

static void test_csv_time_exact(void)
{
    int64_t ns;
    CHECK(csv_parse_time("12.000000001", &ns) == 0 && ns == 12000000001LL);
    CHECK(csv_parse_time("0.1", &ns) == 0 && ns == 100000000LL);
    CHECK(csv_parse_time("-0.5", &ns) == 0 && ns == -500000000LL);
    CHECK(csv_parse_time("7", &ns) == 0 && ns == 7000000000LL);
    CHECK(csv_parse_time("3.1234567899", &ns) == 0 && ns == 3123456789LL);
    CHECK(csv_parse_time("", &ns) != 0);
    CHECK(csv_parse_time("1.5x", &ns) != 0);
    CHECK(csv_parse_time("abc", &ns) != 0);
    int64_t vals[] = {0, 1, 999999999, 1000000000, 123456789012345LL, -1, -1000000001LL};
    for (unsigned i = 0; i < sizeof vals / sizeof vals[0]; i++) {
        char buf[40];
        csv_format_time(buf, sizeof buf, vals[i]);
        CHECK(csv_parse_time(buf, &ns) == 0);
        CHECK(ns == vals[i]);
    }
}

static void test_queue_bounded_and_counted(void)
{
    sample_queue q;
    CHECK(sq_init(&q, 5) == 0); /* rounded up to 8 */
    fkfd_sample s = smp(1, 0, 0), out;
    for (int i = 0; i < 8; i++) {
        s.t_ns = i;
        CHECK(sq_push(&q, &s) == 0);
    }
    CHECK(sq_push(&q, &s) == -1);
    CHECK(q.dropped == 1);
    for (int i = 0; i < 8; i++) {
        CHECK(sq_pop(&q, &out) == 1);
        CHECK(out.t_ns == i);
    }
    CHECK(sq_pop(&q, &out) == 0);
    sq_free(&q);
}

int main(void)
{
    UNIT_RUN(test_block_index_is_floor);
    UNIT_RUN(test_late_ahead_full);
    UNIT_RUN(test_block_sorted_by_time_then_sensor);
    UNIT_RUN(test_large_block_sorted);
    UNIT_RUN(test_csv_time_exact);
    UNIT_RUN(test_queue_bounded_and_counted);
    return unit_summary("test_assembler");
}
