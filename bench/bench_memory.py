"""Peak memory of a long ``simulate``: streamed levels (``keep="levels"``) vs every signal kept.

Issue 24's target: a 3600 s ``simulate`` with streamed levels under 300 MB peak, its levels
equal to the full run's.  Each figure is one A1 run on the paper plant (the default operating
point, 150 Hz at 2.5 kHz) in a fresh process; its peak resident set is that process's
``resource.getrusage(RUSAGE_SELF).ru_maxrss`` at the end (imports, the numba kernels, the
identification and the run).  A baseline process (imports and a 1 s run) gives the fixed
part; the full-signal runs at two lengths give the memory per simulated second, scaled to
3600 s beside the full 3600 s run itself.  The levels of each streamed run are compared with
the full run of the same length (same seed): every number of ``result.json`` but the
``signals`` record and the wall time.

Run: ``PYTHONPATH=src python bench/bench_memory.py [seconds]`` (default 3600; all figures of a
report come from one run of this script).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys


def _child(seconds: float, keep: str) -> None:
    import resource
    import time

    from piezoavc.simulation.runner import simulate

    t0 = time.perf_counter()
    res = simulate("A1", seconds=seconds, keep=keep)
    wall = time.perf_counter() - t0
    d = res.to_dict()
    sig = d.pop("signals")
    d["info"] = {k: v for k, v in d["info"].items()
                 if k not in ("wall_s", "signals_kept", "signals_kept_why")}
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # kB on Linux
    print(json.dumps({"peak_mb": peak, "wall_s": wall, "kept": sig["kept"],
                      "n_samples": sig["n_samples"], "result": d}))


def _run(seconds: float, keep: str) -> dict:
    out = subprocess.run([sys.executable, __file__, "--child", str(seconds), keep],
                         check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _diff(a, b, path="") -> list[str]:
    """The paths where two JSON values differ (NaN equals NaN)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return [p for k in sorted(set(a) | set(b), key=str)
                for p in _diff(a.get(k), b.get(k), f"{path}.{k}")]
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [p for i, (x, y) in enumerate(zip(a, b)) for p in _diff(x, y, f"{path}[{i}]")]
    same = a == b or (isinstance(a, float) and isinstance(b, float) and a != a and b != b)
    return [] if same else [path]


def main(seconds: float = 3600.0) -> None:
    short = seconds / 6
    _run(1.0, "all")  # warm: the numba cache of this checkout
    base = _run(1.0, "all")
    runs = {(t, k): _run(t, k) for t in (short, seconds) for k in ("levels", "all")}
    slope = ((runs[(seconds, "all")]["peak_mb"] - runs[(short, "all")]["peak_mb"])
             / (seconds - short))
    scaled = base["peak_mb"] + (runs[(short, "all")]["peak_mb"] - base["peak_mb"]) \
        * seconds / short
    print(f"A1 on the paper plant (150 Hz, 2.5 kHz), one process per run, peak RSS "
          f"(ru_maxrss); {os.cpu_count()} cores, load average (1 min) at the end: "
          f"{os.getloadavg()[0]:.2f}")
    print("| run | samples | kept | peak RSS (MB) | wall (s) | result vs the full run |")
    print("|---|---|---|---|---|---|")
    print(f"| 1 s baseline | {base['n_samples']} | all | {base['peak_mb']:.0f} | "
          f"{base['wall_s']:.1f} | - |")
    for t in (short, seconds):
        full = runs[(t, "all")]
        for k in ("all", "levels"):
            r = runs[(t, k)]
            d = _diff(full["result"], r["result"])
            same = ("-" if k == "all" else "identical (every field)" if not d
                    else f"{len(d)} fields differ: {', '.join(d[:4])}")
            print(f"| {t:g} s keep={k} | {r['n_samples']} | {r['kept']} | {r['peak_mb']:.0f} |"
                  f" {r['wall_s']:.1f} | {same} |")
    print(f"full signals: {1000 * slope:.0f} kB per simulated second ({short:g} s -> "
          f"{seconds:g} s); the {short:g} s full run scaled to {seconds:g} s: "
          f"{scaled:.0f} MB; streamed: {runs[(seconds, 'levels')]['peak_mb']:.0f} MB at "
          f"{seconds:g} s, {runs[(short, 'levels')]['peak_mb']:.0f} MB at {short:g} s")
    lv = runs[(seconds, "levels")]["result"]["level_db"]
    lf = runs[(seconds, "all")]["result"]["level_db"]
    print(f"levels at {seconds:g} s, dB re the off f0 (streamed / full): "
          + ", ".join(f"h{k} {lv[k]:.3f}/{lf[k]:.3f}" for k in lv))


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        _child(float(sys.argv[2]), sys.argv[3])
    else:
        main(*(float(a) for a in sys.argv[1:]))
