/*
 * arena.h - one bump allocator for every fixed-size structure: measure,
 * then place.  A layout function takes its pieces from an arena; run once
 * with a measuring arena (no memory: it only adds up sizes and padding)
 * and once with a placing arena over one allocation of exactly that many
 * bytes, the same code decides both what is allocated and what
 * `fkfd --check` reports, so the two cannot drift apart.
 *
 * A layout function only assigns the pointers it takes (they are NULL
 * while measuring); it fills memory after placing.
 */
#ifndef FKFD_ARENA_H
#define FKFD_ARENA_H

#include <stddef.h>

/* The strictest alignment any piece asks for (the FKF core's arena: 64);
 * an arena's memory starts on it, so measured padding is placed padding. */
#define ARENA_MAX_ALIGN 64

typedef struct arena {
    unsigned char *base; /* NULL: measuring */
    size_t size;         /* bytes at base (measuring: no limit) */
    size_t used;         /* bytes taken so far, padding included */
    int overflow;        /* a piece did not fit or its size overflowed */
} arena;

void arena_measure(arena *a);
/* mem: size bytes aligned to ARENA_MAX_ALIGN */
void arena_place(arena *a, void *mem, size_t size);

/* count pieces of size bytes aligned to align (a power of two up to
 * ARENA_MAX_ALIGN).  The memory when placing; NULL when measuring, and
 * NULL with the overflow flag set when it does not fit: never memory
 * past the end. */
void *arena_take(arena *a, size_t count, size_t size, size_t align);
#define arena_array(a, type, count) ((type *)arena_take((a), (count), sizeof(type), _Alignof(type)))

/* Bytes taken; SIZE_MAX after an overflow. */
size_t arena_used(const arena *a);
int arena_placing(const arena *a);

/* The two passes.  layout takes its pieces from a; ctx is its own. */
typedef void (*arena_layout_fn)(arena *a, void *ctx);
/* Bytes layout takes; SIZE_MAX if its sizes overflow. */
size_t arena_size_of(arena_layout_fn layout, void *ctx);
/* Measure, allocate that many bytes (zeroed, ARENA_MAX_ALIGN-aligned; one
 * free() releases them), place.  The memory, or NULL when the sizes
 * overflow or there is no memory.  *size (if not NULL) gets the bytes. */
void *arena_alloc(arena_layout_fn layout, void *ctx, size_t *size);

#endif
