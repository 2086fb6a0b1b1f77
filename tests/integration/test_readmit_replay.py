"""Re-admission in the real daemon (issue 11, point 3): `fkfd --replay` on a
samples CSV made here with numpy, in which one transmitter's bias steps by
20 sigma.  Its rows are rejected (status bit 2) from the step, the step is
found (bit 128) within readmit_blocks blocks, the block after it the
sensor is used again (bit 64, re-admitted; no bit 2), stays in, and its
served bias moves to the new value.  calibration.window = 0: with a moving
window no bias can be re-opened (README).

The other transmitters and the level stay within 3 sd of the truth.  A
second run of the same samples with readmit_blocks = 0 shows what it was
before: the stepped sensor stays rejected (and faulty) to the end.
Fixed seed (printed in every failure message); every fkfd run is bounded
by a timeout.
"""

import csv
import subprocess

import numpy as np

import plantrun as pr

SEED = 3110
PERIOD = 0.1
BLOCKS = 900
STEP_AT = 400            # block index where LT3's bias steps
SIG = 0.01
STEP = 20 * SIG
L = 10
TIMEOUT = 120
REJECTED, FAULTY, READMITTED, STEPBIT = 2, 4, 64, 128
BIAS = {"LT0": None, "LT1": 0.03, "LT2": -0.02, "LT3": 0.04}   # LT0: the reference


def config(path, readmit):
    (ps,) = pr.free_ports(1)
    sensors = []
    for i, (name, b) in enumerate(BIAS.items()):
        sensors.append('{ name = "%s"; link = "a"; address = %d; sigma = %g; '
                       'measures = { level = 1.0; }; %s }'
                       % (name, 2 * i, SIG, "reference = true;" if b is None else "bias = 0.1;"))
    text = "\n".join([
        "block_period = %g;" % PERIOD,
        "calibration = { window = 0; forgetting = 1.0; readmit_blocks = %d; };" % readmit,
        'states = ( { name = "level"; unit = "m"; initial = 2.0; initial_sigma = 1.0; '
        'process_noise = 0.1; } );',
        'links = ( { name = "a"; type = "tcp"; port = 1502; poll_period = 0.1; '
        'timeout = 0.05; } );',
        "sensors = (\n  " + ",\n  ".join(sensors) + "\n);",
        "modbus_server = { port = %d; };" % ps, ""])
    path.write_text(text)
    return str(path)


def samples(path):
    """One sample per sensor per block, mid-block; the level a random walk
    of the configured process noise.  Returns the truth per block."""
    rng = np.random.default_rng(SEED)
    level = 2.0
    truth = []
    with open(path, "w") as f:
        f.write("time,sensor,value\n")
        for k in range(BLOCKS):
            level += 0.1 * np.sqrt(PERIOD) * rng.standard_normal()
            bias = dict(BIAS)
            if k >= STEP_AT:
                bias["LT3"] += STEP
            for j, (name, b) in enumerate(bias.items()):
                t = k * PERIOD + 0.01 + 0.01 * j
                v = level + (b or 0.0) + SIG * rng.standard_normal()
                f.write("%.6f,%s,%.17g\n" % (t, name, v))
            truth.append((level, bias))
    return truth


def replay(tmp_path, readmit):
    conf = config(tmp_path / ("readmit%d.conf" % readmit), readmit)
    src = str(tmp_path / "samples.csv")
    truth = samples(src)
    out = str(tmp_path / ("estimates%d.csv" % readmit))
    r = subprocess.run([pr.need(pr.FKFD), "-c", conf, "--replay", src, "--output", out],
                       capture_output=True, text=True, timeout=TIMEOUT)
    assert r.returncode == 0, "seed %d: %s" % (SEED, r.stderr)
    with open(out) as f:
        rows = list(csv.DictReader(f))
    # the block's time is (index + 1) x period
    idx = [int(round(float(r["time"]) / PERIOD)) - 1 for r in rows]
    assert idx == list(range(BLOCKS)), "seed %d: blocks %s..." % (SEED, idx[:5])
    return rows, truth


def status(rows, name):
    return np.array([int(r[name + ".status"]) for r in rows])


def test_step_found_and_sensor_back(tmp_path):
    rows, truth = replay(tmp_path, L)
    st = status(rows, "LT3")
    steps = np.nonzero(st & STEPBIT)[0]
    readm = np.nonzero(st & READMITTED)[0]
    print("readmit replay (seed %d): step at block %d, found at %s, re-admitted at %s"
          % (SEED, STEP_AT, steps, readm))
    assert np.mean(st[:STEP_AT] & REJECTED > 0) < 0.01
    assert st[STEP_AT] & REJECTED, "seed %d: a 20 sigma step not rejected" % SEED
    assert steps.size == 1, "seed %d: steps at %s" % (SEED, steps)
    found = steps[0]
    assert STEP_AT + L - 1 <= found <= STEP_AT + 2 * L, "seed %d: found at %d" % (SEED, found)
    assert np.all(st[STEP_AT:found + 1] & REJECTED), "seed %d: not rejected until found" % SEED
    # the block after: used again, re-admitted, and it stays in
    assert st[found + 1] & READMITTED and not st[found + 1] & REJECTED, (
        "seed %d: status %d after the step" % (SEED, st[found + 1]))
    assert not st[found + 1] & FAULTY
    after = st[found + 1:]
    assert np.mean(after & REJECTED > 0) < 0.01, "seed %d: rejected again %s" % (
        SEED, np.nonzero(after & REJECTED)[0] + found + 1)
    # its bias moves to the new value; the others' and the level stay right
    b = np.array([float(r["LT3.bias"]) for r in rows])
    sd = np.array([float(r["LT3.bias.sd"]) for r in rows])
    assert abs(b[-1] - (BIAS["LT3"] + STEP)) <= 3 * sd[-1], "seed %d: LT3 bias %g +- %g" % (
        SEED, b[-1], sd[-1])
    z = []
    for k, r in enumerate(rows):
        level, bias = truth[k]
        z.append((float(r["level"]) - level) / float(r["level.sd"]))
        for n in ("LT1", "LT2"):
            z.append((float(r[n + ".bias"]) - bias[n]) / float(r[n + ".bias.sd"]))
    z = np.abs(np.array(z))
    assert np.mean(z > 3) <= 0.01 and z.max() <= 5, "seed %d: others: %.3f beyond 3 sd, max %.2f" % (
        SEED, np.mean(z > 3), z.max())
    for n in ("LT0", "LT1", "LT2"):
        assert not np.any(status(rows, n) & (STEPBIT)), "seed %d: %s taken as a step" % (SEED, n)


def test_without_readmission_it_stays_out(tmp_path):
    rows, _ = replay(tmp_path, 0)
    st = status(rows, "LT3")
    assert not np.any(st & STEPBIT), "seed %d" % SEED
    assert np.all(st[STEP_AT:] & REJECTED), "seed %d: back without a step search" % SEED
    assert not np.any(st[STEP_AT:] & READMITTED)
    assert st[-1] & FAULTY
