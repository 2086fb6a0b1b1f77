"""The real fkfd on the real plant simulator, read with pymodbus.

Shown here: live registers equal the replay of the recorded samples, block
by block; biases converge to the simulator's truth within their reported
3 sigma; a device that dies affects only its own sensors and comes back by
itself; a Modbus RTU sensor over a socat pty pair; configuration errors
stop fkfd with FILE:LINE: KEY: reason and a non-zero exit.  Loopback only.
"""

import csv
import os
import re
import struct
import subprocess
import time

import pytest

import plantrun as pr
from plantrun import fkfdrun

STALE = 1
OUT_OF_RANGE = 8

# the tank (fkfdrun.TANK_*), and an RTU sensor through a socat pty pair
RTU_LINK = ('{ name = "r"; type = "rtu"; device = "%s"; baud = 19200; unit_id = 7;\n'
            '    poll_period = 0.2; timeout = 0.15; reconnect_max = 0.5; }')
RTU_SENSOR = ('{ name = "L3"; link = "r"; function = 3; address = 5; type = "uint32";\n'
              '    word_order = "CDAB"; scale = 0.0001; sigma = 0.01;\n'
              '    measures = { level = 1.0; }; bias = 0.2; }')
RTU_PLANT_SENSOR = '{ name = "L3"; bias = 0.03; }'

BIASED = ("L1", "L2", "T1")


def write_plant(tmp_path, outage="", rtu=None, failure=""):
    pa, pb, ps = pr.free_ports(3)
    conf = tmp_path / "plant.conf"
    conf.write_text(fkfdrun.tank_config(pa, pb, ps, links=[RTU_LINK % rtu] if rtu else [],
                                        sensors=[RTU_SENSOR] if rtu else []))
    plant = tmp_path / "truth.conf"
    plant.write_text(fkfdrun.tank_plant({"L2": failure},
                                        sensors=[RTU_PLANT_SENSOR] if rtu else [],
                                        links=[fkfdrun.with_keys('{ name = "b"; }', outage)]))
    return str(conf), str(plant), (pa, pb, ps)


def f32(x):
    return struct.unpack("<f", struct.pack("<f", x))[0]


def read_csv(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def start(stack, tmp_path, conf, plant, ports, record=None, extra_plant=()):
    sim = stack.serve_plant(conf, plant, ports[:2], extra=extra_plant)
    daemon, reader = stack.serve_fkfd(conf, ports[2], record=record)
    return sim, daemon, reader


def test_live_equals_replay_and_biases_converge(stack, tmp_path):
    conf, plant, ports = write_plant(tmp_path)
    record = str(tmp_path / "samples.csv")
    sim, daemon, reader = start(stack, tmp_path, conf, plant, ports, record=record)
    snaps = []
    end = time.monotonic() + 14
    while time.monotonic() < end:
        snaps.append(reader.read_snapshot())
        time.sleep(0.4)
    reader.close()
    assert daemon.stop() == 0, "fkfd did not exit cleanly on SIGTERM:\n" + daemon.text()

    # the replay of the record gives the registers' values, block by block
    out = str(tmp_path / "replay.csv")
    rc = subprocess.run([pr.FKFD, "-c", conf, "--replay", record, "--output", out],
                        capture_output=True, text=True)
    assert rc.returncode == 0, rc.stderr
    # the replay's `block` is the block index k; the live header's is the
    # blocks estimated, k + 1 in a run that started at block 0
    rows = {int(r["block"]) + 1: r for r in read_csv(out)}
    compared = 0
    for v in snaps:
        row = rows.get(v["block"])
        assert row is not None, "block %d of the live run is not in the replay" % v["block"]
        for st in ("level", "temp"):
            assert v["state.%s" % st] == f32(float(row[st])), (v["block"], st)
            assert v["state.%s.sd" % st] == f32(float(row[st + ".sd"])), (v["block"], st)
        for s in ("L0", "L1", "L2", "T0", "T1"):
            for reg, col in (("corrected", "corrected"), ("corrected.sd", "corrected.sd"),
                             ("bias", "bias"), ("bias.sd", "bias.sd"), ("w", "w"),
                             ("reconciled", "reconciled"), ("reconciled.sd", "reconciled.sd")):
                assert v["sensor.%s.%s" % (s, reg)] == f32(float(row["%s.%s" % (s, col)])), \
                    (v["block"], s, reg, v["sensor.%s.%s" % (s, reg)], row["%s.%s" % (s, col)])
            assert v["sensor.%s.status" % s] == int(row["%s.status" % s]), (v["block"], s)
        compared += 1
    assert compared >= 20

    # biases converged to the truth within their reported 3 sigma
    truth = pr.read_truth(sim.truth)
    last = snaps[-1]
    for s in BIASED:
        true_bias = truth["bias.%s" % s][-1][1]
        est, sd = last["sensor.%s.bias" % s], last["sensor.%s.bias.sd" % s]
        assert abs(est - true_bias) < 3 * sd, "%s: bias %g +- %g, true %g" % (s, est, sd,
                                                                          true_bias)
        assert sd < 0.1 * {"L1": 0.2, "L2": 0.2, "T1": 5.0}[s], "%s: sd %g not shrunk" % (s, sd)


def test_device_dies_and_comes_back(stack, tmp_path):
    """Link b stops answering from 3 s to 7 s after the simulator starts:
    its sensors go stale, the others and the block timing carry on, and
    fkfd reconnects by itself.  Meanwhile sensor L2 reads NaN (served as
    the int16 maximum, 32.767 m, outside its range): counted and flagged
    out of range, never a row."""
    conf, plant, ports = write_plant(
        tmp_path, outage="outage = { start = 3.0; duration = 4.0; };",
        failure='failure = { start = 3.0; duration = 4.0; mode = "nan"; };')
    sim, daemon, reader = start(stack, tmp_path, conf, plant, ports)
    t_start = time.monotonic()
    seen = []  # (time since start, snapshot)
    while time.monotonic() - t_start < 11.5:
        seen.append((time.monotonic() - t_start, reader.read_snapshot()))
        time.sleep(0.2)
    reader.close()
    status = lambda v, s: v["sensor.%s.status" % s]  # noqa: E731
    during = [v for t, v in seen if 5.0 < t < 6.5]
    after = [v for t, v in seen if t > 10.0]
    assert during and after
    for v in during:
        for s in ("L1", "T1"):
            assert status(v, s) & STALE, "%s not stale during the outage" % s
        for s in ("L0", "T0"):
            assert not status(v, s) & STALE, "%s stale while only link b is out" % s
            assert not status(v, s) & OUT_OF_RANGE, s
        assert status(v, "L2") & OUT_OF_RANGE, "L2 not flagged out of range"
        assert v["sensor.L2.rows"] == 0, "an out-of-range value became a row"
    for v in after:
        for s in ("L0", "L1", "L2", "T0", "T1"):
            assert not status(v, s) & STALE, "%s still stale after the outage" % s
            assert not status(v, s) & OUT_OF_RANGE, "%s out of range after the failure" % s
    # the estimator kept its timing through the outage: ~10 blocks per second
    (t1, v1), (t2, v2) = seen[0], seen[-1]
    rate = (v2["block"] - v1["block"]) / (t2 - t1)
    assert 8.5 < rate < 11.5, "blocks per second %g" % rate
    gaps = [b["block"] - a["block"] for (_, a), (_, b) in zip(seen, seen[1:])]
    assert max(gaps) <= 6, "the block counter stalled: %s" % gaps
    assert daemon.stop() == 0


def test_rtu_sensor_through_a_pty_pair(stack, tmp_path):
    fkfd_end, plant_end = str(tmp_path / "rtu-fkfd"), str(tmp_path / "rtu-plant")
    stack.start("socat", ["socat", "pty,raw,echo=0,link=" + fkfd_end,
                          "pty,raw,echo=0,link=" + plant_end])
    pr.wait_for(lambda: os.path.exists(fkfd_end) and os.path.exists(plant_end), "socat")
    conf, plant, ports = write_plant(tmp_path, rtu=fkfd_end)
    sim, daemon, reader = start(stack, tmp_path, conf, plant, ports,
                                extra_plant=["--rtu-device", "r=" + plant_end])
    pr.wait_blocks(reader, 80)
    v = reader.read_snapshot()
    reader.close()
    assert not v["sensor.L3.status"] & STALE, "the RTU sensor is stale"
    truth = pr.read_truth(sim.truth)
    level = truth["state.level"][-1][1]
    assert abs(v["sensor.L3.raw"] - (level + 0.03)) < 0.1, (v["sensor.L3.raw"], level)
    assert abs(v["sensor.L3.bias"] - 0.03) < 3 * v["sensor.L3.bias.sd"]
    assert daemon.stop() == 0


def test_check_and_register_map(tmp_path):
    out = subprocess.run([pr.need(pr.FKFD), "-c", "conf/demo.conf", "--check"], cwd=pr.ROOT,
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "valid" in out.stdout and "total" in out.stdout and "memory" in out.stdout
    m = subprocess.run([pr.FKFD, "-c", "conf/demo.conf", "--register-map"], cwd=pr.ROOT,
                       capture_output=True, text=True, check=True).stdout.splitlines()
    assert m[0] == "address,registers,type,name,unit,description"
    rows = list(csv.reader(m[1:]))
    addr = 0
    for r in rows:  # contiguous, in address order
        assert int(r[0]) == addr, r
        addr += int(r[1])
    assert rows[0][3] == "magic" and rows[-1][3] == "trailer.block"


ERRORS = [
    # (change to a valid config, expected "KEY: reason" fragment)
    ("block_period = 0.1;", "block_period = -1.0;", "block_period: "),
    ("sigma = 0.005;", "sigma = -0.005;", "sensors.L0.sigma: "),
    ('link = "b";', 'link = "nope";', 'sensors.L1.link: '),
    ("measures = { level = 1.0; }; bias = 0.2; range", "measures = { levl = 1.0; }; bias = 0.2; range",
     'sensors.L2.measures.levl: unknown state "levl"'),
    ('name = "L2";', 'name = "L1";', "sensors.L1.name: duplicate"),
    ("address = 10; sigma = 0.1;", "address = 1; sigma = 0.1;", "overlap"),
    ("calibration = { window = 600; };", "calibration = { window = 600; colour = 1; };",
     "calibration.colour: unknown key"),
    ("poll_period = 0.1; timeout = 0.05;\n     reconnect_max = 0.5; },\n  { name = \"b\"",
     "poll_period = \"fast\"; timeout = 0.05;\n     reconnect_max = 0.5; },\n  { name = \"b\"",
     "links.a.poll_period: "),
    ("reference = true; },\n  { name = \"L1\"", "reference = true; bias = 1.0; },\n  { name = \"L1\"",
     "sensors.L0."),
    (re.compile(r"modbus_server = \{ port = \d+;"), "modbus_server = { port = 70000;",
     "modbus_server.port: "),
]


@pytest.mark.parametrize("good,bad,fragment", ERRORS, ids=[e[2] for e in ERRORS])
def test_config_error_names_file_line_key(tmp_path, good, bad, fragment):
    conf, _, _ = write_plant(tmp_path)
    text = open(conf).read()
    if isinstance(good, str):
        good = re.compile(re.escape(good))
    assert good.search(text), "test bug: %r not in the template" % good.pattern
    broken = good.sub(bad.replace("\\", "\\\\"), text, count=1)
    path = tmp_path / "broken.conf"
    path.write_text(broken)
    for mode in (["--check"], []):
        r = subprocess.run([pr.need(pr.FKFD), "-c", str(path)] + mode, capture_output=True,
                           text=True, timeout=10)
        assert r.returncode == 1, (mode, r.returncode, r.stderr)
        msg = r.stderr.strip().splitlines()[-1]
        assert msg.startswith(str(path) + ":"), msg
        line = msg[len(str(path)) + 1:].split(":", 1)[0]
        assert line.isdigit() and int(line) >= 1, msg
        assert fragment in msg, msg
