"""2. Kalman equivalence: dynamic model, constant c, window >= run length (or
forgetting 1): the core equals an augmented-state Kalman filter on [s; c]
(Joseph form) every block, including blocks with missing sensors and an
empty block."""

import numpy as np
import pytest

import fkfref as fr

TOL = 1e-9


def make_problem(seed, T=30, n=3, with_A=True, **opt):
    rng = np.random.default_rng(seed)
    # sensor 0: reference (no calibration); sensors 1..3: bias + drift
    sensors = [fr.sensor(sigma=rng.uniform(0.05, 0.5))]
    for j in range(3):
        sensors.append(fr.sensor(bias=2 * j, drift=2 * j + 1, sigma=rng.uniform(0.05, 0.5)))
    # one sensor with a fixed h, the others with random h per block
    sensors[2]["h"] = rng.standard_normal(n)
    m = 6
    A = np.eye(n) + 0.15 * rng.standard_normal((n, n))
    mod = fr.model(n, m, len(sensors), max_rows=len(sensors), max_terms=3,
                   Q=fr.random_spd(rng, n, 0.01), P0=fr.random_spd(rng, n, 1.0),
                   c0=0.3 * rng.standard_normal(m),
                   c_sigma=np.tile([1.0, 0.2], 3) * rng.uniform(0.5, 2.0, m),
                   snoop_threshold=0.0, **opt)
    if with_A:
        mod["A"] = A
        mod["x0"] = rng.standard_normal(n)
    blocks, _, _ = fr.simulate(rng, mod, sensors, T, dt=0.1, t_ref=1.5,
                               p_missing=0.3, empty=(7, 8, 19))
    if T > 12:
        blocks[12] = blocks[12][:1]       # a block with a single row
    return mod, blocks


VARIANTS = [
    dict(seed=1, window=1000),
    dict(seed=2, window=30),                    # window == run length
    dict(seed=3, window=0, forgetting=1.0),
    dict(seed=4, window=1000, with_A=False),    # A = identity, x0 = 0 defaults
    dict(seed=5, window=1000, n=1),
]


def _id(v):
    return "seed%d_w%d%s" % (v["seed"], v["window"], "" if v.get("with_A", True) else "_noA")


@pytest.mark.parametrize("var", VARIANTS, ids=_id)
def test_kalman_equivalence(fkf_run, var):
    var = dict(var)
    mod, blocks = make_problem(var.pop("seed"), **var)
    res = fkf_run([(mod, blocks)], "kalman")[0]
    assert res["create"] == fr.OK
    out = res["blocks"]
    kf = fr.augmented_kf(mod, blocks)
    for t, (b, ref) in enumerate(zip(out, kf)):
        assert b["rc"] == fr.OK, "block %d rc %d" % (t, b["rc"])
        assert b["get_rc"] == [fr.OK] * 10, "block %d fkf_get_* %s" % (t, b["get_rc"])
        assert b["summary"] == b["step_summary"], "block %d: fkf_step's and fkf_get_summary's summaries" % t
        bad = fr.finite_block(b)
        assert not bad, "block %d: non-finite %s" % (t, bad)
        for key in ("s", "cov_s", "c", "cov_c", "cov_sc"):
            fr.assert_close(b[key], ref[key], TOL, "block %d %s" % (t, key))
        fr.assert_close(b["c_sd"], np.sqrt(np.diag(ref["cov_c"])), TOL, "block %d c_sd" % t)
        # D follows from the augmented covariance: Cov(s,c) = -D S
        fr.assert_close(b["D"], -ref["cov_sc"] @ np.linalg.inv(ref["cov_c"]), 1e-8,
                        "block %d D" % t)
    # a third, batch reference at the end of the run
    dense = fr.dynamic_dense(mod, blocks)
    for key in ("s", "cov_s", "c", "cov_c", "cov_sc"):
        fr.assert_close(out[-1][key], dense[key], TOL, "dense batch %s" % key)


@pytest.mark.parametrize("seed", [6, 7])
def test_bias_free_recursion_and_rows(fkf_run, seed):
    """x, C, D against the numpy two-stage recursion; per-row residual,
    redundancy, w, MDB, corrected value and sd against the whitened block
    formulation (Qvv = R - R G S G' R); summary counts."""
    mod, blocks = make_problem(seed, window=1000)
    out = fkf_run([(mod, blocks)], "rows")[0]["blocks"]
    bf = fr.bias_free(mod, blocks)
    cal = fr.calibration(mod, bf, window=1000)
    nrows = 0
    per_sensor = np.zeros(mod["k"])
    for t, b in enumerate(out):
        for r in blocks[t]:
            per_sensor[r["sensor"]] += 1
        assert np.all(b["sensors"][:, fr.SENSOR_COL["rows_used"]] == per_sensor)
        assert b["counters"]["blocks"] == t + 1
        assert b["counters"]["rows"] == nrows + len(blocks[t]) == b["counters"]["reason0"]
        for key in ("x", "C", "D"):
            fr.assert_close(b[key], bf[t][key], TOL, "block %d %s" % (t, key))
        sm = b["summary"]
        r = len(blocks[t])
        nrows += r
        assert sm["block"] == t + 1
        assert sm["rows_in"] == r and sm["rows_used"] == r
        assert sm["rows_skipped"] == 0 and sm["rows_rejected"] == 0
        assert sm["dof_window"] == nrows, "dof_window: measurement rows in the window"
        if r == 0:
            assert sm["status"] == fr.STATUS_FORECAST_ONLY
            continue
        assert sm["status"] in (fr.STATUS_OK, fr.STATUS_INCONSISTENT)
        rs = fr.row_stats(bf[t], cal[t])
        rows = b["rows"]
        assert rows.shape == (r, len(fr.ROW_FIELDS))
        assert np.all(rows[:, 0] == fr.ROW_USED)
        for key in ("residual", "redundancy", "w", "mdb", "corrected", "corrected_sd"):
            fr.assert_close(rows[:, fr.ROW_COL[key]], rs[key], TOL, "block %d row %s" % (t, key))
        assert np.all((rows[:, fr.ROW_COL["redundancy"]] >= 0) & (rows[:, fr.ROW_COL["redundancy"]] <= 1))


def test_repeated_terms_add(fkf_run):
    """Two terms on the same column in one row: their F entries add."""
    mod, blocks = make_problem(10, T=15, window=1000)
    blocks = [[dict(r, terms=r["terms"] + [(r["terms"][0][0], fr.LINEAR, 0.5)]) if r["terms"] else r
               for r in b] for b in blocks]
    out = fkf_run([(mod, blocks)], "repeated_terms")[0]["blocks"]
    kf = fr.augmented_kf(mod, blocks)
    for t, (b, ref) in enumerate(zip(out, kf)):
        assert b["rc"] == fr.OK
        for key in ("s", "cov_s", "c", "cov_c", "cov_sc"):
            fr.assert_close(b[key], ref[key], TOL, "block %d %s" % (t, key))


@pytest.mark.parametrize("W", [1000, 7])
def test_block_and_window_statistics(fkf_run, W):
    """summary.chi2 is the block's sum of squared whitened residuals at the
    new c, summary.redundancy the trace of Qvv.  The block has measurement
    and forecast rows; over all of them chi2 is the innovation quadratic
    form (e - M c)' Sig^-1 (e - M c) and trace(Qvv) = r - tr(S N).  Accept
    the measurement-rows-only reading too, but one reading, every block.
    chi2_window: the window objective at the current c, sum over the window
    of ||R_i (Y_i - G_i c)||^2, with or without the prior term."""
    mod, blocks = make_problem(8, T=40, window=W)
    out = fkf_run([(mod, blocks)], "chi2")[0]["blocks"]
    bf = fr.bias_free(mod, blocks)
    cal = fr.calibration(mod, bf, window=W)
    c0 = mod["c0"]
    Pc0 = np.diag(mod["c_sigma"] ** 2)

    def close(a, b, tol=1e-8):
        return abs(a - b) <= tol * max(1.0, abs(b))
    which = {}
    for t, b in enumerate(out):
        sm = b["summary"]
        c, S = cal[t]["c"], cal[t]["S"]
        obj = 0.0
        for i in range(max(0, t - W + 1), t + 1):
            if blocks[i]:
                X, G, Y = bf[i]["X"], bf[i]["G"], bf[i]["Y"]
                v = Y - G @ c
                v = v - X @ np.linalg.lstsq(X, v, rcond=None)[0]
                obj += v @ v
        prior = (c - c0) @ np.linalg.solve(Pc0, c - c0)
        cands = {"chi2": {}, "redundancy": {}, "chi2_window": {"with prior": obj + prior,
                                                               "without prior": obj}}
        if blocks[t]:
            rs = fr.row_stats(bf[t], cal[t])
            cands["chi2"] = {"all rows": rs["chi2_all"], "measurement rows": rs["chi2_meas"]}
            cands["redundancy"] = {"all rows": rs["redundancy_all"],
                                   "measurement rows": float(rs["redundancy"].sum())}
            fr.assert_close(rs["redundancy_all"], len(blocks[t]) - np.trace(S @ bf[t]["N"]),
                            1e-9, "reference trace(Qvv)")
        else:
            assert sm["chi2"] == 0 and sm["redundancy"] == 0, "empty block %d" % t
        for key, cand in cands.items():
            if not cand:
                continue
            hit = [name for name, val in cand.items() if close(sm[key], val)]
            assert hit, "block %d %s = %r: none of %s" % (t, key, sm[key], cand)
            which.setdefault(key, set()).add(hit[0])
        assert sm["dof_window"] == sum(len(r) for r in blocks[max(0, t - W + 1):t + 1])
    for key, names in which.items():
        assert len(names) == 1, "%s: the definition changes between blocks: %s" % (key, names)


def test_gain_terms(fkf_run):
    """FKF_TERM_GAIN: F entry = coef * h' s_forecast, the forecast corrected
    with the current c (the c after the previous block).  With that
    linearisation resolved in numpy, the core equals the augmented KF."""
    rng = np.random.default_rng(9)
    n, T = 2, 25
    mod = fr.model(n, 3, 3, max_rows=3, A=np.array([[1.0, 0.1], [0.0, 1.0]]),
                   Q=np.diag([1e-4, 1e-3]), P0=np.diag([1.0, 0.5]), x0=[5.0, 1.0],
                   c_sigma=[0.5, 0.05, 0.5], snoop_threshold=0.0, window=1000)
    g_true, b_true = 0.03, [0.2, -0.3]
    s = np.array([5.0, 1.0])
    blocks = []
    for t in range(T):
        s = mod["A"] @ s + rng.multivariate_normal(np.zeros(n), mod["Q"])
        rows = []
        for k in range(3):
            if rng.random() < 0.2:
                continue
            h = np.array([1.0, 0.0]) if k < 2 else np.array([0.0, 1.0])
            if k == 0:
                terms, val = [], h @ s
            elif k == 1:
                terms = [(0, fr.LINEAR, 1.0), (1, fr.GAIN, 1.0)]
                val = h @ s * (1 + g_true) + b_true[0]
            else:
                terms, val = [(2, fr.LINEAR, 1.0)], h @ s + b_true[1]
            rows.append(fr.row(k, val + 0.05 * rng.standard_normal(), 0.05, h, terms))
        blocks.append(rows)
    out = fkf_run([(mod, blocks)], "gain")[0]["blocks"]
    lin = fr.resolve_gain(mod, blocks)
    kf = fr.augmented_kf(mod, lin)
    for t, (b, ref) in enumerate(zip(out, kf)):
        assert b["rc"] == fr.OK
        for key in ("s", "cov_s", "c", "cov_c", "cov_sc"):
            fr.assert_close(b[key], ref[key], TOL, "block %d %s" % (t, key))


@pytest.mark.parametrize("sigma", [1e-6, 1e-9])
def test_precise_sensor(fkf_run, sigma):
    """A very precise sensor (whitened rows ~1/sigma against forecast rows
    ~1): still the augmented KF to 1e-9.  (Far below this, sigma/sd(P-)
    under ~1e-10, the core refuses the block with FKF_ESINGULAR.)"""
    mod, blocks = make_problem(5, T=20, window=1000)
    blocks = [[dict(r, sigma=sigma) if r["sensor"] == 0 else r for r in b] for b in blocks]
    out = fkf_run([(mod, blocks)], "precise")[0]["blocks"]
    kf = fr.augmented_kf(mod, blocks)
    for t, (b, ref) in enumerate(zip(out, kf)):
        assert b["rc"] == fr.OK, "block %d rc %d" % (t, b["rc"])
        for key in ("s", "cov_s", "c", "cov_c", "cov_sc"):
            fr.assert_close(b[key], ref[key], TOL, "block %d %s" % (t, key))


def test_precise_blocks_calibration_accuracy(fkf_run):
    """A few very precise blocks (information ~1e8 against a unit prior):
    the augmented KF and the dense batch QR solution agree to ~1e-12; the
    core's square-root information (forgetting mode) must reach 1e-9."""
    mod, blocks = make_problem(33, T=12, window=0, forgetting=1.0)
    for t in (3, 8):
        blocks[t] = [dict(r, sigma=r["sigma"] * 1e-4) for r in blocks[t]]
    out = fkf_run([(mod, blocks)], "precise_blocks")[0]["blocks"]
    kf = fr.augmented_kf(mod, blocks)
    dense = fr.dynamic_dense(mod, blocks)
    for key in ("c", "cov_c", "cov_s"):
        fr.assert_close(kf[-1][key], dense[key], 1e-11, "reference check " + key)
    for t, (b, ref) in enumerate(zip(out, kf)):
        assert b["rc"] == fr.OK
        for key in ("s", "cov_s", "c", "cov_c", "cov_sc"):
            fr.assert_close(b[key], ref[key], TOL, "block %d %s" % (t, key))


def test_very_precise_row_not_refused(fkf_run):
    """Minimal case: two states with a unit forecast, one row measuring the
    first with sigma 1e-11 (>= FKF_MIN_SIGMA, so a valid row)."""
    mod = fr.model(2, 1, 1, max_rows=1, Q=0.01 * np.eye(2), P0=np.eye(2), c_sigma=[1.0],
                   snoop_threshold=0.0, window=10)
    blocks = [[fr.row(0, 0.5, 1e-11, [1.0, 0.0])], [fr.row(0, 0.5, 1e-9, [1.0, 0.0])]]
    out = fkf_run([(mod, blocks)], "precise_row")[0]["blocks"]
    kf = fr.augmented_kf(mod, blocks)
    for t, (b, ref) in enumerate(zip(out, kf)):
        assert b["rc"] == fr.OK, "block %d rc %d" % (t, b["rc"])
        for key in ("s", "cov_s", "c", "cov_c"):
            fr.assert_close(b[key], ref[key], TOL, "block %d %s" % (t, key))
