"""Faults, each asserted where an operator would look: the real fkfd on
the real plant simulator (tools/plantsim --fault, fault_scenario.py),
with the truth known.

Three runs, each once per module (fixtures), each test asserting one
thing about one fault:
- modbus (host, ~30 s): links b..e stop answering, answer exception 4,
  answer garbage, answer late (5-10 s of the plant's clock); then
  sensors stuck, spiking, NaN, out of range (15-20 s).
- overload (host, ~12 s): a link delivering 400 samples/s into a queue of 16.
- uml (tests/vcan/vcan-run --mode uml, ~25 s): the wall clock stepped +1 h
  then -2 h with `date -s`, which only that kernel's clock sees (see
  test_wall_clock_* for why not libfaketime), then CAN bus-off with the
  sender silent, and the controller's restart.

For each: the other sensors' estimates stay within their reported 3
sigma of the truth, and the fault shows in the registers (per-sensor
status words and the header's flags; the map has no link status), on
LCM (estimate_t's sensor_status, health_t's counters) and in the journal
(fkfd's stderr).  What fkfd does not show yet is marked xfail(strict):
each then passes, and so fails as XPASS, the day it does.  The figures
(worst |error|/sigma of the healthy sensors, time to detect, time to
recover) are printed.

"Within 3 sigma", statistically: a consistent estimate is outside its
3 sigma 0.27 % of the time, and ~12 calibrations over ~100 blocks are
~1200 draws, so "never" would fail a correct fkfd in many runs; and on a
loaded 2-core machine the simulator itself runs late (a tick served to
two polls, a poll stamped late), which made 1.3 % of the pairs of a
correct run fall outside.  A fault that leaks into the estimates moves
them by tens of sigma.  So: at least 95 % of the (sensor, block) pairs
within 3 sigma, none beyond 5, from 1 s before the first fault to the
end (the first blocks' transient is no fault's).  A fault's own sensor
is left out from its start to 3 s after its end.  The share and the
worst are printed; plantsim's seed is FKFD_FAULTS_SEED (default
20261215), printed with every figure line.
"""

import json
import os
import re
import signal
import subprocess

import pytest

import fault_scenario as fs
import plantrun as pr

VCAN_RUN = os.path.join(pr.ROOT, "tests", "vcan", "vcan-run")
PY = os.path.join(pr.ROOT, "build", "venv", "bin", "python")
ALLOWED = 0.95  # share of (sensor, block) pairs within 3 sigma (module docstring)
NEVER = 5.0     # no healthy estimate beyond this many sigma
RECOVER = 3.0   # s after a fault's end by which its sensor must be fine again
DETECT = 3.0    # s after a fault's start by which it must show
# stale_after (fault_scenario.STALE_S, UML_STALE_S) and a margin: block
# times come from the least delayed publication, later than the truth
# when every one was late
STALE_SHOWN, UML_STALE_SHOWN = fs.STALE_S + 1.0, fs.UML_STALE_S + 1.0


# ---- the runs ----

@pytest.fixture(scope="module")
def modbus(tmp_path_factory):
    return fs.modbus_run(tmp_path_factory.mktemp("faults-modbus"))


@pytest.fixture(scope="module")
def overload(tmp_path_factory):
    return fs.overload_run(tmp_path_factory.mktemp("faults-overload"))


@pytest.fixture(scope="module")
def uml(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("faults-uml"))
    timeout = 120
    cmd = [VCAN_RUN, "--mode", "uml", "--timeout", str(timeout), "--",
           PY, os.path.join(pr.ROOT, "tests", "integration", "fault_scenario.py"), "uml", out]
    proc = subprocess.Popen(cmd, cwd=pr.ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        so, se = proc.communicate(timeout=timeout + 20)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGTERM)   # vcan-run kills UML and cleans up
        so, se = proc.communicate(timeout=15)
        raise AssertionError("vcan-run did not finish:\n%s\n%s" % (so, se))
    assert "inside user-mode Linux" in se, "not run inside user-mode Linux:\n" + se
    path = os.path.join(out, "findings.json")
    assert os.path.exists(path), "no findings (exit %d):\n%s\n%s" % (proc.returncode, so, se)
    with open(path) as fh:
        f = json.load(fh)
    assert proc.returncode == 0 and "error" not in f, "the UML scenario failed (exit %d):\n%s" % (
        proc.returncode, f.get("error", se))
    return f


# ---- reading the findings ----

def blocks_in(f, lo, hi):
    return [b for b in f["blocks"] if lo <= b["t"] < hi]


def polls_in(f, lo, hi):
    return [p for p in f["polls"] if lo <= p["t"] < hi]


def health_in(f, lo, hi):
    return [h for h in f["health"] if lo <= h["t"] < hi]


def first_time(rows, cond):
    for r in rows:
        if cond(r):
            return r["t"]
    return None


def detect_recover(f, name, bits, lo, hi, end):
    """From the LCM estimates (every block): seconds from the fault's
    start to the first block of `name` with any of `bits`, and from its
    end to the first block after which a whole second has none."""
    t_on = first_time(blocks_in(f, lo, hi), lambda b: b["sensor_status"][name] & bits)
    after = blocks_in(f, hi, end)
    t_off = None
    for i, b in enumerate(after):
        if len(after[i:i + 10]) == 10 and all(
                not a["sensor_status"][name] & bits for a in after[i:i + 10]):
            t_off = b["t"]
            break
    return (None if t_on is None else t_on - lo), (None if t_off is None else t_off - hi)


def others_within_3_sigma(f, lo, hi, skip_states=()):
    """Over plant time [lo, hi): (share of the healthy sensors' (sensor,
    block) calibration pairs within 3 sigma, (worst z, sensor, time)), the
    same for the states but those in skip_states."""
    z = []
    for b in blocks_in(f, lo, hi):
        for n, v in b["bias_z"].items():
            if not b["bias_faulty"][n]:
                z.append((v, n, b["t"]))
    zs = [(v, s, b["t"]) for b in blocks_in(f, lo, hi) for s, v in b["state_z"].items()
          if s not in skip_states]
    def share(vs):  # at most 1 % outside, or 2 pairs where 1 % is fewer
        out = sum(v > 3 for v, _, _ in vs)
        return 1.0 if out <= 2 else 1.0 - out / len(vs)
    return share(z), max(z), share(zs), max(zs)


def figure(capsys, text):
    with capsys.disabled():
        print("\n  [faults seed %d] %s" % (fs.SEED, text), end="")


def assert_within(f, lo, hi, capsys, what, skip_states=()):
    share, (worst, who, when), s_share, (s_worst, state, s_when) = others_within_3_sigma(
        f, lo, hi, skip_states)
    figure(capsys, "%s: healthy calibrations within 3 sd in %.1f %% of blocks, worst %.2f sd "
           "(%s at %.1f s); states %.1f %%, worst %.2f sd (%s at %.1f s)"
           % (what, 100 * share, worst, who, when, 100 * s_share, s_worst, state, s_when))
    assert share >= ALLOWED and worst < NEVER, \
        "%s: a healthy sensor's calibration left its 3 sd: %.1f %% within, worst %.2f sd (%s " \
        "at %.1f s; seed %d)" % (what, 100 * share, worst, who, when, f["seed"])
    assert s_share >= ALLOWED and s_worst < NEVER, \
        "%s: a state left its 3 sd: %.1f %% within, worst %.2f (%s at %.1f s; seed %d)" % (
            what, 100 * s_share, s_worst, state, s_when, f["seed"])


def journal_lines(f, word):
    """fkfd's stderr lines that name `word` (a link or sensor), other than
    the ones every start prints."""
    pat = re.compile(r"\b%s\b" % re.escape(word))
    return [ln for ln in f["journal"].splitlines()
            if pat.search(ln) and not ln.endswith(": connected") and "listening on" not in ln]


def healthy_noise(d):
    """A loaded machine's doing on a healthy link, not a fault's: a reply
    later than the 50 ms timeout now and then (load 8 on 2 cores), and
    the late reply then read as the next one's, bad data."""
    return d["timeouts"] <= 3 and d["bad_data"] <= d["timeouts"] + 1


def xfail(reason):
    return pytest.mark.xfail(strict=True, reason=reason)


# ---- Modbus link faults ----

LINKS = list(fs.LINK_FAULTS)   # b c d e
LINK_COUNTER = {"stop": ("timeouts",), "exception": ("exceptions",), "garbage": ("bad_data",),
                "slow": ("timeouts", "bad_data")}


def test_link_faults_others_within_3_sigma(modbus, capsys):
    lo, hi = fs.LINK_FAULT_T
    assert modbus["fkfd_alive"] and modbus["fkfd_rc"] == 0
    assert_within(modbus, lo - 1, hi + RECOVER, capsys, "Modbus link faults")


@pytest.mark.parametrize("link", LINKS, ids=[fs.LINK_FAULTS[k] for k in LINKS])
def test_link_fault_in_registers(modbus, link, capsys):
    """Its sensor is stale (and the header's flags say a sensor is), the
    sensors of the healthy links a and f are not; fine again after it."""
    lo, hi = fs.LINK_FAULT_T
    name = fs.LINK_SENSOR[link]
    during = polls_in(modbus, lo + STALE_SHOWN, hi)
    assert len(during) >= 10, "too few register reads: %d" % len(during)
    for p in during:
        assert p["sensor_status"][name] & fs.STALE, (p["t"], name, p["sensor_status"])
        assert p["flags"] & 1, (p["t"], p["flags"])
        for other in ("L0", "T0", "F0", "Lok", "Tok"):
            assert not p["sensor_status"][other] & fs.STALE, (p["t"], other)
    on, _ = detect_recover(modbus, name, fs.STALE, lo, hi, fs.RUN_END)
    figure(capsys, "link %s %s: %s stale %.1f s after the start" % (
        link, fs.LINK_FAULTS[link], name, on))
    assert on is not None and on < DETECT, on


@pytest.mark.parametrize("link", LINKS, ids=[fs.LINK_FAULTS[k] for k in LINKS])
def test_link_fault_recovers(modbus, link, capsys):
    """Once the device answers again its sensor is fresh within 3 s, in
    the registers and on LCM, and the link's reads succeed."""
    lo, hi = fs.LINK_FAULT_T
    name = fs.LINK_SENSOR[link]
    _, off = detect_recover(modbus, name, fs.STALE, lo, hi, fs.RUN_END)
    h0 = health_in(modbus, 0, hi + RECOVER)[-1]["links"][link]
    h1 = health_in(modbus, 0, fs.RUN_END - 0.5)[-1]["links"][link]
    bad = {k: h1[k] - h0[k] for k in ("timeouts", "exceptions", "bad_data")}
    figure(capsys, "link %s %s: %s fresh %s s after the end; failed reads from %g s on: %s" % (
        link, fs.LINK_FAULTS[link], name, "never" if off is None else "%.1f" % off,
        hi + RECOVER, bad))
    after = polls_in(modbus, hi + RECOVER, fs.RUN_END)
    assert after and all(not p["sensor_status"][name] & fs.STALE for p in after), \
        "%s still stale %g s after its device recovered" % (name, RECOVER)
    assert off is not None and off < RECOVER, off
    assert bad["exceptions"] == 0 and healthy_noise(bad), bad


@pytest.mark.parametrize("link", LINKS, ids=[fs.LINK_FAULTS[k] for k in LINKS])
def test_link_fault_on_lcm(modbus, link, capsys):
    """estimate_t says stale; health_t counts the fault on that link and
    on no other; a stopped device is also shown disconnected."""
    lo, hi = fs.LINK_FAULT_T
    mode, name = fs.LINK_FAULTS[link], fs.LINK_SENSOR[link]
    during = blocks_in(modbus, lo + STALE_SHOWN, hi)
    assert during and all(b["sensor_status"][name] & fs.STALE for b in during)
    h0, h1 = health_in(modbus, 0, lo)[-1], health_in(modbus, 0, hi + RECOVER)[-1]
    counts = {k: h1["links"][link][k] - h0["links"][link][k] for k in (
        "timeouts", "exceptions", "bad_data", "reconnects", "responses")}
    figure(capsys, "link %s %s on LCM: %s" % (link, mode, counts))
    assert sum(counts[k] for k in LINK_COUNTER[mode]) >= 20, counts
    for other in ("a", "f"):
        d = {k: h1["links"][other][k] - h0["links"][other][k] for k in (
            "timeouts", "exceptions", "bad_data", "reconnects")}
        assert d["exceptions"] == d["reconnects"] == 0 and healthy_noise(d), (other, d)
    if mode == "stop":
        assert counts["reconnects"] >= 1
        assert any(not h["links"][link]["link_connected"] for h in health_in(modbus, lo, hi))
        figure(capsys, "link b stopped: %.1f reconnects/s (connect works, no reply)"
               % (counts["reconnects"] / (hi - lo)))
    if mode == "exception":  # a device that answers is connected
        assert all(h["links"][link]["link_connected"] for h in health_in(modbus, lo, hi))


JOURNAL_SAYS = {"stop": r"connection lost", "exception": r"exception 4 ",
                "garbage": r"bad reply", "slow": r"reply later than|reply after"}


@pytest.mark.parametrize("link", LINKS, ids=[fs.LINK_FAULTS[k] for k in LINKS])
def test_link_fault_in_journal(modbus, link):
    """A stopped device: "connection lost".  The others must be named for
    what they are: a reconnect line now and then (three timeouts in a
    row, which a loaded machine can give a slow device) does not say that
    a device answers exceptions, garbage or late.  Each names the read
    (unit, function, address) and has a line when the replies are good
    again."""
    mode = fs.LINK_FAULTS[link]
    lines = journal_lines(modbus, "modbus " + link)
    if mode != "stop":
        lines = [ln for ln in lines if not re.search(r"connection lost|cannot connect", ln)]
    assert lines, "nothing in the journal about link %s (%s)" % (link, mode)
    said = [ln for ln in lines if re.search(JOURNAL_SAYS[mode], ln)]
    assert said, "the journal does not say what link %s does (%s): %s" % (link, mode, lines)
    if mode != "stop":
        assert re.search(r"unit \d+ function [34] address \d+", said[0]), said[0]
        assert any("replies good again" in ln for ln in lines), lines


def test_stopped_device_logged_once_per_outage(modbus):
    """One line when it stops, one when it replies again (with the
    connection attempts in between), not two per attempt."""
    lines = journal_lines(modbus, "modbus b")
    lost = [ln for ln in lines if "connection lost" in ln]
    assert 1 <= len(lost) <= 2, "%d 'connection lost' lines for one outage" % len(lost)
    back = [ln for ln in lines if "replying again" in ln]
    assert len(back) == len(lost) and "connection attempt" in back[-1], lines


# ---- sensor faults ----

SENSORS = list(fs.SENSOR_FAULTS)   # Fstuck Lspike Lnan Lrange
SENSOR_BITS = {"stuck": fs.REJECTED | fs.FAULTY, "spike": fs.REJECTED,
               "nan": fs.OUT_OF_RANGE, "range": fs.OUT_OF_RANGE}
SENSOR_FLAG = {"stuck": 2, "nan": 4, "range": 4}   # header flags: faulty, out of range
SENSOR_COUNTER = {"stuck": "rejected_outlier", "spike": "rejected_outlier",
                  "nan": "rejected_range", "range": "rejected_range"}


def test_sensor_faults_others_within_3_sigma(modbus, capsys):
    """flow, the state the stuck sensor measures, is dragged by it until
    data snooping rejects it: shown, not asserted (the other sensors'
    calibrations, and the other states, are)."""
    lo, hi = fs.SENSOR_FAULT_T
    assert_within(modbus, lo - 1, fs.RUN_END, capsys, "sensor faults", skip_states=("flow",))
    flow = max((b["state_z"]["flow"], b["t"]) for b in blocks_in(modbus, lo, hi + RECOVER))
    figure(capsys, "sensor faults: the stuck sensor's state (flow) worst %.2f sd at %.1f s"
           % flow)


@pytest.mark.parametrize("name", SENSORS, ids=[fs.SENSOR_FAULTS[n] for n in SENSORS])
def test_sensor_fault_in_registers(modbus, name, capsys):
    lo, hi = fs.SENSOR_FAULT_T
    mode = fs.SENSOR_FAULTS[name]
    bits = SENSOR_BITS[mode]
    during = polls_in(modbus, lo + DETECT, hi)
    assert len(during) >= 5
    hits = [p for p in during if p["sensor_status"][name] & bits]
    if mode == "spike":    # rejected in the blocks with a spike, 30 % of the polls
        assert len(hits) >= 2, [p["sensor_status"][name] for p in during]
    else:
        assert len(hits) == len(during), [p["sensor_status"][name] for p in during]
        assert all(p["flags"] & SENSOR_FLAG[mode] for p in during), [p["flags"] for p in during]
    # the other sensors on its link and state are not blamed
    for p in during:
        for other in ("L0", "F0", "Lok"):
            assert not p["sensor_status"][other] & (fs.FAULTY | fs.OUT_OF_RANGE), (p, other)
    # after: no fault bit, but a rejection now and then (3.29 sd: 0.1 % of
    # a healthy sensor's rows)
    after = polls_in(modbus, hi + RECOVER, fs.RUN_END)
    assert after and all(not p["sensor_status"][name] & (bits & ~fs.REJECTED) for p in after)
    assert sum(1 for p in after if p["sensor_status"][name] & fs.REJECTED) <= 2, after
    on, off = detect_recover(modbus, name, bits, lo, hi, fs.RUN_END)
    faulty_on, _ = detect_recover(modbus, name, fs.FAULTY, lo, hi, fs.RUN_END)
    figure(capsys, "sensor %s %s: shown %.1f s after the start%s, clear %.1f s after the end"
           % (name, mode, on, ", faulty after %.1f s" % faulty_on if faulty_on else "", off))
    assert on is not None and on < DETECT and off is not None and off < RECOVER, (on, off)


@pytest.mark.parametrize("name", SENSORS, ids=[fs.SENSOR_FAULTS[n] for n in SENSORS])
def test_sensor_fault_on_lcm(modbus, name, capsys):
    lo, hi = fs.SENSOR_FAULT_T
    mode = fs.SENSOR_FAULTS[name]
    blocks = blocks_in(modbus, lo + DETECT, hi)
    hits = sum(1 for b in blocks if b["sensor_status"][name] & SENSOR_BITS[mode])
    assert hits >= (2 if mode == "spike" else len(blocks)), (hits, len(blocks))
    if mode in ("nan", "range"):   # never a row
        assert all(b["rows"][name] == 0 for b in blocks)
    key = SENSOR_COUNTER[mode]
    h0, h1 = health_in(modbus, 0, lo)[-1], health_in(modbus, 0, hi)[-1]
    figure(capsys, "sensor %s %s on LCM: %s +%d" % (name, mode, key,
                                                     h1["global"][key] - h0["global"][key]))
    assert h1["global"][key] - h0["global"][key] >= 5


NUM = r"-?(?:\d+(?:\.\d*)?(?:e[-+]?\d+)?|nan|inf)"
U = r"(?: \S+)?"   # the sensor's unit, if it has one
# (entering, leaving) of each fault, with its figures (src/outputs/journal)
SENSOR_LINES = {
    "stuck": (r"faulty \(rejected \d+ blocks in a row; w = %s, value %s%s\)" % (NUM, NUM, U),
              r"(re-admitted: )?used again after \d+ blocks? \(w = %s, value %s%s\)"
              % (NUM, NUM, U)),
    "spike": (r"rejected \(w = %s, value %s%s\)" % (NUM, NUM, U),
              r"(re-admitted: )?used again after \d+ blocks? \(w = %s, value %s%s\)"
              % (NUM, NUM, U)),
    "nan": (r"out of range \(value nan(: not finite|, plausible \[%s, %s\]%s)\)" % (NUM, NUM, U),
            r"back in range after \d+ blocks? \(value %s%s\)" % (NUM, U)),
    "range": (r"out of range \(value %s%s, plausible \[0, 10\]%s\)" % (NUM, U, U),
              r"back in range after \d+ blocks? \(value %s%s\)" % (NUM, U)),
}


@pytest.mark.parametrize("name", SENSORS, ids=[fs.SENSOR_FAULTS[n] for n in SENSORS])
def test_sensor_fault_in_journal(modbus, name):
    """Issue 11, point 7: the fault's state entered and left, each in a
    line naming the sensor with its figures (w, value, the plausible
    range), said once (src/outputs/journal)."""
    lines = journal_lines(modbus, name)
    enter, leave = SENSOR_LINES[fs.SENSOR_FAULTS[name]]
    entered = [ln for ln in lines if re.search(r"sensor %s: (.*; )?%s" % (name, enter), ln)]
    left = [ln for ln in lines if re.search(r"sensor %s: (.*; )?%s" % (name, leave), ln)]
    assert entered, "the journal does not say, with figures, that %s went %s: %s" % (
        name, fs.SENSOR_FAULTS[name], lines)
    assert left, "the journal does not say that %s came back: %s" % (name, lines)
    if fs.SENSOR_FAULTS[name] != "spike":   # a spike is rejected now and then
        assert len(entered) == 1, entered


# ---- overload: the queue fills ----

def test_overload_others_within_3_sigma(overload, capsys):
    """Links a and f beside the overloaded q; q's own calibrations are
    shown (fault_scenario.overload_run says why not asserted)."""
    assert overload["fkfd_alive"] and overload["fkfd_rc"] == 0
    assert_within(overload, fs.OVERLOAD_CHECK, fs.OVERLOAD_END, capsys, "overload")
    q = max((b["bias_z"][n], n) for b in blocks_in(overload, fs.OVERLOAD_CHECK, fs.OVERLOAD_END)
            for n in b["bias_z"] if n.startswith("Q"))
    figure(capsys, "overload: the overloaded link's own calibrations worst %.2f sd (%s)" % q)


def test_overload_on_lcm(overload, capsys):
    """health_t's queue_drops: on link q, not on a or f; every sensor of q
    still has rows in every block, none goes stale."""
    hs = health_in(overload, 0, fs.OVERLOAD_END - 0.5)
    h0, h1 = hs[0], hs[-1]
    drops = {k: h1["links"][k]["queue_drops"] - h0["links"][k]["queue_drops"] for k in "aqf"}
    got = h1["links"]["q"]["samples"] - h0["links"]["q"]["samples"]
    t_first = first_time(hs, lambda h: h["links"]["q"]["queue_drops"] > 0)
    figure(capsys, "overload: link q delivered %d samples, dropped %d (%.0f %%); first drop "
           "reported at %.1f s" % (got, drops["q"], 100.0 * drops["q"] / (got + drops["q"]),
                                   t_first))
    assert drops["q"] > max(100, 0.1 * (got + drops["q"])), (drops, got)
    assert drops["a"] == 0 and drops["f"] == 0, drops
    bs = blocks_in(overload, 2.0, fs.OVERLOAD_END - 0.5)
    for b in bs:
        for n in fs.OVERLOAD_NAMES:
            assert not b["sensor_status"][n] & fs.STALE, (b["t"], n)
    for n in fs.OVERLOAD_NAMES:
        with_rows = sum(1 for b in bs if b["rows"][n] >= 1)
        assert with_rows >= 0.9 * len(bs), (n, with_rows, len(bs))


def test_overload_in_registers(overload):
    """The header's samples.dropped and link q's own link.q.dropped grow;
    links a and f drop nothing and every link is up."""
    first, last = overload["polls"][0]["counters"], overload["polls"][-1]["counters"]
    grew = [k for k in last if "drop" in k and last[k] > first.get(k, 0)]
    assert "samples.dropped" in grew and "link.q.dropped" in grew, \
        "no register counts the dropped samples (counters: %s)" % sorted(last)
    assert last["link.a.dropped"] == 0 and last["link.f.dropped"] == 0, last
    assert all(p["links_up"] == {"a": 1, "q": 1, "f": 1} for p in overload["polls"])


def test_overload_in_journal(overload):
    """A line when link q begins to drop samples (with the count), and
    none about links a and f."""
    lines = overload["journal"].splitlines()
    began = [ln for ln in lines if "link q: dropping samples" in ln]
    assert len(began) == 1 and re.search(r"\b\d+ lost\b", began[0]), lines
    assert not any(re.search(r"link [af]: .*drop", ln) for ln in lines), lines


# ---- in user-mode Linux: the wall clock stepped ----
#
# Why UML and not libfaketime: the clock must really be stepped, as
# chrony or an operator's `date -s` steps it: CLOCK_REALTIME jumps for
# every process and for the kernel itself (SO_TIMESTAMPNS stamps of CAN
# frames, realtime timers), CLOCK_MONOTONIC does not.  libfaketime only
# changes what the preloaded process's libc calls return (and with
# DONT_FAKE_MONOTONIC=1 leaves the monotonic clock alone): the kernel's
# own stamps, and any clock read that bypasses libc's wrappers, keep the
# real time, so a mixed-up clock would go unseen.  CLOCK_REALTIME has no
# namespace; inside UML `date -s` steps that kernel's clock only.
# fault_scenario.py refuses to step a clock outside UML.

def steps(uml, what):
    return [s for s in uml["steps"] if s[1] == what]


def test_wall_clock_steps_others_within_3_sigma(uml, capsys):
    assert uml["fkfd_alive"] and uml["fkfd_rc"] == 0
    (t1, _, d1, _, _), (t2, _, d2, _, _) = steps(uml, "clock")
    assert (d1, d2) == (3600.0, -7200.0)
    assert_within(uml, t1 - 1.0, fs.BUSOFF_T[0], capsys, "wall clock +1 h, -2 h")


def test_wall_clock_steps_blocks_carry_on(uml, capsys):
    """The blocks keep their monotonic schedule: none missing, none twice,
    ten a second of the plant's (monotonic) clock as the registers show
    them; every sensor, the CAN ones too (their kernel stamps are
    CLOCK_REALTIME), has rows through both steps and none goes stale."""
    (t1, *_), (t2, *_) = steps(uml, "clock")
    nums = [b["block"] for b in blocks_in(uml, 0, fs.BUSOFF_T[0])]
    assert nums == list(range(nums[0], nums[0] + len(nums))), "blocks missing or repeated"
    polls = polls_in(uml, 0, fs.BUSOFF_T[0])
    p0 = polls[0]
    lag = [p["block"] - p0["block"] - (p["t"] - p0["t"]) / fs.BLOCK for p in polls]
    figure(capsys, "wall clock steps: blocks published vs 10/s of the monotonic clock: "
           "%+.1f .. %+.1f blocks" % (min(lag), max(lag)))
    assert all(abs(x) <= 5 for x in lag), lag
    for b in blocks_in(uml, t1 - 1.0, fs.BUSOFF_T[0]):
        for n in fs.UML_NAMES:
            assert not b["sensor_status"][n] & fs.STALE, (b["t"], n)
    rowless = {n: sum(1 for b in blocks_in(uml, t1 - 0.5, t2 + 1.0) if b["rows"][n] == 0)
               for n in fs.UML_NAMES}
    figure(capsys, "wall clock steps: blocks without a row around them: %s" % rowless)
    # a few rowless blocks are load, not the step: on a loaded 2-core
    # machine the CAN plant inside user-mode Linux was seen 0.4-0.6 s late
    # (4-6 blocks) with no step at all; frames misplaced by a step would
    # leave a sensor without rows for the step's size (tens of blocks) or
    # stale (asserted above)
    assert all(v <= 10 for v in rowless.values()), rowless


def test_wall_clock_steps_in_registers_and_on_lcm(uml, capsys):
    """time.s (registers) and utime (LCM) are the wall clock at
    publication: they step with it, by the step."""
    (t1, _, d1, _, _), (t2, _, d2, _, _) = steps(uml, "clock")

    def offset(rows, lo, hi):
        xs = sorted(wall - t for t, wall in rows if lo <= t < hi)
        assert xs, (lo, hi)
        return xs[len(xs) // 2]
    lcm = uml["utime"]
    regs = [(p["t"], p["time_s"]) for p in uml["polls"]]
    for rows, what in ((lcm, "LCM utime"), (regs, "registers time.s")):
        a, b = offset(rows, 0, t1 - 0.3), offset(rows, t1 + 0.3, t2 - 0.3)
        c = offset(rows, t2 + 0.3, fs.BUSOFF_T[0])
        figure(capsys, "%s stepped by %+.1f s and %+.1f s" % (what, b - a, c - b))
        assert abs(b - a - d1) < 1.0 and abs(c - b - d2) < 1.0, (what, a, b, c)


def test_wall_clock_steps_in_journal(uml):
    """Each step once, with its size (+1 h, then -2 h); and counted in
    the header's clock.steps."""
    lines = [ln for ln in uml["journal"].splitlines()
             if re.search(r"\bclock\b|wall.clock|stepped", ln)]
    sizes = [float(m.group(1)) for ln in lines
             for m in [re.search(r"wall clock stepped by ([-+]\d+\.\d+) s", ln)] if m]
    assert len(sizes) == 2 and abs(sizes[0] - 3600) < 1 and abs(sizes[1] + 7200) < 1, lines
    (t1, *_), (t2, *_) = steps(uml, "clock")
    counts = [(p["t"], p["counters"]["clock.steps"]) for p in uml["polls"]]
    assert all(c == 0 for t, c in counts if t < t1 - 0.5), counts
    assert all(c == 2 for t, c in counts if t > t2 + 1.0), counts


# ---- in user-mode Linux: CAN bus-off ----

def test_bus_off_others_within_3_sigma(uml, capsys):
    lo, hi = fs.BUSOFF_T
    assert_within(uml, lo - 1.0, fs.UML_END - 0.5, capsys, "CAN bus-off")


def test_bus_off_in_registers(uml, capsys):
    lo, hi = fs.BUSOFF_T
    during = polls_in(uml, lo + UML_STALE_SHOWN, hi)
    assert len(during) >= 3
    for p in during:
        for n in ("C1", "C2"):
            assert p["sensor_status"][n] & fs.STALE, (p["t"], n)
        for n in ("L0", "T0", "Lok"):
            assert not p["sensor_status"][n] & fs.STALE, (p["t"], n)
        assert p["flags"] & 1
    after = polls_in(uml, hi + RECOVER, fs.UML_END - 0.5)
    assert after and all(not p["sensor_status"][n] & fs.STALE for p in after
                         for n in ("C1", "C2")), after
    on, off = detect_recover(uml, "C1", fs.STALE, lo, hi, fs.UML_END - 0.5)
    figure(capsys, "CAN bus-off: C1 stale %.1f s after (stale_after %g s), fresh %.1f s after "
           "the restart" % (on, fs.UML_STALE_S, off))
    assert on is not None and on < fs.UML_STALE_S + DETECT and off is not None and off < RECOVER


def test_bus_off_on_lcm(uml):
    """health_t: bus0 disconnected from the bus-off to the restart, an
    exception (error frame) counted for each; link a untouched.  (A
    health message has the counters of when it was sent, a little after
    its block's end: 0.5 s off each edge.)"""
    lo, hi = fs.BUSOFF_T
    before = health_in(uml, 0, lo - 0.5)[-1]["links"]
    during = health_in(uml, lo + 0.5, hi - 0.5)
    after = health_in(uml, hi + 1.0, fs.UML_END - 0.5)
    assert before["bus0"]["link_connected"] == 1
    assert during and all(h["links"]["bus0"]["link_connected"] == 0 for h in during)
    assert after and all(h["links"]["bus0"]["link_connected"] == 1 for h in after)
    assert after[-1]["links"]["bus0"]["exceptions"] - before["bus0"]["exceptions"] == 2
    assert all(h["links"]["a"]["link_connected"] == 1 for h in during)


def test_bus_off_in_journal(uml):
    lines = journal_lines(uml, "bus0")
    assert any("bus-off" in ln for ln in lines), lines


def test_bus_restart_in_journal(uml):
    lines = journal_lines(uml, "bus0")
    assert any("restarted" in ln for ln in lines), lines
