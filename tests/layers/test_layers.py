"""The layers of the source tree hold (README, "Layout").

    base, core  <-  engine  <-  drivers  <-  outputs  <-  app

Each folder is compiled with its own and the lower layers' include paths
only (the Makefile's inc_of): a backward include must not compile, and the
forward one must (so that a failure is the layering, not a typo).  And no
bus is named outside drivers/ and the bus-specific output (the Modbus
server): link types, the buses' own names, libmodbus and SocketCAN headers.
"""
import os
import re
import subprocess
import tempfile

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def include_flags(folder):
    out = subprocess.run(["make", "-s", "--no-print-directory", "print-inc",
                          "F=%s/probe.c" % folder],
                         cwd=ROOT, check=True, capture_output=True, text=True).stdout
    return out.split()


def compiles(folder, header):
    """Does `#include "header"` compile with folder's include path?  The
    probe sits in a folder of its own, so only the -I paths can find it."""
    with tempfile.TemporaryDirectory() as d:
        src = os.path.join(d, "probe.c")
        with open(src, "w") as f:
            f.write('#include "%s"\nint probe;\n' % header)
        r = subprocess.run(["cc", "-std=c11", "-D_GNU_SOURCE", "-fsyntax-only"]
                           + include_flags(folder) + [src],
                           cwd=ROOT, capture_output=True, text=True)
        return r.returncode == 0, r.stderr


# (folder, header it must not see, a higher folder that does see it)
BACKWARD = [
    ("src/base", "config.h", "src/engine"),
    ("src/base", "fkf.h", "src/engine"),
    ("src/engine", "bus.h", "drivers"),
    ("src/engine", "modbus/modbus_conf.h", "drivers"),
    ("src/engine", "modbus_server/regmap.h", "src/outputs"),
    ("src/engine", "schema.h", "src/app"),
    ("drivers/modbus", "lcm/lcmpub.h", "src/outputs"),
    ("drivers/can", "daemon.h", "src/app"),
    ("src/outputs/lcm", "bus.h", "src/app"),
    ("src/outputs/modbus_server", "modbus/modbus_poll.h", "src/app"),
    ("src/outputs/csv", "can/can.h", "src/app"),
]


@pytest.mark.parametrize("folder,header,above", BACKWARD)
def test_backward_include_does_not_compile(folder, header, above):
    ok, why = compiles(above, header)
    assert ok, "%s must see %s: %s" % (above, header, why)
    ok, why = compiles(folder, header)
    assert not ok, "%s includes %s (a higher layer) and it compiled" % (folder, header)
    assert "No such file" in why, why


# What names a bus: link type strings, the buses' identifiers, their
# libraries' headers.  Words in comments ("a Modbus client") are prose.
BUS_NAMES = [
    (r'"(tcp|rtu|can)"', "a link type"),
    (r"\bCFG_LINK_\w+", "a link type constant"),
    (r"#\s*include\s*[<\"](modbus/|modbus\.h|linux/can|can/|modbus_conf|can_conf)", "a bus header"),
    (r"\b(bus_modbus|bus_can|mb_\w+|can_\w+|MB_\w+|CAN_\w+)\b", "a bus's identifier"),
]
NEUTRAL = ["src/base", "src/engine", "src/app", "src/outputs/lcm", "src/outputs/csv", "core"]


def code_lines(path):
    """The lines of a C file without its comments and string-free of
    nothing else: comments are prose and may say "Modbus"."""
    text = open(path, encoding="utf-8").read()
    text = re.sub(r"/\*.*?\*/", lambda m: "\n" * m.group(0).count("\n"), text, flags=re.S)
    text = re.sub(r"//[^\n]*", "", text)
    return text.split("\n")


def test_no_bus_named_outside_drivers():
    found = []
    for top in NEUTRAL:
        for dirpath, _, files in os.walk(os.path.join(ROOT, top)):
            for name in files:
                if not name.endswith((".c", ".h", ".cpp", ".hpp")):
                    continue
                path = os.path.join(dirpath, name)
                for n, line in enumerate(code_lines(path), 1):
                    for pat, what in BUS_NAMES:
                        if re.search(pat, line):
                            found.append("%s:%d: %s: %s" % (os.path.relpath(path, ROOT), n,
                                                            what, line.strip()))
    assert not found, "\n".join(found)
