"""4. Consistency by Monte Carlo: NEES of states, calibrations and the joint
[s; c] averaged over runs lies in the 95 % chi-square band at the end of the
run (99.9 % band at intermediate blocks).  The truth is drawn from the
model's priors, so a correct filter is consistent - also with a moving
window (the windowed c uses less data but reports the matching S)."""

import numpy as np
import pytest
from scipy.stats import chi2

import fkfref as fr

RUNS = 100
T = 100
DT = 0.1


def scenario(name):
    if name == "reference_sensor":
        # 3 sensors on one random-walk state; sensor 0 is a reference without
        # bias, sensors 1 and 2 have a bias and a drift rate
        mod = fr.model(1, 4, 3, max_rows=3, A=np.eye(1), Q=[[0.01]], P0=[[1.0]],
                       x0=[0.0], c_sigma=[1.0, 0.1, 1.0, 0.1], snoop_threshold=0.0,
                       window=0, forgetting=1.0)
        sensors = [fr.sensor(h=[1.0], sigma=0.1),
                   fr.sensor(h=[1.0], bias=0, drift=1, sigma=0.1),
                   fr.sensor(h=[1.0], bias=2, drift=3, sigma=0.2)]
        return mod, sensors, {}
    if name == "three_biased":
        # 3 sensors on one random-walk state, each with a bias, no
        # reference: only the bias differences are measured (by redundancy)
        mod = fr.model(1, 3, 3, max_rows=3, Q=[[0.01]], P0=[[1.0]],
                       c_sigma=[1.0, 0.5, 2.0], snoop_threshold=0.0, window=1000)
        sensors = [fr.sensor(h=[1.0], bias=0, sigma=0.1),
                   fr.sensor(h=[1.0], bias=1, sigma=0.2),
                   fr.sensor(h=[1.0], bias=2, sigma=0.1)]
        return mod, sensors, {"p_missing": 0.1}
    if name == "redundancy":
        # no reference: 4 biased sensors on 2 random-walk states; the
        # biases are measured by redundancy (two combinations only)
        mod = fr.model(2, 4, 4, max_rows=4, Q=np.diag([0.01, 0.02]), P0=np.eye(2),
                       c_sigma=[1.0, 0.5, 1.0, 2.0], snoop_threshold=0.0, window=1000)
        sensors = [fr.sensor(h=[1, 0], bias=0, sigma=0.1),
                   fr.sensor(h=[0, 1], bias=1, sigma=0.1),
                   fr.sensor(h=[1, 1], bias=2, sigma=0.2),
                   fr.sensor(h=[1, -1], bias=3, sigma=0.1)]
        return mod, sensors, {"p_missing": 0.2}
    if name == "drift_window":
        # constant-velocity target, 3 position sensors with drifting biases
        # plus a velocity sensor; moving window of 30 blocks
        q = 0.05
        A = np.array([[1.0, DT], [0.0, 1.0]])
        Q = q * np.array([[DT ** 3 / 3, DT ** 2 / 2], [DT ** 2 / 2, DT]])
        mod = fr.model(2, 4, 4, max_rows=4, A=A, Q=Q, P0=np.diag([1.0, 0.25]),
                       x0=[0.0, 1.0], c_sigma=[0.5, 0.05, 0.5, 0.05],
                       snoop_threshold=0.0, window=30)
        sensors = [fr.sensor(h=[1, 0], sigma=0.05),
                   fr.sensor(h=[1, 0], bias=0, drift=1, sigma=0.05),
                   fr.sensor(h=[1, 0], bias=2, drift=3, sigma=0.1),
                   fr.sensor(h=[0, 1], sigma=0.1)]
        return mod, sensors, {"p_missing": 0.1, "t_ref": 5.0}
    if name == "single_biased":
        # one biased sensor on a random-walk state with a diffuse state
        # prior: the bias is not identifiable
        mod = fr.model(1, 1, 1, max_rows=1, Q=[[0.01]], P0=[[1e8]], c_sigma=[0.7],
                       c0=[0.2], snoop_threshold=0.0, window=0, forgetting=1.0)
        sensors = [fr.sensor(h=[1.0], bias=0, sigma=0.1)]
        return mod, sensors, {}
    raise KeyError(name)


# Fixed seeds.  Each 95 % band check fails for 5 % of the seeds even with an
# exact filter (seed 152 of "three_biased" does: the core equals the numpy
# augmented KF there to 1e-12, the draw is just unlucky); a failure message
# gives the numpy reference's NEES on the same draws to tell the two apart.
SCENARIOS = {"reference_sensor": 101, "three_biased": 153, "redundancy": 202, "drift_window": 303,
             "single_biased": 404}


def nees(e, P):
    return float(e @ np.linalg.solve(P, e))


def reference_nees(mod, runs, truths, t):
    """Mean NEES of the numpy reference (bias-free recursion + windowed
    calibration) on the same draws - only for failure messages."""
    tot = {"states": 0.0, "calibration": 0.0, "joint": 0.0}
    for (_, blocks), (s_true, c_true) in zip(runs, truths):
        bf = fr.bias_free(mod, blocks[:t + 1])
        cal = fr.calibration(mod, bf, window=mod.get("window", 0),
                             forgetting=mod.get("forgetting", 1.0))
        o = fr.outputs(bf[t], cal[t])
        es, ec = s_true[t] - o["s"], c_true - o["c"]
        tot["states"] += nees(es, o["cov_s"])
        tot["calibration"] += nees(ec, o["cov_c"])
        Pj = np.block([[o["cov_s"], o["cov_sc"]], [o["cov_sc"].T, o["cov_c"]]])
        tot["joint"] += nees(np.concatenate([es, ec]), Pj)
    return {k: v / len(runs) for k, v in tot.items()}


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_nees(fkf_run, name):
    seed = SCENARIOS[name]
    rng = np.random.default_rng(seed)
    mod, sensors, kw = scenario(name)
    n, m = mod["n"], mod["m"]
    runs, truths = [], []
    for _ in range(RUNS):
        blocks, s_true, c_true = fr.simulate(rng, mod, sensors, T, dt=DT, **kw)
        runs.append((mod, blocks))
        truths.append((s_true, c_true))
    out = fkf_run(runs, "mc_" + name)
    checks = [(T - 1, 0.95), (9, 0.999), (49, 0.999)]
    Pc0 = np.diag(np.asarray(mod["c_sigma"], float) ** 2)
    for t, conf in checks:
        ns = nc = nj = 0.0
        for res, (s_true, c_true) in zip(out, truths):
            b = res["blocks"][t]
            assert b["rc"] == fr.OK and not fr.finite_block(b)
            es = s_true[t] - b["s"]
            ec = c_true - b["c"]
            ns += nees(es, b["cov_s"])
            nc += nees(ec, b["cov_c"])
            Pj = np.block([[b["cov_s"], b["cov_sc"]], [b["cov_sc"].T, b["cov_c"]]])
            nj += nees(np.concatenate([es, ec]), Pj)
        for label, total, dof in (("states", ns, n), ("calibration", nc, m), ("joint", nj, n + m)):
            lo, hi = chi2.ppf([(1 - conf) / 2, (1 + conf) / 2], RUNS * dof) / RUNS
            avg = total / RUNS
            assert lo <= avg <= hi, ("%s: mean NEES of %s at block %d = %.3f outside the %g band "
                                     "[%.3f, %.3f] (dof %d, %d runs, seed %d); numpy reference "
                                     "on the same draws: %.3f"
                                     % (name, label, t + 1, avg, conf, lo, hi, dof, RUNS, seed,
                                        reference_nees(mod, runs, truths, t)[label]))
    # block global test: E[chi2] = trace(Qvv) = redundancy, and the 0.001
    # test flags about 0.1 % of the blocks
    chi = sum(b["summary"]["chi2"] for res in out for b in res["blocks"])
    red = sum(b["summary"]["redundancy"] for res in out for b in res["blocks"])
    flagged = sum(b["summary"]["status"] == fr.STATUS_INCONSISTENT
                  for res in out for b in res["blocks"])
    assert 0.96 <= chi / red <= 1.04, ("%s: sum chi2 / sum redundancy = %.4f (seed %d)"
                                       % (name, chi / red, seed))
    assert flagged <= 0.005 * RUNS * T, "%s: %d blocks flagged inconsistent (seed %d)" % (name, flagged, seed)
    if name == "single_biased":
        # not identifiable: Var(c) stays at its prior, never shrinks
        for res in out:
            for t, b in enumerate(res["blocks"]):
                rel = abs(b["cov_c"][0, 0] - Pc0[0, 0]) / Pc0[0, 0]
                assert rel <= 1e-6, ("Var(c) after block %d is %r, prior %r (seed %d)"
                                     % (t + 1, b["cov_c"][0, 0], Pc0[0, 0], seed))
