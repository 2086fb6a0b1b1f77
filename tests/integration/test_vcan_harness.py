"""tests/vcan/vcan-run against real vcan interfaces, with can-utils as peers.

Runs natively where the kernel has vcan, else inside user-mode Linux (see
tests/vcan/README). If neither works these tests fail; they are never
skipped. Each case is bounded (vcan-run --timeout, plus a hard limit here)."""

import os
import re
import signal
import subprocess
import time
from pathlib import Path

VCAN_RUN = str(Path(__file__).resolve().parents[1] / "vcan" / "vcan-run")
HARD_LIMIT = 40.0           # seconds, per vcan-run call (its --timeout is lower)
MODE_LINE = re.compile(r"^vcan-run: (native vcan|inside user-mode Linux \S+)$", re.M)
# candump -L: "(1700000000.123456) vcan0 123#DEADBEEF" / "... 123##100112233..."
FRAME = re.compile(r"^\(\d+\.\d+\) (\S+) ([0-9A-F]{3}|[0-9A-F]{8})#(#[0-9A-F])?([0-9A-F]*|R)$")

# Bash run by vcan-run: start candump, wait until its CAN_RAW socket is
# registered on the interface (/proc/net/can/rcvlist_all), send, wait.
WAIT_READY = r"""
ready() {  # ready IFACE: a CAN_RAW receiver is registered on IFACE
    for _ in $(seq 100); do
        grep -Eq "^ +$1 .* raw\$" /proc/net/can/rcvlist_all && return 0
        sleep 0.05
    done
    echo "candump not ready on $1" >&2; return 1
}
"""


def vcan_run(args, timeout=20):
    """Run vcan-run ARGS; returns (status, stdout, stderr) as text."""
    cmd = [VCAN_RUN, "--timeout", str(timeout)] + list(args)
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        out, err = proc.communicate(timeout=HARD_LIMIT)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGTERM)    # lets vcan-run kill UML and clean up
        try:
            out, err = proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
        raise AssertionError("vcan-run did not finish in %.0f s: %r\n%s\n%s"
                             % (HARD_LIMIT, cmd, out, err))
    return proc.returncode, out, err


def mode_of(err):
    m = MODE_LINE.search(err)
    assert m, "no 'vcan-run: ...' mode line on stderr:\n" + err
    return m.group(1)


def frames(out):
    """[(iface, id, fd_flags or None, data)] from candump -L lines in out."""
    got = []
    for line in out.splitlines():
        m = FRAME.match(line)
        if m:
            flags = int(m.group(3)[1], 16) if m.group(3) else None
            got.append((m.group(1), m.group(2), flags, m.group(4)))
    return got


def test_candump_receives_three_frames():
    script = WAIT_READY + r"""
set -e
cat /sys/class/net/vcan0/mtu | sed 's/^/MTU /'
candump -L -n 3 vcan0 & dump=$!
ready vcan0
cansend vcan0 123#DEADBEEF
cansend vcan0 1F334455#1122334455667788
cansend vcan0 7FF#R
wait $dump
if cansend vcan0 123##100 2>/dev/null; then echo "FD SENT"; else echo "FD REFUSED"; fi
"""
    rc, out, err = vcan_run(["--", "bash", "-c", script])
    mode_of(err)
    assert rc == 0, (out, err)
    assert frames(out) == [("vcan0", "123", None, "DEADBEEF"),
                           ("vcan0", "1F334455", None, "1122334455667788"),
                           ("vcan0", "7FF", None, "R")], out
    assert "MTU 16" in out.splitlines(), out          # classic CAN without --fd
    assert "FD REFUSED" in out.splitlines(), out


def test_exit_status_and_streams_carried_out():
    rc, out, err = vcan_run(["--", "sh", "-c", "echo to-stdout; echo to-stderr >&2; exit 3"])
    mode_of(err)
    assert rc == 3, (out, err)
    assert out == "to-stdout\n"
    assert "to-stderr" in err.splitlines()


def test_can_fd_frame_received_intact():
    script = WAIT_READY + r"""
set -e
for i in vcan0 vcan1; do echo "MTU $i $(cat /sys/class/net/$i/mtu)"; done
candump -L -n 2 vcan0 & dump=$!
ready vcan0
cansend vcan0 123##100112233445566778899AABB
cansend vcan0 456#0102
wait $dump
"""
    rc, out, err = vcan_run(["--fd", "--ifaces", "vcan0,vcan1", "--", "bash", "-c", script])
    mode_of(err)
    assert rc == 0, (out, err)
    assert "MTU vcan0 72" in out.splitlines() and "MTU vcan1 72" in out.splitlines(), out
    got = frames(out)
    assert len(got) == 2, out
    iface, can_id, flags, data = got[0]
    assert (iface, can_id, data) == ("vcan0", "123", "00112233445566778899AABB"), out
    # BRS as sent; Linux >= 6.0 also reports CANFD_FDF (0x4) on received FD frames
    assert flags is not None and flags & ~0x4 == 0x1, out
    assert got[1] == ("vcan0", "456", None, "0102"), out


def test_two_runs_at_once_do_not_interfere():
    script = WAIT_READY + r"""
set -e
candump -L vcan0 & dump=$!
ready vcan0
for i in 1 2 3; do cansend vcan0 $ID#0$i; sleep 0.2; done
sleep 0.3; kill $dump; wait $dump || true
"""
    procs = []
    for can_id in ("111", "222"):
        env = dict(os.environ, ID=can_id)
        procs.append(subprocess.Popen(
            [VCAN_RUN, "--timeout", "20", "--", "bash", "-c", script], env=env,
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            text=True))
    results = []
    for p in procs:
        try:
            out, err = p.communicate(timeout=HARD_LIMIT)
        except subprocess.TimeoutExpired:
            for q in procs:
                q.send_signal(signal.SIGTERM)
            raise
        results.append((p.returncode, out, err))
    for can_id, (rc, out, err) in zip(("111", "222"), results):
        mode_of(err)
        assert rc == 0, (out, err)
        assert frames(out) == [("vcan0", can_id, None, "0%d" % i) for i in (1, 2, 3)], out


def test_timeout_kills_the_run():
    # inside user-mode Linux the timeout covers the boot too: 10 s, not 3,
    # so that a loaded machine's slow boot still reaches "started" (3 s
    # failed a correct run at load 8); the command would take 300 s
    start = time.monotonic()
    cmd = [VCAN_RUN, "--timeout", "10", "--", "sh", "-c", "echo started; sleep 300; echo never"]
    res = subprocess.run(cmd, stdin=subprocess.DEVNULL, capture_output=True, text=True,
                         timeout=HARD_LIMIT)
    took = time.monotonic() - start
    mode_of(res.stderr)
    assert res.returncode == 124, res
    assert res.stdout == "started\n", res
    assert "timed out after 10 s" in res.stderr, res
    assert took < 60, took  # killed at the timeout, not after the command's 300 s


def test_native_path_inside_a_vcan_kernel():
    # The native way (private namespaces) run where vcan surely exists:
    # inside vcan-run itself. The outer namespace must stay as it was.
    inner = "%s --fd --ifaces vcan7 -- sh -c 'echo \"INNER $(cat /sys/class/net/vcan7/mtu)\"; exit 5'" % VCAN_RUN
    script = inner + "; echo \"INNER_RC $?\"; ls /sys/class/net | sed 's/^/OUTER /'"
    rc, out, err = vcan_run(["--", "bash", "-c", script])
    assert rc == 0, (out, err)
    assert "vcan-run: native vcan" in err.splitlines(), err
    lines = out.splitlines()
    assert "INNER 72" in lines and "INNER_RC 5" in lines, out
    assert "OUTER vcan0" in lines and "OUTER vcan7" not in lines, out


def test_no_way_to_run_fails_with_status_2(tmp_path):
    marker = tmp_path / "ran"
    env = dict(os.environ, VCAN_RUN_UML=str(tmp_path / "no-such-linux.uml"))
    res = subprocess.run([VCAN_RUN, "--mode", "uml", "--", "touch", str(marker)],
                         env=env, stdin=subprocess.DEVNULL, capture_output=True,
                         text=True, timeout=HARD_LIMIT)
    assert res.returncode == 2, res
    assert "user-mode-linux kmod iproute2 can-utils" in res.stderr, res
    assert not marker.exists()
