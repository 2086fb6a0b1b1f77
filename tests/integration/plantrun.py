"""plantrun - start the real plant simulator and the real fkfd for a test.

The helpers are tools/fkfdrun.py's (shared with `make demo`), bound here
to this tree's build/ and run from the repository root.  Every process is
started with a bounded wait for readiness and is always stopped (SIGTERM,
then SIGKILL) when the test ends.  Only 127.0.0.1.  A missing binary
fails the test; nothing is skipped.
"""

import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BUILD = os.path.join(ROOT, "build")
sys.path.insert(0, os.path.join(ROOT, "tools"))

import fkfdrun  # noqa: E402
from fkfdrun import (free_ports, need, port_open, read_truth, wait_blocks,  # noqa: E402,F401
                     wait_for)

FKFD, PLANTSIM = fkfdrun.binaries(BUILD)


class Stack(fkfdrun.Stack):
    """Processes of one test (logs in tmp_path), stopped in reverse order."""

    def __init__(self, tmp_path):
        super().__init__(tmp_path, build=BUILD, cwd=ROOT)


def reader_for(conf, port):
    return fkfdrun.reader_for(need(FKFD), conf, port)


def tree(root):
    """Every folder and file below root, relative to it, sorted."""
    out = []
    for d, dirs, files in os.walk(root):
        for n in dirs + files:
            out.append(os.path.relpath(os.path.join(d, n), root))
    return sorted(out)


# the tank's states moving slowly (a level sine of 0.3 m over 90 s: 2 cm/s
# at most), for tests whose faults must stand out of the process
SLOW_TANK_STATES = [
    '{ name = "level"; mean = 2.0; amplitude = 0.3; period = 90.0; walk = 0.0005; }',
    '{ name = "temp"; mean = 60.0; amplitude = 0.5; period = 60.0; walk = 0.01; }',
]


def watch(reader, seconds, interval=0.05):
    """Every block's snapshot the reader sees over `seconds` (read every
    `interval` s; a block is kept once), then the reader closed."""
    snaps, last = [], None
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        v = reader.read_snapshot()
        if v["block"] != last:
            snaps.append(v)
            last = v["block"]
        time.sleep(interval)
    reader.close()
    return snaps
