"""Random-walk calibration through the whole daemon (issue 11, point 1):
`fkfd --replay` of a samples CSV made with numpy, where one sensor's bias
random-walks and two others are constant, with a reference sensor.

With `bias_walk` set to the true intensity (calibration.window = 0), the
wandering bias is tracked within 3 sd in nearly every block and its sd is
honest: the z-scores (error / reported sd) have an RMS near 1.  The
tolerance follows from the run length: the bias error is correlated over
about P / q^2 T ~ 7 blocks here (steady-state error sd ~ sqrt(q sqrt(T) r)
~ 0.005 against a walk of 0.002 per block), so 3000 blocks hold some 400
independent z; the mean of z^2 then has an sd of sqrt(2 / 400) = 0.07 and
its square root one of 0.035: [0.85, 1.15] is 4 sd either side.  The
constant biases stay unharmed (within 3 sd, and more precise than with a
moving window short enough for the wandering one).  Fixed seed; the seed
is in every failure message.  No network: a replay opens no link.
"""

import csv
import subprocess

import numpy as np

import plantrun as pr

SEED, T, Q_WALK, SIGMA = 1111, 3000, 0.002, 0.01
TIMEOUT = 120

CONF = """\
block_period = 1.0;
calibration = {{ {calibration} snoop_threshold = 0; }};
states = ( {{ name = "level"; unit = "m"; initial = 0.0; initial_sigma = 10.0;
             process_noise = 0.01; }} );
links = ( {{ name = "plc"; type = "tcp"; host = "127.0.0.1"; port = 1502; poll_period = 1.0; }} );
sensors = (
  {{ name = "REF"; link = "plc"; address = 0; sigma = {sigma}; measures = {{ level = 1.0; }};
     reference = true; }},
  {{ name = "WAND"; link = "plc"; address = 2; sigma = {sigma}; measures = {{ level = 1.0; }};
     bias = 0.5; {walk} }},
  {{ name = "C1"; link = "plc"; address = 4; sigma = {sigma}; measures = {{ level = 1.0; }};
     bias = 0.5; }},
  {{ name = "C2"; link = "plc"; address = 6; sigma = {sigma}; measures = {{ level = 1.0; }};
     bias = 0.5; }}
);
"""


def plant(rng):
    """Samples at the middle of each 1 s block; the truth per block."""
    level = np.cumsum(rng.normal(0.0, 0.01, T)) + 2.0
    wand = 0.1 + np.cumsum(rng.normal(0.0, Q_WALK, T))
    const = {"C1": 0.05, "C2": -0.08}
    rows = []
    for k in range(T):
        t = k + 0.5
        rows.append((t, "REF", level[k] + SIGMA * rng.standard_normal()))
        rows.append((t, "WAND", level[k] + wand[k] + SIGMA * rng.standard_normal()))
        for name, b in const.items():
            rows.append((t, name, level[k] + b + SIGMA * rng.standard_normal()))
    return rows, wand, const


def replay(tmp_path, name, calibration, walk, samples):
    conf = tmp_path / (name + ".conf")
    conf.write_text(CONF.format(calibration=calibration, walk=walk, sigma=SIGMA))
    out = tmp_path / (name + ".csv")
    r = subprocess.run([pr.need(pr.FKFD), "-c", str(conf), "--replay", str(samples), "--output", str(out)],
                       capture_output=True, text=True, timeout=TIMEOUT)
    assert r.returncode == 0, "%s: fkfd exit %d: %s (seed %d)" % (name, r.returncode, r.stderr,
                                                                  SEED)
    with open(out) as f:
        rd = list(csv.DictReader(f))
    assert len(rd) == T, "%s: %d blocks, want %d (seed %d)" % (name, len(rd), T, SEED)
    col = lambda key: np.array([float(x[key]) for x in rd])  # noqa: E731
    return col


def test_wandering_bias_tracked_with_honest_sd(tmp_path):
    rng = np.random.default_rng(SEED)
    rows, wand, const = plant(rng)
    samples = tmp_path / "samples.csv"
    with open(samples, "w") as f:
        f.write("time,sensor,value\n")
        for t, s, v in rows:
            f.write("%.3f,%s,%.9f\n" % (t, s, v))

    walk = replay(tmp_path, "walk", "window = 0; forgetting = 1.0;",
                  "bias_walk = %g;" % Q_WALK, samples)
    skip = 20  # the first blocks: the prior, not the data, decides
    z = (walk("WAND.bias") - wand)[skip:] / walk("WAND.bias.sd")[skip:]
    inside = np.mean(np.abs(z) < 3)
    rms = float(np.sqrt(np.mean(z ** 2)))
    print("\nwalk model (seed %d): wandering bias within 3 sd in %.1f %% of blocks, "
          "z RMS %.3f, final sd %.4f" % (SEED, 100 * inside, rms, walk("WAND.bias.sd")[-1]))
    assert inside >= 0.98, "wandering bias within 3 sd in only %.1f %% (seed %d)" % (
        100 * inside, SEED)
    assert 0.85 <= rms <= 1.15, "wandering bias z RMS %.3f outside [0.85, 1.15] (seed %d)" % (
        rms, SEED)

    window = replay(tmp_path, "window", "window = 30;", "", samples)
    zw = (window("WAND.bias") - wand)[skip:] / window("WAND.bias.sd")[skip:]
    print("window 30 (seed %d): wandering bias z RMS %.2f" % (SEED, np.sqrt(np.mean(zw ** 2))))
    for name, b in const.items():
        err = walk(name + ".bias") - b
        zc = err[skip:] / walk(name + ".bias.sd")[skip:]
        sd_walk, sd_win = walk(name + ".bias.sd")[-1], window(name + ".bias.sd")[-1]
        print("  %s: final error %.3g, sd %.3g (window 30: sd %.5f)" % (name, err[-1], sd_walk,
                                                                          sd_win))
        assert np.mean(np.abs(zc) < 3) >= 0.98, "%s: outside 3 sd too often (seed %d)" % (name,
                                                                                         SEED)
        assert sd_walk < 0.5 * sd_win, ("%s: sd %.5f with the walk model, %.5f with a window "
                                        "(seed %d)" % (name, sd_walk, sd_win, SEED))
    # the window cannot be honest about the wandering bias
    assert np.sqrt(np.mean(zw ** 2)) > 1.5


def test_check_prints_walking_terms(tmp_path):
    """--check names each walking term with its intensity and the sd it
    adds per block, hour, day and year (0.002 * sqrt(3600) = 0.12)."""
    conf = tmp_path / "walk.conf"
    conf.write_text(CONF.format(calibration="window = 0; forgetting = 1.0;",
                                walk="bias_walk = 0.002;", sigma=SIGMA))
    r = subprocess.run([pr.need(pr.FKFD), "-c", str(conf), "--check"], capture_output=True,
                       text=True, timeout=TIMEOUT)
    assert r.returncode == 0, r.stderr
    assert ("  WAND.bias walks 0.002 per sqrt(s): sd +0.002 per block, +0.12 per hour, +0.588 "
            "per day, +11.2 per year\n") in r.stdout, r.stdout
    assert "C1.bias walks" not in r.stdout
    # the same walk with the default moving window is refused where it is
    conf.write_text(CONF.format(calibration="", walk="bias_walk = 0.002;", sigma=SIGMA))
    r = subprocess.run([pr.need(pr.FKFD), "-c", str(conf), "--check"], capture_output=True,
                       text=True, timeout=TIMEOUT)
    assert r.returncode != 0
    assert "%s:10: sensors.WAND.bias_walk: random-walk terms need calibration.window = 0" % conf \
        in r.stderr, r.stderr
