/*
 * fkf_dispatch.cpp - the C API of the plain build, which carries the core
 * three times (Makefile, "instruction-set variants"): baseline, x86-64-v3
 * and x86-64-v4, each with its API renamed fkf_V_*.  At the first call the
 * newest variant this CPU runs is chosen, once for the process (a handle
 * is only ever seen by the variant that made it); environment FKF_ISA =
 * baseline|v3|v4|auto overrides, and a variant the CPU (or this build)
 * lacks is refused: fkf_create returns FKF_EISA and fkf_strerror says why.
 * Compiled for baseline x86-64, like everything outside the variants.
 *
 * A function added to fkf.h needs its line in FKF_API below (until then
 * a program calling it does not link).
 */
#include "fkf.h"

#include <cstdio>
#include <cstdlib>
#include <cstring>

/* X(return type, name without fkf_, parameters, arguments) */
#define FKF_API(X) FKF_API_OWN(X) FKF_API_FORWARDED(X)
/* the three that know about a refused FKF_ISA, written out below */
#define FKF_API_OWN(X)                                                                             \
    X(const char *, strerror, (int err), (err))                                                    \
    X(const char *, isa, (void), ())                                                               \
    X(int, create, (const fkf_model *model, void *arena, size_t arena_size, fkf **out),            \
      (model, arena, arena_size, out))
#define FKF_API_FORWARDED(X)                                                                       \
    X(void, model_init, (fkf_model * model), (model))                                              \
    X(size_t, memory_size, (const fkf_model *model), (model))                                      \
    X(int, model_check, (const fkf_model *model), (model))                                         \
    X(void, destroy, (fkf * f), (f))                                                               \
    X(int, step, (fkf * f, const fkf_row *rows, uint32_t n_rows, fkf_summary *summary),           \
      (f, rows, n_rows, summary))                                                                  \
    X(int, reopen, (fkf * f, uint32_t col, double variance), (f, col, variance))                   \
    X(int, forecast, (fkf * f, uint64_t blocks), (f, blocks))                                      \
    X(int, get_state, (const fkf *f, double *s, double *cov_s), (f, s, cov_s))                     \
    X(int, get_cal, (const fkf *f, double *c, double *cov_c), (f, c, cov_c))                       \
    X(int, get_cal_sd, (const fkf *f, double *c_sd), (f, c_sd))                                    \
    X(int, get_cal_cov, (const fkf *f, const uint32_t *cols, uint32_t n_cols, double *cov),       \
      (f, cols, n_cols, cov))                                                                      \
    X(int, get_cross, (const fkf *f, double *cov_sc), (f, cov_sc))                                 \
    X(int, get_sensitivity, (const fkf *f, double *D), (f, D))                                     \
    X(int, get_bias_free, (const fkf *f, double *x, double *C), (f, x, C))                         \
    X(int, get_rows, (const fkf *f, fkf_row_result *rows, uint32_t n_rows), (f, rows, n_rows))     \
    X(int, get_sensors, (const fkf *f, fkf_sensor_result *sensors, uint32_t n_sensors),            \
      (f, sensors, n_sensors))                                                                     \
    X(int, get_summary, (const fkf *f, fkf_summary *summary), (f, summary))                        \
    X(int, get_counters, (const fkf *f, fkf_counters *counters), (f, counters))                    \
    X(size_t, checkpoint_size, (const fkf *f), (f))                                                \
    X(size_t, checkpoint_size_of, (const fkf_model *model), (model))                               \
    X(int, checkpoint, (const fkf *f, void *buf, size_t size, size_t *written),                    \
      (f, buf, size, written))                                                                     \
    X(int, restore, (fkf * f, const void *buf, size_t size), (f, buf, size))

namespace {

struct Ops {
#define FKF_MEMBER(ret, name, params, args) ret(*name) params;
    FKF_API(FKF_MEMBER)
};

} // namespace

/* Each variant's renamed API (tools/isa-variant.sh) and its table. */
#define FKF_VARIANT(V)                                                                             \
    extern "C" {                                                                                   \
    FKF_API(FKF_DECL_##V)                                                                          \
    }                                                                                              \
    static const Ops ops_##V = {FKF_API(FKF_INIT_##V)};
#define FKF_DECL_base(ret, name, params, args) ret fkf_base_##name params;
#define FKF_INIT_base(ret, name, params, args) fkf_base_##name,
#define FKF_DECL_v3(ret, name, params, args) ret fkf_v3_##name params;
#define FKF_INIT_v3(ret, name, params, args) fkf_v3_##name,
#define FKF_DECL_v4(ret, name, params, args) ret fkf_v4_##name params;
#define FKF_INIT_v4(ret, name, params, args) fkf_v4_##name,
FKF_VARIANT(base)
#ifdef FKF_ISA_HAVE_v3
FKF_VARIANT(v3)
#endif
#ifdef FKF_ISA_HAVE_v4
FKF_VARIANT(v4)
#endif

namespace {

/* What -march=x86-64-vN lets the compiler assume (the psABI's levels),
 * each feature checked, to name what is missing (the level names in
 * __builtin_cpu_supports are in gcc 12, not in every compiler).  libgcc's checks of AVX and AVX-512 include the
 * operating system's support for their registers (XGETBV). */
struct Feature {
    const char *name;
    bool ok;
};
#define FKF_FEATURE(s) {s, __builtin_cpu_supports(s) != 0}

/* The features of level 3 (with level 2's) or 4 missing, as a list into
 * buf; true if none is. */
bool level_ok(int level, char *buf, size_t size)
{
    const Feature v3[] = {
        FKF_FEATURE("cmpxchg16b"), FKF_FEATURE("popcnt"), FKF_FEATURE("sse3"),
        FKF_FEATURE("ssse3"),      FKF_FEATURE("sse4.1"), FKF_FEATURE("sse4.2"),
        FKF_FEATURE("avx"),        FKF_FEATURE("avx2"),   FKF_FEATURE("bmi"),
        FKF_FEATURE("bmi2"),       FKF_FEATURE("f16c"),   FKF_FEATURE("fma"),
        FKF_FEATURE("lzcnt"),      FKF_FEATURE("movbe"),  FKF_FEATURE("xsave"),
    };
    const Feature v4[] = {
        FKF_FEATURE("avx512f"),  FKF_FEATURE("avx512bw"), FKF_FEATURE("avx512cd"),
        FKF_FEATURE("avx512dq"), FKF_FEATURE("avx512vl"),
    };
    size_t used = 0;
    buf[0] = '\0';
    auto scan = [&](const Feature *f, size_t n) {
        for (size_t i = 0; i < n; i++)
            if (!f[i].ok && used < size) {
                int w = std::snprintf(buf + used, size - used, "%s%s", used ? " " : "", f[i].name);
                used += w > 0 ? size_t(w) : 0;
            }
    };
    scan(v3, sizeof v3 / sizeof v3[0]);
    if (level >= 4)
        scan(v4, sizeof v4 / sizeof v4[0]);
#if defined(__GNUC__) && !defined(__clang__) && __GNUC__ >= 12
    /* libgcc's own level test as well (LAHF/SAHF, which its feature
     * names do not answer for, and anything added to a level) */
    const bool level_builtin = level >= 4 ? __builtin_cpu_supports("x86-64-v4")
                                          : __builtin_cpu_supports("x86-64-v3");
    if (!used && !level_builtin)
        used = size_t(std::snprintf(buf, size, "a feature of x86-64-v%d (libgcc)", level));
#endif
    return used == 0;
}

struct Choice {
    const Ops *ops;       /* never NULL: baseline where refused */
    bool refused;
    char why[256];
};

Choice choose()
{
    Choice c{&ops_base, false, ""};
    __builtin_cpu_init();
    struct Variant {
        const char *name;
        int level;
        const Ops *ops; /* NULL: not in this build */
    };
    const Variant variants[] = {
        {"baseline", 1, &ops_base},
#ifdef FKF_ISA_HAVE_v3
        {"v3", 3, &ops_v3},
#else
        {"v3", 3, nullptr},
#endif
#ifdef FKF_ISA_HAVE_v4
        {"v4", 4, &ops_v4},
#else
        {"v4", 4, nullptr},
#endif
    };
    char missing[160];
    const char *want = std::getenv("FKF_ISA");
    if (!want || !*want || !std::strcmp(want, "auto")) {
        for (const Variant &v : variants)
            if (v.ops && (v.level == 1 || level_ok(v.level, missing, sizeof missing)))
                c.ops = v.ops;
        return c;
    }
    for (const Variant &v : variants) {
        if (std::strcmp(want, v.name))
            continue;
        if (!v.ops)
            std::snprintf(c.why, sizeof c.why,
                          "FKF_ISA=%s: this build has no x86-64-%s core (make ISA_VARIANTS)",
                          want, v.name);
        else if (v.level > 1 && !level_ok(v.level, missing, sizeof missing))
            std::snprintf(c.why, sizeof c.why, "FKF_ISA=%s: this CPU lacks x86-64-%s (no %s)",
                          want, v.name, missing);
        else
            c.ops = v.ops;
        c.refused = c.why[0] != '\0';
        return c;
    }
    std::snprintf(c.why, sizeof c.why, "FKF_ISA=%.32s: not baseline, v3, v4 or auto", want);
    c.refused = true;
    return c;
}

/* Once per process, thread-safe (a function-local static). */
const Choice &chosen()
{
    static const Choice c = choose();
    return c;
}

} // namespace

extern "C" {

/* Where FKF_ISA was refused, these run the baseline core: only
 * fkf_create refuses, so that a caller learns why from its error. */
#define FKF_FORWARD(ret, name, params, args)                                                       \
    ret fkf_##name params { return chosen().ops->name args; }
FKF_API_FORWARDED(FKF_FORWARD)

const char *fkf_strerror(int err)
{
    const Choice &c = chosen();
    return err == FKF_EISA && c.refused ? c.why : c.ops->strerror(err);
}

const char *fkf_isa(void)
{
    const Choice &c = chosen();
    return c.refused ? nullptr : c.ops->isa();
}

int fkf_create(const fkf_model *model, void *arena, size_t arena_size, fkf **out)
{
    const Choice &c = chosen();
    if (c.refused) {
        if (out)
            *out = nullptr;
        return FKF_EISA;
    }
    return c.ops->create(model, arena, arena_size, out);
}

} // extern "C"
