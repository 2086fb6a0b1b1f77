"""lcm_fail_scenario - test_lcm.py's run of a model the core refuses at
run time, inside a private network namespace (started by the test through
lcmrun.netns_argv; it refuses to run anywhere else).

    lcm_fail_scenario.py --out DIR

A real core failure, not a test hook: one state whose dynamics multiply
it by 1e6 per block (the largest |dynamics| the configuration takes) and
a sensor on a link nobody answers.  Every block is a forecast, the
state's variance grows 1e12-fold per block, and after some 25 blocks the
core refuses the step (its result would not be finite), and every block
after it.  Meanwhile: fkfd's LCM messages (PyPI lcm on udpm, decoded by
lcm-gen's Python types, lcmrun), its registers (pymodbus, fkfdmap), one
`fkfd --status`, and fkfd's log.  Everything to DIR/findings.json.
Every wait is bounded; every process is stopped.
"""

import argparse
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import lcm  # noqa: E402

import lcmrun  # noqa: E402
import plantrun as pr  # noqa: E402
from lcm_scenario import only_loopback  # noqa: E402
from plantrun import fkfdrun  # noqa: E402

STATE = ('{ name = "x"; unit = "m"; initial = 1.0; initial_sigma = 1.0; '
         'process_noise = 0.1; }')
SENSOR = ('{ name = "S"; link = "a"; address = 0; sigma = 0.01; measures = { x = 1.0; };\n'
          '     reference = true; }')
FAILED = 4          # block status: not estimated
FAILURES = 8        # failed blocks to see on LCM before the registers are read
TIMEOUT = 30.0


def run(out, findings):
    dead, ps = pr.free_ports(2)  # nobody listens on `dead`: no sample ever
    conf = os.path.join(out, "fkfd.conf")
    with open(conf, "w") as f:
        f.write(fkfdrun.config_text(
            [STATE], [fkfdrun.tcp_link("a", dead)], [SENSOR], ps,
            more=["dynamics = [ 1e6 ];",
                  'lcm = { enabled = true; url = "%s"; };' % lcmrun.URL]))
    classes = lcmrun.generate_types(os.path.join(out, "pytypes"))
    health, estimates = [], []

    def on_message(channel, data):
        name, msg = lcmrun.decode_event(channel, data, classes)
        if name == "health_t":
            health.append({"block": msg.block, "block_errors": msg.block_errors,
                           "block_error": msg.block_error, "utime": msg.utime})
        elif name == "estimate_t":
            estimates.append({"block": msg.block, "status": msg.status, "time": msg.time,
                              "state": list(msg.state), "sd": list(msg.state_sd)})

    lc = lcm.LCM(lcmrun.URL)
    for ch in ("FKF_HEALTH", "FKF_ESTIMATE"):
        lc.subscribe(ch, on_message)
    stack = pr.Stack(out)
    try:
        daemon = stack.fkfd(conf)
        daemon.wait_up(lambda: pr.port_open(ps), "fkfd's Modbus server", TIMEOUT)
        end = time.monotonic() + TIMEOUT
        while time.monotonic() < end and sum(e["status"] == FAILED
                                             for e in estimates) < FAILURES:
            lc.handle_timeout(100)
        reader = pr.reader_for(conf, ps)
        try:
            findings["snapshot"] = reader.read_snapshot()
        finally:
            reader.close()
        st = subprocess.run([pr.FKFD, "-c", conf, "--status"], capture_output=True,
                            text=True, timeout=20, cwd=pr.ROOT)
        findings["status"] = {"rc": st.returncode, "stdout": st.stdout, "stderr": st.stderr}
        for _ in range(5):  # what was sent meanwhile
            lc.handle_timeout(100)
        findings["alive"] = daemon.alive()
        findings["fkfd_rc"] = daemon.stop()
        findings["fkfd_log"] = daemon.text()[-6000:]
    finally:
        stack.close()
    findings["health"] = health
    findings["estimates"] = estimates


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    findings = {"links": only_loopback()}
    assert findings["links"] == ["lo"], "not in a private network namespace: %s" % (
        findings["links"],)
    try:
        run(args.out, findings)
    finally:
        with open(os.path.join(args.out, "findings.json"), "w") as f:
            json.dump(findings, f, indent=1)


if __name__ == "__main__":
    main()
