"""fkfd's Modbus TCP server (src/outputs/modbus_server/mbserver.c) against an independent client
(pymodbus 3.8.6, plus raw sockets for what pymodbus will not send), through
build/plain/tests/harness/mbserver_harness on 127.0.0.1 only.

The harness publishes synthetic blocks: in block B the float32 at address
a is float32(B + a/1000), header and trailer hold B, and the uint16 fields
are functions of B (see the harness), so every register of a reply can be
checked against the one block it must come from."""

import csv
import io
import os
import random
import socket
import statistics
import struct
import threading
import time

import numpy as np
import pytest
from pymodbus.client import ModbusTcpClient
from pymodbus.client.mixin import ModbusClientMixin
from pymodbus.exceptions import ConnectionException, ModbusIOException

HOST = "127.0.0.1"
UNIT = 1
WALL0 = 1700000000


# --- helpers ---------------------------------------------------------------

def client(port, timeout=1.0):
    c = ModbusTcpClient(HOST, port=port, timeout=timeout, retries=0)
    assert c.connect(), "cannot connect to %s:%d" % (HOST, port)
    return c


def read(c, fc, addr, count, unit=UNIT):
    f = c.read_holding_registers if fc == 3 else c.read_input_registers
    rr = f(addr, count=count, slave=unit)
    assert not rr.isError(), "FC %d at %d x %d: %r" % (fc, addr, count, rr)
    assert len(rr.registers) == count
    return rr.registers


def exception_of(rr):
    assert rr.isError(), "expected an exception, got %r" % (rr,)
    return rr.exception_code


def raw(port, timeout=2.0):
    s = socket.create_connection((HOST, port), timeout=timeout)
    s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return s


def adu(tid, unit, pdu, proto=0, length=None):
    if length is None:
        length = len(pdu) + 1
    return struct.pack(">HHHB", tid, proto, length, unit) + pdu


def read_pdu(fc, addr, qty):
    return struct.pack(">BHH", fc, addr, qty)


def recv_exact(s, n):
    data = b""
    while len(data) < n:
        chunk = s.recv(n - len(data))
        if not chunk:
            raise ConnectionError("closed after %d of %d bytes" % (len(data), n))
        data += chunk
    return data


def recv_adu(s):
    """(transaction id, unit, pdu) of the next reply."""
    tid, proto, length, unit = struct.unpack(">HHHB", recv_exact(s, 7))
    assert proto == 0 and 2 <= length <= 254
    return tid, unit, recv_exact(s, length - 1)


def raw_request(port, pdu, unit=UNIT):
    with raw(port) as s:
        s.sendall(adu(0x4242, unit, pdu))
        tid, u, rsp = recv_adu(s)
        assert tid == 0x4242 and u == unit
        return rsp


def closed_within(s, timeout):
    """True if the server closes s within timeout seconds (no data)."""
    deadline = time.monotonic() + timeout
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return False
        s.settimeout(left)
        try:
            data = s.recv(4096)
        except socket.timeout:
            return False
        except (ConnectionResetError, BrokenPipeError):
            return True
        if not data:
            return True


def swap(x):
    return ((x & 0xFF) << 8) | (x >> 8)


def u32(regs, i, order):
    a, b = regs[i], regs[i + 1]
    hi, lo = {"ABCD": (a, b), "CDAB": (b, a),
              "BADC": (swap(a), swap(b)), "DCBA": (swap(b), swap(a))}[order]
    return (hi << 16) | lo


def f32(regs, i, order):
    return struct.unpack(">f", struct.pack(">I", u32(regs, i, order)))[0]


def want_float(block, address):
    return float(np.float32(block + address / 1000.0))


def parse_map(text):
    """CSV -> list of entries (dicts), after checking its shape."""
    lines = text.splitlines()
    assert lines[0] == "address,registers,type,name,unit,description"
    rows = list(csv.reader(io.StringIO(text)))
    assert rows[0] == ["address", "registers", "type", "name", "unit", "description"]
    entries = []
    for r in rows[1:]:
        assert len(r) == 6, r
        e = {"address": int(r[0]), "registers": int(r[1]), "type": r[2],
             "name": r[3], "unit": r[4], "description": r[5]}
        assert e["type"] in ("uint16", "uint32", "float32")
        assert e["registers"] == (1 if e["type"] == "uint16" else 2)
        assert e["description"]
        entries.append(e)
    assert len(entries) == len(lines) - 1
    return entries


# mbserver_harness.c fill_block: link "plant"'s counters are b times these
LINK_FACTORS = {"requests": 23, "responses": 29, "timeouts": 31, "exceptions": 37,
                "bad_data": 41, "reconnects": 43, "samples": 47, "dropped": 53, "skipped": 59,
                "exchanges": 61, "exchange_mean_us": 67, "exchange_max_us": 71}


class Block:
    """What block B puts in every register (the harness's fill_block)."""

    def __init__(self, entries, order):
        self.entries = entries
        self.order = order
        self.sensors = []
        for e in entries:
            if e["name"].startswith("sensor."):
                s = e["name"].split(".")[1]
                if s not in self.sensors:
                    self.sensors.append(s)
        self.n_states = sum(1 for e in entries
                            if e["name"].startswith("state.") and e["name"].endswith(".sd"))
        self.n_links = sum(1 for e in entries
                           if e["name"].startswith("link.") and e["name"].endswith(".connected"))

    def expected(self, e, b):
        name = e["name"]
        if e["type"] == "float32":
            return want_float(b, e["address"])
        k = len(self.sensors)
        if name.startswith("server."):
            return None  # the server's live counters: not the block's
        fixed = {"magic": 0x464B, "version": 4, "block": b % 2**32,
                 "trailer.block": b % 2**32, "time.s": WALL0 + b, "time.ms": 250,
                 "status": b % 4, "n_states": self.n_states, "n_sensors": k,
                 "rows.used": (3 * b) % 65536, "rows.rejected": (5 * b) % 65536,
                 "rows.skipped": (7 * b) % 65536, "blocks.failed": (11 * b) % 2**32,
                 "error": b % 12, "n_links": self.n_links, "samples.late": (13 * b) % 2**32,
                 "samples.dropped": (17 * b) % 2**32, "samples.overflow": (19 * b) % 2**32,
                 "clock.steps": b % 5}
        if name.startswith("link."):   # the harness's links (fill_block)
            field = name.split(".")[-1]
            if field == "connected":
                return b % 2
            return (LINK_FACTORS[field] * b) % 2**32
        if name in fixed:
            return fixed[name]
        if name == "flags":
            st = [(b + j) % 64 for j in range(k)]
            return ((1 if any(s & 1 for s in st) else 0) | (2 if any(s & 4 for s in st) else 0)
                    | (4 if any(s & 8 for s in st) else 0)
                    | (16 if any(s & 32 for s in st) else 0))  # map v4: substituted
        j = self.sensors.index(name.split(".")[1])
        if name.endswith(".status"):
            return (b + j) % 64
        if name.endswith(".rows"):
            return (b + j) % 65536
        raise AssertionError("unexpected entry " + name)

    def value(self, e, regs, start):
        i = e["address"] - start
        if e["type"] == "uint16":
            return regs[i]
        if e["type"] == "uint32":
            return u32(regs, i, self.order)
        return f32(regs, i, self.order)

    def check(self, start, regs):
        """The block every register of this reply belongs to; raises if
        they do not all belong to one."""
        inside = [e for e in self.entries
                  if e["address"] >= start
                  and e["address"] + e["registers"] <= start + len(regs)]
        b = None
        for e in inside:
            if e["name"] in ("block", "trailer.block"):
                b = self.value(e, regs, start)
                break
        if b is None:
            e = next(e for e in inside if e["type"] == "float32")
            b = round(self.value(e, regs, start) - e["address"] / 1000.0)
        bad = [(e["name"], self.value(e, regs, start), self.expected(e, b))
               for e in inside if self.expected(e, b) is not None
               and self.value(e, regs, start) != self.expected(e, b)]
        assert not bad, "read at %d x %d, block %d: %s" % (start, len(regs), b, bad[:5])
        return b


def read_map(c, fc, n_regs, unit=UNIT):
    regs = []
    for a in range(0, n_regs, 125):
        regs += read(c, fc, a, min(125, n_regs - a), unit=unit)
    return regs


# --- reads -----------------------------------------------------------------

def test_fc3_and_fc4_read_the_same_registers(mbserver):
    h = mbserver("-P", "60000", "-n", "3", "-k", "8")  # block 1, then none for a minute
    c = client(h.port)
    try:
        m3 = read_map(c, 3, h.regs)
        m4 = read_map(c, 4, h.regs)
        assert m3 == m4
        assert m3[0] == 0x464B and m3[1] == 4
        for a, n in ((0, 1), (5, 17), (h.regs - 1, 1), (h.regs - 125, 125)):
            assert read(c, 3, a, n) == read(c, 4, a, n) == m3[a:a + n]
    finally:
        c.close()


@pytest.mark.parametrize("order", ["ABCD", "CDAB", "BADC", "DCBA"])
def test_csv_map_agrees_with_what_is_served(mbserver, harness_csv, order):
    args = ["-n", "3", "-k", "5", "-w", order]
    entries = parse_map(harness_csv(*args))
    h = mbserver("-P", "60000", *args)
    # the CSV covers the served map exactly, without gaps
    nxt = 0
    for e in entries:
        assert e["address"] == nxt, e
        nxt += e["registers"]
    assert nxt == h.regs == 43 + 3 * 4 + 5 * 26 + 6 * 2 + 25 + 2
    names = [e["name"] for e in entries]
    assert names[:3] == ["magic", "version", "block"]
    assert names[-1] == "trailer.block"
    assert "state.x0.sd" in names and "sensor.S101.corrected" in names
    assert "cov.x0.x2" in names and "cov.x2.x0" not in names
    by_name = {e["name"]: e for e in entries}
    assert by_name["sensor.S101.drift"]["unit"] == "m/s"
    assert by_name["sensor.S101.gain"]["unit"] == "1"
    assert by_name["state.x1.sd"]["unit"] == by_name["state.x1"]["unit"] == "m3/h"
    # map v4: a sensor's block ends with reconciled and its sd, in its unit
    rows = by_name["sensor.S101.rows"]["address"]
    assert by_name["sensor.S101.reconciled"]["address"] == rows + 1
    assert by_name["sensor.S101.reconciled.sd"]["address"] == rows + 3
    assert by_name["sensor.S101.reconciled"]["type"] == "float32"
    assert by_name["sensor.S101.reconciled.sd"]["unit"] == by_name["sensor.S101.corrected"]["unit"]

    c = client(h.port)
    try:
        regs = read_map(c, 4, h.regs)
    finally:
        c.close()
    blk = Block(entries, order)
    assert blk.check(0, regs) == 1  # every entry of the CSV, decoded by type
    assert regs[0] == 0x464B and regs[1] == 4
    # the new fields decoded by pymodbus's own float32 decoder as well
    for field in ("reconciled", "reconciled.sd"):
        a = by_name["sensor.S101." + field]["address"]
        words = regs[a:a + 2]
        if order in ("BADC", "DCBA"):
            words = [((w & 0xFF) << 8) | (w >> 8) for w in words]
        got = ModbusClientMixin.convert_from_registers(
            words, ModbusClientMixin.DATATYPE.FLOAT32,
            word_order="little" if order in ("CDAB", "DCBA") else "big")
        assert got == want_float(1, a), (field, got)
    assert blk.n_states == 3 and len(blk.sensors) == 5


def test_map_of_a_configuration_file(mbserver, harness_csv):
    """The plant, unit id and word order of conf/demo.conf (src/engine/config.c)."""
    conf = "conf/demo.conf"
    assert os.path.exists(conf), conf + " is missing"
    entries = parse_map(harness_csv(conf))
    h = mbserver("-P", "60000", conf)
    assert entries[-1]["address"] + entries[-1]["registers"] == h.regs
    c = client(h.port)
    try:
        regs = read_map(c, 3, h.regs, unit=h.unit)
    finally:
        c.close()
    assert Block(entries, h.order).check(0, regs) == 1


def test_illegal_address_is_exception_2(mbserver):
    h = mbserver("-P", "50")
    c = client(h.port)
    try:
        assert read(c, 4, h.regs - 1, 1)
        for fc in (3, 4):
            f = c.read_holding_registers if fc == 3 else c.read_input_registers
            assert exception_of(f(h.regs, count=1, slave=UNIT)) == 2
            assert exception_of(f(h.regs - 1, count=2, slave=UNIT)) == 2
            assert exception_of(f(h.regs - 100, count=125, slave=UNIT)) == 2
            assert exception_of(f(65535, count=1, slave=UNIT)) == 2
        assert read(c, 3, 0, 4)[0] == 0x464B  # the connection is still good
    finally:
        c.close()
    assert h.stop()["exc_address"] == 8


def test_quantity_outside_1_to_125_is_exception_3(mbserver):
    h = mbserver("-P", "50", "-n", "3", "-k", "8")
    for fc in (3, 4):
        # pymodbus refuses to send these: raw frames
        assert raw_request(h.port, read_pdu(fc, 0, 126)) == bytes([fc | 0x80, 3])
        assert raw_request(h.port, read_pdu(fc, 0, 0)) == bytes([fc | 0x80, 3])
        assert raw_request(h.port, read_pdu(fc, 0, 0xFFFF)) == bytes([fc | 0x80, 3])
        # a read PDU of the wrong length
        assert raw_request(h.port, read_pdu(fc, 0, 1) + b"\0") == bytes([fc | 0x80, 3])
        rsp = raw_request(h.port, read_pdu(fc, 0, 125))
        assert rsp[:2] == bytes([fc, 250]) and len(rsp) == 252


def test_writes_and_other_functions_are_exception_1(mbserver):
    h = mbserver("-P", "50")
    c = client(h.port)
    try:
        assert exception_of(c.write_register(0, 5, slave=UNIT)) == 1
        assert exception_of(c.write_registers(0, [5, 6], slave=UNIT)) == 1
        assert exception_of(c.write_coil(0, True, slave=UNIT)) == 1
        assert exception_of(c.read_coils(0, count=1, slave=UNIT)) == 1
        assert read(c, 4, 0, 2) == [0x464B, 4]
    finally:
        c.close()
    for pdu in (struct.pack(">BHHB", 15, 0, 1, 1) + b"\1",     # write coils
                struct.pack(">BHHH", 22, 0, 0xFFFF, 0),        # mask write
                struct.pack(">BHHHHBH", 23, 0, 1, 0, 1, 2, 7),  # read/write
                bytes([2, 0, 0, 0, 1]), bytes([43, 14, 1, 0]), bytes([0x7F])):
        assert raw_request(h.port, pdu) == bytes([pdu[0] | 0x80, 1]), pdu
    assert h.stop()["exc_function"] == 10


def test_wrong_unit_id_gets_no_reply(mbserver):
    h = mbserver("-P", "50", "-u", "17")
    c = client(h.port, timeout=0.3)
    try:
        t0 = time.monotonic()
        with pytest.raises(ModbusIOException):
            c.read_input_registers(0, count=2, slave=1)
        assert time.monotonic() - t0 >= 0.25
        assert read(c, 4, 0, 2, unit=17) == [0x464B, 4]
    finally:
        c.close()
    with raw(h.port) as s:
        # broadcast 0, the TCP "no unit" 255, a neighbour: silence, and the
        # connection stays usable
        for unit in (0, 255, 16):
            s.sendall(adu(7, unit, read_pdu(4, 0, 1)))
        s.settimeout(0.3)
        with pytest.raises(socket.timeout):
            s.recv(1)
        s.settimeout(2)
        s.sendall(adu(8, 17, read_pdu(4, 0, 1)))
        assert recv_adu(s) == (8, 17, bytes([4, 2, 0x46, 0x4B]))
    cnt = h.stop()
    assert cnt["wrong_unit"] == 4 and cnt["bad_frames"] == 0


def test_busy_before_the_first_block(mbserver):
    h = mbserver("-D", "60000")
    c = client(h.port)
    try:
        assert exception_of(c.read_input_registers(0, count=16, slave=UNIT)) == 6
        assert exception_of(c.read_holding_registers(0, count=1, slave=UNIT)) == 6
        # a bad request still gets its own exception, not busy
        assert exception_of(c.read_input_registers(h.regs, count=1, slave=UNIT)) == 2
        assert exception_of(c.write_register(0, 1, slave=UNIT)) == 1
    finally:
        c.close()
    assert h.stop()["exc_busy"] == 2


def test_pipelined_requests_in_one_segment(mbserver):
    h = mbserver("-P", "60000")
    with raw(h.port) as s:
        s.sendall(adu(1, UNIT, read_pdu(4, 0, 1)) + adu(2, UNIT, read_pdu(3, 1, 1))
                  + adu(3, UNIT, bytes([6, 0, 0, 0, 1])))
        assert recv_adu(s) == (1, UNIT, bytes([4, 2, 0x46, 0x4B]))
        assert recv_adu(s) == (2, UNIT, bytes([3, 2, 0, 4]))
        assert recv_adu(s) == (3, UNIT, bytes([0x86, 1]))


# --- connections -----------------------------------------------------------

def test_16_clients_served_and_a_17th_makes_room(mbserver):
    h = mbserver("-P", "5", "-c", "16")
    clients = [client(h.port) for _ in range(16)]
    try:
        for c in clients:  # each one accepted by the server, not only the kernel
            assert read(c, 4, 0, 1) == [0x464B]
        errors = []
        start = threading.Barrier(16)

        def work(c):
            try:
                start.wait(timeout=5)
                for _ in range(20):
                    assert read(c, 4, 0, 16)[0] == 0x464B
            except Exception as e:  # noqa: BLE001 - reported below
                errors.append(repr(e))

        threads = [threading.Thread(target=work, args=(c,)) for c in clients]
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=10)
        assert not any(t.is_alive() for t in threads)
        assert not errors, errors[:3]

        # all but the first ask again: the first is the longest idle
        for c in clients[1:]:
            assert read(c, 3, 0, 1) == [0x464B]
        with raw(h.port) as s17:  # served: the first one makes room
            s17.sendall(adu(9, UNIT, read_pdu(4, 0, 1)))
            assert recv_adu(s17) == (9, UNIT, bytes([4, 2, 0x46, 0x4B]))
            with pytest.raises((ConnectionException, ModbusIOException)):
                clients[0].read_input_registers(0, count=1, slave=UNIT)
            for c in clients[1:]:
                assert read(c, 3, 0, 1) == [0x464B]
    finally:
        for c in clients:
            c.close()
    cnt = h.stop()
    assert cnt["clients_refused"] == 0 and cnt["clients_evicted"] == 1, cnt
    assert cnt["clients_accepted"] == 17, cnt


HEADER = ["server.clients", "server.accepted", "server.refused", "server.timed_out",
          "server.evicted", "server.bad_frames", "server.wrong_unit", "server.exceptions"]


def header_counters(c, entries, order="ABCD", unit=UNIT):
    """The server's counters from the map's header, by the CSV's names."""
    regs = read(c, 4, 0, 43, unit=unit)
    blk = Block(entries, order)
    by_name = {e["name"]: e for e in entries}
    return {n.split(".", 1)[1]: blk.value(by_name[n], regs, 0) for n in HEADER}


def test_idle_and_slow_pollers_never_lock_a_new_client_out(mbserver, harness_csv):
    """Issue 10.5: every slot held by clients idle within idle_timeout
    (60 s), some of them asking every 2 s: a new client is always served,
    the longest idle is closed for it, and the header counts it."""
    entries = parse_map(harness_csv())
    h = mbserver("-P", "50", "-c", "16", "-t", "60")
    idle = []
    for i in range(12):
        s = raw(h.port)
        if i % 2:  # one request, long ago
            s.sendall(adu(i, UNIT, read_pdu(4, 0, 1)))
            recv_adu(s)
        idle.append(s)
    stop = threading.Event()
    errors = []
    pollers = [client(h.port) for _ in range(4)]

    def poll(c):
        try:
            while not stop.is_set():
                assert read(c, 4, 0, 1) == [0x464B]
                stop.wait(2.0)
        except Exception as e:  # noqa: BLE001 - reported below
            errors.append(repr(e))

    threads = [threading.Thread(target=poll, args=(c,)) for c in pollers]
    for t in threads:
        t.start()
    new = []
    try:
        deadline = time.monotonic() + 10
        while header_counters(pollers[0], entries)["clients"] != 16:
            assert time.monotonic() < deadline, "16 clients never connected"
            time.sleep(0.05)
        time.sleep(2.5)  # every poller has asked again since
        for i in range(3):
            c = ModbusTcpClient(HOST, port=h.port, timeout=2.0, retries=0)
            new.append(c)
            assert c.connect()
            cnt = header_counters(c, entries)  # served, not locked out
            assert cnt["evicted"] == i + 1 and cnt["refused"] == 0, (i, cnt)
            assert cnt["clients"] == 16 and cnt["accepted"] == 16 + i + 1, (i, cnt)
        closed = [s for s in idle if closed_within(s, 0.5)]
        assert len(closed) == 3, "%d idle clients closed, expected 3" % len(closed)
    finally:
        stop.set()
        for t in threads:
            t.join(timeout=5)
        for c in pollers + new:
            c.close()
        for s in idle:
            s.close()
    assert not errors, errors[:3]  # the pollers kept their slots
    cnt = h.stop()
    assert cnt["clients_evicted"] == 3 and cnt["clients_refused"] == 0, cnt


def test_header_counters_in_a_scripted_sequence(mbserver, harness_csv):
    """The server's counters in the header are exact: n bad frames give
    bad_frames n, and so on for every counter."""
    entries = parse_map(harness_csv())
    h = mbserver("-P", "50", "-c", "3", "-t", "3")
    c = client(h.port)
    try:
        assert header_counters(c, entries) == {
            "clients": 1, "accepted": 1, "refused": 0, "timed_out": 0, "evicted": 0,
            "bad_frames": 0, "wrong_unit": 0, "exceptions": 0}
        for frame in (adu(1, UNIT, read_pdu(4, 0, 1), proto=1), adu(1, UNIT, b"", length=0),
                      adu(1, UNIT, b"", length=0xFFFF)):  # 3 bad frames
            with raw(h.port) as s:
                s.sendall(frame)
                assert closed_within(s, 2.0)
        with raw(h.port) as s:  # 2 requests for another unit id, then one for ours
            s.sendall(adu(1, 9, read_pdu(4, 0, 1)) + adu(2, 0, read_pdu(4, 0, 1))
                      + adu(3, UNIT, read_pdu(4, 0, 1)))
            assert recv_adu(s)[0] == 3
        for _ in range(4):  # 4 exceptions: writes
            assert exception_of(c.write_register(0, 5, slave=UNIT)) == 1
        assert exception_of(c.read_input_registers(h.regs, count=1, slave=UNIT)) == 2

        def settled(want_clients):
            deadline = time.monotonic() + 5
            while True:
                cnt = header_counters(c, entries)
                if cnt["clients"] == want_clients or time.monotonic() > deadline:
                    return cnt
                time.sleep(0.05)

        assert settled(1) == {"clients": 1, "accepted": 5, "refused": 0, "timed_out": 0,
                              "evicted": 0, "bad_frames": 3, "wrong_unit": 2,
                              "exceptions": 5}
        # one silent client, closed after idle_timeout (3 s); c keeps asking
        silent = raw(h.port)
        try:
            deadline = time.monotonic() + 10
            while not closed_within(silent, 0.3):
                assert time.monotonic() < deadline, "the silent client was never closed"
                assert read(c, 4, 0, 1) == [0x464B]
        finally:
            silent.close()
        # 3 slots: c2 and c3 fill them, c asks, c4 makes room (c2 goes)
        c2, c3 = client(h.port), client(h.port)
        try:
            assert read(c2, 4, 0, 1) == [0x464B] and read(c3, 4, 0, 1) == [0x464B]
            assert read(c, 4, 0, 1) == [0x464B]
            c4 = client(h.port)
            try:
                got = header_counters(c4, entries)
            finally:
                c4.close()
            with pytest.raises((ConnectionException, ModbusIOException)):
                c2.read_input_registers(0, count=1, slave=UNIT)
        finally:
            c2.close()
            c3.close()
        assert got == {"clients": 3, "accepted": 9, "refused": 0, "timed_out": 1,
                       "evicted": 1, "bad_frames": 3, "wrong_unit": 2, "exceptions": 5}
    finally:
        c.close()
    cnt = h.stop()
    assert (cnt["bad_frames"], cnt["wrong_unit"], cnt["clients_timed_out"],
            cnt["clients_evicted"], cnt["clients_accepted"]) == (3, 2, 1, 1, 9), cnt


def test_slow_client_does_not_delay_the_others(mbserver):
    h = mbserver("-P", "5", "-t", "5")
    results = []

    def slow(tid):
        try:
            with raw(h.port, timeout=5) as s:
                for byte in adu(tid, UNIT, read_pdu(4, 0, 16)):
                    s.sendall(bytes([byte]))
                    time.sleep(0.1)
                got = recv_adu(s)
                results.append(got[0] == tid and got[2][:4] == bytes([4, 32, 0x46, 0x4B]))
        except Exception as e:  # noqa: BLE001 - reported below
            results.append(repr(e))

    slows = [threading.Thread(target=slow, args=(100 + i,)) for i in range(3)]
    for t in slows:
        t.start()
    c = client(h.port)
    latencies = []
    try:
        t_end = time.monotonic() + 3
        while any(t.is_alive() for t in slows) and time.monotonic() < t_end:
            t0 = time.monotonic()
            assert read(c, 4, 0, 64)[0] == 0x464B
            latencies.append(time.monotonic() - t0)
            time.sleep(0.005)
    finally:
        c.close()
        for t in slows:
            t.join(timeout=5)
    assert results == [True, True, True]
    assert len(latencies) > 50
    # a server waiting on the slow clients' next byte would take ~100 ms
    assert statistics.median(latencies) < 0.02, statistics.median(latencies)
    assert max(latencies) < 0.5, max(latencies)


def test_garbage_drops_the_client_not_the_server(mbserver):
    seed = random.randrange(2**32)
    rng = random.Random(seed)
    h = mbserver("-P", "5")
    good = client(h.port)
    try:
        bad_headers = [adu(1, UNIT, read_pdu(4, 0, 1), proto=1),
                       adu(1, UNIT, read_pdu(4, 0, 1), proto=0xFFFF),
                       adu(1, UNIT, b"", length=0),
                       adu(1, UNIT, b"", length=1),
                       adu(1, UNIT, bytes(254), length=255),
                       adu(1, UNIT, b"", length=0xFFFF)]
        for _ in range(6):  # random bytes with a protocol id that is not 0
            junk = bytearray(rng.randbytes(rng.randrange(7, 300)))
            junk[2] |= 0x01
            bad_headers.append(bytes(junk))
        for frame in bad_headers:
            with raw(h.port) as s:
                s.sendall(frame)
                assert closed_within(s, 2.0), "seed %d: not dropped: %r" % (seed, frame[:8])
            assert read(good, 4, 0, 2) == [0x464B, 4]

        # anything at all: the server answers, stays silent or drops; it
        # keeps serving the others
        for _ in range(40):
            with raw(h.port) as s:
                try:
                    s.sendall(rng.randbytes(rng.randrange(1, 400)))
                    closed_within(s, 0.03)
                except OSError:
                    pass
        assert read(good, 3, 0, 2) == [0x464B, 4], "seed %d" % seed
    finally:
        good.close()
    assert h.stop()["bad_frames"] >= len(bad_headers), "seed %d" % seed


def test_idle_client_is_closed_after_idle_timeout(mbserver):
    h = mbserver("-P", "5", "-t", "1")
    active_errors = []

    def active():  # a client asking every 0.25 s is never idle
        try:
            c = client(h.port)
            try:
                for _ in range(9):
                    assert read(c, 4, 0, 1) == [0x464B]
                    time.sleep(0.25)
            finally:
                c.close()
        except Exception as e:  # noqa: BLE001 - reported below
            active_errors.append(repr(e))

    t = threading.Thread(target=active)
    t0 = time.monotonic()
    silent = raw(h.port)
    partial = raw(h.port)
    t.start()
    try:
        partial.sendall(adu(1, UNIT, read_pdu(4, 0, 1))[:9])  # never completed
        for s in (silent, partial):
            assert closed_within(s, 3.0 - (time.monotonic() - t0))
            elapsed = time.monotonic() - t0
            assert 0.9 <= elapsed <= 2.0, elapsed
    finally:
        silent.close()
        partial.close()
        t.join(timeout=5)
    assert not active_errors, active_errors
    assert h.stop()["clients_timed_out"] == 2


def test_client_that_does_not_read_is_dropped(mbserver):
    h = mbserver("-P", "5")
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    s.settimeout(5)
    s.connect((HOST, h.port))
    burst = adu(1, UNIT, read_pdu(4, 0, 125)) * 500  # 6 kB asking for 130 kB
    dropped = False
    t_end = time.monotonic() + 10
    try:
        # the server keeps reading requests, so sendall only ends when it
        # has closed the connection
        while time.monotonic() < t_end:
            s.sendall(burst)
    except (ConnectionResetError, BrokenPipeError):
        dropped = True
    finally:
        s.close()
    c = client(h.port)
    try:
        assert read(c, 4, 0, 2) == [0x464B, 4]
    finally:
        c.close()
    cnt = h.stop()
    assert dropped and cnt["clients_unwritable"] == 1, cnt


# --- one block per reply ---------------------------------------------------

def run_readers(port, check, ranges, n_threads, reads_per_thread):
    """n_threads clients reading the ranges in turn, FC 3 and 4; check(start,
    regs) returns the block of a reply.  Returns the set of blocks seen."""
    seen, errors = set(), []
    lock = threading.Lock()

    def work(i):
        c = client(port)
        try:
            for r in range(reads_per_thread):
                start, count = ranges[(i + r) % len(ranges)]
                regs = read(c, 3 if r % 2 else 4, start, count)
                b = check(start, regs)
                with lock:
                    seen.add(b)
        except Exception as e:  # noqa: BLE001 - reported below
            errors.append(repr(e))
        finally:
            c.close()

    threads = [threading.Thread(target=work, args=(i,)) for i in range(n_threads)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=20)
    assert not any(t.is_alive() for t in threads)
    assert not errors, errors[:3]
    return seen


def test_every_reply_belongs_to_one_block(mbserver, harness_csv):
    args = ["-n", "3", "-k", "8"]
    entries = parse_map(harness_csv(*args))
    h = mbserver("-P", "2", *args)
    assert h.regs == 302  # 43 + 3 x 4 + 8 x 26 + 6 x 2 + 25 + 2
    block = Block(entries, "ABCD")
    # header and first sensors; the end of the map with the trailer
    seen = run_readers(h.port, block.check, [(0, 125), (h.regs - 125, 125), (1, 124)], 4, 150)
    assert len(seen) > 20, "blocks did not change during the reads: %s" % sorted(seen)


def test_whole_small_map_header_to_trailer_in_one_read(mbserver, harness_csv):
    args = ["-n", "1", "-k", "1"]   # 43 + 4 + 1 x 26 + 2 + 25 + 2: one read of 125
    entries = parse_map(harness_csv(*args))
    h = mbserver("-P", "1", *args)
    assert h.regs == 102
    block = Block(entries, "ABCD")

    def both_counters(start, regs):
        b = block.check(start, regs)
        assert u32(regs, 2, "ABCD") == u32(regs, 100, "ABCD") == b
        return b

    seen = run_readers(h.port, both_counters, [(0, 102)], 3, 200)
    assert len(seen) > 20, sorted(seen)


def test_port_in_use_is_a_clear_start_up_error(mbserver, harness_run):
    h = mbserver("-P", "50")
    p = harness_run("-p", h.port)
    assert p.returncode != 0
    assert b"127.0.0.1:%d" % h.port in p.stderr and b"in use" in p.stderr, p.stderr
    c = client(h.port)  # the first one is unharmed
    try:
        assert read(c, 4, 0, 1) == [0x464B]
    finally:
        c.close()
