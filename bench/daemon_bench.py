#!/usr/bin/env python3
"""daemon_bench - the daemon's part of `make bench` (issue 12): each figure
against its target, marked met or NOT MET, CSVs under OUT.

  build/venv/bin/python bench/daemon_bench.py [--build build] [--out build/bench] [--quick]
      [--parts e2e,modbus,can,soak]

Parts (each in a network of its own making: loopback only):
- e2e: fkfd with 16 states and 128 sensors (one bias each) on 4 Modbus TCP
  links of the plant simulator, 100 Hz blocks (10 ms, polled every 10 ms),
  LCM on.  Latency from the block's close (the estimator's wake at the
  close time: the wall-clock time fkfd stamps the block with, LCM
  estimate_t.utime, microseconds) to (a) the new block counter read on
  Modbus by a client polling it as fast as it can (bench/mb_load watch) and
  (b) the estimate_t received on LCM.  p50 and p99 over the blocks after
  the first second; target p99 < 1 ms.  Runs in a private network
  namespace (unshare -n: loopback with multicast; tests/integration/lcmrun.py).
- modbus: full-map reads per second by 1, 8 and 32 clients (bench/mb_load
  read, libmodbus threads) from that fkfd while it estimates at 100 Hz,
  and from a bare libmodbus server loop (bench/mb_bare) serving a map of
  the same size, alternately, in the same run; target fkfd >= 0.8 of bare.
- can: fkfd with one CAN link on vcan0 (tests/vcan/vcan-run: natively in a
  namespace where the kernel has vcan, else inside user-mode Linux), fed
  by cangen at rising rates; frames sent (vcan0 tx_packets) against the
  samples fkfd counted (link samples + dropped + bad_data: loss is
  sent - samples), and fkfd's CPU time (/proc, all threads and the link's)
  per 1000 frames/s; target: ~8000 frames/s without loss under 10 % of a
  core.
- soak: tools/soak.py's run (the tank on 1 ms blocks: 100 times the
  default rate, allocations counted per thread by its LD_PRELOAD counter),
  resident memory and heap allocations per block in steady state; target
  0 allocations per block and resident memory flat (growth <= 100 KiB).

Timed figures on a shared machine vary from run to run; compare the
ratios (fkfd/bare) and the targets, not absolute numbers.  Nothing here
is a test: the exit status is 0 when every part ran (met or not), 1 when
a part could not run (it says why).
"""

import argparse
import json
import os
import signal
import statistics
import struct
import subprocess
import sys
import tempfile
import threading
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "tools"))
import fkfdrun  # noqa: E402
import fkfdmap  # noqa: E402

URL = "udpm://239.255.76.67:7667?ttl=0"
NETNS_SETUP = ("ip link set lo up && ip link set lo multicast on && "
               "ip route add 224.0.0.0/4 dev lo && exec \"$@\"")
N_STATES, N_SENSORS, N_LINKS = 16, 128, 4
BLOCK = 0.01
CLIENTS = (1, 8, 32)


def pct(v, p):
    """nearest-rank percentile"""
    if not v:
        return float("nan")
    s = sorted(v)
    k = max(1, min(len(s), int(-(-p * len(s) // 1))))
    return s[k - 1]


def mark(ok):
    return "met" if ok else "NOT MET"


# ---- the 128-sensor plant ----

def big_config(link_ports, server_port, lcm=True):
    states = ['{ name = "x%d"; unit = "u"; initial = 0.0; initial_sigma = 2.0; '
              'process_noise = 0.05; }' % j for j in range(N_STATES)]
    per = N_SENSORS // N_LINKS
    links = ['{ name = "l%d"; type = "tcp"; port = %d; poll_period = %g; timeout = 0.05;\n'
             '     reconnect_max = 0.5; }' % (i, p, BLOCK) for i, p in enumerate(link_ports)]
    sensors = []
    for k in range(N_SENSORS):
        ref = k < N_STATES   # one reference per state: the biases are observable
        sensors.append('{ name = "S%03d"; link = "l%d"; address = %d; sigma = 0.01; '
                       'measures = { x%d = 1.0; }; %s }'
                       % (k, k // per, 2 * (k % per), k % N_STATES,
                          "reference = true;" if ref else "bias = 0.5;"))
    more = ["modbus_server = { port = %d; max_clients = 48; };" % server_port]
    if lcm:
        more.append('lcm = { enabled = true; url = "%s"; };' % URL)
    text = fkfdrun.config_text(states, links, sensors, server_port, window=600, more=more)
    # config_text writes its own modbus_server line: the one with max_clients replaces it
    text = text.replace("modbus_server = { port = %d; };\n" % server_port, "", 1)
    return text.replace("block_period = 0.1;", "block_period = %g;" % BLOCK)


def big_plant():
    states = ['{ name = "x%d"; mean = 0.0; amplitude = 1.0; period = %g; walk = 0.001; }'
              % (j, 5.0 + j) for j in range(N_STATES)]
    return fkfdrun.plant_text(states)


class LcmListener:
    """(receive time us, block, utime us) of every estimate_t, decoded by
    hand: after the 8-byte fingerprint, utime and block (int64, big endian)."""

    def __init__(self):
        import lcm
        self.lc = lcm.LCM(URL)
        self.got = []
        self.lc.subscribe("FKF_ESTIMATE", self._on)
        self.stop = False
        self.thread = threading.Thread(target=self._loop, daemon=True)
        self.thread.start()

    def _on(self, channel, data):
        t = time.time_ns() // 1000
        utime, block = struct.unpack_from(">qq", data, 8)
        self.got.append((t, block, utime))

    def _loop(self):
        while not self.stop:
            self.lc.handle_timeout(100)

    def close(self):
        self.stop = True
        self.thread.join(timeout=2)


def run_netns(args):
    """e2e and modbus, inside the namespace: a dict of findings."""
    out = {}
    bench = os.path.join(args.build, "bench", "bench")
    mb_load, mb_bare = os.path.join(bench, "mb_load"), os.path.join(bench, "mb_bare")
    for b in (mb_load, mb_bare):
        fkfdrun.need(b)
    logdir = tempfile.mkdtemp(prefix="fkfd-dbench-")
    ports = fkfdrun.free_ports(N_LINKS + 2)
    lports, ps, pbare = ports[:N_LINKS], ports[N_LINKS], ports[N_LINKS + 1]
    conf = os.path.join(logdir, "big.conf")
    with open(conf, "w") as f:
        f.write(big_config(lports, ps))
    plant = os.path.join(logdir, "big.plant")
    with open(plant, "w") as f:
        f.write(big_plant())
    out["logdir"] = logdir
    # fkfd's own timing of one block's estimation at this size (--check):
    # the part of the latency that is the core's step
    fkfd = fkfdrun.binaries(args.build)[0]
    chk = subprocess.run([fkfd, "-c", conf, "--check", "--allow-slow"], capture_output=True,
                         text=True, timeout=120)
    out["check_step"] = next((l for l in chk.stdout.splitlines() if l.startswith("step:")),
                             "step: not printed by fkfd --check (exit %d)" % chk.returncode)
    stack = fkfdrun.Stack(logdir, build=args.build)
    lis = None
    bare = None
    try:
        stack.serve_plant(conf, plant, lports)
        lis = LcmListener()
        daemon, reader = stack.serve_fkfd(conf, ps, blocks=20, timeout=30)
        regs = reader.size
        addr = reader.map["block"][0]
        reader.close()
        out["map_registers"] = regs
        # ---- e2e ----
        secs = 3.0 if args.quick else 20.0
        lis.got.clear()
        w = subprocess.run([mb_load, "watch", str(ps), str(addr), str(secs)],
                           capture_output=True, text=True, timeout=secs + 30)
        seen = {}
        for line in w.stdout.splitlines():
            p = line.split()
            if p[0] == "block":
                seen[int(p[1])] = int(p[2])
            elif p[0] == "polls":
                out["watch_polls_per_s"] = int(p[1]) / float(p[3])
        close = {b: u for _, b, u in lis.got}
        recv = {b: t for t, b, _ in lis.got}
        blocks = sorted(close)
        skip = int(1.0 / BLOCK)   # the first second: caches, the client's start
        blocks = blocks[skip:] if len(blocks) > 2 * skip else blocks
        lat_mb = [(seen[b] - close[b]) / 1e3 for b in blocks if b in seen]
        lat_lcm = [(recv[b] - close[b]) / 1e3 for b in blocks]
        out["e2e"] = {"seconds": secs, "blocks": len(blocks),
                      "blocks_seen_on_modbus": len(lat_mb),
                      "modbus_ms": {"p50": pct(lat_mb, 0.5), "p99": pct(lat_mb, 0.99),
                                    "max": max(lat_mb) if lat_mb else None},
                      "lcm_ms": {"p50": pct(lat_lcm, 0.5), "p99": pct(lat_lcm, 0.99),
                                 "max": max(lat_lcm) if lat_lcm else None}}
        with open(os.path.join(args.out, "daemon_e2e.csv"), "w") as f:
            f.write("block,close_utime_us,modbus_seen_us,lcm_recv_us,modbus_ms,lcm_ms\n")
            for b in blocks:
                f.write("%d,%d,%s,%d,%s,%.3f\n" % (
                    b, close[b], seen.get(b, ""), recv[b],
                    "%.3f" % ((seen[b] - close[b]) / 1e3) if b in seen else "",
                    (recv[b] - close[b]) / 1e3))
        # ---- modbus: fkfd and the bare loop, alternately ----
        bare = subprocess.Popen([mb_bare, str(pbare), str(regs)], stdout=subprocess.PIPE,
                                text=True)
        if bare.stdout.readline().strip() != "ready":
            raise RuntimeError("mb_bare did not start")
        secs = 1.0 if args.quick else 4.0
        rows = []
        for c in CLIENTS:
            r = {"clients": c}
            for name, port in (("fkfd", ps), ("bare", pbare)):
                n0, t0 = len(lis.got), time.monotonic()
                x = subprocess.run([mb_load, "read", str(port), str(regs), str(c), str(secs)],
                                   capture_output=True, text=True, timeout=secs + 60)
                p = x.stdout.split()
                d = dict(zip(p[0::2], p[1::2]))
                r[name] = float(d.get("rate", "nan"))
                r[name + "_errors"] = int(d.get("errors", "0"))
                if name == "fkfd":   # the estimator's rate meanwhile, from LCM
                    r["fkfd_blocks_per_s"] = (len(lis.got) - n0) / (time.monotonic() - t0)
            r["ratio"] = r["fkfd"] / r["bare"] if r["bare"] > 0 else float("nan")
            rows.append(r)
        out["modbus"] = {"seconds": secs, "rows": rows}
        with open(os.path.join(args.out, "daemon_modbus.csv"), "w") as f:
            f.write("clients,fkfd_reads_per_s,bare_reads_per_s,ratio,fkfd_errors,bare_errors,"
                    "fkfd_blocks_per_s,map_registers\n")
            for r in rows:
                f.write("%d,%.1f,%.1f,%.3f,%d,%d,%.1f,%d\n" % (
                    r["clients"], r["fkfd"], r["bare"], r["ratio"], r["fkfd_errors"],
                    r["bare_errors"], r["fkfd_blocks_per_s"], regs))
        out["fkfd_rc"] = daemon.stop()
        out["fkfd_log_tail"] = daemon.text()[-1500:]
    finally:
        if bare and bare.poll() is None:
            bare.send_signal(signal.SIGTERM)
            bare.wait(timeout=10)
        if lis:
            lis.close()
        stack.close()
    return out


# ---- CAN, inside vcan-run ----

# 16 sensors, one CAN id each (0x120..0x12F), each sent at 1 kHz, its
# declared period (a faster one would overflow its block capacity: counted,
# not estimated): a saturated classic bus at 1 Mbit/s carries ~8000
# frames/s, from several senders
CAN_IDS = [0x120 + i for i in range(16)]
CAN_SENSOR = """{ name = "B%d"; link = "bus0"; can_id = 0x%X; start_bit = 0; length = 16;
    byte_order = "intel"; signed = false; scale = 0.001; period = 0.001; sigma = 100.0;
    measures = { level = 1.0; }; %s }"""


def cpu_ticks(pid, tid=None):
    path = "/proc/%d/stat" % pid if tid is None else "/proc/%d/task/%d/stat" % (pid, tid)
    with open(path) as f:
        p = f.read().rsplit(")", 1)[1].split()
    return int(p[11]) + int(p[12])   # utime + stime (fields 14, 15)


def thread_id(pid, name):
    for tid in os.listdir("/proc/%d/task" % pid):
        try:
            with open("/proc/%d/task/%s/comm" % (pid, tid)) as f:
                if f.read().strip() == name:
                    return int(tid)
        except OSError:
            pass
    return None


def tx_packets(iface="vcan0"):
    with open("/sys/class/net/%s/statistics/tx_packets" % iface) as f:
        return int(f.read())


def run_can(args):
    out = {"rows": []}
    logdir = tempfile.mkdtemp(prefix="fkfd-canbench-")
    (port,) = fkfdrun.free_ports(1)
    conf = os.path.join(logdir, "can.conf")
    with open(conf, "w") as f:
        f.write(fkfdrun.config_text(
            ['{ name = "level"; unit = "m"; initial = 2.0; initial_sigma = 100.0; '
             'process_noise = 1000.0; }'],
            ['{ name = "bus0"; type = "can"; interface = "vcan0"; fd = false; }'],
            [CAN_SENSOR % (i, cid, "reference = true;" if i == 0 else "bias = 1.0;")
             for i, cid in enumerate(CAN_IDS)], port, window=None,
            more=["queue_size = 65536;"]).replace("block_period = 0.1;", "block_period = 0.01;"))
    stack = fkfdrun.Stack(logdir, build=args.build)
    hz = os.sysconf("SC_CLK_TCK")
    try:
        daemon, reader = stack.serve_fkfd(conf, port, blocks=3, timeout=30)
        pid = daemon.p.pid
        tid = thread_id(pid, "fkfd-l:bus0")

        def counted():
            v = reader.read_snapshot()
            return (v["link.bus0.samples"], v["link.bus0.dropped"], v["link.bus0.bad_data"],
                    v["samples.overflow"])

        secs = 2.0 if args.quick else 5.0
        # k senders (cangen), each its own id at a frame every gap ms;
        # cangen's rate inside UML is below the nominal one: the figures
        # use what vcan0 counted
        steps = [(1, 1.0), (8, 1.0)] if args.quick else [(1, 1.0), (2, 1.0), (4, 1.0), (8, 1.0),
                                                          (12, 1.0), (16, 1.0)]
        for k, gap in steps:
            n = int(1000.0 / gap * secs)
            c0, tx0 = counted(), tx_packets()
            k0, kl0, t0 = cpu_ticks(pid), cpu_ticks(pid, tid) if tid else 0, time.monotonic()
            gens = [subprocess.Popen(["cangen", "vcan0", "-g", str(gap), "-I", "%X" % CAN_IDS[i],
                                      "-L", "8", "-D", "D007000000000000", "-n", str(n)],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
                    for i in range(k)]
            errs = []
            for g in gens:
                try:
                    errs.append(g.communicate(timeout=secs * 10 + 30)[1])
                except subprocess.TimeoutExpired:
                    g.kill()
                    errs.append("timeout")
            rc = max(g.returncode for g in gens)
            t1 = time.monotonic()
            k1, kl1 = cpu_ticks(pid), cpu_ticks(pid, tid) if tid else 0
            sent = tx_packets() - tx0
            # the last frames may still be queued or in an open block
            end, c1 = time.monotonic() + 5, counted()
            while time.monotonic() < end and c1[0] + c1[1] + c1[2] - sum(c0[:3]) < sent:
                time.sleep(0.1)
                c1 = counted()
            got = c1[0] - c0[0]
            dt = t1 - t0
            rate = sent / dt
            cpu = (k1 - k0) / hz / dt
            out["rows"].append({
                "senders": k, "gap_ms": gap, "overflow": c1[3] - c0[3], "sent": sent,
                "seconds": dt, "frames_per_s": rate,
                "samples": got, "dropped": c1[1] - c0[1], "bad_data": c1[2] - c0[2],
                "lost": sent - got, "cpu_core_frac": cpu,
                "cpu_link_thread_frac": (kl1 - kl0) / hz / dt if tid else None,
                "cpu_per_1000_fps": cpu / (rate / 1000.0) if rate > 0 else None,
                "cangen_rc": rc, "cangen_err": "".join(errs)[-300:]})
        reader.close()
        out["fkfd_rc"] = daemon.stop()
    finally:
        stack.close()
    out["kernel"] = os.uname().release
    return out


# ---- soak ----

def run_soak(args):
    import soak
    ns = argparse.Namespace(build=args.build, duration=10.0 if args.quick else 75.0,
                            warmup=3.0 if args.quick else 15.0, save_interval=5.0,
                            block=0.001, seed=7, logdir=None, quiet=True)
    return soak.run(ns)


# ---- the report ----

def report(res, quick):
    lines, targets = [], []
    e = res.get("netns", {})
    if "e2e" in e:
        x = e["e2e"]
        lines += ["", "end to end (n = %d, %d sensors, 100 Hz blocks, LCM on; %d blocks over %g s): "
                  "block close (fkfd's stamp) to" % (N_STATES, N_SENSORS, x["blocks"], x["seconds"]),
                  "  snapshot read on Modbus   p50 %.3f ms  p99 %.3f ms  max %.3f ms (%d blocks seen; "
                  "the poller read %.0f times/s)" % (
                      x["modbus_ms"]["p50"], x["modbus_ms"]["p99"], x["modbus_ms"]["max"] or 0,
                      x["blocks_seen_on_modbus"], e.get("watch_polls_per_s", 0)),
                  "  estimate received on LCM  p50 %.3f ms  p99 %.3f ms  max %.3f ms" % (
                      x["lcm_ms"]["p50"], x["lcm_ms"]["p99"], x["lcm_ms"]["max"] or 0),
                  "  of which the estimation, fkfd --check at this size: %s" % e.get("check_step", "-")]
        worst = max(x["modbus_ms"]["p99"], x["lcm_ms"]["p99"])
        targets.append("TARGET end-to-end p99 < 1 ms (Modbus and LCM): %s (Modbus %.3f ms, LCM %.3f ms)"
                       % (mark(worst < 1.0), x["modbus_ms"]["p99"], x["lcm_ms"]["p99"]))
    elif "netns_error" in res:
        targets.append("TARGET end-to-end p99 < 1 ms: NOT MET (not measured: %s)" % res["netns_error"])
    if "modbus" in e:
        lines += ["", "Modbus server, full-map reads per second (%d registers, %d requests per read; "
                  "%g s each, alternately):" % (e["map_registers"], -(-e["map_registers"] // 125),
                                                e["modbus"]["seconds"]),
                  "  %7s %12s %12s %7s %14s" % ("clients", "fkfd", "bare", "ratio", "fkfd blocks/s")]
        ok = True
        for r in e["modbus"]["rows"]:
            lines.append("  %7d %12.1f %12.1f %7.2f %14.1f" % (r["clients"], r["fkfd"], r["bare"],
                                                              r["ratio"], r["fkfd_blocks_per_s"]))
            ok = ok and r["ratio"] >= 0.8
        targets.append("TARGET Modbus reads/s >= 0.8 of the bare libmodbus loop (1, 8, 32 clients): "
                       "%s (%s)" % (mark(ok), ", ".join("%.2f" % r["ratio"]
                                                       for r in e["modbus"]["rows"])))
    elif "netns_error" in res:
        targets.append("TARGET Modbus reads/s >= 0.8 of bare: NOT MET (not measured: %s)"
                       % res["netns_error"])
    c = res.get("can")
    if c:
        in_uml = "user-mode" in c.get("way", "") or "uml" in c.get("way", "")
        lines += ["", "CAN ingest on vcan0 (kernel %s%s; fkfd's CPU time from /proc: all its threads, "
                  "and the link's thread):" % (c.get("kernel", "?"),
                                               ", user-mode Linux: every system call is a trip "
                                               "through ptrace" if in_uml else ""),
                  "  %7s %10s %8s %8s %6s %7s %8s %9s %9s %11s" % (
                      "senders", "frames/s", "sent", "samples", "lost", "dropped", "overflow",
                      "cpu/core", "link thr", "cpu/1000fps")]
        best = None
        for r in c["rows"]:
            lines.append("  %7d %10.0f %8d %8d %6d %7d %8d %8.1f%% %8.1f%% %10.2f%%" % (
                r["senders"], r["frames_per_s"], r["sent"], r["samples"], r["lost"], r["dropped"],
                r["overflow"], 100 * r["cpu_core_frac"], 100 * (r["cpu_link_thread_frac"] or 0),
                100 * (r["cpu_per_1000_fps"] or 0)))
            clean = r["lost"] == 0 and r["dropped"] == 0 and r["overflow"] == 0
            if clean and (best is None or r["frames_per_s"] > best["frames_per_s"]):
                best = r
        top = max(r["frames_per_s"] for r in c["rows"])
        if best:
            ok = best["frames_per_s"] >= 7500 and best["cpu_core_frac"] < 0.10
            targets.append("TARGET CAN ~8000 frames/s without loss under 10 %% of a core: %s (highest "
                           "lossless %.0f frames/s at %.1f %% of a core, %.2f %% per 1000 frames/s; "
                           "the senders reached %.0f frames/s at most; the CPU figures are user-mode "
                           "Linux's where it ran there)" % (
                               mark(ok), best["frames_per_s"], 100 * best["cpu_core_frac"],
                               100 * best["cpu_per_1000_fps"], top))
        else:
            targets.append("TARGET CAN ~8000 frames/s without loss: NOT MET (every rate lost frames)")
    elif "can_error" in res:
        targets.append("TARGET CAN ~8000 frames/s without loss under 10 %% of a core: NOT MET (not "
                       "measured: %s)" % res["can_error"])
    s = res.get("soak")
    if s:
        st, rss = s["steady"], s["rss_kib"]
        lines += ["", "soak (tools/soak.py: the tank on 1 ms blocks, %g s, steady after %g s): %d blocks "
                  "in steady state, %d allocations (%s), resident %d KiB at steady start, %d at end"
                  % (s["duration_s"], s["warmup_s"], st["blocks"], st["allocations"],
                     ", ".join("%s %d" % kv for kv in sorted(st["per_thread"].items())),
                     rss["steady_start"], rss["end"]),
                  "  resident memory every 5 s (s: KiB): " + ", ".join(
                      "%g: %d" % (t, k) for t, k in rss["series"])]
        targets.append("TARGET allocations per block 0 over the soak: %s (%s per block, %d blocks)" % (
            mark(st["allocations"] == 0), "%.3g" % st["allocations_per_block"]
            if st["allocations_per_block"] is not None else "-", st["blocks"]))
        targets.append("TARGET resident memory flat over the soak (growth <= 100 KiB): %s (%+d KiB)" % (
            mark(rss["growth_steady"] <= 100), rss["growth_steady"]))
    elif "soak_error" in res:
        targets.append("TARGET soak allocations 0 / memory flat: NOT MET (not measured: %s)"
                       % res["soak_error"])
    return "\n".join(lines + ["", "DAEMON TARGETS (issue 12; %s):" % ("--quick" if quick else "full")]
                     + targets)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--build", default="build")
    ap.add_argument("--out", default="build/bench")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--parts", default="e2e,modbus,can,soak")
    ap.add_argument("--inner", choices=("netns", "can"), help=argparse.SUPPRESS)
    ap.add_argument("--json", help=argparse.SUPPRESS)
    args = ap.parse_args()
    args.build = os.path.abspath(args.build)
    args.out = os.path.abspath(args.out)
    os.makedirs(args.out, exist_ok=True)
    if args.inner:
        r = run_netns(args) if args.inner == "netns" else run_can(args)
        with open(args.json, "w") as f:
            json.dump(r, f, indent=1)
        return 0
    parts = set(args.parts.split(","))
    res, failed = {}, False
    t_start = time.monotonic()
    me = [sys.executable, os.path.abspath(__file__), "--build", args.build, "--out", args.out] + \
        (["--quick"] if args.quick else [])
    if parts & {"e2e", "modbus"}:
        j = os.path.join(args.out, "daemon_netns.json")
        print("daemon bench: end to end and Modbus, in a private network namespace ...", flush=True)
        r = subprocess.run(["unshare", "-n", "--", "sh", "-c", NETNS_SETUP, "sh"] + me +
                           ["--inner", "netns", "--json", j], capture_output=True, text=True,
                           timeout=600)
        if r.returncode == 0:
            res["netns"] = json.load(open(j))
        else:
            res["netns_error"] = "exit %d: %s" % (r.returncode, r.stderr.strip()[-800:])
            failed = True
    if "can" in parts:
        j = os.path.join(args.out, "daemon_can.json")
        print("daemon bench: CAN ingest on vcan (tests/vcan/vcan-run) ...", flush=True)
        r = subprocess.run([os.path.join(ROOT, "tests", "vcan", "vcan-run"), "--timeout", "400",
                            "--"] + me + ["--inner", "can", "--json", j],
                           capture_output=True, text=True, timeout=600, cwd=ROOT)
        if r.returncode == 0:
            res["can"] = json.load(open(j))
            res["can"]["way"] = " ".join(l for l in r.stderr.splitlines() if "vcan-run" in l).lower()
            with open(os.path.join(args.out, "daemon_can.csv"), "w") as f:
                keys = ["senders", "gap_ms", "frames_per_s", "sent", "samples", "dropped", "bad_data",
                        "lost", "overflow", "cpu_core_frac", "cpu_link_thread_frac", "cpu_per_1000_fps"]
                f.write(",".join(keys) + "\n")
                for row in res["can"]["rows"]:
                    f.write(",".join(str(row[k]) for k in keys) + "\n")
        else:
            res["can_error"] = "exit %d: %s" % (r.returncode, r.stderr.strip()[-800:])
            failed = True
    if "soak" in parts:
        print("daemon bench: soak (tools/soak.py) ...", flush=True)
        try:
            res["soak"] = run_soak(args)
            with open(os.path.join(args.out, "daemon_soak.json"), "w") as f:
                json.dump(res["soak"], f, indent=1)
        except Exception as ex:   # noqa: BLE001 - said in the report
            res["soak_error"] = str(ex)[-800:]
            failed = True
    print(report(res, args.quick))
    print("csv: %s/daemon_*.csv, daemon_*.json; daemon bench %.0f s" % (
        args.out, time.monotonic() - t_start))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
