/*
 * core_bench.cpp - benchmark of the FKF numerical core against the two
 * references a user would otherwise write: a dense augmented-state Kalman
 * filter on [s; c] and a dense stacked batch least-squares over the window.
 *
 *   build/bench/bench/core_bench OUTDIR [--quick] [--only N,SENSORS]
 *
 * --quick: smaller sizes and budgets (a smoke run of a few seconds);
 * --only: one (n, sensors) pair.  FKF_BENCH_ALLOC_TRACE=1 in the environment
 * prints the call sites of any heap allocation made inside fkf_step.
 *
 * Prints a table and writes OUTDIR/core.csv.  See the header comment of
 * main() for what is measured and how long it runs.
 *
 * Model of every configuration (shared/design/fkf-math.md): n process states
 * with a random stable A (spectral norm 0.95), random SPD Q, P0 = I; one bias
 * per sensor (m = sensors), c_sigma = 1; every sensor reports every block;
 * even-numbered sensors measure one state, odd-numbered ones a random
 * combination.  Measurements come from a simulated truth (s_t = A s_(t-1) + w,
 * z = h's + c_k + v) with constant true biases drawn from the prior
 * (truncated at 3 sigma).
 *
 * Heap allocations inside fkf_step are counted by replacing malloc & co
 * (forwarding to glibc's __libc_* entry points) and the global operator
 * new/delete in this file; counting is on only around fkf_step.
 */
#include "cpu_level.h"
#include "fkf.h"

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/SVD>

#include <algorithm>
#include <cerrno>
#include <cstdarg>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <new>
#include <random>
#include <string>
#include <vector>

#include <dlfcn.h>
#include <pthread.h>
#include <sys/stat.h>
#include <time.h>

/* ------------------------------------------------------------------------ */
/* Allocation counting                                                        */
/* ------------------------------------------------------------------------ */

extern "C" {
void *__libc_malloc(size_t size);
void *__libc_calloc(size_t nmemb, size_t size);
void *__libc_realloc(void *ptr, size_t size);
void __libc_free(void *ptr);
void *__libc_memalign(size_t alignment, size_t size);
}

namespace {
volatile int g_count_on = 0;          /* set only around fkf_step */
volatile unsigned long g_allocs = 0;  /* malloc/calloc/realloc/memalign/new */
volatile unsigned long g_frees = 0;

/* FKF_BENCH_ALLOC_TRACE=1: remember where the counted allocations came from
 * (return address of malloc / operator new), printed at the end for addr2line. */
int g_trace = 0;
const int kMaxSites = 32;
void *g_site[kMaxSites];
unsigned long g_site_count[kMaxSites];
int g_nsites = 0;

void note_site(void *ra)
{
    for (int i = 0; i < g_nsites; ++i)
        if (g_site[i] == ra) { ++g_site_count[i]; return; }
    if (g_nsites < kMaxSites) {
        g_site[g_nsites] = ra;
        g_site_count[g_nsites++] = 1;
    }
}

#define COUNT_ALLOC(ra)                                   \
    do {                                                  \
        if (g_count_on) {                                 \
            g_allocs = g_allocs + 1;                      \
            if (g_trace) note_site(ra);                   \
        }                                                 \
    } while (0)
inline void count_free(void *p) { if (p && g_count_on) g_frees = g_frees + 1; }
} // namespace

extern "C" void *malloc(size_t size) __THROW
{
    COUNT_ALLOC(__builtin_return_address(0));
    return __libc_malloc(size);
}

extern "C" void *calloc(size_t nmemb, size_t size) __THROW
{
    COUNT_ALLOC(__builtin_return_address(0));
    return __libc_calloc(nmemb, size);
}

extern "C" void *realloc(void *ptr, size_t size) __THROW
{
    COUNT_ALLOC(__builtin_return_address(0));
    return __libc_realloc(ptr, size);
}

extern "C" void free(void *ptr) __THROW
{
    count_free(ptr);
    __libc_free(ptr);
}

extern "C" void *aligned_alloc(size_t alignment, size_t size) __THROW
{
    COUNT_ALLOC(__builtin_return_address(0));
    return __libc_memalign(alignment, size);
}

extern "C" void *memalign(size_t alignment, size_t size) __THROW
{
    COUNT_ALLOC(__builtin_return_address(0));
    return __libc_memalign(alignment, size);
}

extern "C" void *valloc(size_t size) __THROW
{
    COUNT_ALLOC(__builtin_return_address(0));
    return __libc_memalign(4096, size);
}

extern "C" int posix_memalign(void **memptr, size_t alignment, size_t size) __THROW
{
    if (alignment < sizeof(void *) || (alignment & (alignment - 1)) != 0)
        return EINVAL;
    COUNT_ALLOC(__builtin_return_address(0));
    void *p = __libc_memalign(alignment, size);
    if (!p && size) return ENOMEM;
    *memptr = p;
    return 0;
}

namespace {
void *new_impl(size_t size, void *ra)
{
    COUNT_ALLOC(ra);
    void *p = __libc_malloc(size ? size : 1);
    if (!p) throw std::bad_alloc();
    return p;
}
void *new_aligned_impl(size_t size, std::align_val_t al, void *ra)
{
    COUNT_ALLOC(ra);
    size_t a = static_cast<size_t>(al);
    if (a < sizeof(void *)) a = sizeof(void *);
    void *p = __libc_memalign(a, size ? size : 1);
    if (!p) throw std::bad_alloc();
    return p;
}
void delete_impl(void *p) noexcept
{
    count_free(p);
    __libc_free(p);
}
} // namespace

void *operator new(size_t size) { return new_impl(size, __builtin_return_address(0)); }
void *operator new[](size_t size) { return new_impl(size, __builtin_return_address(0)); }
void *operator new(size_t size, const std::nothrow_t &) noexcept
{
    try { return new_impl(size, __builtin_return_address(0)); } catch (...) { return nullptr; }
}
void *operator new[](size_t size, const std::nothrow_t &) noexcept
{
    try { return new_impl(size, __builtin_return_address(0)); } catch (...) { return nullptr; }
}
void *operator new(size_t size, std::align_val_t al) { return new_aligned_impl(size, al, __builtin_return_address(0)); }
void *operator new[](size_t size, std::align_val_t al) { return new_aligned_impl(size, al, __builtin_return_address(0)); }
void *operator new(size_t size, std::align_val_t al, const std::nothrow_t &) noexcept
{
    try { return new_aligned_impl(size, al, __builtin_return_address(0)); } catch (...) { return nullptr; }
}
void *operator new[](size_t size, std::align_val_t al, const std::nothrow_t &) noexcept
{
    try { return new_aligned_impl(size, al, __builtin_return_address(0)); } catch (...) { return nullptr; }
}
void operator delete(void *p) noexcept { delete_impl(p); }
void operator delete[](void *p) noexcept { delete_impl(p); }
void operator delete(void *p, size_t) noexcept { delete_impl(p); }
void operator delete[](void *p, size_t) noexcept { delete_impl(p); }
void operator delete(void *p, const std::nothrow_t &) noexcept { delete_impl(p); }
void operator delete[](void *p, const std::nothrow_t &) noexcept { delete_impl(p); }
void operator delete(void *p, std::align_val_t) noexcept { delete_impl(p); }
void operator delete[](void *p, std::align_val_t) noexcept { delete_impl(p); }
void operator delete(void *p, size_t, std::align_val_t) noexcept { delete_impl(p); }
void operator delete[](void *p, size_t, std::align_val_t) noexcept { delete_impl(p); }
void operator delete(void *p, std::align_val_t, const std::nothrow_t &) noexcept { delete_impl(p); }
void operator delete[](void *p, std::align_val_t, const std::nothrow_t &) noexcept { delete_impl(p); }

/* ------------------------------------------------------------------------ */
/* Helpers                                                                    */
/* ------------------------------------------------------------------------ */

namespace {

using Eigen::MatrixXd;
using Eigen::VectorXd;
using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

const uint64_t kSeed = 20240917u;
/* per FKF instance (each configuration runs two, snooping off and on, on a
 * machine shared with other work): a larger one is skipped, saying so */
const size_t kMemBudget = size_t(2) << 30;
const double kBatchMaxBytes = 200e6;             /* normal matrix limit */
const double kBatchMaxSeconds = 2.0;             /* one solve */

double now_s()
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return double(ts.tv_sec) + 1e-9 * double(ts.tv_nsec);
}

std::string fmt(const char *f, ...) __attribute__((format(printf, 1, 2)));
std::string fmt(const char *f, ...)
{
    char buf[512];
    va_list ap;
    va_start(ap, f);
    vsnprintf(buf, sizeof buf, f, ap);
    va_end(ap);
    return buf;
}

double median_of(std::vector<double> v)
{
    if (v.empty()) return NAN;
    std::sort(v.begin(), v.end());
    size_t k = v.size();
    return (k % 2) ? v[k / 2] : 0.5 * (v[k / 2 - 1] + v[k / 2]);
}

/* nearest-rank percentile */
double pct_of(std::vector<double> v, double p)
{
    if (v.empty()) return NAN;
    std::sort(v.begin(), v.end());
    size_t r = size_t(std::ceil(p * double(v.size())));
    if (r < 1) r = 1;
    if (r > v.size()) r = v.size();
    return v[r - 1];
}

std::string loadavg()
{
    FILE *fp = fopen("/proc/loadavg", "r");
    if (!fp) return "?";
    char buf[128] = {0};
    if (!fgets(buf, sizeof buf, fp)) buf[0] = 0;
    fclose(fp);
    std::string s(buf);
    while (!s.empty() && (s.back() == '\n' || s.back() == ' ')) s.pop_back();
    return s;
}

double mem_available_bytes()
{
    FILE *fp = fopen("/proc/meminfo", "r");
    if (!fp) return 1e300;
    char line[256];
    double kb = -1;
    while (fgets(line, sizeof line, fp)) {
        if (sscanf(line, "MemAvailable: %lf kB", &kb) == 1) break;
    }
    fclose(fp);
    return kb > 0 ? kb * 1024.0 : 1e300;
}

/* ------------------------------------------------------------------------ */
/* Problem and simulated truth                                                */
/* ------------------------------------------------------------------------ */

struct Problem {
    int n = 0, m = 0;            /* states, sensors (= biases = rows) */
    RowMat A, Q, P0, H;          /* H: m x n, row k is sensor k's h */
    MatrixXd Ae, LQ;             /* column-major copies; chol(Q) */
    std::vector<double> x0, c_sigma, sigma, c_true;
    uint64_t seed = 0;
};

Problem make_problem(int n, int m)
{
    Problem p;
    p.n = n;
    p.m = m;
    p.seed = kSeed ^ (uint64_t(n) << 32) ^ (uint64_t(m) << 8);
    std::mt19937_64 rng(p.seed);
    std::normal_distribution<double> N01(0.0, 1.0);
    std::uniform_real_distribution<double> U(0.0, 1.0);

    MatrixXd G(n, n);
    for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j) G(i, j) = N01(rng);
    double s0 = Eigen::JacobiSVD<MatrixXd>(G).singularValues()(0);
    p.Ae = (0.95 / s0) * G;      /* ||A||_2 = 0.95: stable */
    p.A = p.Ae;

    MatrixXd B(n, n);
    for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j) B(i, j) = N01(rng);
    MatrixXd Qe = (0.1 / n) * (B * B.transpose()) + 0.01 * MatrixXd::Identity(n, n);
    Qe = 0.5 * (Qe + Qe.transpose());
    p.Q = Qe;
    p.LQ = Qe.llt().matrixL();
    p.P0 = MatrixXd::Identity(n, n);
    p.x0.assign(size_t(n), 0.0);

    p.H = RowMat::Zero(m, n);
    for (int k = 0; k < m; ++k) {
        if (k % 2 == 0) {
            p.H(k, (k / 2) % n) = 1.0;
        } else {
            for (int j = 0; j < n; ++j) p.H(k, j) = N01(rng) / std::sqrt(double(n));
        }
    }
    p.c_sigma.assign(size_t(m), 1.0);
    p.sigma.resize(size_t(m));
    p.c_true.resize(size_t(m));
    for (int k = 0; k < m; ++k) {
        p.sigma[size_t(k)] = 0.05 + 0.15 * U(rng);
        /* from the prior, truncated at 3 sigma: a bias far outside its
         * prior is rejected by data snooping from its first block on and,
         * getting no data, stays rejected (a sensor fault by design), which
         * would muddle the false-alarm accounting of the snooping column */
        double c;
        do c = N01(rng); while (std::fabs(c) > 3.0);
        p.c_true[size_t(k)] = p.c_sigma[size_t(k)] * c;
    }
    return p;
}

struct Sim {
    const Problem &p;
    std::mt19937_64 rng;
    std::normal_distribution<double> N01{0.0, 1.0};
    VectorXd s, w, z;
    Sim(const Problem &pr, uint64_t seed) : p(pr), rng(seed)
    {
        s.resize(p.n);
        for (int i = 0; i < p.n; ++i) s(i) = N01(rng); /* s_0 ~ N(0, P0 = I) */
        w.resize(p.n);
        z.resize(p.m);
    }
    /* advance the truth one block and draw this block's measurements */
    void next()
    {
        for (int i = 0; i < p.n; ++i) w(i) = N01(rng);
        s = p.Ae * s + p.LQ * w;
        for (int k = 0; k < p.m; ++k) {
            double hs = p.H.row(k).dot(s.transpose());
            z(k) = hs + p.c_true[size_t(k)] + p.sigma[size_t(k)] * N01(rng);
        }
    }
};

/* ------------------------------------------------------------------------ */
/* FKF via the C API                                                          */
/* ------------------------------------------------------------------------ */

fkf_model make_model(const Problem &p, uint32_t window, double lambda, bool snoop)
{
    fkf_model mo;
    fkf_model_init(&mo);
    mo.n_states = uint32_t(p.n);
    mo.n_cal = uint32_t(p.m);
    mo.n_sensors = uint32_t(p.m);
    mo.max_rows = uint32_t(p.m);
    mo.max_terms = 1;
    mo.dynamics = FKF_DYNAMIC;
    mo.A = p.A.data();
    mo.Q = p.Q.data();
    mo.x0 = p.x0.data();
    mo.P0 = p.P0.data();
    mo.c0 = nullptr;
    mo.c_sigma = p.c_sigma.data();
    mo.window = window;
    if (window == 0) mo.forgetting = lambda;
    if (!snoop) mo.snoop_threshold = 0.0;
    return mo;
}

struct Rows {
    std::vector<fkf_row> rows;
    std::vector<fkf_term> terms;
    explicit Rows(const Problem &p) : rows(size_t(p.m)), terms(size_t(p.m))
    {
        for (int k = 0; k < p.m; ++k) {
            fkf_term &t = terms[size_t(k)];
            t.col = uint32_t(k);
            t.kind = FKF_TERM_LINEAR;
            t.coef = 1.0;
            fkf_row &r = rows[size_t(k)];
            r.sensor = uint32_t(k);
            r.value = 0.0;
            r.sigma = p.sigma[size_t(k)];
            r.h = p.H.data() + size_t(k) * size_t(p.n);
            r.n_terms = 1;
            r.terms = &t;
        }
    }
    void set(const VectorXd &z)
    {
        for (size_t k = 0; k < rows.size(); ++k) rows[k].value = z(Eigen::Index(k));
    }
};

struct Budget {
    double warm_s = 6.0;       /* most warm-up time (both filters) */
    double min_time_s = 0.3;   /* timed: at least this long (primary) ... */
    int min_steps = 30;        /* ... and at least this many steps */
    int max_steps = 2000;      /* at most this many */
    double hard_s = 6.0;       /* stop once past this with >= 10 steps */
};

/* Timing of one filter instance. */
struct FkfTiming {
    double med_us = NAN, p99_us = NAN, allocs_per_step = NAN, frees_per_step = NAN;
    double rej_per_step = NAN;
    uint64_t resums = 0;
    uint64_t low_rank = 0;     /* timed steps whose window solve was a low-rank update */
    double w2_mean = NAN;      /* mean w^2 over testable used rows (1 if Qvv is right) */
    double w_exceed = NAN;     /* fraction of testable rows with |w| > threshold */
};

struct FkfResult {
    bool ran = false;
    std::string note;
    size_t bytes = 0;
    int warm = 0, timed = 0;
    bool filled = false;
    FkfTiming plain;   /* snooping off: the estimator and its statistics */
    FkfTiming snoop;   /* snooping on (model default threshold): the daemon's setting */
};

/*
 * One configuration (window or forgetting): two filters on the same data in
 * lockstep, [0] with snoop_threshold = 0 (the primary numbers: the same work
 * as the references plus the row statistics), [1] with the default data
 * snooping, whose cost depends on how many rows it rejects (a re-solve each).
 */
struct FkfInst {
    uint32_t window = 0;
    fkf_model mo[2];
    fkf *f[2] = {nullptr, nullptr};
    Sim sim;
    FkfResult res;
    int warm_target = 0;
    bool warming = true, timing = false;
    fkf_counters c0[2];
    std::vector<double> dt[2];
    unsigned long allocs[2] = {0, 0}, frees[2] = {0, 0};
    uint64_t rejected[2] = {0, 0};
    double w2[2] = {0, 0}, nw[2] = {0, 0}, nexc[2] = {0, 0};
    double t_total = 0, t_both = 0;
    FkfInst(const Problem &p, uint32_t w, double lambda)
        : window(w), sim(p, p.seed + 1000003u * (w + 1))
    {
        mo[0] = make_model(p, w, lambda, false);
        mo[1] = make_model(p, w, lambda, true);
    }
    ~FkfInst()
    {
        for (fkf *x : f)
            if (x) fkf_destroy(x);
    }
    FkfInst(const FkfInst &) = delete;
    FkfInst &operator=(const FkfInst &) = delete;
};

/* Step both filters of an instance on its next block; time and count when
 * timing.  Returns false (and notes why) on an error. */
bool inst_step(const Problem &p, FkfInst &in, Rows &rows, std::vector<fkf_row_result> &rr, double thr)
{
    in.sim.next();
    rows.set(in.sim.z);
    fkf_summary sum;
    double d[2];
    for (int i = 0; i < 2; ++i) {
        unsigned long a0 = g_allocs, f0 = g_frees;
        double t0 = now_s();
        if (in.timing) g_count_on = 1;
        int rc = fkf_step(in.f[i], rows.rows.data(), uint32_t(p.m), &sum);
        g_count_on = 0;
        double t1 = now_s();
        if (rc != FKF_OK) {
            in.res.note = fmt("%s step %d (%s): %s", in.timing ? "timed" : "warm-up",
                              in.res.warm + int(in.dt[0].size()), i ? "snoop" : "plain", fkf_strerror(rc));
            return false;
        }
        d[i] = t1 - t0;
        if (!in.timing) continue;
        in.allocs[i] += g_allocs - a0;
        in.frees[i] += g_frees - f0;
        in.rejected[i] += sum.rows_rejected;
        /* consistency of the row statistics (outside the timing) */
        if (fkf_get_rows(in.f[i], rr.data(), uint32_t(p.m)) == FKF_OK) {
            for (const fkf_row_result &q : rr) {
                if (q.reason != FKF_ROW_USED || q.mdb < 0) continue;
                in.w2[i] += q.w * q.w;
                in.nw[i] += 1;
                if (std::fabs(q.w) > thr) in.nexc[i] += 1;
            }
        }
    }
    if (in.timing) {
        for (int i = 0; i < 2; ++i) in.dt[i].push_back(d[i]);
        in.t_total += d[0];
        in.t_both += d[0] + d[1];
    } else {
        ++in.res.warm;
    }
    return true;
}

void inst_finish(FkfInst &in)
{
    FkfResult &res = in.res;
    res.timed = int(in.dt[0].size());
    if (res.timed == 0) return;
    res.ran = true;
    for (int i = 0; i < 2; ++i) {
        fkf_counters c1;
        fkf_get_counters(in.f[i], &c1);
        FkfTiming &t = i ? res.snoop : res.plain;
        t.med_us = 1e6 * median_of(in.dt[i]);
        t.p99_us = 1e6 * pct_of(in.dt[i], 0.99);
        t.allocs_per_step = double(in.allocs[i]) / res.timed;
        t.frees_per_step = double(in.frees[i]) / res.timed;
        t.rej_per_step = double(in.rejected[i]) / res.timed;
        t.resums = c1.resums - in.c0[i].resums;
        t.low_rank = c1.low_rank - in.c0[i].low_rank;
        if (in.nw[i] > 0) {
            t.w2_mean = in.w2[i] / in.nw[i];
            t.w_exceed = in.nexc[i] / in.nw[i];
        }
    }
    res.filled = in.window == 0 || res.warm >= int(in.window);
    if (in.window && !res.filled && res.note.empty())
        res.note = fmt("window not full (%d of %u blocks before timing)", res.warm, in.window);
}

/*
 * All windows of one (n, sensors) at once, round-robin, so that load from
 * other work on the machine falls on every window alike (the flat-in-W
 * comparison).  Each instance has its own simulated truth.
 * Warm-up: W + 10 blocks (forgetting: 200) per instance, while the group's
 * warm-up time stays below warm_s per instance (at least 5 blocks each).
 * Timing: per instance until >= min_steps and >= min_time_s of its primary
 * filter, or max_steps, or (>= 10 steps and hard_s for both filters).
 */
std::vector<FkfResult> run_fkf_group(const Problem &p, const std::vector<uint32_t> &windows, double lambda,
                                     const Budget &b)
{
    std::vector<std::unique_ptr<FkfInst>> insts;
    for (uint32_t w : windows) insts.emplace_back(new FkfInst(p, w, lambda));
    double avail = mem_available_bytes(), need = 0;
    for (auto &ip : insts) {
        FkfInst &in = *ip;
        in.res.bytes = fkf_memory_size(&in.mo[0]);
        in.warming = in.timing = false;
        if (in.res.bytes == 0) {
            in.res.note = fmt("model invalid: %s", fkf_strerror(fkf_model_check(&in.mo[0])));
            continue;
        }
        if (in.res.bytes > kMemBudget) {
            in.res.note = fmt("skipped: memory %.2f GiB > budget %.0f GiB per filter",
                              double(in.res.bytes) / double(1u << 30), double(kMemBudget) / double(1u << 30));
            continue;
        }
        if (need + 2.0 * double(in.res.bytes) > 0.7 * avail) {
            in.res.note = fmt("skipped: memory %.2f GiB x 2 filters: not available",
                              double(in.res.bytes) / double(1u << 30));
            continue;
        }
        bool ok = true;
        for (int i = 0; i < 2 && ok; ++i) {
            int rc = fkf_create(&in.mo[i], nullptr, 0, &in.f[i]);
            if (rc != FKF_OK) {
                in.res.note = fmt("fkf_create: %s", fkf_strerror(rc));
                in.f[i] = nullptr;
                ok = false;
            }
        }
        if (!ok) continue;
        need += 2.0 * double(in.res.bytes);
        in.warm_target = in.window ? int(in.window) + 10 : 200;
        in.warming = true;
    }
    Rows rows(p);
    std::vector<fkf_row_result> rr(size_t(p.m));
    const double thr = [] { fkf_model mm; fkf_model_init(&mm); return mm.snoop_threshold; }();
    int n_live = 0;
    for (auto &ip : insts) n_live += ip->warming;

    /* warm-up, round-robin */
    const double t_start = now_s(), warm_budget = b.warm_s * std::max(n_live, 1);
    for (;;) {
        bool any = false;
        const bool over = now_s() - t_start > warm_budget;
        for (auto &ip : insts) {
            FkfInst &in = *ip;
            if (!in.warming) continue;
            if (in.res.warm >= in.warm_target || (over && in.res.warm >= std::min(in.warm_target, 5))) {
                in.warming = false;
                in.timing = true;
                for (int i = 0; i < 2; ++i) fkf_get_counters(in.f[i], &in.c0[i]);
                in.dt[0].reserve(size_t(b.max_steps));
                in.dt[1].reserve(size_t(b.max_steps));
                continue;
            }
            any = true;
            if (!inst_step(p, in, rows, rr, thr)) in.warming = false;
        }
        if (!any) break;
    }
    /* timed steps, round-robin */
    for (;;) {
        bool any = false;
        for (auto &ip : insts) {
            FkfInst &in = *ip;
            if (!in.timing) continue;
            int k = int(in.dt[0].size());
            if ((k >= b.min_steps && in.t_total >= b.min_time_s) || k >= b.max_steps ||
                (k >= 10 && in.t_both >= b.hard_s)) {
                in.timing = false;
                continue;
            }
            any = true;
            if (!inst_step(p, in, rows, rr, thr)) in.timing = false;
        }
        if (!any) break;
    }
    std::vector<FkfResult> out;
    for (auto &ip : insts) {
        inst_finish(*ip);
        out.push_back(ip->res);
    }
    return out;
}

/* ------------------------------------------------------------------------ */
/* Reference 1: dense augmented-state Kalman filter on [s; c]                 */
/* ------------------------------------------------------------------------ */

/* What both dense references start from: H = [H_s | F] (F: one bias per
 * sensor), the prior P of [s; c], a = 0, the rows' variances. */
struct DenseStart {
    int n, m, N;
    MatrixXd H, P;
    VectorXd a, Rdiag;
    explicit DenseStart(const Problem &p) : n(p.n), m(p.m), N(p.n + p.m)
    {
        H = MatrixXd::Zero(m, N);
        H.leftCols(n) = MatrixXd(p.H);
        H.rightCols(m) = MatrixXd::Identity(m, m);
        P = MatrixXd::Zero(N, N);
        P.topLeftCorner(n, n) = MatrixXd(p.P0);
        a = VectorXd::Zero(N);
        Rdiag.resize(m);
        for (int k = 0; k < m; ++k) {
            P(n + k, n + k) = p.c_sigma[size_t(k)] * p.c_sigma[size_t(k)];
            Rdiag(k) = p.sigma[size_t(k)] * p.sigma[size_t(k)];
        }
    }
};

/* Written as a user would: dense Fa, Qa, H = [H_s | F], full P of size n+m,
 * all r rows at once, K via LLT of S, Joseph form update. */
struct DenseKF : DenseStart {
    MatrixXd Fa, Qa;
    explicit DenseKF(const Problem &p) : DenseStart(p)
    {
        Fa = MatrixXd::Identity(N, N);
        Fa.topLeftCorner(n, n) = p.Ae;
        Qa = MatrixXd::Zero(N, N);
        Qa.topLeftCorner(n, n) = MatrixXd(p.Q);
    }
    bool step(const VectorXd &z)
    {
        /* predict */
        a = Fa * a;
        P = Fa * P * Fa.transpose() + Qa;
        /* update */
        MatrixXd PHt = P * H.transpose();
        MatrixXd S = H * PHt;
        S.diagonal() += Rdiag;
        Eigen::LLT<MatrixXd> llt(S);
        if (llt.info() != Eigen::Success) return false;
        MatrixXd K = llt.solve(PHt.transpose()).transpose();
        a += K * (z - H * a);
        MatrixXd IKH = MatrixXd::Identity(N, N) - K * H;
        P = IKH * P * IKH.transpose() + K * Rdiag.asDiagonal() * K.transpose();
        return true;
    }
};

/* The same filter written by a user who knows that the biases are
 * constants: the prediction touches only the state block (P_ss = A P_ss A'
 * + Q, P_sc = A P_sc; P_cc and the zero process noise of the biases are
 * left alone), the update is the plain P - K S K' form (symmetrised).  The
 * fairer dense reference ("dense, constant biases" in the tables). */
struct DenseKFc : DenseStart {
    MatrixXd A, Q;
    explicit DenseKFc(const Problem &p) : DenseStart(p)
    {
        A = p.Ae;
        Q = MatrixXd(p.Q);
    }
    bool step(const VectorXd &z)
    {
        a.head(n) = A * a.head(n);
        MatrixXd Pss = A * P.topLeftCorner(n, n) * A.transpose() + Q;
        P.topLeftCorner(n, n) = Pss;
        MatrixXd Psc = A * P.topRightCorner(n, m);
        P.topRightCorner(n, m) = Psc;
        P.bottomLeftCorner(m, n) = Psc.transpose();
        MatrixXd PHt = P * H.transpose();
        MatrixXd S = H * PHt;
        S.diagonal() += Rdiag;
        Eigen::LLT<MatrixXd> llt(S);
        if (llt.info() != Eigen::Success) return false;
        MatrixXd Kt = llt.solve(PHt.transpose()); /* K' */
        a += Kt.transpose() * (z - H * a);
        P.noalias() -= PHt * Kt;
        MatrixXd Ps = 0.5 * (P + P.transpose());
        P = Ps;
        return true;
    }
};

/* Floating-point operations of one step of each dense reference, counted
 * from the operations as written (a multiply-add = 2; LLT m^3/3; a
 * triangular solve with k right-hand sides m^2 k).  The FKF's GFLOP/s are
 * "dense-equivalent": DenseKF's count over the FKF's time (the rate a
 * dense filter would need to match it), not the FKF's own operations. */
double dense_flops(int n, int m)
{
    double N = n + m, r = m;
    return 2 * N * N                     /* Fa a */
           + 4 * N * N * N + N * N       /* Fa P Fa' + Qa */
           + 2 * N * N * r               /* P H' */
           + 2 * r * r * N               /* H (P H') */
           + r * r * r / 3               /* LLT of S */
           + 2 * r * r * N               /* K: two triangular solves */
           + 4 * r * N                   /* innovation, a += K v */
           + 2 * N * N * r + N           /* I - K H */
           + 4 * N * N * N               /* (I - KH) P (I - KH)' */
           + 2 * N * N * r + N * r;      /* K R K' */
}

struct DenseResult {
    bool ran = false;
    std::string note;
    double med_us = NAN;
    int warm = 0, timed = 0;
    double check_rel = NAN;    /* FKF (unbounded, lambda = 1) vs dense KF */
};

template <class KF>
DenseResult run_dense(const Problem &p, double quick)
{
    DenseResult res;
    KF kf(p);
    /* the same data through an FKF with an unbounded memory (lambda = 1)
     * and no snooping: it must reproduce the dense KF (fkf-math.md test 2) */
    fkf_model mo = make_model(p, 0, 1.0, false);
    fkf *f = nullptr;
    int rc = fkf_create(&mo, nullptr, 0, &f);
    if (rc != FKF_OK) {
        res.note = fmt("check fkf_create: %s", fkf_strerror(rc));
        f = nullptr;
    }
    Sim sim(p, p.seed + 77u);
    Rows rows(p);
    fkf_summary sum;
    bool check_ok = f != nullptr;

    std::vector<double> dt;
    int warm_target = 2;
    double t_total = 0;
    const double min_time = 0.5 * quick, hard = 3.0 * quick;
    for (int it = 0;; ++it) {
        bool warm = it < warm_target;
        if (!warm) {
            int k = int(dt.size());
            if (k >= 300) break;
            if (k >= 5 && t_total >= min_time) break;
            if (k >= 3 && t_total >= hard) break;
        }
        sim.next();
        double t0 = now_s();
        bool ok = kf.step(sim.z);
        double t1 = now_s();
        if (!ok) {
            res.note = "dense KF: S not positive definite";
            break;
        }
        if (warm) {
            ++res.warm;
            if (it == 0 && t1 - t0 > 0.5) warm_target = 1;
        } else {
            dt.push_back(t1 - t0);
            t_total += t1 - t0;
        }
        if (check_ok) {
            rows.set(sim.z);
            rc = fkf_step(f, rows.rows.data(), uint32_t(p.m), &sum);
            if (rc != FKF_OK) {
                res.note = fmt("check fkf_step: %s", fkf_strerror(rc));
                check_ok = false;
            }
        }
    }
    res.timed = int(dt.size());
    if (res.timed > 0) {
        res.ran = true;
        res.med_us = 1e6 * median_of(dt);
    }
    if (check_ok) {
        const int n = p.n, m = p.m, N = n + m;
        VectorXd s(n), c(m);
        RowMat Cs(n, n), Cc(m, m), Csc(n, m);
        int e1 = fkf_get_state(f, s.data(), Cs.data());
        int e2 = fkf_get_cal(f, c.data(), Cc.data());
        int e3 = fkf_get_cross(f, Csc.data());
        if (e1 || e2 || e3) {
            res.note = fmt("check get: %s", fkf_strerror(e1 ? e1 : e2 ? e2 : e3));
        } else {
            MatrixXd Pf(N, N);
            Pf.topLeftCorner(n, n) = Cs;
            Pf.topRightCorner(n, m) = Csc;
            Pf.bottomLeftCorner(m, n) = Csc.transpose();
            Pf.bottomRightCorner(m, m) = Cc;
            VectorXd af(N);
            af << s, c;
            double da = (af - kf.a).cwiseAbs().maxCoeff() / std::max(kf.a.cwiseAbs().maxCoeff(), 1e-300);
            double dP = (Pf - kf.P).cwiseAbs().maxCoeff() / std::max(kf.P.cwiseAbs().maxCoeff(), 1e-300);
            res.check_rel = std::max(da, dP);
        }
    }
    if (f) fkf_destroy(f);
    return res;
}

/* ------------------------------------------------------------------------ */
/* Reference 2: dense stacked batch least squares over the window             */
/* ------------------------------------------------------------------------ */

/* Unknowns [s_1 .. s_W, c] (W n + m).  Observations: prior on s_1 (x0, P0),
 * prior on c, dynamics s_t - A s_(t-1) ~ N(0, Q), and every block's rows
 * z = [H | F] [s_t; c] + v.  The dense normal matrix is accumulated block
 * by block (each block's [H | F] rows into its s_t and c columns, which is
 * kinder to the reference than forming the whole stacked design matrix),
 * then factored by a dense LLT; outputs: all s_t and c, and the covariance
 * of [s_W; c] (the same outputs as the filters give for the last block). */
struct BatchLS {
    const Problem &p;
    int W, n, m, cols;
    MatrixXd Fd;            /* dense F (r x m), here the identity */
    MatrixXd Hd, P0i, Qi, QiA, AtQiA;
    VectorXd wsq;           /* 1 / sigma */
    BatchLS(const Problem &pr, int w) : p(pr), W(w), n(pr.n), m(pr.m), cols(w * pr.n + pr.m)
    {
        Fd = MatrixXd::Identity(m, m);
        Hd = p.H;
        P0i = MatrixXd(p.P0).llt().solve(MatrixXd::Identity(n, n));
        Qi = MatrixXd(p.Q).llt().solve(MatrixXd::Identity(n, n));
        QiA = Qi * p.Ae;
        AtQiA = p.Ae.transpose() * QiA;
        wsq.resize(m);
        for (int k = 0; k < m; ++k) wsq(k) = 1.0 / p.sigma[size_t(k)];
    }
    static double flops(int W, int n, int m)
    {
        double c = double(W) * n + m, nm = n + m;
        return double(W) * 2.0 * m * nm * nm + c * c * c / 3.0 + 2.0 * c * c * (nm + 1);
    }
    /* Z: W x m measurements (block t in row t) */
    double solve(const MatrixXd &Z, VectorXd &x, MatrixXd &cov_last)
    {
        MatrixXd N = MatrixXd::Zero(cols, cols); /* lower triangle used */
        VectorXd b = VectorXd::Zero(cols);
        const int cc = W * n;
        /* priors */
        N.block(0, 0, n, n) += P0i;
        b.segment(0, n) += P0i * Eigen::Map<const VectorXd>(p.x0.data(), n);
        for (int k = 0; k < m; ++k)
            N(cc + k, cc + k) += 1.0 / (p.c_sigma[size_t(k)] * p.c_sigma[size_t(k)]);
        /* dynamics */
        for (int t = 1; t < W; ++t) {
            N.block(t * n, t * n, n, n) += Qi;
            N.block((t - 1) * n, (t - 1) * n, n, n) += AtQiA;
            N.block(t * n, (t - 1) * n, n, n) -= QiA;
        }
        /* measurements */
        MatrixXd J(m, n + m), Nt(n + m, n + m);
        VectorXd y(m);
        for (int t = 0; t < W; ++t) {
            J.leftCols(n) = wsq.asDiagonal() * Hd;
            J.rightCols(m) = wsq.asDiagonal() * Fd;
            y = wsq.cwiseProduct(Z.row(t).transpose());
            Nt.noalias() = J.transpose() * J;
            VectorXd bt = J.transpose() * y;
            N.block(t * n, t * n, n, n) += Nt.topLeftCorner(n, n);
            N.block(cc, t * n, m, n) += Nt.bottomLeftCorner(m, n);
            N.block(cc, cc, m, m) += Nt.bottomRightCorner(m, m);
            b.segment(t * n, n) += bt.head(n);
            b.segment(cc, m) += bt.tail(m);
        }
        Eigen::LLT<MatrixXd> llt(N);
        if (llt.info() != Eigen::Success) return -1;
        x = llt.solve(b);
        const int nm = n + m;
        MatrixXd E = MatrixXd::Zero(cols, nm);
        E.bottomRows(nm).setIdentity();
        cov_last = llt.solve(E).bottomRows(nm);
        return x(cc);
    }
};

struct BatchResult {
    bool ran = false;
    std::string note;
    double med_us = NAN;
    int solves = 0;
};

BatchResult run_batch(const Problem &p, int W, double rate, double quick)
{
    BatchResult res;
    double cols = double(W) * p.n + p.m;
    double bytes = cols * cols * 8.0;
    if (bytes > kBatchMaxBytes) {
        res.note = fmt("batch skipped: normal matrix %.0f MB > 200 MB", bytes / 1e6);
        return res;
    }
    double pred = BatchLS::flops(W, p.n, p.m) / rate;
    if (pred > kBatchMaxSeconds) {
        res.note = fmt("batch skipped: predicted %.1f s > 2 s", pred);
        return res;
    }
    MatrixXd Z(W, p.m);
    Sim sim(p, p.seed + 4242u);
    for (int t = 0; t < W; ++t) {
        sim.next();
        Z.row(t) = sim.z.transpose();
    }
    BatchLS ls(p, W);
    VectorXd x;
    MatrixXd cov;
    if (pred < 0.2) (void)ls.solve(Z, x, cov); /* warm-up */
    std::vector<double> dt;
    double t_total = 0;
    while (dt.size() < 10) {
        if (dt.size() >= 3 && t_total >= 0.6 * quick) break;
        double t0 = now_s();
        (void)ls.solve(Z, x, cov);
        double t1 = now_s();
        dt.push_back(t1 - t0);
        t_total += t1 - t0;
        if (t1 - t0 > kBatchMaxSeconds) {
            res.note = fmt("batch: one solve %.1f s > 2 s; timed once", t1 - t0);
            break;
        }
    }
    if (!x.allFinite()) res.note = "batch: non-finite solution";
    res.solves = int(dt.size());
    res.ran = true;
    res.med_us = 1e6 * median_of(dt);
    return res;
}

/* flop rate of this build's dense Eigen (LLT + GEMM), for batch predictions */
double measure_rate()
{
    const int k = 800;
    MatrixXd B = MatrixXd::Random(k, k);
    MatrixXd S = B * B.transpose() + k * MatrixXd::Identity(k, k);
    double best_llt = 1e9, best_mm = 1e9;
    for (int rep = 0; rep < 3; ++rep) {
        double t0 = now_s();
        Eigen::LLT<MatrixXd> llt(S);
        double t1 = now_s();
        MatrixXd C = B.transpose() * B;
        double t2 = now_s();
        if (llt.info() != Eigen::Success || !std::isfinite(C(0, 0))) return 1e9;
        best_llt = std::min(best_llt, t1 - t0);
        best_mm = std::min(best_mm, t2 - t1);
    }
    double r1 = double(k) * k * k / 3.0 / best_llt, r2 = 2.0 * k * k * k / best_mm;
    return std::min(r1, r2);
}

/* ------------------------------------------------------------------------ */
/* Table                                                                      */
/* ------------------------------------------------------------------------ */

struct Row {
    int n, sensors, m;
    uint32_t window;       /* 0: forgetting */
    double lambda;
    FkfResult fk;
    const DenseResult *dk;     /* dense augmented KF as written */
    const DenseResult *dc;     /* dense KF, constant biases exploited */
    BatchResult bl;
};

std::string num(double v, const char *f = "%.1f")
{
    if (!std::isfinite(v)) return "-";
    return fmt(f, v);
}

std::string window_str(const Row &r)
{
    return r.window ? fmt("%u", r.window) : std::string("forget");
}

std::string row_note(const Row &r)
{
    std::string s = r.fk.note;
    auto add = [&s](const std::string &t) {
        if (t.empty()) return;
        if (!s.empty()) s += "; ";
        s += t;
    };
    if (r.window == 0) add(fmt("lambda=%g", r.lambda));
    if (r.fk.ran && r.fk.plain.resums)
        add(fmt("%llu resums while timed", (unsigned long long)r.fk.plain.resums));
    if (r.fk.ran && r.window)
        add(fmt("low-rank update in %llu of %d timed steps", (unsigned long long)r.fk.plain.low_rank,
                r.fk.timed));
    add(r.bl.note);
    if (r.dk) add(r.dk->note);
    if (r.dc) add(r.dc->note);
    for (char &ch : s)
        if (ch == ',') ch = ';';
    return s;
}

double ratio_dense(const Row &r)
{
    return r.dk && r.dk->ran && r.fk.ran ? r.dk->med_us / r.fk.plain.med_us : NAN;
}

double ratio_densec(const Row &r)
{
    return r.dc && r.dc->ran && r.fk.ran ? r.dc->med_us / r.fk.plain.med_us : NAN;
}

double ratio_batch(const Row &r)
{
    return r.bl.ran && r.fk.ran ? r.bl.med_us / r.fk.plain.med_us : NAN;
}

double reject_rate(const Row &r)
{
    return r.fk.ran ? r.fk.snoop.rej_per_step / r.m : NAN;
}

void print_header()
{
    printf("%3s %4s %6s | %10s %10s %6s %9s | %10s %10s %8s %5s | %10s %7s %10s %7s | %11s %9s | %5s %4s | %s\n",
           "n", "sens", "window", "fkf_med_us", "fkf_p99_us", "allocs", "fkf_MiB",
           "snoop_med", "snoop_p99", "rej/row", "E[w2]", "dkf_med_us", "dkf/fkf", "dkfc_us", "dkfc/fk",
           "batch_med_us", "batch/fkf", "warm", "timd", "note");
    fflush(stdout);
}

void print_row(const Row &r)
{
    double allocs = r.fk.ran ? std::max(r.fk.plain.allocs_per_step, r.fk.snoop.allocs_per_step) : NAN;
    printf("%3d %4d %6s | %10s %10s %6s %9s | %10s %10s %8s %5s | %10s %7s %10s %7s | %11s %9s | %5d %4d | %s\n",
           r.n, r.sensors, window_str(r).c_str(),
           num(r.fk.plain.med_us, "%.1f").c_str(), num(r.fk.plain.p99_us, "%.1f").c_str(),
           num(allocs, "%.2f").c_str(),
           r.fk.bytes ? fmt("%.2f", double(r.fk.bytes) / 1048576.0).c_str() : "-",
           num(r.fk.snoop.med_us, "%.1f").c_str(), num(r.fk.snoop.p99_us, "%.1f").c_str(),
           num(reject_rate(r), "%.5f").c_str(),
           num(r.fk.plain.w2_mean, "%.3f").c_str(),
           num(r.dk ? r.dk->med_us : NAN, "%.1f").c_str(), num(ratio_dense(r), "%.2f").c_str(),
           num(r.dc ? r.dc->med_us : NAN, "%.1f").c_str(), num(ratio_densec(r), "%.2f").c_str(),
           num(r.bl.med_us, "%.1f").c_str(), num(ratio_batch(r), "%.1f").c_str(),
           r.fk.warm, r.fk.timed, row_note(r).c_str());
    fflush(stdout);
}

void write_csv(const std::string &path, const std::vector<Row> &rows)
{
    FILE *fp = fopen(path.c_str(), "w");
    if (!fp) {
        fprintf(stderr, "core_bench: cannot write %s: %s\n", path.c_str(), strerror(errno));
        return;
    }
    fprintf(fp, "n,sensors,m,window,lambda,fkf_median_us,fkf_p99_us,fkf_allocs_per_step,"
                "fkf_frees_per_step,fkf_bytes,densekf_median_us,ratio_densekf,batch_median_us,"
                "ratio_batch,warmup_steps,steps,window_filled,resums,"
                "fkf_snoop_median_us,fkf_snoop_p99_us,fkf_snoop_allocs_per_step,"
                "snoop_rejected_per_step,snoop_reject_rate_per_row,w2_mean,w_exceed_rate,"
                "densekf_warmup_steps,densekf_steps,densekf_check_rel,batch_solves,seed,"
                "densekfc_median_us,ratio_densekfc,densekfc_check_rel,dense_flops,"
                "fkf_dense_equiv_gflops,densekf_gflops,note\n");
    for (const Row &r : rows) {
        auto g = [](double v) { return std::isfinite(v) ? fmt("%.6g", v) : std::string(); };
        const FkfTiming &a = r.fk.plain, &s = r.fk.snoop;
        const double fl = dense_flops(r.n, r.m);
        fprintf(fp, "%d,%d,%d,%s,%s,%s,%s,%s,%s,%zu,%s,%s,%s,%s,%d,%d,%d,%llu,%s,%s,%s,%s,%s,%s,%s,%d,%d,%s,%d,%llu,"
                    "%s,%s,%s,%.6g,%s,%s,%s\n",
                r.n, r.sensors, r.m, window_str(r).c_str(), r.window ? "" : g(r.lambda).c_str(),
                g(a.med_us).c_str(), g(a.p99_us).c_str(), g(a.allocs_per_step).c_str(),
                g(a.frees_per_step).c_str(), r.fk.bytes,
                g(r.dk ? r.dk->med_us : NAN).c_str(), g(ratio_dense(r)).c_str(),
                g(r.bl.med_us).c_str(), g(ratio_batch(r)).c_str(),
                r.fk.warm, r.fk.timed, r.fk.ran ? int(r.fk.filled) : 0,
                (unsigned long long)a.resums,
                g(s.med_us).c_str(), g(s.p99_us).c_str(), g(s.allocs_per_step).c_str(),
                g(s.rej_per_step).c_str(), g(reject_rate(r)).c_str(),
                g(a.w2_mean).c_str(), g(a.w_exceed).c_str(),
                r.dk ? r.dk->warm : 0, r.dk ? r.dk->timed : 0,
                g(r.dk ? r.dk->check_rel : NAN).c_str(), r.bl.solves,
                (unsigned long long)kSeed,
                g(r.dc ? r.dc->med_us : NAN).c_str(), g(ratio_densec(r)).c_str(),
                g(r.dc ? r.dc->check_rel : NAN).c_str(), fl,
                g(r.fk.ran ? fl / r.fk.plain.med_us / 1e3 : NAN).c_str(),
                g(r.dk && r.dk->ran ? fl / r.dk->med_us / 1e3 : NAN).c_str(), row_note(r).c_str());
    }
    fclose(fp);
}

/* ------------------------------------------------------------------------ */
/* The ratio targets: both filters interleaved, step by step                  */
/* ------------------------------------------------------------------------ */

/* On a shared machine the dense filter's time moves by 2x from one minute
 * to the next (other work in the caches and on the cores), so the ratio of
 * two figures measured a minute apart says more about the machine than
 * about the filters.  Here an FKF (snooping off, window W) and both dense
 * filters take turns on the same blocks: FKF step, dense step, constant-
 * bias dense step, round after round, and each ratio is of medians over
 * the same rounds.  The window is filled first (bounded by warm_s): in
 * steady state, rows repeating those of the block that leaves, a large
 * FKF takes its low-rank update (core/fkf_lowrank.cpp), which a window
 * still filling cannot. */
struct Interleaved {
    bool ran = false;
    std::string note;
    int warm = 0, rounds = 0;
    double fkf_us = NAN, dkf_us = NAN, dkfc_us = NAN;
};

Interleaved run_interleaved(const Problem &p, uint32_t window, double warm_s, double budget_s, int max_rounds)
{
    Interleaved res;
    fkf_model mo = make_model(p, window, 1.0, false);
    if (fkf_memory_size(&mo) > kMemBudget) {
        res.note = "skipped: memory over the budget";
        return res;
    }
    fkf *f = nullptr;
    int rc = fkf_create(&mo, nullptr, 0, &f);
    if (rc != FKF_OK) {
        res.note = fmt("fkf_create: %s", fkf_strerror(rc));
        return res;
    }
    DenseKF kd(p);
    DenseKFc kc(p);
    Sim sim(p, p.seed + 99991u);
    Rows rows(p);
    fkf_summary sum;
    double t0 = now_s();
    while (res.warm < int(window) + 10 && now_s() - t0 < warm_s) {
        sim.next();
        rows.set(sim.z);
        if (fkf_step(f, rows.rows.data(), uint32_t(p.m), &sum) != FKF_OK) break;
        ++res.warm;
    }
    if (res.warm < int(window))
        res.note = fmt("window not full (%d of %u blocks before timing)", res.warm, window);
    std::vector<double> tf, td, tc;
    t0 = now_s();
    for (int k = 0; k < max_rounds && (k < 5 || now_s() - t0 < budget_s); ++k) {
        sim.next();
        rows.set(sim.z);
        double a = now_s();
        rc = fkf_step(f, rows.rows.data(), uint32_t(p.m), &sum);
        double b = now_s();
        bool ok1 = kd.step(sim.z);
        double c = now_s();
        bool ok2 = kc.step(sim.z);
        double d = now_s();
        if (rc != FKF_OK || !ok1 || !ok2) {
            res.note = rc != FKF_OK ? fmt("fkf_step: %s", fkf_strerror(rc)) : std::string("dense step failed");
            break;
        }
        tf.push_back(b - a);
        td.push_back(c - b);
        tc.push_back(d - c);
    }
    fkf_destroy(f);
    res.rounds = int(tf.size());
    if (res.rounds > 0) {
        res.ran = true;
        res.fkf_us = 1e6 * median_of(tf);
        res.dkf_us = 1e6 * median_of(td);
        res.dkfc_us = 1e6 * median_of(tc);
    }
    return res;
}

/* ------------------------------------------------------------------------ */
/* The machine's limit, the sweeps, the plot, the targets                     */
/* ------------------------------------------------------------------------ */

/* The measured peak of this build: the best of 10 k x k Eigen products
 * (2k^3 flops each) on one core, the same kernels the dense references and
 * the core run on.  Measured at the start and at the end of the run, the
 * higher taken: on a shared machine a product interrupted by other work
 * under-reads the peak, and the peak is what the rates are held against. */
double measure_peak(int k)
{
    MatrixXd A = MatrixXd::Random(k, k), B = MatrixXd::Random(k, k), C(k, k);
    double best = 1e9;
    for (int rep = 0; rep < 10; ++rep) {
        double t0 = now_s();
        C.noalias() = A * B;
        double t1 = now_s();
        if (!std::isfinite(C(0, 0))) return NAN;
        best = std::min(best, t1 - t0);
    }
    return 2.0 * k * k * k / best;
}

/* --peak-bin PROG: a build of bench/peak/gemm.cpp for another instruction
 * set; its line "peak NAME GFLOPS" (or "peak NAME unsupported ..."). */
std::string run_peak_bin(const std::string &prog, int k)
{
    std::string cmd = prog + " " + std::to_string(k) + " 2>&1";
    FILE *fp = popen(cmd.c_str(), "r");
    if (!fp) return prog + ": cannot run";
    char buf[256];
    std::string out;
    while (fgets(buf, sizeof buf, fp)) out += buf;
    int rc = pclose(fp);
    while (!out.empty() && out.back() == '\n') out.pop_back();
    if (rc != 0) out += fmt(" (%s exit status %d)", prog.c_str(), rc);
    return out;
}

/* least-squares slope of log(y) over log(x), points with finite y only */
double loglog_slope(const std::vector<double> &x, const std::vector<double> &y, int *used)
{
    double sx = 0, sy = 0, sxx = 0, sxy = 0;
    int k = 0;
    for (size_t i = 0; i < x.size(); ++i) {
        if (!std::isfinite(y[i]) || y[i] <= 0) continue;
        double lx = std::log(x[i]), ly = std::log(y[i]);
        sx += lx; sy += ly; sxx += lx * lx; sxy += lx * ly;
        ++k;
    }
    *used = k;
    if (k < 2) return NAN;
    double d = k * sxx - sx * sx;
    return d > 0 ? (k * sxy - sx * sy) / d : NAN;
}

/* One configuration to run: (n, sensors) and its windows (0: forgetting). */
struct Pair {
    int n, sensors;
    std::vector<uint32_t> windows;
};

void add_pair(std::vector<Pair> &v, int n, int s, uint32_t w)
{
    for (Pair &p : v)
        if (p.n == n && p.sensors == s) {
            if (std::find(p.windows.begin(), p.windows.end(), w) == p.windows.end()) p.windows.push_back(w);
            return;
        }
    v.push_back(Pair{n, s, {w}});
}

const Row *find_row(const std::vector<Row> &rows, int n, int s, uint32_t w)
{
    for (const Row &r : rows)
        if (r.n == n && r.sensors == s && r.window == w) return &r;
    return nullptr;
}

const char *mark(bool met) { return met ? "met" : "NOT MET"; }

} // namespace

/*
 * Three sweeps around the reference size (n = 16 states, 128 sensors each
 * with a bias, W = 600):
 *   sensors  16 .. 1024 at n = 16, W = 600 (the plot)
 *   n        4 .. 64 at 128 sensors, W = 600
 *   W        10 .. 10000 at n = 16 and 128 sensors (and forgetting,
 *            lambda = 0.999), and at 512 sensors
 * For each (n, sensors): the dense augmented KF as written and the dense KF
 * that exploits the constant biases, once each (they do not depend on the
 * window; each also checked against an FKF with lambda = 1 fed the same
 * data: densekf_check_rel), then the FKF for every window of the pair
 * round-robin in one loop (run_fkf_group), each as two filters: snooping
 * off (fkf_*, the ratios) and the default snooping (snoop_*); dense batch
 * least squares over each window where it fits (ratio = one batch solve of
 * the window, what re-solving every block costs, over one FKF step).
 * Whole run: about 6-9 minutes on 2 cores (budgets in Budget, run_*, and a
 * cut of the warm-up budget past 360 s); --quick: seconds.
 */
int bench_main(int argc, char **argv)
{
    std::string outdir = "build/bench";
    bool quick = false;
    int only_n = 0, only_s = 0;
    std::vector<std::string> peak_bins;
    const char *usage = "usage: %s [OUTDIR] [--quick] [--only N,SENSORS] [--peak-bin PROG]...\n";
    for (int i = 1; i < argc; ++i) {
        if (!strcmp(argv[i], "--quick")) quick = true;
        else if (!strcmp(argv[i], "--peak-bin") && i + 1 < argc) peak_bins.push_back(argv[++i]);
        else if (!strcmp(argv[i], "--only") && i + 1 < argc) {
            if (sscanf(argv[++i], "%d,%d", &only_n, &only_s) != 2 || only_n < 1 || only_s < 1) {
                fprintf(stderr, usage, argv[0]);
                return 2;
            }
        } else if (argv[i][0] == '-') {
            fprintf(stderr, usage, argv[0]);
            return 2;
        } else {
            outdir = argv[i];
        }
    }
    mkdir(outdir.c_str(), 0777); /* the Makefile makes it; harmless if present */
    const char *tr = getenv("FKF_BENCH_ALLOC_TRACE");
    g_trace = tr && *tr && strcmp(tr, "0") != 0;

    const int ref_n = 16, ref_s = 128;
    const uint32_t ref_w = 600;
    std::vector<int> sweep_s = {16, 32, 64, 128, 256, 512, 1024}, sweep_n = {4, 8, 16, 32, 64};
    std::vector<uint32_t> sweep_w = {10, 100, 600, 1000, 10000};
    std::vector<int> sweep_w_sens = {128, 512};
    Budget b;
    double qscale = 1.0;
    int peak_k = 1024;
    if (quick) {
        sweep_s = {16, 64, 128};
        sweep_n = {4, 16};
        sweep_w = {10, 100, 600};
        sweep_w_sens = {128};
        b.warm_s = 0.5;
        b.min_time_s = 0.05;
        b.min_steps = 10;
        b.max_steps = 300;
        b.hard_s = 1.0;
        qscale = 0.2;
        peak_k = 512;
    }
    std::vector<Pair> pairs;
    for (int s : sweep_s) add_pair(pairs, ref_n, s, ref_w);
    for (int n : sweep_n) add_pair(pairs, n, ref_s, ref_w);
    for (int s : sweep_w_sens)
        for (uint32_t w : sweep_w) add_pair(pairs, ref_n, s, w);
    add_pair(pairs, ref_n, ref_s, 0); /* forgetting */
    if (only_n) {
        std::vector<Pair> keep;
        for (const Pair &p : pairs)
            if (p.n == only_n && p.sensors == only_s) keep.push_back(p);
        if (keep.empty()) keep.push_back(Pair{only_n, only_s, {ref_w}});
        pairs = keep;
    }
    std::sort(pairs.begin(), pairs.end(), [](const Pair &a, const Pair &c) {
        return a.sensors != c.sensors ? a.sensors < c.sensors : a.n < c.n;
    });
    for (Pair &p : pairs) std::sort(p.windows.begin(), p.windows.end());
    const double lambda = 0.999;
    const double t_begin = now_s();

    /* The dense references are compiled with this program's flags (the
     * baseline ones, or x86-64-v3/v4 in make bench's builds of it per
     * level): the FKF they are compared with runs the core of the same
     * level, unless FKF_ISA says otherwise (left to itself the dispatch
     * takes the newest variant the CPU has, and every ratio would then
     * compare instruction sets as much as filters; it did, until this
     * was set). */
    const bool isa_given = getenv("FKF_ISA") != nullptr;
    if (!isa_given) setenv("FKF_ISA", BENCH_LEVEL, 1);
    printf("fkfd core benchmark: seed %llu, memory budget %.0f GiB per filter, "
           "EIGEN_STACK_ALLOCATION_LIMIT=%ld%s\n",
           (unsigned long long)kSeed, double(kMemBudget) / double(1u << 30),
           (long)EIGEN_STACK_ALLOCATION_LIMIT, quick ? " (--quick)" : "");
    printf("FKF core: %s instruction set (%s); the dense references: this program's flags (%s)\n",
           fkf_isa(), isa_given ? "FKF_ISA from the environment: the ratios then compare instruction sets too"
                                : "the references' level: the ratios compare the filters", BENCH_LEVEL);
    printf("load average at start: %s (a shared machine: other work shows as noise; ratios within one run "
           "are what to compare)\n", loadavg().c_str());
    const double peak0 = measure_peak(peak_k);
    printf("machine peak, this build (Eigen %d x %d product, one core, best of 10): %.2f GFLOP/s at the start "
           "(measured again at the end; the higher is used)\n", peak_k, peak_k, peak0 / 1e9);
    std::vector<std::string> peak_lines;
    for (const std::string &pb : peak_bins) {
        peak_lines.push_back(run_peak_bin(pb, peak_k));
        printf("machine peak, %s\n", peak_lines.back().c_str());
    }
    double rate = measure_rate();
    printf("dense Eigen rate (LLT/GEMM, 800): %.2f GFLOP/s, used to predict batch solve times\n",
           rate / 1e9);
    printf("FKF timed steps: >= %d and >= %.2f s, <= %d (or >= 10 steps and %.0f s); "
           "warm-up: W + 10 blocks (forget: 200) or %.1f s per window, whichever first; all windows of one "
           "(n, sensors) run round-robin in one loop\n",
           b.min_steps, b.min_time_s, b.max_steps, b.hard_s, b.warm_s);
    printf("fkf_* = FKF with data snooping off (same work as the references, plus row statistics); "
           "snoop_* = a second FKF on the same data with the default snooping (|w| > %.2f: reject), "
           "rej/row = its rejected fraction of rows (false alarms: nominal 0.001); E[w2] = mean "
           "squared Baarda w of the snooping-off FKF's testable rows (1 if Qvv is honest)\n",
           [] { fkf_model m; fkf_model_init(&m); return m.snoop_threshold; }());
    printf("dkf = dense augmented KF on [s; c] as written (full Fa P Fa' + Qa, Joseph update); dkfc = dense KF "
           "exploiting the constant biases (state-block prediction, no bias process noise, P - K S K'); "
           "both window-independent, one run per (n, sensors); batch = dense normal-matrix LS over the "
           "window; allocs = heap allocations per fkf_step; fkf_MiB = fkf_memory_size\n\n");
    print_header();

    std::vector<Row> rows;
    std::vector<DenseResult> dense, densec;  /* one per (n, sensors) */
    dense.reserve(pairs.size());
    densec.reserve(pairs.size());
    for (const Pair &pp : pairs) {
        const int n = pp.n, s = pp.sensors;
        Problem p = make_problem(n, s);
        dense.push_back(run_dense<DenseKF>(p, qscale));
        densec.push_back(run_dense<DenseKFc>(p, qscale));
        const DenseResult *dk = &dense.back(), *dc = &densec.back();
        fprintf(stderr, "[%6.1f s] n=%d sensors=%d dense KF %.1f us (%d steps, check rel %.2e), "
                "constant-bias dense KF %.1f us (check rel %.2e)\n",
                now_s() - t_begin, n, s, dk->med_us, dk->timed, dk->check_rel, dc->med_us, dc->check_rel);
        if (now_s() - t_begin > 360 && b.warm_s > 1.0) {
            b.warm_s = 1.0; /* keep the whole run under 10 minutes */
            b.hard_s = 3.0;
            fprintf(stderr, "core_bench: past 360 s, warm-up budget cut to 1 s per window, timing to 3 s\n");
        }
        std::vector<FkfResult> fr = run_fkf_group(p, pp.windows, lambda, b);
        for (size_t i = 0; i < pp.windows.size(); ++i) {
            uint32_t w = pp.windows[i];
            Row r{n, s, s, w, w ? 0.0 : lambda, fr[i], dk, dc, BatchResult()};
            if (w) r.bl = run_batch(p, int(w), rate, qscale);
            print_row(r);
            rows.push_back(r);
        }
    }
    write_csv(outdir + "/core.csv", rows);
    Interleaved inter[2];
    {
        const int ss[2] = {ref_s, 512};
        for (int i = 0; i < 2; ++i) {
            if (only_n && (only_n != ref_n || only_s != ss[i])) continue;
            if (quick && i == 1) continue;
            Problem p = make_problem(ref_n, ss[i]);
            inter[i] = run_interleaved(p, ref_w, quick ? 0.5 : 30.0, quick ? 1.0 : 8.0, quick ? 100 : 400);
            fprintf(stderr, "[%6.1f s] interleaved n=%d sensors=%d W=%u: %d rounds, fkf %.1f us, dense %.1f us, "
                    "constant-bias dense %.1f us%s\n", now_s() - t_begin, ref_n, ss[i], ref_w, inter[i].rounds,
                    inter[i].fkf_us, inter[i].dkf_us, inter[i].dkfc_us,
                    inter[i].note.empty() ? "" : (" (" + inter[i].note + ")").c_str());
        }
    }
    const double peak1 = measure_peak(peak_k);
    const double peak = std::max(peak0, peak1);
    printf("machine peak, this build, at the end: %.2f GFLOP/s (start %.2f)\n", peak1 / 1e9, peak0 / 1e9);
    for (const std::string &pb : peak_bins) {
        peak_lines.push_back(run_peak_bin(pb, peak_k) + " (at the end)");
        printf("machine peak, %s\n", peak_lines.back().c_str());
    }

    /* ---- allocations, snooping ---- */
    printf("\n");
    unsigned long nz_allocs = 0;
    int alloc_rows = 0;
    for (const Row &r : rows) {
        if (!r.fk.ran) continue;
        ++alloc_rows;
        if (r.fk.plain.allocs_per_step > 0 || r.fk.snoop.allocs_per_step > 0) ++nz_allocs;
    }
    printf("allocations inside fkf_step: %s\n",
           nz_allocs ? fmt("NONZERO in %lu configurations (see allocs)", nz_allocs).c_str()
                     : fmt("0 in every configuration that ran (%d)", alloc_rows).c_str());
    if (g_trace) {
        printf("allocation sites inside fkf_step (FKF_BENCH_ALLOC_TRACE; return addresses):\n");
        for (int i = 0; i < g_nsites; ++i) {
            Dl_info di;
            if (dladdr(g_site[i], &di) && di.dli_fname) {
                unsigned long off = (unsigned long)((char *)g_site[i] - (char *)di.dli_fbase);
                printf("  %8lu x  addr2line -Cfie %s 0x%lx\n", g_site_count[i],
                       di.dli_fname[0] ? di.dli_fname : argv[0], off);
            } else {
                printf("  %8lu x  %p\n", g_site_count[i], g_site[i]);
            }
        }
        if (g_nsites == 0) printf("  none\n");
    }
    double worst_snoop = 0;
    const Row *worst_snoop_row = nullptr;
    {
        double rej = 0, rowsn = 0, worst = 0;
        const Row *wr = nullptr;
        for (const Row &r : rows) {
            if (!r.fk.ran) continue;
            rej += r.fk.snoop.rej_per_step * r.fk.timed;
            rowsn += double(r.m) * r.fk.timed;
            if (reject_rate(r) > worst) { worst = reject_rate(r); wr = &r; }
            double q = r.fk.snoop.p99_us / r.fk.snoop.med_us;
            if (std::isfinite(q) && q > worst_snoop) { worst_snoop = q; worst_snoop_row = &r; }
        }
        if (rowsn > 0)
            printf("data snooping on simulated Gaussian data: %.5f of %.0f timed rows rejected (nominal "
                   "false-alarm rate 0.001)%s\n", rej / rowsn, rowsn,
                   wr ? fmt("; highest %.5f at n=%d sensors=%d window=%s", worst, wr->n, wr->sensors,
                            window_str(*wr).c_str()).c_str() : "");
    }

    /* ---- flat in W ---- */
    bool all_flat = true;
    int flat_pairs = 0;
    for (const Pair &pp : pairs) {
        double lo = INFINITY, hi = 0;
        int cnt = 0, unfilled = 0;
        for (const Row &r : rows) {
            if (r.n != pp.n || r.sensors != pp.sensors || r.window == 0 || !r.fk.ran) continue;
            lo = std::min(lo, r.fk.plain.med_us);
            hi = std::max(hi, r.fk.plain.med_us);
            ++cnt;
            if (!r.fk.filled) ++unfilled;
        }
        if (cnt < 2) continue;
        ++flat_pairs;
        double ratio = hi / lo;
        if (ratio > 1.5) all_flat = false;
        printf("flat in W: n=%d sensors=%d: max/min median over %d windows = %.2f%s\n", pp.n, pp.sensors, cnt,
               ratio, unfilled ? fmt(" (%d of them timed before the window was full)", unfilled).c_str() : "");
    }

    /* ---- step time against sensors: slopes, GFLOP/s, the plot ---- */
    std::vector<const Row *> srows;
    for (int s : sweep_s) {
        const Row *r = find_row(rows, ref_n, s, ref_w);
        if (r) srows.push_back(r);
    }
    printf("\nstep time against sensors (n = %d, W = %u), one bias each; GFLOP/s: fkf = dense-equivalent "
           "(the dense augmented KF's operation count over the FKF's time: the rate a dense filter would "
           "need to keep up), dkf = the dense KF's own; peak %.2f GFLOP/s (this build)\n",
           ref_n, ref_w, peak / 1e9);
    printf("%6s %12s %12s %12s %12s | %9s %9s | %10s %10s %8s\n", "sens", "fkf_med_us", "dkf_med_us",
           "dkfc_med_us", "batch_us", "dkf/fkf", "dkfc/fkf", "fkf_GF/s", "dkf_GF/s", "dkf/peak");
    std::string sdat = outdir + "/core_sensors.csv";
    FILE *sf = fopen(sdat.c_str(), "w");
    if (sf) fprintf(sf, "sensors,fkf_median_us,densekf_median_us,densekfc_median_us,batch_median_us,"
                        "fkf_dense_equiv_gflops,densekf_gflops,peak_gflops\n");
    std::vector<double> xs, yf, yd, yc, yb;
    for (const Row *r : srows) {
        double fl = dense_flops(r->n, r->m);
        double ff = r->fk.ran ? fl / r->fk.plain.med_us / 1e3 : NAN;
        double fd = r->dk && r->dk->ran ? fl / r->dk->med_us / 1e3 : NAN;
        printf("%6d %12s %12s %12s %12s | %9s %9s | %10s %10s %8s\n", r->sensors,
               num(r->fk.plain.med_us).c_str(), num(r->dk->med_us).c_str(), num(r->dc->med_us).c_str(),
               num(r->bl.med_us).c_str(), num(ratio_dense(*r), "%.2f").c_str(),
               num(ratio_densec(*r), "%.2f").c_str(), num(ff, "%.2f").c_str(), num(fd, "%.2f").c_str(),
               num(fd / (peak / 1e9), "%.2f").c_str());
        if (sf) {
            auto g = [](double v) { return std::isfinite(v) ? fmt("%.6g", v) : std::string("NaN"); };
            fprintf(sf, "%d,%s,%s,%s,%s,%s,%s,%.6g\n", r->sensors, g(r->fk.plain.med_us).c_str(),
                    g(r->dk->med_us).c_str(), g(r->dc->med_us).c_str(), g(r->bl.med_us).c_str(),
                    g(ff).c_str(), g(fd).c_str(), peak / 1e9);
        }
        xs.push_back(r->sensors);
        yf.push_back(r->fk.ran ? r->fk.plain.med_us : NAN);
        yd.push_back(r->dk->ran ? r->dk->med_us : NAN);
        yc.push_back(r->dc->ran ? r->dc->med_us : NAN);
        yb.push_back(r->bl.ran ? r->bl.med_us : NAN);
    }
    if (sf) fclose(sf);
    std::string slopes;
    {
        const char *names[] = {"fkf", "dense KF", "dense KF (constant biases)", "batch LS"};
        const std::vector<double> *ys[] = {&yf, &yd, &yc, &yb};
        for (int i = 0; i < 4; ++i) {
            int used = 0;
            double sl = loglog_slope(xs, *ys[i], &used);
            std::string t = std::isfinite(sl) ? fmt("%s %.2f (%d points)", names[i], sl, used)
                                              : fmt("%s - (%d points)", names[i], used);
            slopes += (i ? "; " : "") + t;
        }
        printf("log-log slopes of step time against sensors (time ~ sensors^slope): %s\n", slopes.c_str());
    }
    {
        std::string png = outdir + "/core_sensors.png", gp = outdir + "/core_sensors.gp";
        FILE *g = fopen(gp.c_str(), "w");
        if (g) {
            fprintf(g, "set terminal pngcairo size 900,600\nset output '%s'\nset datafile separator ','\n"
                       "set datafile missing 'NaN'\nset logscale xy\nset key top left\nset grid\n"
                       "set xlabel 'sensors (one bias each), n = %d, W = %u'\nset ylabel 'step time, us'\n"
                       "set title 'fkfd core: step time against sensors (make bench)'\n"
                       "plot '%s' u 1:2 w lp t 'FKF step', '' u 1:3 w lp t 'dense augmented KF', "
                       "'' u 1:4 w lp t 'dense KF, constant biases'%s\n",
                    png.c_str(), ref_n, ref_w, sdat.c_str(),
                    /* batch LS over W = 600 fits at no size: no empty curve */
                    std::any_of(yb.begin(), yb.end(), [](double v) { return std::isfinite(v); })
                        ? ", '' u 1:5 w lp t 'batch LS over W'" : "");
            fclose(g);
            std::string cmd = "gnuplot '" + gp + "' 2>&1";
            int rc = system(cmd.c_str());
            printf("plot: %s\n", rc == 0 ? png.c_str() : fmt("gnuplot failed (exit %d): no %s (make deps "
                                                              "installs gnuplot)", rc, png.c_str()).c_str());
        }
    }

    /* ---- n sweep ---- */
    printf("\nstep time against states n (%d sensors, W = %u):\n", ref_s, ref_w);
    printf("%4s %12s %12s %12s %9s %9s %10s\n", "n", "fkf_med_us", "dkf_med_us", "dkfc_med_us", "dkf/fkf",
           "dkfc/fkf", "fkf_MiB");
    for (int n : sweep_n) {
        const Row *r = find_row(rows, n, ref_s, ref_w);
        if (!r) continue;
        printf("%4d %12s %12s %12s %9s %9s %10s\n", n, num(r->fk.plain.med_us).c_str(),
               num(r->dk->med_us).c_str(), num(r->dc->med_us).c_str(), num(ratio_dense(*r), "%.2f").c_str(),
               num(ratio_densec(*r), "%.2f").c_str(),
               r->fk.bytes ? fmt("%.2f", double(r->fk.bytes) / 1048576.0).c_str() : "-");
    }

    /* ---- the targets (issue 12) ---- */
    printf("\nTARGETS (issue 12; this run, %s):\n", quick ? "--quick: small sizes, short timings" : "full");
    const Row *ref = find_row(rows, ref_n, ref_s, ref_w);
    const Row *r512 = find_row(rows, ref_n, 512, ref_w);
    /* the ratio targets from the interleaved runs (see run_interleaved) */
    double iq[2] = {NAN, NAN};
    for (int i = 0; i < 2; ++i) {
        const int sens = i ? 512 : ref_s;
        const double want = i ? 30 : 10;
        const Interleaved &x = inter[i];
        const Row *r = i ? r512 : ref;
        if (!x.ran) {
            printf("TARGET dense/fkf >= %.0fx at n=%d sensors=%d W=%u: NOT MET (not measured%s)\n", want, ref_n,
                   sens, ref_w, x.note.empty() ? (quick ? " in --quick" : "") : (": " + x.note).c_str());
            continue;
        }
        iq[i] = x.dkf_us / x.fkf_us;
        printf("TARGET dense/fkf >= %.0fx at n=%d sensors=%d W=%u: %s (%.2fx interleaved over %d rounds: fkf %.1f us, "
               "dense %.1f us; constant-bias dense %.2fx; in the table: %s)\n", want, ref_n, sens, ref_w,
               mark(iq[i] >= want), iq[i], x.rounds, x.fkf_us, x.dkf_us, x.dkfc_us / x.fkf_us,
               r ? num(ratio_dense(*r), "%.2fx").c_str() : "-");
    }
    if (std::isfinite(iq[0]) && std::isfinite(iq[1]))
        printf("TARGET ratio grows with sensors (512 over 128): %s (%.2fx -> %.2fx, interleaved)\n",
               mark(iq[1] > iq[0]), iq[0], iq[1]);
    else
        printf("TARGET ratio grows with sensors (512 over 128): NOT MET (not measured%s)\n",
               quick ? " in --quick" : "");
    if (ref && ref->fk.ran) {
        double q = ref->fk.snoop.p99_us / ref->fk.snoop.med_us;
        printf("TARGET snooping p99 <= 2x its median at the reference: %s (%.2fx: median %.1f us, p99 %.1f us, "
               "%.4f %% rows rejected; snooping off: p99 %.2fx its median, the machine's noise); worst over all "
               "configurations %.2fx%s\n",
               mark(q <= 2.0), q, ref->fk.snoop.med_us, ref->fk.snoop.p99_us, 100.0 * reject_rate(*ref),
               ref->fk.plain.p99_us / ref->fk.plain.med_us,
               worst_snoop, worst_snoop_row ? fmt(" (n=%d sensors=%d W=%s)", worst_snoop_row->n,
                                                 worst_snoop_row->sensors,
                                                 window_str(*worst_snoop_row).c_str()).c_str() : "");
    } else {
        printf("TARGET snooping p99 <= 2x its median at the reference: NOT MET (not measured)\n");
    }
    printf("TARGET flat in W (max/min median <= 1.5 for every (n, sensors) with >= 2 windows): %s (%d pairs)\n",
           flat_pairs ? mark(all_flat) : "NOT MET (not measured)", flat_pairs);
    printf("TARGET zero allocations per step: %s (%s)\n", alloc_rows ? mark(nz_allocs == 0) : "NOT MET",
           nz_allocs ? fmt("nonzero in %lu of %d configurations", nz_allocs, alloc_rows).c_str()
                     : fmt("%d configurations", alloc_rows).c_str());
    {
        const Row *big = nullptr;
        for (const Row &r : rows)
            if (r.sensors == 1024 && r.fk.ran && (!big || r.window > big->window)) big = &r;
        const Row *want = find_row(rows, ref_n, 1024, ref_w);
        if (big)
            printf("TARGET the 1024-sensor configuration runs: %s (n=%d W=%s: median %.1f us, p99 %.1f us, %.1f MiB%s)\n",
                   big->window == ref_w ? "met" : "met at a smaller W only", big->n, window_str(*big).c_str(),
                   big->fk.plain.med_us, big->fk.plain.p99_us, double(big->fk.bytes) / 1048576.0,
                   want && !want->fk.ran ? fmt("; W=%u: %s", ref_w, row_note(*want).c_str()).c_str() : "");
        else
            printf("TARGET the 1024-sensor configuration runs: NOT MET (%s)\n",
                   want ? row_note(*want).c_str() : quick ? "not run in --quick" : "not run");
    }
    printf("GFLOP/s at the reference: fkf %s dense-equivalent, dense KF %s, peak %.2f (this build)%s\n",
           ref && ref->fk.ran ? fmt("%.2f", dense_flops(ref_n, ref_s) / ref->fk.plain.med_us / 1e3).c_str() : "-",
           ref && ref->dk->ran ? fmt("%.2f", dense_flops(ref_n, ref_s) / ref->dk->med_us / 1e3).c_str() : "-",
           peak / 1e9, peak_lines.empty() ? "" : "; other instruction sets above");
    {
        std::string tp = outdir + "/core_summary.txt";
        FILE *fp = fopen(tp.c_str(), "w");
        if (fp) {
            fprintf(fp, "peak_gflops_this_build %.4g\n", peak / 1e9);
            for (const std::string &l : peak_lines) fprintf(fp, "%s\n", l.c_str());
            fprintf(fp, "slopes %s\n", slopes.c_str());
            fclose(fp);
        }
    }
    printf("csv: %s/core.csv, %s; total %.0f s; load average at end: %s\n", outdir.c_str(), sdat.c_str(),
           now_s() - t_begin, loadavg().c_str());
    return 0;
}

/* The benchmark runs on a thread with the stack fkfd's estimator thread
 * has (src/app/daemon.c: 16 MiB): Eigen's kernels take their buffers on the
 * stack up to EIGEN_STACK_ALLOCATION_LIMIT each, and at 1024 sensors the
 * main thread's 8 MiB is not enough (a crash, not a figure). */
namespace {
struct MainArgs {
    int argc;
    char **argv;
    int rc;
};
void *bench_thread(void *p)
{
    MainArgs *a = static_cast<MainArgs *>(p);
    a->rc = bench_main(a->argc, a->argv);
    return nullptr;
}
} // namespace

int main(int argc, char **argv)
{
    if (!bench_level_supported()) {   /* a build for x86-64-v3 or v4 (Makefile) */
        printf("core_bench (x86-64-%s build): unsupported by this CPU\n", BENCH_LEVEL);
        return 0;
    }
    MainArgs a{argc, argv, 1};
    pthread_attr_t attr;
    pthread_attr_init(&attr);
    pthread_attr_setstacksize(&attr, size_t(16) << 20);
    pthread_t th;
    int e = pthread_create(&th, &attr, bench_thread, &a);
    pthread_attr_destroy(&attr);
    if (e != 0) {
        fprintf(stderr, "core_bench: pthread_create: %s\n", strerror(e));
        return 1;
    }
    pthread_join(th, nullptr);
    return a.rc;
}
