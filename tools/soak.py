#!/usr/bin/env python3
"""soak - fkfd on 1 ms blocks against the simulated plant for a while, and
what it did (make soak: 10 minutes; tests/integration/test_soak.py: one).

The plant is the tank of the integration tests (tools/fkfdrun.py: five
sensors on two Modbus TCP links served by plantsim), polled every 2 ms,
in 1 ms blocks, with the state kept (a checkpoint every --save-interval
seconds).  A Modbus client reads fkfd's whole map every second meanwhile.

Printed (and with --json written):
- blocks estimated, samples in from the links, and where every sample
  went, from fkfd's own account at stop: in closed blocks, late (after
  their block closed), over a block's capacity, in the block open at stop,
  still queued, refused by a full queue.  `balanced` says that these add up
  to the samples in: nothing was lost without a count.
- heap allocations in steady state (after --warmup seconds, to the end),
  per thread and per block: counted by tools/soak/alloccount.c, an
  LD_PRELOAD library that counts every malloc, calloc, realloc and aligned
  allocation of every thread of the process (C++'s operator new included),
  by thread (fkfd names them: fkfd-est, fkfd-mbs, fkfd-l:LINK; the main
  thread is fkfd).  Nothing is filtered out.
- resident memory (VmRSS) at READY, at the start of the steady state and
  at the end.
- checkpoints written: every new fkfd.state seen (each save renames a new
  file over it), polled every 0.2 s, plus the one at stop.

Exit status 0 when it ran to the end (the figures are for the caller to
judge: --check-zero makes nonzero steady-state allocations an error)."""

import argparse
import json
import os
import re
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import fkfdrun  # noqa: E402
import fkfdmap  # noqa: E402

BLOCK = 0.001
POLL = 0.002

STOP_RE = re.compile(
    r"stop: (\d+) blocks estimated; of (\d+) samples from the links (\d+) were in closed "
    r"blocks, (\d+) late, (\d+) over block capacity, (\d+) in block -?\d+ and after it "
    r"\(not closed: not estimated\), (\d+) still queued; (\d+) refused by full queues")


def soak_config(pa, pb, ps, state, save_interval, block):
    text = fkfdrun.tank_config(pa, pb, ps, more=[
        'state = { directory = "%s"; save_interval = %g; };' % (state, save_interval)])
    text = text.replace("block_period = 0.1;", "block_period = %g;" % block)
    return text.replace("poll_period = 0.1;", "poll_period = %g;" % POLL)


def alloc_counts(path, pid):
    """{thread name: allocations so far} from the shim's file."""
    with open(path, "rb") as f:
        b = f.read()
    if len(b) < 16 or b[:8] != b"FKALLOC1":
        raise RuntimeError("%s: not the allocation counter's file" % path)
    n = struct.unpack_from("<Q", b, 8)[0]
    out = {}
    # every thread, also those that never allocated (no slot of their own)
    for tid in os.listdir("/proc/%d/task" % pid):
        try:
            with open("/proc/%d/task/%s/comm" % (pid, tid)) as f:
                out.setdefault(f.read().strip(), 0)
        except OSError:
            pass
    for i in range(n):
        tid, count = struct.unpack_from("<qq", b, 16 + 16 * i)
        if not tid:
            continue
        try:
            with open("/proc/%d/task/%d/comm" % (pid, tid)) as f:
                name = f.read().strip()
        except OSError:
            name = "ended thread %d" % tid
        out[name] = out.get(name, 0) + count
    return out


def rss_kib(pid):
    with open("/proc/%d/status" % pid) as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    raise RuntimeError("no VmRSS for %d" % pid)


class Notify:
    """The notify socket fkfd writes to (what systemd would read)."""

    def __init__(self, path):
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(path)
        self.sock.setblocking(False)
        self.status = ""
        self.ready = False

    def poll(self):
        while True:
            try:
                m = self.sock.recv(4096).decode()
            except BlockingIOError:
                return
            for line in m.splitlines():
                if line == "READY=1":
                    self.ready = True
                elif line.startswith("STATUS="):
                    self.status = line[7:]


class StateWatch:
    """Counts the new fkfd.state files (each save renames one over it)."""

    def __init__(self, folder):
        self.path = os.path.join(folder, "fkfd.state")
        self.seen = set()

    def poll(self):
        try:
            st = os.stat(self.path)
        except FileNotFoundError:
            return
        self.seen.add((st.st_ino, st.st_mtime_ns))


def run(args):
    build = args.build
    fkfd, plantsim = fkfdrun.binaries(build)
    shim = os.path.abspath(os.path.join(build, "plain", "tools", "soak", "alloccount.so"))
    for b in (fkfd, plantsim, shim):
        fkfdrun.need(b)
    logdir = args.logdir or tempfile.mkdtemp(prefix="fkfd-soak-")
    os.makedirs(logdir, exist_ok=True)
    state = os.path.join(logdir, "state")
    os.makedirs(state, exist_ok=True)
    for f in os.listdir(state):
        os.unlink(os.path.join(state, f))
    pa, pb, ps = fkfdrun.free_ports(3)
    conf = os.path.join(logdir, "soak.conf")
    with open(conf, "w") as f:
        f.write(soak_config(pa, pb, ps, state, args.save_interval, args.block))
    plant = os.path.join(logdir, "plant.conf")
    with open(plant, "w") as f:
        f.write(fkfdrun.tank_plant())
    counts_path = os.path.join(logdir, "alloc.counts")
    notify_path = os.path.join(logdir, "notify")
    if os.path.exists(notify_path):
        os.unlink(notify_path)
    notify = Notify(notify_path)
    watch = StateWatch(state)

    stack = fkfdrun.Stack(logdir, build=build)
    p = log = reader = None
    try:
        stack.serve_plant(conf, plant, (pa, pb), seed=args.seed)
        env = dict(os.environ, LD_PRELOAD=shim, FKFD_ALLOC_COUNTS=counts_path,
                   NOTIFY_SOCKET=notify_path)
        for k in ("WATCHDOG_USEC", "WATCHDOG_PID", "LISTEN_FDS", "LISTEN_PID"):
            env.pop(k, None)
        log_path = os.path.join(logdir, "fkfd.log")
        log = open(log_path, "w")
        p = subprocess.Popen([fkfd, "-c", conf], stdout=log, stderr=subprocess.STDOUT, env=env)

        def alive_or_fail(what):
            if p.poll() is not None:
                raise fkfdrun.NotReady("fkfd exited (%s) while %s:\n%s" % (
                    p.returncode, what, open(log_path).read()[-3000:]))

        end = time.monotonic() + 30
        while not notify.ready and time.monotonic() < end:
            alive_or_fail("starting")
            notify.poll()
            time.sleep(0.05)
        if not notify.ready:
            raise fkfdrun.NotReady("no READY from fkfd within 30 s")
        rss_ready = rss_kib(p.pid)
        reader = fkfdrun.reader_for(fkfd, conf, ps)

        t0 = time.monotonic()
        t_steady = t0 + args.warmup
        t_end = t0 + args.duration
        a = b = None
        rss_series = []
        next_read = next_rss = t0
        last_print = t0
        while True:
            now = time.monotonic()
            alive_or_fail("soaking")
            notify.poll()
            watch.poll()
            if now >= next_read:
                snap = reader.read_snapshot()
                next_read = now + 1.0
            if now >= next_rss:
                rss_series.append((round(now - t0, 1), rss_kib(p.pid)))
                next_rss = now + 5.0
            if a is None and now >= t_steady:
                a = (alloc_counts(counts_path, p.pid), reader.read_snapshot()["block"],
                     rss_kib(p.pid), now)
            if now >= t_end:
                b = (alloc_counts(counts_path, p.pid), reader.read_snapshot()["block"],
                     rss_kib(p.pid), now)
                break
            if not args.quiet and now - last_print >= 30:
                print("  t=%4.0fs block %d: %s" % (now - t0, snap["block"], notify.status),
                      flush=True)
                last_print = now
            time.sleep(0.2)
        reader.close()
        reader = None
        status_line = notify.status
        p.send_signal(signal.SIGTERM)
        rc = p.wait(timeout=30)
        watch.poll()
    finally:
        if reader:
            reader.close()
        if p and p.poll() is None:
            p.kill()
            p.wait()
        if log:
            log.close()
        stack.close()

    text = open(log_path).read()
    m = STOP_RE.search(text)
    if rc != 0 or not m:
        raise RuntimeError("fkfd exited %s without its account of the samples:\n%s" % (
            rc, text[-3000:]))
    blocks, samples_in, closed, late, overflow, open_, queued, refused = map(int, m.groups())
    saved_at_stop = ("state: saved %s/fkfd.state at stop" % state) in text
    threads = sorted(set(a[0]) | set(b[0]))
    per_thread = {t: b[0].get(t, 0) - a[0].get(t, 0) for t in threads}
    steady_allocs = sum(per_thread.values())
    steady_blocks = b[1] - a[1]
    out = {
        "duration_s": args.duration, "warmup_s": args.warmup, "block_period_s": args.block,
        "poll_period_s": POLL, "logdir": logdir,
        "blocks": blocks,
        "samples_in": samples_in,
        "samples": {"in_closed_blocks": closed, "late": late, "over_block_capacity": overflow,
                    "open_at_stop": open_, "queued_at_stop": queued,
                    "refused_full_queue": refused},
        "balanced": samples_in == closed + late + overflow + open_ + queued,
        "status_line": status_line,
        "steady": {"seconds": round(b[3] - a[3], 1), "blocks": steady_blocks,
                   "allocations": steady_allocs, "per_thread": per_thread,
                   "allocations_per_block": steady_allocs / steady_blocks if steady_blocks
                   else None},
        "allocations_total": {t: b[0].get(t, 0) for t in threads},
        "rss_kib": {"ready": rss_ready, "steady_start": a[2], "end": b[2],
                    "growth_steady": b[2] - a[2], "series": rss_series},
        "checkpoints": {"while_running": len(watch.seen) - (1 if saved_at_stop else 0),
                        "at_stop": saved_at_stop, "save_interval_s": args.save_interval},
        "exit_status": rc,
    }
    return out


def report(r):
    s = r["samples"]
    st = r["steady"]
    rss = r["rss_kib"]
    lines = [
        "soak: %g s of %g ms blocks (steady state after %g s), logs in %s" % (
            r["duration_s"], r["block_period_s"] * 1e3, r["warmup_s"], r["logdir"]),
        "  blocks estimated     %d" % r["blocks"],
        "  samples in           %d (from the links)" % r["samples_in"],
        "    in closed blocks   %d" % s["in_closed_blocks"],
        "    late               %d (after their block closed)" % s["late"],
        "    over capacity      %d" % s["over_block_capacity"],
        "    open at stop       %d (the block being gathered: not estimated)" % s["open_at_stop"],
        "    queued at stop     %d" % s["queued_at_stop"],
        "    accounted for      %s" % ("all" if r["balanced"] else "NO: samples lost uncounted"),
        "  refused, full queue  %d" % s["refused_full_queue"],
        "  allocations, steady  %d in %d blocks (%.1f s): %s per block" % (
            st["allocations"], st["blocks"], st["seconds"],
            "%.3g" % st["allocations_per_block"] if st["allocations_per_block"] is not None
            else "-"),
        "    per thread         %s" % ", ".join("%s %d" % kv for kv in
                                                sorted(st["per_thread"].items())),
        "  resident memory      %d KiB at READY, %d KiB at steady start, %d KiB at end "
        "(%+d KiB in steady state)" % (rss["ready"], rss["steady_start"], rss["end"],
                                       rss["growth_steady"]),
        "  checkpoints written  %d while running (every %g s) + %s at stop" % (
            r["checkpoints"]["while_running"], r["checkpoints"]["save_interval_s"],
            "1" if r["checkpoints"]["at_stop"] else "none"),
        "  fkfd's last status   %s" % r["status_line"],
    ]
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--build", default="build")
    ap.add_argument("--duration", type=float, default=600.0, help="seconds after READY")
    ap.add_argument("--warmup", type=float, default=None,
                    help="seconds before the steady state (default: a tenth, 5 to 30 s)")
    ap.add_argument("--save-interval", type=float, default=5.0)
    ap.add_argument("--block", type=float, default=BLOCK,
                    help="block_period, s (default 0.001; polls every 2 ms whatever it is)")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--logdir", default=None)
    ap.add_argument("--json", default=None, help="write the figures here")
    ap.add_argument("--check-zero", action="store_true",
                    help="exit 1 unless steady-state allocations are 0 and all samples "
                         "are accounted for")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args()
    if args.warmup is None:
        args.warmup = min(30.0, max(5.0, args.duration / 10))
    if not 0 < args.warmup < args.duration:
        ap.error("--warmup must be within (0, --duration)")
    r = run(args)
    print(report(r), flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(r, f, indent=1)
    if args.check_zero and (r["steady"]["allocations"] or not r["balanced"]):
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
