"""Configurations that are valid but cannot work here (issue 10, defect 6):
an estimator of terabytes, and one whose block takes longer to estimate
than the block lasts.  `--check` refuses both, naming what takes the
memory or the time (with --allow-large / --allow-slow: a warning); the
start, a replay and a reload refuse what --check refuses for memory, before
anything large is allocated.  Every link is a port nothing listens on:
nothing here needs a plant."""

import os
import re
import signal
import subprocess
import time

import plantrun as pr
from plantrun import fkfdrun


def plant_conf(n_sensors, window, block=0.1, terms="bias = 0.5;", more=(), port=None):
    """n_sensors on one state over one dead TCP link (the first a
    reference, the others with `terms`), fkfd's server on port (default:
    a free one): (text, port)."""
    dead, free = pr.free_ports(2)
    port = port or free
    sensors = ['{ name = "s%d"; link = "a"; address = %d; sigma = 1.0; measures = { x = 1.0; };'
               ' %s }' % (i, 2 * i, terms if i else "reference = true;")
               for i in range(n_sensors)]
    text = fkfdrun.config_text(
        ['{ name = "x"; }'],
        ['{ name = "a"; type = "tcp"; port = %d; timeout = 0.05; poll_period = 0.1; }' % dead],
        sensors, port, window=None,
        more=["calibration = { window = %d; };" % window] + list(more))
    return text.replace("block_period = 0.1;", "block_period = %g;" % block), port


def write(tmp_path, text, name="c.conf"):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def check(conf, *flags, env=None):
    return subprocess.run([pr.need(pr.FKFD), "-c", conf, "--check"] + list(flags),
                          capture_output=True, text=True, timeout=120, env=env)


def total_mib(stdout):
    m = re.search(r"^  total +([\d.]+) (KiB|MiB|GiB|TiB)$", stdout, re.M)
    assert m, stdout
    return float(m.group(1)) * {"KiB": 1 / 1024, "MiB": 1, "GiB": 1024, "TiB": 1024 ** 2}[m.group(2)]


# 200 sensors, 597 calibration terms: a window of 1e7 blocks (the longest
# calibration.window takes) is 365 GiB, one of 60000 blocks 2.1 GiB.  (The
# issue's two were 13 TiB and 17 GB, when the window ring kept W m^2 / 2
# numbers; it keeps W (m + 2 n m) since issue 12.)
ALL_TERMS = "bias = 0.5; drift = 0.001; gain = 0.01;"


def test_check_refuses_hundreds_of_gigabytes_and_a_few(tmp_path):
    for window, size in ((10000000, "365.03 GiB"), (60000, "GiB")):
        conf = write(tmp_path, plant_conf(200, window, terms=ALL_TERMS)[0])
        r = check(conf)
        assert r.returncode == 1, (window, r.stdout, r.stderr)
        assert ": valid" not in r.stdout, r.stdout
        msg = r.stderr.strip()
        assert msg.startswith(conf + ": memory_budget: fkfd would fix "), msg
        assert "beyond memory_budget = 1024 MiB" in msg, msg
        assert "the estimator takes" in msg and size in msg, msg
        assert "calibration.window = %d blocks of 597 calibration terms" % window in msg, msg
        # the footprint is still printed, to see what to cut; never timed
        assert "estimator" in r.stdout and total_mib(r.stdout) > 1024, r.stdout
        assert "step: not timed (the footprint is beyond memory_budget)" in r.stdout, r.stdout

        # --allow-large: valid, with the same message as a warning
        r = check(conf, "--allow-large")
        assert r.returncode == 0, r.stderr
        assert r.stdout.startswith(conf + ": valid\n"), r.stdout
        assert "warning: " + msg + " (allowed: --allow-large)" in r.stdout, r.stdout


def test_check_counts_the_state_captures(tmp_path):
    """With the state kept, the checkpoint is captured into a buffer of its
    own and the file read at start is there too: a budget that holds the
    estimator but not its two images refuses only then."""
    text, _ = plant_conf(60, 200, terms=ALL_TERMS)
    conf = write(tmp_path, text)
    r = check(conf)
    assert r.returncode == 0, r.stderr
    alone = total_mib(r.stdout)
    assert "state capture" not in r.stdout, r.stdout
    state = tmp_path / "state"
    state.mkdir()
    kept = write(tmp_path, text + 'state = { directory = "%s"; };\n' % state, "kept.conf")
    r = check(kept)
    assert r.returncode == 0, r.stderr
    m = re.search(r"^  state capture +([\d.]+) MiB$", r.stdout, re.M)
    assert m, r.stdout
    capture = float(m.group(1))
    assert abs(total_mib(r.stdout) - (alone + capture)) < 0.02, r.stdout
    budget = int(alone + capture / 2)
    assert alone < budget < alone + capture
    assert check(write(tmp_path, text + "memory_budget = %d;\n" % budget, "b1.conf")).returncode == 0
    r = check(write(tmp_path, text + "memory_budget = %d;\n" % budget +
                    'state = { directory = "%s"; };\n' % state, "b2.conf"))
    assert r.returncode == 1 and "memory_budget = %d MiB" % budget in r.stderr, r.stderr


def test_check_refuses_a_step_longer_than_half_the_block(tmp_path):
    """300 sensors with every term (897 calibration parameters) in 1 ms
    blocks: a block's estimation takes hundreds of milliseconds (measured
    on synthetic blocks of the configured size), far beyond half a block."""
    conf = write(tmp_path, plant_conf(300, 0, block=0.001, terms=ALL_TERMS)[0])
    r = check(conf)
    assert r.returncode == 1, (r.stdout, r.stderr)
    assert ": valid" not in r.stdout, r.stdout
    msg = r.stderr.strip()
    m = re.match(re.escape(conf) + r": block_period: a block's estimation takes ([\d.e+-]+) s, "
                 r"(\d+) % of the block period of 0.001 s \(at most 50 %", msg)
    assert m, msg
    assert float(m.group(1)) > 0.0005 and int(m.group(2)) > 50, msg
    assert "--allow-slow runs it anyway" in msg, msg
    step = re.search(r"^step: ([\d.e+-]+) ms a block \((\d) synthetic blocks of (\d+) samples "
                     r"timed\)", r.stdout, re.M)
    assert step and int(step.group(3)) == 300, r.stdout
    # the timing stopped early: a slow step is not timed five times
    assert int(step.group(2)) < 5, r.stdout

    r = check(conf, "--allow-slow")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith(conf + ": valid\n"), r.stdout
    assert re.search(r"^warning: .*block_period: a block's estimation takes .* "
                     r"\(allowed: --allow-slow\)$", r.stdout, re.M), r.stdout


def test_check_times_a_small_plant_and_says_valid(tmp_path):
    conf = write(tmp_path, plant_conf(4, 600)[0])
    r = check(conf)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith(conf + ": valid\n"), r.stdout
    step = re.search(r"^step: ([\d.e+-]+) ms a block \((\d) synthetic blocks of (\d+) samples "
                     r"timed\), ([\d.e+-]+) % of the block period \(at most 50 %\)$",
                     r.stdout, re.M)
    assert step, r.stdout
    # each sensor's polls in a 0.1 s block at its fullest: floor(0.1 / 0.1) + 1
    assert int(step.group(3)) == 8, r.stdout
    assert "warning" not in r.stdout, r.stdout


def test_check_says_which_core_runs(tmp_path):
    """The core's instruction-set variant (fkf_isa; the plain build has
    baseline, x86-64-v3 and x86-64-v4, FKF_ISA chooses); one FKF_ISA
    does not name is refused, with the reason, and the check fails."""
    conf = write(tmp_path, plant_conf(2, 600)[0])
    r = check(conf)
    assert r.returncode == 0, r.stderr
    assert re.search(r"^core: (baseline|x86-64-v3|x86-64-v4) instruction set$", r.stdout,
                     re.M), r.stdout
    env = dict(os.environ, FKF_ISA="baseline")
    r = check(conf, env=env)
    assert r.returncode == 0 and "\ncore: baseline instruction set\n" in r.stdout, r.stdout
    env["FKF_ISA"] = "avx9"
    r = check(conf, env=env)
    why = "FKF_ISA=avx9: not baseline, v3, v4 or auto"
    assert r.returncode == 1 and "\ncore: refused: %s\n" % why in r.stdout, r.stdout
    assert why in r.stderr, r.stderr


def test_flags_outside_their_modes_are_usage_errors(tmp_path):
    conf = write(tmp_path, plant_conf(2, 600)[0])
    for argv in (["--allow-slow"], ["--register-map", "--allow-large"]):
        r = subprocess.run([pr.need(pr.FKFD), "-c", conf] + argv, capture_output=True,
                           text=True, timeout=30)
        assert r.returncode == 2 and r.stderr.startswith("usage:"), (argv, r.stderr)


def wait_exit(p, timeout):
    try:
        return p.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        return None


def run_briefly(argv, log_path, timeout=20):
    """argv's exit status within timeout s (None: it was still running
    and is killed) and its output."""
    with open(log_path, "w+") as log:
        p = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT)
        try:
            rc = wait_exit(p, timeout)
        finally:
            if p.poll() is None:
                p.kill()
                p.wait()
        log.seek(0)
        return rc, log.read()


def test_start_refuses_hundreds_of_gigabytes_before_allocating(tmp_path):
    """730 GiB (the estimator and its state captures): refused as a
    configuration error (exit 1: systemd does not restart it) naming
    memory_budget, not an "out of memory" at run time."""
    conf = write(tmp_path, plant_conf(200, 10000000, terms=ALL_TERMS)[0])
    rc, out = run_briefly([pr.need(pr.FKFD), "-c", conf], str(tmp_path / "fkfd.log"))
    assert rc == 1, (rc, out)
    assert conf + ": memory_budget: fkfd would fix 730.04 GiB at start-up" in out, out


def test_start_and_replay_refuse_what_check_refuses(tmp_path):
    """A few MiB with memory_budget = 1: the daemon exits 1 (a
    configuration error: systemd does not restart it) with the message of
    --check and never serves; so does a replay; --allow-large runs it."""
    text, port = plant_conf(40, 600, terms=ALL_TERMS, more=["memory_budget = 1;"])
    conf = write(tmp_path, text)
    r = check(conf)
    assert r.returncode == 1, r.stdout
    msg = r.stderr.strip()
    assert ": memory_budget: " in msg, msg

    rc, out = run_briefly([pr.need(pr.FKFD), "-c", conf], str(tmp_path / "fkfd.log"))
    assert rc == 1, "fkfd started (exit %s) with a footprint beyond its budget" % rc
    assert msg in out, out
    assert not pr.port_open(port)

    samples = tmp_path / "samples.csv"
    samples.write_text("time,sensor,value\n0.05,s0,1.0\n")
    r = subprocess.run([pr.FKFD, "-c", conf, "--replay", str(samples), "--output",
                        str(tmp_path / "out.csv")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and msg in r.stderr, r.stderr
    assert not (tmp_path / "out.csv").exists()

    stack = pr.Stack(tmp_path)
    try:
        d = stack.fkfd(conf, extra=["--allow-large"])
        d.wait_up(lambda: pr.port_open(port), "fkfd's Modbus server", 20)
        assert msg + " (allowed: --allow-large)" in d.text(), d.text()
        assert d.stop() == 0, d.text()
    finally:
        stack.close()


def test_reload_refuses_what_check_refuses(tmp_path):
    """SIGHUP with a configuration beyond its budget: refused with the
    message, and the running one goes on."""
    text, port = plant_conf(3, 600)
    conf = write(tmp_path, text)
    stack = pr.Stack(tmp_path)
    try:
        d = stack.fkfd(conf)
        d.wait_up(lambda: pr.port_open(port), "fkfd's Modbus server", 20)
        big, _ = plant_conf(40, 600, terms=ALL_TERMS, more=["memory_budget = 1;"], port=port)
        with open(conf, "w") as f:
            f.write(big)
        d.p.send_signal(signal.SIGHUP)
        d.wait_up(lambda: "keeping the running configuration" in d.text(), "the reload refused",
                  20)
        line = [ln for ln in d.text().splitlines() if "keeping the running configuration" in ln]
        assert ": memory_budget: fkfd would fix " in line[0], line
        time.sleep(0.5)
        assert d.alive() and pr.port_open(port)
        assert d.stop() == 0, d.text()
    finally:
        stack.close()
