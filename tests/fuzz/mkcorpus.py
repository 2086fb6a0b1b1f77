#!/usr/bin/env python3
"""mkcorpus.py [BUILD] - (re)write the seed corpora of tests/fuzz/corpus/.

Each target's folder gets small valid inputs taken from the tree (conf/,
tests/data/) and hand-made edge cases, among them every reproducer of
issue 10, named repro_<defect>_<what>.  The LCM logs need the fingerprint
of fkf.samples_t, read from the C that lcm-gen wrote into BUILD/gen/lcm
(make builds it).  Deterministic: running it twice gives the same files.
"""
import os
import re
import shutil
import struct
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
TOP = os.path.dirname(os.path.dirname(HERE))
BUILD = sys.argv[1] if len(sys.argv) > 1 else os.path.join(TOP, "build")
CORPUS = os.path.join(HERE, "corpus")


def put(target, name, data):
    d = os.path.join(CORPUS, target)
    os.makedirs(d, exist_ok=True)
    if isinstance(data, str):
        data = data.encode()
    with open(os.path.join(d, name), "wb") as f:
        f.write(data)


def copy(target, name, path, edit=None):
    with open(os.path.join(TOP, path), "rb") as f:
        data = f.read()
    put(target, name, edit(data) if edit else data)


# ---- config --------------------------------------------------------------
# The fuzz plant (fuzz.h) as a configuration; KEYS replaces one line.
PLANT = """block_period = 0.1;
states = ( { name = "level"; initial = 2.0; initial_sigma = 10.0; process_noise = 0.01; },
           { name = "temp"; initial = 50.0; initial_sigma = 100.0; process_noise = 0.05; } );
dynamics = [1.0, 0.0, 0.0, 1.0];
links = ( { name = "a"; type = "tcp"; port = 15990; } );
sensors = (
  { name = "L0"; link = "a"; address = 0; sigma = 0.01; measures = { level = 1.0; };
    reference = true; },
  { name = "L1"; link = "a"; address = 2; sigma = 0.02; measures = { level = 1.0; };
    bias = 0.5; drift = 0.001; },
  { name = "T0"; link = "a"; address = 4; sigma = 0.1; measures = { temp = 1.0; };
    reference = true; range = [0.0, 100.0]; },
  { name = "T1"; link = "a"; address = 6; sigma = 0.2; measures = { temp = 1.0; };
    bias = 5.0; gain = 0.05; }
);
"""


def plant(old=None, new=None):
    if old is None:
        return PLANT
    assert old in PLANT, old
    return PLANT.replace(old, new, 1)


def config():
    for c in ("fkfd.conf", "demo.conf", "demo-plant.conf"):
        copy("config", c, "conf/" + c)
    copy("config", "can-replay.conf", "tests/data/can/replay.conf",
         lambda d: d.replace(b"@PORT@", b"1502").replace(b'"replay.dbc"', b'"/nonexistent.dbc"'))
    put("config", "plant.conf", plant())
    put("config", "plant-window.conf", plant("block_period = 0.1;",
                                             "block_period = 0.1;\ncalibration = { window = 50; };"))
    # issue 11: common factors (an offset shared by L1 and T1's rows, a
    # product with a state and one with a sensor's quantity)
    put("config", "common.conf", plant() +
        'common = ( { name = "leg"; sensors = ["L1", "T1"]; sigma = 0.5; },\n'
        '           { name = "k"; sensors = ["L1"]; times = "temp"; sigma = 0.01; },\n'
        '           { name = "q"; sensors = ["T1"]; times = "L0"; sigma = 0.01; } );\n')
    put("config", "empty.conf", "")
    put("config", "syntax.conf", "states = ( { name = \"x\" ; ) ;\n")
    # issue 10, 11: @include "" exits inside libconfig; an absolute
    # include is never found (config_load prepends the file's folder)
    put("config", "repro_11_include_empty", '@include ""\n' + plant())
    put("config", "repro_11_include_absolute", '@include "/dev/null"\n' + plant())
    # 7: --check valid, the daemon refuses to start; 8: numerically
    # impossible models, every block fails
    put("config", "repro_7_initial_inf", plant("initial = 2.0;", "initial = 1e999;"))
    put("config", "repro_7_initial_huge", plant("initial = 2.0;", "initial = 1e300;"))
    put("config", "repro_7_initial_sigma_huge",
        plant("initial_sigma = 10.0;", "initial_sigma = 1e200;"))
    put("config", "repro_7_initial_sigma_inf",
        plant("initial_sigma = 10.0;", "initial_sigma = 1e999;"))
    put("config", "repro_7_process_noise_inf",
        plant("process_noise = 0.01;", "process_noise = 1e999;"))
    put("config", "repro_7_dynamics_inf",
        plant("dynamics = [1.0, 0.0, 0.0, 1.0];", "dynamics = [1e999, 0.0, 0.0, 1.0];"))
    put("config", "repro_7_bias_sigma_huge", plant("bias = 0.5;", "bias = 1e13;"))
    put("config", "repro_7_sensor_sigma_huge", plant("sigma = 0.02;", "sigma = 1e300;"))
    put("config", "repro_7_rtu_unit_id_0",
        plant('links = ( { name = "a"; type = "tcp"; port = 15990; } );',
              'links = ( { name = "a"; type = "rtu"; device = "/dev/null"; unit_id = 0; } );'))
    put("config", "repro_8_dynamics_1e300",
        plant("dynamics = [1.0, 0.0, 0.0, 1.0];", "dynamics = [1e300, 0.0, 0.0, 1.0];"))
    put("config", "edge_initial_sigma_1e-300",
        plant("initial_sigma = 10.0;", "initial_sigma = 1e-300;"))
    put("config", "repro_8_bias_prior_1e-300", plant("bias = 0.5;", "bias = 1e-300;"))
    # found by fuzz_config: a state whose dynamics row is zero and whose
    # process_noise is 0 has a predicted variance of exactly 0, so every
    # block fails ("covariance or information matrix not positive
    # definite"), though each value alone is accepted (defect 8's kind)
    put("config", "found_8_zero_dynamics_row_no_noise",
        plant("dynamics = [1.0, 0.0, 0.0, 1.0];", "dynamics = [0.0, 0.0, 0.0, 1.0];")
        .replace("process_noise = 0.01;", "process_noise = 0.0;"))


# ---- dbc -----------------------------------------------------------------
DBC_HEAD = 'VERSION ""\n\nBU_: PLANT\n\n'


def dbc():
    copy("dbc", "demo.dbc", "conf/demo.dbc")
    copy("dbc", "can-replay.dbc", "tests/data/can/replay.dbc")
    put("dbc", "mux.dbc", DBC_HEAD +
        "BO_ 2566846977 Ext: 8 PLANT\n"
        " SG_ Sel M : 0|4@1+ (1,0) [0|15] \"\" PLANT\n"
        " SG_ A m0 : 8|16@1- (0.01,-5) [-100|100] \"degC\" PLANT\n"
        " SG_ B m1 : 23|16@0+ (0.5,0) [0|1000] \"kPa\" PLANT\n\n"
        "BO_ 100 FD: 64 PLANT\n"
        " SG_ Wide : 448|64@1+ (1,0) [0|0] \"\" PLANT\n"
        "CM_ SG_ 100 Wide \"a comment\";\n")
    put("dbc", "empty.dbc", "")
    # issue 10, 11: NaN/inf factors and offsets; signals past the message
    put("dbc", "repro_11_factor_nan", DBC_HEAD +
        "BO_ 291 M: 8 PLANT\n SG_ S : 0|16@1+ (nan,0) [0|0] \"m\" PLANT\n")
    put("dbc", "repro_11_factor_inf", DBC_HEAD +
        "BO_ 291 M: 8 PLANT\n SG_ S : 0|16@1+ (inf,0) [0|0] \"m\" PLANT\n")
    put("dbc", "repro_11_offset_nan", DBC_HEAD +
        "BO_ 291 M: 8 PLANT\n SG_ S : 0|16@1+ (1,nan) [0|0] \"m\" PLANT\n")
    put("dbc", "repro_11_signal_past_message", DBC_HEAD +
        "BO_ 291 M: 8 PLANT\n SG_ S : 56|16@1+ (1,0) [0|0] \"m\" PLANT\n")
    put("dbc", "repro_11_motorola_past_message", DBC_HEAD +
        "BO_ 291 M: 2 PLANT\n SG_ S : 7|24@0+ (1,0) [0|0] \"m\" PLANT\n")
    put("dbc", "repro_11_unit_escapes", DBC_HEAD +
        "BO_ 291 M: 8 PLANT\n SG_ S : 0|16@1+ (1,0) [0|0] \"\x1b[31m\" PLANT\n")


# ---- can_decode: layout (fuzz_can_decode.c) + frame -----------------------
def layout(start, length, motorola=False, signed=False, factor=1.0, offset=0.0, mux=0):
    return (struct.pack("<HBB", start, length, int(motorola) | int(signed) << 1) +
            struct.pack("=dd", factor, offset) + struct.pack("=Q", mux))


def can_decode():
    frame = bytes([0xCA, 0x07, 0xF8, 0xC9, 0x7A, 0x17, 0x00, 0x00])
    put("can_decode", "intel16", layout(0, 16, factor=0.001) + frame)
    put("can_decode", "motorola16_signed", layout(23, 16, True, True, 0.001) + frame)
    put("can_decode", "intel64", layout(0, 64) + frame)
    put("can_decode", "motorola64", layout(7, 64, True) + frame)
    put("can_decode", "mux4", layout(0, 4, mux=0xA) + frame)
    put("can_decode", "fd_last_bit", layout(511, 1) + bytes(range(64)))
    put("can_decode", "past_frame", layout(60, 8) + frame)
    put("can_decode", "length0", layout(0, 0) + frame)
    put("can_decode", "length65", layout(0, 65) + frame)
    put("can_decode", "start512", layout(512, 1) + bytes(64))
    put("can_decode", "empty_frame", layout(0, 8))
    put("can_decode", "long_frame", layout(500, 12, True) + bytes(range(80)))


# ---- csv: samples of the fuzz plant (L0, L1, T0, T1) ----------------------
def csv():
    rows = ["time,sensor,value"]
    for k in range(20):
        t = k * 0.05
        rows += ["%.9f,L0,%.4f" % (t + 0.001, 2 + 0.01 * k), "%.9f,T0,%.3f" % (t + 0.002, 50.5),
                 "%.9f,L1,%.4f" % (t + 0.003, 2.5 + 0.01 * k), "%.9f,T1,%.3f" % (t + 0.004, 55.1)]
    put("csv", "samples.csv", "\n".join(rows) + "\n")
    put("csv", "crlf.csv", "time,sensor,value\r\n0.5,L0,2.0\r\n\r\n1.25,T1,nan\r\n")
    put("csv", "late.csv", "time,sensor,value\n1.0,L0,2\n0.2,L0,2\n-0.5,T0,1e5\n")
    put("csv", "header_only.csv", "time,sensor,value\n")
    put("csv", "bad_header.csv", "t,s,v\n0,L0,1\n")
    put("csv", "unknown_sensor.csv", "time,sensor,value\n0.1,X9,1\n")
    # issue 10, 3: a 9e9 s time jump (every empty block written); a time
    # of INT64_MAX ns never ends; 9999999999 s (signed overflow, UBSan)
    put("csv", "repro_3_time_jump_9e9", "time,sensor,value\n0.05,L0,2.0\n9000000000.05,L0,2.0\n")
    put("csv", "repro_3_t_ns_int64_max", "time,sensor,value\n0.05,L0,2.0\n9223372036.854775807,L0,2.0\n")
    put("csv", "repro_3_time_9999999999", "time,sensor,value\n9999999999,L0,2.0\n")
    # 11: a 511-character last line refused as too long; a NUL misreported;
    # "." read as time 0
    line = "0.1,L0,2."
    line += "0" * (511 - len(line))
    put("csv", "repro_11_last_line_511", "time,sensor,value\n" + line)
    put("csv", "repro_11_nul", b"time,sensor,value\n0.1,L0,2.0\n0.2,L\x000,2.0\n")
    put("csv", "repro_11_dot_time", "time,sensor,value\n.,L0,2.0\n")


# ---- lcmlog ----------------------------------------------------------------
def fingerprint():
    path = os.path.join(BUILD, "gen", "lcm", "fkf_samples_t.c")
    with open(path) as f:
        m = re.search(r"\(uint64_t\)0x([0-9a-fA-F]+)LL", f.read())
    h = int(m.group(1), 16)  # fields of primitive types add nothing
    return ((h << 1) | (h >> 63)) & (2**64 - 1)


def samples_t(block, samples, fp):
    d = struct.pack(">QqqI", fp, 1700000000000000 + block, block, len(samples) & 0xFFFFFFFF)
    d += b"".join(struct.pack(">q", t) for t, _, _ in samples)
    for _, name, _ in samples:
        b = name.encode() + b"\0"
        d += struct.pack(">i", len(b)) + b
    d += b"".join(struct.pack(">d", v) for _, _, v in samples)
    return d


def event(num, channel, data, datalen=None):
    ch = channel.encode()
    return (struct.pack(">IqqII", 0xEDA1DA01, num, 1700000000000000 + num, len(ch),
                        len(data) if datalen is None else datalen) + ch + data)


def lcmlog():
    fp = fingerprint()
    T = 100000000
    good = b""
    for k in range(6):
        s = [(k * T + 10000000, "L0", 2.0 + 0.01 * k), (k * T + 20000000, "T0", 50.0),
             (k * T + 30000000, "L1", 2.5), (k * T + 40000000, "T1", 55.0)]
        good += event(2 * k, "FKF_SAMPLES", samples_t(k, s, fp))
        good += event(2 * k + 1, "FKF_ESTIMATE", b"\0" * 16)
    put("lcmlog", "samples.log", good)
    put("lcmlog", "truncated.log", good[:-7])
    put("lcmlog", "gap.log", event(0, "FKF_SAMPLES", samples_t(0, [(1000, "L0", 1.0)], fp)) +
        event(1, "FKF_SAMPLES", samples_t(5, [(5 * T + 1000, "T1", 1.0)], fp)))
    put("lcmlog", "empty_samples.log", event(0, "FKF_SAMPLES", samples_t(0, [], fp)))
    put("lcmlog", "foreign.log", event(0, "FKF_SAMPLES", b"\x01" * 40))
    put("lcmlog", "unknown_sensor.log", event(0, "FKF_SAMPLES", samples_t(0, [(1, "ZZ", 0.0)], fp)))
    # issue 10, 2: an event with data length 0x7fffffff
    put("lcmlog", "repro_2_datalen_7fffffff",
        event(0, "FKF_SAMPLES", samples_t(0, [(1000, "L0", 1.0)], fp), 0x7FFFFFFF))
    put("lcmlog", "repro_2_channel_len_huge",
        struct.pack(">IqqII", 0xEDA1DA01, 0, 0, 0x7FFFFFFF, 8) + b"FKF")
    # 3: one flipped byte: a sample at t_ns 2^56 (every empty block written
    # up to it), and a block_index jump; t_ns = INT64_MAX
    put("lcmlog", "repro_3_t_ns_flipped",
        event(0, "FKF_SAMPLES", samples_t(0, [(1000, "L0", 1.0)], fp)) +
        event(1, "FKF_SAMPLES", samples_t(1, [(T + 1000 + (1 << 56), "L0", 1.0)], fp)))
    put("lcmlog", "repro_3_block_index_flipped",
        event(0, "FKF_SAMPLES", samples_t(0, [(1000, "L0", 1.0)], fp)) +
        event(1, "FKF_SAMPLES", samples_t(1 << 40, [(T + 1000, "L0", 1.0)], fp)))
    put("lcmlog", "repro_3_t_ns_int64_max",
        event(0, "FKF_SAMPLES", samples_t(0, [(2**63 - 1, "L0", 1.0)], fp)))


# ---- mbserver: byte 0 picks the server (even: block published), then a
# client's byte stream --------------------------------------------------------
def mbap(tid, unit, pdu, proto=0, length=None):
    return struct.pack(">HHHB", tid, proto, len(pdu) + 1 if length is None else length, unit) + pdu


def read(fc, addr, qty):
    return struct.pack(">BHH", fc, addr, qty)


def mbserver():
    put("mbserver", "read_header", b"\0" + mbap(1, 1, read(4, 0, 16)))
    put("mbserver", "read_holding", b"\0" + mbap(2, 1, read(3, 16, 8)))
    put("mbserver", "read_busy", b"\1" + mbap(3, 1, read(4, 0, 2)))
    put("mbserver", "pipelined", b"\0" + mbap(1, 1, read(4, 0, 125)) + mbap(2, 1, read(3, 100, 20))
        + mbap(3, 1, read(4, 0, 1))[:9])
    put("mbserver", "exceptions", b"\0" + mbap(1, 1, read(4, 0, 0)) + mbap(2, 1, read(4, 0, 126))
        + mbap(3, 1, read(4, 65535, 2)) + mbap(4, 1, b"\x06\x00\x01\x00\x02")
        + mbap(5, 1, b"\x04\x00\x00") + mbap(6, 1, b"\x2b\x0e\x01\x00"))
    put("mbserver", "wrong_unit", b"\0" + mbap(1, 7, read(4, 0, 2)) + mbap(2, 1, read(4, 0, 2)))
    put("mbserver", "bad_protocol", b"\0" + mbap(1, 1, read(4, 0, 2), proto=1) + mbap(2, 1, read(4, 0, 2)))
    put("mbserver", "bad_length", b"\0" + mbap(1, 1, read(4, 0, 2), length=255))
    put("mbserver", "max_adu", b"\0" + mbap(1, 1, b"\x10" + bytes(252)))
    put("mbserver", "empty", b"\0")


def main():
    if os.path.isdir(CORPUS):
        shutil.rmtree(CORPUS)
    for f in (config, dbc, can_decode, csv, lcmlog, mbserver):
        f()


if __name__ == "__main__":
    main()
