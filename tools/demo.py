"""make demo: the simulated plant, fkfd on it, and what it found.

Starts a pty pair (socat) for the RTU link, the plant simulator
(tools/plantsim, truth written to a file) and fkfd on conf/demo.conf, all
on loopback; reads fkfd's Modbus registers every block for DURATION
seconds with an independent client (pymodbus) and prints the bias
estimates as they converge; then prints, per sensor, the true bias beside
the estimate and its sd, and the RMS error of raw and corrected values
against the truth; then the stretches where a sensor's reading was not
believed and its reconciled value was served instead (substituted: the
TT302 burn-out, plc2's outage, and FT201 stuck at 80 m3/h, FT201_STUCK), with
how far the served value was from the truth; then the bias steps found and
the sensors re-admitted (LT102's bias steps by 0.3 m, LT102_STEP: rejected,
the step found, its bias re-opened, used again); and writes a PNG plot
(gnuplot), substituted stretches shaded and drawn dashed, a step found
marked.
"""

import argparse
import csv
import os
import shutil
import subprocess
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import fkfdrun  # noqa: E402

CONF = "conf/demo.conf"
PLANT = "conf/demo-plant.conf"
RTU_FKFD = "/tmp/fkfd-demo-rtu"        # the device conf/demo.conf names
RTU_PLANT = "/tmp/fkfd-demo-rtu-plant"  # the simulator's end of the pair
PLANT_PORTS = (15020, 15021)             # conf/demo.conf's TCP links
SERVER_PORT = 15502
# sensor status bits (README, register map): stale, rejected, out of range,
# no data this block; substituted (the reconciled value is served)
NOT_FRESH = 1 | 2 | 8 | 16
SUBSTITUTED = 32
# plantsim --fault: FT201 (a vortex meter) stuck at 80 m3/h, in range
# but some 20 m3/h off, on top of conf/demo-plant.conf's faults: a reading
# the outlier test rejects and then calls faulty, served as its reconciled
# value.  (A frozen last reading, plantsim's "stuck", is only found once
# the flow has moved away from it, which this slow plant does over tens of
# seconds, while the bias estimate soaks part of it up.)
FT201_STUCK = (12.0, 20.0, 80.0)
# plantsim --fault: LT102's bias steps by +0.3 m (15 of its sigmas) at 46 s
# and stays (a float chain re-hung): rejected at once, the step found by
# the re-admission test after readmit_blocks rejected blocks, its bias
# re-opened and estimated again, the sensor used again.
LT102_STEP = (46.0, 1e6, 0.3)
READMITTED, STEP = 64, 128


def read_truth(path):
    """name -> (wall times, values)"""
    return {k: tuple(np.array(rows).T) for k, rows in fkfdrun.read_truth(path).items()}


def truth_at(truth, sensor, t):
    """The simulator's true offset of a sensor at times t, and the process
    value a perfect sensor would show: (true reading - offset) / (1 + gain)."""
    tb_t, tb_v = truth["bias.%s" % sensor]
    tr_t, tr_v = truth["true.%s" % sensor]
    g_t, g_v = truth.get("gain.%s" % sensor, (tr_t, np.zeros_like(tr_v)))
    bias_true = np.interp(t, tb_t, tb_v)
    return bias_true, (np.interp(t, tr_t, tr_v) - bias_true) / (1 + np.interp(t, g_t, g_v))


def sensors_of(regmap):
    return [n[len("sensor."):-len(".bias")] for n in regmap if n.startswith("sensor.")
            and n.endswith(".bias")]


def watch(reader, sensors, duration, out_path):
    fields = ("raw", "corrected", "corrected.sd", "reconciled", "reconciled.sd", "bias",
              "bias.sd", "drift", "drift.sd", "status")
    cols = ["block", "time"] + ["%s.%s" % (s, f) for s in sensors for f in fields]
    rows = []
    start = time.monotonic()
    next_print = 5.0
    last_block = None
    print("demo: watching fkfd's registers for %d s (bias estimate +- sd per sensor)" % duration)
    while time.monotonic() - start < duration:
        v = reader.read_snapshot()
        if v["block"] != last_block:
            last_block = v["block"]
            t = v["time.s"] + v["time.ms"] / 1000.0
            rows.append([v["block"], t] + [v["sensor.%s.%s" % (s, f)] for s in sensors
                                           for f in fields])
        el = time.monotonic() - start
        if el >= next_print:
            next_print += 5.0
            parts = ["%s %+.3f+-%.3f" % (s, v["sensor.%s.bias" % s], v["sensor.%s.bias.sd" % s])
                     for s in sensors if v["sensor.%s.bias.sd" % s] > 0]
            print("  t=%4.0fs block %6d  %s" % (el, v["block"], "  ".join(parts)), flush=True)
        time.sleep(0.05)
    with open(out_path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        w.writerows(rows)
    return cols, np.array(rows, dtype=float)


def report(cols, series, truth, sensors, skip_s=10.0):
    idx = {c: i for i, c in enumerate(cols)}
    t = series[:, idx["time"]]
    keep = t >= t[0] + skip_s
    print()
    print("demo: what fkfd found (true values from the simulator; RMS after the first %g s,"
          % skip_s)
    print("      over the blocks where the sensor's reading was fresh and used)")
    print("  %-8s %12s %22s %6s   %10s %10s" % ("sensor", "true bias", "estimate +- sd", "|z|",
                                                "RMS raw", "RMS corr"))
    summary = {}
    for s in sensors:
        bias_true, process = truth_at(truth, s, t)
        raw = series[:, idx["%s.raw" % s]]
        cor = series[:, idx["%s.corrected" % s]]
        b = series[-1, idx["%s.bias" % s]]
        sd = series[-1, idx["%s.bias.sd" % s]]
        # blocks where the sensor reported a value that was used
        fresh = keep & ((series[:, idx["%s.status" % s]].astype(int)
                         & (NOT_FRESH | 4 | SUBSTITUTED)) == 0)
        rms_raw = float(np.sqrt(np.mean((raw[fresh] - process[fresh]) ** 2)))
        rms_cor = float(np.sqrt(np.mean((cor[fresh] - process[fresh]) ** 2)))
        bt = bias_true[-1]
        if sd > 0:
            z = abs(b - bt) / sd
            print("  %-8s %12.4f %12.4f +- %7.4f %6.2f   %10.4f %10.4f" % (s, bt, b, sd, z,
                                                                        rms_raw, rms_cor))
        else:
            print("  %-8s %12.4f %22s %6s   %10.4f %10.4f" % (s, bt, "(reference)", "", rms_raw,
                                                           rms_cor))
        summary[s] = (bt, b, sd, rms_raw, rms_cor)
    report_substituted(idx, series, truth, sensors, t)
    report_steps(idx, series, truth, sensors, t)
    return summary, t, keep


def stretches(mask):
    """(first, last) index pairs of the runs of True in mask."""
    out, start = [], None
    for i, m in enumerate(mask):
        if m and start is None:
            start = i
        if not m and start is not None:
            out.append((start, i - 1))
            start = None
    if start is not None:
        out.append((start, len(mask) - 1))
    return out


def substituted_of(idx, series, s):
    return (series[:, idx["%s.status" % s]].astype(int) & SUBSTITUTED) != 0


def report_substituted(idx, series, truth, sensors, t):
    """Per sensor with substituted blocks: when, why (the status words), and
    the served (reconciled) value against the truth: RMS, and the share
    within 2 and 3 of its sd; beside what its own reading would have
    shown (raw - offset)."""
    print()
    print("demo: substituted values (the sensor's reading not believed: the reconciled value,")
    print("      what all sensors together say it should read, served with its sd)")
    print("  %-8s %-22s %-26s %10s %8s %8s %12s" % ("sensor", "t [s]", "why", "RMS served",
                                                   "<2 sd", "<3 sd", "RMS own"))
    why_bits = ((1, "stale"), (2, "rejected"), (4, "faulty"), (8, "out of range"))
    any_seen = False
    for s in sensors:
        sub = substituted_of(idx, series, s)
        if not sub.any():
            continue
        any_seen = True
        _, process = truth_at(truth, s, t)
        cor = series[:, idx["%s.corrected" % s]]
        sd = series[:, idx["%s.corrected.sd" % s]]
        own = series[:, idx["%s.raw" % s]] - series[:, idx["%s.bias" % s]]
        st = series[:, idx["%s.status" % s]].astype(int)
        for a, b in stretches(sub):
            if b - a < 2:  # a lone false alarm of the outlier test
                continue
            r = slice(a, b + 1)
            err = cor[r] - process[r]
            z = np.abs(err) / np.where(sd[r] > 0, sd[r], np.inf)
            why = ", ".join(w for bit, w in why_bits if (st[r] & bit).any())
            print("  %-8s %6.1f .. %6.1f (%3d) %-26s %10.4f %7.0f%% %7.0f%% %12.4f"
                  % (s, t[a] - t[0], t[b] - t[0], b - a + 1, why,
                     float(np.sqrt(np.mean(err ** 2))), 100 * float(np.mean(z < 2)),
                     100 * float(np.mean(z < 3)),
                     float(np.sqrt(np.mean((own[r] - process[r]) ** 2)))))
    if not any_seen:
        print("  (none)")


def report_steps(idx, series, truth, sensors, t):
    """Per bias step found (status bit 128) and re-admission (64) after a
    stretch out of use: when, after how many blocks out, and the bias
    estimate at the end against the truth.  A one-block false alarm of
    the outlier test is re-admitted too: those are only counted."""
    print()
    print("demo: bias steps found and sensors re-admitted (the bias re-opened and estimated")
    print("      again instead of the sensor being locked out)")
    any_seen = False
    out_of_use = 2 | 4 | SUBSTITUTED
    for s in sensors:
        st = series[:, idx["%s.status" % s]].astype(int)
        bias_true, _ = truth_at(truth, s, t)
        b, sd = series[-1, idx["%s.bias" % s]], series[-1, idx["%s.bias.sd" % s]]
        brief = 0
        for i in np.flatnonzero(st & (STEP | READMITTED)):
            j = i
            while j > 0 and st[j - 1] & out_of_use:
                j -= 1
            if not st[i] & STEP and (st[max(0, i - 5):i] & STEP).any():
                continue  # the step's own re-admission, said with it
            if not st[i] & STEP and i - j < 3:
                brief += 1
                continue
            any_seen = True
            what = "step in its bias found" if st[i] & STEP else "re-admitted (fits again)"
            print("  %-8s %6.1f s: %s after %d blocks out of use; bias at the end "
                  "%+.4f +- %.4f, true %+.4f" % (s, t[i] - t[0], what, i - j, b, sd,
                                                bias_true[-1]))
        if brief:
            print("  %-8s %d rejections of one or two blocks (a spike, an outlier), used again "
                  "at once" % (s, brief))
    if not any_seen:
        print("  (none)")


def plot(cols, series, truth, sensors, png, workdir):
    """Raw, corrected and true values, and the bias estimate with its
    2-sigma band against the true bias, for the biased sensors."""
    if not shutil.which("gnuplot"):
        print("demo: gnuplot not found, no plot (make deps installs it)")
        return None
    idx = {c: i for i, c in enumerate(cols)}
    t = series[:, idx["time"]]
    t0 = t[0]
    biased = [s for s in sensors if series[-1, idx["%s.bias.sd" % s]] > 0]
    # the four with the most substituted blocks (the faults, not a lone
    # outlier), in the configuration's order
    most = sorted(biased, key=lambda s: -int(substituted_of(idx, series, s).sum()))[:4]
    stepped = [s for s in biased
               if (series[:, idx["%s.status" % s]].astype(int) & STEP).any()]
    most = most[:4 - len([s for s in stepped if s not in most])] + \
        [s for s in stepped if s not in most]
    shown = [s for s in biased if s in most]
    script = ["set terminal pngcairo size 1600,%d font ',10'" % (420 * len(shown)),
              "set output '%s'" % png, "set datafile separator ','",
              "set multiplot layout %d,2 title 'fkfd demo: calibrations found live'" % len(shown),
              "set grid", "set key top left"]
    for s in shown:
        bias_true, process = truth_at(truth, s, t)
        data = os.path.join(workdir, "plot_%s.csv" % s)
        b = series[:, idx["%s.bias" % s]]
        sd = series[:, idx["%s.bias.sd" % s]]
        cor = series[:, idx["%s.corrected" % s]]
        csd = series[:, idx["%s.corrected.sd" % s]]
        sub = substituted_of(idx, series, s)
        # served as read, and served substituted: each NaN where the other is
        # (gnuplot breaks a line at a NaN of an expression, u 1:($3))
        own = np.where(sub, np.nan, cor)
        rec = np.where(sub, cor, np.nan)
        np.savetxt(data, np.column_stack([t - t0, series[:, idx["%s.raw" % s]], own, process, b,
                                          b - 2 * sd, b + 2 * sd, bias_true, rec,
                                          rec - 2 * csd, rec + 2 * csd]), delimiter=",")
        shade = ["set object %d rect from %.3f, graph 0 to %.3f, graph 1 behind "
                 "fc rgb '#fff0d8' fs solid 1.0 noborder" % (n + 1, t[a] - t0 - 0.05,
                                                            t[z] - t0 + 0.05)
                 for n, (a, z) in enumerate(stretches(sub))]
        steps = np.flatnonzero(series[:, idx["%s.status" % s]].astype(int) & STEP)
        marks = ["set arrow %d from %.3f, graph 0 to %.3f, graph 1 nohead lw 2 dt 3 "
                 "lc rgb '#2ca02c'" % (n + 1, t[i] - t0, t[i] - t0) for n, i in enumerate(steps)]
        marks += ["set label %d 'step found, re-admitted' at %.3f, graph 0.95 offset 0.5,0 "
                  "tc rgb '#2ca02c'" % (n + 1, t[i] - t0) for n, i in enumerate(steps)]
        script += shade + marks + [
            "set title '%s: values (shaded: substituted)'" % s, "set xlabel 't [s]'",
            "plot '%s' u 1:2 w l lc rgb '#bbbbbb' t 'raw', '' u 1:($10):($11) w filledcurves "
            "lc rgb '#ffc080' t 'substituted: 2 sigma', '' u 1:($3) w l lc rgb '#1f77b4' "
            "t 'corrected', '' u 1:($9) w l lw 2 dt 2 lc rgb '#e6550d' "
            "t 'substituted (reconciled)', '' u 1:4 w l lw 2 lc rgb '#000000' t 'true'" % data,
            "unset object",
            "set title '%s: bias estimate, 2 sigma band, true bias'" % s,
            "plot '%s' u 1:6:7 w filledcurves lc rgb '#cce5ff' t '2 sigma', '' u 1:5 w l "
            "lc rgb '#1f77b4' t 'estimate', '' u 1:8 w l lw 2 lc rgb '#d62728' t 'true'" % data,
            "unset arrow", "unset label"]
    script.append("unset multiplot")
    gp = os.path.join(workdir, "demo.gp")
    with open(gp, "w") as f:
        f.write("\n".join(script) + "\n")
    subprocess.run(["gnuplot", gp], check=True)
    return png


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--build", default="build")
    ap.add_argument("--duration", type=int, default=60)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    out = os.path.join(args.build, "demo")
    shutil.rmtree(out, ignore_errors=True)
    os.makedirs(out)
    for p in (RTU_FKFD, RTU_PLANT):
        if os.path.lexists(p):
            os.unlink(p)
    stack = fkfdrun.Stack(out, build=args.build)
    fkfd = stack.fkfd_bin
    try:
        stack.start("socat", ["socat", "pty,raw,echo=0,link=" + RTU_FKFD,
                              "pty,raw,echo=0,link=" + RTU_PLANT]).wait_up(
            lambda: os.path.exists(RTU_FKFD) and os.path.exists(RTU_PLANT), "socat pty pair")
        sim = stack.serve_plant(CONF, PLANT, PLANT_PORTS, seed=args.seed,
                                extra=["--rtu-device", "rtu1=" + RTU_PLANT,
                                       "--fault", "FT201:value:%g:%g:%g" % FT201_STUCK,
                                       "--fault", "LT102:step:%g:%g:%g" % LT102_STEP])
        with open(os.path.join(out, "map.csv"), "w") as f:
            f.write(subprocess.run([fkfd, "-c", CONF, "--register-map"], check=True,
                                   capture_output=True, text=True).stdout)
        daemon, reader = stack.serve_fkfd(CONF, SERVER_PORT,
                                          record=os.path.join(out, "samples.csv"))
        sensors = sensors_of(reader.map)
        cols, series = watch(reader, sensors, args.duration, os.path.join(out, "series.csv"))
        reader.close()
        rc = daemon.stop()
        if rc != 0:
            raise SystemExit("demo: fkfd exited with %d (see %s/fkfd.log)" % (rc, out))
    except fkfdrun.NotReady as e:
        raise SystemExit("demo: %s" % e)
    finally:
        stack.close()
    truth = read_truth(sim.truth)
    report(cols, series, truth, sensors)
    png = plot(cols, series, truth, sensors, os.path.abspath(os.path.join(out, "demo.png")), out)
    print()
    if png:
        print("demo: plot written to %s" % png)
    print("demo: logs, samples, series and the LCM log fkfd.lcmlog in %s/" % out)
    print("demo: replay offline: %s -c %s --replay %s/fkfd.lcmlog --output %s/replay.csv"
          % (fkfd, CONF, out, out))


if __name__ == "__main__":
    main()
