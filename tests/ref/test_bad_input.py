"""6. Bad input through the driver: non-finite / out-of-range values, bad
sigmas, empty blocks, too many rows or terms, indices out of range, bad
models.  Outputs are never NaN; a skipped row is reported with its reason and
leaves the result as if it had not been there; a step refused with an error
leaves the filter unchanged."""

import math

import numpy as np
import pytest

import fkfref as fr
import test_kalman as kal

STATE_KEYS = ("s", "cov_s", "c", "cov_c", "c_sd", "cov_sc", "D", "x", "C")
TB = 5          # the block that gets the bad input
nan, inf = math.nan, math.inf


def same_state(a, b, what, tol=1e-12):
    for key in STATE_KEYS:
        fr.assert_close(a[key], b[key], tol, "%s: %s" % (what, key))


def base():
    mod, blocks = kal.make_problem(81, T=14, window=1000)
    mod["max_rows"] += 1                 # room for one more row in a block
    assert len(blocks[TB]) >= 1
    return mod, blocks


def good_row(mod, sensor=1):
    h = np.linspace(0.5, -0.5, mod["n"])
    return fr.row(sensor, 0.3, 0.2, h, [(0, fr.LINEAR, 1.0), (1, fr.LINEAR, 0.5)])


def with_row(blocks, r, pos=1):
    out = [list(b) for b in blocks]
    out[TB].insert(min(pos, len(out[TB])), r)
    return out


def bad_rows(mod):
    g = good_row(mod)

    def mod_row(**kw):
        r = dict(g, **{k: v for k, v in kw.items() if k in ("value", "sigma")})
        if "h0" in kw:
            r["h"] = g["h"].copy()
            r["h"][0] = kw["h0"]
        if "coef" in kw:
            r["terms"] = [(0, fr.LINEAR, 1.0), (1, fr.LINEAR, kw["coef"])]
        return r
    return [
        ("value_nan", mod_row(value=nan), fr.ROW_NONFINITE),
        ("value_inf", mod_row(value=inf), fr.ROW_NONFINITE),
        ("value_-inf", mod_row(value=-inf), fr.ROW_NONFINITE),
        ("value_1e300", mod_row(value=1e300), fr.ROW_RANGE),
        ("value_-2e12", mod_row(value=-2e12), fr.ROW_RANGE),
        ("h_nan", mod_row(h0=nan), fr.ROW_NONFINITE),
        ("h_inf", mod_row(h0=inf), fr.ROW_NONFINITE),
        ("h_1e300", mod_row(h0=1e300), fr.ROW_RANGE),
        ("coef_nan", mod_row(coef=nan), fr.ROW_NONFINITE),
        ("coef_-inf", mod_row(coef=-inf), fr.ROW_NONFINITE),
        ("coef_1e300", mod_row(coef=1e300), fr.ROW_RANGE),
        ("sigma_0", mod_row(sigma=0.0), fr.ROW_SIGMA),
        ("sigma_neg", mod_row(sigma=-0.2), fr.ROW_SIGMA),
        ("sigma_1e-13", mod_row(sigma=1e-13), fr.ROW_SIGMA),
        ("sigma_1e13", mod_row(sigma=1e13), fr.ROW_SIGMA),
        ("sigma_nan", mod_row(sigma=nan), fr.ROW_NONFINITE),
        ("sigma_inf", mod_row(sigma=inf), fr.ROW_NONFINITE),
    ]


def test_bad_rows_skipped(fkf_run):
    mod, blocks = base()
    cases = bad_rows(mod)
    runs = [(mod, blocks)] + [(mod, with_row(blocks, r)) for _, r, _ in cases]
    res = fkf_run(runs, "bad_rows")
    clean = res[0]["blocks"]
    failures = []
    for (name, r, reason), rr in zip(cases, res[1:]):
        out = rr["blocks"]
        try:
            for t, (b, c) in enumerate(zip(out, clean)):
                assert b["rc"] == fr.OK, "block %d rc %d" % (t, b["rc"])
                bad = fr.finite_block(b)
                assert not bad, "block %d non-finite %s" % (t, bad)
                same_state(b, c, "block %d" % t)
            b = out[TB]
            pos = min(1, len(blocks[TB]))
            got = b["rows"][:, 0].astype(int)
            assert got[pos] == reason, "reason %d, expected %d" % (got[pos], reason)
            assert np.all(np.delete(got, pos) == fr.ROW_USED)
            fr.assert_close(np.delete(b["rows"], pos, axis=0), clean[TB]["rows"], 1e-12, "other rows")
            sm = b["summary"]
            assert sm["rows_in"] == len(blocks[TB]) + 1 and sm["rows_skipped"] == 1
            assert sm["rows_used"] == len(blocks[TB])
            assert sm["status"] == fr.STATUS_DEGRADED
            assert b["sensors"][r["sensor"]][fr.SENSOR_COL["rows_skipped"]] == 1
            assert b["counters"]["reason%d" % reason] == 1
        except AssertionError as e:
            failures.append("%s: %s" % (name, str(e).splitlines()[0]))
    assert not failures, "\n".join(failures)


def test_all_rows_bad_is_forecast_only(fkf_run):
    mod, blocks = base()
    cases = bad_rows(mod)
    allbad = [list(b) for b in blocks]
    allbad[TB] = [r for _, r, _ in cases[:4]]
    empty = [list(b) for b in blocks]
    empty[TB] = []
    res = fkf_run([(mod, empty), (mod, allbad)], "allbad")
    for t, (a, b) in enumerate(zip(res[0]["blocks"], res[1]["blocks"])):
        assert a["rc"] == fr.OK and b["rc"] == fr.OK
        assert not fr.finite_block(b), "block %d" % t
        same_state(b, a, "block %d" % t)
    assert res[0]["blocks"][TB]["summary"]["status"] == fr.STATUS_FORECAST_ONLY
    assert res[1]["blocks"][TB]["summary"]["status"] == fr.STATUS_FORECAST_ONLY
    assert res[1]["blocks"][TB]["summary"]["rows_skipped"] == 4
    # the empty block is a pure forecast (augmented KF, predict only)
    kf = fr.augmented_kf(mod, empty)
    for key in ("s", "cov_s", "c", "cov_c", "cov_sc"):
        fr.assert_close(res[0]["blocks"][TB][key], kf[TB][key], 1e-9, "empty block " + key)


def error_blocks(mod):
    n, m, k = mod["n"], mod["m"], mod["k"]
    g = good_row(mod)
    return [
        ("too_many_rows", [g] * (mod["max_rows"] + 1), fr.ESIZE),
        ("too_many_terms", [dict(g, terms=[(0, 0, 1.0), (1, 0, 1.0), (2, 0, 1.0), (3, 0, 1.0)])], fr.ESIZE),
        ("sensor_out_of_range", [g, dict(g, sensor=k)], fr.EINVAL),
        ("sensor_huge", [dict(g, sensor=4000000000)], fr.EINVAL),
        ("col_out_of_range", [dict(g, terms=[(m, 0, 1.0)])], fr.EINVAL),
        ("kind_invalid", [dict(g, terms=[(0, 7, 1.0)])], fr.EINVAL),
    ]


def test_error_steps_leave_filter_unchanged(fkf_run):
    mod, blocks = base()
    cases = error_blocks(mod)
    runs = [(mod, blocks)] + [(mod, blocks[:TB] + [eb] + blocks[TB:]) for _, eb, _ in cases]
    res = fkf_run(runs, "error_steps")
    clean = res[0]["blocks"]
    failures = []
    for (name, eb, code), rr in zip(cases, res[1:]):
        out = rr["blocks"]
        try:
            assert out[TB]["rc"] == code, "rc %d, expected %d" % (out[TB]["rc"], code)
            # the refused step: the results are still those of the last applied block
            same_state(out[TB], clean[TB - 1], "after the refused step")
            assert out[TB]["summary"]["block"] == TB
            assert out[TB]["counters"]["step_errors"] == 1
            assert not fr.finite_block(out[TB])
            for t in range(TB, len(clean)):
                assert out[t + 1]["rc"] == fr.OK
                same_state(out[t + 1], clean[t], "block %d" % t)
                assert out[t + 1]["summary"]["block"] == t + 1
                fr.assert_close(out[t + 1]["rows"], clean[t]["rows"], 1e-12, "rows block %d" % t)
                fr.assert_close(out[t + 1]["sensors"], clean[t]["sensors"], 1e-12, "sensors block %d" % t)
        except AssertionError as e:
            failures.append("%s: %s" % (name, str(e).splitlines()[0]))
    assert not failures, "\n".join(failures)


def test_static_singular_block(fkf_run):
    import test_helmert_wolf as hw
    mod, blocks = hw.make_problem(91, K=5, window=10)
    n = mod["n"]
    few = blocks[2][:n - 1]                            # fewer rows than states
    dup = [blocks[2][0]] * (n + 2)                     # rank 1
    empty = []
    res = fkf_run([(mod, blocks),
                   (mod, blocks[:2] + [few] + blocks[2:]),
                   (mod, blocks[:2] + [dup] + blocks[2:]),
                   (mod, blocks[:2] + [empty] + blocks[2:])], "static_singular")
    clean = res[0]["blocks"]
    for name, rr in zip(("few", "dup", "empty"), res[1:]):
        out = rr["blocks"]
        rc = out[2]["rc"]
        assert not fr.finite_block(out[2]), name
        if name == "empty" and rc == fr.OK:
            continue    # an empty static block may count as a block of nothing
        assert rc == fr.ESINGULAR, "%s: rc %d" % (name, rc)
        same_state(out[2], clean[1], name + ": after the refused step")
        for t in range(2, len(clean)):
            same_state(out[t + 1], clean[t], "%s: block %d" % (name, t))


def test_static_gain_term_refused(fkf_run):
    """FKF_TERM_GAIN is for the dynamic model only: a static step with one is
    refused (FKF_EINVAL) and leaves the filter unchanged."""
    import test_helmert_wolf as hw
    mod, blocks = hw.make_problem(92, K=4, window=10)
    bad = [dict(r) for r in blocks[1]]
    bad[0]["terms"] = [(0, fr.GAIN, 1.0)]
    res = fkf_run([(mod, blocks), (mod, blocks[:1] + [bad] + blocks[1:])], "static_gain")
    clean, out = res[0]["blocks"], res[1]["blocks"]
    assert out[1]["rc"] == fr.EINVAL
    same_state(out[1], clean[0], "after the refused step")
    for t in range(1, len(clean)):
        same_state(out[t + 1], clean[t], "block %d" % t)


def test_extreme_but_valid(fkf_run):
    """Large in-range magnitudes, tiny sigmas, nearly collinear rows, a
    sensor measuring an unobservable combination: never NaN; an error code
    leaves the filter unchanged."""
    mod, blocks = base()
    n = mod["n"]
    h = np.zeros(n)
    h[0] = 1.0
    h2 = h.copy()
    h2[-1] = 1e-9
    extra = [
        fr.row(0, 1e11, 1e11, h),
        fr.row(0, 0.1, 1e-12, h),
        fr.row(0, 0.1 + 1e-10, 1e-12, h2),
        fr.row(1, 0.0, 0.1, np.zeros(n), [(0, 0, 1.0)]),     # measures only a bias
        fr.row(3, 5.0, 0.1, 1e-9 * np.ones(n), [(4, 0, 1e9)]),
    ]
    runs = []
    for r in extra:
        runs.append((mod, with_row(blocks, r)))
    bad = [list(b) for b in blocks]
    bad[TB] = bad[TB] + extra[:3]
    runs.append((dict(mod, max_rows=mod["max_rows"] + 3), bad))
    res = fkf_run(runs, "extreme")
    for i, rr in enumerate(res):
        for t, b in enumerate(rr["blocks"]):
            assert not fr.finite_block(b), "case %d block %d: %s" % (i, t, fr.finite_block(b))
            if b["rc"] != fr.OK:
                assert b["rc"] in (fr.ENOTPD, fr.ENUMERIC, fr.ESINGULAR), b["rc"]
                same_state(b, rr["blocks"][t - 1], "case %d refused step %d" % (i, t))


BAD_MODELS = [
    ("n0", dict(n=0)),
    ("m0", dict(m=0)),
    ("k0", dict(k=0)),
    ("c_sigma_0", dict(c_sigma=[1.0, 0.0])),
    ("c_sigma_neg", dict(c_sigma=[1.0, -1.0])),
    ("c_sigma_nan", dict(c_sigma=[nan, 1.0])),
    ("forgetting_0", dict(window=0, forgetting=0.0)),
    ("forgetting_1.5", dict(window=0, forgetting=1.5)),
    ("forgetting_nan", dict(window=0, forgetting=nan)),
    ("P0_neg", dict(P0=[[-1.0, 0.0], [0.0, 1.0]])),
    ("P0_nan", dict(P0=[[nan, 0.0], [0.0, 1.0]])),
    ("Q_nan", dict(Q=[[nan, 0.0], [0.0, 1.0]])),
    ("A_inf", dict(A=[[inf, 0.0], [0.0, 1.0]])),
    ("dynamics_5", dict(dynamics=5)),
]


def test_bad_models(fkf_run):
    good = fr.model(2, 2, 2, max_rows=4, A=np.eye(2), Q=0.01 * np.eye(2), P0=np.eye(2),
                    c_sigma=[1.0, 1.0], window=5)
    runs = [(good, [[]])]
    for name, ch in BAD_MODELS:
        mod = dict(good, **ch)
        if "n" in ch or "m" in ch:
            for key, dim in (("A", "n"), ("Q", "n"), ("P0", "n"), ("c_sigma", "m")):
                if key not in ch:
                    d = mod[dim]
                    mod[key] = np.eye(d) if key != "c_sigma" else np.ones(d)
        runs.append((mod, []))
    res = fkf_run(runs, "bad_models")
    assert res[0]["create"] == fr.OK and res[0]["check"] == fr.OK and res[0]["memsize"] > 0
    assert res[0]["blocks"][0]["rc"] == fr.OK
    failures = []
    for (name, _), rr in zip(BAD_MODELS, res[1:]):
        if not (rr["create"] < 0 and rr["check"] < 0 and rr["memsize"] == 0):
            failures.append("%s: check %d create %d memsize %d"
                            % (name, rr["check"], rr["create"], rr["memsize"]))
    assert not failures, "\n".join(failures)


def test_error_on_first_step(fkf_run):
    """A refused first step: outputs finite, and the run continues as if the
    step had not been made."""
    mod, blocks = base()
    bad = error_blocks(mod)[2][1]              # sensor out of range
    res = fkf_run([(mod, blocks), (mod, [bad] + blocks)], "first_step")
    clean, out = res[0]["blocks"], res[1]["blocks"]
    assert out[0]["rc"] == fr.EINVAL
    assert out[0]["summary"]["block"] == 0
    assert not fr.finite_block(out[0])
    for t in range(len(clean)):
        same_state(out[t + 1], clean[t], "block %d" % t)
