"""Common factors end to end (issue 11, point 4): a plant generated here in
numpy, replayed by fkfd --replay, the common factors read back from the
output CSV.

Plant: pressure P (bar) and ambient temperature T_amb (degC, measured by
the reference TA).  PT1 and PT2 sit on one reference leg (a common offset
`leg`; PT2 has a bias of its own too), REF is a reference on P, and PT3
reads P + k T_amb + b3 (an ambient sensitivity k, `PT3_tamb`, times the
state T_amb).  Over several fixed seeds, each common factor is recovered
within 3 sd, and the sds are honest: the mean of (error / sd)^2 over all
runs and factors lies in the chi-square band.  Every fkfd run is bounded
by a timeout; nothing listens or connects (a replay).
"""

import csv
import subprocess

import numpy as np
import pytest

import plantrun as pr
from plantrun import fkfdrun

TIMEOUT = 120  # s per replay; one takes well under a second
SEEDS = (1, 2, 3, 4, 5, 6)
BLOCKS = 1500
TRUE_LEG, TRUE_K, TRUE_B2, TRUE_B3 = 0.35, 0.004, -0.12, 0.08
SIGMA = {"REF": 0.01, "PT1": 0.02, "PT2": 0.02, "TA": 0.05, "PT3": 0.02}
# chi2(12) / 12 at 0.5 % and 99.5 %: 6 runs x 2 factors
NEES_BAND = (3.074 / 12, 28.30 / 12)


def conf_text():
    sensors = [
        '{ name = "REF"; link = "a"; address = 0; sigma = %g; measures = { P = 1.0; }; '
        'reference = true; }' % SIGMA["REF"],
        '{ name = "PT1"; link = "a"; address = 2; sigma = %g; unit = "bar"; '
        'measures = { P = 1.0; }; }' % SIGMA["PT1"],
        '{ name = "PT2"; link = "a"; address = 4; sigma = %g; unit = "bar"; '
        'measures = { P = 1.0; }; bias = 0.5; }' % SIGMA["PT2"],
        '{ name = "TA"; link = "a"; address = 6; sigma = %g; measures = { T_amb = 1.0; }; '
        'reference = true; }' % SIGMA["TA"],
        '{ name = "PT3"; link = "a"; address = 8; sigma = %g; measures = { P = 1.0; }; '
        'bias = 0.5; }' % SIGMA["PT3"],
    ]
    states = ['{ name = "P"; unit = "bar"; initial = 5.0; initial_sigma = 10.0; '
              'process_noise = 0.05; }',
              '{ name = "T_amb"; unit = "degC"; initial = 20.0; initial_sigma = 20.0; '
              'process_noise = 0.5; }']
    dead, port = pr.free_ports(2)
    links = ['{ name = "a"; type = "tcp"; port = %d; timeout = 0.05; poll_period = 0.1; }'
             % dead]
    common = ('common = (\n'
              '  { name = "leg"; sensors = ["PT1", "PT2"]; sigma = 0.5; unit = "bar"; },\n'
              '  { name = "PT3_tamb"; sensors = ["PT3"]; times = "T_amb"; sigma = 0.01;\n'
              '    unit = "bar/degC"; }\n'
              ');')
    return fkfdrun.config_text(states, links, sensors, port, window=None,
                               more=["calibration = { window = 0; forgetting = 1.0; "
                                     "snoop_threshold = 0.0; };", common])


def samples(seed, path):
    """The plant's samples CSV: P a random walk, T_amb a slow swing of
    +-8 degC around 20 plus a random walk (the swing lets k be told from
    b3; both within the configured process noise)."""
    rng = np.random.default_rng(seed)
    P, walk, lines = 5.0, 0.0, ["time,sensor,value"]
    for k in range(BLOCKS):
        t = k * 0.1 + 0.05
        P += 0.05 * np.sqrt(0.1) * rng.standard_normal()
        walk += 0.2 * np.sqrt(0.1) * rng.standard_normal()
        ta = 20.0 + 8.0 * np.sin(2 * np.pi * t / 60.0) + walk
        truth = {"REF": P, "PT1": P + TRUE_LEG, "PT2": P + TRUE_LEG + TRUE_B2, "TA": ta,
                 "PT3": P + TRUE_K * ta + TRUE_B3}
        for name, v in truth.items():
            lines.append("%.3f,%s,%.17g" % (t, name, v + SIGMA[name] * rng.standard_normal()))
    path.write_text("\n".join(lines) + "\n")


def replay(conf, src, out, *extra):
    r = subprocess.run([pr.need(pr.FKFD), "-c", conf, "--replay", str(src), "--output",
                        str(out)] + list(extra), capture_output=True, text=True, timeout=TIMEOUT)
    assert r.returncode == 0, r.stderr
    with open(out) as f:
        rd = csv.reader(f)
        header = next(rd)
        last = None
        for last in rd:
            pass
    return header, dict(zip(header, (float(v) for v in last)))


def test_common_factors_recovered_and_honest(tmp_path):
    conf = tmp_path / "common.conf"
    conf.write_text(conf_text())
    chk = subprocess.run([pr.need(pr.FKFD), "-c", str(conf), "--check"], capture_output=True,
                         text=True, timeout=TIMEOUT)
    assert chk.returncode == 0, chk.stderr
    assert "common leg" in chk.stdout and "offset in PT1, PT2" in chk.stdout, chk.stdout
    assert "coefficient times state T_amb in PT3" in chk.stdout, chk.stdout
    assert "warning" not in chk.stdout, chk.stdout

    nees = []
    for seed in SEEDS:
        src, out = tmp_path / ("s%d.csv" % seed), tmp_path / ("o%d.csv" % seed)
        samples(seed, src)
        header, row = replay(str(conf), src, out)
        # after the sensors' columns: <name>, <name>.sd of each factor
        assert header[-4:] == ["leg", "leg.sd", "PT3_tamb", "PT3_tamb.sd"], header
        for name, true in (("leg", TRUE_LEG), ("PT3_tamb", TRUE_K)):
            err, sd = row[name] - true, row[name + ".sd"]
            assert 0 < sd, (seed, name, sd)
            assert abs(err) < 3 * sd, "seed %d: %s = %.6g +- %.3g, true %g" % (
                seed, name, row[name], sd, true)
            nees.append((err / sd) ** 2)
        # the sds are the data's, not the priors'
        assert row["leg.sd"] < 0.01 and row["PT3_tamb.sd"] < 0.002, row
        # a member's corrected value subtracts its share: PT1 reads P
        assert abs(row["PT1.corrected"] - row["P"]) < 5 * row["PT1.corrected.sd"], row
        # PT2's offset now: its bias and the leg, together
        assert abs(row["PT2.bias"] - (TRUE_LEG + TRUE_B2)) < 3 * row["PT2.bias.sd"], row
    # --output-covariance names the factors' columns by their names
    header, row = replay(str(conf), src, tmp_path / "cov.csv", "--output-covariance")
    assert abs(row["cov:leg:leg"] - row["leg.sd"] ** 2) <= 1e-12 * row["cov:leg:leg"], row
    assert "cov:leg:PT3_tamb" in header and "cov:PT2.bias:leg" in header, header
    mean = float(np.mean(nees))
    print("NEES mean over %d: %.3f (band %.3f..%.3f)" % (len(nees), mean, *NEES_BAND))
    assert NEES_BAND[0] < mean < NEES_BAND[1], (mean, nees)


def test_member_without_common_is_refused(tmp_path):
    """A sensor with no calibration term of its own that the common list
    does not name: the error names its file and line."""
    conf = tmp_path / "c.conf"
    conf.write_text(conf_text().replace('sensors = ["PT1", "PT2"]', 'sensors = ["PT2"]'))
    r = subprocess.run([pr.need(pr.FKFD), "-c", str(conf), "--check"], capture_output=True,
                       text=True, timeout=TIMEOUT)
    assert r.returncode == 1
    assert "sensors.PT1: no calibration terms" in r.stderr and str(conf) + ":" in r.stderr, \
        r.stderr


@pytest.mark.parametrize("members, key", [('["PT1", "PT9"]', "common.leg.sensors.[1]"),
                                          ('[]', "common.leg.sensors")])
def test_bad_members_named(tmp_path, members, key):
    conf = tmp_path / "c.conf"
    text = conf_text().replace('sensors = ["PT1", "PT2"]', "sensors = %s" % members)
    conf.write_text(text)
    r = subprocess.run([pr.need(pr.FKFD), "-c", str(conf), "--check"], capture_output=True,
                       text=True, timeout=TIMEOUT)
    line = next(i + 1 for i, ln in enumerate(text.splitlines()) if 'name = "leg"' in ln)
    assert r.returncode == 1 and "%s:%d: %s: " % (conf, line, key) in r.stderr, r.stderr
