"""Common factors (issue 11, point 4): calibration columns shared by several
sensors' rows, and FKF_TERM_PRODUCT (F entry = coef * g' s_forecast, a
coefficient times another state combination), against an augmented-state
Kalman filter on [s; c] written here on its own: it linearises every gain
and product term at its own predicted state mean A s_(t-1), which is the
core's "forecast corrected with the previous c", so it shares nothing with
the core nor with fkfref's bias-free recursion (resolve_gain)."""

import numpy as np
import pytest

import fkfref as fr

TOL = 1e-9


def linearised_augmented_kf(mod, blocks):
    """Augmented-state KF (Joseph form); a GAIN term's F entry is
    coef * h' s_pred, a PRODUCT term's coef * g' s_pred, with s_pred the
    filter's own predicted mean.  Per block: s, cov_s, c, cov_c, cov_sc and
    per row the corrected value z - F c and its sd sqrt(sigma^2 + F S F')."""
    n, m = mod["n"], mod["m"]
    A = np.asarray(mod["A"], float).reshape(n, n)
    Q = np.asarray(mod["Q"], float).reshape(n, n)
    xa = np.concatenate([np.asarray(mod["x0"], float), np.zeros(m)])
    Pa = np.zeros((n + m, n + m))
    Pa[:n, :n] = np.asarray(mod["P0"], float).reshape(n, n)
    Pa[n:, n:] = np.diag(np.asarray(mod["c_sigma"], float) ** 2)
    out = []
    for rows in blocks:
        xa[:n] = A @ xa[:n]
        Pa[:n, :] = A @ Pa[:n, :]
        Pa[:, :n] = Pa[:, :n] @ A.T
        Pa[:n, :n] += Q
        sp = xa[:n].copy()
        r = len(rows)
        H, F = np.zeros((r, n)), np.zeros((r, m))
        z, sig = np.zeros(r), np.zeros(r)
        for j, rw in enumerate(rows):
            H[j], z[j], sig[j] = rw["h"], rw["value"], rw["sigma"]
            for t in rw["terms"]:
                col, kind, coef = t[:3]
                if kind == fr.GAIN:
                    coef *= rw["h"] @ sp
                elif kind == fr.PRODUCT:
                    coef *= t[3] @ sp
                F[j, col] += coef
        if r:
            xa, Pa, _ = fr.joseph_update(xa, Pa, np.hstack([H, F]), z, sig)
        Pa = 0.5 * (Pa + Pa.T)
        c, S = xa[n:].copy(), Pa[n:, n:].copy()
        out.append({"s": xa[:n].copy(), "cov_s": Pa[:n, :n].copy(), "c": c, "cov_c": S,
                    "cov_sc": Pa[:n, n:].copy(), "corrected": z - F @ c,
                    "corrected_sd": np.sqrt(sig ** 2 + np.einsum("ij,jk,ik->i", F, S, F))})
    return out


# Plant: states [x, T_amb, v] (x driven by v), sensors
#   0 REF  reference on x
#   1 PT1  x + leg + b1             (leg: common offset, column 0)
#   2 PT2  x + leg                  (only the common offset)
#   3 PT3  x + k T_amb + b3         (k: column 1, product with a state)
#   4 TA   reference on T_amb
#   5 PT5  x + k T_amb + q (h_TA s) + b5: k shared with PT3, q (column 3)
#          a product with another sensor's quantity (its h), of a gain too
#   6 PT6  x (1 + gain) + leg + b6   (a gain term beside the common offset)
# columns: 0 leg, 1 k, 2 b1, 3 q, 4 b3, 5 b5, 6 gain6, 7 b6
H_TA = np.array([0.0, 1.0, 0.0])


def plant(seed, T, p_missing=0.15):
    rng = np.random.default_rng(seed)
    n, m, k = 3, 8, 7
    dt = 0.1
    A = np.array([[1.0, 0.0, dt], [0.0, 1.0, 0.0], [0.0, 0.0, 0.95]])
    Q = np.diag([1e-4, 0.25, 1e-3])
    mod = fr.model(n, m, k, max_rows=k, max_terms=4, A=A, Q=Q,
                   P0=np.diag([4.0, 25.0, 1.0]), x0=[10.0, 20.0, 0.0],
                   c_sigma=[0.5, 0.05, 0.3, 0.02, 0.3, 0.3, 0.02, 0.3], snoop_threshold=0.0,
                   window=1000)
    true = {"leg": 0.4, "k": 0.03, "b1": -0.2, "q": 0.015, "b3": 0.1, "b5": -0.15,
            "g6": 0.01, "b6": 0.25}
    e_T = np.array([0.0, 1.0, 0.0])
    hx = np.array([1.0, 0.0, 0.0])
    s = np.array([10.0, 20.0, 0.5])
    blocks = []
    for _ in range(T):
        s = A @ s + rng.multivariate_normal(np.zeros(n), Q)
        x, ta = s[0], s[1]
        defs = [
            (hx, [], x),
            (hx, [(0, fr.LINEAR, 1.0), (2, fr.LINEAR, 1.0)], x + true["leg"] + true["b1"]),
            (hx, [(0, fr.LINEAR, 1.0)], x + true["leg"]),
            (hx, [(1, fr.PRODUCT, 1.0, e_T), (4, fr.LINEAR, 1.0)],
             x + true["k"] * ta + true["b3"]),
            (H_TA, [], ta),
            (hx, [(1, fr.PRODUCT, 1.0, e_T), (3, fr.PRODUCT, 1.0, H_TA), (5, fr.LINEAR, 1.0)],
             x + (true["k"] + true["q"]) * ta + true["b5"]),
            (hx, [(0, fr.LINEAR, 1.0), (6, fr.GAIN, 1.0), (7, fr.LINEAR, 1.0)],
             x * (1 + true["g6"]) + true["leg"] + true["b6"]),
        ]
        rows = []
        for j, (h, terms, val) in enumerate(defs):
            if rng.random() < p_missing:
                continue
            sigma = 0.05 + 0.01 * j
            rows.append(fr.row(j, val + sigma * rng.standard_normal(), sigma, h, terms))
        blocks.append(rows)
    return mod, blocks


def compare(out, ref, blocks):
    for t, (b, r) in enumerate(zip(out, ref)):
        assert b["rc"] == fr.OK, "block %d rc %d" % (t, b["rc"])
        for key in ("s", "cov_s", "c", "cov_c", "cov_sc"):
            fr.assert_close(b[key], r[key], TOL, "block %d %s" % (t, key))
        if blocks[t]:
            rows = np.asarray(b["rows"])
            fr.assert_close(rows[:, fr.ROW_COL["corrected"]], r["corrected"], TOL,
                            "block %d corrected" % t)
            fr.assert_close(rows[:, fr.ROW_COL["corrected_sd"]], r["corrected_sd"], TOL,
                            "block %d corrected_sd" % t)


@pytest.mark.parametrize("memory", ["window", "forgetting"])
def test_shared_columns_and_products(fkf_run, memory):
    """A common offset in three sensors' rows, a product coefficient shared
    by two sensors, a product with another sensor's h and a gain: every
    block's s, c and every covariance block equal the augmented KF."""
    mod, blocks = plant(11, T=60)
    if memory == "forgetting":
        mod = dict(mod, window=0, forgetting=1.0)
    out = fkf_run([(mod, blocks)], "common_" + memory)[0]["blocks"]
    compare(out, linearised_augmented_kf(mod, blocks), blocks)
    # and the data determined them: the shared columns are not at their priors
    sd = np.sqrt(np.diag(out[-1]["cov_c"]))
    prior = np.asarray(mod["c_sigma"])
    assert sd[0] < 0.2 * prior[0] and sd[1] < 0.5 * prior[1] and sd[3] < 0.5 * prior[3]


def test_product_is_not_a_gain(fkf_run):
    """The product's g is used, not the row's own h: with g = h the core
    must equal the gain reference, and with g != h it must not."""
    mod, blocks = plant(12, T=20, p_missing=0.0)
    ref = linearised_augmented_kf(mod, blocks)
    out = fkf_run([(mod, blocks)], "product")[0]["blocks"]
    compare(out, ref, blocks)
    # the same rows with PT3's product read as a gain give other numbers
    swapped = [[dict(r, terms=[(t[0], fr.GAIN, t[2]) if t[1] == fr.PRODUCT else t
                               for t in r["terms"]]) for r in b] for b in blocks]
    other = linearised_augmented_kf(mod, swapped)
    assert fr.relerr(other[-1]["c"], ref[-1]["c"]) > 1e-3


def test_reference_matches_gain_reference():
    """The reference's own check: on gain terms it equals the gain test's
    route (fkfref.resolve_gain, then the plain augmented KF)."""
    rng = np.random.default_rng(5)
    n = 2
    mod = fr.model(n, 2, 2, max_rows=2, A=np.array([[1.0, 0.1], [0.0, 1.0]]),
                   Q=np.diag([1e-4, 1e-3]), P0=np.diag([1.0, 0.5]), x0=[5.0, 1.0],
                   c_sigma=[0.5, 0.05], snoop_threshold=0.0, window=1000)
    blocks = []
    for _ in range(15):
        blocks.append([fr.row(0, 5 + rng.standard_normal() * 0.05, 0.05, [1.0, 0.0]),
                       fr.row(1, 5.3 + rng.standard_normal() * 0.05, 0.05, [1.0, 0.0],
                              [(0, fr.LINEAR, 1.0), (1, fr.GAIN, 1.0)])])
    mine = linearised_augmented_kf(mod, blocks)
    theirs = fr.augmented_kf(mod, fr.resolve_gain(mod, blocks))
    for a, b in zip(mine, theirs):
        for key in ("s", "cov_s", "c", "cov_c", "cov_sc"):
            fr.assert_close(a[key], b[key], 1e-10, key)
