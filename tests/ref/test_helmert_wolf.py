"""1. Helmert-Wolf identity: static blocks against the dense stacked
least-squares problem over [s_1..s_K, c] with the prior on c."""

import numpy as np
import pytest

import fkfref as fr

TOL = 1e-10


def make_problem(seed, n=3, m=4, k=3, K=6, r=7, **opt):
    rng = np.random.default_rng(seed)
    mod = fr.model(n, m, k, dynamics=fr.STATIC, max_rows=r, max_terms=m,
                   c0=rng.standard_normal(m), c_sigma=rng.uniform(0.5, 3.0, m),
                   snoop_threshold=0.0, **opt)
    blocks = []
    for _ in range(K):
        rows = []
        H = rng.standard_normal((r, n))
        assert np.linalg.matrix_rank(H) == n
        for j in range(r):
            terms = [(col, fr.LINEAR, rng.standard_normal()) for col in range(m)]
            rows.append(fr.row(rng.integers(k), 3.0 * rng.standard_normal(),
                               rng.uniform(0.2, 2.0), H[j], terms))
        blocks.append(rows)
    return mod, blocks


VARIANTS = [
    dict(seed=11, window=10),
    dict(seed=12, window=6),                 # window == number of blocks
    dict(seed=13, window=0, forgetting=1.0),
    dict(seed=14, window=10, arena=1),       # caller-provided arena
]


@pytest.mark.parametrize("var", VARIANTS, ids=lambda v: "seed%d_w%d" % (v["seed"], v["window"]))
def test_helmert_wolf_identity(fkf_run, var):
    var = dict(var)
    seed = var.pop("seed")
    mod, blocks = make_problem(seed, **var)
    n, m, K = mod["n"], mod["m"], len(blocks)
    res = fkf_run([(mod, blocks)], "hw")[0]
    assert res["create"] == fr.OK and res["check"] == fr.OK
    out = res["blocks"]
    assert len(out) == K
    for i, b in enumerate(out):
        assert b["rc"] == fr.OK, "block %d rc %d" % (i, b["rc"])
        assert b["summary"]["block"] == i + 1
        assert b["summary"]["rows_used"] == len(blocks[i])
        assert not fr.finite_block(b)

    # full batch: final c, S and every block's D_i, x_i, C_i
    theta, cov, Amat, y = fr.static_dense(mod, blocks)
    c, S = out[-1]["c"], out[-1]["cov_c"]
    fr.assert_close(c, theta[K * n:], TOL, "final c")
    fr.assert_close(S, cov[K * n:, K * n:], TOL, "final Cov(c)")
    fr.assert_close(out[-1]["c_sd"], np.sqrt(np.diag(cov[K * n:, K * n:])), TOL, "c_sd")
    for i in range(K):
        si = slice(i * n, (i + 1) * n)
        Di, xi, Ci = out[i]["D"], out[i]["x"], out[i]["C"]
        fr.assert_close(xi - Di @ c, theta[si], TOL, "s_%d (x_i - D_i c_final)" % i)
        fr.assert_close(Ci + Di @ S @ Di.T, cov[si, si], TOL, "Cov(s_%d)" % i)
        fr.assert_close(-Di @ S, cov[si, K * n:], TOL, "Cov(s_%d, c)" % i)
        for j in range(K):
            if j != i:
                sj = slice(j * n, (j + 1) * n)
                fr.assert_close(Di @ S @ out[j]["D"].T, cov[si, sj], TOL,
                                "Cov(s_%d, s_%d)" % (i, j))

    # after each block i: the dense problem over blocks 1..i
    for i in range(K):
        th, cv, Am, yy = fr.static_dense(mod, blocks[:i + 1])
        ni = (i + 1) * n
        b = out[i]
        fr.assert_close(b["c"], th[ni:], TOL, "c after block %d" % i)
        fr.assert_close(b["cov_c"], cv[ni:, ni:], TOL, "Cov(c) after block %d" % i)
        fr.assert_close(b["s"], th[i * n:ni], TOL, "s after block %d" % i)
        fr.assert_close(b["cov_s"], cv[i * n:ni, i * n:ni], TOL, "Cov(s) after block %d" % i)
        fr.assert_close(b["cov_sc"], cv[i * n:ni, ni:], TOL, "Cov(s,c) after block %d" % i)
        # residuals and redundancies of this block's rows: the dense
        # residual cofactor I - A N^-1 A' restricted to the block
        r0 = sum(len(bl) for bl in blocks[:i])
        r1 = r0 + len(blocks[i])
        v = (yy - Am @ th)[r0:r1]
        Qvv = np.diag(np.eye(len(yy)) - Am @ cv @ Am.T)[r0:r1]
        H, F, z, sig = fr.block_arrays(blocks[i], n, mod["m"])
        rows = b["rows"]
        assert rows.shape[0] == len(blocks[i])
        assert np.all(rows[:, 0] == fr.ROW_USED)
        fr.assert_close(rows[:, fr.ROW_COL["residual"]], v * sig, TOL, "residuals block %d" % i)
        fr.assert_close(rows[:, fr.ROW_COL["redundancy"]], Qvv, TOL, "redundancy block %d" % i)
        fr.assert_close(rows[:, fr.ROW_COL["w"]], v / np.sqrt(Qvv), TOL, "w block %d" % i)
        fr.assert_close(rows[:, fr.ROW_COL["mdb"]], 4.13 * sig / np.sqrt(Qvv), TOL, "mdb block %d" % i)
        fr.assert_close(rows[:, fr.ROW_COL["corrected"]], z - F @ th[ni:], TOL, "corrected block %d" % i)
        csd = np.sqrt(sig ** 2 + np.einsum("ij,jk,ik->i", F, cv[ni:, ni:], F))
        fr.assert_close(rows[:, fr.ROW_COL["corrected_sd"]], csd, TOL, "corrected_sd block %d" % i)


def test_static_bias_free_parts(fkf_run):
    """x_i, C_i, D_i of a static block are the block's own least squares
    (no prior on the states): C = (H'R^-1 H)^-1, x = C H'R^-1 z, D = C H'R^-1 F."""
    mod, blocks = make_problem(21, window=10)
    out = fkf_run([(mod, blocks)], "hw_parts")[0]["blocks"]
    for i, rows in enumerate(blocks):
        H, F, z, sig = fr.block_arrays(rows, mod["n"], mod["m"])
        Ri = np.diag(sig ** -2.0)
        C = np.linalg.inv(H.T @ Ri @ H)
        fr.assert_close(out[i]["C"], C, TOL, "C_%d" % i)
        fr.assert_close(out[i]["x"], C @ H.T @ Ri @ z, TOL, "x_%d" % i)
        fr.assert_close(out[i]["D"], C @ H.T @ Ri @ F, TOL, "D_%d" % i)


def _precise_rows_problem(**memory):
    mod = fr.model(1, 2, 3, dynamics=fr.STATIC, max_rows=3, c_sigma=[1.0, 1.0],
                   snoop_threshold=0.0, **memory)
    blocks = [[fr.row(0, 1.0, 1e-6, [1.0], [(0, fr.LINEAR, 1.0)]),
               fr.row(1, 1.5, 1e-6, [1.0], [(1, fr.LINEAR, 1.0)]),
               fr.row(2, 0.7, 1.0, [1.0])]]
    return mod, blocks


def test_precise_rows_accuracy(fkf_run):
    """Minimal case: one state, two biases, one block; two rows with
    sigma 1e-6 pin c_0 - c_1, one unit-sigma row and the unit priors give
    the common mode.  Exact: Cov(c) = 1/3 [[1, 1], [1, 1]] + O(1e-12).
    With forgetting the core keeps square-root information: full accuracy."""
    mod, blocks = _precise_rows_problem(window=0, forgetting=1.0)
    b = fkf_run([(mod, blocks)], "precise_rows")[0]["blocks"][0]
    theta, cov, _, _ = fr.static_dense(mod, blocks)
    fr.assert_close(cov[1:, 1:], np.full((2, 2), 1.0 / 3.0), 1e-11, "reference check")
    fr.assert_close(b["cov_c"], cov[1:, 1:], TOL, "Cov(c)")
    fr.assert_close(b["c"], theta[1:], TOL, "c")


def test_precise_rows_window_accuracy_bound(fkf_run):
    """The moving window sums information matrices (an exact window must
    remove the leaving block, which a square-root factor cannot do
    stably), so its documented accuracy is ~cond(information) * eps.
    Check that bound, with a margin of 100, on the same problem."""
    mod, blocks = _precise_rows_problem(window=10)
    b = fkf_run([(mod, blocks)], "precise_rows_window")[0]["blocks"][0]
    theta, cov, _, _ = fr.static_dense(mod, blocks)
    info = np.linalg.inv(cov[1:, 1:])
    bound = 100 * np.linalg.cond(info) * np.finfo(float).eps
    assert bound < 0.1, "problem no longer ill-conditioned: %g" % bound
    fr.assert_close(b["cov_c"], cov[1:, 1:], bound, "Cov(c) within cond*eps")
    fr.assert_close(b["c"], theta[1:], bound, "c within cond*eps")
