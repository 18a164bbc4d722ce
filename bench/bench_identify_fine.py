"""Fine-grid P-E fit timings (not a test): evaluation at the cost of the data vs table rebuild.

Targets (issue 12): the one-period P-E fit at n = 501 in <= 0.3 s and n = 1001 in <= 1 s,
with the same result as rebuilding the whole weight and Everett tables per evaluation
(``evaluation="table"``, the previous behaviour).

Run: ``PYTHONPATH=src python bench/bench_identify_fine.py``.
"""

from __future__ import annotations

import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from _timing import best_of  # noqa: E402

from piezoavc.hysteresis import PreisachModel  # noqa: E402
from piezoavc.identification.fit import fit_preisach, simulate_periodic  # noqa: E402


def main() -> None:
    truth = PreisachModel.from_parameters(0.05, 2.2e-8, 3.6e4, 0.55, -2.5e5, 2.5e5, 51,
                                          kappa=1.8)
    E = 2.5e5 * np.sin(2 * np.pi * np.arange(60) / 60)  # one period, 60 samples
    rng = np.random.default_rng(0)
    P = simulate_periodic(truth, E)
    P = P + 0.01 * np.std(P) * rng.standard_normal(P.size)
    fit_preisach((E, P), n=21, kappa=1.8)  # warm-up (numba compile)
    for n, target in ((51, None), (501, 0.3), (1001, 1.0)):
        t_new, fr = best_of(lambda n=n: fit_preisach((E, P), n=n, kappa=1.8))
        t_old, fo = best_of(lambda n=n: fit_preisach((E, P), n=n, kappa=1.8,
                                                    evaluation="table"), k=1)
        dz = max(abs(fr.parameters[k] - fo.parameters[k]) / fo.standard_errors[k]
                 for k in fr.parameters)
        tgt = f"; target <= {target} s" if target else ""
        print(f"P-E fit n={n}: {t_new:.3f} s ({fr.n_evaluations} evaluations, "
              f"{fr.fixed.get('evaluation')}) vs table rebuild {t_old:.3f} s "
              f"({t_old / t_new:.0f}x); parameters differ by {dz:.1e} standard errors{tgt}")


if __name__ == "__main__":
    main()
