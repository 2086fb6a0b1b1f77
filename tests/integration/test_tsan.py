"""The threaded daemon under ThreadSanitizer: build/tsan/fkfd (make all)
on the real plant simulator, with every thread it has busy at once: the
Modbus pollers (TCP, one link going away and coming back; RTU over a
socat pty pair), the estimator, the Modbus server with three clients
reading whole snapshots, the LCM publisher (a file:// log, samples too),
the state saver, and SIGHUP reloads (refused, then one adding a sensor)
while all of that runs; then SIGTERM while the clients still read.
Any TSan report fails the test: TSAN_OPTIONS (conftest.py) stops fkfd
at the first (halt_on_error, exit status 66) and writes the report to a
file the test's teardown reads; suppressions (tsan.supp) only for
reports that are not fkfd's.  Loopback only."""

import os
import signal
import threading

import plantrun as pr
from plantrun import fkfdrun
from test_daemon import RTU_LINK, RTU_PLANT_SENSOR, RTU_SENSOR

EXTRA = ('{ name = "L4"; link = "a"; address = 40; sigma = 0.01; '
         'measures = { level = 1.0; }; bias = 0.3; }')


def readers(conf, port, n, stop):
    """n threads reading whole snapshots until stop is set (reconnecting
    after a reload or a refusal; ending when fkfd is gone); each one's
    count of snapshots read."""
    counts = [0] * n

    def run(i):
        r = pr.reader_for(conf, port)
        try:
            while not stop.is_set():
                try:
                    r.read_snapshot()
                    counts[i] += 1
                except Exception:  # busy, or the connection closed under it
                    r.close()
                    if stop.is_set() or not r.connect(3.0):
                        return
        finally:
            r.close()
    threads = [threading.Thread(target=run, args=(i,), daemon=True) for i in range(n)]
    for t in threads:
        t.start()
    return threads, counts


def test_threaded_daemon_reload_under_tsan(tsan_stack, tmp_path):
    fkfd_end, plant_end = str(tmp_path / "rtu-fkfd"), str(tmp_path / "rtu-plant")
    tsan_stack.start("socat", ["socat", "pty,raw,echo=0,link=" + fkfd_end,
                               "pty,raw,echo=0,link=" + plant_end])
    pr.wait_for(lambda: os.path.exists(fkfd_end) and os.path.exists(plant_end), "socat")
    pa, pb, ps = pr.free_ports(3)
    state = tmp_path / "state"
    state.mkdir()
    more = ['state = { directory = "%s"; save_interval = 0.5; };' % state,
            'lcm = { enabled = true; url = "file://%s?mode=w"; publish_samples = true; };'
            % (tmp_path / "run.lcmlog")]
    good = fkfdrun.tank_config(pa, pb, ps, links=[RTU_LINK % fkfd_end], sensors=[RTU_SENSOR],
                               more=more)
    conf = tmp_path / "plant.conf"
    conf.write_text(good)
    plant = tmp_path / "truth.conf"
    # link b away for 2 s: its poller reconnects while the rest goes on
    plant.write_text(fkfdrun.tank_plant(
        sensors=[RTU_PLANT_SENSOR], links=[fkfdrun.with_keys('{ name = "b"; }',
                                 "outage = { start = 4.0; duration = 2.0; };")]))
    conf = str(conf)
    tsan_stack.serve_plant(conf, str(plant), (pa, pb), extra=["--rtu-device", "r=" + plant_end])
    daemon, reader = tsan_stack.serve_fkfd(conf, ps, blocks=10, timeout=60)
    stop = threading.Event()
    threads, counts = readers(conf, ps, 3, stop)
    try:
        pr.wait_blocks(reader, 80, timeout=120)  # through link b's outage
        # a broken file: refused, the running configuration goes on
        with open(conf, "w") as f:
            f.write(good.replace("block_period = 0.1;", 'block_period = "x";'))
        daemon.p.send_signal(signal.SIGHUP)
        daemon.wait_up(lambda: "keeping the running configuration" in daemon.text(),
                       "the refused reload", 30)
        # a sensor added: the threads are stopped, rebuilt and started again
        with open(conf, "w") as f:
            f.write(good.replace("\n);\nmodbus_server", ",\n  %s\n);\nmodbus_server" % EXTRA, 1))
        daemon.p.send_signal(signal.SIGHUP)
        daemon.wait_up(lambda: "reload: 6 sensors kept, 1 added, 0 removed" in daemon.text(),
                       "the reload", 60)
        reader.close()
        reader = pr.reader_for(conf, ps)
        b = pr.wait_blocks(reader, 1, timeout=60)["block"]  # busy until a block
        pr.wait_blocks(reader, b + 20, timeout=60)
        reader.close()
        # stopped while the clients read: the server shuts down under them
        rc = daemon.stop(timeout=60)
    finally:
        stop.set()
        for t in threads:
            t.join(30)
    assert all(c > 0 for c in counts), "a reader got no snapshot: %s" % counts
    assert rc == 0, "fkfd under TSan:\n" + daemon.text()[-6000:]
