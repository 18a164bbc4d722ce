"""A small sweep (A1/A2 x 4 f0 x 4 X0 = 32 runs, 1.5 s each): serial vs 2 workers, one run.

    PYTHONPATH=src python bench/bench_sweep.py [--seconds 1.5] [--repeat 1] [--controllers H,INV]

Both backends are timed end to end through the public ``run_sweep`` (the code of
``piezoavc sweep``; figures off: they cost the same in both): the 2-worker time includes
starting the embedded LocalCluster, its worker start-up and closing it.  The process is
warmed first (imports and the compiled kernels, as any process that has run one simulation),
since a serial sweep pays that once too.  Printed: the serial and 2-worker times, the ratio,
the per-run cost (sum of the rows' ``wall_s`` / runs) and the fixed costs (serial: total minus
the runs; 2 workers: total minus half the runs), the CPU time of all processes (the workers'
counted when the cluster has closed), the load average before and after, the CPU two busy
loops get per second ("free cores": 2.0 on a quiet 2-core machine; the load average also
counts other containers' tasks), and bit-identity of the rows.  Benchmarks never fail: it prints the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

SPEC = """
[sweep]
name = "bench-small-envelope"
seed = 2412
[run]
seconds = {seconds}
[grid]
run.controller = {controllers}
run.f0 = [60.0, 90.0, 150.0, 220.0]
run.x0 = {x0}
"""


def _load() -> str:
    return "/".join(f"{x:.2f}" for x in os.getloadavg())


def _spin(seconds: float) -> float:
    t, c = time.perf_counter(), time.process_time()
    while time.perf_counter() - t < seconds:
        pass
    return time.process_time() - c


def _free_cores(seconds: float = 1.0) -> float:
    """CPU two busy-looping processes get per wall second: 2.0 on a quiet 2-core machine."""
    import multiprocessing

    t = time.perf_counter()
    with multiprocessing.get_context("fork").Pool(2) as pool:
        cpu = sum(pool.map(_spin, [seconds, seconds]))
    return cpu / (time.perf_counter() - t)


def _cpu() -> float:
    """CPU time of this process and of its finished (joined) child processes, s."""
    import resource

    return sum(getattr(resource.getrusage(w), f) for w in
               (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN) for f in ("ru_utime", "ru_stime"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=1.5, help="adaptation time per run, s")
    ap.add_argument("--repeat", type=int, default=1, help="alternating repetitions")
    ap.add_argument("--amplitudes", type=int, default=4,
                    help="X0 values of the grid, 0.5 um apart from 0.5 um (4: 32 runs)")
    ap.add_argument("--controllers", default="A1,A2",
                    help="two controllers of the grid (A1,A2 default; H,INV: heavier runs)")
    args = ap.parse_args()

    import pandas  # noqa: F401 - the table writer's import, paid once by either backend

    from piezoavc.sweeps.runner import run_sweep
    from piezoavc.sweeps.scenario import execute_run
    from piezoavc.sweeps.spec import parse_text

    ctrls = [c.strip() for c in args.controllers.split(",")]
    x0 = [0.5e-6 * (k + 1) for k in range(args.amplitudes)]
    text = SPEC.format(seconds=args.seconds, controllers=json.dumps(ctrls), x0=json.dumps(x0))
    spec = parse_text(text)
    n = len(spec.runs())
    t0 = time.perf_counter()
    ctx = {"preset": "paper", "config_file": None, "config": {}, "run": {"seconds": 0.5}}
    for c in ctrls:
        execute_run(ctx, 0, 1, {"run.controller": c})
    print(f"{n} runs ({'/'.join(ctrls)} x 4 f0 x {args.amplitudes} X0, {args.seconds:g} s adaptation each), "
          f"{os.cpu_count()} CPUs, load average (1/5/15 min) {_load()}; "
          f"process warm-up (imports + compiled kernels) {time.perf_counter() - t0:.1f} s; "
          f"free cores (2 busy loops, CPU s per s) {_free_cores():.2f}")
    tmp = Path(tempfile.mkdtemp(prefix="bench_sweep_"))
    try:
        for rep in range(args.repeat):
            res = {}
            for name, kw in (("serial", {"backend": "serial"}), ("2 workers", {"workers": 2})):
                t1, c1 = time.perf_counter(), _cpu()
                r = run_sweep(spec, tmp / f"{rep}-{name[0]}", text=text, progress=False,
                              figures=False, **kw)
                res[name] = (time.perf_counter() - t1, r, _cpu() - c1)
            (ts, rs, cs), (t2, r2, c2) = res["serial"], res["2 workers"]
            per_run = float(rs.table["wall_s"].sum()) / n
            per_run2 = float(r2.table["wall_s"].sum()) / n
            print(f"serial   : {ts:6.2f} s = {n} x {per_run * 1e3:.0f} ms per run + "
                  f"{ts - n * per_run:.2f} s fixed (folder, tables)")
            print(f"2 workers: {t2:6.2f} s = {n} x {per_run2 * 1e3:.0f} ms per run / 2 + "
                  f"{t2 - n * per_run2 / 2:.2f} s fixed (cluster start/close, first run of "
                  f"each kind in this process, folder, tables)")
            print("  per-run wall_s median serial "
                  f"{rs.table['wall_s'].median() * 1e3:.0f} ms, 2 workers "
                  f"{r2.table['wall_s'].median() * 1e3:.0f} ms; CPU time (all processes) "
                  f"serial {cs:.2f} s, 2 workers {c2:.2f} s; free cores now "
                  f"{_free_cores(0.5):.2f}")
            same = rs.table.drop(columns="wall_s").equals(r2.table.drop(columns="wall_s"))
            print(f"ratio serial / 2 workers: {ts / t2:.2f}x; rows bit-identical (all columns "
                  f"but wall_s): {same}; statuses {rs.status_counts}; load average after "
                  f"{_load()}")
        from piezoavc.sweeps.runner import AUTO_SERIAL_BELOW

        print(f"auto backend: serial below {AUTO_SERIAL_BELOW} runs to do; break-even at these "
              f"costs ~ 2 x fixed / per-run = "
              f"{2 * (t2 - n * per_run2 / 2 - (ts - n * per_run)) / per_run:.0f} runs")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
