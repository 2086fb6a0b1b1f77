"""Fixtures for the integration tests (run from the repo root:
build/venv/bin/python -m pytest -c tests/pytest.ini --rootdir=. tests/integration).

`mbserver` starts build/plain/tests/harness/mbserver_harness on 127.0.0.1
with an ephemeral port and stops it after the test; a missing harness
fails the test, it is never skipped."""

import os
import select
import signal
import subprocess
import time

import pytest

# FKFD_MBSERVER_HARNESS: another build of it (e.g. one with sanitizers)
HARNESS = os.environ.get("FKFD_MBSERVER_HARNESS", "build/plain/tests/harness/mbserver_harness")
START_TIMEOUT = 5.0
STOP_TIMEOUT = 5.0


def require_harness():
    if not os.access(HARNESS, os.X_OK):
        pytest.fail("%s is missing: run `make %s` first" % (HARNESS, HARNESS))


class Harness:
    """One harness process.  port, regs (map size), unit (id) and order
    (word order) come from its first lines;
    stop() returns its counters as a dict."""

    def __init__(self, args):
        require_harness()
        self.args = [HARNESS] + [str(a) for a in args]
        self.proc = subprocess.Popen(self.args, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, bufsize=0)
        self.counters = None
        self.stderr = b""
        info = {}
        buf = b""
        deadline = time.monotonic() + START_TIMEOUT
        fd = self.proc.stdout.fileno()
        while not all(k in info for k in ("port", "regs", "unit", "order")):
            left = deadline - time.monotonic()
            if left <= 0 or self.proc.poll() is not None:
                self.stop()
                pytest.fail("harness did not start (%s): %r %r"
                            % (" ".join(self.args), buf, self.stderr))
            r, _, _ = select.select([fd], [], [], left)
            if r:
                chunk = os.read(fd, 4096)
                if not chunk:
                    continue
                buf += chunk
                while b"\n" in buf:
                    line, buf = buf.split(b"\n", 1)
                    words = line.decode().split()
                    if len(words) == 2 and words[0] in ("port", "regs", "unit"):
                        info[words[0]] = int(words[1])
                    elif len(words) == 2 and words[0] == "order":
                        info["order"] = words[1]
        self.port = info["port"]
        self.regs = info["regs"]
        self.unit = info["unit"]
        self.order = info["order"]

    def stop(self):
        if self.counters is not None or self.proc is None:
            return self.counters
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            out, err = self.proc.communicate(timeout=STOP_TIMEOUT)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, err = self.proc.communicate(timeout=STOP_TIMEOUT)
            pytest.fail("harness ignored SIGTERM for %.0f s" % STOP_TIMEOUT)
        self.stderr = err
        # a clean exit on SIGTERM; under sanitizers also no report
        if self.proc.returncode != 0 or b"Sanitizer" in err or b"runtime error" in err:
            self.counters = {}
            pytest.fail("harness exited %d: %s" % (self.proc.returncode,
                                                   err.decode(errors="replace")[-2000:]))
        self.counters = {}
        for line in out.decode().splitlines():
            words = line.split()
            if len(words) == 3 and words[0] == "counter":
                self.counters[words[1]] = int(words[2])
        return self.counters


@pytest.fixture
def mbserver():
    """mbserver(*args) -> a running Harness (options as mbserver_harness
    takes them); every one started is stopped at the end of the test."""
    started = []

    def start(*args):
        h = Harness(["-p", "0"] + list(args))
        started.append(h)
        return h

    yield start
    for h in started:
        h.stop()


@pytest.fixture
def harness_run():
    """harness_run(*args) -> CompletedProcess of a harness run that is
    expected to end by itself (-m, or a start-up error)."""
    def run(*args):
        require_harness()
        return subprocess.run([HARNESS] + [str(a) for a in args],
                              capture_output=True, timeout=10)
    return run


@pytest.fixture
def harness_csv(harness_run):
    """harness_csv(*args) -> the register map CSV text for those options."""
    def run(*args):
        p = harness_run("-m", *args)
        assert p.returncode == 0, p.stderr
        return p.stdout.decode()
    return run


@pytest.fixture
def stack(tmp_path):
    """The processes of one test (plantrun.Stack), stopped at its end."""
    import plantrun as pr
    s = pr.Stack(tmp_path)
    yield s
    s.close()
