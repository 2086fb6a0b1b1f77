"""A long block (block_period = 3600, issue 10 defect 6): READY must not
wait for the first block (systemd's start timeout is 90 s by default), and
SIGTERM must not wait for the block's end (TimeoutStopSec=10s): fkfd stops
promptly and saves its state.  The test owns the notify socket (what
systemd would read); the one link is a port nothing listens on.  The
bounds are generous (the block is an hour): they tell "waits for the
block" from "does not", they are no speed target."""

import os
import signal
import socket
import subprocess
import time

import plantrun as pr
from plantrun import fkfdrun

BOUND = 20.0  # s; the block closes after 4500 s (3600 + its grace)


def conf_text(dead, port, state):
    text = fkfdrun.config_text(
        ['{ name = "x"; }'],
        ['{ name = "a"; type = "tcp"; port = %d; timeout = 0.05; poll_period = 1.0; }' % dead],
        ['{ name = "s"; link = "a"; address = 0; sigma = 1.0; measures = { x = 1.0; };\n'
         '    reference = true; }'], port, window=None,
        more=['state = { directory = "%s"; };' % state])
    return text.replace("block_period = 0.1;", "block_period = 3600;")


def receive(sock, msgs, until, timeout):
    """Notify messages into msgs until until(msgs) or timeout s."""
    end = time.monotonic() + timeout
    while time.monotonic() < end and not until(msgs):
        try:
            msgs.append((time.monotonic(), sock.recv(4096).decode()))
        except socket.timeout:
            pass
    return until(msgs)


def start(tmp_path):
    """fkfd on a 3600 s block with the test's notify socket: (proc, sock,
    log path, state folder, server port)."""
    dead, port = pr.free_ports(2)
    state = tmp_path / "state"
    state.mkdir()
    conf = tmp_path / "c.conf"
    conf.write_text(conf_text(dead, port, state))
    sock_path = str(tmp_path / "notify")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(sock_path)
    sock.settimeout(0.2)
    env = dict(os.environ, NOTIFY_SOCKET=sock_path)
    for k in ("WATCHDOG_USEC", "WATCHDOG_PID", "LISTEN_FDS", "LISTEN_PID"):
        env.pop(k, None)
    log_path = str(tmp_path / "fkfd.log")
    p = subprocess.Popen([pr.need(pr.FKFD), "-c", str(conf)], env=env,
                         stderr=open(log_path, "w"))
    return p, sock, log_path, state, port


def stop(p, sock):
    if p.poll() is None:
        p.kill()
        p.wait()
    sock.close()


def test_ready_does_not_wait_for_an_hour_long_block(tmp_path):
    p, sock, log_path, state, port = start(tmp_path)
    msgs = []
    try:
        t0 = time.monotonic()
        ready = receive(sock, msgs, lambda m: any("READY=1" in x for _, x in m), BOUND)
        log = open(log_path).read()
        assert ready, "no READY within %g s of the start (a 3600 s block):\n%s\n%s" % (
            BOUND, msgs, log)
        assert p.poll() is None, log
        # ready: the server serves (busy until the first block), and says when it comes
        assert pr.port_open(port)
        assert "ready: serving; the first block closes 4500 s after the start" in log, log
        print("READY after %.2f s" % ([t for t, x in msgs if "READY=1" in x][0] - t0))
    finally:
        stop(p, sock)


def test_sigterm_mid_block_stops_promptly_and_saves(tmp_path):
    p, sock, log_path, state, port = start(tmp_path)
    msgs = []
    try:
        pr.wait_for(lambda: pr.port_open(port) or p.poll() is not None, "fkfd's server", BOUND)
        assert p.poll() is None, open(log_path).read()
        # some time into the block, so that the stop comes mid-block
        time.sleep(1.0)
        t_term = time.monotonic()
        p.send_signal(signal.SIGTERM)
        try:
            rc = p.wait(timeout=BOUND)
        except subprocess.TimeoutExpired:
            rc = None
        assert rc == 0, "fkfd did not exit within %g s of SIGTERM mid-block (exit %s):\n%s" % (
            BOUND, rc, open(log_path).read())
        receive(sock, msgs, lambda m: any("STOPPING=1" in x for _, x in m), 1.0)
        assert any("STOPPING=1" in x for _, x in msgs), msgs
        log = open(log_path).read()
        # what it learnt is saved at stop
        assert (state / "fkfd.state").exists(), log
        assert "state: saved %s/fkfd.state at stop" % state in log, log
        print("exit %.2f s after SIGTERM" % (time.monotonic() - t_term))
    finally:
        stop(p, sock)
