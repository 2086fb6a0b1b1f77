"""Downtime forecast (fkf_forecast, fkf-math.md "Downtime"): a gap of g
blocks advances the states as g empty blocks of the numpy bias-free
recursion would (x <- A^g x, D <- A^g D, C <- A^g C A^g' + sum A^i Q A^i'),
while the calibration is solved from the blocks that had data only: the
gap takes no slot of the window and forgets nothing."""

import numpy as np
import pytest

import fkfref as fr
import test_kalman as kal

TOL = 1e-9
START = 20  # 0-based index of the first block of the gap


@pytest.mark.parametrize("case", [
    dict(seed=51, gap=1, window=1000),
    dict(seed=52, gap=13, window=1000),
    dict(seed=53, gap=10, window=7),          # a gap longer than the window
    dict(seed=54, gap=9, window=0, forgetting=0.9),
], ids=lambda c: "g%d_w%d_l%s" % (c["gap"], c["window"], c.get("forgetting", 1)))
def test_forecast_is_a_gap(fkf_run, case):
    case = dict(case)
    seed, g = case.pop("seed"), case.pop("gap")
    W, lam = case["window"], case.get("forgetting", 1.0)
    mod, blocks = kal.make_problem(seed, T=START + g + 12, **case)
    gap = set(range(START, START + g))
    # the core: the data blocks around one forecast over the gap
    fed = blocks[:START] + [fr.forecast(g)] + blocks[START + g:]
    out = fkf_run([(mod, fed)], "forecast")[0]["blocks"]
    # the reference: the gap's blocks empty in the states' recursion,
    # absent from the calibration's window (or forgetting)
    timeline = [rows if i not in gap else [] for i, rows in enumerate(blocks)]
    bf = fr.bias_free(mod, timeline)
    kept = [i for i in range(len(timeline)) if i not in gap]
    cal = fr.calibration(mod, [bf[i] for i in kept], window=W, forgetting=lam)
    # (the output after the gap is the one of its last block; its
    # calibration that of the last block before it)
    pos = {i: j for j, i in enumerate(kept)}
    for b, i in zip(out, list(range(START)) + [START + g - 1] + list(range(START + g, len(blocks)))):
        what = ("forecast" if "forecast" in b else "block") + " %d" % i
        assert b["rc"] == fr.OK, what
        assert b["get_rc"] == [fr.OK] * 10, what
        bad = fr.finite_block(b)
        assert not bad, "%s: non-finite %s" % (what, bad)
        ref = fr.outputs(bf[i], cal[pos[i] if i in pos else pos[START - 1]])
        for key in ("s", "cov_s", "cov_sc", "c", "cov_c"):
            fr.assert_close(b[key], ref[key], TOL, "%s %s" % (what, key))
        for key in ("x", "C", "D"):
            fr.assert_close(b[key], bf[i][key], TOL, "%s %s" % (what, key))
    fc = out[START]
    assert fc["forecast"] == g
    # the forecast is not a block: the summary and counters are the last
    # estimated block's, and the window counts the blocks with data
    assert fc["summary"] == out[START - 1]["summary"]
    assert fc["counters"] == out[START - 1]["counters"]
    assert out[-1]["counters"]["blocks"] == len(kept)
    if W and W < 1000:
        t = len(kept) - 1
        assert out[-1]["summary"]["dof_window"] == sum(
            len(blocks[i]) for i in kept[max(0, t - W + 1):t + 1])
    if W < 1000:
        # empty blocks in the gap would have evicted or forgotten: the
        # reference that does so differs at the first block after it, so
        # the checks above can fail
        wrong = fr.calibration(mod, bf, window=W, forgetting=lam)[START + g]
        assert fr.relerr(out[START + 1]["cov_c"], wrong["S"]) > 1e-3
