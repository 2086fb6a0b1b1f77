/*
 * gemm.cpp - the machine's peak for one instruction set: the best of 10
 * k x k Eigen matrix products on one core, 2k^3 flops each.  Built once per
 * instruction-set level (Makefile: peak_v3 with -march=x86-64-v3, peak_v4
 * with -march=x86-64-v4, PEAK_NAME naming it); core_bench runs each and
 * prints its line beside the peak of its own build.
 *
 *   peak_NAME [K]      prints "peak NAME: K x K product G GFLOP/s"
 *
 * A CPU without the level's features gets "peak NAME: unsupported" (and
 * exit 0) before any of its instructions runs: main itself is built for
 * the level, so the check comes first, in a function built without it.
 */
#include "../cpu_level.h"

#include <Eigen/Core>

#include <cstdio>
#include <cstdlib>
#include <ctime>

#ifndef PEAK_NAME
#define PEAK_NAME "base"
#endif

namespace {

double now_s()
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return double(ts.tv_sec) + 1e-9 * double(ts.tv_nsec);
}

double peak(int k)
{
    Eigen::MatrixXd A = Eigen::MatrixXd::Random(k, k), B = Eigen::MatrixXd::Random(k, k), C(k, k);
    double best = 1e9;
    for (int rep = 0; rep < 10; ++rep) {
        double t0 = now_s();
        C.noalias() = A * B;
        double t1 = now_s();
        if (t1 - t0 < best) best = t1 - t0;
    }
    return C(0, 0) == C(0, 0) ? 2.0 * k * k * k / best : 0.0;
}

} // namespace

int main(int argc, char **argv)
{
    if (!bench_level_supported()) {
        printf("peak %s: unsupported by this CPU\n", PEAK_NAME);
        return 0;
    }
    int k = argc > 1 ? atoi(argv[1]) : 1024;
    if (k < 16 || k > 8192) {
        fprintf(stderr, "usage: %s [K: 16 to 8192]\n", argv[0]);
        return 2;
    }
    printf("peak %s: %d x %d product %.2f GFLOP/s\n", PEAK_NAME, k, k, peak(k) / 1e9);
    return 0;
}
