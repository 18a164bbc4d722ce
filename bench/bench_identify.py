"""Identification timings (not a test): one-period P-E fit, stack fit, FORC.

Targets (issue 3): the one-period 150 Hz P-E fit under 2 s and the stack-coefficient fit under
5 s on one core.  Run: ``PYTHONPATH=src python bench/bench_identify.py``.
"""

from __future__ import annotations

import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from _timing import best_of  # noqa: E402

from piezoavc.actuator import StackActuator, paper_hysteresis  # noqa: E402
from piezoavc.identification import average_cycles, fit_preisach, fit_stack, synthesize  # noqa: E402
from piezoavc.identification.fit import simulate_periodic  # noqa: E402
from piezoavc.identification.forc import fit_forc, synthesize_forc  # noqa: E402


def main() -> None:
    truth = paper_hysteresis()
    grid = {"e_min": -2.5e5, "e_max": 2.5e5, "n": 51}
    E = 2.5e5 * np.sin(2 * np.pi * np.arange(60) / 60)  # one period, 150 Hz at 9 kHz
    rng = np.random.default_rng(0)
    P = simulate_periodic(truth, E)
    P = P + 0.01 * np.std(P) * rng.standard_normal(P.size)
    fit_preisach((E, P), **grid)  # warm-up (numba compile)
    t, fr = best_of(lambda: fit_preisach((E, P), **grid))
    print(f"P-E fit, one period 150 Hz x 60 samples, 1 % noise: {t:.3f} s "
          f"({fr.n_evaluations} model evaluations, NRMSE {fr.nrmse:.3%}; target < 2 s)")
    s = synthesize(StackActuator.paper(), noise=0.01, n_cycles=8, seed=5)
    t_avg, cyc = best_of(lambda: average_cycles(s.measurement()))
    print(f"measurement validation + cycle averaging (8 cycles): {t_avg:.3f} s")
    t, fr = best_of(lambda: fit_stack(cyc, truth))
    print(f"stack-coefficient fit (7 + 2 parameters), 1 % noise: {t:.3f} s "
          f"(NRMSE {fr.nrmse:.3%}, linear {fr.metrics['nrmse_linear']:.3%}; target < 5 s)")
    m = synthesize_forc(truth, noise=0.01, seed=2).measurement()
    t, fr = best_of(lambda: fit_forc(m), k=1)
    print(f"FORC identification n=51 with GCV smoothing: {t:.3f} s")
    t, fr = best_of(lambda: fit_forc(m, smoothing=1.0))
    print(f"FORC identification n=51, fixed smoothing: {t:.3f} s")


if __name__ == "__main__":
    main()
