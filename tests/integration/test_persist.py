"""What fkfd learnt survives: the real fkfd on the real plant simulator,
read with pymodbus, killed, stopped and reloaded.

Shown here: after kill -9 the restarted fkfd serves the calibrations it
had (offsets and their sd continue, not back at the priors) and its block
counter continues; SIGTERM writes the final state; `--state` shows it;
SIGHUP with a broken configuration keeps the running one, with a sensor
added keeps the others' calibrations; a damaged newest state file falls
back to the previous one, a damaged pair to the priors, with one line
each; and a crash loop (SIGKILL at random moments, the newest file
truncated or corrupted at random; fixed seed, printed) never loads a wrong
state and never loses more than one save interval.  Loopback only.
"""

import os
import random
import re
import signal
import subprocess
import time

import plantrun as pr
from plantrun import fkfdrun

BIASED = ("L1", "L2", "T1")
SAVE = 1.0  # save_interval of these tests, s


def write(tmp_path, state_dir, sensors=(), save=SAVE):
    pa, pb, ps = pr.free_ports(3)
    more = ['state = { directory = "%s"; save_interval = %g; };' % (state_dir, save)]
    conf = tmp_path / "plant.conf"
    conf.write_text(fkfdrun.tank_config(pa, pb, ps, sensors=sensors, more=more))
    plant = tmp_path / "truth.conf"
    plant.write_text(fkfdrun.tank_plant())
    return str(conf), str(plant), (pa, pb, ps)


def wait_saved(state_dir, after=0.0, timeout=10.0):
    path = os.path.join(state_dir, "fkfd.state")
    return pr.wait_for(lambda: os.path.exists(path) and os.path.getmtime(path) > after,
                       "a state file newer than %g" % after, timeout)


def start(stack, conf, ps, blocks=1):
    return stack.serve_fkfd(conf, ps, blocks=blocks, timeout=15)


def test_kill9_restores_calibrations(stack, tmp_path):
    state = tmp_path / "state"
    state.mkdir()
    conf, plant, (pa, pb, ps) = write(tmp_path, str(state))
    stack.serve_plant(conf, plant, (pa, pb))
    fkfd, reader = start(stack, conf, ps, blocks=150)
    wait_saved(str(state))
    time.sleep(SAVE * 1.5)
    before = reader.read_snapshot()
    fkfd.stop(signal.SIGKILL)
    reader.close()
    assert "state: none usable in %s" % state in fkfd.text(), fkfd.text()

    fkfd2, reader2 = start(stack, conf, ps, blocks=1)
    after = reader2.read_snapshot()
    log = fkfd2.text()
    assert re.search(r"state: restored \d+ sensors from .*fkfd\.state", log), log
    # the block counter continues from the last save (at most one interval behind)
    assert after["block"] >= before["block"] - SAVE / 0.1 - 5, (before["block"], after["block"])
    for n in BIASED:
        b0, sd0 = before["sensor.%s.bias" % n], before["sensor.%s.bias.sd" % n]
        b1, sd1 = after["sensor.%s.bias" % n], after["sensor.%s.bias.sd" % n]
        # not the prior (0 +- 0.2 / 5.0): what it had learnt, within its sd
        assert sd1 < 0.5 * (5.0 if n == "T1" else 0.2), (n, sd1)
        assert abs(b1 - b0) < 3 * max(sd0, sd1) + 1e-3, (n, b0, sd0, b1, sd1)


def test_stop_saves_and_state_shows_it(stack, tmp_path):
    state = tmp_path / "state"
    state.mkdir()
    conf, plant, (pa, pb, ps) = write(tmp_path, str(state), save=3600)
    stack.serve_plant(conf, plant, (pa, pb))
    fkfd, reader = start(stack, conf, ps, blocks=50)
    path = state / "fkfd.state"
    assert not path.exists()  # the interval is an hour: only the stop saves
    fkfd.stop(signal.SIGTERM)
    assert path.exists(), fkfd.text()
    assert "saved %s at stop" % path in fkfd.text()
    out = subprocess.run([pr.FKFD, "-c", conf, "--state"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "this configuration's: restored as it is" in out.stdout, out.stdout
    for n in BIASED:
        assert re.search(r"sensor %s\s+ bias [-+]\d" % n, out.stdout), out.stdout
    assert "a start now: exact restore" in out.stdout


def test_damaged_files_fall_back(stack, tmp_path):
    state = tmp_path / "state"
    state.mkdir()
    conf, plant, (pa, pb, ps) = write(tmp_path, str(state))
    stack.serve_plant(conf, plant, (pa, pb))
    fkfd, reader = start(stack, conf, ps, blocks=30)
    wait_saved(str(state))
    first = os.path.getmtime(state / "fkfd.state")
    wait_saved(str(state), after=first)  # now there is a .prev too
    fkfd.stop(signal.SIGKILL)
    reader.close()
    assert (state / "fkfd.state.prev").exists()
    data = bytearray((state / "fkfd.state").read_bytes())
    data[len(data) // 2] ^= 0xFF
    (state / "fkfd.state").write_bytes(bytes(data))
    fkfd2, reader2 = start(stack, conf, ps)
    log = fkfd2.text()
    assert "fkfd.state refused: checksum mismatch" in log, log
    assert re.search(r"state: restored \d+ sensors from .*fkfd\.state\.prev", log), log
    fkfd2.stop(signal.SIGKILL)
    reader2.close()
    # both damaged: the priors, and the reasons
    (state / "fkfd.state").write_bytes(b"FKFDSTAT" + b"\0" * 20)
    (state / "fkfd.state.prev").write_bytes(b"not a state file at all\n" * 10)
    fkfd3, reader3 = start(stack, conf, ps)
    log = fkfd3.text()
    assert "fkfd.state refused: " in log and "fkfd.state.prev refused: not an fkfd state" in log
    assert "none usable" in log, log


def test_reload(stack, tmp_path):
    state = tmp_path / "state"
    state.mkdir()
    conf, plant, (pa, pb, ps) = write(tmp_path, str(state))
    stack.serve_plant(conf, plant, (pa, pb))
    fkfd, reader = start(stack, conf, ps, blocks=150)
    good = open(conf).read()
    # a broken file: refused with FILE:LINE, the running one goes on
    with open(conf, "w") as f:
        f.write(good.replace("block_period = 0.1;", "block_period = \"x\";"))
    fkfd.p.send_signal(signal.SIGHUP)
    pr.wait_for(lambda: "keeping the running configuration" in fkfd.text(), "the refusal")
    assert re.search(r"reload: %s:\d+: block_period: expected a float" % re.escape(conf),
                     fkfd.text()), fkfd.text()
    b0 = reader.read_snapshot()["block"]
    pr.wait_blocks(reader, b0 + 5)
    before = reader.read_snapshot()
    # a sensor added: the others keep their calibrations
    extra = ('{ name = "L4"; link = "a"; address = 40; sigma = 0.01; '
             'measures = { level = 1.0; }; bias = 0.3; }')
    with open(conf, "w") as f:
        f.write(good.replace("\n);\nmodbus_server", ",\n  %s\n);\nmodbus_server" % extra, 1))
    fkfd.p.send_signal(signal.SIGHUP)
    pr.wait_for(lambda: "reload: 5 sensors kept, 1 added, 0 removed" in fkfd.text(),
                "the reload's line", timeout=15)
    reader.close()
    r2 = pr.reader_for(conf, ps)
    after = pr.wait_blocks(r2, before["block"] + 2, timeout=15)
    for n in BIASED:
        b0, sd0 = before["sensor.%s.bias" % n], before["sensor.%s.bias.sd" % n]
        b1, sd1 = after["sensor.%s.bias" % n], after["sensor.%s.bias.sd" % n]
        assert abs(b1 - b0) < 3 * max(sd0, sd1) + 1e-3 and sd1 < 2 * sd0 + 1e-3, (n, b0, b1)
    assert after["sensor.L4.bias.sd"] > 0.1  # the new one: near its prior
    assert fkfd.alive()


def test_crash_loop(stack, tmp_path):
    """SIGKILL at random moments, the newest file damaged at random: every
    restart is up, never with a wrong state, and loses at most one save.
    Saves every 0.25 s (2.5 blocks) and kills 0.05 to 0.75 s after the
    first block: every phase of the save interval is hit, as with a
    longer interval, in half the time a round."""
    seed = int(os.environ.get("FKFD_CRASH_SEED", "20261215"))
    rounds = int(os.environ.get("FKFD_CRASH_ROUNDS", "100"))
    print("crash loop: seed %d, %d rounds" % (seed, rounds))
    rng = random.Random(seed)
    state = tmp_path / "state"
    state.mkdir()
    save, block = 0.25, 0.1
    conf, plant, (pa, pb, ps) = write(tmp_path, str(state), save=save)
    stack.serve_plant(conf, plant, (pa, pb))
    last_saved_block = 0
    for i in range(rounds):
        fkfd = stack.fkfd(conf)
        try:
            fkfd.wait_up(lambda: pr.port_open(ps), "fkfd's server", 15)
            reader = pr.reader_for(conf, ps)
            v = pr.wait_blocks(reader, 1, timeout=15)
        except Exception as e:
            raise AssertionError("seed %d round %d: not up: %s\n%s" % (seed, i, e, fkfd.text()))
        log = fkfd.text()
        assert "refused" not in log or "fkfd.state refused" in log, (seed, i, log)
        if "state: restored" in log:
            # never a wrong state: what was restored is a state this run saved
            # (its block counter), and at most one save interval is lost
            assert v["block"] + 1 >= last_saved_block, (seed, i, v["block"], last_saved_block)
            for n in BIASED:
                assert abs(v["sensor.%s.bias" % n]) < 10, (seed, i, n, v)
        time.sleep(rng.uniform(0.05, 0.75))
        last = reader.read_snapshot()["block"]
        reader.close()
        fkfd.stop(signal.SIGKILL)
        stack.procs.remove(fkfd)
        path = state / "fkfd.state"
        if path.exists():
            # what the next start may restore: this run's last saved block
            last_saved_block = max(0, last - int(save / block) - 5)
            r = rng.random()
            data = path.read_bytes()
            if r < 0.2:
                path.write_bytes(data[:rng.randrange(len(data))])
                last_saved_block = 0  # falls back to .prev: older
            elif r < 0.4:
                b = bytearray(data)
                b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
                path.write_bytes(bytes(b))
                last_saved_block = 0
