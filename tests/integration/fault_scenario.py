"""fault_scenario - the fault runs of test_faults.py: the real fkfd on the
real plant simulator (tools/plantsim, faults injected with --fault), its
registers read with pymodbus while it runs, its LCM messages written to
an LCM log (file:// URL: no network at all) and decoded afterwards with
lcm-gen's Python of lcm/fkf.lcm, its stderr (the journal under systemd)
kept.  What was seen goes into a findings dict; the test asserts on it.

On the host (called from test_faults.py):  modbus_run(outdir), overload_run(outdir)
Inside user-mode Linux (tests/vcan/vcan-run --mode uml, which the test starts):

  tests/vcan/vcan-run --mode uml -- build/venv/bin/python \\
      tests/integration/fault_scenario.py uml OUTDIR

runs the CAN bus-off and the wall-clock steps (date -s, which only this
kernel's clock sees; it refuses to run outside UML) and writes
OUTDIR/findings.json.

Time: everything is on the plant's clock, seconds since plantsim's first
tick (its truth file's `mono` column minus the first row's).  fkfd's
block k ends at t0 + (k+1) T on CLOCK_MONOTONIC; t0 is found from the
publication times (LCM utime, CLOCK_REALTIME at publication, which is
the block's end plus the grace plus a wake-up delay): the least delayed
block gives it, using only blocks published before any clock step.
"""

import bisect
import json
import math
import os
import subprocess
import sys
import threading
import time
import traceback

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import lcmrun  # noqa: E402
import plantrun as pr  # noqa: E402
from plantrun import fkfdrun  # noqa: E402

BLOCK = 0.1
# plantsim's seeds (its noise): FKFD_FAULTS_SEED=N moves all three; the
# findings and every failure name the one used
SEED = int(os.environ.get("FKFD_FAULTS_SEED", "20261215"))
GRACE = 0.25 * BLOCK  # fkfd's default grace
STALE, REJECTED, FAULTY, OUT_OF_RANGE, NO_DATA = 1, 2, 4, 8, 16

# ---- the plant ----

# level and temp move slowly: fkfd takes a block's samples as one value
# of the state, and a sample taken off the block's middle then errs by the
# slope times that offset.  Each link polls at its own fixed phase to the
# blocks, so with a steep slope that error is a bias of its own (0.021 m/s
# gave 2.5 sd on a bias): here it stays below 0.3 sd.  flow moves fast, so
# that a sensor stuck on it leaves the truth at once (0.2/s from t = 15 s,
# a zero crossing of its sine).  Three sensors on it: with only the
# reference and the one that sticks, data snooping cannot tell which of
# the two is wrong (a first run blamed the reference).
STATES = [
    '{ name = "level"; unit = "m"; initial = 2.0; initial_sigma = 1.0; process_noise = 0.1; }',
    '{ name = "temp"; unit = "degC"; initial = 60.0; initial_sigma = 10.0; '
    'process_noise = 0.5; }',
    '{ name = "flow"; unit = "l/s"; initial = 5.0; initial_sigma = 5.0; process_noise = 1.0; }',
]
PLANT_STATES = [
    '{ name = "level"; mean = 2.0; amplitude = 0.03; period = 30.0; walk = 0.001; }',
    '{ name = "temp"; mean = 60.0; amplitude = 0.3; period = 40.0; walk = 0.005; }',
    '{ name = "flow"; mean = 5.0; amplitude = 1.0; period = 30.0; walk = 0.0; }',
]


# stale after 1 s without a sample (2 s inside UML, slower still), not
# the default 3 polls (0.3 s): a loaded 2-core machine (load 9 seen)
# holds a poll back that long, and a healthy sensor going stale then is
# the machine's doing, not a fault's
STALE_S, UML_STALE_S = 1.0, 2.0
STALE_AFTER = " stale_after = %g;" % STALE_S


def sensor(name, link, address, state, sigma, bias_prior=None, more=STALE_AFTER):
    keys = "reference = true;" if bias_prior is None else "bias = %g;" % bias_prior
    return ('{ name = "%s"; link = "%s"; address = %d; sigma = %g; measures = { %s = 1.0; };\n'
            '     %s%s }' % (name, link, address, sigma, state, keys, more))


def plant_sensor(name, bias):
    return '{ name = "%s"; bias = %g; }' % (name, bias)


# ---- the Modbus run: link faults, then sensor faults ----

# link faults, 5-10 s: one level sensor on each of links b..e
LINK_FAULTS = {"b": "stop", "c": "exception", "d": "garbage", "e": "slow"}
LINK_SENSOR = {"b": "Lstop", "c": "Lexc", "d": "Lgarb", "e": "Lslow"}
LINK_FAULT_T = (5.0, 10.0)
# slower than the link's timeout (0.05 s), quicker than its poll (0.1 s):
# every reply comes late, none piles up.  Outside the fault window link e
# answers in 20 ms, as a real device or gateway does (0.005-0.05 s): what
# a poller must cope with after a late reply.
SLOW_DELAY = 0.08
DEVICE_LATENCY = 0.02
# sensor faults, 15-20 s, all on link f
SENSOR_FAULTS = {"Fstuck": "stuck", "Lspike": "spike", "Lnan": "nan", "Lrange": "range"}
SENSOR_FAULT_T = (15.0, 20.0)
SPIKE = (0.5, 0.3)        # size (50 sigma), probability per tick
OUT_OF_RANGE_VALUE = 50.0  # Lrange's range is [0, 10]
RUN_END = 25.0
TRUE_BIAS = {"L2": -0.08, "Lstop": 0.05, "Lexc": -0.04, "Lgarb": 0.03, "Lslow": -0.06,
             "F1": -0.07, "Fstuck": 0.04, "Lspike": -0.05, "Lnan": 0.06, "Lrange": 0.02,
             "Lok": -0.03, "Tok": 1.5}
NAMES = ["L0", "T0", "F0", "F1", "L2"] + list(LINK_SENSOR.values()) + list(SENSOR_FAULTS) + [
    "Lok", "Tok"]


def modbus_config(ports, server_port, lcm_url, more=()):
    pa, pb, pc, pd, pe, pf = ports
    links = [fkfdrun.tcp_link(n, p) for n, p in zip("abcdef", ports)]
    sensors = [
        sensor("L0", "a", 0, "level", 0.005),
        sensor("T0", "a", 10, "temp", 0.1),
        ('{ name = "L2"; link = "a"; address = 2; type = "int16"; scale = 0.001; sigma = 0.01;\n'
         '     measures = { level = 1.0; }; bias = 0.2; range = [0.0, 10.0];%s }'
         % STALE_AFTER),
    ] + [sensor(LINK_SENSOR[k], k, 0, "level", 0.01, 0.2) for k in "bcde"] + [
        sensor("F0", "a", 20, "flow", 0.02),
        sensor("F1", "a", 22, "flow", 0.02, 0.2),
        sensor("Fstuck", "f", 0, "flow", 0.02, 0.2),
        sensor("Lspike", "f", 2, "level", 0.01, 0.2),
        sensor("Lnan", "f", 4, "level", 0.01, 0.2),
        ('{ name = "Lrange"; link = "f"; address = 6; type = "int16"; scale = 0.001;\n'
         '     sigma = 0.01; measures = { level = 1.0; }; bias = 0.2; range = [0.0, 10.0];%s }'
         % STALE_AFTER),
        sensor("Lok", "f", 8, "level", 0.01, 0.2),
        sensor("Tok", "f", 10, "temp", 0.2, 5.0),
    ]
    return fkfdrun.config_text(STATES, links, sensors, server_port, more=[
        'lcm = { enabled = true; url = "%s"; };' % lcm_url] + list(more))


def modbus_faults():
    """plantsim --fault arguments of the Modbus run."""
    lo, hi = LINK_FAULT_T
    out = []
    for link, mode in LINK_FAULTS.items():
        arg = {"exception": ":4", "slow": ":%g" % SLOW_DELAY}.get(mode, "")
        out.append("%s:%s:%g:%g%s" % (link, mode, lo, hi, arg))
        if mode == "slow":
            out += ["%s:slow:0:%g:%g" % (link, lo, DEVICE_LATENCY),
                    "%s:slow:%g:%g:%g" % (link, hi, RUN_END + 60, DEVICE_LATENCY)]
    lo, hi = SENSOR_FAULT_T
    out += ["Fstuck:stuck:%g:%g" % (lo, hi), "Lspike:spike:%g:%g:%g:%g" % ((lo, hi) + SPIKE),
            "Lnan:nan:%g:%g" % (lo, hi),
            "Lrange:value:%g:%g:%g" % (lo, hi, OUT_OF_RANGE_VALUE)]
    return out


# ---- collecting ----

class Poller(threading.Thread):
    """fkfd's registers every `every` s until stop(): (plant time, snapshot)."""

    def __init__(self, conf, port, clock, every=0.2):
        super().__init__(daemon=True)
        self.reader = pr.reader_for(conf, port)
        self.clock = clock
        self.every = every
        self.seen = []
        self.errors = []
        self.halt = threading.Event()

    def run(self):
        while not self.halt.wait(self.every):
            t = self.clock()
            try:
                self.seen.append((t, self.reader.read_snapshot()))
            except IOError as e:
                self.errors.append((t, str(e)))

    def stop(self):
        self.halt.set()
        self.join(10)
        self.reader.close()
        return self.seen


class PlantClock:
    """Seconds since plantsim's first tick, from its truth file's first row
    (mono is CLOCK_MONOTONIC, which Python's time.monotonic() reads)."""

    def __init__(self, truth_path):
        def first():
            try:
                with open(truth_path) as f:
                    f.readline()
                    row = f.readline().split(",")
                return (float(row[0]), float(row[1])) if len(row) == 4 else None
            except (OSError, ValueError):
                return None
        self.wall0, self.mono0 = pr.wait_for(first, "plantsim's first truth row")

    def __call__(self):
        return time.monotonic() - self.mono0


def read_truth_mono(path, mono0):
    """plantsim's truth: name -> (times on the plant clock, values)."""
    import csv
    out = {}
    with open(path) as f:
        for row in csv.DictReader(f):
            t, v = out.setdefault(row["name"], ([], []))
            t.append(float(row["mono"]) - mono0)
            v.append(float(row["value"]))
    return out


def interp(series, t):
    ts, vs = series
    i = bisect.bisect_left(ts, t)
    if i <= 0:
        return vs[0]
    if i >= len(ts):
        return vs[-1]
    a = (t - ts[i - 1]) / (ts[i] - ts[i - 1])
    return vs[i - 1] + a * (vs[i] - vs[i - 1])


def lcm_messages(log_path, typedir):
    """fkfd's LCM log -> (estimates, healths), each a list of decoded messages."""
    classes = lcmrun.generate_types(typedir)
    est, health = [], []
    for channel, data in lcmrun.raw_events(log_path):
        name, msg = lcmrun.decode_event(channel, data, classes)
        if name == "estimate_t":
            est.append(msg)
        elif name == "health_t":
            health.append(msg)
    return est, health


def block_t0(estimates, wall0, mono0, before=None):
    """fkfd's t0 on the plant clock: min over blocks of publication time
    minus the block's end, minus the grace.  before: a plant time at
    which the wall clock is first stepped; then only blocks that surely
    ended 2 s before it are used (fkfd starts after the plant: a block's
    end on the plant clock is at least its own time)."""
    d = wall0 - mono0  # CLOCK_REALTIME - CLOCK_MONOTONIC while the clock is not stepped
    best = None
    for e in estimates:
        if before is not None and e.time > before - 2.0:
            continue
        pub = e.utime / 1e6 - d - mono0  # on the plant clock, while unstepped
        x = pub - e.time - GRACE
        best = x if best is None else min(best, x)
    return best


def analyse(estimates, healths, truth, t0, faulty, names):
    """Per block: its plant time (middle of the block: the mean time of its
    samples) and, per sensor and state, error / sigma against the truth.
    faulty(name, t) -> True where that sensor is under a fault (or
    recovering from one) and so not one of "the others"."""
    rows = []
    for e in estimates:
        t_mid = t0 + e.time - BLOCK / 2
        sn = list(e.sensor_name)
        st = list(e.state_name)
        r = {"t": t_mid, "block": e.block, "status": e.status,
             "sensor_status": {n: e.sensor_status[sn.index(n)] for n in names},
             "rows": {n: e.rows[sn.index(n)] for n in names},
             "bias_z": {}, "state_z": {}}
        for n in names:
            i = sn.index(n)
            key = "bias." + n
            if key not in truth or e.bias_sd[i] <= 0:
                continue  # a reference: no calibration
            r["bias_z"][n] = abs(e.bias[i] - interp(truth[key], t_mid)) / e.bias_sd[i]
            r.setdefault("bias_faulty", {})[n] = bool(faulty(n, t_mid))
        for j, s in enumerate(st):
            r["state_z"][s] = abs(e.state[j] - interp(truth["state." + s], t_mid)) / e.state_sd[j]
        rows.append(r)
    return rows


def health_rows(healths, estimates, t0):
    """Per health message: plant time of its block's end and the link
    counters by link name, plus the global counters."""
    t_of = {e.block: t0 + e.time for e in estimates}
    out = []
    for h in healths:
        if h.block not in t_of:
            continue
        links = {}
        for i, n in enumerate(h.link_name):
            links[n] = {k: int(getattr(h, k)[i]) for k in (
                "link_connected", "requests", "responses", "timeouts", "exceptions", "bad_data",
                "reconnects", "samples", "queue_drops", "skipped_polls")}
        g = {k: int(getattr(h, k)) for k in (
            "late_samples", "overflow_samples", "block_errors", "rejected_range",
            "rejected_outlier") if hasattr(h, k)}
        out.append({"t": t_of[h.block], "block": h.block, "links": links, "global": g})
    return out


COUNTER_WORDS = ("drop", "late", "queue", "overflow", "error", "steps")


def snap_rows(seen, names):
    """The register polls, reduced to what the tests look at: the header,
    each sensor's status and rows, every register that counts losses (or
    clock steps), and each link's connected register."""
    out = []
    for t, v in seen:
        out.append({"t": t, "block": v["block"], "status": v["status"], "flags": v["flags"],
                    "time_s": v["time.s"] + v["time.ms"] / 1000.0,
                    "sensor_status": {n: v["sensor.%s.status" % n] for n in names},
                    "rows": {n: v["sensor.%s.rows" % n] for n in names},
                    "counters": {k: x for k, x in v.items() if not k.startswith(
                        ("sensor.", "state.", "cov.")) and any(w in k for w in COUNTER_WORDS)},
                    "links_up": {k[5:-10]: x for k, x in v.items()
                                 if k.startswith("link.") and k.endswith(".connected")}})
    return out


def save(out, f):
    """The findings also as a file, for a look after the test."""
    with open(os.path.join(out, "findings.json"), "w") as fh:
        json.dump(f, fh, indent=1)


def finish(f, daemon, log_path, typedir, truth_path, clock, faulty, names, before=None):
    """After the run: fkfd stopped, its LCM log decoded and analysed."""
    f["fkfd_rc"] = daemon.stop()
    f["journal"] = daemon.text()
    est, health = lcm_messages(log_path, typedir)
    truth = read_truth_mono(truth_path, clock.mono0)
    t0 = block_t0(est, clock.wall0, clock.mono0, before)
    f["t0"] = t0
    f["blocks"] = analyse(est, health, truth, t0, faulty, names)
    f["health"] = health_rows(health, est, t0)
    f["utime"] = [[t0 + e.time, e.utime / 1e6] for e in est]


def modbus_run(out):
    """The Modbus faults, one run: links b-e fail 5-10 s, sensors S P N R
    15-20 s.  Returns the findings."""
    out = str(out)
    f = {"link_faults": LINK_FAULTS, "sensor_faults": SENSOR_FAULTS,
         "link_fault_t": LINK_FAULT_T, "sensor_fault_t": SENSOR_FAULT_T}
    ports = pr.free_ports(7)
    lcm_log = os.path.join(out, "fkfd.lcmlog")
    conf = os.path.join(out, "fkfd.conf")
    with open(conf, "w") as fh:
        fh.write(modbus_config(ports[:6], ports[6], "file://%s?mode=w" % lcm_log))
    plant = os.path.join(out, "plant.conf")
    with open(plant, "w") as fh:
        fh.write(fkfdrun.plant_text(PLANT_STATES, [plant_sensor(n, b)
                                                   for n, b in TRUE_BIAS.items()]))
    names = NAMES
    stack = pr.Stack(out)
    try:
        extra = sum((["--fault", a] for a in modbus_faults()), [])
        f["seed"] = SEED
        sim = stack.serve_plant(conf, plant, ports[:6], seed=SEED, extra=extra)
        clock = PlantClock(sim.truth)
        daemon, reader = stack.serve_fkfd(conf, ports[6])
        reader.close()
        poller = Poller(conf, ports[6], clock)
        poller.start()
        while clock() < RUN_END:
            time.sleep(0.1)
        seen = poller.stop()
        f["polls"] = snap_rows(seen, names)
        f["poll_errors"] = poller.errors
        f["fkfd_alive"] = daemon.alive()

        def faulty(n, t):
            lo, hi = LINK_FAULT_T if n in LINK_SENSOR.values() else SENSOR_FAULT_T
            # from the start of its fault until it has had 3 s to recover
            return n in list(LINK_SENSOR.values()) + list(SENSOR_FAULTS) and lo <= t < hi + 3.0
        finish(f, daemon, lcm_log, os.path.join(out, "lcmtypes"), sim.truth, clock, faulty,
               names)
        f["plantsim_log"] = sim.text()
    finally:
        stack.close()
        save(out, f)
    return f


# ---- overload: a link that delivers far more than its queue holds ----

OVERLOAD_END = 12.0
OVERLOAD_CHECK = 5.0  # from here on (Tok's start-up transient reached 2.9 sd at 3 s)
OVERLOAD_NAMES = ["L0", "T0", "Lok", "Tok"] + ["Q%d" % i for i in range(8)]


def overload_run(out):
    """Link q: 8 level sensors polled every 20 ms, 400 samples a second
    into a queue of 16 that the estimator drains about 20 times a second
    (at each block's close and in its middle); links a (the references)
    and f carry on beside it.  Slower than the plant's 10 ms tick: a poll
    that reads the same tick twice gives two rows with one noise draw,
    and estimates then claim more than the data hold (a 1 ms poll gave
    biases 4 sd off).  Returns the findings."""
    out = str(out)
    f = {}
    pa, pq, pf, ps = pr.free_ports(4)
    lcm_log = os.path.join(out, "fkfd.lcmlog")
    conf = os.path.join(out, "fkfd.conf")
    fast = ('{ name = "q"; type = "tcp"; port = %d; poll_period = 0.02; timeout = 0.05;\n'
            '     reconnect_max = 0.5; }' % pq)
    sensors = [sensor("L0", "a", 0, "level", 0.005), sensor("T0", "a", 10, "temp", 0.1),
               sensor("Lok", "f", 0, "level", 0.01, 0.2),
               sensor("Tok", "f", 2, "temp", 0.2, 5.0)]
    sensors += [sensor("Q%d" % i, "q", 2 * i, "level", 0.01, 0.2) for i in range(8)]
    text = fkfdrun.config_text(
        STATES[:2], [fkfdrun.tcp_link("a", pa), fast, fkfdrun.tcp_link("f", pf)], sensors, ps,
        more=['lcm = { enabled = true; url = "file://%s?mode=w"; };' % lcm_log,
              "queue_size = 16;"])
    with open(conf, "w") as fh:
        fh.write(text)
    plant = os.path.join(out, "plant.conf")
    bias = {"Lok": -0.03, "Tok": 1.5}
    bias.update({"Q%d" % i: 0.01 * (i - 4) for i in range(8)})
    with open(plant, "w") as fh:
        fh.write(fkfdrun.plant_text(UML_PLANT_STATES,
                                    [plant_sensor(n, b) for n, b in bias.items()]))
    stack = pr.Stack(out)
    try:
        f["seed"] = SEED + 1
        sim = stack.serve_plant(conf, plant, (pa, pq, pf), seed=SEED + 1)
        clock = PlantClock(sim.truth)
        daemon, reader = stack.serve_fkfd(conf, ps)
        reader.close()
        poller = Poller(conf, ps, clock)
        poller.start()
        while clock() < OVERLOAD_END:
            time.sleep(0.1)
        f["polls"] = snap_rows(poller.stop(), OVERLOAD_NAMES)
        f["fkfd_alive"] = daemon.alive()
        # the overloaded link's sensors are the fault's own: on a loaded
        # machine plantsim's tick thread runs late now and then and serves
        # one tick's value to two polls, two rows with one noise draw
        finish(f, daemon, lcm_log, os.path.join(out, "lcmtypes"), sim.truth, clock,
               lambda n, t: n.startswith("Q"), OVERLOAD_NAMES)
    finally:
        stack.close()
        save(out, f)
    return f


# ---- inside user-mode Linux: wall-clock steps, then CAN bus-off ----

CAN_LINK = '{ name = "bus0"; type = "can"; interface = "vcan0"; fd = false; }'
UML_STALE = " stale_after = %g;" % UML_STALE_S
UML_MODBUS = [sensor("L0", "a", 0, "level", 0.005, more=UML_STALE),
              sensor("T0", "a", 10, "temp", 0.1, more=UML_STALE),
              sensor("Lok", "a", 2, "level", 0.01, 0.2, more=UML_STALE)]
UML_CAN = [
    """{ name = "C1"; link = "bus0"; can_id = 0x181; start_bit = 0; length = 16;
    byte_order = "intel"; signed = false; scale = 0.001; period = 0.1; sigma = 0.01;
    measures = { level = 1.0; }; bias = 0.2; stale_after = 2.0; }""",
    """{ name = "C2"; link = "bus0"; can_id = 0x182; start_bit = 0; length = 16;
    byte_order = "intel"; signed = true; scale = 0.01; period = 0.1; sigma = 0.2;
    measures = { temp = 1.0; }; bias = 5.0; stale_after = 2.0; }""",
]
UML_NAMES = ["L0", "T0", "Lok", "C1", "C2"]
# the Modbus plant without a random walk, so that canplant (on its clock,
# --t0-from) serves the very same states
UML_PLANT_STATES = [
    '{ name = "level"; mean = 2.0; amplitude = 0.03; period = 30.0; walk = 0.0; }',
    '{ name = "temp"; mean = 60.0; amplitude = 0.3; period = 40.0; walk = 0.0; }',
]
UML_CAN_PLANT = {
    "states": {"level": {"mean": 2.0, "amplitude": 0.03, "period": 30.0, "walk": 0.0},
               "temp": {"mean": 60.0, "amplitude": 0.3, "period": 40.0, "walk": 0.0}},
    "sensors": [
        {"name": "C1", "can_id": 0x181, "dlc": 8, "start_bit": 0, "length": 16,
         "byte_order": "intel", "signed": False, "scale": 0.001, "period": 0.1,
         "measures": {"level": 1.0}, "bias": 0.07, "noise": 0.01},
        {"name": "C2", "can_id": 0x182, "dlc": 8, "start_bit": 0, "length": 16,
         "byte_order": "intel", "signed": True, "scale": 0.01, "period": 0.1,
         "measures": {"temp": 1.0}, "bias": -1.2, "noise": 0.2},
    ],
}
# (plant time, what): the wall clock +1 h, then -2 h; bus-off with the
# sender silent (a controller off the bus receives nothing), then the
# controller's restart with the sender back
CLOCK_STEPS = [(4.0, 3600.0), (7.0, -7200.0)]
BUSOFF_T = (10.0, 14.0)
UML_END = 18.0
CAN_ERR_BUSOFF, CAN_ERR_RESTARTED = 0x40, 0x100


def uml_run(out, f):
    import signal as sig

    import can
    pa, ps = pr.free_ports(2)
    lcm_log = os.path.join(out, "fkfd.lcmlog")
    link = fkfdrun.tcp_link("a", pa)
    conf = os.path.join(out, "fkfd.conf")
    with open(conf, "w") as fh:
        fh.write(fkfdrun.config_text(STATES[:2], [link, CAN_LINK], UML_MODBUS + UML_CAN, ps, more=[
            'lcm = { enabled = true; url = "file://%s?mode=w"; };' % lcm_log]))
    # plantsim serves Modbus only: the configuration without the CAN part
    modbus_only = os.path.join(out, "modbus.conf")
    with open(modbus_only, "w") as fh:
        fh.write(fkfdrun.config_text(STATES[:2], [link], UML_MODBUS, ps))
    plant = os.path.join(out, "plant.conf")
    with open(plant, "w") as fh:
        fh.write(fkfdrun.plant_text(UML_PLANT_STATES, [plant_sensor("Lok", -0.03)]))
    can_json = os.path.join(out, "can.json")
    with open(can_json, "w") as fh:
        json.dump(UML_CAN_PLANT, fh)
    stack = pr.Stack(out)
    steps = []
    try:
        f["seed"] = SEED + 2
        sim = stack.serve_plant(modbus_only, plant, (pa,), seed=SEED + 2, timeout=15)
        clock = PlantClock(sim.truth)
        can_truth = os.path.join(out, "can-truth.csv")
        cp = stack.start("canplant", [sys.executable, os.path.join(pr.ROOT, "tools",
                                                                   "canplant.py"),
                                      "--plant", can_json, "--seed", "5", "--truth", can_truth,
                                      "--t0-from", sim.truth])
        cp.wait_up(lambda: "ready" in cp.text(), "canplant", 15)
        daemon, reader = stack.serve_fkfd(conf, ps, timeout=15)
        reader.close()
        poller = Poller(conf, ps, clock)
        poller.start()
        bus = can.interface.Bus(channel="vcan0", interface="socketcan")
        todo = [(t, "clock", d) for t, d in CLOCK_STEPS] + [
            (BUSOFF_T[0], "busoff", None), (BUSOFF_T[1], "restart", None)]
        while clock() < UML_END:
            if todo and clock() >= todo[0][0]:
                _, what, d = todo.pop(0)
                before = time.time()
                if what == "clock":
                    subprocess.run(["date", "-s", "@%.6f" % (time.time() + d)], check=True,
                                   capture_output=True, timeout=10)
                elif what == "busoff":
                    cp.p.send_signal(sig.SIGSTOP)
                    bus.send(can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True,
                                         dlc=8, data=bytes(8), is_extended_id=False))
                else:
                    bus.send(can.Message(arbitration_id=CAN_ERR_RESTARTED, is_error_frame=True,
                                         dlc=8, data=bytes(8), is_extended_id=False))
                    cp.p.send_signal(sig.SIGCONT)
                steps.append([clock(), what, d, before, time.time()])
            time.sleep(0.05)
        f["steps"] = steps
        bus.shutdown()
        f["polls"] = snap_rows(poller.stop(), UML_NAMES)
        f["fkfd_alive"] = daemon.alive()
        f["canplant_rc"] = cp.stop()
        truth = dict(read_truth_mono(sim.truth, clock.mono0))
        truth.update(read_truth_mono(can_truth, clock.mono0))

        def faulty(n, t):
            return n in ("C1", "C2") and BUSOFF_T[0] <= t < BUSOFF_T[1] + 3.0
        f["fkfd_rc"] = daemon.stop()
        f["journal"] = daemon.text()
        est, health = lcm_messages(lcm_log, os.path.join(out, "lcmtypes"))
        t0 = block_t0(est, clock.wall0, clock.mono0, before=CLOCK_STEPS[0][0])
        f["t0"] = t0
        f["blocks"] = analyse(est, health, truth, t0, faulty, UML_NAMES)
        f["health"] = health_rows(health, est, t0)
        f["utime"] = [[t0 + e.time, e.utime / 1e6] for e in est]
        f["wall0"] = clock.wall0
    finally:
        stack.close()


def in_uml():
    try:
        with open("/proc/cpuinfo") as fh:
            return "User Mode Linux" in fh.read()
    except OSError:
        return False


def main():
    what, out = sys.argv[1], sys.argv[2]
    os.makedirs(out, exist_ok=True)
    f = {}
    rc = 0
    try:
        if what != "uml":
            raise SystemExit("usage: fault_scenario.py uml OUTDIR")
        if not in_uml():
            # date -s here would step the host's clock
            raise RuntimeError("not inside user-mode Linux: refusing to step the clock")
        uml_run(out, f)
    except Exception:
        f["error"] = traceback.format_exc()
        rc = 1
    finally:
        with open(os.path.join(out, "findings.json"), "w") as fh:
            json.dump(f, fh, indent=1)
    return rc


if __name__ == "__main__":
    sys.exit(main())
