"""The core benchmark's smoke run (`build/bench/bench/core_bench --quick`,
what `make bench BENCH_ARGS=--quick` starts with): it runs to its end and
prints every target of issue 12 marked met or NOT MET, with its CSVs.
Only that it runs and says everything: no figure is asserted (timings
belong to make bench, never to make check).  About 15 s."""

import csv
import os
import subprocess

import plantrun as pr

CORE_BENCH = os.path.join(pr.BUILD, "bench", "bench", "core_bench")

# the start of each target line core_bench prints (issue 12, "Targets")
TARGETS = [
    "TARGET dense/fkf >= 10x at n=16 sensors=128 W=600: ",
    "TARGET dense/fkf >= 30x at n=16 sensors=512 W=600: ",
    "TARGET ratio grows with sensors (512 over 128): ",
    "TARGET snooping p99 <= 2x its median at the reference: ",
    "TARGET flat in W (max/min median <= 1.5 for every (n, sensors) with >= 2 windows): ",
    "TARGET zero allocations per step: ",
    "TARGET the 1024-sensor configuration runs: ",
]


def test_core_bench_quick(tmp_path):
    pr.need(CORE_BENCH)
    env = {k: v for k, v in os.environ.items() if k != "FKF_ISA"}
    r = subprocess.run([CORE_BENCH, str(tmp_path), "--quick"], capture_output=True, text=True,
                       timeout=180, env=env)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    lines = r.stdout.splitlines()
    # the FKF runs the core of the references' own level (this build's:
    # baseline), not whatever the dispatch would pick: the ratios compare
    # filters at the same flags (they compared AVX-512 with SSE2 before)
    core = [l for l in lines if l.startswith("FKF core: ")]
    assert len(core) == 1 and core[0].startswith("FKF core: baseline instruction set ("), core
    assert "the dense references: this program's flags (baseline)" in core[0], core
    for t in TARGETS:
        hits = [l for l in lines if l.startswith(t)]
        assert len(hits) == 1, "no single line %r in:\n%s" % (t, r.stdout[-3000:])
        verdict = hits[0][len(t):]
        assert verdict.startswith(("met", "NOT MET")), hits[0]
    # the reference size ran, with both dense references beside it
    with open(tmp_path / "core.csv") as f:
        rows = list(csv.DictReader(f))
    ref = [x for x in rows if (x["n"], x["sensors"], x["window"]) == ("16", "128", "600")]
    assert len(ref) == 1 and ref[0]["fkf_median_us"] and ref[0]["densekf_median_us"] \
        and ref[0]["densekfc_median_us"], ref
    # the dense references agree with an FKF of unbounded memory on the same data
    assert float(ref[0]["densekf_check_rel"]) < 1e-9 and float(ref[0]["densekfc_check_rel"]) < 1e-9
    with open(tmp_path / "core_sensors.csv") as f:
        assert len(list(csv.DictReader(f))) >= 2
