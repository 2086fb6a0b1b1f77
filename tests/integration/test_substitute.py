"""A stuck transmitter, end to end (issue 11, point 2): the real fkfd on
the real plant simulator, its registers read with pymodbus (fkfdmap).

plantsim freezes L1 (link b, level, sigma 0.01 m) at its last reading from
STUCK_FROM to STUCK_TO s (`--fault L1:stuck:START:END`) while the level
moves (a sine of 0.3 m over 90 s: 2 cm/s at most, enough for the outlier
test to see a frozen reading within seconds, slow enough that the ~0.1 s
between a block's samples and its publication moves the truth by under a
quarter of an sd).  Shown: once L1 is rejected or faulty, what is served
as L1.corrected is its reconciled value (register L1.reconciled, equal to
the level state for h = 1) with its sd (L1.reconciled.sd = state sd, not
L1's own corrected sd), status bit 32 (substituted) and header flag bit 4
are set, and the served value is within 3 sd of plantsim's truth; L1's
own reading, raw - bias, is off by many of its sds (the test would see
it served); the other level sensors are served as read.  Loopback only.
"""

import plantrun as pr
from plantrun import fkfdrun

STUCK_FROM, STUCK_TO = 5.0, 13.0   # s after plantsim's start
WATCH = 15.0                        # s of reads
REJECTED, FAULTY, SUBSTITUTED = 2, 4, 32
DISTRUST = 1 | 2 | 4 | 8
FLAG_SUBSTITUTED = 16
LAG = 0.05  # s: a block's samples to its publication, about (half a block + grace)

PLANT_STATES = pr.SLOW_TANK_STATES


def interp(series, t):
    """series: [(wall time, value)] in time order; the value at t."""
    for (t0, v0), (t1, v1) in zip(series, series[1:]):
        if t0 <= t <= t1:
            return v0 + (v1 - v0) * (t - t0) / (t1 - t0) if t1 > t0 else v0
    return None


def test_stuck_sensor_is_served_as_its_reconciled_value(stack, tmp_path):
    pa, pb, ps = pr.free_ports(3)
    conf = tmp_path / "plant.conf"
    conf.write_text(fkfdrun.tank_config(pa, pb, ps))
    plant = tmp_path / "truth.conf"
    plant.write_text(fkfdrun.plant_text(PLANT_STATES, list(fkfdrun.TANK_PLANT_SENSORS.values())))
    sim = stack.serve_plant(str(conf), str(plant), (pa, pb),
                            extra=["--fault", "L1:stuck:%g:%g" % (STUCK_FROM, STUCK_TO)])
    daemon, reader = stack.serve_fkfd(str(conf), ps)
    snaps = pr.watch(reader, WATCH)
    assert daemon.stop() == 0, "fkfd did not exit cleanly:\n" + daemon.text()

    truth = fkfdrun.read_truth(sim.truth)
    level = truth["state.level"]
    t_start = truth["state.level"][0][0]  # plantsim's start, about
    fault = [v for v in snaps
             if STUCK_FROM + 1.0 <= v["time.s"] + v["time.ms"] / 1000.0 - t_start < STUCK_TO]
    assert len(fault) >= 40, "only %d blocks read during the fault" % len(fault)

    substituted, far, own_off, zs = 0, 0, 0.0, []
    for v in snaps:
        st = v["sensor.L1.status"]
        # never a distrusted reading served as if it were good
        assert bool(st & SUBSTITUTED) == bool(st & DISTRUST), (v["block"], st)
        if st & SUBSTITUTED:
            assert v["flags"] & FLAG_SUBSTITUTED, (v["block"], v["flags"])
        for other in ("L0", "L2"):
            o = v["sensor.%s.status" % other]
            assert bool(o & SUBSTITUTED) == bool(o & DISTRUST), (v["block"], other, o)
    for v in fault:
        st = v["sensor.L1.status"]
        if not st & (REJECTED | FAULTY):
            continue
        substituted += 1
        cor, sd = v["sensor.L1.corrected"], v["sensor.L1.corrected.sd"]
        assert (cor, sd) == (v["sensor.L1.reconciled"], v["sensor.L1.reconciled.sd"]), v["block"]
        # h = 1: the reconciled value is the level state, its sd the state's
        assert (cor, sd) == (v["state.level"], v["state.level.sd"]), v["block"]
        t = v["time.s"] + v["time.ms"] / 1000.0 - LAG
        want = interp(level, t)
        assert want is not None, t
        z = abs(cor - want) / sd
        far += z > 3
        zs.append(z)
        # what the frozen reading would have been served as
        own_off = max(own_off, abs(v["sensor.L1.raw"] - v["sensor.L1.bias"] - want) / 0.01)
    rms = (sum(z * z for z in zs) / len(zs)) ** 0.5 if zs else float("nan")
    print("\n  L1 stuck %g..%g s: %d of %d blocks read in the fault substituted (served value "
          "vs truth: RMS z %.2f, max %.2f, %d beyond 3 sd); its own reading off by up to %.0f "
          "of its sigmas" % (STUCK_FROM, STUCK_TO, substituted, len(fault), rms,
                             max(zs or [float("nan")]), far, own_off), end="")
    assert substituted >= 0.7 * len(fault), (substituted, len(fault))
    assert far <= max(1, len(fault) // 50), far
    assert own_off > 10, own_off
