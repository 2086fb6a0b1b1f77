"""5. Data snooping and variance components."""

import numpy as np
import pytest

import fkfref as fr
import test_consistency as tc
import test_helmert_wolf as hw

THR = 3.29


def _dense_w(mod, blocks, i):
    """w, v (whitened), r of block i's rows in the dense problem over 1..i."""
    th, cv, Am, y = fr.static_dense(mod, blocks[:i + 1])
    r0 = sum(len(b) for b in blocks[:i])
    r1 = r0 + len(blocks[i])
    v = (y - Am @ th)[r0:r1]
    q = np.diag(np.eye(len(y)) - Am @ cv @ Am.T)[r0:r1]
    return v / np.sqrt(q), v, q, th, cv


def test_snooping_static_dense(fkf_run):
    seed, bad = 50, 3
    mod, blocks = hw.make_problem(seed, n=2, m=2, k=3, K=4, r=8, window=10)
    mod["snoop_threshold"] = THR
    rng = np.random.default_rng(seed + 1000)
    c = rng.standard_normal(2)
    for bl in blocks:                       # values consistent with a truth
        s = rng.standard_normal(2)
        for r in bl:
            F = sum(np.eye(2)[col] * cf for col, _, cf in r["terms"])
            r["value"] = r["h"] @ s + F @ c + r["sigma"] * rng.standard_normal()
    blocks[-1][bad]["value"] += 30 * blocks[-1][bad]["sigma"]
    K, n = len(blocks), mod["n"]
    clean = [list(b) for b in blocks]
    del clean[-1][bad]

    # the reference: only that row is an outlier
    for i in range(K - 1):
        assert np.max(np.abs(_dense_w(mod, blocks, i)[0])) < THR
    w_pre = _dense_w(mod, blocks, K - 1)[0]
    assert np.argmax(np.abs(w_pre)) == bad and abs(w_pre[bad]) > THR
    w_post, v_post, q_post, th, cv = _dense_w(mod, clean, K - 1)
    assert np.max(np.abs(w_post)) < THR

    out = fkf_run([(mod, blocks)], "snoop")[0]["blocks"]
    for i in range(K - 1):
        assert out[i]["summary"]["rows_rejected"] == 0
    b = out[-1]
    rows = b["rows"]
    reasons = rows[:, 0].astype(int)
    assert reasons[bad] == fr.ROW_OUTLIER, "reasons %s" % reasons
    assert np.all(np.delete(reasons, bad) == fr.ROW_USED)
    sm = b["summary"]
    assert sm["rows_rejected"] == 1 and sm["rows_used"] == len(blocks[-1]) - 1
    assert sm["status"] == fr.STATUS_DEGRADED
    assert sm["snoop_iterations"] >= 1
    # the rejected row's w is the statistic that rejected it
    fr.assert_close(rows[bad, fr.ROW_COL["w"]], w_pre[bad], 1e-9, "w of the rejected row")
    # the result equals the dense solution without that row
    nk = K * n
    fr.assert_close(b["c"], th[nk:], 1e-10, "c without the outlier")
    fr.assert_close(b["cov_c"], cv[nk:, nk:], 1e-10, "Cov(c) without the outlier")
    fr.assert_close(b["s"], th[nk - n:nk], 1e-10, "s without the outlier")
    fr.assert_close(b["cov_s"], cv[nk - n:nk, nk - n:nk], 1e-10, "Cov(s) without the outlier")
    keep = np.delete(np.arange(len(blocks[-1])), bad)
    fr.assert_close(rows[keep, fr.ROW_COL["w"]], w_post, 1e-9, "w of the kept rows")
    fr.assert_close(rows[keep, fr.ROW_COL["redundancy"]], q_post, 1e-10, "redundancy of the kept rows")
    sig = np.array([r["sigma"] for r in clean[-1]])
    fr.assert_close(rows[keep, fr.ROW_COL["residual"]], v_post * sig, 1e-10, "residuals of the kept rows")
    k_bad = blocks[-1][bad]["sensor"]
    sen = b["sensors"][k_bad]
    assert sen[fr.SENSOR_COL["rows_rejected"]] == 1
    # a sensor counts as rejected in a block when none of its rows was used
    others = [r for j, r in enumerate(blocks[-1]) if j != bad and r["sensor"] == k_bad]
    assert sen[fr.SENSOR_COL["consecutive_rejected"]] == (0 if others else 1)
    assert b["counters"]["reason4"] == 1


def _dynamic_problem(seed, T=30):
    rng = np.random.default_rng(seed)
    mod, sensors, _ = tc.scenario("reference_sensor")
    mod = dict(mod, snoop_threshold=THR)
    blocks, _, _ = fr.simulate(rng, mod, sensors, T, dt=0.1)
    return mod, blocks


def _assert_only_outlier(out, blocks, tb, bad):
    """Every block solved, every row used but row bad of block tb."""
    for t, b in enumerate(out):
        assert b["rc"] == fr.OK
        exp = [fr.ROW_USED] * len(blocks[t])
        if t == tb:
            exp[bad] = fr.ROW_OUTLIER
        assert list(b["rows"][:, 0].astype(int)) == exp, "block %d reasons" % t


def test_snooping_dynamic(fkf_run):
    """Gross error in one row of block 15: its w before rejection equals the
    whitened block formulation; it is rejected; every block equals the
    augmented Kalman filter run without that row."""
    mod, blocks = _dynamic_problem(61)
    tb, bad = 14, 2
    clean = [list(b) for b in blocks]
    del clean[tb][bad]
    blocks[tb][bad] = dict(blocks[tb][bad], value=blocks[tb][bad]["value"] + 40 * blocks[tb][bad]["sigma"])

    # reference: no other rejections anywhere, that row rejected
    bf = fr.bias_free(mod, clean)
    cal = fr.calibration(mod, bf)
    for t in range(len(clean)):
        assert np.max(np.abs(fr.row_stats(bf[t], cal[t])["w"])) < THR, t
    bf_pre = fr.bias_free(mod, blocks[:tb + 1])
    cal_pre = fr.calibration(mod, bf_pre)
    w_pre = fr.row_stats(bf_pre[tb], cal_pre[tb])["w"]
    assert np.argmax(np.abs(w_pre)) == bad and abs(w_pre[bad]) > THR

    out = fkf_run([(mod, blocks)], "snoop_dyn")[0]["blocks"]
    _assert_only_outlier(out, blocks, tb, bad)
    kf = fr.augmented_kf(mod, clean)
    for t, b in enumerate(out):
        for key in ("s", "cov_s", "c", "cov_c", "cov_sc"):
            fr.assert_close(b[key], kf[t][key], 1e-9, "block %d %s" % (t, key))
    fr.assert_close(out[tb]["rows"][bad, fr.ROW_COL["w"]], w_pre[bad], 1e-9, "w of the rejected row")
    keep = [j for j in range(len(blocks[tb])) if j != bad]
    fr.assert_close(out[tb]["rows"][keep, fr.ROW_COL["w"]], fr.row_stats(bf[tb], cal[tb])["w"], 1e-9,
                    "w of the kept rows")


def test_snooped_block_leaves_window(fkf_run):
    """A block whose outlier snooping took out (by rank-one downdates, not a
    second solve) later leaves a moving window: the window loses exactly
    that block's information without the row.  Every block equals the
    moving-window reference on the data without it: before, while and
    after the block is in the window, and across re-summations."""
    W, tb, bad = 5, 3, 2
    mod, blocks = _dynamic_problem(64, T=4 * W)
    mod = dict(mod, window=W)
    clean = [list(b) for b in blocks]
    del clean[tb][bad]
    blocks[tb][bad] = dict(blocks[tb][bad], value=blocks[tb][bad]["value"] + 40 * blocks[tb][bad]["sigma"])
    out = fkf_run([(mod, blocks)], "snoop_leaves")[0]["blocks"]
    bf = fr.bias_free(mod, clean)
    cal = fr.calibration(mod, bf, window=W)
    assert out[tb]["summary"]["rows_rejected"] == 1
    _assert_only_outlier(out, blocks, tb, bad)
    for t, b in enumerate(out):
        ref = fr.outputs(bf[t], cal[t])
        for key in ("c", "cov_c", "s", "cov_s", "cov_sc"):
            fr.assert_close(b[key], ref[key], 1e-9, "block %d %s" % (t, key))
        assert b["summary"]["dof_window"] == sum(len(r) for r in clean[max(0, t - W + 1):t + 1])
    assert out[-1]["counters"]["resums"] >= 2


def test_faulty_sensor(fkf_run):
    """A sensor rejected in fault_blocks consecutive blocks is marked faulty."""
    mod, blocks = _dynamic_problem(62)
    mod["fault_blocks"] = 3
    for t in range(10, 15):
        for j, r in enumerate(blocks[t]):
            if r["sensor"] == 1:
                blocks[t][j] = dict(r, value=r["value"] + 50 * r["sigma"])
    out = fkf_run([(mod, blocks)], "faulty")[0]["blocks"]
    for t in range(10, 15):
        b = out[t]
        sen = b["sensors"][1]
        j = [r["sensor"] for r in blocks[t]].index(1)
        assert b["rows"][j, 0] == fr.ROW_OUTLIER, "block %d" % t
        assert sen[fr.SENSOR_COL["consecutive_rejected"]] == t - 9, "block %d" % t
        assert sen[fr.SENSOR_COL["rows_rejected"]] == t - 9
        assert sen[fr.SENSOR_COL["faulty"]] == (1 if t - 9 >= 3 else 0), "block %d faulty" % t
        for k in (0, 2):
            assert b["sensors"][k][fr.SENSOR_COL["faulty"]] == 0
    for t in range(10):
        assert out[t]["sensors"][1][fr.SENSOR_COL["consecutive_rejected"]] == 0


def test_snoop_max_iter(fkf_run):
    """At most snoop_max_iter rows are rejected in one block."""
    mod, blocks = _dynamic_problem(63)
    mod["snoop_max_iter"] = 1
    # two sensors bad in block 20: only one of them may be rejected
    for j in (1, 2):
        r = blocks[20][j]
        blocks[20][j] = dict(r, value=r["value"] + (60 if j == 1 else -80) * r["sigma"])
    out = fkf_run([(mod, blocks)], "snoop_iter")[0]["blocks"]
    assert out[20]["summary"]["rows_rejected"] == 1
    # the other gross error stays: the block fails its global test
    assert out[20]["summary"]["status"] == fr.STATUS_INCONSISTENT
    assert not fr.finite_block(out[20])


def _vf_problem(seed, T, W):
    rng = np.random.default_rng(seed)
    mod = fr.model(2, 2, 6, max_rows=6, Q=np.diag([0.001, 0.001]), P0=np.eye(2),
                   c_sigma=[1.0, 1.0], snoop_threshold=0.0, window=W)
    sensors = [fr.sensor(h=[1, 0], bias=0, sigma=0.1), fr.sensor(h=[0, 1], sigma=0.1),
               fr.sensor(h=[1, 1], bias=1, sigma=0.1), fr.sensor(h=[1, -1], sigma=0.1),
               fr.sensor(h=[1, 0.5], sigma=0.1),
               fr.sensor(h=[0.5, 1], sigma=0.1, true_sigma=0.2)]   # 2x its sigma
    blocks, _, _ = fr.simulate(rng, mod, sensors, T, p_missing=0.1)
    return mod, blocks


def test_variance_factor_formula(fkf_run):
    """variance_factor_k = sum v^2 / sum r over the window (whitened v and
    redundancy of each block at its own solve), redundancy_window = sum r."""
    T, W = 60, 25
    mod, blocks = _vf_problem(71, T, W)
    out = fkf_run([(mod, blocks)], "vf_formula")[0]["blocks"]
    bf = fr.bias_free(mod, blocks)
    cal = fr.calibration(mod, bf, window=W)
    stats = [fr.row_stats(bf[t], cal[t]) for t in range(T)]
    for t in (0, 10, W - 1, W, 40, T - 1):
        num = np.zeros(6)
        den = np.zeros(6)
        for i in range(max(0, t - W + 1), t + 1):
            for j, r in enumerate(blocks[i]):
                num[r["sensor"]] += stats[i]["v"][j] ** 2
                den[r["sensor"]] += stats[i]["redundancy"][j]
        sens = out[t]["sensors"]
        fr.assert_close(sens[:, fr.SENSOR_COL["redundancy_window"]], den, 1e-9,
                        "redundancy_window after block %d" % (t + 1))
        # "1 if unknown": the core needs some redundancy (it uses sum r >= 0.5)
        known = den >= 0.5
        vf = sens[:, fr.SENSOR_COL["variance_factor"]]
        fr.assert_close(vf[known], (num / den)[known], 1e-9,
                        "variance_factor after block %d" % (t + 1))
        unk = vf[~known]
        assert np.all((unk == 1.0) | (np.abs(unk - (num / den)[~known]) <= 1e-9 * np.abs(unk))), unk


def test_variance_factor_detects_noisy_sensor(fkf_run):
    """A sensor whose true noise is 2x its sigma: variance factor near 4 over
    a large window; the others near 1 (statistical tolerance; the simplified
    estimator spreads a little of the excess onto the others)."""
    seed = 72
    mod, blocks = _vf_problem(seed, 400, 400)
    b = fkf_run([(mod, blocks)], "vf_stat")[0]["blocks"][-1]
    vf = b["sensors"][:, fr.SENSOR_COL["variance_factor"]]
    assert 3.0 <= vf[5] <= 5.0, "noisy sensor: variance factor %r (seed %d)" % (vf[5], seed)
    assert np.all((vf[:5] >= 0.7) & (vf[:5] <= 1.4)), "others: %s (seed %d)" % (vf[:5], seed)


def test_reweight(fkf_run):
    """reweight: each block uses sigma * sqrt(clamp(variance factor)) with the
    factor from the window before the block (the previous block's output).
    Given those factors the core is the augmented KF with the scaled sigmas;
    (window not yet full: also the augmented KF); the factor stays
    relative to the configured sigma (sum of squared
    engineering residuals / sigma^2 over sum r), and it converges to the
    true variance ratio (4 for the noisy sensor)."""
    T, W = 300, 100
    mod, blocks = _vf_problem(73, T, W)
    mod.update(reweight=1, reweight_min=0.25, reweight_max=16.0)
    out = fkf_run([(mod, blocks)], "reweight")[0]["blocks"]
    k = mod["k"]
    scaled = []
    for t, rows in enumerate(blocks):
        vf = np.ones(k) if t == 0 else out[t - 1]["sensors"][:, fr.SENSOR_COL["variance_factor"]]
        vf = np.clip(vf, 0.25, 16.0)
        scaled.append([dict(r, sigma=r["sigma"] * np.sqrt(vf[r["sensor"]])) for r in rows])
    kf = fr.augmented_kf(mod, scaled[:W])
    bf = fr.bias_free(mod, scaled)
    cal = fr.calibration(mod, bf, window=W)
    for t, b in enumerate(out):
        assert b["rc"] == fr.OK
        ref = fr.outputs(bf[t], cal[t])
        for key in ("s", "cov_s", "c", "cov_c", "cov_sc"):
            fr.assert_close(b[key], ref[key], 1e-9, "block %d %s" % (t, key))
            if t < W:       # window not yet full: the augmented KF as well
                fr.assert_close(b[key], kf[t][key], 1e-9, "block %d %s (KF)" % (t, key))
    for t in (50, T - 1):
        rs = fr.row_stats(bf[t], cal[t])
        fr.assert_close(out[t]["rows"][:, fr.ROW_COL["residual"]], rs["residual"], 1e-9,
                        "block %d residuals (engineering units)" % t)
        num, den = np.zeros(k), np.zeros(k)
        for i in range(max(0, t - W + 1), t + 1):
            ri = out[i]["rows"]
            for j, r in enumerate(blocks[i]):
                num[r["sensor"]] += (ri[j, fr.ROW_COL["residual"]] / r["sigma"]) ** 2
                den[r["sensor"]] += ri[j, fr.ROW_COL["redundancy"]]
        fr.assert_close(out[t]["sensors"][:, fr.SENSOR_COL["variance_factor"]], num / den, 1e-9,
                        "block %d variance factors" % t)
    vf = out[-1]["sensors"][:, fr.SENSOR_COL["variance_factor"]]
    assert 3.2 <= vf[5] <= 4.8, "noisy sensor: %r" % vf[5]
    assert np.all((vf[:5] >= 0.75) & (vf[:5] <= 1.3)), vf[:5]
