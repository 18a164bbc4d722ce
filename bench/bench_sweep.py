"""64-run sweep on a LocalCluster: 1 worker vs 2 workers, and bit-identity with serial.

    PYTHONPATH=src python bench/bench_sweep.py [--seconds 10]

Each cluster is started and warmed (imports, numba caches, one short run of each controller
per worker) before the clock starts, so the ratio measures the sweep, not process start-up;
the start-up time is printed separately.  The sweep goes through the public
``run_sweep(..., scheduler=address)`` path, i.e. the same code as ``piezoavc sweep``.
Benchmarks never fail: it prints the figures and the ratio.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

SPEC = """
[sweep]
name = "bench64"
seed = 64
[run]
seconds = {seconds}
[grid]
run.controller = ["A1", "A2"]
run.mu = [0.01, 0.015, 0.02, 0.03, 0.04, 0.05, 0.07, 0.1]
run.x0 = [0.5e-6, 1.0e-6, 1.5e-6, 2.0e-6]
"""


def _warm() -> str:
    from piezoavc.sweeps.scenario import execute_run

    ctx = {"preset": "paper", "config_file": None, "config": {}, "run": {"seconds": 1.0}}
    for c in ("A1", "A2", "H"):
        execute_run(ctx, 0, 1, {"run.controller": c})
    return "warm"


def _cluster_run(spec, text, out: Path, n_workers: int) -> tuple[float, float, object]:
    import logging

    from dask.distributed import Client, LocalCluster

    from piezoavc.sweeps.runner import run_sweep

    t0 = time.perf_counter()
    with LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                      host="127.0.0.1", dashboard_address=None,
                      silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
        client.run(_warm)
        t_start = time.perf_counter() - t0
        t1 = time.perf_counter()
        res = run_sweep(spec, out, text=text, scheduler=cluster.scheduler_address,
                        progress=False, figures=False)
        t_sweep = time.perf_counter() - t1
    return t_start, t_sweep, res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="adaptation time per run, s")
    args = ap.parse_args()

    from piezoavc.sweeps.runner import run_sweep
    from piezoavc.sweeps.spec import parse_text

    text = SPEC.format(seconds=args.seconds)
    spec = parse_text(text)
    n = len(spec.runs())
    tmp = Path(tempfile.mkdtemp(prefix="bench_sweep_"))
    try:
        print(f"{n} runs (A1/A2 x 8 mu x 4 X0, {args.seconds:g} s adaptation each), "
              f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}")
        s1, t1, r1 = _cluster_run(spec, text, tmp / "w1", 1)
        print(f"LocalCluster 1 worker : {t1:7.2f} s  (start-up + warm-up {s1:.1f} s)")
        s2, t2, r2 = _cluster_run(spec, text, tmp / "w2", 2)
        print(f"LocalCluster 2 workers: {t2:7.2f} s  (start-up + warm-up {s2:.1f} s)")
        print(f"speed-up 2 vs 1 workers: {t1 / t2:.2f}x")
        _warm()
        t0 = time.perf_counter()
        rs = run_sweep(spec, tmp / "serial", text=text, backend="serial", progress=False,
                       figures=False)
        ts = time.perf_counter() - t0
        print(f"serial (this process) : {ts:7.2f} s")
        a = rs.table.drop(columns="wall_s")
        same = [a.equals(r.table.drop(columns="wall_s")) for r in (r1, r2)]
        print(f"bit-identical to serial: 1 worker {same[0]}, 2 workers {same[1]} "
              f"(all {a.shape[1]} columns except wall_s, {n} rows); statuses "
              f"{rs.status_counts}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
