"""fkfd under a real systemd: tests/systemd/systemd-run boots user-mode
Linux with systemd as PID 1 on the host's root (read-only, an overlay on a
tmpfs over it), and systemd_scenario.py runs the scenarios inside.

First the harness itself (a command under systemd, its exit status and
streams carried out, the host untouched, the timeout, the failure when
user-mode Linux is missing).  Then three boots, each one scenario run once
per module and shared by its tests (a boot costs about 10 s):

  service: a. active only after READY; b. a reload with a broken
           configuration keeps the old one; d. SIGSTOP -> the watchdog
           kills, Restart= restarts; g. fkfd.socket serves port 502
  persist: e. kill -9 -> restarted, calibrations restored; c. a reload
           that adds a sensor keeps the others' calibrations; e again
           after that reload; f. systemctl stop writes the final checkpoint
  plant:   the unit doing fkfd's job with every kind of link at once:
           Modbus TCP and RTU, CAN on vcan0, LCM on udpm, the Modbus
           server, the state file
  deb:     `make deb`'s package installed with dpkg -i and used: the
           template refused, a real configuration served, man -w, purge

The installation is `make install DESTDIR=...` copied into the machine's
root; the plant simulator serves on its loopback.  Never skipped: without
user-mode Linux or systemd, systemd-run fails with what to install.
"""

import json
import os
import re
import shutil
import signal
import subprocess
import time

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SYSTEMD_RUN = os.path.join(ROOT, "tests", "systemd", "systemd-run")
PY = os.path.join(ROOT, "build", "venv", "bin", "python")
SCENARIO = os.path.join(ROOT, "tests", "integration", "systemd_scenario.py")
MODE_LINE = re.compile(r"^systemd-run: inside user-mode Linux \S+, systemd as PID 1$", re.M)
PID1_LINE = re.compile(r"^systemd-run: PID 1 is systemd, systemd (\S+), system (\S+) after ", re.M)
CONF = "/etc/fkfd/fkfd.conf"
STATE_DIR = "/var/lib/fkfd"
STATE = "/var/lib/fkfd/fkfd.state"
PRIOR = {"L1": 0.2, "L2": 0.2, "T1": 5.0, "L3": 0.3}
CALIBRATED = ("L1", "L2", "T1")


def systemd_run(args, timeout, env=None):
    """systemd-run --timeout timeout ARGS: (status, stdout, stderr, seconds)."""
    cmd = [SYSTEMD_RUN, "--timeout", str(timeout)] + list(args)
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        out, err = proc.communicate(timeout=timeout + 30)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGTERM)    # systemd-run kills UML and cleans up
        try:
            out, err = proc.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
        raise AssertionError("systemd-run did not finish in %d s: %r\n%s\n%s"
                             % (timeout + 30, cmd, out, err))
    return proc.returncode, out, err, time.monotonic() - t0


def under_systemd(err):
    """The lines saying where it ran: user-mode Linux, systemd as PID 1.
    They also go to build/test-results/where.log, which tools/run-tests.sh
    prints: CI's output shows that the systemd was real."""
    mode = MODE_LINE.search(err)
    assert mode, "no 'systemd-run: inside user-mode Linux' line:\n" + err
    m = PID1_LINE.search(err)
    assert m, "no 'systemd-run: PID 1 is systemd' line:\n" + err
    results = os.path.join(ROOT, "build", "test-results")
    if os.path.isdir(results):
        with open(os.path.join(results, "where.log"), "a") as f:
            f.write("%s\n%s\n" % (err[mode.start():].splitlines()[0],
                                    err[m.start():].splitlines()[0]))
    return m


# ---- the harness ----

def test_harness_runs_a_command_under_systemd(tmp_path):
    script = r"""
echo to-stdout; echo to-stderr >&2
echo "PID1 $(cat /proc/1/comm)"
echo "VERSION $(systemctl show -p Version --value)"
echo "STATE $(systemctl is-system-running)"
echo "UNITS $(systemctl list-units --type=service --state=running --plain --no-legend | wc -l)"
touch /etc/systemd-run-probe && echo "ETC written"
echo inside >"$OUT/written"
exit 7
"""
    env = dict(os.environ, OUT=str(tmp_path))
    rc, out, err, took = systemd_run(["--bind", str(tmp_path), "--", "bash", "-c", script], 120,
                                     env=env)
    m = under_systemd(err)
    assert rc == 7, (out, err)
    lines = out.splitlines()
    assert lines[0] == "to-stdout" and "to-stderr" in err.splitlines(), (out, err)
    assert "PID1 systemd" in lines, out
    # the host's own systemd package, running as PID 1 in there
    host = subprocess.run(["systemctl", "--version"], capture_output=True, text=True).stdout
    assert "VERSION %s" % m.group(1) in lines and m.group(1) in host.splitlines()[0], (out, host)
    assert m.group(2) in ("running", "degraded") and "STATE %s" % m.group(2) in lines, (out, err)
    assert "ETC written" in lines
    # what it wrote went to the overlay, but the --bind folder is the host's
    assert not os.path.exists("/etc/systemd-run-probe")
    assert (tmp_path / "written").read_text() == "inside\n"
    assert took < 90, took


def test_harness_timeout_kills_the_run():
    rc, out, err, took = systemd_run(["--", "sleep", "600"], 5)
    assert MODE_LINE.search(err), err
    assert rc == 124, (rc, out, err)
    assert "timed out after 5 s" in err, err
    assert took < 25, took


def test_harness_without_uml_fails_with_status_2(tmp_path):
    marker = tmp_path / "ran"
    env = dict(os.environ, SYSTEMD_RUN_UML=str(tmp_path / "no-such-linux.uml"))
    rc, out, err, _ = systemd_run(["--", "touch", str(marker)], 20, env=env)
    assert rc == 2, (rc, out, err)
    assert "apt-get install user-mode-linux kmod systemd" in err, err
    assert not marker.exists()


def test_harness_writes_through_test_folders_only(tmp_path):
    for bad in ("/etc", "/", "/work/../etc", str(tmp_path / "missing")):
        rc, out, err, took = systemd_run(["--bind", bad, "--", "true"], 20)
        assert rc == 2 and "--bind" in err and took < 10, (bad, rc, err)


# ---- the scenarios ----

class Boot:
    def __init__(self, name, rc, out, err, seconds, findings):
        self.name, self.rc, self.out, self.err = name, rc, out, err
        self.seconds, self.findings = seconds, findings

    def part(self, name):
        """The findings of one part, which must have run to its end."""
        assert self.findings is not None, "scenario %s wrote no findings (exit %s):\n%s\n%s" % (
            self.name, self.rc, self.out[-3000:], self.err[-6000:])
        assert "error" not in self.findings, "scenario %s failed:\n%s\n%s" % (
            self.name, self.findings["error"], self.err[-3000:])
        p = self.findings["parts"].get(name)
        assert p is not None, "scenario %s has no part %s: %s" % (
            self.name, name, sorted(self.findings["parts"]))
        assert "error" not in p, "%s/%s failed:\n%s\n--- fkfd's journal:\n%s" % (
            self.name, name, p["error"], p.get("journal", ""))
        return p


def boot(name, tmp_path_factory, timeout=180):
    """One systemd-run boot running scenario name: a Boot."""
    out = tmp_path_factory.mktemp("systemd-" + name)
    dest = out / "root"
    r = subprocess.run(["make", "-s", "install", "DESTDIR=%s" % dest], cwd=ROOT,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, "make install: " + r.stdout + r.stderr
    rc, so, se, took = systemd_run(["--bind", str(out), "--", PY, SCENARIO, name, str(dest),
                                    str(out)], timeout)
    under_systemd(se)
    path = out / "findings.json"
    findings = json.loads(path.read_text()) if path.exists() else None
    return Boot(name, rc, so, se, took, findings)


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    return boot("service", tmp_path_factory)


@pytest.fixture(scope="module")
def persist(tmp_path_factory):
    return boot("persist", tmp_path_factory)


@pytest.fixture(scope="module")
def plant(tmp_path_factory):
    return boot("plant", tmp_path_factory, timeout=90)


@pytest.fixture(scope="module")
def deb(tmp_path_factory, made_deb):
    """make deb (conftest's made_deb, copied into a folder the boot binds:
    the machine's /tmp is its own), then one boot that installs it with
    dpkg -i and uses it."""
    out = tmp_path_factory.mktemp("systemd-deb")
    made_deb.check()
    made = made_deb.seconds
    arch = subprocess.run(["dpkg", "--print-architecture"], capture_output=True,
                          text=True).stdout.strip()
    built = sorted((made_deb.build / "deb").glob("fkfd_*_%s.deb" % arch))
    assert len(built) == 1, os.listdir(str(made_deb.build / "deb"))
    debs = [out / built[0].name]
    shutil.copyfile(str(built[0]), str(debs[0]))
    rc, so, se, took = systemd_run(["--bind", str(out), "--", PY, SCENARIO, "deb", str(debs[0]),
                                    str(out)], 90)
    under_systemd(se)
    path = out / "findings.json"
    findings = json.loads(path.read_text()) if path.exists() else None
    b = Boot("deb", rc, so, se, took, findings)
    b.deb, b.make_seconds = debs[0], made
    return b


def journal_has(p, pattern):
    rx = re.compile(pattern)
    lines = [m if isinstance(m, str) else m[1] for m in p.get("journal", [])]
    return [ln for ln in lines if rx.search(ln)]


def test_active_only_after_ready(service):
    """a. During `systemctl start` the unit is "activating" while fkfd
    serves no block yet, and "active" only once a block is served (READY
    after the first block); STATUS names the links."""
    p = service.part("ready")
    s = p["samples"]
    assert p["start_rc"] == 0, p["start_stderr"]
    states = [x[2] for x in s]
    assert "activating" in states, s
    first = states.index("activating")
    assert set(states[:first]) <= {"inactive"} and set(states[first:]) <= {"activating", "active"}, s
    assert states[-1] == "active", s
    # activating while no block is served (busy before the first block, or
    # not listening yet)
    waiting = [x for x in s if x[2] == "activating" and not isinstance(x[1], int)
               and not isinstance(x[3], int)]
    assert waiting, s
    # active: READY came, so a block was there before it
    for x in s:
        if x[2] == "active":
            assert isinstance(x[3], int) and x[3] >= 1, (x, s)
    assert p["show"]["ActiveState"] == "active", p["show"]
    # READY no sooner than the first block (1 s after start)
    assert p["ready_after_exec"] >= 0.9 * p["block_period"], p["ready_after_exec"]
    assert isinstance(p["block_after"], int) and p["block_after"] >= 1, p["block_after"]
    text = p["status_text"]
    assert re.search(r"\blinks?\b", text) and ("dead" in text or "2/3" in text), text


def test_reload_with_a_broken_config_keeps_running(service):
    """b. systemctl reload with a broken configuration: the same process
    keeps running with the old one, and the journal names FILE:LINE."""
    p = service.part("reload_broken")
    b, a = p["before"], p["after"]
    assert a["active"] == "active" and a["pid"] == b["pid"] and a["restarts"] == b["restarts"], p
    assert a["snapshot_block"] >= b["snapshot_block"] + 2, p      # still estimating
    assert a["n_sensors"] == 6, a                                  # the old map
    assert p["line"], "no journal line naming %s:%d (%s); systemctl reload: exit %s %s\n%s" % (
        CONF, p["broken_line"], p["broken_text"], p["reload_rc"], p["reload_stderr"],
        "\n".join(p["journal"]))


def test_watchdog_kills_and_restarts_a_stopped_fkfd(service):
    """d. SIGSTOP: fkfd stops feeding the watchdog (WatchdogSec=2s in the
    test's drop-in); systemd kills it and Restart= starts a new one."""
    p = service.part("watchdog")
    b, a = p["before"], p["after"]
    assert b["watchdog"] == "2s", b
    assert a["restarts"] == b["restarts"] + 1, p["timeline"]
    assert a["pid"] != b["pid"] and not a["old_alive"] and a["active"] == "active", p
    assert a["block"] >= 1, a
    fired = [t for t, m in p["journal"] if "Watchdog timeout" in m]
    assert fired, p["journal"]
    assert 1.8 <= fired[0] <= 6.0, (fired, p["journal"])
    assert any("result 'watchdog'" in m for _, m in p["journal"]), p["journal"]


def test_socket_activation_serves_port_502(service):
    """g. fkfd.socket (ListenStream=502) starts fkfd.service on the first
    connection; fkfd serves its registers on 502 with no capability."""
    p = service.part("socket")
    assert p["start_rc"] == 0 and p["socket_active"] == "active", p
    assert p["service_before"] == "inactive", p        # started by the connection
    assert isinstance(p["first_block"], int) and p["first_block"] >= 1, p
    assert p["snapshot"]["magic"] == 0x464B and p["snapshot"]["n_sensors"] == 6, p["snapshot"]
    assert p["service_after"] == "active", p
    assert p["caps"]["CapEff"] == "0000000000000000", p["caps"]
    assert p["caps"]["CapPrm"] == "0000000000000000", p["caps"]
    assert p["uid"][0] != "0", p["uid"]


def test_first_start_without_a_state(persist):
    """The first start finds no checkpoint (and says so); the biases are
    learnt within 10 s; checkpoints appear in the StateDirectory."""
    p = persist.part("start")
    assert journal_has({"journal": p["journal_start"]},
                       r"^state: none (usable )?in /var/lib/fkfd: starting from the priors"), \
        p["journal_start"]
    for s in CALIBRATED:
        assert p["cal"][s][1] < 0.2 * PRIOR[s], (s, p["cal"])
    assert "fkfd.state" in (p["state_files"] or []), p["state_files"]


def cal_continues(before, after, names):
    """Each sensor's offset and its sd go on (a reset to the prior would
    give sd of the prior, or the few-blocks sd, many times larger).  A
    sensor that has not learnt much yet (L3, noisy and added late: its sd
    still near its prior) can only be held to going on."""
    for s in names:
        b0, sd0, _ = before[s]
        b1, sd1, _ = after[s]
        assert sd1 <= 1.5 * sd0, "%s: sd %g -> %g" % (s, sd0, sd1)
        if s in CALIBRATED:
            assert sd1 < 0.2 * PRIOR[s], "%s: sd %g -> %g (prior %g)" % (s, sd0, sd1, PRIOR[s])
        assert abs(b1 - b0) <= 5 * max(sd0, sd1), "%s: offset %g -> %g (sd %g)" % (s, b0, b1, sd0)


def test_reload_adding_a_sensor_keeps_calibrations(persist):
    """c. A reload that adds sensor L3: the same process goes on, the old
    sensors' offsets and sd continue, L3 starts at its prior."""
    persist.part("start")
    p = persist.part("reload_add")
    assert p["after"]["pid"] == p["before"]["pid"], p
    assert re.search(r"^reload: 5 sensors kept, 1 added, 0 removed", p["line"]), p["line"]
    cal_continues(p["before"]["cal"], p["after"]["cal"], CALIBRATED)
    b, sd, _ = p["after"]["cal"]["L3"]
    assert 0.85 * PRIOR["L3"] <= sd <= 1.001 * PRIOR["L3"], ("L3 sd", sd)
    assert abs(b) < 0.25, ("L3 offset", b)


def restored(p, sensors):
    """kill -9 (part p): restarted by systemd, the last periodic
    checkpoint restored: the block counter and the offsets and their sd
    go on, not back at the priors."""
    b, a = p["before"], p["after"]
    assert a["restarts"] == b["restarts"] + 1 and a["pid"] != b["pid"], p
    lines = [ln for ln in p["state_lines"] if ln.startswith("state: restored")]
    assert lines, p["journal"]
    m = re.match(r"state: restored (\d+) sensors from %s \(saved ([0-9.]+) s ago[;)]"
                 % re.escape(STATE), lines[0])
    assert m, lines[0]
    assert int(m.group(1)) == sensors, lines[0]
    # no more than one checkpoint interval lost (1 s) plus the restart
    assert float(m.group(2)) <= 1.0 + p["restarted_after"] + 2.0, (lines[0], p["restarted_after"])
    # the block counter goes on from the checkpoint (1 s = 10 blocks)
    assert a["block"] >= b["block"] - 15, ("block counter", b["block"], a["block"])
    cal_continues(b["cal"], a["cal"], sorted(b["cal"]))


def test_kill9_restores_calibrations(persist):
    """e. kill -9: systemd restarts fkfd, which restores its checkpoint."""
    persist.part("start")
    restored(persist.part("kill9"), 5)


def test_kill9_after_a_reload_restores_calibrations(persist):
    """e after c: the checkpoints written after a reload that added a
    sensor restore as well (all six sensors' calibrations)."""
    persist.part("reload_add")
    p = persist.part("kill9_after_reload")
    assert sorted(p["before"]["cal"]) == ["L1", "L2", "L3", "T1"], p["before"]
    restored(p, 6)


def test_stop_writes_the_final_checkpoint(persist):
    """f. systemctl stop: fkfd writes its checkpoint on the way out (a
    new fkfd.state written during the stop, the previous one kept, a
    journal line), and `fkfd --state` shows what it holds."""
    persist.part("start")
    p = persist.part("stop")
    assert p["stop_rc"] == 0 and p["after"]["active"] in ("inactive", "failed"), p
    st, prev = p["after"]["state"], p["after"]["prev"]
    assert st and prev, p["after"]
    w0, w1 = p["stop_window"]
    assert w0 - 0.01 <= st["mtime"] <= w1 + 0.01, (st, p["stop_window"])
    if p["before"]["state"]:
        assert st["sha256"] != p["before"]["state"]["sha256"], p
    assert journal_has(p, r"^state: saved %s at stop" % re.escape(STATE)), p["journal"]
    show = p["show_state"]
    assert show["rc"] == 0, show
    for s in CALIBRATED:
        assert s in show["stdout"], show["stdout"]


def test_the_unit_does_its_job_with_every_kind_of_link(plant):
    """plant: the installed unit (its one drop-in: DeviceAllow=char-pts,
    the test's RTU line being a pty) with Modbus TCP links a and b to
    plantsim, Modbus RTU link r (plantsim on a socat pty), CAN link bus0 on
    vcan0 (sensor C1 fed by cansend), LCM on udpm and checkpoints in the
    StateDirectory: active, STATUS says all 4 links up, the registers show
    the CAN and the RTU sensors' values, FKF_ESTIMATE arrives over LCM,
    fkfd.state is written."""
    p = plant.part("links")
    assert p["active"] == "active" and p["show"]["NRestarts"] == "0", (p["active"], p["show"])
    assert p["show"]["StateDirectory"] == "fkfd", p["show"]
    # the one drop-in: the pty of the test's RTU line
    assert p["show"]["DropInPaths"].split() == ["/etc/systemd/system/fkfd.service.d/test.conf"], \
        p["show"]
    assert "char-pts rw" in p["device_allow"] and "char-ttyS rw" in p["device_allow"], \
        p["device_allow"]
    for line in ("modbus a: connected", "modbus b: connected", "modbus r: connected",
                 "can bus0: listening on vcan0"):
        assert line in p["journal"], (line, p["journal"])
    assert any(m.startswith("lcm: udpm://239.255.76.67:7667?ttl=0 on FKF_ESTIMATE")
               for m in p["journal"]), p["journal"]
    assert re.search(r"\blinks up 4/4\b", p["status_text"]), p["status_text"]
    assert re.search(r"\blinks up 4/4\b", p["show"]["StatusText"]), p["show"]
    assert p["n_sensors"] == 7, p["n_sensors"]
    sensors = p["sensors"]
    # C1: cansend 181#D204, 1234 * 0.001
    assert p["can_sent"] > 0 and p["can_failed"] == 0, (p["can_sent"], p["can_failed"])
    assert abs(sensors["C1"]["raw"] - 1.234) < 1e-4, sensors["C1"]
    assert not sensors["C1"]["status"] & 1, sensors["C1"]          # not stale
    # L3 over RTU: the tank's level (as L1 sees it over TCP) plus its bias
    assert not sensors["L3"]["status"] & 1, sensors["L3"]
    assert abs(sensors["L3"]["raw"] - sensors["L1"]["raw"]) < 0.3, sensors
    assert p["lcm_messages"] >= 20, p["lcm_messages"]
    assert "fkfd.state" in (p["state_files"] or []), p["state_files"]
    assert p["state"] and p["state"]["size"] > 0, p["state"]
    assert plant.seconds <= 40, ("the plant boot took %.1f s" % plant.seconds)


def test_the_package_installs_runs_and_purges(deb):
    """deb: `make deb`'s package installed with dpkg -i on a real system
    (the machine's overlay root, where every dependency is): fkfd
    --version, the unit installed and disabled; systemctl start refuses
    the packaged template with its one line, no restart; a real
    configuration (plantsim on loopback) -> active, the registers read
    with pymodbus, `fkfd --state` after the stop prints the sensors;
    man -w finds fkfd.conf(5); dpkg --purge removes fkfd and /var/lib/fkfd."""
    p = deb.part("dpkg_install")
    assert not p["missing"], "dpkg -i: missing dependencies %s:\n%s" % (p["missing"], p["output"])
    assert p["rc"] == 0, p["output"]
    ver = re.search(r"_([^_]+)_[^_]+\.deb$", deb.deb.name).group(1)
    assert p["version"]["rc"] == 0 and p["version"]["stdout"].split()[:2] == ["fkfd", ver], \
        p["version"]
    assert p["is_enabled"] == "disabled" and p["is_active"] == "inactive", p
    assert p["show"]["LoadState"] == "loaded", p["show"]
    assert p["show"]["FragmentPath"].endswith("/system/fkfd.service"), p["show"]
    assert p["show"]["FragmentPath"] != "/etc/systemd/system/fkfd.service", p["show"]
    assert "path=/usr/sbin/fkfd" in p["show"]["ExecStart"], p["show"]
    assert p["conf"] and "template = true;" in p["conf"].splitlines(), p["conf"]

    p = deb.part("template")
    assert p["start_rc"] != 0, p
    assert p["active"] == "failed" and p["show"]["NRestarts"] == "0", (p["active"], p["show"])
    assert p["show"]["ExecMainStatus"] == "1", p["show"]
    assert p["template_line"] and p["expected"] in p["journal"], (p["expected"], p["journal"])
    assert p["expected"] in p["journalctl"].splitlines(), p["journalctl"]
    fkfd_lines = [m for m in p["journal"] if "template" in m and "fkfd.conf" in m]
    assert fkfd_lines == [p["expected"]], p["journal"]

    p = deb.part("configured")
    assert p["start_rc"] == 0 and p["active"] == "active", p
    # the tank: references L0 and T0, calibrated L1, L2 and T1
    names = ["L0", "L1", "L2", "T0", "T1"]
    assert p["magic"] == 0x464B and p["n_sensors"] == 5 and p["block"] >= 20, p
    assert sorted(p["sensors"]) == names, p["sensors"]
    assert all(isinstance(v, float) and v > 0 for v in p["sensors"].values()), p["sensors"]
    assert p["show"]["NRestarts"] == "0" and p["show"]["ActiveState"] == "active", p["show"]
    assert p["stop_rc"] == 0 and p["after_stop"] == "inactive", p
    st = p["show_state"]
    assert st["rc"] == 0, st
    for s in names:
        assert re.search(r"^  sensor %s +(bias|reference)" % s, st["stdout"], re.M), st["stdout"]

    p = deb.part("man")
    assert p["rc"] == 0 and p["stdout"] == "/usr/share/man/man5/fkfd.conf.5.gz", p

    p = deb.part("purge")
    assert p["before"] == {"/usr/sbin/fkfd": True, STATE_DIR: True}, p["before"]
    assert p["rc"] == 0, p["output"]
    assert not any(p["after"].values()), p["after"]
    assert p["status"] in ("", "not-installed"), p["status"]
    assert p["unit"] == "not-found", p["unit"]
    # what it costs make check, said, not asserted: a time bound fails a
    # correct run on a loaded machine (no timed assertions in make check)
    print("\n  make deb %.1f s + the boot %.1f s" % (deb.make_seconds, deb.seconds), end="")
