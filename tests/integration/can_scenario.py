"""can_scenario - one virtual-CAN scenario, run inside tests/vcan/vcan-run.

  tests/vcan/vcan-run [--fd] -- build/venv/bin/python tests/integration/can_scenario.py \
      SCENARIO OUTDIR

Runs where vcan0 exists (inside user-mode Linux or a private namespace),
with the real fkfd, the real plant simulator, tools/canplant.py
(python-can) and can-utils as the peers, pymodbus reading fkfd's
registers on 127.0.0.1 of that same kernel.  Writes OUTDIR/findings.json
(what was seen, not verdicts; test_can.py asserts on it) and exits 0
when the scenario ran to its end.  Every wait is bounded; every process
started is stopped.
"""

import json
import os
import re
import subprocess
import sys
import time
import traceback

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import plantrun as pr  # noqa: E402
from plantrun import fkfdrun  # noqa: E402

PY = sys.executable
CANPLANT = os.path.join(pr.ROOT, "tools", "canplant.py")
DATA = os.path.join(pr.ROOT, "tests", "data", "can")
CAN_LINK = '{ name = "bus0"; type = "can"; interface = "vcan0"; fd = %s; }'


def sh(cmd, timeout=10, check=True):
    r = subprocess.run(cmd, shell=isinstance(cmd, str), capture_output=True, text=True,
                       timeout=timeout)
    if check and r.returncode != 0:
        raise RuntimeError("%s: exit %d: %s" % (cmd, r.returncode, r.stderr.strip()))
    return r.stdout


def can_receivers(iface="vcan0"):
    """CAN_RAW filters registered on iface, in any of /proc/net/can/rcvlist_*
    (a receive-all socket is in rcvlist_all, one with id filters in _sff,
    _eff or _fil)."""
    n = 0
    for name in ("all", "fil", "inv", "sff", "eff"):
        try:
            text = open("/proc/net/can/rcvlist_" + name).read()
        except OSError:
            continue
        n += len(re.findall(r"^ +%s .* raw$" % re.escape(iface), text, re.M))
    return n


def tx_packets(iface="vcan0"):
    return int(open("/sys/class/net/%s/statistics/tx_packets" % iface).read())


class Scenario:
    def __init__(self, outdir):
        self.out = outdir
        self.stack = pr.Stack(outdir)
        self.f = {}

    def write(self, name, text):
        path = os.path.join(self.out, name)
        with open(path, "w") as f:
            f.write(text)
        return path

    def fkfd(self, conf, port, extra=(), blocks=1):
        return self.stack.serve_fkfd(conf, port, extra=extra, blocks=blocks, timeout=15)

    def canplant(self, plant_json, name="canplant", extra=()):
        p = self.stack.start(name, [PY, CANPLANT, "--plant", plant_json] + list(extra))
        p.wait_up(lambda: "ready" in p.text(), "canplant", 15)
        return p

    def close(self):
        self.stack.close()
        logs = {}
        for p in self.stack.procs:
            try:
                logs[os.path.basename(p.log_path)] = p.text()[-3000:]
            except OSError:
                pass
        self.f["logs"] = logs


# ---- a. decoding of known frames sent with cansend ----

DECODE_SENSORS = [
    """{ name = "S_I"; link = "bus0"; can_id = 0x123; extended = false; start_bit = 0; length = 16;
    byte_order = "intel"; signed = false; scale = 0.01; offset = 0.0; period = 0.1;
    sigma = 0.05; measures = { level = 1.0; }; reference = true; }""",
    """{ name = "S_M"; link = "bus0"; can_id = 0x123; extended = false; start_bit = 23; length = 16;
    byte_order = "motorola"; signed = true; scale = 0.01; offset = 0.0; period = 0.1;
    sigma = 0.05; measures = { level = -1.0; }; bias = 0.5; }""",
    """{ name = "S_X"; link = "bus0"; can_id = 0x1ABCDE01; extended = true; start_bit = 4;
    length = 12; byte_order = "intel"; signed = true; scale = 0.01; offset = 3.0; period = 0.1;
    sigma = 0.05; measures = { level = 1.0; }; bias = 0.5; }""",
    """{ name = "S_F"; link = "bus0"; can_id = 0x201; extended = false; start_bit = 320;
    length = 16; byte_order = "intel"; signed = false; scale = 0.001; offset = 0.0; period = 0.1;
    sigma = 0.05; measures = { level = 1.0; }; bias = 0.5; }""",
    """{ name = "S_MX"; link = "bus0"; can_id = 0x300; extended = false; start_bit = 8; length = 16;
    byte_order = "intel"; signed = false; scale = 0.01; offset = 0.0; period = 0.1;
    mux = { start_bit = 0; length = 8; byte_order = "intel"; value = 2; };
    sigma = 0.05; measures = { level = 1.0; }; bias = 0.5; }""",
]

# the frames, written by hand from the signal layouts above (checked
# against tools/canplant.py --encode when written):
#   S_I  2.00: raw 200 = 0x00C8, intel at bit 0          -> bytes 0-1 C8 00
#   S_M -2.01: raw -201 = 0xFF37, motorola MSB at bit 23  -> bytes 2-3 FF 37
#   S_X  2.02: raw (2.02 - 3.0) / 0.01 = -98 = 0xF9E (12 bits), intel at bit 4
#              -> byte 0 high nibble E, byte 1 F9
#   S_F  1.998: raw 1998 = 0x07CE, intel at bit 320 of a 48-byte FD frame -> bytes 40-41 CE 07
#   S_MX 1.99: raw 199 = 0x00C7 after multiplexor byte 2; the frame with
#              multiplexor 1 carries 655.35 and must be ignored
DECODE_FRAMES = [
    "123#C800FF3700000000",
    "1ABCDE01#E0F9",
    "201##1" + "00" * 40 + "CE07" + "00" * 6,
    "300#02C700",
    "300#01FFFF",
]
DECODE_EXPECT = {"S_I": 2.00, "S_M": -2.01, "S_X": 2.02, "S_F": 1.998, "S_MX": 1.99}


def scenario_decode(sc):
    (port,) = pr.free_ports(1)
    conf = sc.write("decode.conf", fkfdrun.config_text(
        [fkfdrun.STATE_LEVEL], [CAN_LINK % "true"], DECODE_SENSORS, port, window=None))
    daemon, reader = sc.fkfd(conf, port)
    pr.wait_for(lambda: can_receivers() >= 1, "fkfd's CAN socket on vcan0", 10)
    end = time.monotonic() + 3.0
    sent = 0
    while time.monotonic() < end:
        for fr in DECODE_FRAMES:
            sh(["cansend", "vcan0", fr])
            sent += 1
        time.sleep(0.1)
    v = reader.read_snapshot()
    reader.close()
    sc.f["sent"] = sent
    sc.f["raw"] = {n: v["sensor.%s.raw" % n] for n in DECODE_EXPECT}
    sc.f["status"] = {n: v["sensor.%s.status" % n] for n in DECODE_EXPECT}
    sc.f["expect"] = DECODE_EXPECT
    sc.f["fkfd_rc"] = daemon.stop()


# ---- b. mixed plant: Modbus (plantsim) and CAN (canplant) on the same states ----

# the Modbus part: the tank's references L0 and T0 (fkfdrun) and L1, on link a
MIXED_MODBUS = [fkfdrun.SENSOR_L0, """{ name = "L1"; link = "a"; address = 2; sigma = 0.01;
    measures = { level = 1.0; }; bias = 0.2; }""", fkfdrun.SENSOR_T0]
MIXED_SENSORS = MIXED_MODBUS + [
    """{ name = "C1"; link = "bus0"; can_id = 0x181; extended = false; start_bit = 0; length = 16;
    byte_order = "intel"; signed = false; scale = 0.001; offset = 0.0; period = 0.1;
    sigma = 0.01; measures = { level = 1.0; }; bias = 0.2; }""",
    """{ name = "C2"; link = "bus0"; can_id = 0x181; extended = false; start_bit = 23; length = 16;
    byte_order = "motorola"; signed = true; scale = 0.001; offset = 0.0; period = 0.1;
    sigma = 0.01; measures = { level = -1.0; }; bias = 0.2; }""",
    """{ name = "C3"; link = "bus0"; can_id = 0x18FF0A01; extended = true; start_bit = 0;
    length = 16; byte_order = "intel"; signed = true; scale = 0.01; offset = 0.0; period = 0.1;
    sigma = 0.2; measures = { temp = 1.0; }; bias = 5.0; }""",
]
MIXED_STATES = [fkfdrun.STATE_LEVEL, fkfdrun.STATE_TEMP]

# walk = 0: plantsim and canplant (on plantsim's clock, --t0-from) then
# serve the same states.  Slow states: a Modbus value is older than its
# sample time by up to a plant tick plus the poll (~15 ms here) while a CAN
# frame carries the kernel's receive time, so a slope s shows as a bias
# error of about s * 15 ms (0.3 m over 20 s gave 0.0015 m, 2 sd); these
# slopes keep it below 0.3 sd.
MIXED_PLANT = fkfdrun.plant_text(
    ['{ name = "level"; mean = 2.0; amplitude = 0.1; period = 40.0; walk = 0.0; }',
     '{ name = "temp"; mean = 60.0; amplitude = 1.0; period = 60.0; walk = 0.0; }'],
    ['{ name = "L1"; bias = 0.05; }'])

MIXED_CAN = {
    "states": {"level": {"mean": 2.0, "amplitude": 0.1, "period": 40.0, "walk": 0.0},
               "temp": {"mean": 60.0, "amplitude": 1.0, "period": 60.0, "walk": 0.0}},
    "sensors": [
        {"name": "C1", "can_id": 0x181, "dlc": 8, "start_bit": 0, "length": 16,
         "byte_order": "intel", "signed": False, "scale": 0.001, "period": 0.1,
         "measures": {"level": 1.0}, "bias": 0.08, "noise": 0.01},
        {"name": "C2", "can_id": 0x181, "dlc": 8, "start_bit": 23, "length": 16,
         "byte_order": "motorola", "signed": True, "scale": 0.001, "period": 0.1,
         "measures": {"level": -1.0}, "bias": -0.12, "noise": 0.01},
        {"name": "C3", "can_id": 0x18FF0A01, "extended": True, "start_bit": 0, "length": 16,
         "byte_order": "intel", "signed": True, "scale": 0.01, "period": 0.1,
         "measures": {"temp": 1.0}, "bias": 1.5, "noise": 0.2},
    ],
}

MIXED_BIASED = ("L1", "C1", "C2", "C3")


def scenario_mixed(sc, seconds=16.0):
    pa, ps = pr.free_ports(2)
    link = fkfdrun.tcp_link("a", pa)
    conf = sc.write("mixed.conf", fkfdrun.config_text(MIXED_STATES, [link, CAN_LINK % "false"],
                                                      MIXED_SENSORS, ps))
    plant = sc.write("mixed-plant.conf", MIXED_PLANT)
    can_json = sc.write("mixed-can.json", json.dumps(MIXED_CAN))
    # plantsim serves Modbus only: it gets the configuration without the CAN
    # link and sensors (same states, link and Modbus sensors)
    modbus_only = sc.write("mixed-modbus.conf",
                           fkfdrun.config_text(MIXED_STATES, [link], MIXED_MODBUS, ps))
    sim = sc.stack.serve_plant(modbus_only, plant, (pa,), timeout=15)
    pr.wait_for(lambda: os.path.exists(sim.truth) and os.path.getsize(sim.truth) > 40,
                "plantsim's truth", 10)
    can_truth = os.path.join(sc.out, "can-truth.csv")
    cp = sc.canplant(can_json, extra=["--seed", "3", "--truth", can_truth,
                                      "--t0-from", sim.truth])
    daemon, reader = sc.fkfd(conf, ps)
    end = time.monotonic() + seconds
    last = None
    while time.monotonic() < end:
        time.sleep(0.5)
        last = reader.read_snapshot()
    reader.close()
    truth = pr.read_truth(sim.truth)
    truth.update(pr.read_truth(can_truth))
    sc.f["block"] = last["block"]
    sc.f["bias"] = {s: last["sensor.%s.bias" % s] for s in MIXED_BIASED}
    sc.f["bias_sd"] = {s: last["sensor.%s.bias.sd" % s] for s in MIXED_BIASED}
    sc.f["true_bias"] = {s: truth["bias.%s" % s][-1][1] for s in MIXED_BIASED}
    sc.f["status"] = {s: last["sensor.%s.status" % s] for s in MIXED_BIASED + ("L0", "T0")}
    # the two simulators agree on the states (same clock, no random walk)
    import numpy as np
    mism = {}
    for st in ("level", "temp"):
        m = np.array(pr.read_truth(sim.truth)["state." + st])
        c = np.array(pr.read_truth(can_truth)["state." + st])
        c = c[(c[:, 0] > m[0, 0]) & (c[:, 0] < m[-1, 0])]
        mism[st] = float(np.max(np.abs(np.interp(c[:, 0], m[:, 0], m[:, 1]) - c[:, 1])))
    sc.f["state_mismatch"] = mism
    sc.f["fkfd_rc"] = daemon.stop()
    sc.f["canplant_rc"] = cp.stop()


# ---- b2. a ramp, Modbus replies delayed: the time stamps (issue 11, point 5) ----

# The level rises at RAMP_RATE; plantsim's link a has a transport delay of
# RAMP_DELAY (--path-delay: the device reads its registers half-way, the
# reply takes the other half).  fkfd stamps a Modbus sample at the middle
# of its exchange, the CAN driver at the kernel's receive time.  The
# relative bias L1 - C1 must come out right within 3 sd; a stamp at the
# reply's arrival is RAMP_DELAY / 2 late, rate x that of bias.  A second
# fkfd, on the same plant, runs with latency = -RAMP_DELAY / 2, which
# puts its stamps back at the reply's arrival: the bias it shows is what
# the old stamping gave.  grace covers half an exchange (a sample is
# stamped that long before it arrives).
#
# A sample is a row of its block, wherever in the block it was taken: a
# sensor read at a fixed phase of the block would carry rate x that phase
# as a bias of its own, stamps right or not.  So the poll period (0.23 s)
# and the CAN period (0.093 s) are not multiples of the block (0.1 s):
# every phase comes in turn, and only the stamps' error is left.
# plantsim serves the last 10 ms tick, on average 5 ms before it is read:
# that is a device sampling before the middle, which latency = 0.005 says
# (the key's own use).  The level's process noise is large, so that the
# ramp is followed block by block and not filtered (a lagging state
# leaks into the biases, README).
RAMP_RATE = 0.2      # m/s
RAMP_DELAY = 0.1     # s, request and reply together
RAMP_TICK_AGE = 0.005
RAMP_SECONDS = 16.0
RAMP_STATE = ('{ name = "level"; unit = "m"; initial = 2.0; initial_sigma = 1.0; '
              'process_noise = 2.0; }')
RAMP_MODBUS = [fkfdrun.SENSOR_L0, """{ name = "L1"; link = "a"; address = 2; sigma = 0.01;
    measures = { level = 1.0; }; bias = 0.2; }"""]
RAMP_SENSORS = RAMP_MODBUS + [
    """{ name = "C1"; link = "bus0"; can_id = 0x181; extended = false; start_bit = 0; length = 16;
    byte_order = "intel"; signed = false; scale = 0.001; offset = 0.0; period = 0.1;
    sigma = 0.01; measures = { level = 1.0; }; bias = 0.2; }"""]
RAMP_PLANT = fkfdrun.plant_text(
    ['{ name = "level"; mean = 2.0; rate = %r; walk = 0.0; }' % RAMP_RATE],
    ['{ name = "L1"; bias = 0.05; }'])
RAMP_CAN = {
    "states": {"level": {"mean": 2.0, "rate": RAMP_RATE, "walk": 0.0}},
    "sensors": [
        {"name": "C1", "can_id": 0x181, "dlc": 8, "start_bit": 0, "length": 16,
         "byte_order": "intel", "signed": False, "scale": 0.001, "period": 0.093,
         "measures": {"level": 1.0}, "bias": 0.08, "noise": 0.01}],
}


def ramp_link(port, latency):
    return ('{ name = "a"; type = "tcp"; port = %d; poll_period = 0.23; timeout = 0.5;\n'
            '     reconnect_max = 0.5; latency = %r; }' % (port, latency))


def ramp_run(sc, name, conf, port, seconds):
    """One fkfd on conf for `seconds`: its last block's biases."""
    daemon = sc.stack.start(name, [pr.need(sc.stack.fkfd_bin), "-c", conf])
    daemon.wait_up(lambda: pr.port_open(port), name, 15)
    reader = fkfdrun.reader_for(sc.stack.fkfd_bin, conf, port)
    fkfdrun.wait_blocks(reader, 1)
    end = time.monotonic() + seconds
    last = None
    while time.monotonic() < end:
        time.sleep(0.5)
        last = reader.read_snapshot()
    reader.close()
    r = {"block": last["block"], "rc": daemon.stop()}
    for s in ("L1", "C1"):
        r[s] = (last["sensor.%s.bias" % s], last["sensor.%s.bias.sd" % s])
    r["status"] = {s: last["sensor.%s.status" % s] for s in ("L0", "L1", "C1")}
    r["late"] = last["samples.late"]
    return r


def scenario_ramp(sc):
    pa, ps, pr2 = pr.free_ports(3)
    more = ["grace = 0.09;"]
    confs = {}
    for name, latency, port in (("mid", RAMP_TICK_AGE, ps),
                                ("reply", RAMP_TICK_AGE - RAMP_DELAY / 2, pr2)):
        confs[name] = sc.write("ramp-%s.conf" % name, fkfdrun.config_text(
            [RAMP_STATE], [ramp_link(pa, latency), CAN_LINK % "false"], RAMP_SENSORS,
            port, more=more))
    plant = sc.write("ramp-plant.conf", RAMP_PLANT)
    can_json = sc.write("ramp-can.json", json.dumps(RAMP_CAN))
    modbus_only = sc.write("ramp-modbus.conf", fkfdrun.config_text(
        [RAMP_STATE], [ramp_link(pa, 0.0)], RAMP_MODBUS, ps, more=more))
    sim = sc.stack.serve_plant(modbus_only, plant, (pa,), timeout=15,
                               extra=["--path-delay", "a=%r" % RAMP_DELAY])
    pr.wait_for(lambda: os.path.exists(sim.truth) and os.path.getsize(sim.truth) > 40,
                "plantsim's truth", 10)
    can_truth = os.path.join(sc.out, "can-truth.csv")
    cp = sc.canplant(can_json, extra=["--seed", "3", "--truth", can_truth,
                                      "--t0-from", sim.truth])
    sc.f["rate"], sc.f["delay"] = RAMP_RATE, RAMP_DELAY
    # one after the other: plantsim's link answers one request at a time
    for name in ("mid", "reply"):
        sc.f[name] = ramp_run(sc, "fkfd-" + name, confs[name],
                              ps if name == "mid" else pr2, RAMP_SECONDS)
    sc.f["canplant_rc"] = cp.stop()
    truth = pr.read_truth(sim.truth)
    truth.update(pr.read_truth(can_truth))
    sc.f["true_bias"] = {s: truth["bias.%s" % s][-1][1] for s in ("L1", "C1")}
    # how far the simulators' states differ at the same CLOCK_MONOTONIC (the
    # truth files' mono column): a clock offset between them looks like a
    # bias of C1 as well (rate x offset)
    import csv
    import numpy as np

    def mono_rows(path):
        with open(path) as f:
            return np.array([(float(r["mono"]), float(r["value"])) for r in csv.DictReader(f)
                             if r["name"] == "state.level"])
    m, c = mono_rows(sim.truth), mono_rows(can_truth)
    c = c[(c[:, 0] > m[0, 0]) & (c[:, 0] < m[-1, 0])]
    sc.f["state_offset"] = float(np.mean(c[:, 1] - np.interp(c[:, 0], m[:, 0], m[:, 1])))


# ---- c. interface down/up and deleted/re-created ----

IFACE_SENSORS = [
    """{ name = "C0"; link = "bus0"; can_id = 0x101; start_bit = 0; length = 16;
    byte_order = "intel"; signed = false; scale = 0.001; period = 0.1; sigma = 0.01;
    measures = { level = 1.0; }; reference = true; }""",
    """{ name = "C1"; link = "bus0"; can_id = 0x102; start_bit = 0; length = 16;
    byte_order = "intel"; signed = false; scale = 0.001; period = 0.1; sigma = 0.01;
    measures = { level = 1.0; }; bias = 0.2; }""",
]

IFACE_CAN = {
    "states": {"level": {"mean": 2.0, "amplitude": 0.2, "period": 20.0}},
    "sensors": [
        {"name": "C0", "can_id": 0x101, "start_bit": 0, "length": 16, "scale": 0.001,
         "period": 0.1, "measures": {"level": 1.0}, "noise": 0.01},
        {"name": "C1", "can_id": 0x102, "start_bit": 0, "length": 16, "scale": 0.001,
         "period": 0.1, "measures": {"level": 1.0}, "bias": 0.05, "noise": 0.01},
    ],
}

# (start s, action) from the first block; each phase is 3 s long
IFACE_STEPS = [
    (3.0, "down", "ip link set vcan0 down"),
    (6.0, "up", "ip link set vcan0 up"),
    (9.0, "del", "ip link del vcan0"),
    (12.0, "add", "ip link add dev vcan0 type vcan && ip link set up vcan0"),
]
IFACE_END = 16.0


def scenario_iface(sc):
    (port,) = pr.free_ports(1)
    conf = sc.write("iface.conf", fkfdrun.config_text(
        [fkfdrun.STATE_LEVEL], [CAN_LINK % "false"], IFACE_SENSORS, port, window=None))
    can_json = sc.write("iface-can.json", json.dumps(IFACE_CAN))
    cp = sc.canplant(can_json)
    daemon, reader = sc.fkfd(conf, port)
    t0 = time.monotonic()
    seen = []   # [t, block, status C0, status C1, rows C0]
    steps = list(IFACE_STEPS)
    done = []
    while time.monotonic() - t0 < IFACE_END:
        t = time.monotonic() - t0
        if steps and t >= steps[0][0]:
            _, name, cmd = steps.pop(0)
            sh(cmd)
            done.append([round(t, 2), name])
        try:
            v = reader.read_snapshot()
            seen.append([round(t, 3), v["block"], v["sensor.C0.status"],
                         v["sensor.C1.status"], v["sensor.C0.rows"]])
        except IOError as e:
            seen.append([round(t, 3), None, None, None, str(e)])
        time.sleep(0.2)
    reader.close()
    sc.f["steps"] = done
    sc.f["seen"] = seen
    sc.f["fkfd_alive"] = daemon.alive()
    sc.f["fkfd_rc"] = daemon.stop()
    sc.f["canplant_rc"] = cp.stop()


# ---- d. burst: cangen at ~8000 frames/s for 10 s ----

def burst_conf(port):
    """B0, a frame every millisecond; LCM on, for HealthListener."""
    return fkfdrun.config_text(
        ['{ name = "level"; unit = "m"; initial = 2.0; initial_sigma = 100.0; '
         'process_noise = 1000.0; }'],
        [CAN_LINK % "false"],
        ["""{ name = "B0"; link = "bus0"; can_id = 0x123; start_bit = 0; length = 16;
    byte_order = "intel"; signed = false; scale = 0.001; period = 0.001; sigma = 100.0;
    measures = { level = 1.0; }; reference = true; }"""],
        port, window=None,
        more=['lcm = { enabled = true; url = "udpm://239.255.76.67:7667?ttl=0"; };'])


BURST_CMD = ["cangen", "vcan0", "-g", "0.8", "-c", "8", "-p", "100", "-I", "123", "-L", "8",
             "-D", "D007000000000000", "-n", "80000"]   # bursts of 8: ~8000 frames/s in UML


class HealthListener:
    """The last health_t fkfd published on LCM (loopback of this kernel),
    decoded with lcm-gen's Python from lcm/fkf.lcm."""

    def __init__(self, outdir):
        import threading
        import lcm
        import lcmrun
        sh("ip link set lo multicast on && (ip route add 224.0.0.0/4 dev lo || true)")
        self.health_t = lcmrun.generate_types(os.path.join(outdir, "lcmtypes"))["health_t"]
        self.lc = lcm.LCM(lcmrun.URL)
        self.last = None
        self.count = 0
        self.lc.subscribe("FKF_HEALTH", self._on)
        self.stop = False
        self.thread = threading.Thread(target=self._loop, daemon=True)
        self.thread.start()

    def _on(self, channel, data):
        self.last = self.health_t.decode(data)
        self.count += 1

    def _loop(self):
        while not self.stop:
            self.lc.handle_timeout(100)

    def link(self, name):
        """{counter: value} of one link in the last message."""
        h = self.last
        i = list(h.link_name).index(name)
        return {k: int(getattr(h, k)[i]) for k in ("samples", "queue_drops", "bad_data",
                                                   "requests", "responses", "timeouts",
                                                   "exceptions", "reconnects",
                                                   "skipped_polls", "link_connected")} | {
            "block": int(h.block), "late_samples": int(h.late_samples),
            "overflow_samples": int(h.overflow_samples)}

    def wait_blocks(self, n, timeout=5.0):
        c = self.count
        pr.wait_for(lambda: self.count >= c + n, "%d health messages" % n, timeout)

    def close(self):
        self.stop = True
        self.thread.join(timeout=2)


def burst_fkfd(sc, name):
    """fkfd on burst_conf, once its CAN socket is open, and a HealthListener:
    (health, daemon, reader)."""
    (port,) = pr.free_ports(1)
    conf = sc.write(name + ".conf", burst_conf(port))
    health = HealthListener(sc.out)
    daemon, reader = sc.fkfd(conf, port)
    pr.wait_for(lambda: can_receivers() >= 1, "fkfd's CAN socket on vcan0", 10)
    return health, daemon, reader


def scenario_burst(sc):
    health, daemon, reader = burst_fkfd(sc, "burst")
    health.wait_blocks(3)
    before = health.link("bus0")
    tx0 = tx_packets()
    t = time.monotonic()
    r = subprocess.run(BURST_CMD, capture_output=True, text=True, timeout=60)
    sc.f["cangen_rc"] = r.returncode
    sc.f["cangen_err"] = r.stderr[-500:]
    sc.f["cangen_s"] = time.monotonic() - t
    sc.f["sent"] = tx_packets() - tx0
    # the last frames may still be in the socket, the driver's queue or an
    # open block (a loaded machine: seconds): wait until every frame is
    # accounted for, or the counters have stopped moving for 2 s
    counted = lambda l: l["samples"] + l["queue_drops"] + l["bad_data"]
    still, last, t_end = 0, None, time.monotonic() + 20
    while time.monotonic() < t_end:
        health.wait_blocks(2)
        now = counted(health.link("bus0")) - counted(before)
        if now >= sc.f["sent"]:
            break
        still = still + 1 if now == last else 0
        last = now
        if still >= 10:   # about 2 s of blocks without a change
            break
    health.wait_blocks(1)
    after = health.link("bus0")
    health.close()
    sc.f["health_before"] = before
    sc.f["health_after"] = after
    sc.f["delta"] = {k: after[k] - before[k] for k in after}
    v = reader.read_snapshot()
    reader.close()
    sc.f["B0_raw"] = v["sensor.B0.raw"]
    sc.f["fkfd_rc"] = daemon.stop()
    sc.f["fkfd_log"] = daemon.text()[-3000:]


# ---- error frames: bus-off and restart, sent by python-can ----

CAN_ERR_BUSOFF, CAN_ERR_RESTARTED = 0x40, 0x100


def scenario_busoff(sc):
    import can
    health, daemon, reader = burst_fkfd(sc, "busoff")
    bus = can.interface.Bus(channel="vcan0", interface="socketcan")
    data = bytes.fromhex("D007000000000000")
    for _ in range(5):
        bus.send(can.Message(arbitration_id=0x123, data=data, is_extended_id=False))
    health.wait_blocks(3)
    sc.f["before"] = health.link("bus0")
    bus.send(can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True, dlc=8,
                         data=bytes(8), is_extended_id=False))
    health.wait_blocks(3)
    sc.f["busoff"] = health.link("bus0")
    bus.send(can.Message(arbitration_id=CAN_ERR_RESTARTED, is_error_frame=True, dlc=8,
                         data=bytes(8), is_extended_id=False))
    health.wait_blocks(3)
    sc.f["restarted"] = health.link("bus0")
    bus.shutdown()
    health.close()
    reader.close()
    sc.f["fkfd_rc"] = daemon.stop()
    sc.f["fkfd_log"] = daemon.text()[-3000:]


# ---- e. recorded candump log replayed with canplayer ----

def scenario_replay(sc):
    (port,) = pr.free_ports(1)
    with open(os.path.join(DATA, "replay.conf")) as f:
        conf = sc.write("replay.conf", f.read().replace("@PORT@", str(port)))
    with open(os.path.join(DATA, "replay.dbc")) as f:
        sc.write("replay.dbc", f.read())      # dbc = "replay.dbc": next to the config
    with open(os.path.join(DATA, "expected.json")) as f:
        expected = json.load(f)
    daemon, reader = sc.fkfd(conf, port)
    pr.wait_for(lambda: can_receivers() >= 1, "fkfd's CAN socket on vcan0", 10)
    t = time.monotonic()
    r = subprocess.run(["canplayer", "-I", os.path.join(DATA, "replay.log"), "vcan0=vcan0"],
                       capture_output=True, text=True, timeout=60)
    sc.f["canplayer_rc"] = r.returncode
    sc.f["canplayer_s"] = time.monotonic() - t
    time.sleep(0.3)
    v = reader.read_snapshot()
    reader.close()
    sc.f["expected"] = expected
    sc.f["got"] = {k: v[k] for k in expected["values"]}
    sc.f["fkfd_rc"] = daemon.stop()


# ---- canplant itself against candump (needs no driver) ----

FRAMES_CAN = {
    "states": {"level": {"mean": 2.0}},
    "sensors": [
        {"name": "A", "can_id": 0x123, "dlc": 8, "start_bit": 0, "length": 16,
         "byte_order": "intel", "scale": 0.01, "period": 0.1, "measures": {"level": 1.0}},
        {"name": "B", "can_id": 0x123, "dlc": 8, "start_bit": 23, "length": 16,
         "byte_order": "motorola", "signed": True, "scale": 0.01, "period": 0.1,
         "measures": {"level": -1.0}, "bias": -0.01},
        {"name": "C", "can_id": 0x1ABCDE01, "extended": True, "start_bit": 4, "length": 12,
         "byte_order": "intel", "signed": True, "scale": 0.01, "offset": 3.0, "period": 0.2,
         "measures": {"level": 1.0}, "bias": 0.02},
        {"name": "D", "can_id": 0x201, "fd": True, "start_bit": 320, "length": 16,
         "scale": 0.001, "period": 0.1, "measures": {"level": 1.0}, "bias": -0.002},
        {"name": "E", "can_id": 0x300, "start_bit": 8, "length": 16, "scale": 0.01,
         "mux": {"start_bit": 0, "length": 8, "value": 2}, "period": 0.1,
         "measures": {"level": 1.0}, "bias": -0.01},
    ],
}


def scenario_canplant_frames(sc):
    can_json = sc.write("frames.json", json.dumps(FRAMES_CAN))
    truth = os.path.join(sc.out, "truth.csv")
    dump = sc.stack.start("candump", ["candump", "-L", "vcan0"])
    pr.wait_for(lambda: can_receivers() >= 1, "candump", 10)
    cp = sc.canplant(can_json, extra=["--duration", "2.0", "--truth", truth,
                                      "--stats", os.path.join(sc.out, "stats.json")])
    cp.p.wait(timeout=20)
    time.sleep(0.2)
    sc.f["canplant_rc"] = cp.stop()
    dump.stop()
    lines = [ln.split()[-1] for ln in dump.text().splitlines() if ln.startswith("(")]
    counts = {}
    for ln in lines:
        counts[ln] = counts.get(ln, 0) + 1
    sc.f["frames"] = counts
    with open(os.path.join(sc.out, "stats.json")) as f:
        sc.f["stats"] = json.load(f)
    names = {}
    for row in open(truth).read().splitlines()[1:]:
        names[row.split(",")[2]] = float(row.split(",")[3])
    sc.f["truth_last"] = names


def scenario_record(sc, seconds=20.0):
    """Make tests/data/can/replay.log (run once; see test_can.py): canplant
    on replay-plant.json recorded with candump -l; expected.json from its
    truth and the last frames (decoded with canplant's own packing)."""
    sys.path.insert(0, os.path.join(pr.ROOT, "tools"))
    import canplant
    dump = subprocess.Popen(["candump", "-l", "vcan0"], cwd=sc.out, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    pr.wait_for(lambda: can_receivers() >= 1, "candump", 10)
    truth = os.path.join(sc.out, "truth.csv")
    cp = sc.canplant(os.path.join(DATA, "replay-plant.json"),
                     extra=["--duration", str(seconds), "--seed", "11", "--truth", truth])
    cp.p.wait(timeout=seconds + 20)
    time.sleep(0.3)
    dump.terminate()
    dump.wait(timeout=10)
    logs = [n for n in os.listdir(sc.out) if n.startswith("candump-") and n.endswith(".log")]
    assert len(logs) == 1, logs
    os.rename(os.path.join(sc.out, logs[0]), os.path.join(sc.out, "replay.log"))
    with open(os.path.join(DATA, "replay-plant.json")) as f:
        plant = json.load(f)
    last = {}
    for ln in open(os.path.join(sc.out, "replay.log")):
        ident, data = ln.split()[2].split("#")
        last[int(ident, 16)] = bytes.fromhex(data)
    t = pr.read_truth(truth)
    values = {}
    for s in plant["sensors"]:
        raw = canplant.get(last[s["can_id"]], s["start_bit"], s["length"], s["byte_order"],
                           s.get("signed", False))
        values["sensor.%s.raw" % s["name"]] = [canplant.from_raw(raw, s), 1e-4]
    values["sensor.R1.bias"] = [t["bias.R1"][-1][1], 0.02]
    values["sensor.R2.bias"] = [t["bias.R2"][-1][1], 0.15]
    values["state.level"] = [t["state.level"][-1][1], 0.05]
    values["state.temp"] = [t["state.temp"][-1][1], 0.5]
    sc.f["expected"] = {"values": values, "frames": sum(1 for _ in open(
        os.path.join(sc.out, "replay.log")))}
    with open(os.path.join(sc.out, "expected.json"), "w") as f:
        json.dump(sc.f["expected"], f, indent=1, sort_keys=True)


SCENARIOS = {
    "canplant_frames": scenario_canplant_frames,
    "decode": scenario_decode,
    "mixed": scenario_mixed,
    "ramp": scenario_ramp,
    "iface": scenario_iface,
    "burst": scenario_burst,
    "busoff": scenario_busoff,
    "replay": scenario_replay,
    "record": scenario_record,
}


def main():
    name, outdir = sys.argv[1], sys.argv[2]
    os.makedirs(outdir, exist_ok=True)
    sc = Scenario(outdir)
    rc = 0
    try:
        SCENARIOS[name](sc)
    except Exception:
        sc.f["error"] = traceback.format_exc()
        rc = 1
    finally:
        sc.close()
        with open(os.path.join(outdir, "findings.json"), "w") as f:
            json.dump(sc.f, f, indent=1)
    return rc


if __name__ == "__main__":
    sys.exit(main())
