/* arena.c - see arena.h */
#include "arena.h"

#include <assert.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

void arena_measure(arena *a)
{
    a->base = NULL;
    a->size = SIZE_MAX;
    a->used = 0;
    a->overflow = 0;
}

void arena_place(arena *a, void *mem, size_t size)
{
    a->base = mem;
    a->size = size;
    a->used = 0;
    a->overflow = 0;
}

void *arena_take(arena *a, size_t count, size_t size, size_t align)
{
    /* align comes from the code (sizeof, _Alignof), never from input */
    assert(align && !(align & (align - 1)) && align <= ARENA_MAX_ALIGN);
    if (a->overflow)
        return NULL;
    /* padding from the address, not the offset: a base off ARENA_MAX_ALIGN
     * then needs more than was measured and overflows, rather than
     * handing out a misaligned piece */
    uintptr_t at = (uintptr_t)a->base + a->used;
    size_t pad = (size_t)(-at & (align - 1));
    if (size && count > SIZE_MAX / size) {
        a->overflow = 1;
        return NULL;
    }
    size_t bytes = count * size;
    if (pad > a->size - a->used || bytes > a->size - a->used - pad) {
        a->overflow = 1;
        return NULL;
    }
    a->used += pad;
    void *p = a->base ? a->base + a->used : NULL;
    a->used += bytes;
    return p;
}

size_t arena_used(const arena *a)
{
    return a->overflow ? SIZE_MAX : a->used;
}

int arena_placing(const arena *a)
{
    return a->base != NULL && !a->overflow;
}

size_t arena_size_of(arena_layout_fn layout, void *ctx)
{
    arena a;
    arena_measure(&a);
    layout(&a, ctx);
    return arena_used(&a);
}

void *arena_alloc(arena_layout_fn layout, void *ctx, size_t *size)
{
    size_t bytes = arena_size_of(layout, ctx);
    if (bytes == SIZE_MAX)
        return NULL;
    void *mem = NULL;
    /* a layout of nothing still gets memory of its own to free */
    if (posix_memalign(&mem, ARENA_MAX_ALIGN, bytes ? bytes : 1) != 0)
        return NULL;
    memset(mem, 0, bytes);
    arena a;
    arena_place(&a, mem, bytes);
    layout(&a, ctx);
    /* the same code placed what it measured: anything else is a layout
     * that depends on more than its ctx */
    assert(!a.overflow && a.used == bytes);
    if (a.overflow) {
        free(mem);
        return NULL;
    }
    if (size)
        *size = bytes;
    return mem;
}
