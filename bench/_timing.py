"""Timing helper shared by the benchmarks (run them as ``python bench/NAME.py``)."""

import time


def best_of(f, k=3):
    """``(best wall time of k calls, s; the last result)``."""
    ts = []
    for _ in range(k):
        t0 = time.perf_counter()
        out = f()
        ts.append(time.perf_counter() - t0)
    return min(ts), out
