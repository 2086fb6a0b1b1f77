"""One minute of `make soak` (and a shorter run of 100 ms blocks) (tools/soak.py): fkfd on 1 ms blocks against
the simulated plant, with its heap allocations counted per thread by an
LD_PRELOAD library (tools/soak/alloccount.c) and every sample accounted
for by fkfd at stop.  Asserted: no allocation at all in steady state (any
thread: the estimator, the server, the links, the main thread), every
sample in a closed block or counted with its reason (late, over capacity,
open or queued at stop, refused by a full queue), resident memory flat in
steady state, checkpoints written while running and at stop.  How fast it
ran is printed, not asserted.  Always the plain build: the sanitizers
interpose malloc themselves."""

import json
import os
import subprocess
import sys

import pytest

import plantrun as pr

SAVE_INTERVAL = 5.0
RSS_GROWTH_KIB = 1024  # flat: page-granular noise only (a leak per block is MBs a minute)


# one minute of 1 ms blocks (a few samples each), and 25 s of 100 ms blocks
# (about 250 samples each: glibc's qsort took a merge buffer with malloc
# for every block above 1 KiB of samples; the block sort is fkfd's own now)
@pytest.mark.parametrize("block,duration,warmup", [(0.001, 60, 10), (0.1, 25, 8)])
def test_soak(tmp_path, block, duration, warmup):
    out = tmp_path / "soak.json"
    r = subprocess.run([sys.executable, os.path.join(pr.ROOT, "tools", "soak.py"),
                        "--build", pr.BUILD, "--duration", str(duration), "--warmup", str(warmup),
                        "--block", str(block),
                        "--save-interval", str(SAVE_INTERVAL), "--logdir", str(tmp_path / "run"),
                        "--json", str(out), "--quiet"],
                       capture_output=True, text=True, timeout=duration + 120)
    print(r.stdout)
    assert r.returncode == 0, r.stdout + r.stderr
    res = json.loads(out.read_text())
    st = res["steady"]
    assert st["blocks"] > 0, res
    assert st["allocations"] == 0, "heap allocations in steady state: %s" % st["per_thread"]
    # the counter counted: fkfd allocates at start-up, on its main thread
    assert res["allocations_total"].get("fkfd", 0) > 0, res["allocations_total"]
    # fkfd's threads are all there (and counted, at 0)
    for t in ("fkfd", "fkfd-est", "fkfd-mbs", "fkfd-l:a", "fkfd-l:b"):
        assert t in st["per_thread"], st["per_thread"]
    s = res["samples"]
    assert res["samples_in"] > 0 and s["in_closed_blocks"] > 0, res
    assert res["balanced"], "samples lost without a count: %s" % res
    assert res["blocks"] >= st["blocks"], res
    rss = res["rss_kib"]
    assert rss["growth_steady"] < RSS_GROWTH_KIB, rss
    cp = res["checkpoints"]
    assert cp["at_stop"], res
    assert cp["while_running"] >= 2, cp  # every 5 s
    assert res["exit_status"] == 0
