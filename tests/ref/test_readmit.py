"""6. Re-admission (issue 11, point 3): a sensor that data snooping has
taken out comes back, by itself when its readings fit again, or through a
step in its bias that the core finds in its misclosures and re-opens.

One plant, nine sensors on two random-walk states (four on each, a
reference without bias among them, and one on their sum); sensor 2 is the
one that misbehaves.  The truth is simulated here in numpy (fixed seeds,
printed); the core runs through fkf_run with the sensors' bias columns.

- offset: sensor 2 reads 10 prior sigmas off from the first block;
- step: its bias steps by 20 noise sigmas at block 500;
- stuck: it reads one constant value for a minute (blocks 300..899),
  then is right again;
- frozen: as stuck, but its electronics still add their noise (the
  reading no longer follows the process; only the misclosures' scatter
  can tell this from a step);
- stuck on a slow process: the truth creeps away from the stuck value, so
  over L blocks the misclosures look like a step; only the readings'
  own scatter (none) tells (without that test: 13 false steps).

Each is back (a row used) within 2 L blocks of its trouble; a stuck or
frozen sensor is never taken as a step; the states and the other biases
stay within 3 sd of the truth (jointly: their NEES), the bad sensor's own
bias too once it is back.  The step's re-opening is checked against an
augmented-state Kalman filter given the same rows and an impulse of
exactly the documented variance (offset^2 + its variance), and the step
statistic against one computed from that reference's own numbers.
"""

import numpy as np
import pytest
from scipy.stats import chi2

import fkfref as fr

L = 10              # readmit_blocks (the core's default)
SIG = 0.1           # every sensor's noise sd
Q_BLOCK = 1.5       # per-block random-walk sd of both states: the process moves
C_SIGMA = 0.5       # prior sd of every bias
T = 1200            # blocks of 0.1 s
THR = 3.29
# four sensors on each state (snooping with fewer can blame the wrong one
# of two that disagree, which is no matter of re-admission), one on the sum
H = [[1, 0]] * 4 + [[0, 1]] * 4 + [[1, 1]]
BIAS_COL = [-1, 0, 1, 2, -1, 3, 4, 5, 6]   # sensors 0 and 4 are references
K, M = len(H), 7
BAD = 2                            # sensor that misbehaves; its bias column
BAD_COL = 1
OTHER_COLS = [0, 2, 3, 4, 5, 6]
STEP_AT, STEP = 500, 20 * SIG
STUCK_FROM, STUCK_TO = 300, 900   # blocks [from, to): one minute
SEEDS = {"offset": 1101, "step": 1102, "stuck": 1103, "frozen": 1104}


def chi2_wh(dof, z):
    """Chi-square quantile by Wilson-Hilferty (z: the normal quantile), as
    the core computes it: a few per cent, enough for a decision, and the
    same numbers here so that the reference decides in the same block."""
    a = 2.0 / (9.0 * dof)
    t = 1.0 - a + z * np.sqrt(a)
    return dof * t ** 3 if t > 0 else 0.0


Z999 = 3.090232306167813


def plant_model(q=Q_BLOCK, **opt):
    mod = fr.model(2, M, K, max_rows=K, A=np.eye(2), Q=np.eye(2) * q ** 2,
                   P0=np.eye(2) * 4.0, x0=[0.0, 0.0], c_sigma=[C_SIGMA] * M,
                   snoop_threshold=THR, window=0, forgetting=1.0,
                   readmit_blocks=L, bias_col=BIAS_COL)
    mod.update(opt)
    return mod


def simulate(case, seed, q=Q_BLOCK, creep=0.0):
    """Blocks of rows and the truth per block: states (T x 2), biases
    (T x M); q: the states' random walk per block, creep: what state 0
    moves on top of it per block while a sensor is stuck."""
    rng = np.random.default_rng(seed)
    c = rng.normal(0.0, C_SIGMA, M)
    if case == "offset":
        c[BAD_COL] = 10 * C_SIGMA
    if case == "step":
        c[BAD_COL] = C_SIGMA    # then 5 prior sd after the step
    s = rng.normal(0.0, 2.0, 2)
    blocks, s_true, c_true = [], [], []
    held = None
    for t in range(T):
        s = s + rng.normal(0.0, q, 2)
        if STUCK_FROM <= t < STUCK_TO:
            s[0] += creep
        if case == "step" and t == STEP_AT:
            c[BAD_COL] += STEP
        rows = []
        for k in range(K):
            h = np.array(H[k], float)
            terms = [] if BIAS_COL[k] < 0 else [(BIAS_COL[k], fr.LINEAR, 1.0)]
            val = h @ s + (c[BIAS_COL[k]] if BIAS_COL[k] >= 0 else 0.0) + SIG * rng.standard_normal()
            if k == BAD and case in ("stuck", "frozen") and STUCK_FROM <= t < STUCK_TO:
                if held is None:
                    held = blocks[-1][BAD]["value"]
                val = held + (SIG * rng.standard_normal() if case == "frozen" else 0.0)
            rows.append(fr.row(k, val, SIG, h, terms))
        blocks.append(rows)
        s_true.append(s.copy())
        c_true.append(c.copy())
    return blocks, np.array(s_true), np.array(c_true)


def sensor_col(out, k, field):
    return np.array([b["sensors"][k][fr.SENSOR_COL[field]] for b in out])


def used(out, k):
    """Per block: sensor k's row used (every sensor has one row a block)."""
    return np.array([b["rows"][k, 0] == fr.ROW_USED for b in out])


def zscores(out, s_true, c_true, cols):
    zs = np.array([(b["s"] - s_true[t]) / np.sqrt(np.diag(b["cov_s"])) for t, b in enumerate(out)])
    zc = np.array([(b["c"][cols] - c_true[t][cols]) / b["c_sd"][cols] for t, b in enumerate(out)])
    return np.hstack([zs, zc])


def nees(out, s_true, c_true, cols):
    """Per block: the normalised error squared of the states and the
    calibration columns cols together, with their joint covariance (the
    biases of sensors on one state share the error of its reference: one
    by one their z move together)."""
    res = []
    for t, b in enumerate(out):
        e = np.concatenate([b["s"] - s_true[t], b["c"][cols] - c_true[t][cols]])
        sc = b["cov_sc"][:, cols]
        P = np.block([[b["cov_s"], sc], [sc.T, b["cov_c"][np.ix_(cols, cols)]]])
        res.append(float(e @ np.linalg.solve(P, e)))
    return np.array(res)


def assert_others_within(out, s_true, c_true, case, seed):
    """States and the other sensors' biases within 3 sigma of the truth
    throughout, jointly (their NEES, 8 degrees of freedom; one by one the
    biases of the sensors on one state move together, with the error of its
    reference).  A right filter's NEES at a given block is chi-square, but
    over a run its bias part wanders slowly (estimates from all data so
    far), so a fraction of blocks beyond a quantile is no test: the bound
    for every block is the 1 - 1e-7 quantile (48.0; 60 runs of this plant
    without a bad sensor: at most 39.4; a bad reading taken in makes
    hundreds), and at the last block the 0.999 quantile (26.1)."""
    e = nees(out, s_true, c_true, OTHER_COLS)
    dof = 2 + len(OTHER_COLS)
    q_end, q_max = chi2.ppf(0.999, dof), chi2.isf(1e-7, dof)
    print("readmit %s (seed %d): others' NEES max %.1f (bound %.1f), mean %.1f, last %.1f (bound %.1f)"
          % (case, seed, e.max(), q_max, e.mean(), e[-1], q_end))
    assert e.max() <= q_max, "%s (seed %d): NEES %.1f at block %d" % (case, seed, e.max(), np.argmax(e))
    assert e[-1] <= q_end, "%s (seed %d): NEES %.1f at the end" % (case, seed, e[-1])
    for k in range(K):
        if k != BAD:
            assert not sensor_col(out, k, "step").any(), "%s (seed %d): sensor %d taken as a step" % (
                case, seed, k)


def run_case(fkf_run, case, **opt):
    seed = SEEDS[case]
    blocks, s_true, c_true = simulate(case, seed)
    out = fkf_run([(plant_model(**opt), blocks)], "readmit_" + case)[0]["blocks"]
    assert all(b["rc"] == fr.OK for b in out), "seed %d" % seed
    return seed, blocks, s_true, c_true, out


def back_after(out, start):
    """First block >= start where the bad sensor's row is used."""
    u = used(out, BAD)
    idx = np.nonzero(u[start:])[0]
    return start + int(idx[0]) if idx.size else None


def test_offset_from_the_start(fkf_run):
    seed, blocks, s_true, c_true, out = run_case(fkf_run, "offset")
    u = used(out, BAD)
    first_out = int(np.nonzero(~u)[0][0])
    assert first_out <= 1, "seed %d: 10 prior sd off, still used at first (block %d)" % (seed, first_out)
    steps = np.nonzero(sensor_col(out, BAD, "step"))[0]
    back = back_after(out, first_out)
    print("readmit offset (seed %d): rejected from block %d, step found at block %s, used again at "
          "block %s: back after %s blocks" % (seed, first_out, steps[:3], back,
                                              None if back is None else back - first_out + 1))
    assert back is not None and back - first_out + 1 <= 2 * L, "seed %d: not back within 2 L" % seed
    assert steps.size >= 1 and steps[0] < back, "seed %d: back without a step" % seed
    assert sensor_col(out, BAD, "readmitted")[back] == 1
    assert sensor_col(out, BAD, "readmissions")[-1] >= 1
    # the step found is the offset from the prior (c0 = 0)
    size = sensor_col(out, BAD, "step_size")[steps[0]]
    sd = sensor_col(out, BAD, "step_sd")[steps[0]]
    assert abs(size - c_true[0][BAD_COL]) <= 3 * sd + 3 * SIG, (size, sd, c_true[0][BAD_COL])
    # used from then on, and its bias right
    assert np.mean(u[back:]) >= 0.99, "seed %d: used in %.3f of blocks after" % (seed, np.mean(u[back:]))
    zb = (np.array([b["c"][BAD_COL] for b in out]) - c_true[:, BAD_COL]) / sensor_bias_sd(out)
    assert np.abs(zb[back + 20:]).max() <= 4.5 and abs(zb[-1]) <= 3, "seed %d: z %s" % (seed, zb[-5:])
    assert_others_within(out, s_true, c_true, "offset", seed)


def sensor_bias_sd(out):
    return np.array([b["c_sd"][BAD_COL] for b in out])


def test_step_mid_run(fkf_run):
    seed, blocks, s_true, c_true, out = run_case(fkf_run, "step")
    u = used(out, BAD)
    assert np.mean(u[:STEP_AT]) >= 0.99
    assert not u[STEP_AT], "seed %d: a 20 sd step not rejected" % seed
    steps = np.nonzero(sensor_col(out, BAD, "step"))[0]
    back = back_after(out, STEP_AT)
    print("readmit step (seed %d): step at block %d, found at block %s, used again at block %s: "
          "back after %s blocks" % (seed, STEP_AT, steps, back,
                                    None if back is None else back - STEP_AT + 1))
    assert back is not None and back - STEP_AT + 1 <= 2 * L, "seed %d: not back within 2 L" % seed
    assert steps.size >= 1 and STEP_AT <= steps[0] < back, "seed %d: steps %s" % (seed, steps)
    # the rows right after the step found fit with the re-opened variance
    assert u[steps[0] + 1], "seed %d: rejected again right after the re-opening" % seed
    assert sensor_col(out, BAD, "readmitted")[back] == 1
    size = sensor_col(out, BAD, "step_size")[steps[0]]
    sd = sensor_col(out, BAD, "step_sd")[steps[0]]
    assert abs(size - STEP) <= 3 * sd + 3 * SIG / np.sqrt(L), (size, sd)
    assert np.mean(u[back:]) >= 0.99
    # the bias converges to the new truth
    zb = (np.array([b["c"][BAD_COL] for b in out]) - c_true[:, BAD_COL]) / sensor_bias_sd(out)
    assert np.abs(zb[20:STEP_AT]).max() <= 4.5
    assert np.abs(zb[back + 20:]).max() <= 4.5 and abs(zb[-1]) <= 3, (
        "seed %d: bias after the step: z %s" % (seed, zb[-5:]))
    assert sensor_col(out, BAD, "steps")[-1] == steps.size
    assert_others_within(out, s_true, c_true, "step", seed)


@pytest.mark.parametrize("case", ["stuck", "frozen"])
def test_stuck_is_not_a_step(fkf_run, case):
    seed, blocks, s_true, c_true, out = run_case(fkf_run, case)
    u = used(out, BAD)
    st = sensor_col(out, BAD, "step")
    stretch = slice(STUCK_FROM, STUCK_TO)
    print("readmit %s (seed %d): used in %d of the %d stuck blocks, faulty in %d, steps found %s"
          % (case, seed, u[stretch].sum(), STUCK_TO - STUCK_FROM,
             sensor_col(out, BAD, "faulty")[stretch].sum(), np.nonzero(st)[0]))
    assert not st.any(), "seed %d: %s sensor taken as a step at blocks %s" % (seed, case, np.nonzero(st)[0])
    # rejected as the truth moves away, faulty; used only where the
    # process passes the stuck value (those rows fit)
    assert sensor_col(out, BAD, "faulty")[stretch].any()
    for t in np.nonzero(u[stretch])[0] + STUCK_FROM:
        right = s_true[t][0] + c_true[t][BAD_COL]
        assert abs(blocks[t][BAD]["value"] - right) <= 6 * SIG, "seed %d: block %d used" % (seed, t)
    back = back_after(out, STUCK_TO)
    print("readmit %s (seed %d): recovers at block %d, used again at block %s: back after %s blocks"
          % (case, seed, STUCK_TO, back, None if back is None else back - STUCK_TO + 1))
    assert back is not None and back - STUCK_TO + 1 <= 2 * L
    assert sensor_col(out, BAD, "readmitted")[back] == 1
    assert sensor_col(out, BAD, "faulty")[back] == 0
    assert np.mean(u[back:]) >= 0.99
    # its bias was never moved by the stuck readings
    zb = (np.array([b["c"][BAD_COL] for b in out]) - c_true[:, BAD_COL]) / sensor_bias_sd(out)
    assert np.abs(zb[20:]).max() <= 4.5, "seed %d: its bias moved: z %.2f" % (seed, np.abs(zb[20:]).max())
    assert_others_within(out, s_true, c_true, case, seed)


def test_stuck_on_a_slow_process(fkf_run):
    """A reading stuck at one value while the process creeps away (0.2
    noise sd a block): once the truth has left it, its misclosures over L blocks
    scatter no more than noise about a significant mean, as a step would;
    the readings themselves do not scatter at all, so it is not a step.
    (While the truth is still near, it is used and drags its state a
    little: what snooping cannot see, README "Sensor stuck".)"""
    seed = 1105
    blocks, _, _ = simulate("stuck", seed, q=0.2 * SIG, creep=0.2 * SIG)
    out = fkf_run([(plant_model(q=0.2 * SIG), blocks)], "readmit_stuck_slow")[0]["blocks"]
    u = used(out, BAD)
    st = sensor_col(out, BAD, "step")
    stretch = slice(STUCK_FROM, STUCK_TO)
    print("readmit stuck, slow process (seed %d): rejected in %d of the %d stuck blocks, steps found %s"
          % (seed, (~u[stretch]).sum(), STUCK_TO - STUCK_FROM, np.nonzero(st)[0]))
    assert (~u[stretch]).sum() >= 3 * L, "seed %d: hardly rejected: no test of the step search" % seed
    assert not st.any(), "seed %d: a frozen reading taken as a step at blocks %s" % (seed, np.nonzero(st)[0])
    back = back_after(out, STUCK_TO)
    assert back is not None and back - STUCK_TO + 1 <= 2 * L


def _reference_step(mod, blocks, out, upto):
    """Augmented-state KF on [s; c] over blocks[:upto], given the rows the
    core used and, in the block after each step the core reports, an
    impulse of step_size^2 + step_sd^2 on the bad sensor's bias; and from
    that reference's own numbers the step statistic of fkf.h: the first
    block where it fires, the mean and its variance."""
    n, m = 2, M
    xa = np.zeros(n + m)
    Pa = np.zeros((n + m, n + m))
    Pa[:n, :n] = np.asarray(mod["P0"])
    Pa[n:, n:] = np.eye(m) * C_SIGMA ** 2
    ref, ring, found = [], [], None
    impulse = 0.0
    for t in range(upto):
        Pa[:n, :n] += np.asarray(mod["Q"])
        Pa[n + BAD_COL, n + BAD_COL] += impulse
        impulse = 0.0
        keep = [r for j, r in enumerate(blocks[t]) if out[t]["rows"][j, 0] == fr.ROW_USED]
        Hb, Fb, z, sig = fr.block_arrays(keep, n, m)
        xa, Pa, _ = fr.joseph_update(xa, Pa, np.hstack([Hb, Fb]), z, sig)
        Pa = 0.5 * (Pa + Pa.T)
        ref.append((xa.copy(), Pa.copy()))
        # the bad sensor's misclosure against this solution (without it)
        if out[t]["rows"][BAD, 0] == fr.ROW_OUTLIER:
            r = blocks[t][BAD]
            a = np.concatenate([r["h"], np.eye(m)[BAD_COL]])
            d = r["value"] - a @ xa
            Css, Csc, Scc = Pa[:n, :n], Pa[:n, n:], Pa[n:, n:]
            Cbf = Css - Csc @ np.linalg.solve(Scc, Csc.T)     # Cov(x): bias-free
            q = SIG ** 2 + r["h"] @ Cbf @ r["h"]
            ring.append((d, q, a @ Pa @ a - r["h"] @ Cbf @ r["h"], r["value"]))
            ring = ring[-L:]
        else:
            ring = []
        if len(ring) == L and found is None:
            d, q, g, raw = (np.array(v) for v in zip(*ring))
            w = 1 / q
            dbar = np.sum(w * d) / np.sum(w)
            var = 1 / np.sum(w) + np.mean(g)
            chi = np.sum(w * (d - dbar) ** 2)
            chi_raw = np.sum((raw - raw.mean()) ** 2) / SIG ** 2
            if (chi <= chi2_wh(L - 1, Z999) and chi_raw >= chi2_wh(L - 1, -Z999)
                    and abs(dbar) > THR * np.sqrt(var)):
                found = (t, dbar, var)
        if out[t]["sensors"][BAD][fr.SENSOR_COL["step"]]:
            sz = out[t]["sensors"][BAD][fr.SENSOR_COL["step_size"]]
            sd = out[t]["sensors"][BAD][fr.SENSOR_COL["step_sd"]]
            impulse = sz ** 2 + sd ** 2
            ring = []
    return ref, found


@pytest.mark.parametrize("case", ["offset", "step"])
def test_step_against_reference(fkf_run, case):
    """The re-opening is exactly an impulse of the documented variance on
    the bias (augmented KF to 1e-8), and the step is found where, and of the
    size that, the statistic computed from the reference says."""
    seed = SEEDS[case]
    blocks, _, _ = simulate(case, seed)
    upto = 60 if case == "offset" else STEP_AT + 60
    blocks = blocks[:upto]
    mod = plant_model()
    out = fkf_run([(mod, blocks)], "readmit_ref_" + case)[0]["blocks"]
    ref, found = _reference_step(mod, blocks, out, upto)
    steps = np.nonzero(sensor_col(out, BAD, "step"))[0]
    assert found is not None and steps.size >= 1, "seed %d: reference %s, core %s" % (seed, found, steps)
    t, dbar, var = found
    assert steps[0] == t, "seed %d: core finds the step at block %d, the reference at %d" % (seed, steps[0], t)
    fr.assert_close(sensor_col(out, BAD, "step_size")[t], dbar, 1e-8, "step size")
    fr.assert_close(sensor_col(out, BAD, "step_sd")[t], np.sqrt(var), 1e-6, "step sd")
    for t, (xa, Pa) in enumerate(ref):
        b = out[t]
        fr.assert_close(b["s"], xa[:2], 1e-8, "block %d s" % t)
        fr.assert_close(b["c"], xa[2:], 1e-8, "block %d c" % t)
        fr.assert_close(b["cov_c"], Pa[2:, 2:], 1e-8, "block %d cov_c" % t)
        fr.assert_close(b["cov_s"], Pa[:2, :2], 1e-8, "block %d cov_s" % t)


def test_disabled_is_as_before(fkf_run):
    """readmit_blocks = 0: no step search, the filter's numbers are exactly
    those of a filter that has no bias columns to re-open (the old core):
    the offset sensor is rejected for ever, as before the re-admission."""
    seed = SEEDS["offset"]
    blocks, _, _ = simulate("offset", seed)
    blocks = blocks[:200]
    off = plant_model(readmit_blocks=0)
    nobias = plant_model()
    del nobias["bias_col"]
    runs = fkf_run([(off, blocks), (nobias, blocks)], "readmit_off")
    a, b = runs[0]["blocks"], runs[1]["blocks"]
    for t in range(len(blocks)):
        for key in ("s", "cov_s", "c", "cov_c", "rows"):
            assert np.array_equal(a[t][key], b[t][key]), "block %d %s" % (t, key)
        assert np.array_equal(a[t]["sensors"], b[t]["sensors"]), "block %d sensors" % t
    u = used(a, BAD)
    assert not u.any(), "seed %d: with readmit off the offset sensor came back at %s" % (seed, np.nonzero(u)[0])
    assert not sensor_col(a, BAD, "step").any()
    assert sensor_col(a, BAD, "faulty")[-1] == 1


def test_window_mode_no_step(fkf_run):
    """With a moving window a covariance cannot be re-opened: no step is
    searched, so a stepped sensor stays out (here: the window forgets its
    old bias but the new one is beyond the prior too)."""
    seed = SEEDS["step"]
    blocks, _, c_true = simulate("step", seed)
    blocks = blocks[:STEP_AT + 300]
    out = fkf_run([(plant_model(window=200), blocks)], "readmit_window")[0]["blocks"]
    assert not sensor_col(out, BAD, "step").any()
    u = used(out, BAD)
    assert np.mean(u[:STEP_AT]) >= 0.99
    assert abs(c_true[STEP_AT, BAD_COL]) >= 4 * C_SIGMA
    assert not u[STEP_AT:].any(), "seed %d: back although the window cannot re-open" % seed


def test_bias_col_checked(fkf_run):
    """bias_col entries are -1 or a column; readmit_blocks 1 is refused."""
    blocks = [[]]
    runs = fkf_run([(plant_model(bias_col=[-1, 0, 7, 2, -1, 3, 4, 5, 6]), blocks),
                    (plant_model(bias_col=[-2, 0, 1, 2, -1, 3, 4, 5, 6]), blocks),
                    (plant_model(readmit_blocks=1), blocks),
                    (plant_model(readmit_blocks=2), blocks)], "readmit_bad")
    assert [r["check"] for r in runs] == [fr.EINVAL, fr.EINVAL, fr.EINVAL, fr.OK]
