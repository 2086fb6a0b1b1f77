"""fkfd as a service: the unit files (fkfd.service, fkfd.socket) as
systemd-analyze verifies and rates them, make install, the sd_notify
protocol (READY after the first block, WATCHDOG while alive, STOPPING on
the way out), received on a notify socket the test owns, and socket
activation (a listening socket passed as systemd passes it, LISTEN_FDS).
Tests under a real systemd come with the systemd harness."""

import fcntl
import os
import re
import signal
import socket
import subprocess
import time

import plantrun as pr
from plantrun import fkfdrun


def conf_text(dead, port):
    """One sensor on a link nothing answers on; fkfd's server on port."""
    return fkfdrun.config_text(
        ['{ name = "x"; }'], ['{ name = "a"; type = "tcp"; port = %d; timeout = 0.05; }' % dead],
        ['{ name = "s"; link = "a"; address = 0; sigma = 1.0; measures = { x = 1.0; };\n'
         '    reference = true; }'], port, window=None)


SERVICE = os.path.join(pr.ROOT, "systemd", "fkfd.service")
SOCKET = os.path.join(pr.ROOT, "systemd", "fkfd.socket")
MAX_EXPOSURE = 1.5  # issue 9


def unit_for(tmp_path, binary, conf):
    """fkfd.service with binary and conf for the installed paths, and
    fkfd.socket beside it (its Service= is resolved there)."""
    text = open(SERVICE).read()
    assert "ExecStart=/usr/local/bin/fkfd -c /etc/fkfd/fkfd.conf" in text
    path = tmp_path / "fkfd.service"
    path.write_text(text.replace("/usr/local/bin/fkfd", binary)
                    .replace("/etc/fkfd/fkfd.conf", conf))
    (tmp_path / "fkfd.socket").write_text(open(SOCKET).read())
    return str(path)


def verify(*units):
    r = subprocess.run(["systemd-analyze", "verify"] + list(units), capture_output=True,
                       text=True)
    assert r.returncode == 0 and not r.stderr.strip(), r.stderr


def test_unit_file_verifies(tmp_path):
    unit = unit_for(tmp_path, pr.need(pr.FKFD), os.path.join(pr.ROOT, "conf", "demo.conf"))
    verify(unit)
    text = open(unit).read()
    for key in ("Type=notify", "NotifyAccess=main", "WatchdogSec=", "Restart=on-failure",
                "ExecReload=/bin/kill -HUP $MAINPID", "StateDirectory=fkfd",
                "ConfigurationDirectory=fkfd", "NoNewPrivileges=yes", "ProtectSystem=strict",
                "DevicePolicy=closed", "SupplementaryGroups=dialout"):
        assert re.search("^" + re.escape(key), text, re.M), key
    # the families fkfd's links and outputs need stay allowed
    families = re.search(r"^RestrictAddressFamilies=(.*)$", text, re.M).group(1).split()
    assert set(families) >= {"AF_INET", "AF_INET6", "AF_CAN", "AF_UNIX"}, families


def test_no_restart_on_a_configuration_error():
    """RestartPreventExitStatus= names fkfd's exit status for a bad
    configuration (src/app/main.c), so a broken file is not restarted
    every RestartSec."""
    main_c = open(os.path.join(pr.ROOT, "src", "app", "main.c")).read()
    code = re.search(r"EXIT_CONFIG = (\d+)", main_c).group(1)
    prevent = re.search(r"^RestartPreventExitStatus=(.*)$", open(SERVICE).read(), re.M)
    assert prevent and code in prevent.group(1).split(), prevent


def test_socket_unit_verifies(tmp_path):
    unit_for(tmp_path, pr.need(pr.FKFD), os.path.join(pr.ROOT, "conf", "demo.conf"))
    verify(str(tmp_path / "fkfd.socket"))
    lines = open(SOCKET).read().splitlines()
    for key in ("ListenStream=502", "Accept=no", "Service=fkfd.service"):
        assert key in lines, key


def exposure(unit):
    """systemd-analyze security --offline=true's overall exposure of unit."""
    r = subprocess.run(["systemd-analyze", "security", "--offline=true", "--no-pager", unit],
                       capture_output=True, text=True)
    m = re.search(r"Overall exposure level for \S+: (\d+\.\d+)", r.stdout)
    assert m, r.stdout + r.stderr
    return float(m.group(1))


def test_service_exposure(tmp_path):
    """At most 1.5, and the figure the unit's comment records is the one
    measured (so it cannot go stale)."""
    got = exposure(SERVICE)
    assert got <= MAX_EXPOSURE, "exposure %.1f > %.1f" % (got, MAX_EXPOSURE)
    # also on the unit as installed (other paths, same settings)
    unit = unit_for(tmp_path, pr.need(pr.FKFD), os.path.join(pr.ROOT, "conf", "demo.conf"))
    assert exposure(unit) == got
    # systemd-analyze's own threshold (tenths) agrees
    r = subprocess.run(["systemd-analyze", "security", "--offline=true", "--no-pager",
                        "--threshold=%d" % round(MAX_EXPOSURE * 10), SERVICE],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    noted = re.search(r"^# Measured exposure: (\d+\.\d+)", open(SERVICE).read(), re.M)
    assert noted and float(noted.group(1)) == got, (noted and noted.group(1), got)


def test_make_install_into_destdir(tmp_path):
    dest = tmp_path / "root"
    r = subprocess.run(["make", "-s", "install", "DESTDIR=%s" % dest], cwd=pr.ROOT,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    for f in ("usr/local/sbin/fkfd", "etc/fkfd/fkfd.conf", "etc/systemd/system/fkfd.service",
              "etc/systemd/system/fkfd.socket", "usr/local/share/doc/fkfd/README.md"):
        assert (dest / f).exists(), f
    # the installed configuration is the template, refused until edited
    # (tests/integration/test_package.py checks the message)
    r = subprocess.run([str(dest / "usr/local/sbin/fkfd"), "-c", str(dest / "etc/fkfd/fkfd.conf"),
                        "--check"], capture_output=True, text=True)
    assert r.returncode == 1 and ": template: " in r.stderr, r.stderr
    # a second install keeps an edited configuration
    (dest / "etc/fkfd/fkfd.conf").write_text("# edited\n")
    subprocess.run(["make", "-s", "install", "DESTDIR=%s" % dest], cwd=pr.ROOT, check=True,
                   capture_output=True, timeout=300)
    assert (dest / "etc/fkfd/fkfd.conf").read_text() == "# edited\n"


def test_notify_ready_watchdog_stopping(tmp_path):
    dead, port = pr.free_ports(2)
    conf = tmp_path / "c.conf"
    conf.write_text(conf_text(dead, port))
    sock_path = str(tmp_path / "notify")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(sock_path)
    sock.settimeout(0.2)
    env = dict(os.environ, NOTIFY_SOCKET=sock_path, WATCHDOG_USEC="400000")
    env.pop("WATCHDOG_PID", None)
    p = subprocess.Popen([pr.need(pr.FKFD), "-c", str(conf)], env=env,
                         stderr=open(str(tmp_path / "fkfd.log"), "w"))
    msgs = []  # (time, message)
    try:
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            try:
                msgs.append((time.monotonic(), sock.recv(4096).decode()))
            except socket.timeout:
                pass
        ready = [t for t, m in msgs if "READY=1" in m]
        assert len(ready) == 1, msgs
        # READY only once a block is served
        reader = pr.reader_for(str(conf), port)
        assert reader.read_snapshot()["block"] >= 1
        reader.close()
        dogs = [t for t, m in msgs if "WATCHDOG=1" in m and t > ready[0]]
        assert len(dogs) >= 5, msgs  # every 100 ms while the estimator runs
        assert any(m.startswith("STATUS=") for _, m in msgs), msgs
        # the STATUS line names the links down (systemctl status shows it)
        assert any(m.startswith("STATUS=") and "links up 0/1 (down: a)" in m for _, m in msgs), msgs
        p.send_signal(signal.SIGTERM)
        end = time.monotonic() + 3.0
        while time.monotonic() < end and not any("STOPPING=1" in m for _, m in msgs):
            try:
                msgs.append((time.monotonic(), sock.recv(4096).decode()))
            except socket.timeout:
                pass
        assert any("STOPPING=1" in m for _, m in msgs), msgs
        assert p.wait(timeout=5) == 0
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
        sock.close()


def activation(socks, n=None):
    """The environment and preexec_fn for a child that gets socks as
    fds 3, 4, ... the way systemd passes them: LISTEN_FDS (n, default
    their number); LISTEN_PID is set by the `sh -c` of activated()."""
    env = dict(os.environ, LISTEN_FDS=str(len(socks) if n is None else n))
    for k in ("LISTEN_PID", "LISTEN_FDNAMES", "NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID"):
        env.pop(k, None)

    def place():
        # out of the way first, so that no dup2 overwrites a later source
        high = [fcntl.fcntl(s.fileno(), fcntl.F_DUPFD, 100) for s in socks]
        for i, fd in enumerate(high):
            os.dup2(fd, 3 + i)  # inheritable: no close-on-exec
            os.close(fd)
    return env, place


def activated(conf):
    """fkfd -c conf, run by sh with LISTEN_PID=its own pid: exec keeps
    the pid, so the fkfd it becomes sees its own."""
    return ["sh", "-c", 'LISTEN_PID=$$ exec "$0" "$@"', pr.need(pr.FKFD), "-c", str(conf)]


def test_socket_activation_without_systemd(tmp_path):
    """What fkfd.socket does, done by the test: a listening socket on
    127.0.0.1 (ephemeral port) as fd 3, LISTEN_FDS=1 and LISTEN_PID=fkfd's
    pid (sh sets it, then execs fkfd in its place).  fkfd serves its
    registers there, and not on the configured port."""
    dead, configured = pr.free_ports(2)
    conf = tmp_path / "c.conf"
    conf.write_text(conf_text(dead, configured))
    lsock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    lsock.bind(("127.0.0.1", 0))
    lsock.listen(16)
    port = lsock.getsockname()[1]
    env, place = activation([lsock])
    log_path = str(tmp_path / "fkfd.log")
    p = subprocess.Popen(activated(conf), env=env, stderr=open(log_path, "w"),
                         preexec_fn=place, close_fds=False)
    lsock.close()  # fkfd's copy is the one served
    try:
        reader = pr.reader_for(str(conf), port)
        snap = pr.wait_blocks(reader, 1)
        assert snap["block"] >= 1
        reader.close()
        assert not pr.port_open(configured), "fkfd also bound its configured port"
        log = open(log_path).read()
        assert "modbus server on 127.0.0.1:%d (socket from systemd)" % port in log, log
    finally:
        p.send_signal(signal.SIGTERM)
        try:
            assert p.wait(timeout=5) == 0, open(log_path).read()
        finally:
            if p.poll() is None:
                p.kill()
                p.wait()


def test_socket_activation_refuses_what_it_cannot_serve(tmp_path):
    """Two sockets passed (ListenStream= twice): fkfd says what it
    expected and exits with its run-time status (3), not with a bad
    configuration's."""
    dead, configured = pr.free_ports(2)
    conf = tmp_path / "c.conf"
    conf.write_text(conf_text(dead, configured))
    socks = [socket.socket(socket.AF_INET, socket.SOCK_STREAM) for _ in range(2)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
        s.listen(1)

    env, place = activation(socks)
    r = subprocess.run(activated(conf), env=env, capture_output=True, text=True,
                       preexec_fn=place, close_fds=False, timeout=10)
    for s in socks:
        s.close()
    assert r.returncode == 3, r.stderr
    assert "socket activation: systemd passed 2 descriptor(s)" in r.stderr, r.stderr
