#!/usr/bin/env python3
"""canplant - a simulated plant that reports on CAN (python-can, socketcan).

  canplant.py --plant PLANT.json [--channel vcan0] [--seed N] [--truth FILE]
              [--duration S] [--t0 WALL | --t0-from TRUTH.csv] [--stats FILE]
  canplant.py --state name=level,mean=2,amplitude=0.3,period=20,walk=0 \
              --sensor name=C1,can_id=0x181,start_bit=0,length=16,byte_order=intel,\
                       signed=1,scale=0.001,period=0.1,measures=level:1.0,bias=0.1,noise=0.01 \
              [--fd] [same options]                 # the plant on the command line
  canplant.py --encode '{"start_bit":..., ...}' VALUE   # print the frame bytes

The peer of fkfd's SocketCAN driver in the tests: it shares no code with
fkfd (signals are packed here with plain bit operations).  It sends every
sensor's message at that sensor's period on the interface, and writes the
truth like tools/plantsim: `time,mono,name,value` every 0.1 s with rows
state.<state>, bias.<sensor> (bias + drift t), true.<sensor> (the
noise-free value) and reading.<sensor> (what the last frame carried).

PLANT.json:
  {"states": {"level": {"mean": 2.0, "amplitude": 0.3, "period": 20.0,
                        "walk": 0.0}, ...},
   "fd": false,                          # default for the sensors
   "sensors": [
     {"name": "C1", "can_id": 291, "extended": false, "fd": false, "dlc": 8,
      "start_bit": 0, "length": 16, "byte_order": "intel" | "motorola",
      "signed": true, "scale": 0.001, "offset": 0.0,
      "mux": {"start_bit": 0, "length": 8, "byte_order": "intel", "value": 1},
      "period": 0.1, "measures": {"level": 1.0},
      "bias": 0.1, "drift": 0.0, "noise": 0.01}, ...]}

  state(t) = mean + amplitude sin(2 pi t / period) + walk(t)   (10 ms ticks)
  true(t)  = h' state(t) + bias + drift t
  reading  = true + noise N(0,1), sent as round((reading - offset) / scale)
             clamped to the signal's integer range.

t is seconds since t0: by default canplant's start; --t0 WALL (UNIX
seconds) or --t0-from TRUTH.csv (the first row of a plantsim truth file)
puts it on another simulator's clock, so that with walk = 0 both serve the
same states.  Sensors with the same (can_id, extended, mux value) share one
frame, sent at the shortest of their periods.

Bit numbering is the DBC one: bit b is bit b % 8 of byte b // 8.  Intel:
start_bit is the least significant bit, the signal goes up from it.
Motorola: start_bit is the most significant bit, the signal goes down
within a byte and on to bit 7 of the next byte.

A send that fails (interface down, ENOBUFS, interface deleted) is counted
and the bus is re-opened after a while: canplant itself survives every
interface change.  Stops after --duration or on SIGTERM/SIGINT; --stats
writes {"sent": {frame key: count}, "errors": N, "reopens": N} as JSON.
"""

import argparse
import csv
import json
import math
import os
import random
import signal
import sys
import time

TICK = 0.01         # s, of the state model
TRUTH_EVERY = 0.1   # s


# ---- signal packing (independent of fkfd's decoder) ----

def signal_bits(start_bit, length, byte_order):
    """Absolute bit positions of the signal, least significant bit first."""
    if byte_order == "intel":
        return [start_bit + i for i in range(length)]
    if byte_order != "motorola":
        raise ValueError("byte_order %r: want intel or motorola" % byte_order)
    msb_first = []
    pos = start_bit
    for _ in range(length):
        msb_first.append(pos)
        pos = pos + 15 if pos % 8 == 0 else pos - 1
    return msb_first[::-1]


def raw_range(length, signed):
    if signed:
        return -(1 << (length - 1)), (1 << (length - 1)) - 1
    return 0, (1 << length) - 1


def to_raw(value, sig):
    """Engineering value -> the integer the signal carries (clamped)."""
    lo, hi = raw_range(sig["length"], sig.get("signed", False))
    if not math.isfinite(value):
        return hi
    r = int(round((value - sig.get("offset", 0.0)) / sig.get("scale", 1.0)))
    return max(lo, min(hi, r))


def from_raw(raw, sig):
    return raw * sig.get("scale", 1.0) + sig.get("offset", 0.0)


def put(data, raw, start_bit, length, byte_order):
    """Pack the integer raw (two's complement when negative) into data."""
    u = raw & ((1 << length) - 1)
    for i, b in enumerate(signal_bits(start_bit, length, byte_order)):
        if b // 8 >= len(data):
            raise ValueError("signal bit %d beyond a %d-byte frame" % (b, len(data)))
        mask = 1 << (b % 8)
        if (u >> i) & 1:
            data[b // 8] |= mask
        else:
            data[b // 8] &= ~mask & 0xFF


def get(data, start_bit, length, byte_order, signed):
    u = 0
    for i, b in enumerate(signal_bits(start_bit, length, byte_order)):
        u |= ((data[b // 8] >> (b % 8)) & 1) << i
    if signed and u >> (length - 1):
        u -= 1 << length
    return u


def encode(sig, value, data):
    raw = to_raw(value, sig)
    put(data, raw, sig["start_bit"], sig["length"], sig.get("byte_order", "intel"))
    mux = sig.get("mux")
    if mux:
        put(data, mux["value"], mux["start_bit"], mux["length"], mux.get("byte_order", "intel"))
    return raw


FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


def frame_len(sensors, fd):
    need = 1
    for s in sensors:
        bits = signal_bits(s["start_bit"], s["length"], s.get("byte_order", "intel"))
        if s.get("mux"):
            m = s["mux"]
            bits += signal_bits(m["start_bit"], m["length"], m.get("byte_order", "intel"))
        need = max(need, max(bits) // 8 + 1, s.get("dlc", 0))
    for n in FD_LENGTHS if fd else range(9):
        if n >= need:
            return n
    raise ValueError("signals need %d bytes: more than a %s frame" % (need, "FD" if fd else "classic"))


# ---- the plant ----

class Plant:
    def __init__(self, desc, seed):
        self.rng = random.Random(seed)
        self.states = {}
        for name, st in desc.get("states", {}).items():
            self.states[name] = dict(mean=st.get("mean", 0.0), amplitude=st.get("amplitude", 0.0),
                                     period=st.get("period", 60.0), walk_sd=st.get("walk", 0.0),
                                     rate=st.get("rate", 0.0), walk=0.0,
                                     value=st.get("mean", 0.0))
        self.sensors = desc["sensors"]
        for s in self.sensors:
            for st in s.get("measures", {}):
                if st not in self.states:
                    raise ValueError("sensor %s measures unknown state %r" % (s["name"], st))
        self.t = 0.0
        self.advance(0.0)

    def advance(self, t):
        """Tick the states up to model time t (s)."""
        while self.t + TICK <= t + 1e-9:
            self.t += TICK
            for st in self.states.values():
                st["walk"] += st["walk_sd"] * math.sqrt(TICK) * self.rng.gauss(0.0, 1.0)
        for st in self.states.values():
            st["value"] = (st["mean"] + st["rate"] * t
                           + st["amplitude"] * math.sin(2 * math.pi * t / st["period"])
                           + st["walk"])
        self.now = t

    def bias(self, s):
        return s.get("bias", 0.0) + s.get("drift", 0.0) * self.now

    def true_value(self, s):
        h = sum(c * self.states[n]["value"] for n, c in s.get("measures", {}).items())
        return h + self.bias(s)

    def reading(self, s):
        return self.true_value(s) + s.get("noise", 0.0) * self.rng.gauss(0.0, 1.0)


def group_frames(desc):
    """[(key, can_id, extended, fd, length, period, [sensors])] in config order."""
    default_fd = desc.get("fd", False)
    groups = {}
    for s in desc["sensors"]:
        mux = s.get("mux")
        key = (s["can_id"], bool(s.get("extended", False)), mux["value"] if mux else None)
        groups.setdefault(key, []).append(s)
    out = []
    for (can_id, ext, muxv), sensors in groups.items():
        fd = any(s.get("fd", default_fd) for s in sensors)
        name = ("%08X" if ext else "%03X") % can_id + ("" if muxv is None else "m%d" % muxv)
        out.append(dict(key=name, can_id=can_id, extended=ext, fd=fd,
                        length=frame_len(sensors, fd),
                        period=min(s.get("period", 0.1) for s in sensors), sensors=sensors))
    return out


class Sender:
    """python-can socketcan bus that is re-opened after failures."""

    def __init__(self, channel, fd):
        self.channel, self.fd = channel, fd
        self.bus = None
        self.errors = 0
        self.reopens = 0
        self.opened = 0
        self.retry_at = 0.0

    def _open(self):
        import can
        self.bus = can.Bus(interface="socketcan", channel=self.channel, fd=self.fd)

    def send(self, msg):
        import can
        now = time.monotonic()
        if self.bus is None:
            if now < self.retry_at:
                self.errors += 1
                return False
            try:
                self._open()
                self.reopens += self.opened
                self.opened = 1
            except (OSError, can.CanError):
                self.retry_at = now + 0.2
                self.errors += 1
                return False
        try:
            self.bus.send(msg, timeout=0.05)
            return True
        except (OSError, can.CanError) as e:
            self.errors += 1
            # ENOBUFS: the queue is full for now; anything else: re-open later
            if "No buffer space" not in str(e):
                self.close()
                self.retry_at = now + 0.2
            return False

    def close(self):
        if self.bus is not None:
            try:
                self.bus.shutdown()
            except Exception:
                pass
            self.bus = None


def parse_kv(text, what):
    """--state / --sensor KEY=VALUE,... -> dict (numbers, 0x ids, booleans,
    measures=STATE:COEF[;STATE:COEF], mux=START:LENGTH:VALUE[:ORDER])."""
    out = {}
    for item in text.split(","):
        if "=" not in item:
            raise ValueError("%s %r: want KEY=VALUE, got %r" % (what, text, item))
        k, v = item.split("=", 1)
        if k == "measures":
            out[k] = {a: float(b) for a, b in (m.split(":") for m in v.split(";"))}
        elif k == "mux":
            parts = v.split(":")
            out[k] = {"start_bit": int(parts[0], 0), "length": int(parts[1], 0),
                      "value": int(parts[2], 0),
                      "byte_order": parts[3] if len(parts) > 3 else "intel"}
        elif k in ("name", "byte_order"):
            out[k] = v
        elif k in ("signed", "extended", "fd"):
            out[k] = v.lower() in ("1", "true", "yes")
        elif k in ("can_id", "start_bit", "length", "dlc"):
            out[k] = int(v, 0)
        else:
            out[k] = float(v)
    return out


def plant_from_args(args):
    if args.plant:
        with open(args.plant) as f:
            return json.load(f)
    desc = {"states": {}, "sensors": [], "fd": args.fd}
    for st in args.state:
        d = parse_kv(st, "--state")
        desc["states"][d.pop("name")] = d
    for se in args.sensor:
        desc["sensors"].append(parse_kv(se, "--sensor"))
    return desc


def t0_from_truth(path):
    with open(path) as f:
        for row in csv.DictReader(f):
            return float(row["time"])
    raise ValueError("%s: no rows" % path)


def run(args):
    desc = plant_from_args(args)
    plant = Plant(desc, args.seed)
    frames = group_frames(desc)
    fd = any(fr["fd"] for fr in frames)
    sender = Sender(args.channel, fd)
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))

    import can
    wall0, mono0 = time.time(), time.monotonic()
    t0 = args.t0 if args.t0 is not None else (t0_from_truth(args.t0_from) if args.t0_from
                                                else wall0)
    model = lambda mono: wall0 + (mono - mono0) - t0  # noqa: E731  model time at mono
    truth = open(args.truth, "w", newline="") if args.truth else None
    tw = csv.writer(truth) if truth else None
    if tw:
        tw.writerow(["time", "mono", "name", "value"])
    readings = {}
    sent = {fr["key"]: 0 for fr in frames}
    next_frame = [mono0 for _ in frames]
    next_truth = mono0
    end = mono0 + args.duration if args.duration else None
    print("canplant: %d frames on %s, t0 %.6f, ready" % (len(frames), args.channel, t0),
          file=sys.stderr, flush=True)
    while not stop:
        now = time.monotonic()
        if end is not None and now >= end:
            break
        plant.advance(max(0.0, model(now)))
        for i, fr in enumerate(frames):
            if now < next_frame[i]:
                continue
            # keep the period on average; after a stall do not send a burst
            next_frame[i] = max(next_frame[i] + fr["period"], now)
            data = bytearray(fr["length"])
            for s in fr["sensors"]:
                r = plant.reading(s)
                raw = encode(s, r, data)
                readings[s["name"]] = from_raw(raw, s)
            msg = can.Message(arbitration_id=fr["can_id"], is_extended_id=fr["extended"],
                              is_fd=fr["fd"], bitrate_switch=fr["fd"], data=bytes(data))
            if sender.send(msg):
                sent[fr["key"]] += 1
        if tw and now >= next_truth:
            next_truth += TRUTH_EVERY
            wall = wall0 + (now - mono0)
            for n, st in plant.states.items():
                tw.writerow(["%.6f" % wall, "%.6f" % now, "state." + n, "%.9g" % st["value"]])
            for s in desc["sensors"]:
                tw.writerow(["%.6f" % wall, "%.6f" % now, "bias." + s["name"],
                             "%.9g" % plant.bias(s)])
                tw.writerow(["%.6f" % wall, "%.6f" % now, "true." + s["name"],
                             "%.9g" % plant.true_value(s)])
                if s["name"] in readings:
                    tw.writerow(["%.6f" % wall, "%.6f" % now, "reading." + s["name"],
                                 "%.9g" % readings[s["name"]]])
            truth.flush()
        wake = min(next_frame + [next_truth if tw else now + TICK, now + TICK])
        if end is not None:
            wake = min(wake, end)
        delay = wake - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    sender.close()
    if truth:
        truth.close()
    stats = {"sent": sent, "errors": sender.errors, "reopens": sender.reopens}
    if args.stats:
        with open(args.stats, "w") as f:
            json.dump(stats, f)
    print("canplant: stopped: %d frames sent, %d send errors" % (sum(sent.values()),
                                                                 sender.errors),
          file=sys.stderr, flush=True)
    return 0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--plant", help="plant description (JSON)")
    ap.add_argument("--state", action="append", default=[], help="name=...,mean=... (repeat)")
    ap.add_argument("--sensor", action="append", default=[], help="name=...,can_id=... (repeat)")
    ap.add_argument("--fd", action="store_true", help="with --sensor: CAN FD frames")
    ap.add_argument("--channel", default="vcan0")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--truth")
    ap.add_argument("--duration", type=float)
    ap.add_argument("--t0", type=float)
    ap.add_argument("--t0-from")
    ap.add_argument("--stats")
    ap.add_argument("--encode", metavar="SIGNAL_JSON",
                    help="print the bytes of one frame carrying VALUE, in hex")
    ap.add_argument("value", nargs="?", type=float)
    args = ap.parse_args(argv)
    if args.encode:
        sig = json.loads(args.encode)
        data = bytearray(frame_len([sig], sig.get("fd", False)))
        encode(sig, args.value, data)
        print(data.hex().upper())
        return 0
    if not args.plant and not args.sensor:
        ap.error("give --plant FILE or --sensor ...")
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
