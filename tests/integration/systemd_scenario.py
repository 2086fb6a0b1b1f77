"""systemd_scenario - fkfd as a service under a real systemd, inside
tests/systemd/systemd-run (user-mode Linux, systemd as PID 1).

  tests/systemd/systemd-run --bind OUTDIR -- build/venv/bin/python \\
      tests/integration/systemd_scenario.py SCENARIO DESTDIR OUTDIR

DESTDIR is a `make install DESTDIR=...` tree: it is copied into this
machine's root (an overlay on a tmpfs: nothing reaches the host), the test
configuration replaces the installed one, and fkfd runs as the installed
fkfd.service (its ExecStart, StateDirectory, DynamicUser, hardening).  The
plant simulator (tools/plantsim) serves the plant on loopback; fkfd's
registers are read with pymodbus.

A scenario is a list of parts, run in order in one boot; each records what
it saw in OUTDIR/findings.json under "parts" (what was seen, not verdicts:
test_systemd.py asserts), with "error" (a traceback and the end of fkfd's
journal) when it could not run to its end.  Every wait is bounded; exits 0
when the scenario ran (whatever its parts found), 2 when not run under
systemd inside user-mode Linux.

  service: ready (a), reload_broken (b), watchdog (d), socket (g)
  persist: start, kill9 (e), reload_add (c), kill9_after_reload (e after
           c), stop (f)
  plant:   links (Modbus TCP and RTU, CAN on vcan0, LCM on udpm, the
           Modbus server and the state file, all at once)
  deb:     dpkg_install, template, configured, man, purge (DESTDIR is
           then the .deb: the package installed with dpkg -i and used)
"""

import hashlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import traceback

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import plantrun as pr  # noqa: E402
from plantrun import fkfdrun  # noqa: E402
import fkfdmap  # noqa: E402  (tools/, on the path through plantrun)
from pymodbus.client import ModbusTcpClient  # noqa: E402

UNIT = "fkfd.service"
UNIT_DIR = "/etc/systemd/system"
DROPIN = os.path.join(UNIT_DIR, "fkfd.service.d", "test.conf")
STATE_DIR = "/var/lib/fkfd"          # StateDirectory=fkfd ($STATE_DIRECTORY)
STATE = os.path.join(STATE_DIR, "fkfd.state")
SERVER_PORT = 1502
SOCKET_PORT = 502
PLANT_PORTS = (15020, 15021)         # plantsim's links a and b
DEAD_PORT = 15029                    # link "dead": nothing listens there
SAVE_INTERVAL = 1.0
PRIOR = {"L1": 0.2, "L2": 0.2, "T1": 5.0, "L3": 0.3}

# link "dead" and its sensor: STATUS has a link down to name
DEAD_LINK = ('{ name = "dead"; type = "tcp"; port = %d; poll_period = 0.1; timeout = 0.05;\n'
             '     reconnect_max = 0.5; }' % DEAD_PORT)
SENSOR_X = ('{ name = "X"; link = "dead"; address = 0; sigma = 0.01; measures = { level = 1.0; };'
            '\n     bias = 0.2; }')
# the sensor a reload adds (persist): on link b, so noisy that its bias
# stays at its prior (0 +- 0.3) for seconds after the reload (60 blocks
# of sigma 5 take its sd to 0.27)
SENSOR_L3 = ('{ name = "L3"; link = "b"; address = 4; sigma = 5.0; measures = { level = 1.0; };'
             '\n     bias = 0.3; }')
PLANT_L3 = '{ name = "L3"; bias = 0.1; }'


def mono():
    return time.monotonic()


def run(argv, timeout=20, check=False):
    r = subprocess.run(argv, capture_output=True, text=True, timeout=timeout)
    if check and r.returncode != 0:
        raise RuntimeError("%s: exit %d: %s" % (" ".join(argv), r.returncode,
                                                (r.stderr or r.stdout).strip()))
    return r


def systemctl(*args, timeout=30, check=False):
    return run(["systemctl"] + list(args), timeout=timeout, check=check)


def show(*props, unit=UNIT):
    """systemctl show -p ... unit: {prop: value}"""
    out = systemctl("show", unit, *["-p%s" % p for p in props], check=True).stdout
    return dict(line.split("=", 1) for line in out.splitlines() if "=" in line)


def is_active(unit=UNIT):
    return systemctl("is-active", unit).stdout.strip()


def wait_for(cond, what, timeout):
    return fkfdrun.wait_for(cond, what, timeout)


def journal(since=None, unit=UNIT):
    """[(monotonic s, pid, message)] of unit (fkfd's lines and systemd's
    about it), from monotonic time `since` on."""
    r = run(["journalctl", "-u", unit, "-o", "json", "--no-pager", "-b"], timeout=20)
    out = []
    for line in r.stdout.splitlines():
        try:
            e = json.loads(line)
        except ValueError:
            continue
        t = int(e.get("__MONOTONIC_TIMESTAMP", 0)) / 1e6
        msg = e.get("MESSAGE")
        if isinstance(msg, list):       # non-UTF-8 bytes
            msg = bytes(msg).decode(errors="replace")
        if since is None or t >= since:
            out.append((t, e.get("_PID", ""), msg or ""))
    return out


def journal_tail(n=40):
    r = run(["journalctl", "-u", UNIT, "--no-pager", "-b", "-o", "short-monotonic", "-n", str(n)])
    return r.stdout


def wait_journal(pattern, since, timeout):
    """The first (t, pid, message) since `since` matching pattern."""
    rx = re.compile(pattern)

    def found():
        return next((e for e in journal(since) if rx.search(e[2])), None)
    return wait_for(found, "a journal line matching %r" % pattern, timeout)


def header(port, timeout=0.5):
    """fkfd's block counter on port, or what came instead: "refused",
    "busy" (SERVER DEVICE BUSY, before the first block), "exception N",
    "error ..."."""
    c = ModbusTcpClient("127.0.0.1", port=port, timeout=timeout, retries=0)
    try:
        if not c.connect():
            return "refused"
        rr = c.read_input_registers(0, count=4, slave=1)
    except Exception as e:      # pymodbus raises on a dropped connection
        return "error %s" % e
    finally:
        c.close()
    if rr.isError():
        code = getattr(rr, "exception_code", None)
        return "busy" if code == 6 else "exception %s" % code
    return (rr.registers[2] << 16) | rr.registers[3]


def register_map(fkfd, conf):
    """fkfd -c conf --register-map, parsed (fkfdmap); its error if it fails."""
    r = run([fkfd, "-c", conf, "--register-map"])
    if r.returncode != 0:
        raise AssertionError("%s -c %s --register-map: exit %d: %s" % (
            fkfd, conf, r.returncode, r.stderr.strip()))
    return fkfdmap.load_map(r.stdout)


def cal(snapshot, names):
    """{sensor: [bias, bias.sd, status]} from a snapshot."""
    return {s: [snapshot["sensor.%s.bias" % s], snapshot["sensor.%s.bias.sd" % s],
                snapshot["sensor.%s.status" % s]] for s in names}


def main_pid():
    return int(show("MainPID")["MainPID"])


def file_info(path):
    if not os.path.exists(path):
        return None
    st = os.stat(path)
    with open(path, "rb") as f:
        digest = hashlib.sha256(f.read()).hexdigest()
    return {"mtime": st.st_mtime, "size": st.st_size, "sha256": digest}


class Scenario:
    def __init__(self, dest, outdir):
        self.dest = dest
        self.out = outdir
        self.stack = pr.Stack(outdir)
        self.f = {"parts": {}}
        self.fkfd = None        # the installed binary, from the unit
        self.conf = None        # the installed configuration, from the unit
        self.map = None         # its register map
        self.port = SERVER_PORT

    def write(self, name, text):
        path = os.path.join(self.out, name)
        with open(path, "w") as f:
            f.write(text)
        return path

    # ---- installation and configuration ----

    def install(self):
        """The make install tree into this root; the unit's binary and
        configuration paths."""
        assert os.path.isdir(self.dest), "no install tree %s" % self.dest
        r = run(["cp", "-a", self.dest + "/.", "/"], check=True)
        unit = os.path.join(UNIT_DIR, UNIT)
        assert os.path.exists(unit), "make install put no %s into %s" % (UNIT, UNIT_DIR)
        text = open(unit).read()
        self.f["unit"] = text
        m = re.search(r"^ExecStart=(\S+)(.*)$", text, re.M)
        assert m, "no ExecStart in %s" % unit
        self.fkfd = m.group(1).lstrip("@-:+!")
        c = re.search(r"(?:-c|--config)[ =](\S+)", m.group(2))
        assert c, "ExecStart names no configuration: %s" % m.group(0)
        self.conf = c.group(1)
        self.f["exec_start"] = m.group(0)
        systemctl("daemon-reload", check=True)
        return r

    def configure(self, text, name, valid=True):
        """text becomes the service's configuration (a copy in OUTDIR/name);
        a valid one also gives the register map the readers use (fkfd
        --register-map), an invalid one leaves the map of the last."""
        self.write(name, text)
        os.makedirs(os.path.dirname(self.conf), exist_ok=True)
        tmp = self.conf + ".new"
        with open(tmp, "w") as f:
            f.write(text)
        os.chmod(tmp, 0o644)
        os.rename(tmp, self.conf)
        if valid:
            self.map = register_map(self.fkfd, self.conf)

    def dropin(self, text):
        os.makedirs(os.path.dirname(DROPIN), exist_ok=True)
        with open(DROPIN, "w") as f:
            f.write(text)
        systemctl("daemon-reload", check=True)

    def plant(self, conf_text, plant_text):
        """plantsim serving conf_text's links (its own copy) on loopback."""
        conf = self.write("plantsim.conf", conf_text)
        plant = self.write("plant.conf", plant_text)
        self.stack.serve_plant(conf, plant, PLANT_PORTS, timeout=20)

    def map_names(self):
        """The sensors of the running configuration's map."""
        return {k.split(".")[1] for k in self.map if k.startswith("sensor.")}

    def reader(self, port=None):
        r = fkfdmap.Reader(self.map, port=port or self.port)
        assert r.connect(10), "no connection to fkfd on port %d" % (port or self.port)
        return r

    def snapshot(self, port=None, blocks=1, timeout=20):
        r = self.reader(port)
        try:
            return fkfdrun.wait_blocks(r, blocks, timeout)
        finally:
            r.close()

    # ---- the service ----

    def start(self, timeout=60):
        """systemctl start (returns once READY came); active."""
        r = systemctl("start", UNIT, timeout=timeout)
        assert r.returncode == 0, "systemctl start %s: exit %d: %s" % (UNIT, r.returncode,
                                                                    r.stderr.strip())
        assert is_active() == "active", is_active()

    def ensure_active(self):
        if is_active() != "active":
            self.start()

    def wait_restarted(self, old_pid, timeout):
        """A new main process, active again: its pid."""
        def up():
            p = show("MainPID", "ActiveState")
            pid = int(p["MainPID"])
            return pid if pid not in (0, old_pid) and p["ActiveState"] == "active" else None
        return wait_for(up, "fkfd restarted and active", timeout)

    def part(self, name, fn):
        rec = self.f["parts"].setdefault(name, {})
        t0 = mono()
        try:
            fn(self, rec)
        except Exception:
            rec["error"] = traceback.format_exc()
            rec["journal"] = journal_tail()
            rec["active"] = is_active()
        rec["seconds"] = round(mono() - t0, 2)
        print("systemd_scenario: %s: %s in %.1f s" % (
            name, "error" if "error" in rec else "ran", rec["seconds"]), file=sys.stderr,
            flush=True)
        if "error" in rec:
            print(rec["error"], file=sys.stderr, flush=True)

    def close(self):
        systemctl("stop", UNIT, "fkfd.socket", timeout=30)
        self.stack.close()
        self.f["journal"] = journal_tail(200)
        logs = {}
        for p in self.stack.procs:
            try:
                logs[os.path.basename(p.log_path)] = p.text()[-3000:]
            except OSError:
                pass
        self.f["logs"] = logs


# ---- configuration text ----

def service_config():
    """The tank (fkfdrun) with a block every second (READY comes after
    the first one: a visible "activating"), and link "dead"."""
    text = fkfdrun.tank_config(PLANT_PORTS[0], PLANT_PORTS[1], SERVER_PORT,
                               links=[DEAD_LINK], sensors=[SENSOR_X])
    assert "block_period = 0.1;" in text
    return text.replace("block_period = 0.1;", "block_period = 1.0;")


def persist_config(with_l3=False):
    """The tank, blocks of 0.1 s, a checkpoint every SAVE_INTERVAL s into
    $STATE_DIRECTORY (directory "" = systemd's)."""
    return fkfdrun.tank_config(PLANT_PORTS[0], PLANT_PORTS[1], SERVER_PORT,
                               sensors=[SENSOR_L3] if with_l3 else [],
                               more=['state = { directory = ""; save_interval = %g; };'
                                     % SAVE_INTERVAL])


def plant_config(with_l3=False):
    """What plantsim serves: the tank's links a and b (never "dead")."""
    return fkfdrun.tank_config(PLANT_PORTS[0], PLANT_PORTS[1], SERVER_PORT,
                               sensors=[SENSOR_L3] if with_l3 else [])


def break_config(text):
    """text with L1's sigma made negative: (broken text, its line number)."""
    lines = text.split("\n")
    start = next(i for i, ln in enumerate(lines) if 'name = "L1"' in ln)
    for i in range(start, len(lines)):
        if "sigma = 0.01;" in lines[i]:
            lines[i] = lines[i].replace("sigma = 0.01;", "sigma = -1.0;", 1)
            return "\n".join(lines), i + 1
    raise AssertionError("no sigma of L1 in the configuration")


# ---- service: a, b, d, g ----

def part_ready(sc, rec):
    """a. systemctl start: "activating" until the first block, then
    "active"; STATUS."""
    systemctl("stop", UNIT)
    assert is_active() in ("inactive", "failed"), is_active()
    t0 = mono()
    start = subprocess.Popen(["systemctl", "start", UNIT], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    samples = []    # [t, modbus before, is-active, modbus after]
    try:
        end = t0 + 40
        while mono() < end:
            r1 = header(sc.port)
            s = is_active()
            r2 = header(sc.port)
            samples.append([round(mono() - t0, 3), r1, s, r2])
            if start.poll() is not None and s == "active":
                break
        rec["samples"] = samples
        out, err = start.communicate(timeout=30)
    finally:
        if start.poll() is None:
            start.kill()
            start.wait()
    rec["start_rc"] = start.returncode
    rec["start_stderr"] = err
    rec["start_returned_after"] = round(mono() - t0, 3)
    p = show("ExecMainStartTimestampMonotonic", "ActiveEnterTimestampMonotonic",
             "StatusText", "ActiveState", "MainPID", "Type", "NotifyAccess")
    rec["show"] = p
    rec["ready_after_exec"] = (int(p["ActiveEnterTimestampMonotonic"])
                               - int(p["ExecMainStartTimestampMonotonic"])) / 1e6
    # STATUS is sent every few seconds: the one after a first report
    wait_for(lambda: show("StatusText")["StatusText"], "a StatusText", 15)
    rec["status_text"] = show("StatusText")["StatusText"]
    rec["block_after"] = header(sc.port)
    rec["block_period"] = 1.0
    rec["journal"] = [m for _, _, m in journal(t0)]


def part_reload_broken(sc, rec):
    """b. systemctl reload with a broken configuration: fkfd keeps
    running with the old one, the journal names FILE:LINE."""
    sc.ensure_active()
    good = open(sc.conf).read()
    before = show("MainPID", "NRestarts")
    rec["before"] = {"pid": int(before["MainPID"]), "restarts": int(before["NRestarts"]),
                     "snapshot_block": sc.snapshot()["block"]}
    bad, line = break_config(good)
    rec["broken_line"] = line
    rec["broken_text"] = bad.split("\n")[line - 1].strip()
    rec["conf"] = sc.conf
    sc.configure(bad, "broken.conf", valid=False)
    t0 = mono()
    try:
        r = systemctl("reload", UNIT, timeout=30)
        rec["reload_rc"] = r.returncode
        rec["reload_stderr"] = r.stderr.strip()
        try:
            rec["line"] = wait_journal(re.escape("%s:%d:" % (sc.conf, line)), t0, 8)[2]
        except AssertionError as e:
            rec["line"] = None
            rec["line_wait"] = str(e)
        time.sleep(2.5)         # two more blocks, if it still runs
        after = show("MainPID", "NRestarts", "ActiveState")
        snap = sc.snapshot(blocks=rec["before"]["snapshot_block"] + 2, timeout=10)
        rec["after"] = {"pid": int(after["MainPID"]), "restarts": int(after["NRestarts"]),
                        "active": after["ActiveState"], "snapshot_block": snap["block"],
                        "n_sensors": snap["n_sensors"]}
        rec["journal"] = [m for _, _, m in journal(t0)]
    finally:
        sc.configure(good, "fkfd.conf")


def part_watchdog(sc, rec):
    """d. SIGSTOP: the watchdog (WatchdogSec=2s in a drop-in) kills fkfd,
    Restart= starts it again."""
    sc.dropin("[Service]\nWatchdogSec=2s\nRestartSec=1s\n")
    r = systemctl("restart", UNIT, timeout=60)
    assert r.returncode == 0, "systemctl restart: %s" % r.stderr
    p = show("MainPID", "NRestarts", "WatchdogUSec")
    pid = int(p["MainPID"])
    rec["before"] = {"pid": pid, "restarts": int(p["NRestarts"]), "watchdog": p["WatchdogUSec"],
                     "block": header(sc.port)}
    t0 = mono()
    os.kill(pid, signal.SIGSTOP)
    rec["stopped_at"] = t0
    timeline = []

    def restarted():
        q = show("MainPID", "ActiveState", "SubState", "NRestarts")
        timeline.append([round(mono() - t0, 2), q["MainPID"], q["ActiveState"], q["SubState"],
                         q["NRestarts"]])
        new = int(q["MainPID"])
        return new if new not in (0, pid) and q["ActiveState"] == "active" else None
    try:
        new = wait_for(restarted, "fkfd restarted after SIGSTOP", 40)
    finally:
        rec["timeline"] = timeline
    p = show("MainPID", "NRestarts", "ActiveState")
    rec["after"] = {"pid": new, "restarts": int(p["NRestarts"]), "active": p["ActiveState"],
                    "old_alive": os.path.exists("/proc/%d" % pid),
                    "block": sc.snapshot()["block"]}
    rec["journal"] = [[round(t - t0, 3), m] for t, _, m in journal(t0 - 0.5)]


def part_socket(sc, rec):
    """g. fkfd.socket (ListenStream=502) starts fkfd.service, which
    serves its registers on 502 with no capability."""
    systemctl("stop", UNIT, timeout=30)
    installed = os.path.join(UNIT_DIR, "fkfd.socket")
    tree = os.path.join(pr.ROOT, "systemd", "fkfd.socket")
    if os.path.exists(installed):
        rec["socket_from"] = "make install"
    elif os.path.exists(tree):
        shutil.copy(tree, installed)
        rec["socket_from"] = "systemd/fkfd.socket"
    else:
        raise AssertionError("no fkfd.socket: neither installed by make install (%s) nor in the "
                             "tree (%s)" % (installed, tree))
    rec["socket_unit"] = open(installed).read()
    systemctl("daemon-reload", check=True)
    r = systemctl("start", "fkfd.socket")
    rec["start_rc"], rec["start_stderr"] = r.returncode, r.stderr.strip()
    rec["socket_active"] = is_active("fkfd.socket")
    rec["service_before"] = is_active()     # started on the first connection
    t0 = mono()
    rec["first_block"] = wait_for(lambda: isinstance(header(SOCKET_PORT), int) and
                                  header(SOCKET_PORT), "a block served on port 502", 30)
    rec["first_block_after"] = round(mono() - t0, 2)
    snap = sc.snapshot(port=SOCKET_PORT)
    rec["snapshot"] = {"block": snap["block"], "n_sensors": snap["n_sensors"],
                       "magic": snap["magic"]}
    p = show("MainPID", "ActiveState", "TriggeredBy")
    rec["service_after"] = p["ActiveState"]
    rec["triggered_by"] = p.get("TriggeredBy", "")
    pid = int(p["MainPID"])
    status = open("/proc/%d/status" % pid).read()
    rec["caps"] = dict(re.findall(r"^(Cap\w+):\s*(\S+)$", status, re.M))
    rec["uid"] = re.search(r"^Uid:\s*(.*)$", status, re.M).group(1).split()
    rec["listeners"] = run(["ss", "-Hltnp"]).stdout
    rec["configured_port_open"] = fkfdrun.port_open(SERVER_PORT)
    rec["journal"] = [m for _, _, m in journal(t0 - 1)]


def scenario_service(sc):
    sc.install()
    sc.configure(service_config(), "fkfd.conf")
    sc.plant(plant_config(), fkfdrun.tank_plant())
    sc.part("ready", part_ready)
    sc.part("reload_broken", part_reload_broken)
    sc.part("watchdog", part_watchdog)
    sc.part("socket", part_socket)


# ---- persist: c, e, f ----

CALIBRATED = ("L1", "L2", "T1")


def part_start(sc, rec):
    """The first start: no state yet; 10 s of blocks to learn biases."""
    t0 = mono()
    sc.start()
    rec["journal_start"] = [m for _, _, m in journal(t0)]
    snap = sc.snapshot(blocks=100, timeout=30)
    rec["block"] = snap["block"]
    rec["cal"] = cal(snap, CALIBRATED)
    rec["state_files"] = sorted(os.listdir(STATE_DIR)) if os.path.isdir(STATE_DIR) else None
    rec["journal"] = [m for _, _, m in journal(t0)]


def part_reload_add(sc, rec):
    """c. A reload that adds a sensor (L3): the others' calibrations go
    on, L3 starts at its prior."""
    sc.ensure_active()
    pid = main_pid()
    snap0 = sc.snapshot()
    rec["before"] = {"pid": pid, "block": snap0["block"], "cal": cal(snap0, CALIBRATED)}
    old_text, old_map = open(sc.conf).read(), sc.map
    # the readers keep the running map until fkfd says it applied the new one
    sc.configure(persist_config(with_l3=True), "fkfd-l3.conf", valid=False)
    t0 = mono()
    try:
        r = systemctl("reload", UNIT, timeout=30)
        rec["reload_rc"], rec["reload_stderr"] = r.returncode, r.stderr.strip()
        rec["line"] = wait_journal(r"reload: \d+ sensors kept", t0, 8)[2]
        sc.map = register_map(sc.fkfd, sc.conf)
        # the first snapshot of the new map (6 sensors)
        snap1 = sc.snapshot(timeout=10)
        rec["after"] = {"pid": main_pid(), "block": snap1["block"],
                        "n_sensors": snap1["n_sensors"], "cal": cal(snap1, CALIBRATED + ("L3",))}
        rec["journal"] = [m for _, _, m in journal(t0)]
    except Exception:
        # not applied: the later parts go on with the running configuration
        rec["journal"] = [m for _, _, m in journal(t0)]
        sc.map = old_map
        sc.configure(old_text, "fkfd.conf", valid=False)
        raise


def part_kill9(sc, rec):
    """e. kill -9: systemd restarts fkfd, which restores its checkpoint
    (offsets and their sd go on)."""
    sc.ensure_active()
    names = CALIBRATED + ("L3",) if "L3" in sc.map_names() else CALIBRATED
    time.sleep(SAVE_INTERVAL + 0.5)     # a periodic checkpoint since the last change
    p = show("MainPID", "NRestarts")
    pid = int(p["MainPID"])
    snap0 = sc.snapshot()
    rec["before"] = {"pid": pid, "restarts": int(p["NRestarts"]), "block": snap0["block"],
                     "cal": cal(snap0, names), "state": file_info(STATE)}
    t0 = mono()
    os.kill(pid, signal.SIGKILL)
    new = sc.wait_restarted(pid, 30)
    rec["restarted_after"] = round(mono() - t0, 2)
    snap1 = sc.snapshot()       # as soon as it serves again
    p = show("NRestarts")
    rec["after"] = {"pid": new, "restarts": int(p["NRestarts"]), "block": snap1["block"],
                    "cal": cal(snap1, names)}
    rec["journal"] = [m for _, _, m in journal(t0)]
    m = [ln for ln in rec["journal"] if ln.startswith("state:")]
    rec["state_lines"] = m


def part_stop(sc, rec):
    """f. systemctl stop writes the final checkpoint."""
    sc.ensure_active()
    time.sleep(0.5)
    last = sc.snapshot()
    rec["before"] = {"block": last["block"], "state": file_info(STATE),
                     "prev": file_info(STATE + ".prev")}
    wall0, t0 = time.time(), mono()
    r = systemctl("stop", UNIT, timeout=60)
    wall1 = time.time()
    rec["stop_rc"], rec["stop_stderr"] = r.returncode, r.stderr.strip()
    rec["stop_window"] = [wall0, wall1]
    rec["after"] = {"state": file_info(STATE), "prev": file_info(STATE + ".prev"),
                    "files": sorted(os.listdir(STATE_DIR)) if os.path.isdir(STATE_DIR) else None,
                    "active": is_active()}
    rec["journal"] = [m for _, _, m in journal(t0)]
    r = run([sc.fkfd, "-c", sc.conf, "--state", STATE], timeout=20)
    rec["show_state"] = {"rc": r.returncode, "stdout": r.stdout[-4000:], "stderr": r.stderr[-2000:]}


def scenario_persist(sc):
    sc.install()
    sc.configure(persist_config(), "fkfd.conf")
    sc.plant(plant_config(with_l3=True), fkfdrun.tank_plant(sensors=[PLANT_L3]))
    sc.part("start", part_start)
    sc.part("kill9", part_kill9)
    sc.part("reload_add", part_reload_add)
    sc.part("kill9_after_reload", part_kill9)
    sc.part("stop", part_stop)


# ---- plant: every kind of link at once ----

# RTU: plantsim answers on one end of a socat pty pair, fkfd opens the
# other (links in /run/fkfd-rtu: the unit's PrivateTmp hides /tmp).  A
# pty is a char-pts device, which the shipped unit does not allow: the
# scenario's drop-in allows it (DeviceAllow=char-pts rw).  A plant's RTU
# port is a ttyS/ttyUSB/ttyACM, which the shipped unit allows; user-mode
# Linux's /dev/ttyS* lines lead nowhere (ssl=null), so nothing could answer.
RTU_DIR = "/run/fkfd-rtu"
RTU_FKFD, RTU_PLANT = RTU_DIR + "/fkfd", RTU_DIR + "/plant"
RTU_LINK = ('{ name = "r"; type = "rtu"; device = "%s"; baud = 19200; unit_id = 7;\n'
            '     poll_period = 0.2; timeout = 0.15; reconnect_max = 0.5; }' % RTU_FKFD)
RTU_SENSOR = ('{ name = "L3"; link = "r"; function = 3; address = 5; type = "uint32";\n'
              '     word_order = "CDAB"; scale = 0.0001; sigma = 0.01;\n'
              '     measures = { level = 1.0; }; bias = 0.2; }')
RTU_PLANT_SENSOR = '{ name = "L3"; bias = 0.03; }'
# CAN: sensor C1 on vcan0 (made here: modules from the UML module folder),
# fed by cansend: 1234 (intel, 16 bits at bit 0) * 0.001 = 1.234
CAN_LINK = '{ name = "bus0"; type = "can"; interface = "vcan0"; }'
CAN_SENSOR = ('{ name = "C1"; link = "bus0"; can_id = 0x181; extended = false;\n'
              '     start_bit = 0; length = 16; scale = 0.001; sigma = 0.01;\n'
              '     measures = { level = 1.0; }; bias = 0.5; }')
CAN_FRAME, CAN_VALUE = "181#D204", 1.234
LCM_URL = "udpm://239.255.76.67:7667?ttl=0"
LCM_CHANNEL = "FKF_ESTIMATE"
STALE = 1


def plant_fkfd_config():
    """The tank, link r (RTU) and bus0 (CAN), LCM on udpm, checkpoints in
    the StateDirectory (directory "" = $STATE_DIRECTORY)."""
    return fkfdrun.tank_config(
        PLANT_PORTS[0], PLANT_PORTS[1], SERVER_PORT, links=[RTU_LINK, CAN_LINK],
        sensors=[RTU_SENSOR, CAN_SENSOR],
        more=['lcm = { enabled = true; url = "%s"; };' % LCM_URL,
              'state = { directory = ""; save_interval = %g; };' % SAVE_INTERVAL])


def plant_sim_config():
    """What plantsim serves: links a and b, and r on its pty end."""
    return fkfdrun.tank_config(PLANT_PORTS[0], PLANT_PORTS[1], SERVER_PORT,
                               links=[RTU_LINK], sensors=[RTU_SENSOR])


def sh(rec, cmd, timeout=20):
    """A set-up command (as a plant's boot would do it): its exit status
    and output recorded, an error raised when it fails."""
    r = subprocess.run(cmd, shell=True, capture_output=True, text=True, timeout=timeout)
    rec.setdefault("setup", []).append([cmd, r.returncode, (r.stdout + r.stderr)[-500:]])
    if r.returncode != 0:
        raise RuntimeError("%s: exit %d: %s" % (cmd, r.returncode, (r.stderr or r.stdout)))
    return r.stdout


def setup_vcan(rec):
    """vcan0 up; the modules come from the UML module folder (the host's
    /lib/modules is not UML's), as in tests/vcan/vcan-run."""
    rel = os.uname().release
    mods = None
    for d in ("/usr/lib/uml/modules/" + rel, "/lib/uml/modules/" + rel):
        if os.path.isdir(d):
            mods = d
            break
    assert mods, "no UML module folder for %s" % rel
    sh(rec, "mkdir -p /run/modroot/lib/modules && ln -sfn %s /run/modroot/lib/modules/%s"
       % (mods, rel))
    sh(rec, "modprobe -d /run/modroot -a vcan can can-raw")
    sh(rec, "ip link add dev vcan0 type vcan && ip link set vcan0 up")


class CanFeeder:
    """cansend CAN_FRAME on vcan0 every 50 ms, in a thread."""
    def __init__(self):
        import threading
        self.stop_ev = threading.Event()
        self.sent = self.failed = 0
        self.t = threading.Thread(target=self.run, daemon=True)
        self.t.start()

    def run(self):
        while not self.stop_ev.is_set():
            r = subprocess.run(["cansend", "vcan0", CAN_FRAME], capture_output=True)
            if r.returncode == 0:
                self.sent += 1
            else:
                self.failed += 1
            self.stop_ev.wait(0.05)

    def stop(self):
        self.stop_ev.set()
        self.t.join(5)


class LcmCounter:
    """A python LCM subscriber (build/venv's lcm) on LCM_URL counting
    LCM_CHANNEL messages, in a thread."""
    def __init__(self):
        import threading
        import lcm
        self.lc = lcm.LCM(LCM_URL)
        self.n = 0
        self.sizes = set()
        self.lc.subscribe(LCM_CHANNEL, self.on)
        self.stop_ev = threading.Event()
        self.t = threading.Thread(target=self.run, daemon=True)
        self.t.start()

    def on(self, channel, data):
        self.n += 1
        self.sizes.add(len(data))

    def run(self):
        while not self.stop_ev.is_set():
            self.lc.handle_timeout(100)

    def stop(self):
        self.stop_ev.set()
        self.t.join(5)


def part_links(sc, rec):
    """The installed unit with Modbus TCP (a, b) and RTU (r) links, CAN on
    vcan0, LCM on udpm and the state file: active, all links up, the CAN
    and RTU sensors' values in the registers, LCM messages, fkfd.state."""
    feeder = lcm_rx = None
    try:
        feeder = CanFeeder()
        lcm_rx = LcmCounter()
        t0 = mono()
        sc.start()
        rec["start_s"] = round(mono() - t0, 2)
        rec["journal_start"] = [m for _, _, m in journal(t0)]
        snap = sc.snapshot(blocks=30, timeout=20)
        # STATUS is sent every few seconds: wait for one naming the links
        rec["status_text"] = wait_for(
            lambda: (lambda t: t if "links up" in t else None)(show("StatusText")["StatusText"]),
            "a StatusText naming the links", 15)
        snap = sc.snapshot(blocks=snap["block"] + 10, timeout=20)
        rec["block"] = snap["block"]
        rec["sensors"] = {s: {"raw": snap["sensor.%s.raw" % s],
                              "status": snap["sensor.%s.status" % s]}
                          for s in ("L1", "L2", "T1", "L3", "C1")}
        rec["n_sensors"] = snap["n_sensors"]
        time.sleep(SAVE_INTERVAL + 0.5)
        rec["state"] = file_info(STATE)
        rec["state_files"] = sorted(os.listdir(STATE_DIR)) if os.path.isdir(STATE_DIR) else None
        rec["active"] = is_active()
        rec["show"] = show("StatusText", "NRestarts", "StateDirectory", "DropInPaths")
        # one DeviceAllow= line per device
        rec["device_allow"] = [ln.split("=", 1)[1] for ln in systemctl(
            "show", UNIT, "-pDeviceAllow", check=True).stdout.splitlines() if "=" in ln]
        rec["journal"] = [m for _, _, m in journal(t0)]
    finally:
        if feeder:
            feeder.stop()
            rec["can_sent"], rec["can_failed"] = feeder.sent, feeder.failed
        if lcm_rx:
            lcm_rx.stop()
            rec["lcm_messages"], rec["lcm_sizes"] = lcm_rx.n, sorted(lcm_rx.sizes)


def scenario_plant(sc):
    sc.install()
    f = {}
    sc.f["setup"] = f
    setup_vcan(f)
    # udpm LCM on a machine without a default route: the multicast route
    # (README: running in production)
    sh(f, "ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo")
    os.makedirs(RTU_DIR, exist_ok=True)
    # the pty ends group dialout, mode 660, as a plant's udev makes a
    # serial port: fkfd (DynamicUser, SupplementaryGroups=dialout) opens it
    sc.stack.start("socat", ["socat", "pty,raw,echo=0,group=dialout,mode=660,link=" + RTU_FKFD,
                             "pty,raw,echo=0,link=" + RTU_PLANT])
    wait_for(lambda: os.path.exists(RTU_FKFD) and os.path.exists(RTU_PLANT), "socat's ptys", 10)
    f["rtu_device"] = sh(f, "ls -lL %s" % RTU_FKFD)
    # the one drop-in: the RTU line is a pty here (see RTU_DIR above)
    sc.dropin("[Service]\n# the test's RTU line is a socat pty (char-pts); a plant's is a\n"
              "# ttyS/ttyUSB/ttyACM, which the shipped unit allows\nDeviceAllow=char-pts rw\n")
    sc.configure(plant_fkfd_config(), "fkfd.conf")
    conf = sc.write("plantsim.conf", plant_sim_config())
    plant = sc.write("plant.conf", fkfdrun.tank_plant(sensors=[RTU_PLANT_SENSOR]))
    sc.stack.serve_plant(conf, plant, PLANT_PORTS, extra=["--rtu-device", "r=" + RTU_PLANT],
                         timeout=20)
    sc.part("links", part_links)


# ---- deb: the Debian package, installed with dpkg and used ----

DEB_FKFD = "/usr/sbin/fkfd"
CONF_PATH = "/etc/fkfd/fkfd.conf"
MANDB_AUTO_UPDATE = "/var/lib/man-db/auto-update"
TEMPLATE_REASON = ("this is fkfd's template configuration: describe your plant "
                   "(README, \"Running in production\") and delete this line")


def part_dpkg_install(sc, rec):
    """dpkg -i the package (DESTDIR is the .deb): what dpkg said, the
    installed fkfd's --version, the unit (installed, disabled)."""
    t0 = mono()
    # man-db's trigger would rebuild the whole man index: in user-mode
    # Linux every file it opens on the host's root holds one of the UML
    # process's file descriptors, and it runs out of them (EMFILE for every
    # process after it), and takes 20 s; man -w searches without the index
    if os.path.exists(MANDB_AUTO_UPDATE):
        os.unlink(MANDB_AUTO_UPDATE)
        rec["mandb_auto_update"] = "off"
    r = run(["dpkg", "-i", sc.dest], timeout=120)
    rec["dpkg_seconds"] = round(mono() - t0, 2)
    rec["rc"], rec["output"] = r.returncode, (r.stdout + r.stderr)[-4000:]
    # "fkfd depends on X; however: Package X is not installed."
    rec["missing"] = re.findall(r"depends on ([^;\n]+?);\s*however:", r.stdout + r.stderr)
    v = run([DEB_FKFD, "--version"])
    rec["version"] = {"rc": v.returncode, "stdout": v.stdout.strip(), "stderr": v.stderr.strip()}
    rec["is_enabled"] = systemctl("is-enabled", UNIT).stdout.strip()
    rec["is_active"] = is_active()
    rec["show"] = show("FragmentPath", "ExecStart", "UnitFileState", "LoadState")
    rec["conf"] = open(CONF_PATH).read() if os.path.exists(CONF_PATH) else None
    sc.fkfd, sc.conf = DEB_FKFD, CONF_PATH


def part_deb_template(sc, rec):
    """systemctl start with the packaged template: fails, the journal
    has the template's one line, no restart (RestartPreventExitStatus)."""
    t0 = mono()
    r = systemctl("start", UNIT, timeout=60)
    rec["start_rc"], rec["start_stderr"] = r.returncode, r.stderr.strip()
    time.sleep(3.0)     # past RestartSec=2s: a restart would have come
    rec["active"] = is_active()
    rec["show"] = show("NRestarts", "Result", "ExecMainStatus", "ActiveState")
    rec["journal"] = [m for _, _, m in journal(t0)]
    lines = open(CONF_PATH).read().splitlines()
    rec["template_line"] = lines.index("template = true;") + 1 if "template = true;" in lines \
        else None
    rec["expected"] = "%s:%s: template: %s" % (CONF_PATH, rec["template_line"], TEMPLATE_REASON)
    rec["journalctl"] = run(["journalctl", "-u", UNIT, "--no-pager", "-b", "-o", "cat"]).stdout


def part_deb_configured(sc, rec):
    """A real configuration in /etc/fkfd/fkfd.conf (plantsim on loopback):
    systemctl start -> active, the registers read with pymodbus; stop;
    fkfd --state prints the sensors."""
    systemctl("reset-failed", UNIT)
    sc.configure(persist_config(), "fkfd.conf")
    sc.plant(plant_config(), fkfdrun.tank_plant())
    t0 = mono()
    r = systemctl("start", UNIT, timeout=60)
    rec["start_rc"], rec["start_stderr"] = r.returncode, r.stderr.strip()
    rec["active"] = is_active()
    snap = sc.snapshot(blocks=20, timeout=20)
    rec["block"], rec["n_sensors"] = snap["block"], snap["n_sensors"]
    rec["magic"] = snap["magic"]
    rec["sensors"] = {s: snap["sensor.%s.raw" % s] for s in sorted(sc.map_names())}
    time.sleep(SAVE_INTERVAL + 0.5)
    rec["show"] = show("NRestarts", "ActiveState", "MainPID")
    r = systemctl("stop", UNIT, timeout=60)
    rec["stop_rc"], rec["after_stop"] = r.returncode, is_active()
    rec["journal"] = [m for _, _, m in journal(t0)]
    r = run([DEB_FKFD, "-c", CONF_PATH, "--state", STATE], timeout=20)
    rec["show_state"] = {"rc": r.returncode, "stdout": r.stdout[-4000:], "stderr": r.stderr[-2000:]}


def part_deb_man(sc, rec):
    r = run(["man", "-w", "fkfd.conf"])
    rec["rc"], rec["stdout"], rec["stderr"] = r.returncode, r.stdout.strip(), r.stderr.strip()


def part_dpkg_purge(sc, rec):
    """dpkg --purge fkfd: the binary, the unit, the configuration and the
    state directory gone."""
    rec["before"] = {p: os.path.lexists(p) for p in (DEB_FKFD, STATE_DIR)}
    r = run(["dpkg", "--purge", "fkfd"], timeout=120)
    rec["rc"], rec["output"] = r.returncode, (r.stdout + r.stderr)[-4000:]
    rec["after"] = {p: os.path.lexists(p) for p in
                    (DEB_FKFD, STATE_DIR, "/var/lib/private/fkfd", CONF_PATH)}
    rec["status"] = run(["dpkg-query", "-W", "-f", "${db:Status-Status}", "fkfd"]).stdout.strip()
    rec["unit"] = show("LoadState")["LoadState"]


def scenario_deb(sc):
    sc.part("dpkg_install", part_dpkg_install)
    sc.part("template", part_deb_template)
    sc.part("configured", part_deb_configured)
    sc.part("man", part_deb_man)
    sc.part("purge", part_dpkg_purge)


SCENARIOS = {"service": scenario_service, "persist": scenario_persist,
             "plant": scenario_plant, "deb": scenario_deb}


def under_systemd_in_uml():
    try:
        cpu = open("/proc/cpuinfo").read()
        pid1 = open("/proc/1/comm").read().strip()
    except OSError:
        return False
    return "User Mode Linux" in cpu and pid1 == "systemd"


def main():
    if len(sys.argv) != 4 or sys.argv[1] not in SCENARIOS:
        print("usage: systemd_scenario.py %s DESTDIR OUTDIR" % "|".join(SCENARIOS),
              file=sys.stderr)
        return 2
    # it installs units and changes /etc: only inside tests/systemd/systemd-run
    if not under_systemd_in_uml():
        print("systemd_scenario.py: not under systemd inside user-mode Linux "
              "(run it with tests/systemd/systemd-run): refusing", file=sys.stderr)
        return 2
    name, dest, outdir = sys.argv[1:]
    os.makedirs(outdir, exist_ok=True)
    sc = Scenario(os.path.abspath(dest), outdir)
    rc = 0
    t0 = mono()
    try:
        SCENARIOS[name](sc)
    except Exception:
        sc.f["error"] = traceback.format_exc()
        rc = 1
    finally:
        try:
            sc.close()
        except Exception:
            sc.f.setdefault("error", traceback.format_exc())
        sc.f["seconds"] = round(mono() - t0, 2)
        with open(os.path.join(outdir, "findings.json"), "w") as f:
            json.dump(sc.f, f, indent=1)
    return rc


if __name__ == "__main__":
    sys.exit(main())
