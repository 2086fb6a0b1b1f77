"""The real fkfd against Modbus devices that fail (issue 10).

Shown here: with a thousand idle server clients and RLIMIT_NOFILE 4096, a
plant restart makes the links reconnect on descriptors past FD_SETSIZE
and fkfd neither aborts nor stops polling (libmodbus select()s: fkfd
keeps the link's descriptor low); a device that takes the connection and
never answers, with a 30 s response timeout, does not hold a SIGTERM (the
stop is well inside the unit's TimeoutStopSec of 10 s) and the final
state is still saved.  Loopback only; every wait is bounded.
"""

import os
import re
import resource
import signal
import socket
import subprocess
import sys
import threading
import time

import plantrun as pr
from plantrun import fkfdrun

FD_SETSIZE = 1024
CLIENTS = 1000          # the server's max_clients (its largest)
NOFILE = 4096           # `ulimit -n 4096`
STOP_BOUND = 5.0        # s; the unit's TimeoutStopSec is 10 s
# links kept connected to a hung device: descriptors besides the clients
HELD = 30
HELD_LINK = ('{ name = "x%d"; type = "tcp"; port = %d; poll_period = 1.0; timeout = 30.0;\n'
             '     reconnect_max = 5.0; }')
HELD_SENSOR = ('{ name = "X%d"; link = "x%d"; address = 0; sigma = 0.01;\n'
               '     measures = { level = 1.0; }; bias = 0.2; }')
LOST = re.compile(r"^fkfd: modbus [ab]: connection lost", re.M)
# after an outage a connect is no news (debug); the first reply is
BACK = re.compile(r"^fkfd: modbus [ab]: replying again after ", re.M)


class HungDevice:
    """A TCP server on 127.0.0.1 that accepts and reads, never answers."""

    def __init__(self):
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(8)
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self.conns = []
        self.requests = 0
        self.done = threading.Event()
        self.th = threading.Thread(target=self.run, daemon=True)
        self.th.start()

    def run(self):
        while not self.done.is_set():
            try:
                c, _ = self.sock.accept()
                c.setblocking(False)
                self.conns.append(c)
            except socket.timeout:
                pass
            for c in list(self.conns):
                try:
                    if c.recv(512):
                        self.requests += 1
                except BlockingIOError:
                    pass
                except OSError:
                    self.conns.remove(c)

    def close(self):
        self.done.set()
        self.th.join(5)
        for c in self.conns:
            c.close()
        self.sock.close()


def hung_config(tmp_path, port, server_port, state_dir):
    link = ('{ name = "h"; type = "tcp"; port = %d; poll_period = 1.0; timeout = 30.0;\n'
            '     reconnect_max = 5.0; }' % port)
    sensor = ('{ name = "L0"; link = "h"; address = 0; sigma = 0.005;\n'
              '     measures = { level = 1.0; }; reference = true; }')
    more = ['state = { directory = "%s"; save_interval = 3600; };' % state_dir]
    conf = tmp_path / "hung.conf"
    conf.write_text(fkfdrun.config_text([fkfdrun.STATE_LEVEL], [link], [sensor], server_port,
                                        more=more))
    return str(conf)


def test_stop_does_not_wait_for_a_hung_device(stack, tmp_path):
    dev = HungDevice()
    try:
        state = tmp_path / "state"
        state.mkdir()
        (ps,) = pr.free_ports(1)
        conf = hung_config(tmp_path, dev.port, ps, str(state))
        daemon, reader = stack.serve_fkfd(conf, ps, blocks=2, timeout=15)
        reader.close()
        # a read is in flight: fkfd waits up to 30 s for its reply
        pr.wait_for(lambda: dev.requests >= 1, "a request to the hung device", 10)
        time.sleep(0.3)
        t0 = time.monotonic()
        daemon.p.send_signal(signal.SIGTERM)
        try:
            rc = daemon.p.wait(timeout=40)
        finally:
            took = time.monotonic() - t0
        print("SIGTERM to exit: %.2f s, a reply awaited for up to 30 s" % took)
        log = daemon.text()
        assert rc == 0, log
        assert took < STOP_BOUND, "the stop took %.1f s:\n%s" % (took, log)
        assert "saved %s at stop" % (state / "fkfd.state") in log, log
        assert (state / "fkfd.state").exists()
    finally:
        dev.close()


# Idle clients, held by a process of their own (this one select()s too):
# prints "up" once all are connected, ends when its stdin closes.
HOLDER = """
import socket, sys
port, n = int(sys.argv[1]), int(sys.argv[2])
held = [socket.create_connection(("127.0.0.1", port), timeout=5) for _ in range(n)]
print("up", flush=True)
sys.stdin.read()
"""


def hold_clients(port, n):
    p = subprocess.Popen([sys.executable, "-c", HOLDER, str(port), str(n)],
                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    line = p.stdout.readline()  # bounded: every connect has a 5 s timeout
    assert line.strip() == "up", "the %d clients did not connect" % n
    return p


def release(p):
    p.stdin.close()
    p.wait(timeout=10)


def max_fd(pid):
    return max(int(n) for n in os.listdir("/proc/%d/fd" % pid))


def test_reconnect_past_fd_setsize(stack, tmp_path):
    """The issue's reproducer: max_clients = 1000, ulimit -n 4096, 1000
    idle clients, the plant killed and started again.  HELD more links,
    connected to a device that never answers, stand for the descriptors
    the reporter's fkfd had besides: without them fkfd's lowest free one
    after 1000 clients would still be below FD_SETSIZE."""
    old = resource.getrlimit(resource.RLIMIT_NOFILE)
    assert old[1] == resource.RLIM_INFINITY or old[1] >= NOFILE, \
        "the hard RLIMIT_NOFILE %d is below %d: this cannot be shown here" % (old[1], NOFILE)
    # for fkfd and the clients' holder (inherited)
    resource.setrlimit(resource.RLIMIT_NOFILE, (NOFILE, old[1]))
    holder = None
    dev = HungDevice()
    try:
        pa, pb, ps = pr.free_ports(3)
        links = [HELD_LINK % (i, dev.port) for i in range(HELD)]
        sensors = [HELD_SENSOR % (i, i) for i in range(HELD)]
        text = fkfdrun.tank_config(pa, pb, ps, links=links, sensors=sensors).replace(
            "modbus_server = { port = %d; };" % ps,
            "modbus_server = { port = %d; max_clients = %d; idle_timeout = 600; };"
            % (ps, CLIENTS))
        assert "max_clients" in text
        conf = tmp_path / "fkfd.conf"
        conf.write_text(text)
        sim_conf = tmp_path / "plant.conf"  # plantsim serves links a and b only
        sim_conf.write_text(fkfdrun.tank_config(pa, pb, ps))
        plant = tmp_path / "truth.conf"
        plant.write_text(fkfdrun.tank_plant())
        sim = stack.serve_plant(str(sim_conf), str(plant), (pa, pb))
        daemon, reader = stack.serve_fkfd(str(conf), ps, blocks=2, timeout=15)
        reader.close()
        pid = daemon.p.pid
        pr.wait_for(lambda: len(dev.conns) >= HELD, "the held links connected", 15)

        # the plant goes: both links drop their connections (and descriptors)
        sim.stop()
        pr.wait_for(lambda: len(LOST.findall(daemon.text())) >= 2, "both links down", 10)
        # a thousand idle clients take every low descriptor fkfd has free
        holder = hold_clients(ps, CLIENTS)
        pr.wait_for(lambda: max_fd(pid) >= FD_SETSIZE, "fkfd's descriptors past FD_SETSIZE", 15)
        print("fkfd's highest descriptor with %d clients: %d" % (CLIENTS, max_fd(pid)))

        # the plant comes back: new connections while no low number is free
        stack.serve_plant(str(sim_conf), str(plant), (pa, pb))
        daemon.wait_up(lambda: len(BACK.findall(daemon.text())) >= 2,
                       "both links connected and replying again", 15)
        time.sleep(1.0)  # polling on the new connections
        assert daemon.alive(), daemon.text()[-4000:]
        assert len(LOST.findall(daemon.text())) == 2, daemon.text()[-4000:]
        release(holder)
        holder = None
        # and still serving, publishing
        reader = pr.reader_for(str(conf), ps)
        before = pr.wait_blocks(reader, 1)["block"]
        pr.wait_blocks(reader, before + 5)
        reader.close()
        assert daemon.stop() == 0, daemon.text()[-4000:]
        assert "bit out of range" not in daemon.text()
    finally:
        if holder:
            release(holder)
        dev.close()
        resource.setrlimit(resource.RLIMIT_NOFILE, old)
