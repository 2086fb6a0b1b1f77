"""Helpers for the reference tests of the fkf core.

Two halves, kept apart on purpose:

* the driver interface (write a problem file, run build/plain/tests/ref/fkf_run,
  parse its output) - the only place the core is touched;
* independent numpy references: the augmented-state Kalman filter in Joseph
  form, the bias-free recursion of fkf-math.md written out in innovation form,
  the dense stacked least-squares problem of Helmert-Wolf blocking, and the
  whitened block residual operator.  None of them calls the core.
"""

import os
import subprocess

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DRIVER = os.path.join(ROOT, "build", "plain", "tests", "ref", "fkf_run")

# enum values from core/fkf.h
OK, EINVAL, ENOMEM, ESIZE, ENOTPD, ESINGULAR, ENUMERIC = 0, -1, -2, -3, -4, -5, -6
EISA = -12
DYNAMIC, STATIC = 0, 1
LINEAR, GAIN, PRODUCT = 0, 1, 2
ROW_USED, ROW_NONFINITE, ROW_RANGE, ROW_SIGMA, ROW_OUTLIER = 0, 1, 2, 3, 4
STATUS_OK, STATUS_DEGRADED, STATUS_FORECAST_ONLY, STATUS_INCONSISTENT = 0, 1, 2, 3

SUMMARY_FIELDS = ("block", "status", "rows_in", "rows_used", "rows_skipped",
                  "rows_rejected", "snoop_iterations", "chi2", "redundancy",
                  "chi2_window", "dof_window")
ROW_FIELDS = ("reason", "corrected", "corrected_sd", "residual", "redundancy",
              "w", "mdb")
SENSOR_FIELDS = ("variance_factor", "redundancy_window", "consecutive_rejected",
                 "faulty", "rows_used", "rows_rejected", "rows_skipped",
                 "readmitted", "step", "step_size", "step_sd", "readmissions", "steps")
COUNTER_FIELDS = ("blocks", "rows", "reason0", "reason1", "reason2", "reason3",
                  "reason4", "step_errors", "resums", "low_rank")
ROW_COL = {k: i for i, k in enumerate(ROW_FIELDS)}
SENSOR_COL = {k: i for i, k in enumerate(SENSOR_FIELDS)}


# --------------------------------------------------------------------------
# problem description

def model(n, m, k, **opt):
    """A model dict; keys as in the driver / fkf_model (A, Q, P0, x0, c0,
    c_sigma as numpy arrays; scalars as numbers)."""
    d = {"n": n, "m": m, "k": k}
    d.update(opt)
    return d


def row(sensor, value, sigma, h, terms=()):
    """One measurement row; terms is a sequence of (col, kind, coef), or
    (col, PRODUCT, coef, g) with g the term's n entries."""
    def term(t):
        base = (int(t[0]), int(t[1]), float(t[2]))
        return base + (np.asarray(t[3], dtype=float).ravel(),) if len(t) > 3 else base
    return {"sensor": int(sensor), "value": float(value), "sigma": float(sigma),
            "h": np.asarray(h, dtype=float).ravel(),
            "terms": [term(t) for t in terms]}


def _f(v):
    return repr(float(v))


def forecast(blocks):
    """An item of a run's block list: fkf_forecast over `blocks` blocks."""
    return {"forecast": int(blocks)}


def reopen(col, variance):
    """An item of a run's block list: fkf_reopen(col, variance) before the
    next block (its rc is in the run's 'reopens')."""
    return {"reopen": (int(col), float(variance))}


def problem_text(runs):
    """runs: list of (model, blocks); blocks: list of lists of rows (or of
    forecast(g) or reopen(col, var) items)."""
    out = []
    for mod, blocks in runs:
        out.append("model %d %d %d" % (mod["n"], mod["m"], mod["k"]))
        for key, val in mod.items():
            if key in ("n", "m", "k"):
                continue
            if np.ndim(val) == 0:
                out.append("%s %s" % (key, _f(val) if isinstance(val, float) else str(int(val))))
            else:
                out.append(key + " " + " ".join(_f(v) for v in np.asarray(val, float).ravel()))
        out.append("end")
        for rows in blocks:
            if isinstance(rows, dict) and "reopen" in rows:
                out.append("reopen %d %s" % (rows["reopen"][0], _f(rows["reopen"][1])))
                continue
            if isinstance(rows, dict):
                out.append("forecast %d" % rows["forecast"])
                continue
            out.append("block %d" % len(rows))
            for r in rows:
                parts = ["row", str(r["sensor"]), _f(r["value"]), _f(r["sigma"])]
                parts += [_f(v) for v in r["h"]]
                parts.append(str(len(r["terms"])))
                for t in r["terms"]:
                    parts += [str(t[0]), str(t[1]), _f(t[2])]
                    if t[1] == PRODUCT:
                        parts += [_f(v) for v in t[3]]
                out.append(" ".join(parts))
    return "\n".join(out) + "\n"


# --------------------------------------------------------------------------
# driver

class DriverError(RuntimeError):
    """The driver is missing or failed: a test error, never a skip."""


def _parse(text, dims):
    runs = []
    cur = None
    blk = None
    n = m = 0
    dims_iter = iter(dims)
    for line in text.splitlines():
        p = line.split()
        if not p:
            continue
        key = p[0]
        if key == "run":
            n, m = next(dims_iter)
            cur = {"check": int(p[3]), "memsize": int(p[5]), "create": int(p[7]),
                   "blocks": [], "reopens": []}
            runs.append(cur)
        elif key == "block":
            blk = {"index": int(p[1]), "rows": [], "sensors": []}
            cur["blocks"].append(blk)
        elif key == "reopen":
            cur["reopens"].append(int(p[2]))
        elif key == "forecast":
            blk = {"forecast": int(p[1]), "rows": [], "sensors": []}
            cur["blocks"].append(blk)
        elif key == "rc":
            blk["rc"] = int(p[1]) if p[1] != "nofilter" else None
        elif key in ("summary", "step_summary"):
            vals = [float(v) for v in p[1:]]
            blk[key] = {f: (int(v) if i < 7 else v)
                        for i, (f, v) in enumerate(zip(SUMMARY_FIELDS, vals))}
        elif key == "get_rc":
            blk["get_rc"] = [int(v) for v in p[1:]]
        elif key == "row":
            blk["rows"].append([float(v) for v in p[2:]])
        elif key == "sensor":
            blk["sensors"].append([float(v) for v in p[2:]])
        elif key == "counters":
            blk["counters"] = dict(zip(COUNTER_FIELDS, (int(v) for v in p[1:])))
        elif key == "end":
            blk["rows"] = np.array(blk["rows"], dtype=float).reshape(-1, len(ROW_FIELDS))
            blk["sensors"] = np.array(blk["sensors"], dtype=float).reshape(-1, len(SENSOR_FIELDS))
        else:
            v = np.array([float(x) for x in p[1:]])
            shape = {"cov_s": (n, n), "C": (n, n), "cov_c": (m, m),
                     "cov_sc": (n, m), "D": (n, m)}.get(key)
            blk[key] = v.reshape(shape) if shape else v
    return runs


def run(runs, path, timeout=120):
    """Write the problem to `path`, run the driver on it, return parsed runs:
    a list (one per model) of dicts with 'create', 'check', 'memsize' and
    'blocks' (one dict per block: rc, summary, step_summary, s, cov_s, c,
    cov_c, c_sd, cov_sc, D, x, C, rows (r x 7), sensors (k x 13), counters;
    a forecast item has 'forecast' (its blocks) instead of 'index' and no
    step_summary)."""
    if not os.access(DRIVER, os.X_OK):
        raise DriverError("driver %s missing: build it with "
                          "`make build/plain/tests/ref/fkf_run`" % DRIVER)
    text = problem_text(runs)
    with open(path, "w") as fh:
        fh.write(text)
    res = subprocess.run([DRIVER, str(path)], capture_output=True, text=True,
                         timeout=timeout)
    if res.returncode != 0:
        raise DriverError("driver failed (rc %d) on %s: %s"
                          % (res.returncode, path, res.stderr[-2000:]))
    return _parse(res.stdout, [(mod["n"], mod["m"]) for mod, _ in runs])


# --------------------------------------------------------------------------
# numpy references (independent of the core)

def block_arrays(rows, n, m):
    """H (r x n), F (r x m), z (r), sigma (r) of the rows (LINEAR terms)."""
    r = len(rows)
    H = np.zeros((r, n))
    F = np.zeros((r, m))
    z = np.zeros(r)
    sig = np.zeros(r)
    for j, rw in enumerate(rows):
        H[j] = rw["h"]
        z[j] = rw["value"]
        sig[j] = rw["sigma"]
        for col, kind, coef in rw["terms"]:
            assert kind == LINEAR
            F[j, col] += coef
    return H, F, z, sig


def _model_mats(mod):
    n, m = mod["n"], mod["m"]
    A = np.asarray(mod.get("A", np.eye(n)), float).reshape(n, n)
    Q = np.asarray(mod.get("Q", np.zeros((n, n))), float).reshape(n, n)
    x0 = np.asarray(mod.get("x0", np.zeros(n)), float).reshape(n)
    P0 = np.asarray(mod.get("P0", np.zeros((n, n))), float).reshape(n, n)
    c0 = np.asarray(mod.get("c0", np.zeros(m)), float).reshape(m)
    cs = np.asarray(mod["c_sigma"], float).reshape(m)
    return A, Q, x0, P0, c0, np.diag(cs ** 2)


def _walk_var(mod, t, impulses):
    """Variance the calibration terms walk by at the start of block t
    (0-based): the model's c_walk plus any impulse {col: var} at t."""
    q = np.asarray(mod.get("c_walk", np.zeros(mod["m"])), float).reshape(mod["m"]).copy()
    for col, var in (impulses or {}).get(t, {}).items():
        q[col] += var
    return q


def joseph_update(xa, Pa, Ha, z, sig):
    """One Kalman measurement update of [s; c] in Joseph form (rows Ha,
    values z, sds sig): the new mean and covariance, and the innovation's
    normalised squared size (NIS)."""
    R = np.diag(sig ** 2)
    Sg = Ha @ Pa @ Ha.T + R
    K = np.linalg.solve(Sg, Ha @ Pa).T
    inno = z - Ha @ xa
    IKH = np.eye(len(xa)) - K @ Ha
    return xa + K @ inno, IKH @ Pa @ IKH.T + K @ R @ K.T, float(inno @ np.linalg.solve(Sg, inno))


def augmented_kf(mod, blocks, impulses=None):
    """Augmented-state Kalman filter on [s; c], Joseph-form update.
    The calibration states are random walks: process noise
    diag(c_walk) (model key, default 0) plus impulses[t] ({col: variance},
    optional) in the prediction of block t (0-based), the first block's
    included.  FKF_TERM_GAIN terms are linearised at the predicted s.
    Returns per block (s, cov_s, c, cov_c, cov_sc, and nis, the block's
    normalised innovation squared) after the block."""
    n, m = mod["n"], mod["m"]
    A, Q, x0, P0, c0, Pc0 = _model_mats(mod)
    xa = np.concatenate([x0, c0])
    Pa = np.zeros((n + m, n + m))
    Pa[:n, :n] = P0
    Pa[n:, n:] = Pc0
    Phi = np.eye(n + m)
    Phi[:n, :n] = A
    out = []
    for t, rows in enumerate(blocks):
        Qa = np.zeros((n + m, n + m))
        Qa[:n, :n] = Q
        Qa[n:, n:] = np.diag(_walk_var(mod, t, impulses))
        xa = Phi @ xa
        Pa = Phi @ Pa @ Phi.T + Qa
        nis = 0.0
        if rows:
            lin = [dict(r, terms=[(col, LINEAR, cf * float(r["h"] @ xa[:n]) if kind == GAIN else cf)
                                  for col, kind, cf in r["terms"]]) for r in rows]
            H, F, z, sig = block_arrays(lin, n, m)
            xa, Pa, nis = joseph_update(xa, Pa, np.hstack([H, F]), z, sig)
        Pa = 0.5 * (Pa + Pa.T)
        out.append({"s": xa[:n].copy(), "cov_s": Pa[:n, :n].copy(),
                    "c": xa[n:].copy(), "cov_c": Pa[n:, n:].copy(),
                    "cov_sc": Pa[:n, n:].copy(), "nis": nis})
    return out


def walk_dense(mod, blocks, impulses=None):
    """Dense batch least squares (a smoother) over every block's states and
    every value the calibration terms took: a term gets a new unknown at
    each block where it walks (c_walk plus impulses, as augmented_kf), tied
    to the previous one by a row (c_new - c_old) / sqrt(var) ~ N(0, 1), and
    keeps the old one where its variance is 0.  Dynamic: prior row on s_0
    and process rows; static: each block's states are free.  Solved by QR;
    at the last block the batch marginal is the filter's: returns s_T,
    Cov(s_T), c_T, Cov(c_T), Cov(s_T, c_T).  (LINEAR terms only.)"""
    n, m = mod["n"], mod["m"]
    static = mod.get("dynamics", DYNAMIC) == STATIC
    A, Q, x0, P0, c0, Pc0 = _model_mats(mod)
    T = len(blocks)
    # unknowns: [s_0 (dynamic only)] s_1..s_T, then calibration unknowns
    ns = (T if static else T + 1) * n
    sidx = (lambda t: slice((t - 1) * n, t * n)) if static else (lambda t: slice(t * n, (t + 1) * n))
    cur = list(range(ns, ns + m))          # column of each term's current value
    ncol = ns + m
    walk_rows = []                         # (old col, new col, var)
    cols_at = []
    for t in range(T):
        q = _walk_var(mod, t, impulses)
        for j in range(m):
            if q[j] > 0:
                walk_rows.append((cur[j], ncol, q[j]))
                cur[j] = ncol
                ncol += 1
        cols_at.append(list(cur))
    rows, y = [], []

    def add(a, b):
        rows.append(a)
        y.append(b)
    if not static:
        Li = np.linalg.inv(np.linalg.cholesky(P0))
        a = np.zeros((n, ncol))
        a[:, sidx(0)] = Li
        add(a, Li @ x0)
        Lq = np.linalg.inv(np.linalg.cholesky(Q))
    cs = np.sqrt(np.diag(Pc0))
    a = np.zeros((m, ncol))
    a[np.arange(m), ns + np.arange(m)] = 1.0 / cs
    add(a, c0 / cs)
    for old, new, var in walk_rows:
        a = np.zeros((1, ncol))
        a[0, new], a[0, old] = 1.0 / np.sqrt(var), -1.0 / np.sqrt(var)
        add(a, np.zeros(1))
    for t, bl in enumerate(blocks, start=1):
        if not static:
            a = np.zeros((n, ncol))
            a[:, sidx(t)] = Lq
            a[:, sidx(t - 1)] = -Lq @ A
            add(a, np.zeros(n))
        if bl:
            H, F, z, sig = block_arrays(bl, n, m)
            a = np.zeros((len(bl), ncol))
            a[:, sidx(t)] = H / sig[:, None]
            for j in range(m):
                a[:, cols_at[t - 1][j]] += F[:, j] / sig
            add(a, z / sig)
    Qm, R = np.linalg.qr(np.vstack(rows))
    th = np.linalg.solve(R, Qm.T @ np.concatenate(y))
    Ri = np.linalg.solve(R, np.eye(ncol))
    cov = Ri @ Ri.T
    si = np.arange(ncol)[sidx(T)]
    ci = np.array(cols_at[-1])
    return {"s": th[si], "cov_s": cov[np.ix_(si, si)], "c": th[ci],
            "cov_c": cov[np.ix_(ci, ci)], "cov_sc": cov[np.ix_(si, ci)]}


def bias_free(mod, blocks):
    """The bias-free recursion (Friedland's two-stage filter), innovation
    form: per block x, C, D after the block and the block's calibration
    information N = M' Sig^-1 M, b = M' Sig^-1 e, with the innovation
    e = z - H f, M = F - H U, Sig = H P- H' + R.  Also keeps the block's
    whitened matrices X, G, Y of fkf-math.md for the residual operator.
    Static model: no forecast, the states are fresh unknowns."""
    n, m = mod["n"], mod["m"]
    static = mod.get("dynamics", DYNAMIC) == STATIC
    A, Q, x0, P0, c0, Pc0 = _model_mats(mod)
    x, C, D = x0.copy(), P0.copy(), np.zeros((n, m))
    out = []
    for rows in blocks:
        H, F, z, sig = block_arrays(rows, n, m)
        Ri = np.diag(1.0 / sig ** 2)
        if static:
            Cn = np.linalg.inv(H.T @ Ri @ H)
            x = Cn @ H.T @ Ri @ z
            D = Cn @ H.T @ Ri @ F
            C = Cn
            Proj = Ri - Ri @ H @ Cn @ H.T @ Ri
            N = F.T @ Proj @ F
            b = F.T @ Proj @ z
            X = H / sig[:, None]
            G = F / sig[:, None]
            Y = z / sig
        else:
            f = A @ x
            U = A @ D
            Pm = A @ C @ A.T + Q
            Pm = 0.5 * (Pm + Pm.T)
            if rows:
                R = np.diag(sig ** 2)
                Sg = H @ Pm @ H.T + R
                K = np.linalg.solve(Sg, H @ Pm).T
                e = z - H @ f
                M = F - H @ U
                N = M.T @ np.linalg.solve(Sg, M)
                b = M.T @ np.linalg.solve(Sg, e)
                x = f + K @ e
                D = U + K @ M
                IKH = np.eye(n) - K @ H
                C = IKH @ Pm @ IKH.T + K @ R @ K.T
                C = 0.5 * (C + C.T)
            else:
                x, D, C = f, U, Pm
                N = np.zeros((m, m))
                b = np.zeros(m)
            LP = np.linalg.cholesky(Pm)
            X = np.vstack([H / sig[:, None], np.linalg.inv(LP)])
            G = np.vstack([F / sig[:, None], np.linalg.solve(LP, U)])
            Y = np.concatenate([z / sig, np.linalg.solve(LP, f)])
        out.append({"x": x.copy(), "C": C.copy(), "D": D.copy(), "N": N, "b": b,
                    "X": X, "G": G, "Y": Y, "r": len(rows),
                    "H": H, "F": F, "z": z, "sig": sig})
    return out


def calibration(mod, bf, window=0, forgetting=1.0):
    """c and S per block from the prior plus the block information:
    window W > 0: the last W blocks; else sum lambda^(t-i) N_i (the prior
    itself is not forgotten)."""
    m = mod["m"]
    _, _, _, _, c0, Pc0 = _model_mats(mod)
    Pi = np.linalg.inv(Pc0)
    out = []
    for t in range(len(bf)):
        if window > 0:
            idx = range(max(0, t - window + 1), t + 1)
            wts = [1.0] * len(idx)
        else:
            idx = range(0, t + 1)
            wts = [forgetting ** (t - i) for i in idx]
        Ninfo = Pi.copy()
        bsum = Pi @ c0
        for i, wt in zip(idx, wts):
            Ninfo = Ninfo + wt * bf[i]["N"]
            bsum = bsum + wt * bf[i]["b"]
        S = np.linalg.inv(Ninfo)
        S = 0.5 * (S + S.T)
        out.append({"c": S @ bsum, "S": S, "info": Ninfo, "m": m})
    return out


def outputs(bf_t, cal_t):
    """s, Cov(s), Cov(s,c) of a block from its bias-free part and c, S."""
    D, S = bf_t["D"], cal_t["S"]
    return {"s": bf_t["x"] - D @ cal_t["c"], "cov_s": bf_t["C"] + D @ S @ D.T,
            "cov_sc": -D @ S, "c": cal_t["c"], "cov_c": S}


def row_stats(bf_t, cal_t):
    """Per measurement row of a block, from the whitened block formulation:
    residual (engineering units), redundancy diag(Qvv), w, corrected value,
    its sd.  Qvv = R - R G S G' R, R = I - X (X'X)^-1 X'."""
    X, G, Y, r = bf_t["X"], bf_t["G"], bf_t["Y"], bf_t["r"]
    c, S = cal_t["c"], cal_t["S"]
    Rp = np.eye(len(Y)) - X @ np.linalg.solve(X.T @ X, X.T)
    v = Rp @ (Y - G @ c)
    Qvv = Rp - Rp @ G @ S @ G.T @ Rp
    q = np.diag(Qvv)[:r]
    sig, F, z = bf_t["sig"], bf_t["F"], bf_t["z"]
    return {"v": v[:r], "residual": v[:r] * sig, "redundancy": q,
            "w": v[:r] / np.sqrt(q), "corrected": z - F @ c,
            "corrected_sd": np.sqrt(sig ** 2 + np.einsum("ij,jk,ik->i", F, S, F)),
            "mdb": 4.13 * sig / np.sqrt(q), "chi2_all": float(v @ v),
            "redundancy_all": float(np.trace(Qvv)), "v_all": v,
            "chi2_meas": float(v[:r] @ v[:r])}


def static_dense(mod, blocks):
    """Dense stacked least squares over [s_1..s_K, c] with the prior on c.
    Returns theta, its covariance (inverse normal matrix), the design matrix
    and observation vector (whitened)."""
    n, m = mod["n"], mod["m"]
    _, _, _, _, c0, Pc0 = _model_mats(mod)
    K = len(blocks)
    p = K * n + m
    Arows, y = [], []
    for i, rows in enumerate(blocks):
        H, F, z, sig = block_arrays(rows, n, m)
        a = np.zeros((len(rows), p))
        a[:, i * n:(i + 1) * n] = H / sig[:, None]
        a[:, K * n:] = F / sig[:, None]
        Arows.append(a)
        y.append(z / sig)
    cs = np.sqrt(np.diag(Pc0))
    a = np.zeros((m, p))
    a[:, K * n:] = np.diag(1.0 / cs)
    Arows.append(a)
    y.append(c0 / cs)
    Amat = np.vstack(Arows)
    yv = np.concatenate(y)
    # QR rather than forming A'A: (A'A)^-1 = R^-1 R^-T, accurate also when
    # some rows are far more precise than others
    Qm, R = np.linalg.qr(Amat)
    Ri = np.linalg.solve(R, np.eye(p))
    cov = Ri @ Ri.T
    cov = 0.5 * (cov + cov.T)
    theta = np.linalg.solve(R, Qm.T @ yv)
    return theta, cov, Amat, yv


# --------------------------------------------------------------------------
# comparison

def relerr(got, ref):
    got = np.asarray(got, float)
    ref = np.asarray(ref, float)
    if ref.size == 0:
        return 0.0 if got.size == 0 else float("inf")
    den = max(np.max(np.abs(ref)), 1e-300)
    return float(np.max(np.abs(got - ref)) / den)


def assert_close(got, ref, tol, what):
    got = np.asarray(got, float)
    ref = np.asarray(ref, float)
    assert got.shape == ref.shape, "%s: shape %s vs reference %s" % (what, got.shape, ref.shape)
    assert np.all(np.isfinite(got)), "%s: not finite: %s" % (what, got)
    e = relerr(got, ref)
    assert e <= tol, "%s: relative error %.3g > %.1g\n got %s\n ref %s" % (what, e, tol, got, ref)


def random_spd(rng, n, scale=1.0, cond=10.0):
    Qm, _ = np.linalg.qr(rng.standard_normal((n, n)))
    ev = scale * np.exp(rng.uniform(0, np.log(cond), n))
    M = Qm @ np.diag(ev) @ Qm.T
    return 0.5 * (M + M.T)


def finite_block(b):
    """All floating outputs of a parsed block are finite."""
    bad = []
    for key in ("s", "cov_s", "c", "cov_c", "c_sd", "cov_sc", "D", "x", "C", "rows", "sensors"):
        if key in b and not np.all(np.isfinite(b[key])):
            bad.append(key)
    for key in ("chi2", "redundancy", "chi2_window", "dof_window"):
        if not np.isfinite(b["summary"][key]):
            bad.append("summary." + key)
    return bad


# --------------------------------------------------------------------------
# simulated dynamic problems

def sensor(h=None, bias=None, drift=None, sigma=0.1, true_sigma=None):
    """A simulated sensor: fixed h (None: a fresh random h every block),
    calibration columns of its bias and drift (None: none), configured and
    true noise sd."""
    return {"h": None if h is None else np.asarray(h, float), "bias": bias,
            "drift": drift, "sigma": sigma,
            "true_sigma": sigma if true_sigma is None else true_sigma}


def simulate(rng, mod, sensors, T, dt=0.1, t_ref=0.0, p_missing=0.0,
             empty=(), truth_c=None):
    """Draw the truth from the model's priors (s_0 ~ N(x0, P0),
    c ~ N(c0, P_c0)) and simulate T blocks.  Block t (1-based) is at time
    t*dt; a drift term has coef t*dt - t_ref.  Returns blocks and the true
    s per block and c."""
    n = mod["n"]
    A, Q, x0, P0, c0, Pc0 = _model_mats(mod)
    s = rng.multivariate_normal(x0, P0) if np.any(P0) else x0.copy()
    c = rng.multivariate_normal(c0, Pc0) if truth_c is None else np.asarray(truth_c, float)
    blocks, s_true = [], []
    for t in range(1, T + 1):
        s = A @ s + (rng.multivariate_normal(np.zeros(n), Q) if np.any(Q) else 0.0)
        s_true.append(s.copy())
        rows = []
        for k, sn in enumerate(sensors):
            if t in empty or rng.random() < p_missing:
                continue
            h = sn["h"] if sn["h"] is not None else rng.standard_normal(n)
            terms = []
            if sn["bias"] is not None:
                terms.append((sn["bias"], LINEAR, 1.0))
            if sn["drift"] is not None:
                terms.append((sn["drift"], LINEAR, t * dt - t_ref))
            val = h @ s + sum(cf * c[col] for col, _, cf in terms)
            val += sn["true_sigma"] * rng.standard_normal()
            rows.append(row(k, val, sn["sigma"], h, terms))
        blocks.append(rows)
    return blocks, np.array(s_true), c


def resolve_gain(mod, blocks, window=0, forgetting=1.0):
    """Replace FKF_TERM_GAIN terms by the LINEAR coefficient they stand for:
    coef * h' s_forecast, s_forecast = A x_(t-1) - A D_(t-1) c_(t-1), the
    forecast corrected with the calibration after the previous block (c0 at
    the first block).  Sequential: each block needs the previous results."""
    A, _, x0, _, c0, _ = _model_mats(mod)
    out = []
    for t, rows in enumerate(blocks):
        if t == 0:
            x, D, c = x0, np.zeros((mod["n"], mod["m"])), c0
        else:
            bf = bias_free(mod, out)
            x, D = bf[-1]["x"], bf[-1]["D"]
            c = calibration(mod, bf, window, forgetting)[-1]["c"]
        sf = A @ x - A @ D @ c
        new = []
        for r in rows:
            terms = [(col, LINEAR, cf * float(r["h"] @ sf) if kind == GAIN else cf)
                     for col, kind, cf in r["terms"]]
            new.append(dict(r, terms=terms))
        out.append(new)
    return out


def dynamic_dense(mod, blocks):
    """Dense batch least squares of the dynamic model over [s_0..s_T, c]
    (prior rows on s_0 and c, process rows s_t - A s_(t-1) ~ N(0, Q),
    measurement rows), solved by QR.  At the last block the batch solution
    is the filter's: returns s_T, Cov(s_T), c, Cov(c), Cov(s_T, c)."""
    n, m = mod["n"], mod["m"]
    A, Q, x0, P0, c0, Pc0 = _model_mats(mod)
    T = len(blocks)
    p = (T + 1) * n + m
    rows, y = [], []
    Li = np.linalg.inv(np.linalg.cholesky(P0))
    a = np.zeros((n, p))
    a[:, :n] = Li
    rows.append(a)
    y.append(Li @ x0)
    Lq = np.linalg.inv(np.linalg.cholesky(Q))
    for t, bl in enumerate(blocks):
        a = np.zeros((n, p))
        a[:, (t + 1) * n:(t + 2) * n] = Lq
        a[:, t * n:(t + 1) * n] = -Lq @ A
        rows.append(a)
        y.append(np.zeros(n))
        if bl:
            H, F, z, sig = block_arrays(bl, n, m)
            a = np.zeros((len(bl), p))
            a[:, (t + 1) * n:(t + 2) * n] = H / sig[:, None]
            a[:, (T + 1) * n:] = F / sig[:, None]
            rows.append(a)
            y.append(z / sig)
    cs = np.sqrt(np.diag(Pc0))
    a = np.zeros((m, p))
    a[:, (T + 1) * n:] = np.diag(1.0 / cs)
    rows.append(a)
    y.append(c0 / cs)
    Qm, R = np.linalg.qr(np.vstack(rows))
    th = np.linalg.solve(R, Qm.T @ np.concatenate(y))
    Ri = np.linalg.solve(R, np.eye(p))
    cov = Ri @ Ri.T
    si = slice(T * n, (T + 1) * n)
    ci = slice((T + 1) * n, p)
    return {"s": th[si], "cov_s": cov[si, si], "c": th[ci], "cov_c": cov[ci, ci],
            "cov_sc": cov[si, ci]}
