"""One minute of `make soak` (tools/soak.py): fkfd on 1 ms blocks against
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

import plantrun as pr

DURATION = 60
SAVE_INTERVAL = 5.0
RSS_GROWTH_KIB = 1024  # flat: page-granular noise only (a leak per block is MBs a minute)


def test_soak_one_minute(tmp_path):
    out = tmp_path / "soak.json"
    r = subprocess.run([sys.executable, os.path.join(pr.ROOT, "tools", "soak.py"),
                        "--build", pr.BUILD, "--duration", str(DURATION), "--warmup", "10",
                        "--save-interval", str(SAVE_INTERVAL), "--logdir", str(tmp_path / "run"),
                        "--json", str(out), "--quiet"],
                       capture_output=True, text=True, timeout=DURATION + 120)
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
    assert cp["while_running"] >= 2, cp  # every 5 s over a minute
    assert res["exit_status"] == 0
