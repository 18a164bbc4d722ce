"""Per-sample controller cost in streaming mode (A2 and H on the rig) against T = 400 us.

Prints figures and ratios; never fails.  ``--paced SECONDS`` also runs the paced loop.
Usage: ``PYTHONPATH=src python bench/bench_realtime.py [--paced 60]``.
"""

import sys
import time

import numpy as np

from piezoavc.realtime import RealtimeRunner, VirtualRigBackend
from piezoavc.simulation.rig import Rig, rig_controller
from piezoavc.simulation.runner import ClosedLoop

T = 1 / 2500.0


def per_sample_cost(name: str, n: int = 25_000) -> np.ndarray:
    ctrl = rig_controller(name, Rig(seed=0), seed=0)  # path identified on the rig
    rig = Rig(seed=0)
    _, e = ClosedLoop(rig, ctrl.copy()).run(n)  # realistic error samples
    x = rig.reference(n)
    for _ in range(50):
        ctrl.copy().step(0.0, 0.0)  # compile
    out = np.empty(n)
    step = ctrl.step
    for k in range(n):
        t = time.perf_counter()
        step(x[k], e[k])
        out[k] = time.perf_counter() - t
    return out


def main() -> None:
    print("streaming controller cost per sample (rig units, 10 s of samples)")
    for name in ("A1", "A2", "H", "INV"):
        c = per_sample_cost(name)
        print(f"  {name}: mean {c.mean() * 1e6:.2f} us, p99 {np.percentile(c, 99) * 1e6:.2f} us, "
              f"max {c.max() * 1e6:.1f} us  -> {100 * c.mean() / T:.2f} % of T (target < 5 %)")
    if "--paced" in sys.argv:
        secs = float(sys.argv[sys.argv.index("--paced") + 1])
        for name in ("A2", "H"):
            rig = Rig(seed=0)
            be = VirtualRigBackend(rig, block=10, paced=True)
            ctrl = rig_controller(name, rig, latency=be.latency, seed=0)
            log = RealtimeRunner(be, ctrl, handle_signals=True).run(secs)
            t = log.timing()
            print(f"  paced {name} {secs:g} s: missed {log.missed} of {log.info['n_blocks']} "
                  f"blocks; controller per block mean {t['block_mean_s'] * 1e6:.0f} us, p99 "
                  f"{t['block_p99_s'] * 1e6:.0f} us, max {t['block_max_s'] * 1e6:.0f} us; "
                  f"max lateness {log.lateness.max() * 1e3:.2f} ms (negative = slack)")


if __name__ == "__main__":
    main()
