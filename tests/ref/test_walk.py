"""Random-walk calibration terms (model c_walk, fkf_reopen; fkf-math.md
"Calibration that wanders").  References that do not share the core's
code: the augmented-state Kalman filter on [s; c] whose calibration states
walk with exactly those variances (fkfref.augmented_kf, Joseph form), and
a dense batch least-squares smoother with one unknown per value a walking
term takes (fkfref.walk_dense), which also covers the static model."""

import numpy as np
import pytest

import fkfref as fr
import test_kalman as kal

TOL = 1e-9
KEYS = ("s", "cov_s", "c", "cov_c", "cov_sc")

# test_kalman's problem has m = 6 terms: (bias, drift) of three sensors
WALKS = {
    "one_bias": [4e-3, 0, 0, 0, 0, 0],
    "mixed": [1e-3, 0, 0, 1e-5, 2e-2, 0],
    "all": [1e-3, 1e-5, 2e-3, 1e-6, 5e-3, 1e-4],
}


def walk_problem(seed, walk, T=30, **opt):
    mod, blocks = kal.make_problem(seed, T=T, window=0, forgetting=1.0, **opt)
    mod["c_walk"] = np.asarray(walk, float)
    return mod, blocks


def check_against(out, ref, what, tol=TOL):
    for t, (b, r) in enumerate(zip(out, ref)):
        assert b["rc"] == fr.OK, "%s block %d rc %d" % (what, t, b["rc"])
        assert b["get_rc"] == [fr.OK] * 10, "%s block %d" % (what, t)
        bad = fr.finite_block(b)
        assert not bad, "%s block %d: non-finite %s" % (what, t, bad)
        for key in KEYS:
            fr.assert_close(b[key], r[key], tol, "%s block %d %s" % (what, t, key))


@pytest.mark.parametrize("walk", list(WALKS))
@pytest.mark.parametrize("seed", [61, 62])
def test_walk_equals_augmented_kf(fkf_run, seed, walk):
    """Dynamic model, missing rows, empty blocks, a one-row block: every
    block equals the augmented KF with diag(c_walk) in its calibration
    block; the last block also the batch smoother.  D = -Cov(s,c) Cov(c)^-1
    and chi2_window is the running sum of the KF's normalised innovations
    squared (the walk mode's documented meaning)."""
    mod, blocks = walk_problem(seed, WALKS[walk])
    out = fkf_run([(mod, blocks)], "walk")[0]["blocks"]
    kf = fr.augmented_kf(mod, blocks)
    check_against(out, kf, walk)
    nis = np.cumsum([r["nis"] for r in kf])
    rows = np.cumsum([len(b) for b in blocks])
    for t, b in enumerate(out):
        fr.assert_close(b["D"], -kf[t]["cov_sc"] @ np.linalg.inv(kf[t]["cov_c"]), 1e-8,
                        "block %d D" % t)
        fr.assert_close(b["summary"]["chi2_window"], nis[t], 1e-9, "block %d chi2_window" % t)
        assert b["summary"]["dof_window"] == rows[t]
    dense = fr.walk_dense(mod, blocks)
    for key in KEYS:
        fr.assert_close(out[-1][key], dense[key], TOL, "batch smoother %s" % key)
    # the walk matters: a constant-calibration reference is far off
    const = fr.augmented_kf(dict(mod, c_walk=np.zeros(mod["m"])), blocks)
    assert fr.relerr(out[-1]["cov_c"], const[-1]["cov_c"]) > 1e-2


def test_walk_static_model(fkf_run):
    """Static model (Helmert-Wolf blocks, states new every block): every
    block equals the batch smoother over the blocks so far."""
    rng = np.random.default_rng(63)
    n, m, T = 2, 3, 15
    mod = fr.model(n, m, 4, max_rows=4, dynamics=fr.STATIC, c_sigma=[1.0, 0.5, 2.0],
                   c0=[0.1, -0.2, 0.3], snoop_threshold=0.0, window=0, forgetting=1.0,
                   c_walk=[1e-2, 0.0, 3e-3])
    blocks = []
    for t in range(T):
        rows = [fr.row(0, rng.standard_normal(), 0.1, [1.0, 0.0]),
                fr.row(1, rng.standard_normal(), 0.2, [0.0, 1.0], [(0, fr.LINEAR, 1.0)]),
                fr.row(2, rng.standard_normal(), 0.1, [1.0, 1.0], [(1, fr.LINEAR, 1.0)]),
                fr.row(3, rng.standard_normal(), 0.3, [1.0, -1.0],
                       [(2, fr.LINEAR, 1.0), (0, fr.LINEAR, 0.5)])]
        blocks.append(rows)
    out = fkf_run([(mod, blocks)], "static")[0]["blocks"]
    ref = [fr.walk_dense(mod, blocks[:t + 1]) for t in range(T)]
    check_against(out, ref, "static")
    const = fr.walk_dense(dict(mod, c_walk=np.zeros(m)), blocks)
    assert fr.relerr(out[-1]["cov_c"], const["cov_c"]) > 1e-2


def test_walk_gain_terms(fkf_run):
    """FKF_TERM_GAIN with a walking gain and bias: linearised at the
    forecast corrected with the current c, which is the augmented KF's
    predicted s (the walk does not move the mean)."""
    rng = np.random.default_rng(64)
    n, T = 2, 25
    A = np.array([[1.0, 0.1], [0.0, 1.0]])
    mod = fr.model(n, 3, 3, max_rows=3, A=A, Q=np.diag([1e-4, 1e-3]), P0=np.diag([1.0, 0.5]),
                   x0=[5.0, 1.0], c_sigma=[0.5, 0.05, 0.5], snoop_threshold=0.0, window=0,
                   forgetting=1.0, c_walk=[1e-3, 1e-5, 0.0])
    s = np.array([5.0, 1.0])
    blocks = []
    for t in range(T):
        s = A @ s + rng.multivariate_normal(np.zeros(n), mod["Q"])
        rows = []
        for k in range(3):
            h = np.array([1.0, 0.0]) if k < 2 else np.array([0.0, 1.0])
            if k == 0:
                terms, val = [], h @ s
            elif k == 1:
                terms, val = [(0, fr.LINEAR, 1.0), (1, fr.GAIN, 1.0)], h @ s * 1.03 + 0.2
            else:
                terms, val = [(2, fr.LINEAR, 1.0)], h @ s - 0.3
            rows.append(fr.row(k, val + 0.05 * rng.standard_normal(), 0.05, h, terms))
        blocks.append(rows)
    out = fkf_run([(mod, blocks)], "gain")[0]["blocks"]
    check_against(out, fr.augmented_kf(mod, blocks), "gain")


@pytest.mark.parametrize("walk", ["none", "mixed"])
def test_reopen_is_an_impulse(fkf_run, walk):
    """fkf_reopen(col, var) before block t equals the augmented KF with
    var added to that term's process noise at block t only; two reopens
    before one block add; a constant model (no c_walk at all) stays exact
    after its first reopen."""
    mod, blocks = walk_problem(65, WALKS["mixed"], T=26)
    if walk == "none":
        del mod["c_walk"]
    fed = (blocks[:6] + [fr.reopen(0, 0.3)] + blocks[6:14] + [fr.reopen(4, 0.2), fr.reopen(4, 0.05),
           fr.reopen(1, 1e-3)] + blocks[14:])
    res = fkf_run([(mod, fed)], "reopen")[0]
    assert res["reopens"] == [fr.OK] * 4
    impulses = {6: {0: 0.3}, 14: {4: 0.25, 1: 1e-3}}
    kf = fr.augmented_kf(mod, blocks, impulses)
    check_against(res["blocks"], kf, "reopen")
    # without the impulses the same run is far off after block 6
    plain = fr.augmented_kf(mod, blocks)
    assert fr.relerr(res["blocks"][6]["cov_c"], plain[6]["cov_c"]) > 1e-2
    nis = np.cumsum([r["nis"] for r in kf])
    for t in range(6, len(blocks)):
        fr.assert_close(res["blocks"][t]["summary"]["chi2_window"], nis[t], 1e-9,
                        "block %d chi2_window" % t)


def test_reopen_refused(fkf_run):
    """Bad reopens are FKF_EINVAL and change nothing; a moving window
    refuses every reopen."""
    mod, blocks = walk_problem(66, WALKS["one_bias"], T=6)
    bad = [(6, 0.1), (0, 0.0), (0, -1.0), (0, float("nan")), (0, float("inf")), (0, 1e30)]
    fed = blocks[:3] + [fr.reopen(c, v) for c, v in bad] + blocks[3:]
    res = fkf_run([(mod, fed)], "reopen_bad")[0]
    assert res["reopens"] == [fr.EINVAL] * len(bad)
    check_against(res["blocks"], fr.augmented_kf(mod, blocks), "after refused reopens")
    wmod, wblocks = kal.make_problem(66, T=4, window=10)
    res = fkf_run([(wmod, wblocks[:2] + [fr.reopen(0, 0.1)] + wblocks[2:])], "reopen_window")[0]
    assert res["reopens"] == [fr.EINVAL]
    check_against(res["blocks"], fr.augmented_kf(wmod, wblocks), "window after reopen")


@pytest.mark.parametrize("dynamics", [fr.DYNAMIC, fr.STATIC])
def test_forecast_gap_walks(fkf_run, dynamics):
    """fkf_forecast over g blocks with walking terms: the states and the
    calibration as after g empty blocks of the reference (Cov(c) grows by
    g c_walk; a pending reopen is applied at the gap's first block), and
    the blocks after the gap continue exactly."""
    g, start = 11, 15
    if dynamics == fr.DYNAMIC:
        mod, blocks = walk_problem(67, WALKS["mixed"], T=start + g + 8)
        timeline = [b if not start <= i < start + g else [] for i, b in enumerate(blocks)]
    else:
        rng = np.random.default_rng(67)
        mod = fr.model(1, 2, 2, max_rows=2, dynamics=fr.STATIC, c_sigma=[1.0, 0.5],
                       snoop_threshold=0.0, window=0, forgetting=1.0, c_walk=[2e-3, 0.0])
        blocks = [[fr.row(0, rng.standard_normal(), 0.1, [1.0]),
                   fr.row(1, rng.standard_normal(), 0.1, [1.0], [(0, fr.LINEAR, 1.0)])]
                  for _ in range(start + g + 8)]
        timeline = blocks  # a static reference has no empty blocks: see below
    fed = blocks[:start] + [fr.reopen(1, 0.04), fr.forecast(g)] + blocks[start + g:]
    res = fkf_run([(mod, fed)], "gap")[0]
    assert res["reopens"] == [fr.OK]
    out = res["blocks"]
    impulses = {start: {1: 0.04}}
    if dynamics == fr.DYNAMIC:
        ref = fr.augmented_kf(mod, timeline, impulses)
        idx = list(range(start)) + [start + g - 1] + list(range(start + g, len(blocks)))
        check_against(out, [ref[i] for i in idx], "gap")
    else:
        # static: the gap's walk is g blocks' worth before the next block
        kept = blocks[:start] + blocks[start + g:]
        imp = {start: {0: (g) * 2e-3, 1: 0.04}}
        ref = [fr.walk_dense(mod, kept[:t + 1], imp) for t in range(len(kept))]
        fc = out[start]
        fr.assert_close(fc["c"], ref[start - 1]["c"], TOL, "gap c")
        fr.assert_close(fc["cov_c"], ref[start - 1]["cov_c"] + np.diag([g * 2e-3, 0.04]), TOL,
                        "gap cov_c")
        fr.assert_close(fc["cov_sc"], ref[start - 1]["cov_sc"], TOL, "gap cov_sc")
        fr.assert_close(fc["s"], ref[start - 1]["s"], TOL, "gap s")
        check_against(out[:start] + out[start + 1:], ref, "static gap")
    # a forecast is not a block: summary and counters are the last block's
    assert out[start]["summary"] == out[start - 1]["summary"]
    assert out[start]["counters"] == out[start - 1]["counters"]


def test_window_and_walk_refused(fkf_run):
    """A moving window with any walking term is refused (FKF_EINVAL at
    check and create); so are negative, NaN, infinite walk variances; a
    window with all-zero walks is fine."""
    runs = []
    for window, walk in ((10, [0, 1e-3]), (0, [-1e-3, 0]), (0, [float("nan"), 0]),
                         (0, [float("inf"), 0]), (10, [0.0, 0.0])):
        mod = fr.model(1, 2, 1, max_rows=1, Q=[[0.01]], P0=[[1.0]], c_sigma=[1.0, 1.0],
                       window=window, c_walk=walk)
        runs.append((mod, [[fr.row(0, 1.0, 0.1, [1.0], [(0, fr.LINEAR, 1.0)])]]))
    res = fkf_run(runs, "refused")
    for r in res[:4]:
        assert r["check"] == fr.EINVAL and r["create"] == fr.EINVAL and r["memsize"] == 0
    assert res[4]["check"] == fr.OK and res[4]["blocks"][0]["rc"] == fr.OK


@pytest.mark.parametrize("opt", [dict(window=0, forgetting=1.0), dict(window=0, forgetting=0.9),
                                 dict(window=12)], ids=["lambda1", "lambda0.9", "window"])
def test_zero_walk_is_the_constant_filter(fkf_run, opt):
    """All-zero c_walk runs the constant-calibration code: the same numbers
    bit for bit as without c_walk."""
    mod, blocks = kal.make_problem(68, T=25, **opt)
    zero = dict(mod, c_walk=np.zeros(mod["m"]))
    a, b = fkf_run([(mod, blocks), (zero, blocks)], "zero")
    for t, (x, y) in enumerate(zip(a["blocks"], b["blocks"])):
        for key in KEYS + ("x", "C", "D", "rows", "sensors", "summary"):
            assert np.array_equal(np.asarray(x[key] if key != "summary" else list(x[key].values())),
                                  np.asarray(y[key] if key != "summary" else list(y[key].values()))), \
                "block %d %s" % (t, key)


def fading_kf(mod, blocks, lam, impulses=None):
    """The documented walk mode with forgetting lambda < 1 (stabilised
    forgetting): the augmented KF (walks and impulses as augmented_kf)
    whose predicted calibration marginal N(c, P) becomes, every block, the
    one with information lambda P^-1 + (1 - lambda) P_c0^-1 and information
    mean lambda P^-1 c + (1 - lambda) P_c0^-1 c0 (it forgets towards the
    prior), the states' conditional on c kept (s | c unchanged)."""
    n, m = mod["n"], mod["m"]
    A, Q, x0, P0, c0, Pc0 = fr._model_mats(mod)
    xa = np.concatenate([x0, c0])
    Pa = np.zeros((n + m, n + m))
    Pa[:n, :n], Pa[n:, n:] = P0, Pc0
    Phi = np.eye(n + m)
    Phi[:n, :n] = A
    out = []
    for t, rows in enumerate(blocks):
        Qa = np.zeros((n + m, n + m))
        Qa[:n, :n], Qa[n:, n:] = Q, np.diag(fr._walk_var(mod, t, impulses))
        xa = Phi @ xa
        Pa = Phi @ Pa @ Phi.T + Qa
        Pcc, Psc = Pa[n:, n:], Pa[:n, n:]
        D = -Psc @ np.linalg.inv(Pcc)
        Cc = Pa[:n, :n] - Psc @ np.linalg.solve(Pcc, Psc.T)
        Ic = lam * np.linalg.inv(Pcc) + (1 - lam) * np.linalg.inv(Pc0)
        c_new = np.linalg.solve(Ic, lam * np.linalg.solve(Pcc, xa[n:])
                                + (1 - lam) * np.linalg.solve(Pc0, c0))
        xa = np.concatenate([xa[:n] - D @ (c_new - xa[n:]), c_new])
        Pcc = np.linalg.inv(Ic)
        Pa = np.block([[Cc + D @ Pcc @ D.T, -D @ Pcc], [-Pcc @ D.T, Pcc]])
        if rows:
            H, F, z, sig = fr.block_arrays(rows, n, m)
            xa, Pa, _ = fr.joseph_update(xa, Pa, np.hstack([H, F]), z, sig)
        Pa = 0.5 * (Pa + Pa.T)
        out.append({"s": xa[:n], "cov_s": Pa[:n, :n], "c": xa[n:], "cov_c": Pa[n:, n:],
                    "cov_sc": Pa[:n, n:]})
    return out


def test_walk_with_forgetting(fkf_run):
    """lambda < 1 with walks: stabilised forgetting of the whole calibration
    information, as documented in fkf.h.  With constant terms it is the
    constant filter's forgetting (the prior is never forgotten): the same
    reference equals fkfref.calibration there, so a reopen in a constant
    filter with lambda < 1 continues that filter exactly."""
    mod, blocks = walk_problem(69, WALKS["mixed"], T=25)
    mod["forgetting"] = 0.95
    out = fkf_run([(mod, blocks)], "fading")[0]["blocks"]
    check_against(out, fading_kf(mod, blocks, 0.95), "fading")
    cmod, cblocks = kal.make_problem(71, T=20, window=0, forgetting=0.9)
    ref = fading_kf(cmod, cblocks, 0.9)
    cal = fr.calibration(cmod, fr.bias_free(cmod, cblocks), forgetting=0.9)
    for t in range(len(cblocks)):
        fr.assert_close(ref[t]["cov_c"], cal[t]["S"], 1e-9, "reference check block %d" % t)
        fr.assert_close(ref[t]["c"], cal[t]["c"], 1e-9, "reference check block %d" % t)
    res = fkf_run([(cmod, cblocks[:5] + [fr.reopen(2, 0.4)] + cblocks[5:])], "fading_reopen")[0]
    check_against(res["blocks"], fading_kf(cmod, cblocks, 0.9, {5: {2: 0.4}}),
                  "fading after a reopen")


# --------------------------------------------------------------------------
# consistency by Monte Carlo, and the motivating comparison (issue 11)

# Fixed seed.  A 95 % band check fails for 5 % of the seeds even with an
# exact filter: seed 1101 gives a states NEES of 0.537 at block 200, and
# the numpy augmented KF on the same draws gives the same 0.537 (its mean
# over all 200 blocks is 0.99): an unlucky draw, not the core.
MC_RUNS, MC_T, MC_SEED = 60, 200, 7
WANDER = 2e-3   # walk variance per block of the wandering bias (q^2 T)


def wander_plant(rng, T=MC_T):
    """One random-walk state measured by a reference sensor (no bias) and
    three biased ones: bias 0 wanders (a true random walk of WANDER per
    block), biases 1 and 2 are constant.  The truth is drawn from the
    model's priors; the walk starts at the first block, as in the core."""
    mod = fr.model(1, 3, 4, max_rows=4, Q=[[0.01]], P0=[[1.0]], c_sigma=[0.5, 0.5, 0.5],
                   snoop_threshold=0.0, window=0, forgetting=1.0, c_walk=[WANDER, 0.0, 0.0])
    sig = [0.1, 0.1, 0.1, 0.1]
    s = rng.normal(0.0, 1.0, 1)
    c = rng.normal(0.0, 0.5, 3)
    blocks, s_true, c_true = [], [], []
    for _ in range(T):
        s = s + rng.normal(0.0, 0.1, 1)
        c = c + np.array([rng.normal(0.0, np.sqrt(WANDER)), 0.0, 0.0])
        rows = [fr.row(0, s[0] + sig[0] * rng.standard_normal(), sig[0], [1.0])]
        for k in range(1, 4):
            rows.append(fr.row(k, s[0] + c[k - 1] + sig[k] * rng.standard_normal(), sig[k], [1.0],
                               [(k - 1, fr.LINEAR, 1.0)]))
        blocks.append(rows)
        s_true.append(s.copy())
        c_true.append(c.copy())
    return mod, blocks, np.array(s_true), np.array(c_true)


def nees(e, P):
    return float(e @ np.linalg.solve(np.atleast_2d(P), e))


def test_walk_nees_and_memory_comparison(fkf_run):
    """Walk configured at the true intensity: mean NEES of the states and of
    the calibration over the runs in the 95 % chi-square band at the end
    (99.9 % at intermediate blocks).  Then the same draws with a moving
    window short enough to follow the wandering bias and no walk: the
    constant biases get worse and the wandering bias's sd is far too small
    (its NEES outside the band) - the walk model is the consistent one."""
    from scipy.stats import chi2
    rng = np.random.default_rng(MC_SEED)
    draws = [wander_plant(rng) for _ in range(MC_RUNS)]
    W = 20
    window_mod = dict(draws[0][0], window=W)
    del window_mod["c_walk"]
    out = fkf_run([(mod, blocks) for mod, blocks, _, _ in draws], "mc_walk")
    win = fkf_run([(window_mod, blocks) for _, blocks, _, _ in draws], "mc_window")

    def band(dof, conf):
        return chi2.ppf([(1 - conf) / 2, (1 + conf) / 2], MC_RUNS * dof) / MC_RUNS

    for t, conf in ((MC_T - 1, 0.95), (49, 0.999), (119, 0.999)):
        ns = np.mean([nees(st[t] - r["blocks"][t]["s"], r["blocks"][t]["cov_s"])
                      for r, (_, _, st, _) in zip(out, draws)])
        nc = np.mean([nees(ct[t] - r["blocks"][t]["c"], r["blocks"][t]["cov_c"])
                      for r, (_, _, _, ct) in zip(out, draws)])
        for label, val, dof in (("states", ns, 1), ("calibration", nc, 3)):
            lo, hi = band(dof, conf)
            assert lo <= val <= hi, ("walk model: mean NEES of %s at block %d = %.3f outside the "
                                     "%g band [%.3f, %.3f] (%d runs, seed %d)"
                                     % (label, t + 1, val, conf, lo, hi, MC_RUNS, MC_SEED))
    t = MC_T - 1

    def summary(res):
        const = np.sqrt(np.mean([(ct[t, 1:] - r["blocks"][t]["c"][1:]) ** 2
                                 for r, (_, _, _, ct) in zip(res, draws)]))
        wander = np.mean([(ct[t, 0] - r["blocks"][t]["c"][0]) ** 2 / r["blocks"][t]["cov_c"][0, 0]
                          for r, (_, _, _, ct) in zip(res, draws)])
        wrms = np.sqrt(np.mean([(ct[t, 0] - r["blocks"][t]["c"][0]) ** 2
                                for r, (_, _, _, ct) in zip(res, draws)]))
        return const, wander, wrms
    wc, wn, wr = summary(out)
    oc, on, orr = summary(win)
    print("\nissue 11 comparison (%d runs, %d blocks, seed %d):" % (MC_RUNS, MC_T, MC_SEED))
    print("  walk per term : constant biases RMS %.4f; wandering bias RMS %.4f, NEES %.2f"
          % (wc, wr, wn))
    print("  window %3d    : constant biases RMS %.4f; wandering bias RMS %.4f, NEES %.2f"
          % (W, oc, orr, on))
    lo, hi = band(1, 0.95)
    assert lo <= wn <= hi, "walk model: wandering bias NEES %.2f outside [%.2f, %.2f]" % (wn, lo, hi)
    assert on > hi, "window model: wandering bias NEES %.2f inside the band?" % on
    assert wc < oc, "constant biases: walk model RMS %.4f not below window model %.4f" % (wc, oc)


def test_walk_with_snooping(fkf_run):
    """Data snooping re-solves a walking block (the collapsed prior is used
    again for each solve): a gross error is rejected and the block equals
    the augmented KF without that row."""
    mod, blocks = walk_problem(70, WALKS["mixed"], T=20)
    mod["snoop_threshold"] = 3.29
    t_bad = 10
    j_bad = next(j for j, r in enumerate(blocks[t_bad]) if r["terms"])
    blocks[t_bad][j_bad] = dict(blocks[t_bad][j_bad], value=blocks[t_bad][j_bad]["value"] + 50.0)
    out = fkf_run([(mod, blocks)], "snoop")[0]["blocks"]
    assert out[t_bad]["rows"][j_bad, fr.ROW_COL["reason"]] == fr.ROW_OUTLIER
    assert out[t_bad]["summary"]["rows_rejected"] == 1
    clean = [b if t != t_bad else [r for j, r in enumerate(b) if j != j_bad]
             for t, b in enumerate(blocks)]
    check_against(out, fr.augmented_kf(mod, clean), "snooped")
