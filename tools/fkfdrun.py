"""fkfdrun - run fkfd and the plant simulator from Python, for `make demo`
(tools/demo.py) and the integration tests (tests/integration, through
plantrun.py, which puts this folder on sys.path).

Processes: a Stack starts each one with its output in DIR/NAME.log and
stops them all, in reverse order (SIGTERM, then SIGKILL).  Waits: every
one is bounded and raises NotReady (an AssertionError, so a test fails
with it) naming what did not come.  Only 127.0.0.1.

Configuration text: config_text() writes an fkfd configuration from
entries (one string per state, link and sensor), plant_text() a plant
simulator file.  The fragments the tests share are here, each scenario's
own are with it; TANK_* is the plant of test_daemon.py and lcm_scenario.py.
"""

import csv
import os
import signal
import socket
import subprocess
import time

import fkfdmap


# ---- waiting ----

class NotReady(AssertionError):
    """Something waited for did not come in time, or its process exited."""


def wait_for(cond, what, timeout=10.0):
    """Poll cond() every 50 ms until it gives a true value, and return that
    value; NotReady after timeout seconds."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = cond()
        if v:
            return v
        time.sleep(0.05)
    raise NotReady("%s not ready within %g s" % (what, timeout))


def port_open(port):
    """A TCP server listens on 127.0.0.1:port."""
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


def free_ports(n):
    """n distinct ports that are free on 127.0.0.1 now."""
    socks, ports = [], []
    for _ in range(n):
        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        socks.append(s)
        ports.append(s.getsockname()[1])
    for s in socks:
        s.close()
    return ports


def need(path):
    """path, which must exist (a binary of the build)."""
    assert os.path.exists(path), "%s is missing: run make all" % path
    return path


# ---- processes ----

# Which fkfd the tests run: FKFD_FLAVOUR=san (ASan+UBSan) or tsan
# (ThreadSanitizer) picks build/FLAVOUR/fkfd, as tools/run-tests.sh does
# for its second, sanitized pass.  The plant simulator stays plain: it is
# the test's instrument, not what is under test.
FLAVOURS = ("plain", "san", "tsan")


def flavour():
    """The fkfd flavour the tests run (FKFD_FLAVOUR, default plain)."""
    f = os.environ.get("FKFD_FLAVOUR", "") or "plain"
    assert f in FLAVOURS, "FKFD_FLAVOUR=%s: not one of %s" % (f, ", ".join(FLAVOURS))
    return f


def binaries(build):
    """(fkfd, plantsim) of a build folder."""
    return (os.path.join(build, flavour(), "fkfd"),
            os.path.join(build, "plain", "tools", "plantsim"))


class Proc:
    """One process; its stdout and stderr go to log_path."""

    def __init__(self, name, argv, log_path, cwd=None):
        self.name = name
        self.argv = argv
        self.log_path = log_path
        self.log = open(log_path, "w")
        self.p = subprocess.Popen(argv, stdout=self.log, stderr=subprocess.STDOUT, cwd=cwd)

    def alive(self):
        return self.p.poll() is None

    def stop(self, sig=signal.SIGTERM, timeout=10.0):
        """sig, then SIGKILL after timeout seconds; its exit status."""
        if self.p.poll() is None:
            self.p.send_signal(sig)
            try:
                self.p.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait()
        self.log.close()
        return self.p.returncode

    def text(self):
        """Its log so far (also after stop)."""
        with open(self.log_path, errors="replace") as f:
            return f.read()

    def wait_up(self, cond, what, timeout=10.0):
        """wait_for(cond), failing at once, with the end of its log, if
        the process exits meanwhile."""
        def up():
            if not self.alive():
                raise NotReady("%s exited (exit %s) while waiting for %s:\n%s"
                               % (self.name, self.p.returncode, what, self.text()[-4000:]))
            return cond()
        return wait_for(up, what, timeout)


class Stack:
    """The processes of one run, each logging to logdir/NAME.log, stopped
    in reverse order by close().  fkfd and plantsim come from build."""

    def __init__(self, logdir, build="build", cwd=None):
        self.logdir = str(logdir)
        self.cwd = cwd
        self.fkfd_bin, self.plantsim_bin = binaries(build)
        self.procs = []

    def start(self, name, argv):
        p = Proc(name, argv, os.path.join(self.logdir, "%s.log" % name), cwd=self.cwd)
        self.procs.append(p)
        return p

    def close(self):
        for p in reversed(self.procs):
            p.stop()

    def plant(self, conf, plant, seed=7, extra=()):
        """plantsim on the fkfd configuration conf and the plant file plant;
        its truth goes to logdir/truth.csv (proc.truth)."""
        truth = os.path.join(self.logdir, "truth.csv")
        p = self.start("plantsim", [need(self.plantsim_bin), "-c", conf, "-p", plant,
                                    "--seed", str(seed), "--truth", truth] + list(extra))
        p.truth = truth
        return p

    def fkfd(self, conf, record=None, extra=()):
        argv = [need(self.fkfd_bin), "-c", conf] + (["--record", record] if record else []) \
            + list(extra)
        return self.start("fkfd", argv)

    def serve_plant(self, conf, plant, ports, seed=7, extra=(), timeout=10.0):
        """plant(), once it listens on every one of ports."""
        sim = self.plant(conf, plant, seed, extra)
        sim.wait_up(lambda: all(port_open(p) for p in ports), "plant simulator", timeout)
        return sim

    def serve_fkfd(self, conf, port, record=None, extra=(), blocks=1, timeout=10.0):
        """fkfd() and a connected fkfdmap.Reader of its server on port, once
        it listens there (within timeout s) and has published `blocks`
        blocks: (proc, reader)."""
        daemon = self.fkfd(conf, record, extra)
        daemon.wait_up(lambda: port_open(port), "fkfd's Modbus server", timeout)
        reader = reader_for(self.fkfd_bin, conf, port)
        wait_blocks(reader, blocks)
        return daemon, reader


# ---- fkfd's registers and plantsim's truth ----

def reader_for(fkfd, conf, port, timeout=10.0):
    """A fkfdmap.Reader of the fkfd on port (its map from fkfd -c conf
    --register-map), connected."""
    r = fkfdmap.Reader(fkfdmap.map_from_config(fkfd, conf), port=port)
    if not r.connect(timeout):
        raise NotReady("a connection to fkfd on port %d not made within %g s"
                       % (port, timeout))
    return r


def wait_blocks(reader, n, timeout=20.0):
    """Wait until fkfd has published at least n blocks; the last snapshot.
    (fkfd answers SERVER_DEVICE_BUSY until its first block.)"""
    def snapshot():
        try:
            v = reader.read_snapshot()
        except IOError:
            return None
        return v if v["block"] >= n else None
    return wait_for(snapshot, "fkfd's block %d" % n, timeout)


def read_truth(path):
    """plantsim's (or canplant's) --truth CSV: name -> list of (wall time, value)."""
    out = {}
    with open(path) as f:
        for row in csv.DictReader(f):
            out.setdefault(row["name"], []).append((float(row["time"]), float(row["value"])))
    return out


# ---- configuration text ----

def section(name, entries):
    return "%s = (\n  %s\n);" % (name, ",\n  ".join(entries))


def config_text(states, links, sensors, server_port, window=600, more=()):
    """fkfd configuration text: a block every 0.1 s, a calibration window
    of `window` blocks (None: fkfd's default), the entries of states,
    links and sensors, fkfd's Modbus server on server_port, then the
    lines of more."""
    lines = ["", "block_period = 0.1;"]
    if window:
        lines.append("calibration = { window = %d; };" % window)
    lines += [section("states", states), section("links", links),
              section("sensors", sensors), "modbus_server = { port = %d; };" % server_port]
    return "\n".join(lines + list(more)) + "\n"


def plant_text(states, sensors=(), links=()):
    """Plant simulator file text (tools/plant/plant_conf.c): entries of
    states and, where given, of sensors and links."""
    lines = [""] + [section(name, entries) for name, entries in
                    (("states", states), ("sensors", sensors), ("links", links)) if entries]
    return "\n".join(lines) + "\n"


def with_keys(entry, keys):
    """An entry "{ ... }" with keys ("k = v; ...") added at its end."""
    assert entry.endswith(" }"), entry
    return entry[:-1] + keys + " }" if keys else entry


STATE_LEVEL = ('{ name = "level"; unit = "m"; initial = 2.0; initial_sigma = 1.0; '
               'process_noise = 0.1; }')
STATE_TEMP = ('{ name = "temp"; unit = "degC"; initial = 60.0; initial_sigma = 10.0; '
              'process_noise = 0.5; }')


def tcp_link(name, port):
    """A Modbus TCP link to plantsim on port, polled every 100 ms."""
    return ('{ name = "%s"; type = "tcp"; port = %d; poll_period = 0.1; timeout = 0.05;\n'
            '     reconnect_max = 0.5; }' % (name, port))


# the two reference sensors, on link a
SENSOR_L0 = ('{ name = "L0"; link = "a"; address = 0; sigma = 0.005; measures = { level = 1.0; };\n'
             '     reference = true; }')
SENSOR_T0 = ('{ name = "T0"; link = "a"; address = 10; sigma = 0.1; measures = { temp = 1.0; };\n'
             '     reference = true; }')

# the tank: level and temperature, links a and b (plantsim), five sensors
TANK_SENSORS = {
    "L0": SENSOR_L0,
    "L1": ('{ name = "L1"; link = "b"; address = 0; sigma = 0.01; measures = { level = 1.0; };\n'
           '     bias = 0.2; }'),
    "L2": ('{ name = "L2"; link = "a"; address = 2; type = "int16"; scale = 0.001; sigma = 0.01;\n'
           '     measures = { level = 1.0; }; bias = 0.2; range = [0.0, 10.0]; }'),
    "T0": SENSOR_T0,
    "T1": ('{ name = "T1"; link = "b"; address = 10; word_order = "CDAB"; sigma = 0.2;\n'
           '     measures = { temp = 1.0; }; bias = 5.0; }'),
}
# what plantsim makes of it: the states' motion and the sensors' true biases
TANK_PLANT_STATES = [
    '{ name = "level"; mean = 2.0; amplitude = 0.3; period = 20.0; walk = 0.005; }',
    '{ name = "temp"; mean = 60.0; amplitude = 3.0; period = 30.0; walk = 0.02; }',
]
TANK_PLANT_SENSORS = {
    "L1": '{ name = "L1"; bias = 0.05; }',
    "L2": '{ name = "L2"; bias = -0.08; }',
    "T1": '{ name = "T1"; bias = 1.5; }',
}


def tank_config(pa, pb, ps, keys=None, links=(), sensors=(), more=()):
    """The tank's fkfd configuration: plantsim's links a and b on ports pa
    and pb, fkfd's server on ps; keys: sensor name -> keys added to it;
    links, sensors: entries after the tank's; more: lines at the end."""
    keys = keys or {}
    return config_text([STATE_LEVEL, STATE_TEMP],
                       [tcp_link("a", pa), tcp_link("b", pb)] + list(links),
                       [with_keys(e, keys.get(n, "")) for n, e in TANK_SENSORS.items()]
                       + list(sensors), ps, more=more)


def tank_plant(keys=None, sensors=(), links=()):
    """The tank's plant file; keys: sensor name -> keys added to it;
    sensors, links: entries after the tank's."""
    keys = keys or {}
    return plant_text(TANK_PLANT_STATES,
                      [with_keys(e, keys.get(n, "")) for n, e in TANK_PLANT_SENSORS.items()]
                      + list(sensors), links)
