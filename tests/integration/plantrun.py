"""plantrun - start the real plant simulator and the real fkfd for a test.

Every process is started with a bounded wait for readiness and is always
stopped (SIGTERM, then SIGKILL) when the test ends.  Only 127.0.0.1.  A
missing binary fails the test; nothing is skipped.
"""

import csv
import os
import signal
import socket
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BUILD = os.path.join(ROOT, "build")
FKFD = os.path.join(BUILD, "plain", "fkfd")
PLANTSIM = os.path.join(BUILD, "plain", "tools", "plantsim")
sys.path.insert(0, os.path.join(ROOT, "tools"))

import fkfdmap  # noqa: E402


def need(path):
    assert os.path.exists(path), "%s is missing: run make all" % path
    return path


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


def port_open(port):
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


def wait_for(cond, what, timeout=10.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return
        time.sleep(0.05)
    raise AssertionError("%s not ready within %g s" % (what, timeout))


class Proc:
    def __init__(self, argv, log_path, cwd=ROOT):
        self.argv = argv
        self.log_path = log_path
        self.log = open(log_path, "w")
        self.p = subprocess.Popen(argv, stdout=self.log, stderr=subprocess.STDOUT, cwd=cwd)

    def alive(self):
        return self.p.poll() is None

    def stop(self, sig=signal.SIGTERM, timeout=10.0):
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
        self.log.flush()
        with open(self.log_path) as f:
            return f.read()


class Stack:
    """Processes of one test, stopped in reverse order."""

    def __init__(self, tmp_path):
        self.tmp = tmp_path
        self.procs = []

    def start(self, name, argv):
        p = Proc(argv, str(self.tmp / ("%s.log" % name)))
        self.procs.append(p)
        return p

    def close(self):
        for p in reversed(self.procs):
            p.stop()

    def plant(self, conf, plant, seed=7, extra=()):
        truth = str(self.tmp / "truth.csv")
        p = self.start("plantsim", [need(PLANTSIM), "-c", conf, "-p", plant, "--seed", str(seed),
                                    "--truth", truth] + list(extra))
        p.truth = truth
        return p

    def fkfd(self, conf, record=None, extra=()):
        argv = [need(FKFD), "-c", conf] + (["--record", record] if record else []) + list(extra)
        return self.start("fkfd", argv)


def read_truth(path):
    """name -> list of (wall time, value)"""
    out = {}
    with open(path) as f:
        for row in csv.DictReader(f):
            out.setdefault(row["name"], []).append((float(row["time"]), float(row["value"])))
    return out


def reader_for(conf, port):
    regmap = fkfdmap.map_from_config(need(FKFD), conf)
    r = fkfdmap.Reader(regmap, port=port)
    assert r.connect(10.0), "cannot connect to fkfd on port %d" % port
    return r


def wait_blocks(reader, n, timeout=20.0):
    """Wait until fkfd has published at least n blocks; the last snapshot."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            v = reader.read_snapshot()
            if v["block"] >= n:
                return v
        except IOError:
            pass
        time.sleep(0.05)
    raise AssertionError("fkfd did not reach block %d within %g s" % (n, timeout))
