"""plantrun - start the real plant simulator and the real fkfd for a test.

The helpers are tools/fkfdrun.py's (shared with `make demo`), bound here
to this tree's build/ and run from the repository root.  Every process is
started with a bounded wait for readiness and is always stopped (SIGTERM,
then SIGKILL) when the test ends.  Only 127.0.0.1.  A missing binary
fails the test; nothing is skipped.
"""

import os
import sys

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
