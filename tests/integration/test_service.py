"""fkfd as a service: the unit file, make install, and the sd_notify
protocol (READY after the first block, WATCHDOG while alive, STOPPING on
the way out), received on a notify socket the test owns.  Tests under a
real systemd come with the systemd harness."""

import os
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


def unit_for(tmp_path, binary, conf):
    text = open(os.path.join(pr.ROOT, "systemd", "fkfd.service")).read()
    assert "ExecStart=/usr/local/bin/fkfd -c /etc/fkfd/fkfd.conf" in text
    path = tmp_path / "fkfd.service"
    path.write_text(text.replace("/usr/local/bin/fkfd", binary)
                    .replace("/etc/fkfd/fkfd.conf", conf))
    return str(path)


def test_unit_file_verifies(tmp_path):
    unit = unit_for(tmp_path, pr.need(pr.FKFD), os.path.join(pr.ROOT, "conf", "demo.conf"))
    r = subprocess.run(["systemd-analyze", "verify", unit], capture_output=True, text=True)
    assert r.returncode == 0 and not r.stderr.strip(), r.stderr
    text = open(unit).read()
    for key in ("Type=notify", "WatchdogSec=", "Restart=on-failure", "NoNewPrivileges=yes",
                "ProtectSystem=strict"):
        assert key in text, key


def test_make_install_into_destdir(tmp_path):
    dest = tmp_path / "root"
    r = subprocess.run(["make", "-s", "install", "DESTDIR=%s" % dest], cwd=pr.ROOT,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    for f in ("usr/local/sbin/fkfd", "etc/fkfd/fkfd.conf", "etc/systemd/system/fkfd.service",
              "usr/local/share/doc/fkfd/README.md"):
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
