"""Fixtures for the integration tests (run from the repo root:
build/venv/bin/python -m pytest -c tests/pytest.ini --rootdir=. tests/integration).

`mbserver` starts build/FLAVOUR/tests/harness/mbserver_harness (plain by
default) on 127.0.0.1 with an ephemeral port and stops it after the test; a missing harness
fails the test, it is never skipped.

Sanitizers: FKFD_FLAVOUR=san runs build/san/fkfd and the san harness
(ASan+UBSan), tsan build/tsan/fkfd (tools/fkfdrun.py).  Every run sends
ASan, LeakSanitizer and ThreadSanitizer reports to files in one folder
(log_path), and a test during which one appears fails with it, whichever
process wrote it (fkfd in a Stack, `fkfd --replay` run directly, the
harness).  UBSan under ASan ignores log_path: it aborts (abort_on_error),
and a Stack's fkfd that died of a signal it was not sent, or whose log
holds a sanitizer report, fails the test at teardown, also when the test
itself stopped it; one still running then must exit 0 on the SIGTERM
that stops it."""

import os
import select
import signal
import subprocess
import tempfile
import time

import pytest

import plantrun

FLAVOUR = plantrun.fkfdrun.flavour()
# FKFD_MBSERVER_HARNESS: another build of it; by default the flavour's
HARNESS = os.environ.get("FKFD_MBSERVER_HARNESS",
                         "build/%s/tests/harness/mbserver_harness" % FLAVOUR)
# ThreadSanitizer's suppressions: reports that are not fkfd's (each entry says why)
TSAN_SUPP = os.path.join(plantrun.ROOT, "tests", "integration", "tsan.supp")
# what a sanitizer's report starts with, in a process's output
REPORT_MARKS = ("ERROR: AddressSanitizer", "ERROR: LeakSanitizer", "WARNING: ThreadSanitizer",
                "runtime error:", "ERROR: UndefinedBehaviorSanitizer")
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
    s = plantrun.Stack(tmp_path)
    yield s
    close_checked(s)


@pytest.fixture
def tsan_stack(tmp_path, monkeypatch):
    """A Stack whose fkfd is build/tsan/fkfd (ThreadSanitizer), whatever
    the run's flavour; checked as `stack` is."""
    monkeypatch.setenv("FKFD_FLAVOUR", "tsan")
    s = plantrun.Stack(tmp_path)
    yield s
    close_checked(s)


# ---- sanitizer reports ----

REPORTS = {"dir": None, "seen": set()}


def pytest_configure(config):
    """Sanitizer options for every process the tests start (a plain
    binary ignores them): stop at the first report, abort so that the exit
    status says so, and write ASan/LSan/TSan reports under one folder."""
    d = tempfile.mkdtemp(prefix="fkfd-sanitizer-reports.")
    REPORTS["dir"] = d

    def add(var, opts):
        os.environ[var] = ":".join(x for x in (os.environ.get(var, ""), opts) if x)
    add("ASAN_OPTIONS", "detect_leaks=1:halt_on_error=1:abort_on_error=1:log_path=%s/asan" % d)
    add("UBSAN_OPTIONS", "print_stacktrace=1:halt_on_error=1:abort_on_error=1")
    add("TSAN_OPTIONS", "halt_on_error=1:exitcode=66:second_deadlock_stack=1:"
        "suppressions=%s:log_path=%s/tsan" % (TSAN_SUPP, d))


def new_reports():
    """Report files written since the last call: [(name, text)]."""
    d = REPORTS["dir"]
    if not d:
        return []
    out = []
    for name in sorted(set(os.listdir(d)) - REPORTS["seen"]):
        REPORTS["seen"].add(name)
        with open(os.path.join(d, name), errors="replace") as f:
            out.append((name, f.read()))
    return out


def fail_on_reports(what):
    found = new_reports()
    if found:
        pytest.fail("%s: sanitizer report%s:\n%s" % (
            what, "s" if len(found) > 1 else "",
            "\n".join("--- %s\n%s" % (n, t[-6000:]) for n, t in found)), pytrace=False)


@pytest.fixture(autouse=True)
def sanitizer_reports(request):
    """Fails the test if any process wrote a sanitizer report meanwhile
    (also in a module fixture's set-up before it, or in the teardown of
    its own fixtures: autouse, so torn down after them)."""
    yield
    fail_on_reports(request.node.nodeid)


def pytest_sessionfinish(session):
    """A report written after the last test's check still fails the run."""
    if new_reports():
        print("\nsanitizer reports in %s written after the last test" % REPORTS["dir"])
        session.exitstatus = 1
    elif REPORTS["dir"]:
        try:
            os.rmdir(REPORTS["dir"])
        except OSError:
            pass


# the signals a test sends its fkfd: dying of one of them is the test's doing
SENT = (-signal.SIGTERM, -signal.SIGKILL, -signal.SIGINT)


def close_checked(stack):
    """Close a Stack, then check each of its fkfd: no death by a signal the
    test did not send (SIGABRT: a sanitizer's report, SIGSEGV...), no TSan
    exit status, no sanitizer report in its log, whatever stopped it; and
    one still running at the end (stopped here, by SIGTERM) exits 0."""
    running = {id(p) for p in stack.procs if p.alive()}
    stack.close()
    bad = []
    for p in stack.procs:
        if not p.name.startswith("fkfd"):
            continue
        rc, log = p.p.returncode, p.text()
        mark = next((m for m in REPORT_MARKS if m in log), None)
        if (rc < 0 and rc not in SENT) or rc == 66 or mark or (id(p) in running and rc != 0):
            bad.append("%s (%s) exited %s%s%s:\n%s" % (
                p.name, p.argv[0], rc, ", its log has %r" % mark if mark else "",
                " when stopped at the test's end" if id(p) in running else "", log[-6000:]))
    if bad:
        pytest.fail("\n".join(bad), pytrace=False)


class MadeDeb:
    """What one `make deb` left: its output, seconds, and the .deb files."""

    def __init__(self, build, result, seconds, debian_before):
        self.build, self.result, self.seconds = build, result, seconds
        self.debian_before = debian_before  # debian/'s listing before the build

    def check(self):
        """The build passed (make deb fails on any lintian error)."""
        r = self.result
        assert r.returncode == 0, "make deb: " + r.stdout[-4000:] + r.stderr[-4000:]
        return r


@pytest.fixture(scope="session")
def made_deb(tmp_path_factory):
    """`make deb` once for every test that needs the package (test_package
    checks it, test_systemd installs it on a real systemd): it is the same
    package, and each building its own took 100 s of CI's 2 cores."""
    build = tmp_path_factory.mktemp("deb") / "b"
    before = plantrun.tree(os.path.join(plantrun.ROOT, "debian"))
    t0 = time.monotonic()
    r = subprocess.run(["make", "deb", "BUILD=%s" % build], cwd=plantrun.ROOT,
                       capture_output=True, text=True, timeout=600)
    return MadeDeb(build, r, time.monotonic() - t0, before)

