"""Closed loops on the virtual rig: streaming (a Python call per sample) vs compiled loops.

For A1, A2, H and INV at f0 = 150 Hz / fs = 2.5 kHz and f0 = 400 Hz / fs = 10 kHz (the rig's
default OS = 64 substeps, noise on): control samples per second of ``ClosedLoop.run`` with
``compiled=False`` (``controller.step`` then ``Rig.step`` per sample) and ``compiled=True``
(:mod:`piezoavc.simulation._rig_loops`), interleaved best of ``REPEATS`` in process CPU time
(the machine is shared: wall time mostly measures the other users; the load is printed).
The floor: the rig alone, its whole-run kernel (``Rig.run``) on the same commands, which
no closed loop can beat.  The compiled and streaming signals are checked equal bit for bit.
Then the cost and accuracy of fewer substeps at 10 kHz (:func:`oversampling_at`).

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


def oversampling_at(f0: float = 400.0, fs: float = 10000.0, seconds: float = 0.6) -> list:
    """Cost and accuracy of fewer substeps at a higher rate (noise off, whole-run kernel).

    The default 64 substeps integrate at ``64 fs``: 160 kHz at 2.5 kHz, where the levels
    agree with 512 substeps to 0.01 dB (``bench/bench_rig.py``), but 640 kHz at 10 kHz.
    Levels of ``f0 .. 4 f0`` over the last 0.2 s against 256 substeps, control off and with a
    0.15 V DAC sine at ``f0``.
    """
    from piezoavc.analysis.harmonics import harmonic_amplitudes

    n = int(seconds * fs)
    k = np.arange(n)
    drives = {"off": np.zeros(n), "driven": 0.15 * np.sin(2 * np.pi * f0 * k / fs + 1.0)}
    rows = []
    for label, u in drives.items():
        lv = {}
        for os_ in (16, 32, 64, 256):
            rig = Rig(RigParams(f0=f0, fs=fs, oversampling=os_), noise=False)
            t = time.process_time()
            e = rig.run(u)
            dt = time.process_time() - t
            lv[os_] = (20 * np.log10(harmonic_amplitudes(e[-int(0.2 * fs):], fs, f0, 4)), dt / n)
        for os_ in (16, 32, 64):
            d = float(np.max(np.abs(lv[os_][0] - lv[256][0])))
            rows.append({"f0_hz": f0, "fs_hz": fs, "drive": label, "oversampling": os_,
                         "integration_khz": fs * os_ / 1e3, "us_per_sample": 1e6 * lv[os_][1],
                         "max_level_diff_vs_256_db": d})
            print(f"  {label:6s} OS={os_:3d} ({fs * os_ / 1e3:4g} kHz): "
                  f"{1e6 * lv[os_][1]:5.1f} us per sample, levels {f0:g}..{4 * f0:g} Hz within "
                  f"{d:.4f} dB of OS=256", flush=True)
    return rows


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
    print("fewer substeps at 10 kHz (the rig's cost per sample is its substeps):")
    os_rows = oversampling_at()
    load1 = os.getloadavg()
    out = {"bench": "bench_rig_loop", "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ",
                                                                time.gmtime()),
           "clock": "process CPU time, best of %d interleaved" % REPEATS,
           "seconds_per_run": SECONDS, "oversampling": RigParams().substeps,
           "cpu_count": os.cpu_count(), "load_avg_1min_start_end": [load0[0], load1[0]],
           "rows": rows, "oversampling_at_10khz": os_rows}
    path = Path(__file__).with_suffix(".json")
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(f"load average (1 min) {load0[0]:.2f} at the start, {load1[0]:.2f} at the end on "
          f"{os.cpu_count()} CPUs; written {path.name}")


if __name__ == "__main__":
    main()
