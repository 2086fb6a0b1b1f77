"""lcm_scenario - the LCM run of test_lcm.py, inside a private network
namespace (started by the test through lcmrun.netns_argv; it refuses to
run anywhere else).

    lcm_scenario.py --out DIR [--duration S]

The real plant simulator and the real fkfd with LCM on (samples
published too) for --duration seconds; lcm-logger records every channel;
pymodbus reads register snapshots meanwhile; lcm-spy runs headless through
tools/fkfd-spy (with the types jar, with an empty classpath entry, with a
missing jar); afterwards `fkfd --replay` of the --record CSV and of the
LCM log.

Everything it saw goes to DIR/findings.json; the test asserts on it and on
the files in DIR.  Every process is bounded in time and always stopped.
"""

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import lcmrun  # noqa: E402
import plantrun as pr  # noqa: E402
from plantrun import fkfdrun  # noqa: E402

# the tank of test_daemon.py (fkfdrun.TANK_*) with drift and gain priors and LCM on
PRIORS = {"L1": "drift = 0.001;", "T1": "gain = 0.05;"}
LCM = 'lcm = { enabled = true; url = "%s"; publish_samples = true; };'


def only_loopback():
    """Interfaces of this network namespace: must be just lo, up."""
    out = subprocess.run(["ip", "-o", "link", "show"], capture_output=True, text=True,
                         check=True).stdout
    return [line.split(":")[1].strip() for line in out.splitlines()]


def start_logger(stack, path):
    lcmrun.need_tools(lcmrun.LCM_LOGGER)
    # --lcm-url=, not -l: -l is broken in LCM 1.3.1
    assert lcmrun.lcm_receivers() == (0, False), "LCM already in use in this namespace"
    p = stack.start("lcm-logger", [lcmrun.LCM_LOGGER, "--lcm-url=" + lcmrun.URL, path])
    # it says nothing when ready: wait until its socket has joined the group
    p.wait_up(lambda: lcmrun.lcm_receivers() == (1, True), "lcm-logger")
    time.sleep(0.1)
    return p


def spy_runs(out, stack_alive):
    """lcm-spy three ways; while stack_alive() the publisher is running."""
    found = {}
    spy = lcmrun.Spy(["--lcm-url=" + lcmrun.URL], os.path.join(out, "spy.log"))
    try:
        found["types_jar"] = spy.found(25.0)
        found["types_jar_alive"] = spy.p.poll() is None
        time.sleep(1.5)  # it receives fkfd's messages for a moment
        found["types_jar_publisher_alive"] = stack_alive()
    finally:
        found["types_jar_rc"] = spy.stop()
    # an empty types entry: lcm-spy sees only lcm.jar and jchart2d.jar
    spy = lcmrun.Spy(["--lcm-url=" + lcmrun.URL, "--types-jar", ""],
                     os.path.join(out, "spy-empty.log"))
    try:
        found["empty_jar"] = spy.found(25.0)
    finally:
        found["empty_jar_rc"] = spy.stop()
    # a missing types jar: the launcher refuses with a clear error
    missing = os.path.join(out, "no-such-dir", "fkf_types.jar")
    spy = lcmrun.Spy(["--lcm-url=" + lcmrun.URL], os.path.join(out, "spy-missing.log"),
                     env=dict(os.environ, FKFD_SPY_TYPES_JAR=missing))
    try:
        found["missing_jar"] = spy.found(25.0)
        spy.p.wait(timeout=10)
    finally:
        found["missing_jar_rc"] = spy.stop()
    found["missing_jar_text"] = spy.text()
    found["missing_jar_path"] = missing
    return found


def fkfd_run(args, out, findings):
    pa, pb, ps = pr.free_ports(3)  # free inside this namespace
    conf = os.path.join(out, "fkfd.conf")
    with open(conf, "w") as f:
        f.write(fkfdrun.tank_config(pa, pb, ps, PRIORS, more=[LCM % lcmrun.URL]))
    plant = os.path.join(out, "plant.conf")
    with open(plant, "w") as f:
        f.write(fkfdrun.tank_plant())
    findings["conf"] = conf
    record = os.path.join(out, "samples.csv")
    log = os.path.join(out, "run.lcmlog")
    stack = pr.Stack(out)
    snaps = []
    try:
        logger = start_logger(stack, log)
        stack.serve_plant(conf, plant, (pa, pb))
        daemon, reader = stack.serve_fkfd(conf, ps, record=record)
        t0 = time.monotonic()
        spy = {}
        t = threading.Thread(target=lambda: spy.update(spy_runs(out, daemon.alive)))
        t.start()  # lcm-spy while fkfd publishes and the registers are read
        try:
            while time.monotonic() - t0 < args.duration:
                snaps.append(reader.read_snapshot())
                time.sleep(0.3)
        finally:
            t.join()
        findings["spy"] = spy
        reader.close()
        findings["fkfd_rc"] = daemon.stop()
        findings["fkfd_log"] = daemon.text()[-4000:]
        time.sleep(0.5)  # the last messages reach the logger
        findings["logger_rc"] = logger.stop(sig=signal.SIGINT)
        findings["logger_log"] = logger.text()[-4000:]
    finally:
        stack.close()
    findings["snapshots"] = snaps
    for name, src in (("replay_csv", record), ("replay_lcm", log)):
        dst = os.path.join(out, name + ".csv")
        r = subprocess.run([pr.FKFD, "-c", conf, "--replay", src, "--output", dst],
                           capture_output=True, text=True, timeout=60, cwd=pr.ROOT)
        findings[name] = {"rc": r.returncode, "stderr": r.stderr[-4000:], "output": dst}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    ap.add_argument("--duration", type=float, default=10.0)
    args = ap.parse_args()
    findings = {"links": only_loopback()}
    assert findings["links"] == ["lo"], "not in a private network namespace: %s" % (
        findings["links"],)
    try:
        fkfd_run(args, args.out, findings)
    finally:
        with open(os.path.join(args.out, "findings.json"), "w") as f:
            json.dump(findings, f, indent=1)


if __name__ == "__main__":
    main()
