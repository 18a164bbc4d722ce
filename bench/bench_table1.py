"""Start-up and warm cost of ``piezoavc reproduce table1`` (not a test; issue 24, start-up).

Prints, in one run: the load (``os.getloadavg``) before and after, the import time of the
CLI alone (fresh interpreter, warm numba cache), the wall time of a warm ``piezoavc reproduce
table1 -o DIR`` (the real command, best of ``--repeat``) and its split (imports from
``-X importtime``, the simulations, the path identifications, the figures, the rest; a child
process wraps the study's functions in timers).  Options:

* ``--hog``: also run the command beside one CPU hog (a busy Python loop started and stopped
  here), as is (the CLI pins BLAS to one thread) and with ``OPENBLAS_NUM_THREADS=1``
  ``OMP_NUM_THREADS=1`` set from outside (the one-BLAS-thread time); prints the ratio.
* ``--cold``: also run the command once on an empty numba cache (``NUMBA_CACHE_DIR`` set to a
  new temporary folder: the real cache is left alone) and print its wall and CPU time.

Targets (issue 24): warm <= 3 s quiet, within 1.3x of the one-BLAS-thread time beside a hog;
cold first run <= 20 s quiet.

Run: ``PYTHONPATH=src python bench/bench_table1.py [--repeat 2] [--hog] [--cold]``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_CHILD = r"""
import sys, time, json
t_start = time.perf_counter()
timers = {}

def wrap(mod, name, key):
    f = getattr(mod, name)
    def timed(*a, **k):
        t0 = time.perf_counter()
        try:
            return f(*a, **k)
        finally:
            n, s = timers.get(key, (0, 0.0))
            timers[key] = (n + 1, s + time.perf_counter() - t0)
    setattr(mod, name, timed)

import piezoavc.cli as cli
t_cli = time.perf_counter()
import piezoavc.simulation.runner as runner
import piezoavc.control.path as sp
import piezoavc.plotting.parallel as pp
import piezoavc.studies._output as outmod
t_mods = time.perf_counter()
wrap(runner, "simulate", "simulate (all of it)")
wrap(sp, "identify_path", "path identification (in simulate)")
wrap(pp.FigureWorker, "finish", "figures left after the runs (both processes)")
wrap(outmod, "write_json", "JSON")
sys.argv = ["piezoavc", "reproduce", "table1", "-o", sys.argv[1]]
try:
    cli.main()
except SystemExit:
    pass
t_end = time.perf_counter()
json.dump({"cli_import": t_cli - t_start, "module_imports": t_mods - t_cli,
           "total": t_end - t_start, "timers": timers}, open(sys.argv[-1] + ".json", "w"))
"""


def _run(cmd: list[str], env: dict | None = None,
         **kw) -> tuple[float, float, subprocess.CompletedProcess]:
    """(wall s, child CPU s, completed process)."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, **kw)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    if p.returncode != 0:
        sys.exit(f"failed: {' '.join(cmd)}\n{p.stderr[-2000:]}")
    return wall, cpu, p


def _import_total(stderr: str) -> float:
    """Sum of the top-level cumulative times of ``-X importtime`` (s): every import."""
    tot = 0
    for line in stderr.splitlines():
        if line.startswith("import time:") and "|" in line:
            parts = line.split("|")
            if len(parts) == 3 and not parts[2].startswith("  ") and parts[1].strip().isdigit():
                tot += int(parts[1])
    return tot / 1e6


def _table1(d: Path, k: int, env: dict | None = None) -> float:
    best = float("inf")
    for i in range(k):
        wall, _, _ = _run([sys.executable, "-m", "piezoavc", "reproduce", "table1", "-o",
                           str(d / f"run{i}_{time.monotonic_ns()}")], env=env)
        best = min(best, wall)
    return best


def _load() -> str:
    return "load average (1, 5, 15 min) " + ", ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--hog", action="store_true")
    ap.add_argument("--cold", action="store_true")
    a = ap.parse_args()
    print(f"before: {_load()} on {os.cpu_count()} CPUs")
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        _run([sys.executable, "-m", "piezoavc", "reproduce", "table1", "-o", str(d / "warm")])
        wall, _, p = _run([sys.executable, "-X", "importtime", "-c", "import piezoavc.cli"])
        print(f"import piezoavc.cli (fresh interpreter): {_import_total(p.stderr):.3f} s "
              f"of imports, {wall:.2f} s wall for the process")
        t = _table1(d, a.repeat)
        print(f"warm `piezoavc reproduce table1`: {t:.2f} s wall (best of {a.repeat}; "
              "target <= 3 s quiet)")
        script = d / "child.py"
        script.write_text(_CHILD)
        out = d / "split"
        wall, cpu, p = _run([sys.executable, "-X", "importtime", str(script), str(out)])
        s = json.loads(Path(str(out) + ".json").read_text())
        print(f"split (one more run, -X importtime on, {wall:.2f} s wall, {cpu:.2f} s CPU):")
        print(f"  every import (-X importtime, wherever it happens): "
              f"{_import_total(p.stderr):.2f} s")
        print(f"  import piezoavc.cli: {s['cli_import']:.2f} s; the study's modules: "
              f"{s['module_imports']:.2f} s")
        for key, (n, sec) in s["timers"].items():
            print(f"  {key}: {sec:.2f} s in {n} call(s) (lazy imports inside included)")
        print(f"  total in the child: {s['total']:.2f} s")
        if a.hog:
            hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])
            try:
                time.sleep(0.5)
                t_hog = _table1(d, a.repeat)
                env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1",
                           MKL_NUM_THREADS="1")
                t_one = _table1(d, a.repeat, env=env)
            finally:
                hog.kill()
                hog.wait()
            print(f"beside one CPU hog: {t_hog:.2f} s as is, {t_one:.2f} s with one BLAS "
                  f"thread from the environment: ratio {t_hog / t_one:.2f} (target <= 1.3)")
        if a.cold:
            with tempfile.TemporaryDirectory() as cache:
                env = dict(os.environ, NUMBA_CACHE_DIR=cache)
                wall, cpu, _ = _run([sys.executable, "-m", "piezoavc", "reproduce", "table1",
                                     "-o", str(d / "cold")], env=env)
                n_index = len(list(Path(cache).rglob("*.nbi")))
                n_code = len(list(Path(cache).rglob("*.nbc")))
            print(f"cold first run (empty numba cache): {wall:.1f} s wall, {cpu:.1f} s CPU "
                  f"(target <= 20 s quiet); compiled {n_index} kernels, {n_code} "
                  "signatures (cache files written)")
    print(f"after: {_load()}")


if __name__ == "__main__":
    main()
