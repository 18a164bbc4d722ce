"""The exact Everett table in O(n^2) and the fit's cached quadrature (issue 24).

Oracles: ``everett_exact`` (docs §8.3b, node by node) with many Gauss-Legendre points for
the table; ``everett_exact`` itself, bit for bit, for the fit's set-up-once evaluator; the
plain-numpy cell sums for the numba kernel.
"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from piezoavc.hysteresis import PreisachModel
from piezoavc.hysteresis._exact_table import exact_table, exact_table_reference
from piezoavc.hysteresis.weights import everett_exact, grid_nodes
from piezoavc.identification.fast_eval import ExactEverett
from piezoavc.identification.fit import fit_preisach, simulate_periodic

# off the paper's values; delta / e0 from 0.03 to 4 (the cell rule's hard end)
CASES = [
    (41, -1.6e5, 2.0e5, dict(p_max=0.03, chi=4e-8, e0=2.5e4, c=0.7, normalisation="infinite",
                             kappa=1.3)),
    (23, -3.0e5, 3.0e5, dict(p_max=0.08, chi=1e-8, e0=6.8e3, c=0.4, normalisation="infinite2",
                             kappa=0.7)),
    (61, -1.0e5, 1.0e5, dict(p_max=0.02, chi=3e-7, e0=1.1e5, c=0.9, normalisation="infinite",
                             kappa=2.0)),
]


@pytest.mark.parametrize("n, lo, hi, kw", CASES)
def test_table_equals_the_converged_everett_integral(n, lo, hi, kw):
    nodes = grid_nodes(lo, hi, n)
    truth = everett_exact(nodes[:, None], nodes[None, :], n_quad=256, **kw)
    f = exact_table(nodes, **kw)  # the numpy sums at this size (the kernel: below)
    # the cell rule converged: 1e-11 of the saturation polarization (measured <= 6e-13)
    np.testing.assert_allclose(f, truth, rtol=0, atol=1e-11 * truth[-1, 0])
    assert np.all(np.triu(f) == 0.0)


@pytest.mark.parametrize("n, lo, hi, kw", CASES)
def test_kernel_equals_the_numpy_cell_sums(n, lo, hi, kw):
    nodes = grid_nodes(lo, hi, n)
    f = exact_table(nodes, kernel=True, **kw)
    ref = exact_table_reference(nodes, **kw)
    # the same sums; only the order of the p^2 cell terms differs (rounding)
    np.testing.assert_allclose(f, ref, rtol=0, atol=1e-14 * ref[-1, 0])


def test_table_rejects_the_finite_normalisation():
    with pytest.raises(Exception, match="normalisation"):
        exact_table(grid_nodes(-1.0, 1.0, 5), p_max=0.05, chi=2e-8, e0=3e4, c=0.5,
                    normalisation="finite")


def test_fine_table_needs_no_quadrature_temporaries():
    nodes = grid_nodes(-2.5e5, 2.5e5, 801)
    kw = dict(p_max=0.04, chi=3e-8, e0=4e4, c=0.6, kappa=1.5)
    exact_table(grid_nodes(-2.5e5, 2.5e5, 11), kernel=True, **kw)  # compile outside
    tracemalloc.start()
    f = exact_table(nodes, kernel=True, **kw)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    # the (n, n) result and O(n p^2) tables; a node-by-node quadrature needs 64 (n, n) arrays
    assert peak < 2 * f.nbytes
    rows = slice(400, 420)  # spot-check a band of rows against the node-by-node integral
    ref = everett_exact(nodes[rows, None], nodes[None, :], **kw)
    np.testing.assert_allclose(f[rows], ref, rtol=0, atol=1e-11 * f[-1, 0])


def test_cached_evaluator_is_everett_exact_bit_for_bit(rng):
    a = rng.uniform(-2e5, 2e5, 257)
    b = rng.uniform(-2e5, 2e5, 257)
    ev = ExactEverett(a, b)
    for norm, e0, kappa in (("infinite", 2.2e4, 1.0), ("infinite2", 7e4, 2.3)):
        kw = dict(p_max=0.06, chi=1.7e-8, e0=e0, c=0.35, normalisation=norm, kappa=kappa)
        assert np.array_equal(ev(**kw), everett_exact(a, b, **kw))


def test_fitted_model_simulates_as_fitted(rng):
    truth = PreisachModel.from_parameters(0.04, 3e-8, 2.9e4, 0.62, -2e5, 2e5, 41, kappa=1.4)
    E = 1.9e5 * np.sin(2 * np.pi * np.arange(48) / 48)
    P = simulate_periodic(truth, E)
    P = P + 0.01 * np.std(P) * rng.standard_normal(P.size)
    fr = fit_preisach((E, P), n=301, kappa=1.4)
    assert fr.success and fr.fixed["table"] == "exact"
    y = simulate_periodic(fr.model, E)
    # the record evaluation (everett_exact at the nodes) and the model's O(n^2) table agree
    np.testing.assert_allclose(y - y.mean(), fr.signals["model"], rtol=0,
                               atol=1e-10 * np.ptp(y))
