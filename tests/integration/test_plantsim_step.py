"""plantsim's "step" failure (a sensor's bias steps for a window, a real
calibration change that the truth follows): what the demo and the
re-admission tests rely on.  The truth file is read back: during the
window the served reading and the truth's bias are both off by the step,
outside it they are not."""

import csv
import subprocess

import plantrun as pr
from plantrun import fkfdrun


def test_step_moves_reading_and_truth_bias(tmp_path):
    pa, pb, ps = pr.free_ports(3)
    conf = tmp_path / "tank.conf"
    conf.write_text(fkfdrun.tank_config(pa, pb, ps))
    plant = tmp_path / "plant.conf"
    plant.write_text(fkfdrun.tank_plant())
    truth = tmp_path / "truth.csv"
    r = subprocess.run([pr.need(pr.PLANTSIM), "-c", str(conf), "-p", str(plant), "--seed", "3",
                        "--truth", str(truth), "--duration", "2",
                        "--fault", "L1:step:0.8:1.4:0.5"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    rows = {}
    with open(truth) as f:
        for row in csv.DictReader(f):
            rows.setdefault(round(float(row["mono"]) - 0, 6), {})[row["name"]] = float(row["value"])
    t0 = min(rows)
    inside = outside = 0
    for mono, v in rows.items():
        t = mono - t0
        bias = v["bias.L1"]
        # L1's true value = level + bias; its reading = that + noise (sd 0.01)
        err = v["reading.L1"] - v["state.level"]
        if 0.85 < t < 1.35:
            assert abs(bias - (0.05 + 0.5)) < 1e-9, (t, bias)
            assert abs(err - 0.55) < 0.06, (t, err)
            inside += 1
        elif t < 0.75 or t > 1.45:
            assert abs(bias - 0.05) < 1e-9, (t, bias)
            assert abs(err - 0.05) < 0.06, (t, err)
            outside += 1
    assert inside >= 3 and outside >= 8, (inside, outside)
    # a step needs its size
    r = subprocess.run([pr.PLANTSIM, "-c", str(conf), "-p", str(plant), "--duration", "0.1",
                        "--fault", "L1:step:1:2"], capture_output=True, text=True, timeout=60)
    assert r.returncode != 0 and "step:SIZE" in r.stderr, r.stderr
