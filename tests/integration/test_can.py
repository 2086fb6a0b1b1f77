"""Virtual-CAN scenarios: each runs as one command inside tests/vcan/vcan-run
(user-mode Linux here, native vcan where the kernel has it):

  tests/vcan/vcan-run [--fd] -- build/venv/bin/python \
      tests/integration/can_scenario.py SCENARIO OUTDIR

can_scenario.py writes OUTDIR/findings.json; the assertions are here.
Never skipped: without vcan, vcan-run fails with what to install.  Each
run is bounded by vcan-run's --timeout and a hard limit here.

Peers: cansend, cangen, canplayer (can-utils), tools/canplant.py
(python-can) and tools/plantsim; fkfd's registers are read with pymodbus
and its LCM health with lcm-gen's Python, inside the same kernel.
"""

import json
import os
import re
import signal
import subprocess

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
VCAN_RUN = os.path.join(ROOT, "tests", "vcan", "vcan-run")
PY = os.path.join(ROOT, "build", "venv", "bin", "python")
SCENARIO = os.path.join(ROOT, "tests", "integration", "can_scenario.py")
DATA = os.path.join(ROOT, "tests", "data", "can")
STALE = 1
MODE_LINE = re.compile(r"^vcan-run: (native vcan|inside user-mode Linux \S+)$", re.M)


def run_scenario(name, outdir, fd=False, timeout=60):
    """Run one scenario in vcan-run; its findings (dict)."""
    outdir = str(outdir)
    cmd = [VCAN_RUN, "--timeout", str(timeout)] + (["--fd"] if fd else []) + \
        ["--", PY, SCENARIO, name, outdir]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        out, err = proc.communicate(timeout=timeout + 20)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGTERM)    # vcan-run kills UML and cleans up
        out, err = proc.communicate(timeout=15)
        raise AssertionError("vcan-run %s did not finish:\n%s\n%s" % (name, out, err))
    assert MODE_LINE.search(err), "no vcan-run mode line:\n" + err
    path = os.path.join(outdir, "findings.json")
    assert os.path.exists(path), "scenario %s wrote no findings (exit %d):\n%s\n%s" % (
        name, proc.returncode, out, err)
    with open(path) as f:
        found = json.load(f)
    assert proc.returncode == 0 and "error" not in found, \
        "scenario %s failed (exit %d):\n%s\n%s" % (
            name, proc.returncode, found.get("error", err),
            "\n".join("--- %s\n%s" % kv for kv in found.get("logs", {}).items()))
    return found


def test_canplant_frames_seen_by_candump(tmp_path):
    """tools/canplant.py (python-can) against candump: every signal layout
    the decoding scenario uses (both byte orders, signed, extended id, CAN
    FD, a multiplexor) gives the frames written by hand in can_scenario.py,
    at its period, and the truth file says what they carry."""
    f = run_scenario("canplant_frames", tmp_path, fd=True)
    frames = f["frames"]
    by_id = {}
    for fr, n in frames.items():
        by_id.setdefault(fr.split("#")[0], []).append((fr, n))
    assert sorted(by_id) == ["123", "1ABCDE01", "201", "300"], frames
    assert by_id["123"] == [("123#C800FF3700000000", by_id["123"][0][1])], frames
    assert by_id["1ABCDE01"] == [("1ABCDE01#E0F9", by_id["1ABCDE01"][0][1])], frames
    assert by_id["300"] == [("300#02C700", by_id["300"][0][1])], frames
    (fd, _), = by_id["201"]
    flags, data = int(fd[5], 16), fd[6:]
    assert flags & ~0x4 == 0x1, fd     # BRS as sent (+ FDF from Linux >= 6.0)
    assert data == "00" * 40 + "CE07" + "00" * 6, fd
    # 2 s at 0.1 s (0.2 s for the extended id); each one sent was received
    for key, lo, hi in (("123", 19, 21), ("201", 19, 21), ("300m2", 19, 21),
                        ("1ABCDE01", 9, 11)):
        assert lo <= f["stats"]["sent"][key] <= hi, f["stats"]
    assert f["stats"]["errors"] == 0, f["stats"]
    assert {k.split("#")[0] + ("m2" if k.startswith("300") else ""): n
            for k, n in frames.items()} == f["stats"]["sent"], (frames, f["stats"])
    t = f["truth_last"]
    for s, want in (("A", 2.0), ("B", -2.01), ("C", 2.02), ("D", 1.998), ("E", 1.99)):
        assert abs(t["true.%s" % s] - want) < 1e-9 and abs(t["reading.%s" % s] - want) < 1e-9, t
    assert t["state.level"] == 2.0 and abs(t["bias.B"] + 0.01) < 1e-12, t
    assert f["canplant_rc"] == 0


def test_decode_known_frames(tmp_path):
    """cansend frames written by hand (can_scenario.DECODE_FRAMES): intel
    and motorola, signed, extended id, a 48-byte CAN FD payload, a
    multiplexed signal next to a frame of the other multiplexor value;
    fkfd's raw registers (pymodbus) hold the values the bytes encode."""
    f = run_scenario("decode", tmp_path, fd=True)
    for name, want in f["expect"].items():
        got = f["raw"][name]
        assert abs(got - want) < 1e-4, "%s: register %r, frames encode %r" % (name, got, want)
        assert not f["status"][name] & STALE, (name, f["status"])
    assert f["fkfd_rc"] == 0


def test_mixed_plant_biases_converge(tmp_path):
    """plantsim (Modbus) and canplant.py (CAN) on the same states: the
    biases of the Modbus sensor L1 and the CAN sensors C1 (intel), C2
    (motorola, signed) and C3 (extended id) converge within 3 reported
    sigma of the truth, and their sigmas shrank well below the priors."""
    f = run_scenario("mixed", tmp_path, timeout=90)
    prior = {"L1": 0.2, "C1": 0.2, "C2": 0.2, "C3": 5.0}
    for s in prior:
        est, sd, true = f["bias"][s], f["bias_sd"][s], f["true_bias"][s]
        assert abs(est - true) < 3 * sd, "%s: bias %g +- %g, true %g" % (s, est, sd, true)
        assert sd < 0.1 * prior[s], "%s: sd %g not shrunk" % (s, sd)
        assert not f["status"][s] & STALE, (s, f["status"])
    assert f["block"] >= 100
    # the simulators serve the same states (canplant on plantsim's clock)
    assert f["state_mismatch"]["level"] < 1e-3 and f["state_mismatch"]["temp"] < 1e-2, f
    assert f["fkfd_rc"] == 0 and f["canplant_rc"] == 0


def test_ramp_modbus_stamps_show_no_lag_bias(tmp_path):
    """Issue 11, point 5: a level ramp (0.2 m/s), the Modbus link behind a
    0.1 s transport delay (plantsim --path-delay: the device samples half
    way), CAN stamped by the kernel.  With Modbus samples stamped at the
    middle of their exchange, the relative bias L1 - C1 is within 3 sd of
    the truth, while rate x 0.05 s = 10 mm, the lag of a stamp at the
    reply's arrival, is beyond 3 sd.  The same plant read by a second fkfd
    whose latency (-0.05 s) puts the stamps back at the reply's arrival
    shows that lag, in the direction a late stamp gives (C1, on time, looks
    ahead of the Modbus reference: its bias comes out high)."""
    f = run_scenario("ramp", tmp_path, timeout=120)
    tl, tc = f["true_bias"]["L1"], f["true_bias"]["C1"]
    lag = f["rate"] * f["delay"] / 2
    report = {}
    for run in ("mid", "reply"):
        r = f[run]
        (bl, sl), (bc, sc) = r["L1"], r["C1"]
        # sd of the difference: the biases' correlation is not served; both
        # are measured against L0, so it is >= 0, and sqrt(sl^2 + sc^2)
        # is the sd of the difference at correlation 0, its largest
        err, sd = (bl - bc) - (tl - tc), (sl * sl + sc * sc) ** 0.5
        report[run] = (err, sd, bc - tc, sc)
        assert r["block"] >= 100 and r["rc"] == 0, r
        assert not any(v & STALE for v in r["status"].values()), r
    print("ramp: rate %g m/s, delay %g s: rate x delay/2 = %.4f m; simulators' state offset "
          "%.5f m" % (f["rate"], f["delay"], lag, f["state_offset"]))
    for run, (err, sd, ec, sc) in report.items():
        print("  %-5s stamps: (L1 - C1) - truth = %+.5f m, sd %.5f (%.1f sd); C1 %+.5f +- %.5f;"
              " %d samples late" % (run, err, sd, err / sd, ec, sc, f[run]["late"]))
    assert abs(f["state_offset"]) < 0.25 * lag, f["state_offset"]
    err, sd = report["mid"][:2]
    assert abs(err) < 3 * sd, report
    # the test can fail: the lag it guards against is beyond its 3 sd
    assert lag > 3 * sd, (lag, sd)
    # and that lag is what stamps at the reply's arrival give: the second
    # fkfd's relative bias is the predicted -rate x delay/2, within 3 sd
    err_r, sd_r = report["reply"][:2]
    assert abs(err_r + lag) < 3 * sd_r, report
    assert f["canplant_rc"] == 0


def test_interface_down_up_deleted_recreated(tmp_path):
    """vcan0 down (3-6 s), up, deleted (9-12 s), re-created: the CAN
    sensors go stale and recover by themselves; fkfd keeps its block rate."""
    f = run_scenario("iface", tmp_path, timeout=60)
    assert [s[1] for s in f["steps"]] == ["down", "up", "del", "add"], f["steps"]
    seen = [s for s in f["seen"] if s[1] is not None]
    assert len(seen) >= 0.8 * len(f["seen"]), "Modbus reads failed: %s" % f["seen"]

    def phase(lo, hi):
        got = [s for s in seen if lo < s[0] < hi]
        assert got, (lo, hi, f["seen"])
        return got
    for lo, hi, stale in ((1.0, 3.0, False), (4.0, 6.0, True), (7.5, 9.0, False),
                          (10.0, 12.0, True), (14.0, 16.0, False)):
        for t, block, st0, st1, _ in phase(lo, hi):
            for name, st in (("C0", st0), ("C1", st1)):
                assert bool(st & STALE) == stale, "%.1f s: %s status %d, want %s" % (
                    t, name, st, "stale" if stale else "fresh")
    (t1, b1), (t2, b2) = (seen[0][0], seen[0][1]), (seen[-1][0], seen[-1][1])
    rate = (b2 - b1) / (t2 - t1)
    assert 8.5 < rate < 11.5, "blocks per second %g" % rate
    gaps = [b[1] - a[1] for a, b in zip(seen, seen[1:])]
    assert max(gaps) <= 6, "the block counter stalled: %s" % gaps
    assert f["fkfd_alive"] and f["fkfd_rc"] == 0


def test_burst_every_frame_accounted_for(tmp_path):
    """80000 frames from cangen at UML's pace (~7000-8000 frames/s): what
    fkfd's LCM health says about the link adds up to what was sent (the
    vcan tx counter).

    health_t has, per link: requests (CAN: frames received), samples
    (delivered) and queue_drops (lost before the estimator: refused by its
    queue, or dropped by the kernel from a full socket queue, which the
    driver learns from SO_RXQ_OVFL).  One sample per frame here, so every
    frame sent is a sample, a counted drop or a counted bad frame, exactly."""
    f = run_scenario("burst", tmp_path, timeout=90)
    assert f["cangen_rc"] == 0, f["cangen_err"]
    assert f["sent"] == 80000, f
    # a burst: far beyond what the sensor's period gives a block (about 12
    # samples), so that the queue, the kernel's socket queue and the block
    # capacity all overflow.  cangen's pace inside UML depends on the
    # machine's load (7000-8000 frames/s quiet, 4800-5600 measured with
    # other test runs beside it); 2000 frames/s is still 200 a block.
    rate = f["sent"] / f["cangen_s"]
    assert rate > 2000, "only %.0f frames/s: not a burst" % rate
    d = f["delta"]
    assert d["bad_data"] == 0, d
    assert f["sent"] == d["samples"] + d["queue_drops"] + d["bad_data"], (f["sent"], d)
    assert d["requests"] <= f["sent"], d
    assert abs(f["B0_raw"] - 2.0) < 1e-4, f["B0_raw"]   # D007: 0x07D0 * 0.001
    assert f["fkfd_rc"] == 0


def test_error_frames_bus_off_reported(tmp_path):
    """Error frames sent with python-can: bus-off is counted and marks the
    link down in fkfd's health message, a controller restart brings it up."""
    f = run_scenario("busoff", tmp_path, timeout=60)
    before, off, back = f["before"], f["busoff"], f["restarted"]
    assert before["link_connected"] == 1, before
    assert off["exceptions"] == before["exceptions"] + 1, (before, off)
    assert off["link_connected"] == 0, off
    assert back["exceptions"] == off["exceptions"] + 1, (off, back)
    assert back["link_connected"] == 1, back
    assert "bus-off" in f["fkfd_log"], f["fkfd_log"]
    assert f["fkfd_rc"] == 0


def test_recorded_log_gives_expected_estimates(tmp_path):
    """tests/data/can/replay.log (candump -l of canplant.py, 20 s, 800
    frames) replayed with canplayer: fkfd's registers at the end equal
    expected.json within its tolerances.  Both were made once with
      tests/vcan/vcan-run -- build/venv/bin/python \
          tests/integration/can_scenario.py record OUTDIR
    (canplant.py on replay-plant.json, seed 11; expected.json from its
    truth and the last frames); replay.conf takes R2 from replay.dbc.

    Tolerances (expected.json, [value, tolerance]):
    - sensor.*.raw 1e-4: the last frame's value, decoded when the log was
      made; timing cannot change it, any decoding error does.
    - sensor.R1.bias 0.02 (true 0.15): R0 and R1 share a frame, so jitter
      moves both together and cancels in the bias; a 1 % scale error on a
      2 m level already moves it by 0.02, a byte order or sign error by
      metres.  Its sd after 400 rows is ~0.001.
    - sensor.R2.bias 0.15 degC (true -1.2, from the DBC): R2 and R3 come
      in two frames ~1 ms apart where temp moves < 0.002 degC; a 1 %
      scale error on 60 degC is 0.6.
    - state.level 0.05 m, state.temp 0.5 degC: the truth at the last
      frame; the sine moves 0.02 m and 0.13 degC per block, so a block of
      jitter stays inside, a wrong reference decoding does not."""
    f = run_scenario("replay", tmp_path, timeout=90)
    assert f["canplayer_rc"] == 0
    assert 18 < f["canplayer_s"] < 30, f["canplayer_s"]
    with open(os.path.join(DATA, "expected.json")) as fh:
        expected = json.load(fh)["values"]
    for k, (want, tol) in expected.items():
        assert abs(f["got"][k] - want) < tol, "%s: %r, expected %r +- %g" % (
            k, f["got"][k], want, tol)
    assert f["fkfd_rc"] == 0
