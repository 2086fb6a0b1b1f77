/*
 * test_ring.c - the SPSC ring: first in, first out; a full ring refuses
 * and counts; slots filled and read in place; and two threads passing a
 * fixed number of items through a small ring, every one arriving once, in
 * order, within a time bound.
 */
#include "clock.h"
#include "ring.h"
#include "unit.h"

#include <pthread.h>
#include <stdint.h>
#include <string.h>

typedef struct item {
    uint64_t seq;
    uint32_t check;
    uint32_t pad;
} item;

static uint32_t check_of(uint64_t seq)
{
    return (uint32_t)(seq * 2654435761u) ^ 0xA5A5A5A5u;
}

static void test_order_and_full(void)
{
    spsc_ring r;
    CHECK(ring_init(&r, sizeof(item), 5) == 0);
    item it, out;
    /* several laps, so that the slot index wraps */
    uint64_t next_in = 0, next_out = 0;
    for (int lap = 0; lap < 4; lap++) {
        for (int i = 0; i < 5; i++) {
            it = (item){next_in, check_of(next_in), 0};
            CHECK(ring_push(&r, &it) == 0);
            next_in++;
        }
        /* exactly the capacity, not a power of two above it */
        it = (item){999, 0, 0};
        CHECK(ring_push(&r, &it) == -1);
        CHECK(ring_write_slot(&r) == NULL);
        CHECK(atomic_load(&r.dropped) == (uint64_t)(2 * lap + 2));
        for (int i = 0; i < 3; i++) {
            CHECK(ring_pop(&r, &out) == 1);
            CHECK(out.seq == next_out && out.check == check_of(next_out));
            next_out++;
        }
        while (ring_pop(&r, &out)) {
            CHECK(out.seq == next_out);
            next_out++;
        }
        CHECK(next_out == next_in);
        CHECK(ring_read_slot(&r) == NULL);
    }
    ring_free(&r);
    CHECK(ring_memory(sizeof(item), 5) == 5 * sizeof(item));
}

static void test_in_place(void)
{
    spsc_ring r;
    CHECK(ring_init(&r, sizeof(item), 2) == 0);
    /* the consumer keeps its slot while it reads it: the ring counts it
     * as taken until released */
    item *w = ring_write_slot(&r);
    CHECK(w != NULL);
    CHECK(ring_read_slot(&r) == NULL); /* not handed over before commit */
    w->seq = 7;
    ring_commit(&r);
    w = ring_write_slot(&r);
    CHECK(w != NULL);
    w->seq = 8;
    ring_commit(&r);
    const item *rd = ring_read_slot(&r);
    CHECK(rd != NULL && rd->seq == 7);
    CHECK(ring_write_slot(&r) == NULL && atomic_load(&r.dropped) == 1);
    ring_release(&r);
    w = ring_write_slot(&r);
    CHECK(w != NULL && (const item *)w == rd); /* the released slot */
    ring_commit(&r);
    rd = ring_read_slot(&r);
    CHECK(rd != NULL && rd->seq == 8);
    ring_release(&r);
    /* ring_slot reaches every slot, for filling them at creation */
    CHECK(ring_slot(&r, 0) != ring_slot(&r, 1));
    CHECK(ring_slot(&r, 2) == ring_slot(&r, 0));
    ring_free(&r);

    /* laid out in an arena: measured, then placed */
    arena m;
    arena_measure(&m);
    spsc_ring lr;
    ring_layout(&lr, &m, sizeof(item), 3);
    CHECK(lr.slots == NULL && ring_slot(&lr, 0) == NULL);
    CHECK(arena_used(&m) == 3 * sizeof(item));
}

/* 500000 items through 64 slots: every wrap many times over; the limit
 * is a hang guard, not a speed target (2 million in 30 s timed out on a
 * machine at load 6) */
#define STRESS_ITEMS 500000u
#define STRESS_SLOTS 64u
#define STRESS_LIMIT_NS (120 * CLOCK_NS_PER_S)

typedef struct stress {
    spsc_ring r;
    int64_t deadline;
    uint64_t pushed, refused;
    int timed_out;
} stress;

static void *producer(void *arg)
{
    stress *st = arg;
    for (uint64_t seq = 0; seq < STRESS_ITEMS;) {
        /* copies and in-place writes, alternately */
        int rc;
        if (seq & 1) {
            item *w = ring_write_slot(&st->r);
            if (w) {
                *w = (item){seq, check_of(seq), 0};
                ring_commit(&st->r);
            }
            rc = w ? 0 : -1;
        } else {
            item it = {seq, check_of(seq), 0};
            rc = ring_push(&st->r, &it);
        }
        if (rc == 0) {
            seq++;
            st->pushed++;
        } else {
            st->refused++;
            if ((st->refused & 1023) == 0 && clock_mono_ns() > st->deadline) {
                st->timed_out = 1;
                break;
            }
        }
    }
    return NULL;
}

static void test_two_threads(void)
{
    static stress st;
    memset(&st, 0, sizeof st);
    CHECK(ring_init(&st.r, sizeof(item), STRESS_SLOTS) == 0);
    st.deadline = clock_mono_ns() + STRESS_LIMIT_NS;
    pthread_t th;
    CHECK(pthread_create(&th, NULL, producer, &st) == 0);

    uint64_t expect = 0, bad = 0;
    while (expect < STRESS_ITEMS) {
        item out;
        int got;
        if (expect & 2) {
            const item *rd = ring_read_slot(&st.r);
            if (rd) {
                out = *rd;
                ring_release(&st.r);
            }
            got = rd != NULL;
        } else {
            got = ring_pop(&st.r, &out);
        }
        if (!got) {
            if (clock_mono_ns() > st.deadline)
                break;
            continue;
        }
        if (out.seq != expect || out.check != check_of(expect))
            bad++;
        expect = out.seq + 1;
    }
    pthread_join(th, NULL);
    item extra;
    int leftover = ring_pop(&st.r, &extra);
    /* every refusal was counted as a drop, and the producer retried it */
    uint64_t dropped = atomic_load(&st.r.dropped);
    ring_free(&st.r);
    CHECK(!st.timed_out && expect == STRESS_ITEMS);
    CHECK(bad == 0 && !leftover);
    CHECK(st.pushed == STRESS_ITEMS && dropped == st.refused);
}

int main(void)
{
    UNIT_RUN(test_order_and_full);
    UNIT_RUN(test_in_place);
    UNIT_RUN(test_two_threads);
    return unit_summary("test_ring");
}
