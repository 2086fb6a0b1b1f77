"""`fkfd -c FILE --status [HOST:PORT]` against the real fkfd on the real
plant simulator, checked against an independent pymodbus read of the same
registers (tools/fkfdmap.py).

While `fkfd --status` runs, a second client reads whole snapshots as fast
as it can, so the block --status printed is (almost always) among those
read: its numbers must be that block's, to the digits printed.  Should the
second client have missed that block, the numbers must lie between the
blocks read just before and just after it: within one block's change.
Also: the default address from the configuration, and the errors (nobody
listening, a different configuration) with exit status 4.  Loopback only.
"""

import datetime
import re
import subprocess
import threading

import plantrun as pr
from plantrun import fkfdrun

EXIT_STATUS = 4
SENSOR_BITS = [(1, "stale"), (2, "rejected"), (4, "faulty"), (8, "out of range"),
               (16, "no data"), (32, "substituted")]
BLOCK_STATUS = {0: "ok", 1: "degraded", 2: "forecast only", 3: "inconsistent"}
# units on the tank's sensors, a drift term on L1 and a gain term on T1:
# every column of the table has something to show
KEYS = {"L0": 'unit = "m";', "L1": 'unit = "m"; drift = 0.001;', "L2": 'unit = "m";',
        "T0": 'unit = "degC";', "T1": 'unit = "degC"; gain = 0.01;'}
UNITS = {"L0": "m", "L1": "m", "L2": "m", "T0": "degC", "T1": "degC"}
TERMS = {  # sensor -> (offset, drift, gain) configured
    "L0": None, "L1": (True, True, False), "L2": (True, False, False), "T0": None,
    "T1": (True, False, True)}


def status_words(bits):
    words = [w for b, w in SENSOR_BITS if bits & b]
    return ", ".join(words) if words else "ok"


def tolerance(text):
    """Half a unit in the last digit printed."""
    m = re.fullmatch(r"-?\d+(?:\.(\d+))?(?:e([-+]\d+))?", text)
    assert m, "not a number as --status prints one: %r" % text
    digits = len(m.group(1) or "")
    exp = int(m.group(2) or 0)
    return 0.5 * 10.0 ** (exp - digits) * 1.000001


def parse_status(out):
    """--status's table -> dict: block, time, status, rows, states, sensors."""
    lines = out.splitlines()
    m = re.fullmatch(r"fkfd at (\S+): block (\d+), (\d{4}-\d\d-\d\d \d\d:\d\d:\d\d\.\d{3}) UTC"
                     r" \(\d+\.\d s ago\)", lines[0])
    assert m, lines[0]
    t = {"peer": m.group(1), "block": int(m.group(2)),
         "time": datetime.datetime.strptime(m.group(3), "%Y-%m-%d %H:%M:%S.%f")
         .replace(tzinfo=datetime.timezone.utc).timestamp()}
    m = re.fullmatch(r"status: ([a-z ]+); rows used (\d+), rejected (\d+), skipped (\d+);"
                     r" chi2 (\S+)", lines[1])
    assert m, lines[1]
    t.update(status=m.group(1), rows=(int(m.group(2)), int(m.group(3)), int(m.group(4))),
             chi2=m.group(5))
    i = lines.index("") + 1
    # the links, up or DOWN first, then their counters
    m = [re.fullmatch(r"links: (\d+) of (\d+) up", ln) for ln in lines[2:i]]
    m = [x for x in m if x]
    assert len(m) == 1, lines[:i]
    t["links_up"] = (int(m[0].group(1)), int(m[0].group(2)))
    t["links"] = {}
    for line in lines[2:i]:
        m = re.fullmatch(r"  (\S+) +(up|DOWN) +(\d+) samples, (\d+) dropped; (\d+) requests, "
                         r"(\d+) replies, (\d+) timeouts, (\d+) exceptions, (\d+) bad data, "
                         r"(\d+) reconnects, (\d+) polls skipped"
                         r"(?:; (\d+) exchanges, mean (\S+) ms, max (\S+) ms)?", line)
        if m:
            t["links"][m.group(1)] = (m.group(2),) + tuple(int(x) for x in m.groups()[2:11])
            if m.group(12):
                t.setdefault("exchanges", {})[m.group(1)] = (
                    int(m.group(12)), float(m.group(13)), float(m.group(14)))
    assert len(t["links"]) == t["links_up"][1], lines[:i]
    i = lines.index("") + 1
    assert lines[i].split() == ["state", "value", "+-", "sd", "unit"], lines[i]
    t["states"] = {}
    for line in lines[i + 1:]:
        if not line:
            break
        name, v, pm, sd, unit = line.split()
        assert pm == "+-", line
        t["states"][name] = (v, sd, unit)
    header = lines[lines.index("", i) + 1]
    assert header.split()[:2] == ["sensor", "unit"], header
    assert re.fullmatch(r"sensor +unit +corrected \+- sd +reconciled \+- sd +offset now \+- sd"
                        r" +drift \+- sd \(/s\) +gain \+- sd +w +status", header), header
    t["sensors"] = {}
    for line in lines[lines.index(header) + 1:]:
        tok = line.split()
        name, unit, k, cols = tok[0], tok[1], 2, []
        for _ in range(5):  # corrected, reconciled, offset, drift, gain: "v +- sd" or a word
            if k + 1 < len(tok) and tok[k + 1] == "+-":
                cols.append((tok[k], tok[k + 2]))
                k += 3
            else:
                cols.append(tok[k])
                k += 1
        t["sensors"][name] = {"unit": unit, "cols": cols, "w": tok[k],
                              "status": " ".join(tok[k + 1:])}
    return t


class Collector(threading.Thread):
    """Whole snapshots, one after another, by block, until stop()."""

    def __init__(self, conf, port):
        super().__init__(daemon=True)
        self.reader = pr.reader_for(conf, port)
        self.snaps = {}
        self.latest = -1  # the newest block read (for the waits, while it reads)
        self.halt = threading.Event()
        self.error = None

    def run(self):
        try:
            while not self.halt.is_set():
                v = self.reader.read_snapshot()
                self.snaps[v["block"]] = v
                self.latest = max(self.latest, v["block"])
        except Exception as e:  # reported by stop()
            self.error = e

    def stop(self):
        self.halt.set()
        self.join(10)
        self.reader.close()
        assert self.error is None, "the pymodbus reader failed: %r" % self.error
        return self.snaps


def check_number(text, name, block, snaps):
    """text (as printed) is snaps[block][name] to the digits printed, or,
    if that block was not read, between the blocks read around it."""
    x, tol = float(text), tolerance(text)
    if block in snaps:
        v = snaps[block][name]
        assert abs(x - v) <= tol + 1e-12 * abs(v), "block %d %s: printed %s, registers %r" % (
            block, name, text, v)
        return
    before = [b for b in snaps if b < block]
    after = [b for b in snaps if b > block]
    assert before and after, "block %d is outside the blocks read (%d..%d)" % (
        block, min(snaps), max(snaps))
    lo, hi = sorted((snaps[max(before)][name], snaps[min(after)][name]))
    assert lo - tol <= x <= hi + tol, "block %d %s: printed %s, not within [%r, %r]" % (
        block, name, text, lo, hi)


def run_status(conf, *args):
    return subprocess.run([pr.need(pr.FKFD), "-c", conf, "--status"] + list(args),
                          capture_output=True, text=True, timeout=20)


def start(stack, tmp_path):
    pa, pb, ps = pr.free_ports(3)
    conf = tmp_path / "plant.conf"
    conf.write_text(fkfdrun.tank_config(pa, pb, ps, keys=KEYS))
    plant = tmp_path / "truth.conf"
    plant.write_text(fkfdrun.tank_plant())
    stack.serve_plant(str(conf), str(plant), [pa, pb])
    daemon, reader = stack.serve_fkfd(str(conf), ps, blocks=30)
    reader.close()
    return str(conf), (pa, pb, ps), daemon


def test_status_table_equals_the_registers(stack, tmp_path):
    conf, (pa, pb, ps), daemon = start(stack, tmp_path)
    collector = Collector(conf, ps)
    collector.start()
    try:
        pr.wait_for(lambda: len(collector.snaps) >= 3, "the pymodbus reader")
        # with HOST:PORT, and with the configuration's address
        runs = [run_status(conf, "127.0.0.1:%d" % ps), run_status(conf)]
        for r in runs:
            assert r.returncode == 0, (r.returncode, r.stderr)
            assert r.stderr == "", r.stderr
        last = max(parse_status(r.stdout)["block"] for r in runs)
        pr.wait_for(lambda: collector.latest > last, "a block after the last --status")
    finally:
        snaps = collector.stop()
    exact = 0
    for r in runs:
        t = parse_status(r.stdout)
        b = t["block"]
        assert t["peer"] == "127.0.0.1:%d" % ps  # the default is the configuration's
        assert b >= 30
        snap = snaps.get(b)
        exact += snap is not None
        for st, (v, sd, unit) in t["states"].items():
            assert unit == {"level": "m", "temp": "degC"}[st]
            check_number(v, "state.%s" % st, b, snaps)
            check_number(sd, "state.%s.sd" % st, b, snaps)
        assert sorted(t["states"]) == ["level", "temp"]
        assert sorted(t["sensors"]) == sorted(UNITS)
        for s, row in t["sensors"].items():
            assert row["unit"] == UNITS[s], (s, row)
            (corr, corr_sd), (rec, rec_sd), offset, drift, gain = row["cols"]
            check_number(corr, "sensor.%s.corrected" % s, b, snaps)
            check_number(corr_sd, "sensor.%s.corrected.sd" % s, b, snaps)
            check_number(rec, "sensor.%s.reconciled" % s, b, snaps)
            check_number(rec_sd, "sensor.%s.reconciled.sd" % s, b, snaps)
            check_number(row["w"], "sensor.%s.w" % s, b, snaps)
            if TERMS[s] is None:
                assert (offset, drift, gain) == ("reference", "-", "-"), (s, row)
            for cell, field, on in zip((offset, drift, gain), ("bias", "drift", "gain"),
                                       TERMS[s] or (False,) * 3):
                if not on:
                    assert cell in ("-", "reference"), (s, field, row)
                    continue
                v, sd = cell
                check_number(v, "sensor.%s.%s" % (s, field), b, snaps)
                check_number(sd, "sensor.%s.%s.sd" % (s, field), b, snaps)
            if snap:
                assert row["status"] == status_words(snap["sensor.%s.status" % s]), (s, row)
            else:
                assert all(w in dict(SENSOR_BITS).values() or w == "ok"
                           for w in row["status"].split(", ")), row
        # the plant simulator serves both links: up, their counters the block's
        assert t["links_up"] == (2, 2) and sorted(t["links"]) == ["a", "b"], t["links"]
        for n, (up, *counts) in t["links"].items():
            assert up == "up", (n, up)
            if snap:
                assert counts == [snap["link.%s.%s" % (n, f)] for f in (
                    "samples", "dropped", "requests", "responses", "timeouts", "exceptions",
                    "bad_data", "reconnects", "skipped")], (n, counts)
                # a polled link's exchanges, one per good reply, their times
                x, mean, mx = t["exchanges"][n]
                assert x == snap["link.%s.exchanges" % n] == snap["link.%s.responses" % n]
                for shown, reg in ((mean, "mean"), (mx, "max")):   # %.3g of the register
                    ms = snap["link.%s.exchange_%s_us" % (n, reg)] / 1e3
                    assert abs(shown - ms) <= 0.006 * ms, (n, reg, shown, ms)
                assert 0 < mean <= mx, t["exchanges"]
        if snap:
            assert t["status"] == BLOCK_STATUS[snap["status"]]
            assert t["rows"] == (snap["rows.used"], snap["rows.rejected"], snap["rows.skipped"])
            assert abs(t["time"] - (snap["time.s"] + snap["time.ms"] / 1000.0)) < 1e-6
            check_number(t["chi2"], "chi2", b, snaps)
        else:
            assert t["status"] in BLOCK_STATUS.values()
    # the reader runs far faster than 10 blocks a second: on an idle machine
    # both blocks are among those read; only a starved reader may miss one
    assert exact >= 1, "neither --status block was read by pymodbus: %s" % sorted(snaps)
    assert daemon.alive()


def test_status_errors(stack, tmp_path):
    conf, (pa, pb, ps), daemon = start(stack, tmp_path)
    # nobody listens there (a port just freed)
    (free,) = pr.free_ports(1)
    r = run_status(conf, "127.0.0.1:%d" % free)
    assert r.returncode == EXIT_STATUS, (r.returncode, r.stdout, r.stderr)
    assert r.stderr.strip() == "127.0.0.1:%d: connection refused" % free
    assert r.stdout == ""
    # the running fkfd's map is not this configuration's
    other = tmp_path / "other.conf"
    other.write_text(fkfdrun.tank_config(pa, pb, ps, keys=KEYS, sensors=[
        '{ name = "L9"; link = "a"; address = 20; sigma = 0.01; measures = { level = 1.0; };\n'
        '     bias = 0.2; }']))
    r = run_status(str(other))
    assert r.returncode == EXIT_STATUS, (r.returncode, r.stdout, r.stderr)
    assert re.fullmatch(r"127\.0\.0\.1:%d: the map has \d+ registers \(2 states, 5 sensors, 2 "
                        r"links\), this configuration gives \d+ \(2 states, 6 sensors, 2 "
                        r"links\): a different configuration\?" % ps, r.stderr.strip()), r.stderr
    # a malformed address is a usage error
    r = run_status(conf, "127.0.0.1:http")
    assert r.returncode == 2 and "is not a TCP port" in r.stderr, (r.returncode, r.stderr)
    assert daemon.alive()
