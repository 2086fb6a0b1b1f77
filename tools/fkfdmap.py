"""fkfdmap - read fkfd's Modbus registers by name, for the demo and tests.

The map comes from `fkfd -c FILE --register-map` (CSV: address,registers,
type,name,unit,description); values are decoded here from the IEEE bits
(word order ABCD unless told otherwise) with pymodbus as the client.

read_snapshot() reads the whole map in requests of at most 125 registers
and accepts it only if the header's block counter equals the trailer's:
the counter only grows, so equal values mean every request in between saw
the same block.  The header's server.* fields are the server's own
counters as they were when their request was answered, not the block's.
"""

import csv
import io
import logging
import struct
import subprocess
import time

from pymodbus.client import ModbusTcpClient

MAX_READ = 125
# pymodbus logs every exception reply; fkfd's are expected (busy before the
# first block) and the callers report what matters
logging.getLogger("pymodbus").setLevel(logging.CRITICAL)


def load_map(text):
    """name -> (address, registers, type, unit)"""
    entries = {}
    for row in csv.DictReader(io.StringIO(text)):
        entries[row["name"]] = (int(row["address"]), int(row["registers"]), row["type"],
                                row["unit"])
    return entries


def map_from_config(fkfd, config):
    out = subprocess.run([fkfd, "-c", config, "--register-map"], check=True,
                         capture_output=True, text=True).stdout
    return load_map(out)


def words(regs, order):
    """Two registers -> the 4 bytes A B C D of a 32-bit value."""
    b = struct.pack(">HH", regs[0], regs[1])
    return {"ABCD": b, "CDAB": b[2:] + b[:2], "BADC": b[1::-1] + b[:1:-1],
            "DCBA": b[::-1]}[order]


def decode(regs, typ, order="ABCD"):
    if typ == "uint16":
        return regs[0]
    raw = words(regs, order)
    if typ == "uint32":
        return struct.unpack(">I", raw)[0]
    if typ == "float32":
        return struct.unpack(">f", raw)[0]
    raise ValueError("unknown register type %r" % typ)


class Reader:
    def __init__(self, regmap, host="127.0.0.1", port=1502, unit=1, timeout=1.0, order="ABCD"):
        self.map = regmap
        self.unit = unit
        self.order = order
        self.size = max(a + n for a, n, _, _ in regmap.values())
        self.client = ModbusTcpClient(host, port=port, timeout=timeout, retries=0)

    def connect(self, deadline_s=10.0):
        end = time.monotonic() + deadline_s
        while time.monotonic() < end:
            if self.client.connect():
                return True
            time.sleep(0.1)
        return False

    def close(self):
        self.client.close()

    def read_registers(self, address, count, function=4):
        read = (self.client.read_input_registers if function == 4
                else self.client.read_holding_registers)
        rr = read(address, count=count, slave=self.unit)
        if rr.isError():
            raise IOError("modbus read %d+%d: %s" % (address, count, rr))
        return rr.registers

    def read_all(self):
        regs = []
        for a in range(0, self.size, MAX_READ):
            regs += self.read_registers(a, min(MAX_READ, self.size - a))
        return regs

    def values(self, regs):
        return {name: decode(regs[a:a + n], typ, self.order)
                for name, (a, n, typ, _) in self.map.items()}

    def read_snapshot(self, tries=20):
        """All values of one block, or IOError after `tries` torn reads."""
        for _ in range(tries):
            v = self.values(self.read_all())
            if v["block"] == v["trailer.block"]:
                return v
        raise IOError("no consistent snapshot in %d tries" % tries)
