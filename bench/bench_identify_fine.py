"""Fine-grid P-E fit (not a test): the cost follows the data, not the grid (issue 24).

Prints every figure of the issue's Must-show line in one run, beside the machine load:

* the default P-E fit (``table="exact"``, record evaluation) at n = 51, 501, 1001: best of 3,
  wall and CPU (``time.process_time``) seconds; targets n = 501 <= 0.3 s, n = 1001 <= 1 s,
  and n = 1001 within 5x of n = 51 (CPU);
* the final model build (the whole exact Everett table and the model) vs the fit's
  evaluations (one evaluation, and all of them);
* the peak extra memory of the n = 1001 fit: the ``tracemalloc`` peak in this process, and
  ``ru_maxrss`` before and after the fit in a fresh subprocess; target < 500 MB;
* the parameters against the previous exact path (``everett_exact`` called per evaluation,
  its Gauss-Legendre nodes recomputed every time), in standard errors (target <= 0.1), and
  the fitted model's table against ``everett_exact`` on the whole grid (row chunks).

Run: ``PYTHONPATH=src python bench/bench_identify_fine.py``.
"""

from __future__ import annotations

import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import tracemalloc  # noqa: E402

import numpy as np  # noqa: E402

from piezoavc.hysteresis import PreisachModel  # noqa: E402
from piezoavc.hysteresis.weights import everett_exact, grid_nodes  # noqa: E402
from piezoavc.identification import fast_eval  # noqa: E402
from piezoavc.identification.fit import fit_preisach, simulate_periodic  # noqa: E402

E_MAX = 2.5e5
KAPPA = 1.8


def data() -> tuple[np.ndarray, np.ndarray]:
    """One noisy 60-sample period of a loop (off the paper's values), V/m and C/m^2."""
    truth = PreisachModel.from_parameters(0.05, 2.2e-8, 3.6e4, 0.55, -E_MAX, E_MAX, 51,
                                          kappa=KAPPA)
    E = E_MAX * np.sin(2 * np.pi * np.arange(60) / 60)
    rng = np.random.default_rng(0)
    P = simulate_periodic(truth, E)
    return E, P + 0.01 * np.std(P) * rng.standard_normal(P.size)


def timed(f, k: int = 3):
    """``(best wall s, best CPU s, last result)`` of ``k`` calls."""
    walls, cpus = [], []
    for _ in range(k):
        t0, c0 = time.perf_counter(), time.process_time()
        out = f()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return min(walls), min(cpus), out


class _PreviousExact:
    """The previous record path: ``everett_exact`` per evaluation (nodes recomputed)."""

    def __init__(self, alpha, beta, n_quad=64):
        self.a, self.b = alpha, beta

    def __call__(self, **kw):
        return everett_exact(self.a, self.b, **kw)


def previous_fit(E, P, n):
    saved = fast_eval.ExactEverett
    fast_eval.ExactEverett = _PreviousExact
    try:
        return fit_preisach((E, P), n=n, kappa=KAPPA)
    finally:
        fast_eval.ExactEverett = saved


def table_error(model) -> float:
    """max |table - everett_exact| over the grid, relative to the saturation polarization."""
    nodes = grid_nodes(model.e_min, model.e_max, model.n)
    f = model.everett_table
    err = 0.0
    kw = {k: model.parameters[k] for k in ("p_max", "chi", "e0", "c", "normalisation",
                                           "kappa")}
    for r in range(0, model.n, 64):  # row chunks: (64, n, 64) quadrature temporaries
        ref = everett_exact(nodes[r:r + 64, None], nodes[None, :], **kw)
        err = max(err, float(np.max(np.abs(f[r:r + 64] - ref))))
    return err / abs(model.saturation_polarization)


_RSS_CHILD = """
import os, resource, sys
os.environ.setdefault("NUMBA_NUM_THREADS", "1")
sys.path.insert(0, os.path.dirname(sys.argv[1]))
from bench_identify_fine import data
from piezoavc.identification.fit import fit_preisach
E, P = data()
fit_preisach((E, P), n=21, kappa=1.8)
r0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
fit_preisach((E, P), n=1001, kappa=1.8)
r1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(r0 / 1024.0, r1 / 1024.0)
"""


def peak_rss_mb() -> tuple[float, float]:
    """Peak resident set (MB) of a fresh process before and after an n = 1001 fit."""
    out = subprocess.run([sys.executable, "-c", _RSS_CHILD, os.path.abspath(__file__)],
                         capture_output=True, text=True, check=True, env=os.environ.copy())
    r0, r1 = (float(v) for v in out.stdout.strip().splitlines()[-1].split())
    return r0, r1


def main() -> None:
    load0 = os.getloadavg()
    E, P = data()
    fit_preisach((E, P), n=21, kappa=KAPPA)  # warm-up (numba compile)
    cpu = {}
    print(f"load average at start (1, 5, 15 min): {load0[0]:.2f} {load0[1]:.2f} "
          f"{load0[2]:.2f} on {os.cpu_count()} cores")
    for n, target in ((51, None), (501, 0.3), (1001, 1.0)):
        wall, cpu[n], fr = timed(lambda n=n: fit_preisach((E, P), n=n, kappa=KAPPA))
        _, _, fo = timed(lambda n=n: previous_fit(E, P, n), k=1)
        same = fr.parameters == fo.parameters
        # a parameter on its bound (c = 1) has no finite standard error: its difference alone
        dz = max(abs(fr.parameters[k] - fo.parameters[k]) / fo.standard_errors[k]
                 if np.isfinite(fo.standard_errors[k]) else
                 (0.0 if fr.parameters[k] == fo.parameters[k] else np.inf)
                 for k in fr.parameters)
        t_build, _, _ = timed(lambda fr=fr: PreisachModel.from_parameters(
            **fr.parameters, e_min=-E_MAX, e_max=E_MAX, n=n, kappa=KAPPA))
        t_eval, _, _ = timed(lambda: fast_eval.ExactEverett(
            np.linspace(-E_MAX, E_MAX, 240), np.full(240, -E_MAX))(**fr.parameters,
                                                                    kappa=KAPPA), k=20)
        tgt = f" (target <= {target} s)" if target else ""
        print(f"P-E fit n={n}: {wall:.3f} s wall{tgt}, {cpu[n]:.3f} s CPU; "
              f"{fr.n_evaluations} evaluations ({fr.fixed.get('evaluation')}); "
              f"parameters vs the previous exact path: {dz:.1e} standard errors "
              f"(target <= 0.1{'; bit-identical' if same else ''}); final model build "
              f"{t_build * 1e3:.1f} ms vs one evaluation {t_eval * 1e3:.2f} ms, "
              f"{fr.n_evaluations} evaluations "
              f"~{fr.n_evaluations * t_eval * 1e3:.0f} ms; model table vs everett_exact "
              f"{table_error(fr.model):.1e} of F_tot")
    print(f"CPU ratio n=1001 / n=51: {cpu[1001] / cpu[51]:.2f}x (target <= 5x)")
    tracemalloc.start()
    fit_preisach((E, P), n=1001, kappa=KAPPA)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    r0, r1 = peak_rss_mb()
    print(f"peak extra memory of the n=1001 fit: {peak / 1e6:.1f} MB (tracemalloc; target "
          f"< 500 MB); a fresh process's peak RSS {r0:.0f} MB after import and compile, "
          f"{r1:.0f} MB after the fit (+{r1 - r0:.1f} MB)")
    load1 = os.getloadavg()
    print(f"load average at end (1, 5, 15 min): {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")


if __name__ == "__main__":
    main()
