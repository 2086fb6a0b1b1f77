"""3. Window and forgetting: the windowed c and Cov(c) equal a brute-force
recomputation from the prior plus the information of the last W blocks'
innovations (N_i = M' Sig^-1 M, b_i = M' Sig^-1 e, from the numpy bias-free
recursion); forgetting: S^-1 = P_c0^-1 + sum lambda^(t-i) N_i.  The states
follow as s = x - D c, Cov(s) = C + D S D'."""

import numpy as np
import pytest

import fkfref as fr
import test_helmert_wolf as hw
import test_kalman as kal

TOL = 1e-9


def _spiky(blocks):
    # a few precise blocks: large information entering and later leaving
    # the window (a running sum without re-summation drifts).  Kept
    # moderate (information x2500): far more precise blocks hit the core's
    # normal-matrix conditioning instead, see test_kalman.py.
    for t in (3, 17, 26):
        blocks[t] = [dict(r, sigma=r["sigma"] * 0.02) for r in blocks[t]]
    return blocks


@pytest.mark.parametrize("case", [
    dict(seed=31, window=7),
    dict(seed=32, window=1),
    dict(seed=33, window=7, spiky=True),
    dict(seed=34, window=0, forgetting=0.9),
    dict(seed=35, window=0, forgetting=0.5),
], ids=lambda c: "w%d_l%s%s" % (c["window"], c.get("forgetting", 1), "_spiky" if c.get("spiky") else ""))
def test_window_dynamic(fkf_run, case):
    case = dict(case)
    seed = case.pop("seed")
    spiky = case.pop("spiky", False)
    mod, blocks = kal.make_problem(seed, T=40, **case)
    if spiky:
        blocks = _spiky(blocks)
    out = fkf_run([(mod, blocks)], "window")[0]["blocks"]
    bf = fr.bias_free(mod, blocks)
    cal = fr.calibration(mod, bf, window=case["window"], forgetting=case.get("forgetting", 1.0))
    W = case["window"]
    for t, b in enumerate(out):
        assert b["rc"] == fr.OK
        ref = fr.outputs(bf[t], cal[t])
        for key in ("c", "cov_c", "s", "cov_s", "cov_sc"):
            fr.assert_close(b[key], ref[key], TOL, "block %d %s" % (t, key))
        for key in ("x", "C", "D"):
            fr.assert_close(b[key], bf[t][key], TOL, "block %d %s" % (t, key))
        if W > 0:
            assert b["summary"]["dof_window"] == sum(len(r) for r in blocks[max(0, t - W + 1):t + 1])
    if W > 0:
        # run past several window lengths: the exact re-summation happened
        assert out[-1]["counters"]["resums"] >= 1
        # the windowed filter really forgets: it differs from the full-memory one
        full = fr.calibration(mod, bf, window=1000)[-1]
        assert fr.relerr(out[-1]["cov_c"], full["S"]) > 1e-3


@pytest.mark.parametrize("W", [1, 3])
def test_window_static_dense(fkf_run, W):
    """Static blocks: the windowed c equals the dense stacked least squares
    over only the last W blocks (plus the prior), at every block."""
    mod, blocks = hw.make_problem(41, K=20, window=W)
    out = fkf_run([(mod, blocks)], "window_static")[0]["blocks"]
    n = mod["n"]
    for t, b in enumerate(out):
        sub = blocks[max(0, t - W + 1):t + 1]
        th, cv, _, _ = fr.static_dense(mod, sub)
        nk = len(sub) * n
        fr.assert_close(b["c"], th[nk:], 1e-10, "block %d c" % t)
        fr.assert_close(b["cov_c"], cv[nk:, nk:], 1e-10, "block %d Cov(c)" % t)
        fr.assert_close(b["s"], th[nk - n:nk], 1e-10, "block %d s" % t)
        fr.assert_close(b["cov_s"], cv[nk - n:nk, nk - n:nk], 1e-10, "block %d Cov(s)" % t)
