/*
 * cpu_level.h - the x86-64 level a benchmark program was compiled for
 * (-march=x86-64-v3, -v4 or neither) and whether this CPU runs it: the
 * programs built per level (bench/peak/gemm.cpp, bench/core_bench.cpp)
 * say "unsupported" instead of dying of an illegal instruction.
 */
#ifndef FKFD_BENCH_CPU_LEVEL_H
#define FKFD_BENCH_CPU_LEVEL_H

#if defined(__AVX512F__)
#define BENCH_LEVEL "v4" /* FKF_ISA's name for it */
#elif defined(__AVX2__)
#define BENCH_LEVEL "v3"
#else
#define BENCH_LEVEL "baseline"
#endif

/* Compiled for the baseline, so that it runs before anything of the
 * level's does. */
__attribute__((target("arch=x86-64"))) static inline bool bench_level_supported()
{
    __builtin_cpu_init();
#if defined(__AVX512F__)
    return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
           __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("avx512dq");
#elif defined(__AVX2__)
    return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") && __builtin_cpu_supports("bmi2");
#else
    return true;
#endif
}

#endif
