"""Closed loops on the virtual rig: streaming (a Python call per sample) vs compiled loops.

For A1, A2, H and INV at f0 = 150 Hz / fs = 2.5 kHz and f0 = 400 Hz / fs = 10 kHz (the rig's
default OS = 64 substeps, noise on): control samples per second of ``ClosedLoop.run`` with
``compiled=False`` (``controller.step`` then ``Rig.step`` per sample) and ``compiled=True``
(:mod:`piezoavc.simulation._rig_loops`), interleaved best of ``REPEATS`` in process CPU time
(the machine is shared: wall time mostly measures the other users; the load is printed).
The floor: the rig alone, its whole-run kernel (``Rig.run``) on the same commands, which
no closed loop can beat.  The compiled and streaming signals are checked equal bit for bit.

Prints a table and writes ``bench_rig_loop.json`` next to this file; never fails.
Usage: ``PYTHONPATH=src python bench/bench_rig_loop.py``.
"""

import json
import os
import time
from pathlib import Path

import numpy as np

from piezoavc.simulation.rig import Rig, RigParams, rig_controller
from piezoavc.simulation.runner import ClosedLoop

POINTS = ((150.0, 2500.0), (400.0, 10000.0))
CONTROLLERS = ("A1", "A2", "H", "INV")
SECONDS = 0.4  # plant time per timed run
REPEATS = 3


def _loop_run(params, ctrl, n, compiled):
    loop = ClosedLoop(Rig(params, seed=2), ctrl.copy())
    t = time.process_time()
    u, e = loop.run(n, compiled=compiled)
    return time.process_time() - t, u, e


def _rig_alone(params, u):
    rig = Rig(params, seed=2)
    t = time.process_time()
    rig.run(u)
    return time.process_time() - t


def main() -> None:
    load0 = os.getloadavg()
    rows = []
    for f0, fs in POINTS:
        params = RigParams(f0=f0, fs=fs)
        n = int(SECONDS * fs)
        for name in CONTROLLERS:
            ctrl = rig_controller(name, Rig(params, seed=1), seed=1)
            _loop_run(params, ctrl, 50, True)  # compile / load
            _loop_run(params, ctrl, 50, False)
            best = {"streaming": np.inf, "compiled": np.inf, "rig alone": np.inf}
            same = True
            for _ in range(REPEATS):
                ts, us, es = _loop_run(params, ctrl, n, False)
                tc, uc, ec = _loop_run(params, ctrl, n, True)
                same = same and np.array_equal(us, uc) and np.array_equal(es, ec)
                tr = _rig_alone(params, uc)
                for key, dt in (("streaming", ts), ("compiled", tc), ("rig alone", tr)):
                    best[key] = min(best[key], dt)
            row = {"controller": name, "f0_hz": f0, "fs_hz": fs, "samples": n,
                   "identical": bool(same)}
            row.update({f"{k.replace(' ', '_')}_samples_per_s": n / v for k, v in best.items()})
            row.update({f"{k.replace(' ', '_')}_us_per_sample": 1e6 * v / n
                        for k, v in best.items()})
            row["speedup"] = best["streaming"] / best["compiled"]
            row["compiled_vs_rig_alone"] = best["compiled"] / best["rig alone"]
            row["realtime_factor_compiled"] = SECONDS / best["compiled"]
            rows.append(row)
            print(f"{name:4s} f0={f0:5g} Hz fs={fs:6g} Hz: streaming "
                  f"{row['streaming_samples_per_s']:8.0f} /s ({row['streaming_us_per_sample']:5.1f}"
                  f" us), compiled {row['compiled_samples_per_s']:8.0f} /s "
                  f"({row['compiled_us_per_sample']:5.1f} us), {row['speedup']:.2f}x; rig alone "
                  f"{row['rig_alone_us_per_sample']:5.1f} us (compiled = "
                  f"{row['compiled_vs_rig_alone']:.2f}x it); identical {same}", flush=True)
    load1 = os.getloadavg()
    out = {"bench": "bench_rig_loop", "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ",
                                                                time.gmtime()),
           "clock": "process CPU time, best of %d interleaved" % REPEATS,
           "seconds_per_run": SECONDS, "oversampling": RigParams().oversampling,
           "cpu_count": os.cpu_count(), "load_avg_1min_start_end": [load0[0], load1[0]],
           "rows": rows}
    path = Path(__file__).with_suffix(".json")
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(f"load average (1 min) {load0[0]:.2f} at the start, {load1[0]:.2f} at the end on "
          f"{os.cpu_count()} CPUs; written {path.name}")


if __name__ == "__main__":
    main()
