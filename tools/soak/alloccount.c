/*
 * alloccount.c - an LD_PRELOAD library that counts heap allocations per
 * thread, for tools/soak.py: LD_PRELOAD=build/plain/tools/soak/alloccount.so
 * FKFD_ALLOC_COUNTS=FILE fkfd ...
 *
 * Every malloc, calloc, realloc, memalign, aligned_alloc, posix_memalign,
 * valloc and pvalloc call (C++'s operator new ends in malloc) adds one to
 * its thread's slot.  The slots live in FILE, mapped shared, so that the
 * soak reads them at any moment without asking the process anything:
 *
 *   u64 magic "FKALLOC1" | u64 slots | slots x { i64 tid; i64 count }
 *
 * (a thread's kernel id; /proc/PID/task/TID/comm names it: fkfd names its
 * threads).  Counting takes no lock and allocates nothing; the slot index
 * is thread-local in the initial-exec model, which needs no allocation on
 * first use either.  A thread beyond the slots counts in the last one.
 * Without FKFD_ALLOC_COUNTS, or before it is mapped, nothing is counted.
 */
#ifndef _GNU_SOURCE
#define _GNU_SOURCE
#endif
#include <fcntl.h>
#include <stdatomic.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/syscall.h>
#include <unistd.h>

extern void *__libc_malloc(size_t);
extern void *__libc_calloc(size_t, size_t);
extern void *__libc_realloc(void *, size_t);
extern void *__libc_memalign(size_t, size_t);

#define SLOTS 256

typedef struct slot {
    _Atomic int64_t tid;
    _Atomic int64_t count;
} slot;

typedef struct counts {
    char magic[8];
    uint64_t slots;
    slot slot[SLOTS];
} counts;

static counts *map;
static _Atomic int used;
static __thread int mine __attribute__((tls_model("initial-exec"))) = -1;

__attribute__((constructor)) static void open_counts(void)
{
    const char *path = getenv("FKFD_ALLOC_COUNTS");
    if (!path || !*path)
        return;
    int fd = open(path, O_RDWR | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (fd < 0)
        return;
    if (ftruncate(fd, sizeof(counts)) == 0) {
        void *p = mmap(NULL, sizeof(counts), PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0);
        if (p != MAP_FAILED) {
            counts *c = p;
            c->slots = SLOTS;
            memcpy(c->magic, "FKALLOC1", 8);
            map = c;
        }
    }
    close(fd);
}

static void count(void)
{
    counts *c = map;
    if (!c)
        return;
    if (mine < 0) {
        int i = atomic_fetch_add(&used, 1);
        mine = i < SLOTS ? i : SLOTS - 1;
        atomic_store(&c->slot[mine].tid, (int64_t)syscall(SYS_gettid));
    }
    atomic_fetch_add_explicit(&c->slot[mine].count, 1, memory_order_relaxed);
}

void *malloc(size_t n)
{
    count();
    return __libc_malloc(n);
}

void *calloc(size_t a, size_t b)
{
    count();
    return __libc_calloc(a, b);
}

void *realloc(void *p, size_t n)
{
    count();
    return __libc_realloc(p, n);
}

void *memalign(size_t align, size_t n)
{
    count();
    return __libc_memalign(align, n);
}

void *aligned_alloc(size_t align, size_t n)
{
    return memalign(align, n);
}

int posix_memalign(void **p, size_t align, size_t n)
{
    void *q = memalign(align, n);
    if (!q)
        return 12; /* ENOMEM */
    *p = q;
    return 0;
}

void *valloc(size_t n)
{
    return memalign((size_t)sysconf(_SC_PAGESIZE), n);
}

void *pvalloc(size_t n)
{
    size_t page = (size_t)sysconf(_SC_PAGESIZE);
    return memalign(page, (n + page - 1) / page * page);
}
