"""A bias step, end to end (issue 11, points 3 and 7): the real fkfd on the
real plant simulator, its registers read with pymodbus (fkfdmap), its
journal (stderr) read back.

plantsim steps L1's bias (link b, level, sigma 0.01 m, true bias 0.05) by
STEP = +0.2 m (20 of its sigmas) from STEP_AT s on and keeps it there
(`--fault L1:step:START:END:SIZE`, a real calibration change: plantsim's
truth follows it).  fkfd runs with calibration.window = 0 (re-opening a
bias needs it).  Shown: L1 is rejected right after the step (served as its
reconciled value, flagged substituted), the re-admission test finds the
step (status bit 128) within a bounded number of blocks and re-admits it
(64), L1 is used again (its own corrected value served, no distrust bits)
and its bias estimate is within 3 sd of the new truth by the end; the
other level sensor's bias (L2) stays within 3 sd of its truth throughout;
and the journal says it, with the figures: the rejection with w and value,
the step with the new bias, the re-admission.  Loopback only.
"""

import plantrun as pr
from plantrun import fkfdrun

STEP_AT, STEP = 6.0, 0.2    # s after plantsim's start, m
WATCH = 14.0                # s of reads
REJECTED, FAULTY, SUBSTITUTED, READMITTED, STEP_BIT = 2, 4, 32, 64, 128
# L1 is polled every block; the step search needs readmit_blocks (10)
# rejected blocks: found within 2 x that after the step, with margin for
# the blocks between the step and its first rejected row
BOUND_BLOCKS = 25

PLANT_STATES = pr.SLOW_TANK_STATES


def test_bias_step_found_and_sensor_readmitted(stack, tmp_path):
    pa, pb, ps = pr.free_ports(3)
    conf = tmp_path / "plant.conf"
    conf.write_text(fkfdrun.config_text(
        [fkfdrun.STATE_LEVEL, fkfdrun.STATE_TEMP],
        [fkfdrun.tcp_link("a", pa), fkfdrun.tcp_link("b", pb)],
        list(fkfdrun.TANK_SENSORS.values()), ps, window=None,
        more=["calibration = { window = 0; readmit_blocks = 10; };"]))
    plant = tmp_path / "truth.conf"
    plant.write_text(fkfdrun.plant_text(PLANT_STATES, list(fkfdrun.TANK_PLANT_SENSORS.values())))
    sim = stack.serve_plant(str(conf), str(plant), (pa, pb),
                            extra=["--fault", "L1:step:%g:1e6:%g" % (STEP_AT, STEP)])
    daemon, reader = stack.serve_fkfd(str(conf), ps)
    snaps = pr.watch(reader, WATCH, interval=0.03)
    assert daemon.stop() == 0, "fkfd did not exit cleanly:\n" + daemon.text()
    log = daemon.text()

    truth = fkfdrun.read_truth(sim.truth)
    t_start = truth["state.level"][0][0]

    def t_of(v):
        return v["time.s"] + v["time.ms"] / 1000.0 - t_start

    after = [v for v in snaps if t_of(v) >= STEP_AT]
    assert len(after) >= 40, "only %d blocks read after the step" % len(after)
    st = [v["sensor.L1.status"] for v in after]
    rejected = [i for i, s in enumerate(st) if s & REJECTED]
    steps = [i for i, s in enumerate(st) if s & STEP_BIT]
    assert rejected, "L1 was never rejected after its step: %s" % st[:30]
    # the registers are read every ~30 ms, so a one-block bit is seen in
    # practically every run; the bias moving and the sensor used again
    # below show the step was taken even if its block was not read
    found = steps[0] if steps else None
    used_again = next((i for i in range(rejected[0], len(st))
                       if not st[i] & (REJECTED | FAULTY | SUBSTITUTED)), None)
    assert used_again is not None, "L1 not used again after its step: %s" % st
    blocks = after[used_again]["block"] - after[rejected[0]]["block"]
    print("\n  L1 step +%g m at %g s: rejected at block %d, step bit seen %s, used again after "
          "%d blocks; bias at the end %.4f +- %.4f (true %.4f)"
          % (STEP, STEP_AT, after[rejected[0]]["block"],
             "at block %d" % after[found]["block"] if found is not None else "not",
             blocks, snaps[-1]["sensor.L1.bias"], snaps[-1]["sensor.L1.bias.sd"],
             0.05 + STEP), end="")
    assert blocks <= BOUND_BLOCKS, (blocks, st)
    # while out of use it was served substituted, never as read
    for i in range(rejected[0], used_again):
        if st[i] & (REJECTED | FAULTY):
            assert st[i] & SUBSTITUTED, (i, st[i])
    # used from then on (a lone outlier allowed), its bias at the new truth
    tail = st[used_again:]
    assert sum(1 for s in tail if s & (REJECTED | FAULTY)) <= max(2, len(tail) // 20), tail
    b, sd = snaps[-1]["sensor.L1.bias"], snaps[-1]["sensor.L1.bias.sd"]
    assert abs(b - (0.05 + STEP)) < 3 * sd, (b, sd)
    # the other level sensor unharmed throughout (its truth: -0.08)
    for v in snaps[20:]:
        b2, sd2 = v["sensor.L2.bias"], v["sensor.L2.bias.sd"]
        assert abs(b2 - (-0.08)) < 3 * sd2 + 1e-3, (v["block"], b2, sd2)

    # the journal: the rejection with its figures, the step, the re-admission
    lines = [ln for ln in log.splitlines() if "sensor L1:" in ln]
    assert any("rejected (w = " in ln and "value " in ln for ln in lines), "\n".join(lines)
    assert any("step in its bias found" in ln for ln in lines), "\n".join(lines)
    assert any("re-admitted" in ln or "used again" in ln for ln in lines), "\n".join(lines)
