"""Per-sample Preisach entry points: ``PreisachModel.step`` and a user's ``@njit`` loop.

Issue 10, "Must show": ``PreisachModel.step`` <= 2 us per call from Python; a plain
``@numba.njit`` user loop around the documented kernel
(:func:`piezoavc.hysteresis.kernels.preisach_step`) within 2x of the internal loop.

One run prints, for the paper's 51x51 continuous model and a 150 Hz sine at 2.5 kHz with a
slowly varying amplitude (the input of ``bench_preisach.py``):

* ``PreisachModel.step`` from a Python loop, us per call (the fast path: a float in range),
  and the checked path (a one-element array) for comparison;
* ns per sample of: the bulk ``run`` (internal loop), the package's internal per-sample loop
  (an ``NO_REFCOUNT`` loop around the private inlined kernel, how plants and controllers
  call it), a plain-``njit`` user loop around the public kernel, and -- what a user could
  write before -- a plain-``njit`` loop around the private inlined kernel;
* the ratios.  Best of ``--repeats`` interleaved rounds (the machine is shared); compile
  time excluded.  Never fails; it only reports.

    python bench/bench_step.py [--samples N] [--calls N] [--repeats N]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
from numba import njit

from piezoavc._numba import NO_REFCOUNT
from piezoavc.hysteresis import PreisachModel, kernels
from piezoavc.hysteresis import _kernels as HK

PAPER = dict(p_max=0.063, chi=1.558e-8, e0=2.877e4, c=0.645, e_min=-2.5e5, e_max=2.5e5, n=51)


def signal(n_samples: int, fs: float = 2500.0) -> np.ndarray:
    t = np.arange(n_samples) / fs
    amp = 2.5e5 * (0.6 + 0.35 * np.sin(2 * np.pi * 0.3 * t))
    return amp * np.sin(2 * np.pi * 150.0 * t)


@njit
def user_loop(params, table, state, E, out):
    """What a user writes: plain njit around the public kernel."""
    for k in range(E.shape[0]):
        out[k] = kernels.preisach_step(params, table, state, E[k])


@njit
def user_loop_private(mode, e_min, inv_delta, n, nodes, table, f_tot, npos, nneg, nmass,
                      center, x, S, meta, E, out):
    """Before: plain njit around the private inlined kernel (reference counting inlined)."""
    for k in range(E.shape[0]):
        out[k] = HK.preisach_step(mode, e_min, inv_delta, n, nodes, table, f_tot, npos, nneg,
                                  nmass, center, x, S, meta, E[k])


@njit(**NO_REFCOUNT)
def internal_loop(mode, e_min, inv_delta, n, nodes, table, f_tot, npos, nneg, nmass, center,
                  x, S, meta, E, out):
    """The package's own per-sample use (plant_run-style: private option, inlined kernel)."""
    for k in range(E.shape[0]):
        out[k] = HK.preisach_step(mode, e_min, inv_delta, n, nodes, table, f_tot, npos, nneg,
                                  nmass, center, x, S, meta, E[k])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=1_000_000)
    ap.add_argument("--calls", type=int, default=200_000)
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"python {platform.python_version()}")
    m = PreisachModel.from_parameters(**PAPER, kappa=2.05, interpolation="linear")
    e = signal(args.samples)
    m.reset()
    ref = m.run(e)
    out = np.empty(e.size)
    params, table = kernels.params_of(m)
    kargs = m.kernel_args()
    cap = 4096

    def state():
        m.reset()
        return kernels.state_of(m, capacity=cap)

    def arrays():
        m.reset()
        return m.kernel_state(cap)

    loops = {
        "run (bulk, internal)": lambda: (m.reset(), m.run(e)),
        "internal per-sample loop": lambda: internal_loop(*kargs, *arrays(), e, out),
        "user njit loop, public kernel": lambda: user_loop(params, table, state(), e, out),
        "user njit loop, private kernel": lambda: user_loop_private(*kargs, *arrays(), e, out),
    }
    for name, fn in loops.items():  # compile and check
        fn()
        if name != "run (bulk, internal)":
            assert np.array_equal(out, ref), name
    calls = e[: args.calls].tolist()
    one = [np.array([v]) for v in calls[:20_000]]

    def fast_steps():
        m.reset()
        step = m.step
        for v in calls:
            step(v)

    def checked_steps():
        m.reset()
        step = m.step
        for v in one:
            step(v)

    best = {k: np.inf for k in [*loops, "step", "step (checked path)"]}
    for _ in range(args.repeats):
        for name, fn in loops.items():
            t0 = time.perf_counter()
            fn()
            best[name] = min(best[name], (time.perf_counter() - t0) / e.size)
        t0 = time.perf_counter()
        fast_steps()
        best["step"] = min(best["step"], (time.perf_counter() - t0) / len(calls))
        t0 = time.perf_counter()
        checked_steps()
        best["step (checked path)"] = min(best["step (checked path)"],
                                          (time.perf_counter() - t0) / len(one))
    m.reset()
    steps = np.array([m.step(v) for v in calls[:5000]])
    print(f"PreisachModel.step == run (5000 samples): {np.array_equal(steps, ref[:5000])}")
    print(f"PreisachModel.step: {best['step'] * 1e6:.2f} us per call (target <= 2 us); "
          f"checked path (1-element array): {best['step (checked path)'] * 1e6:.2f} us")
    bulk = best["run (bulk, internal)"]
    internal = best["internal per-sample loop"]
    print(f"{'loop (numba)':34s} {'ns/sample':>10s} {'x run':>7s} {'x internal step':>16s}")
    for name in loops:
        t = best[name]
        print(f"{name:34s} {t * 1e9:10.1f} {t / bulk:7.2f} {t / internal:16.2f}")
    print(f"user loop / internal loop: {best['user njit loop, public kernel'] / bulk:.2f}x of "
          f"run, {best['user njit loop, public kernel'] / internal:.2f}x of the internal "
          "per-sample loop (target <= 2x)")


if __name__ == "__main__":
    main()
