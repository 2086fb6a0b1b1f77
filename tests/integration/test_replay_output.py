"""The replay CSV's contract (issue 11, point 8): the `block` column is the
block's index k on the time axis, its `time` the block's end (k + 1) x
period; --output-covariance adds the joint covariance of states and
calibration terms, checked here against the columns fkfd writes anyway
(the states' and biases' sd) and for being a covariance at all; --check
says what the calibration memory is in words."""

import csv
import subprocess

import numpy as np

import plantrun as pr
from plantrun import fkfdrun

TIMEOUT = 120
PERIOD = 0.1


def tank_conf(tmp_path, window=600, forgetting=None):
    pa, pb, ps = pr.free_ports(3)
    cal = "calibration = { window = %d;%s };" % (
        window, "" if forgetting is None else " forgetting = %r;" % forgetting)
    text = fkfdrun.config_text([fkfdrun.STATE_LEVEL, fkfdrun.STATE_TEMP],
                               [fkfdrun.tcp_link("a", pa), fkfdrun.tcp_link("b", pb)],
                               list(fkfdrun.TANK_SENSORS.values()), ps, window=None,
                               more=[cal])
    conf = tmp_path / "tank.conf"
    conf.write_text(text)
    return str(conf)


def replay(conf, src, out, *extra):
    return subprocess.run([pr.FKFD, "-c", conf, "--replay", str(src), "--output", out]
                          + list(extra), capture_output=True, text=True, timeout=TIMEOUT)


def read(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def samples(path, starts):
    """L0, L1, T0, T1 in every block of each stretch [k0, k1)."""
    lines = ["time,sensor,value"]
    rng = np.random.default_rng(11)
    for k0, k1 in starts:
        for k in range(k0, k1):
            t = (k + 0.5) * PERIOD
            lines += ["%.3f,L0,%.6f" % (t, 2.0 + 0.01 * rng.standard_normal()),
                      "%.3f,L1,%.6f" % (t, 2.05 + 0.01 * rng.standard_normal()),
                      "%.3f,T0,%.6f" % (t, 60.0 + 0.2 * rng.standard_normal()),
                      "%.3f,T1,%.6f" % (t, 61.5 + 0.2 * rng.standard_normal())]
    path.write_text("\n".join(lines) + "\n")


def test_block_column_is_the_block_index(tmp_path):
    conf = tank_conf(tmp_path)
    src = tmp_path / "in.csv"
    # the first samples 5 s in, then a gap beyond --max-gap: blocks 50..59
    # and 100050..100059 (the gap skipped as one, the index jumps)
    samples(src, [(50, 60), (100050, 100060)])
    out = str(tmp_path / "out.csv")
    r = replay(conf, src, out, "--max-gap", "60")
    assert r.returncode == 0, r.stderr
    got = read(out)
    blocks = [int(row["block"]) for row in got]
    assert blocks[-10:] == list(range(100050, 100060)), blocks[-12:]
    for row in got:
        k = int(row["block"])
        assert abs(float(row["time"]) - (k + 1) * PERIOD) < 1e-9, (k, row["time"])
    assert blocks == sorted(set(blocks)), "block indices repeat or go back"


def test_output_covariance(tmp_path):
    conf = tank_conf(tmp_path)
    src = tmp_path / "in.csv"
    samples(src, [(0, 40)])
    plain, full = str(tmp_path / "plain.csv"), str(tmp_path / "cov.csv")
    r = replay(conf, src, plain)
    assert r.returncode == 0, r.stderr
    r = replay(conf, src, full, "--output-covariance")
    assert r.returncode == 0, r.stderr
    a, b = read(plain), read(full)
    assert len(a) == len(b) == 40
    # the columns without the option are unchanged, and come first
    with open(plain) as f:
        head_a = f.readline().strip().split(",")
    with open(full) as f:
        head_b = f.readline().strip().split(",")
    assert head_b[:len(head_a)] == head_a
    # L0 and T0 are references (no terms)
    names = ["level", "temp", "L1.bias", "L2.bias", "T1.bias"]
    cov_cols = head_b[len(head_a):]
    expect = ["cov:%s:%s" % (names[i], names[j])
              for i in range(len(names)) for j in range(i, len(names))]
    # the terms are in calibration-column order: check the set, then use names
    assert sorted(cov_cols) == sorted(expect), cov_cols
    for ra, rb in zip(a, b):
        assert all(ra[k] == rb[k] for k in head_a)
        d = len(names)
        C = np.zeros((d, d))
        for i in range(d):
            for j in range(i, d):
                key = "cov:%s:%s" % (names[i], names[j])
                if key not in rb:
                    key = "cov:%s:%s" % (names[j], names[i])
                C[i, j] = C[j, i] = float(rb[key])
        # the diagonal is what the sd columns say (same block, same numbers)
        for i, st in enumerate(("level", "temp")):
            assert np.isclose(C[i, i], float(rb[st + ".sd"]) ** 2, rtol=1e-12), (st, rb["block"])
        for i, s in enumerate(("L1", "L2", "T1")):
            sd = float(rb[s + ".bias.sd"])
            assert np.isclose(C[2 + i, 2 + i], sd * sd, rtol=1e-12), (s, rb["block"])
        # a covariance: symmetric positive semi-definite
        assert np.linalg.eigvalsh(C).min() > -1e-12 * np.abs(C).max(), rb["block"]
    # states and biases are correlated (the biases are found through the
    # states): the off-diagonal blocks are not zero
    assert abs(C[0, 2:4]).max() > 0
    # the option needs a replay
    r = subprocess.run([pr.FKFD, "-c", conf, "--output-covariance"], capture_output=True,
                       text=True, timeout=TIMEOUT)
    assert r.returncode == 2, r.stderr


def check(conf):
    r = subprocess.run([pr.FKFD, "-c", conf, "--check"], capture_output=True, text=True,
                       timeout=TIMEOUT)
    assert r.returncode == 0, r.stderr
    return r.stdout


def test_check_says_the_memory(tmp_path):
    out = check(tank_conf(tmp_path, window=0))
    assert "calibration: no forgetting (infinite memory)" in out, out
    assert "time constant 0 s" not in out
    out = check(tank_conf(tmp_path, window=0, forgetting=0.99))
    assert "calibration: forgetting factor 0.99 (time constant 10 s)" in out, out
    out = check(tank_conf(tmp_path, window=600))
    assert "calibration: moving window of 600 blocks (60 s)" in out, out
