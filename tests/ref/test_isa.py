"""Instruction-set variants of the core (README, "The estimator core"): the
plain build carries the core compiled for baseline x86-64, x86-64-v3 and
x86-64-v4 and runs the newest the CPU has (environment FKF_ISA chooses).

Every variant this CPU runs gives the baseline's outputs on the reference
problems of the other tests (every number the driver prints, every block)
to rounding; a variant the CPU lacks is refused by the core (that refusal
is what is tested then) and printed as NOT COMPARED with the missing
features named (a skip would fail make check, where nothing may be
skipped: a CPU cannot be installed); the
core that runs is the one asked for (each copy of the core names the
instruction set it was compiled for, so a dispatch to the wrong copy
fails); FKF_ISA unset runs the newest the CPU has.

Tolerance: the variants evaluate the same formulas, but v3/v4 contract
a*b+c into one FMA (one rounding instead of two) and Eigen's AVX kernels
add in another order, so each result may move by a few units in the last
place times the conditioning of the problem, as any variant's may against
exact arithmetic.  Per array (per column of the row results), |v - v_base|
<= RTOL * max|v_base|, RTOL = 1e-10; seen here: up to 6e-13 (states,
calibration, covariances, statistics), 2e-12 (row redundancies).  A row's
residual, w and MDB get RTOL_DERIVED = 1e-8: the residual is a small
difference of the values (its error is relative to them, not to it) and
w and the MDB divide by it or by a small redundancy; seen: up to 1.3e-10.
A difference in the maths (a term, a sign, one row's weight) moves
results by far more (the reference tests tell 1e-6 changes).  What is
counted (row reasons, statuses, rejections, steps found) must be equal.
The largest differences are printed."""

import os
import subprocess

import numpy as np
import pytest

import fkfref as fr
import test_common as tcom
import test_helmert_wolf as thw
import test_kalman as kal
import test_readmit as trm
import test_snooping as tsn
import test_walk as twk

RTOL = 1e-10
RTOL_DERIVED = 1e-8
DERIVED = [fr.ROW_COL[k] for k in ("residual", "w", "mdb")]

# /proc/cpuinfo's names of what -march=x86-64-vN assumes (psABI levels)
LEVEL_FLAGS = {
    "baseline": (),
    "v3": ("cx16", "lahf_lm", "popcnt", "pni", "ssse3", "sse4_1", "sse4_2", "avx", "avx2",
           "bmi1", "bmi2", "f16c", "fma", "abm", "movbe", "xsave"),
}
LEVEL_FLAGS["v4"] = LEVEL_FLAGS["v3"] + ("avx512f", "avx512bw", "avx512cd", "avx512dq",
                                         "avx512vl")
CORE_NAME = {"baseline": "baseline", "v3": "x86-64-v3", "v4": "x86-64-v4"}

# fields that count rather than measure: equal in every variant
INT_SUMMARY = fr.SUMMARY_FIELDS[:7]
INT_SENSOR = [fr.SENSOR_COL[k] for k in ("consecutive_rejected", "faulty", "rows_used",
                                         "rows_rejected", "rows_skipped", "readmitted",
                                         "step", "readmissions", "steps")]


def cpu_flags():
    with open("/proc/cpuinfo") as fh:
        for line in fh:
            if line.startswith("flags"):
                return set(line.split(":", 1)[1].split())
    return set()


def missing(isa):
    return [f for f in LEVEL_FLAGS[isa] if f not in cpu_flags()]


def big_problem(seed=71, n=16, k=96, T=12):
    """Many sensors, one bias each: sizes at which Eigen's blocked and
    vectorised kernels run (the small problems are mostly scalar code)."""
    rng = np.random.default_rng(seed)
    sensors = [fr.sensor(sigma=0.1)] * 4 + [fr.sensor(bias=j, sigma=rng.uniform(0.05, 0.3))
                                            for j in range(k - 4)]
    m = k - 4
    mod = fr.model(n, m, k, max_rows=k, Q=fr.random_spd(rng, n, 0.01),
                   P0=fr.random_spd(rng, n, 1.0), c_sigma=rng.uniform(0.5, 2.0, m),
                   window=0, forgetting=1.0)
    blocks, _, _ = fr.simulate(rng, mod, sensors, T, p_missing=0.1)
    blocks[5][7] = dict(blocks[5][7], value=blocks[5][7]["value"] + 50.0)  # an outlier
    return mod, blocks


def problems():
    """The other reference tests' problems, a few of each kind."""
    runs = [kal.make_problem(1, window=1000), kal.make_problem(2, window=30),
            kal.make_problem(3, window=0, forgetting=1.0),
            twk.walk_problem(61, twk.WALKS["mixed"]),
            thw.make_problem(11, window=10), thw.make_problem(13, window=0, forgetting=1.0),
            tcom.plant(5, 40), big_problem()]
    mod, blocks = tsn._vf_problem(3, 40, 20)
    runs.append((dict(mod, reweight=1), blocks))
    mod, blocks = tsn._dynamic_problem(31)
    blocks[15][0] = dict(blocks[15][0], value=blocks[15][0]["value"] + 30.0)
    runs.append((mod, blocks))
    mod, blocks = kal.make_problem(4, window=0, forgetting=0.98)
    runs.append((mod, blocks[:10] + [fr.forecast(7), fr.reopen(1, 0.5)] + blocks[10:]))
    case_blocks, _, _ = trm.simulate("step", 8)
    runs.append((trm.plant_model(), case_blocks))
    return runs


def drive(isa, path):
    """The driver under FKF_ISA=isa: (core line of its stderr, parsed runs
    or None, stderr)."""
    runs = problems()
    with open(path, "w") as fh:
        fh.write(fr.problem_text(runs))
    env = dict(os.environ)
    env.pop("FKF_ISA", None)
    if isa is not None:
        env["FKF_ISA"] = isa
    if not os.access(fr.DRIVER, os.X_OK):
        raise fr.DriverError("driver %s missing" % fr.DRIVER)
    res = subprocess.run([fr.DRIVER, str(path)], capture_output=True, text=True, env=env,
                         timeout=600)
    assert res.returncode == 0, "FKF_ISA=%s: driver rc %d: %s" % (isa, res.returncode,
                                                                   res.stderr[-2000:])
    core = res.stderr.splitlines()[0] if res.stderr else ""
    return core, fr._parse(res.stdout, [(m["n"], m["m"]) for m, _ in runs]), res.stderr


@pytest.fixture(scope="module")
def baseline(tmp_path_factory):
    core, out, _ = drive("baseline", tmp_path_factory.mktemp("isa") / "baseline.txt")
    assert core == "fkf_run: core baseline"
    return out


def compare(got, ref, isa):
    """Assert got == ref (counts) and close (values); the largest fraction
    of a tolerance used."""
    worst = 0.0
    assert len(got) == len(ref)
    for i, (g, r) in enumerate(zip(got, ref)):
        assert (g["check"], g["memsize"] > 0, g["create"]) == (r["check"], True, r["create"])
        assert len(g["blocks"]) == len(r["blocks"]) and g["reopens"] == r["reopens"]
        for t, (gb, rb) in enumerate(zip(g["blocks"], r["blocks"])):
            where = "%s run %d block %d" % (isa, i, t)
            assert gb.keys() == rb.keys(), where
            for key, rv in rb.items():
                gv = gb[key]
                if key in ("summary", "step_summary"):
                    assert [gv[f] for f in INT_SUMMARY] == [rv[f] for f in INT_SUMMARY], where
                    gv = np.array([gv[f] for f in fr.SUMMARY_FIELDS[7:]])
                    rv = np.array([rv[f] for f in fr.SUMMARY_FIELDS[7:]])
                elif key == "rows":
                    assert np.array_equal(gv[:, 0], rv[:, 0]), where + " row reasons"
                    for c, name in enumerate(fr.ROW_FIELDS[1:], 1):
                        tol = RTOL_DERIVED if c in DERIVED else RTOL
                        worst = max(worst, close(gv[:, c], rv[:, c], tol, where + " row " + name))
                    continue
                elif key == "sensors":
                    assert np.array_equal(gv[:, INT_SENSOR], rv[:, INT_SENSOR]), where + " sensors"
                elif not isinstance(rv, np.ndarray):
                    assert gv == rv, "%s %s" % (where, key)
                    continue
                worst = max(worst, close(gv, rv, RTOL, "%s %s" % (where, key)))
    return worst


def close(got, ref, tol, what):
    """Assert |got - ref| <= tol * max|ref| (finite entries; the same ones
    finite in both); the fraction of the tolerance used."""
    got, ref = np.asarray(got, float), np.asarray(ref, float)
    assert got.shape == ref.shape, what
    both = np.isfinite(ref)
    assert np.array_equal(np.isfinite(got), both), what + ": finiteness"
    if not both.any():
        return 0.0
    scale = np.max(np.abs(ref[both]))
    diff = np.max(np.abs(got[both] - ref[both]))
    rel = diff / scale if scale > 0 else diff
    assert rel <= tol, "%s: %.3g relative to its largest entry %.3g (tolerance %g)" % (
        what, rel, scale, tol)
    return rel / tol


@pytest.mark.parametrize("isa", ["v3", "v4"])
def test_variant_matches_baseline(baseline, isa, tmp_path, capsys):
    core, out, _ = drive(isa, tmp_path / ("%s.txt" % isa))
    lacks = missing(isa)
    if lacks:
        # the core must refuse it, every fkf_create of the file
        assert core.startswith("fkf_run: core refused: FKF_ISA=%s: this CPU lacks" % isa), core
        assert all(r["create"] == fr.EISA for r in out)
        # a CPU cannot be installed: what can be tested here is the
        # refusal (asserted above), said as such - never as a comparison
        with capsys.disabled():
            print("\n%s (%s) NOT COMPARED: this CPU lacks %s; its refusal checked"
                  % (isa, CORE_NAME[isa], " ".join(lacks)))
        return
    assert core == "fkf_run: core %s" % CORE_NAME[isa], "FKF_ISA=%s ran %r" % (isa, core)
    worst = compare(out, baseline, isa)
    with capsys.disabled():
        print("\n%s: %s matches baseline, using at most %.3g of "
              "the tolerance" % (isa, CORE_NAME[isa], worst))


def test_default_is_newest_the_cpu_runs(tmp_path):
    want = [isa for isa in ("baseline", "v3", "v4") if not missing(isa)][-1]
    for isa in (None, "auto"):
        core, out, _ = drive(isa, tmp_path / "default.txt")
        assert core == "fkf_run: core %s" % CORE_NAME[want], "FKF_ISA=%s: %r" % (isa, core)
        assert all(r["create"] == fr.OK for r in out)


def test_unknown_isa_refused(tmp_path):
    core, out, err = drive("avx9", tmp_path / "unknown.txt")
    assert core == "fkf_run: core refused: FKF_ISA=avx9: not baseline, v3, v4 or auto", err
    assert out and all(r["create"] == fr.EISA for r in out)
    assert all(r["blocks"][0]["rc"] is None for r in out), "a block ran without a filter"


ISA_DIR = os.path.join(fr.ROOT, "build", "plain", "isa")


def disassembly(path):
    assert os.path.exists(path), "%s missing: make builds it" % path
    return subprocess.run(["objdump", "-d", path], capture_output=True, text=True,
                          check=True, timeout=300).stdout


def test_baseline_is_portable_and_variants_separate():
    """The baseline core and the dispatch use no AVX register (they must run
    on any x86-64); the variants do (their -march took effect); and no
    Eigen or libstdc++ function is global in the driver, so the link could
    not have given baseline code a variant's copy of one."""
    for name in ("core-base.o", os.path.join("..", "core", "dispatch", "fkf_dispatch.o")):
        text = disassembly(os.path.join(ISA_DIR, name))
        avx = [ln for ln in text.splitlines() if "%ymm" in ln or "%zmm" in ln]
        assert not avx, "%s: AVX in the baseline code: %s" % (name, avx[:3])
    assert "%ymm" in disassembly(os.path.join(ISA_DIR, "core-v3.o"))
    assert "%zmm" in disassembly(os.path.join(ISA_DIR, "core-v4.o"))
    nm = subprocess.run(["nm", "-g", "--defined-only", fr.DRIVER], capture_output=True,
                        text=True, check=True, timeout=60).stdout.split("\n")
    shared = [ln for ln in nm if " _ZN5Eigen" in ln or " _ZNSt" in ln or " _ZSt" in ln]
    assert not shared, "template code global in the link: %s" % shared[:3]
