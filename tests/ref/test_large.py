"""The structured step at a size where its blocked kernels run over several
blocks (core/fkf_inverse.cpp: blocks of 32 columns; m = 83 is two full
blocks and a partial one), with missing rows, blocks with fewer rows than
states and shared columns: the moving window (state reflections on the
state columns only, top rows by the compact WY form, N~ = F'WF + Gf'Gf -
T'T) and the forgetting factor (full reduction, QR update) both equal the
brute-force window recomputation and the augmented Kalman filter."""

import numpy as np
import pytest

import fkfref as fr

TOL = 1e-9


def make_problem(seed, T=24, n=5, p_missing=0.25, drift=True, **opt):
    rng = np.random.default_rng(seed)
    sensors = [fr.sensor(sigma=rng.uniform(0.05, 0.5))]      # a reference
    m = 83
    for j in range(40):                                      # bias + drift
        if drift:
            sensors.append(fr.sensor(bias=2 * j, drift=2 * j + 1,
                                     sigma=rng.uniform(0.05, 0.5)))
        else:                                                # or two biases
            sensors += [fr.sensor(bias=2 * j + i, sigma=rng.uniform(0.05, 0.5)) for i in (0, 1)]
    for j in range(3):                                       # bias only
        sensors.append(fr.sensor(bias=80 + j, sigma=rng.uniform(0.05, 0.5)))
    sensors.append(fr.sensor(bias=82, sigma=0.2))            # shares ...
    sensors[-1]["h"] = rng.standard_normal(n)
    sensors.append(fr.sensor(bias=82, sigma=0.3))            # ... column 82
    for s in sensors[1:40:3]:
        s["h"] = np.eye(n)[rng.integers(n)]                  # one state each
    A = np.eye(n) + 0.15 * rng.standard_normal((n, n))
    mod = fr.model(n, m, len(sensors), max_rows=len(sensors), max_terms=2,
                   A=A, x0=rng.standard_normal(n),
                   Q=fr.random_spd(rng, n, 0.01), P0=fr.random_spd(rng, n, 1.0),
                   c0=0.3 * rng.standard_normal(m),
                   c_sigma=rng.uniform(0.5, 2.0, m), snoop_threshold=0.0, **opt)
    blocks, _, _ = fr.simulate(rng, mod, sensors, T, dt=0.1, t_ref=1.2,
                               p_missing=p_missing, empty=(6,))
    blocks[9] = blocks[9][:3]          # fewer rows than states
    return mod, blocks


@pytest.mark.parametrize("case", [
    dict(seed=61, window=1000),
    dict(seed=62, window=5),
    dict(seed=63, window=0, forgetting=1.0),
    dict(seed=64, window=0, forgetting=0.8),
], ids=lambda c: "w%d_l%s" % (c["window"], c.get("forgetting", 1)))
def test_large_window_and_forgetting(fkf_run, case):
    case = dict(case)
    mod, blocks = make_problem(case.pop("seed"), **case)
    out = fkf_run([(mod, blocks)], "large")[0]["blocks"]
    bf = fr.bias_free(mod, blocks)
    cal = fr.calibration(mod, bf, window=case["window"], forgetting=case.get("forgetting", 1.0))
    for t, b in enumerate(out):
        assert b["rc"] == fr.OK, "block %d rc %d" % (t, b["rc"])
        ref = fr.outputs(bf[t], cal[t])
        for key in ("c", "cov_c", "s", "cov_s", "cov_sc"):
            fr.assert_close(b[key], ref[key], TOL, "block %d %s" % (t, key))
        for key in ("x", "C", "D"):
            fr.assert_close(b[key], bf[t][key], TOL, "block %d %s" % (t, key))
        fr.assert_close(b["c_sd"], np.sqrt(np.diag(ref["cov_c"])), TOL, "block %d c_sd" % t)
    if case["window"] >= len(blocks) or case.get("forgetting") == 1.0:
        kf = fr.augmented_kf(mod, blocks)
        for t, (b, ref) in enumerate(zip(out, kf)):
            for key in ("s", "cov_s", "c", "cov_c", "cov_sc"):
                fr.assert_close(b[key], ref[key], TOL, "block %d %s (augmented KF)" % (t, key))


@pytest.mark.parametrize("W", [1000, 5])
def test_large_snooping_as_if_absent(fkf_run, W):
    """Moving window with snooping: gross errors (two in one block, so the
    downdates chain; one on a sensor with a unique h and its own bias,
    whose low redundancy takes the fresh solve) are rejected, and every
    block's c, Cov(c), s, Cov(s), Cov(s, c) equal the brute-force window
    over the blocks without the rows snooping rejected."""
    mod, blocks = make_problem(65 + W, window=W)
    mod["snoop_threshold"] = 3.29
    mod["snoop_max_iter"] = 5
    planted = []
    for t, picks in ((10, (2, 5)), (15, (7,)), (18, (-1,)), (21, (-4, 0))):
        for i in picks:
            i = i % len(blocks[t])
            blocks[t][i] = dict(blocks[t][i], value=blocks[t][i]["value"] + 60 * blocks[t][i]["sigma"])
            planted.append((t, i))
    out = fkf_run([(mod, blocks)], "large_snoop")[0]["blocks"]
    reason = fr.ROW_COL["reason"]
    kept = []
    for t, b in enumerate(out):
        assert b["rc"] == fr.OK, "block %d rc %d" % (t, b["rc"])
        kept.append([r for i, r in enumerate(blocks[t]) if b["rows"][i, reason] != fr.ROW_OUTLIER])
    for t, i in planted:
        assert out[t]["rows"][i, reason] == fr.ROW_OUTLIER, "planted outlier %d of block %d kept" % (i, t)
    bf = fr.bias_free(mod, kept)
    cal = fr.calibration(mod, bf, window=W)
    # the window's objective as the filter fed only the kept rows (no
    # snooping: every block a plain solve) has it; a rejected row leaves
    # by rank-one downdates of everything (fkf_step.cpp, snoop_remove)
    plain = fkf_run([(dict(mod, snoop_threshold=0.0), kept)], "large_snoop_plain")[0]["blocks"]
    for t, b in enumerate(out):
        ref = fr.outputs(bf[t], cal[t])
        for key in ("c", "cov_c", "s", "cov_s", "cov_sc"):
            fr.assert_close(b[key], ref[key], TOL, "block %d %s" % (t, key))
        st = fr.row_stats(bf[t], cal[t])
        # whitened sums: an absolute floor of TOL (a block without
        # redundancy has a chi-square of rounding only)
        for key, want in (("chi2", st["chi2_all"]), ("redundancy", st["redundancy_all"]),
                          ("chi2_window", plain[t]["summary"]["chi2_window"]),
                          ("dof_window", plain[t]["summary"]["dof_window"])):
            got = b["summary"][key]
            assert abs(got - want) <= TOL * max(1.0, abs(want)), (t, key, got, want)
        keep = [i for i in range(len(blocks[t])) if b["rows"][i, reason] != fr.ROW_OUTLIER]
        for key in ("residual", "redundancy", "w"):
            fr.assert_close(b["rows"][keep, fr.ROW_COL[key]], st[key], TOL,
                            "block %d rows' %s" % (t, key))


@pytest.mark.parametrize("case", [
    dict(seed=66, W=8),
    dict(seed=67, W=8, spiky=True),
    dict(seed=68, W=8, outlier=True),
    dict(seed=69, W=8, static=True),
], ids=lambda c: "w%d%s" % (c["W"], "".join("_" + k for k in ("spiky", "outlier", "static") if c.get(k))))
def test_low_rank_window_update(fkf_run, case):
    """n = 2 states and m = 83 bias terms with the same rows in every block:
    once the window is full the information changes by rank 4 n = 8 per
    block (plus the rows that do not repeat: the short block 9, the empty
    block 5), so S comes from the last block's by Woodbury updates
    (core/fkf_lowrank.cpp) in most blocks, with a fresh solve every 32
    blocks.  Every block equals the brute-force window recomputation, also
    with blocks of 100 times the information in the window (one entering
    as another leaves), when snooping takes an outlier out of a low-rank
    block by rank-one downdates, and with a static model (n x m top rows
    only, no forecast rows)."""
    W, T = case["W"], 70
    static = dict(dynamics=fr.STATIC) if case.get("static") else {}
    mod, blocks = make_problem(case["seed"], T=T, n=2, p_missing=0.0, drift=False, window=W, **static)
    if static:                         # a static block must determine its states
        blocks[5], blocks[9] = list(blocks[4]), list(blocks[8])
    blocks[20] = blocks[20][:-2]       # two rows short: each side's own columns
    del blocks[25][10]                 # a row missing between the others
    if case.get("spiky"):              # precise rows entering as the same leave
        for t in (30, 30 + W):
            blocks[t] = [dict(r, sigma=r["sigma"] * 0.1) for r in blocks[t]]
    clean = [list(b) for b in blocks]
    tb, bad = 40, 5
    if case.get("outlier"):
        mod["snoop_threshold"] = 5.0      # no false alarm in 6000 rows
        del clean[tb][bad]
        blocks[tb][bad] = dict(blocks[tb][bad], value=blocks[tb][bad]["value"] + 60 * blocks[tb][bad]["sigma"])
    out = fkf_run([(mod, blocks)], "low_rank")[0]["blocks"]
    bf = fr.bias_free(mod, clean)
    cal = fr.calibration(mod, bf, window=W)
    for t, b in enumerate(out):
        assert b["rc"] == fr.OK, "block %d rc %d" % (t, b["rc"])
        ref = fr.outputs(bf[t], cal[t])
        for key in ("c", "cov_c", "s", "cov_s", "cov_sc"):
            fr.assert_close(b[key], ref[key], TOL, "block %d %s" % (t, key))
    if case.get("outlier"):
        assert out[tb]["summary"]["rows_rejected"] == 1
        assert out[-1]["summary"]["rows_rejected"] == 0
    low = [b["counters"]["low_rank"] for b in out]
    took = [t for t in range(1, T) if low[t] > low[t - 1]]
    # not while the window fills (but the empty block: no rows either
    # side), nor where 32 divides the block count
    assert all((t >= W or t == 5) and t % 32 != 0 for t in took), took
    assert len(took) >= T - W - 12, "low-rank in %d of %d blocks" % (len(took), T)
    assert 20 in took and 20 + W in took and 25 in took and 25 + W in took
    if case.get("spiky"):
        # the precise block leaving as another enters: an update too (the
        # pairs' form keeps its rounding that of the change)
        assert 30 + W in took
