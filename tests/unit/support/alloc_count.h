/*
 * alloc_count.h - count heap allocations: interposes glibc's malloc,
 * calloc, realloc, memalign, aligned_alloc and posix_memalign (C++'s
 * operator new ends in malloc too) and counts the calls made while
 * `counting` is set, in `allocations`.  Include it in exactly one file
 * of a test binary.  Not under AddressSanitizer, which interposes the
 * same symbols: there ALLOC_COUNT is 0 and nothing is defined (a
 * sanitized build checks a step with Eigen's EIGEN_RUNTIME_NO_MALLOC).
 */
#ifndef FKFD_ALLOC_COUNT_H
#define FKFD_ALLOC_COUNT_H

#include <stddef.h>

#ifdef __SANITIZE_ADDRESS__
#define ALLOC_COUNT 0
#else
#define ALLOC_COUNT 1

extern void *__libc_malloc(size_t);
extern void *__libc_calloc(size_t, size_t);
extern void *__libc_realloc(void *, size_t);
extern void *__libc_memalign(size_t, size_t);

static volatile int counting;
static volatile long allocations;

void *malloc(size_t n)
{
    if (counting)
        allocations++;
    return __libc_malloc(n);
}

void *calloc(size_t a, size_t b)
{
    if (counting)
        allocations++;
    return __libc_calloc(a, b);
}

void *realloc(void *p, size_t n)
{
    if (counting)
        allocations++;
    return __libc_realloc(p, n);
}

void *memalign(size_t align, size_t n)
{
    if (counting)
        allocations++;
    return __libc_memalign(align, n);
}

void *aligned_alloc(size_t align, size_t n)
{
    return memalign(align, n);
}

int posix_memalign(void **p, size_t align, size_t n)
{
    *p = memalign(align, n);
    return *p ? 0 : 12; /* ENOMEM */
}
#endif

#endif
