"""Throughput of the Preisach engine, 51x51 grid (issue: foundation, "Must show").

One run prints samples/s of the fast engine in both interpolation modes (1e6
samples each, from the demagnetised state -- the costlier two-memory start --
and from negative saturation) and of the brute-force relay-grid reference, plus
the ratios.  Input: a 150 Hz sine sampled at 2.5 kHz whose amplitude varies
slowly (0.25..0.95 E_max at 0.3 Hz).  Targets: >= 20 M samples/s ("none"),
>= 10 M samples/s ("linear"), >= 200x the reference.  Numba's compile time is
excluded (a warm-up call); best of 7.  Never fails; it only reports.

    python bench/bench_preisach.py [--samples N] [--reference-samples N]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from piezoavc.hysteresis import PreisachModel
from piezoavc.hysteresis.reference import RelayGridReference

PAPER = dict(p_max=0.063, chi=1.558e-8, e0=2.877e4, c=0.645, e_min=-2.5e5, e_max=2.5e5, n=51)


def signal(n_samples: int, fs: float = 2500.0) -> np.ndarray:
    t = np.arange(n_samples) / fs
    amp = 2.5e5 * (0.6 + 0.35 * np.sin(2 * np.pi * 0.3 * t))
    return amp * np.sin(2 * np.pi * 150.0 * t)


def best_rate(fn, n_samples: int, repeats: int = 7) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return n_samples / best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=1_000_000)
    ap.add_argument("--reference-samples", type=int, default=5_000)
    args = ap.parse_args()
    e = signal(args.samples)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"python {platform.python_version()}")
    rates: dict[str, float] = {}
    for interp in ("none", "linear"):
        model = PreisachModel.from_parameters(**PAPER, kappa=2.05, interpolation=interp)
        model.run(e[:2000])  # compile
        for state in ("demagnetized", "negative"):
            def go(model=model, state=state):
                model.reset(state)
                model.run(e)
            rates[f"{interp}/{state}"] = best_rate(go, e.size)
    model = PreisachModel.from_parameters(**PAPER, kappa=2.05, interpolation="none")
    ref = RelayGridReference(model.nodes, model.weights, "demagnetized")
    e_ref = e[: args.reference_samples]
    rates["reference"] = best_rate(lambda: (ref.reset("demagnetized"), ref.run(e_ref)),
                                   e_ref.size, repeats=1)
    print(f"{'engine':28s} {'M samples/s':>12s} {'x reference':>12s} {'target':>10s}")
    targets = {"none": 20e6, "linear": 10e6}
    for key, rate in rates.items():
        ratio = rate / rates["reference"]
        tgt = targets.get(key.split("/")[0])
        mark = "" if tgt is None else ("ok" if rate >= tgt and ratio >= 200 else "MISS")
        print(f"{key:28s} {rate / 1e6:12.2f} {ratio:12.0f} {mark:>10s}")


if __name__ == "__main__":
    main()
