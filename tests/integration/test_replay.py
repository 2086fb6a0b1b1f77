"""fkfd --replay on hostile input, and what a restart does to the
recordings (issue 10, defects 2, 3, 4).

(a) A damaged LCM log (a data length of 0x7fffffff, which crashed fkfd
    inside liblcm; one flipped byte in a time) is reported with file,
    event and byte offset, never a crash: plain and ASan+UBSan builds.
(b) A time jump in a samples CSV (9e9 s: 272 MB in 10 s before) is
    skipped as one gap, said with FILE:LINE; a time beyond int64
    nanoseconds is refused with FILE:LINE (and no UBSan report).
(c) Start, record, stop, start again: the first run's --record CSV and
    its file://...?mode=w LCM log are still there, byte for byte, under
    a timestamped name, and each replays on its own; a mode=a log holds
    both runs and stays readable by the independent decoder.

Every fkfd run is bounded by a timeout; the daemon talks to plantsim on
127.0.0.1 only.  A missing binary fails the test.
"""

import glob
import os
import struct
import subprocess

import pytest

import lcmrun
import plantrun as pr
from plantrun import fkfdrun

SAN_FKFD = os.path.join(pr.BUILD, "san", "fkfd")
BUILDS = {"plain": pr.FKFD, "san": SAN_FKFD}
TIMEOUT = 120  # s, for one replay: a bounded one takes well under a second
SAN_MARKS = ("AddressSanitizer", "runtime error", "LeakSanitizer", "UndefinedBehavior")


def replay(fkfd, conf, src, out, *extra):
    r = subprocess.run([pr.need(fkfd), "-c", conf, "--replay", src, "--output", out]
                       + list(extra), capture_output=True, text=True, timeout=TIMEOUT)
    for m in SAN_MARKS:
        assert m not in r.stderr, "sanitizer report:\n" + r.stderr
    return r


def rows(path):
    with open(path) as f:
        return sum(1 for _ in f) - 1


def tank_conf(tmp_path, more=()):
    pa, pb, ps = pr.free_ports(3)
    conf = tmp_path / "tank.conf"
    conf.write_text(fkfdrun.tank_config(pa, pb, ps, more=list(more)))
    return str(conf), (pa, pb, ps)


# ---- (a) damaged LCM logs ----

def samples_log(path, classes, blocks=10):
    """An LCM log of fkf.samples_t for blocks 0..blocks-1 (L0 and T0 in
    each), written by PyPI's lcm, encoded by lcm-gen's Python: nothing of
    fkfd's.  The byte offset of every event."""
    cls = classes["samples_t"]
    log = lcmrun.lcm.EventLog(path, "w", overwrite=True)
    offsets, at = [], 0
    for k in range(blocks):
        m = cls()
        m.utime, m.block_index, m.n = 1700000000000000 + k, k, 2
        m.t_ns = [k * 100000000 + 10000000, k * 100000000 + 20000000]
        m.sensor = ["L0", "T0"]
        m.value = [2.0 + 0.001 * k, 60.0 - 0.01 * k]
        data = m.encode()
        log.write_event(m.utime, "FKF_SAMPLES", data)
        offsets.append(at)
        at += 28 + len("FKF_SAMPLES") + len(data)
    log.close()
    return offsets


@pytest.fixture(scope="module")
def classes(tmp_path_factory):
    return lcmrun.generate_types(str(tmp_path_factory.mktemp("lcmgen")))


@pytest.mark.parametrize("build", sorted(BUILDS))
def test_damaged_lcm_log_is_reported_not_a_crash(build, classes, tmp_path):
    conf, _ = tank_conf(tmp_path, ['lcm = { publish_samples = true; };'])
    log = str(tmp_path / "run.lcmlog")
    offsets = samples_log(log, classes)
    good = str(tmp_path / "good.csv")
    r = replay(BUILDS[build], conf, log, good)
    assert r.returncode == 0, r.stderr
    assert rows(good) == 10

    # event 3's data length 0x7fffffff: skipped (and said), the rest replayed
    with open(log, "rb") as f:
        data = bytearray(f.read())
    bad = bytearray(data)
    bad[offsets[3] + 24:offsets[3] + 28] = struct.pack(">i", 0x7fffffff)
    damaged = str(tmp_path / "damaged.lcmlog")
    with open(damaged, "wb") as f:
        f.write(bad)
    out = str(tmp_path / "damaged.csv")
    r = replay(BUILDS[build], conf, damaged, out)
    assert r.returncode == 0, "exit %d (a crash is < 0):\n%s" % (r.returncode, r.stderr)
    assert ("%s: event 3 at byte offset %d: data length 2147483647 not in 0..268435456"
            % (damaged, offsets[3])) in r.stderr, r.stderr
    assert "1 damaged events skipped" in r.stderr and "1 blocks missing" in r.stderr
    assert rows(out) == 10  # block 3 estimated without its samples

    # the top byte of event 5's first time flipped: refused where it is
    bad = bytearray(data)
    t_at = offsets[5] + 28 + len("FKF_SAMPLES") + 8 + 8 + 8 + 4
    bad[t_at] ^= 0x01
    with open(damaged, "wb") as f:
        f.write(bad)
    r = replay(BUILDS[build], conf, damaged, out)
    assert r.returncode == 3, r.stderr
    assert ("%s: event 5 at byte offset %d on FKF_SAMPLES: sample 0 at 72057594.547927936 s is "
            "not in block 5" % (damaged, offsets[5])) in r.stderr, r.stderr


# ---- (b) times in a samples CSV ----

@pytest.mark.parametrize("build", sorted(BUILDS))
def test_time_jump_is_one_gap(build, tmp_path):
    conf, _ = tank_conf(tmp_path)
    src = tmp_path / "jump.csv"
    lines = ["time,sensor,value"]
    lines += ["%.2f,L0,2.0" % (0.05 + 0.1 * k) for k in range(10)]
    lines += ["%.2f,L0,2.1" % (9e9 + 0.05 + 0.1 * k) for k in range(10)]
    src.write_text("\n".join(lines) + "\n")
    out = str(tmp_path / "out.csv")
    r = replay(BUILDS[build], conf, str(src), out)
    assert r.returncode == 0, r.stderr
    assert rows(out) == 20, "the gap was written block by block"
    assert "%s:12: a gap of 8999999999.100 s without samples" % src in r.stderr, r.stderr
    assert "beyond --max-gap 3600 s): its 89999999990 blocks skipped" in r.stderr, r.stderr

    # within --max-gap: block by block, as live
    r = replay(BUILDS[build], conf, str(src), out, "--max-gap", "1e9")
    assert r.returncode == 0 and rows(out) == 20  # 9e9 s is beyond 1e9 too
    src.write_text("\n".join(lines[:11] + ["%.2f,L0,2.1" % (30.05 + 0.1 * k)
                                           for k in range(10)]) + "\n")
    r = replay(BUILDS[build], conf, str(src), out, "--max-gap", "60")
    assert r.returncode == 0 and rows(out) == 310, r.stderr
    r = replay(BUILDS[build], conf, str(src), out, "--max-gap", "10")
    assert r.returncode == 0 and rows(out) == 20, r.stderr

    # beyond int64 nanoseconds (UBSan saw a signed overflow here once)
    for t in ("9999999999", "9223372036.854775808"):
        src.write_text("time,sensor,value\n0.05,L0,2\n%s,L0,2\n" % t)
        r = replay(BUILDS[build], conf, str(src), out)
        assert r.returncode == 3
        assert ('%s:3: time "%s" beyond what int64 nanoseconds hold' % (src, t)) in r.stderr, \
            r.stderr
    r = subprocess.run([BUILDS[build], "-c", conf, "--replay", str(src), "--output", out,
                        "--max-gap", "-1"], capture_output=True, text=True, timeout=TIMEOUT)
    assert r.returncode == 2 and "--max-gap" in r.stderr


# ---- (d) reconciled and substituted values in the replay CSV (issue 11) ----

def test_replay_csv_has_reconciled_and_substituted(tmp_path):
    """A samples CSV of the tank (no noise on the references, a fixed-seed
    noise on the others) with L1 stuck from 8 s to 14 s and T1 silent from
    10 s to 13 s: the replay CSV has <s>.reconciled and <s>.reconciled.sd
    after <s>.corrected.sd; where L1's reading is rejected or faulty and
    where T1 is stale, corrected and its sd are the reconciled ones and
    status has 32 (substituted), within 3 sd of the truth; elsewhere a
    good sensor's corrected is its own reading (not the reconciled one)."""
    import csv
    import math
    import random
    conf, _ = tank_conf(tmp_path)
    rnd = random.Random(11)

    def level(t):
        return 2.0 + 0.3 * math.sin(2 * math.pi * t / 20.0)

    def temp(t):
        return 60.0 + 3.0 * math.sin(2 * math.pi * t / 30.0)

    lines = ["time,sensor,value"]
    stuck = None
    for k in range(200):
        t = 0.05 + 0.1 * k
        l1 = level(t) + 0.05 + rnd.gauss(0, 0.01)
        if 8.0 <= t < 14.0:
            stuck = l1 if stuck is None else stuck
            l1 = stuck
        lines += ["%.2f,L0,%.6f" % (t, level(t)), "%.2f,L1,%.6f" % (t, l1),
                  "%.2f,L2,%.6f" % (t, level(t) - 0.08 + rnd.gauss(0, 0.01)),
                  "%.2f,T0,%.6f" % (t, temp(t))]
        if not 10.0 <= t < 13.0:
            lines.append("%.2f,T1,%.6f" % (t, temp(t) + 1.5 + rnd.gauss(0, 0.2)))
    src = tmp_path / "stuck.csv"
    src.write_text("\n".join(lines) + "\n")
    out = str(tmp_path / "out.csv")
    r = replay(pr.FKFD, conf, str(src), out)
    assert r.returncode == 0, r.stderr
    with open(out) as f:
        header = f.readline().strip().split(",")
        f.seek(0)
        table = list(csv.DictReader(f))
    for s in ("L0", "L1", "L2", "T0", "T1"):
        i = header.index(s + ".corrected.sd")
        assert header[i + 1:i + 3] == [s + ".reconciled", s + ".reconciled.sd"], header
    assert len(table) == 200
    subst = {"L1": 0, "T1": 0}
    for row in table:
        t = float(row["time"])  # the block's end
        truth = {"L1": level(t), "T1": temp(t), "L2": level(t)}
        for s in ("L1", "T1", "L2"):
            st = int(row[s + ".status"])
            cor, sd = float(row[s + ".corrected"]), float(row[s + ".corrected.sd"])
            rec, rsd = float(row[s + ".reconciled"]), float(row[s + ".reconciled.sd"])
            assert rsd > 0 and math.isfinite(rec), (t, s, row)
            if st & 32:
                assert st & (1 | 2 | 4 | 8), (t, s, st)  # a reason is given
                assert (cor, sd) == (rec, rsd), (t, s, cor, rec)
                assert abs(cor - truth[s]) < 3 * sd, (t, s, cor, sd, truth[s])
                subst[s] = subst.get(s, 0) + 1
            else:
                assert not st & (1 | 2 | 4 | 8), (t, s, st)
                assert cor != rec, (t, s)
        if 9.0 <= t < 14.0:  # the stuck L1, once found
            assert int(row["L1.status"]) & 32 or t < 10.0, (t, row["L1.status"])
        if 10.5 <= t < 13.0:  # T1 stale after 0.3 s
            assert int(row["T1.status"]) & (1 | 32) == 1 | 32, (t, row["T1.status"])
    print("substituted blocks:", subst)
    assert subst["L1"] >= 40 and subst["T1"] >= 25, subst


# ---- (c) restarts ----

def run_once(stack, conf, ports, record, blocks=15):
    daemon, reader = stack.serve_fkfd(conf, ports[2], record=record, blocks=blocks)
    reader.close()
    assert daemon.stop() == 0, "fkfd did not exit cleanly:\n" + daemon.text()
    stack.procs.remove(daemon)
    return daemon.text()


def test_restart_keeps_record_and_lcm_log(stack, tmp_path):
    log = str(tmp_path / "run.lcmlog")
    conf, ports = tank_conf(tmp_path, ['lcm = { enabled = true; url = "file://%s?mode=w"; '
                                       'publish_samples = true; queue_blocks = 4096; };' % log])
    plant = tmp_path / "truth.conf"
    plant.write_text(fkfdrun.tank_plant())
    stack.serve_plant(conf, str(plant), ports[:2])
    record = str(tmp_path / "samples.csv")

    run_once(stack, conf, ports, record)
    first = {p: open(p, "rb").read() for p in (record, log)}
    assert len(first[record]) > 100 and len(first[log]) > 1000
    text = run_once(stack, conf, ports, record)

    for path, before in first.items():
        kept = sorted(glob.glob(path + ".*Z"))
        assert len(kept) == 1, "%s: rotated copies %s" % (path, kept)
        with open(kept[0], "rb") as f:
            assert f.read() == before, "%s: the first run's copy differs" % kept[0]
        assert "kept as %s" % kept[0] in text, text
        # the second run wrote its own, from its start
        with open(path, "rb") as f:
            now = f.read()
        assert now != before and len(now) > 0
    with open(record) as f:
        assert f.readline() == "time,sensor,value\n"

    # each run replays on its own
    for src in sorted(glob.glob(record + ".*Z")) + sorted(glob.glob(log + ".*Z")) + [record, log]:
        r = replay(pr.FKFD, conf, src, str(tmp_path / "replay.csv"))
        assert r.returncode == 0, "%s: %s" % (src, r.stderr)
        assert rows(str(tmp_path / "replay.csv")) >= 10


def test_appended_lcm_log_keeps_both_runs(stack, tmp_path):
    """mode=a: liblcm appends ("ab"); the log stays readable by PyPI's lcm
    (the independent decoder) with both runs in it, event numbers
    restarting at 0; fkfd's replay takes one run at a time and says so."""
    log = str(tmp_path / "run.lcmlog")
    conf, ports = tank_conf(tmp_path, ['lcm = { enabled = true; url = "file://%s?mode=a"; '
                                       'publish_samples = true; queue_blocks = 4096; };' % log])
    plant = tmp_path / "truth.conf"
    plant.write_text(fkfdrun.tank_plant())
    stack.serve_plant(conf, str(plant), ports[:2])
    run_once(stack, conf, ports, None)
    with open(log, "rb") as f:
        first = f.read()
    n_first = len(lcmrun.raw_events(log))
    run_once(stack, conf, ports, None)
    with open(log, "rb") as f:
        assert f.read(len(first)) == first, "the first run's events changed"
    events = lcmrun.raw_events(log)
    assert len(events) > n_first + 10
    assert not glob.glob(log + ".*Z"), "mode=a rotated"
    r = replay(pr.FKFD, conf, log, str(tmp_path / "replay.csv"))
    assert r.returncode == 3 and "two fkfd runs in one log" in r.stderr, r.stderr
