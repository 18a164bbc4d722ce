"""Linear sanity (issue 4): hysteresis off, exact H_hat -> A1 reaches the closed-form optimum.

Oracle: for a linear plant with FIR ``h`` and reference ``x = a_b`` (a sinusoid at w0), the
error vanishes iff ``W(e^{j w0 T}) = -1 / H(e^{j w0 T})``.  That fixes the projection of ``w``
onto span{cos(w0 l T), sin(w0 l T)} (the minimum-norm optimum, solved in closed form below);
the orthogonal part is invisible at w0 and LMS never moves it after the start-up transient.
"""

import math

import numpy as np
import pytest

from piezoavc.control.fxlms import FxLMS, FxLMSParams
from piezoavc.simulation.plant import Plant
from piezoavc.simulation.runner import simulate


@pytest.fixture(scope="module")
def linear_run():
    plant = Plant.paper(linear=True)
    h = plant.linear_fir(100)
    ctrl = FxLMS(h, FxLMSParams(n_taps=128, mu=0.05), name="A1")
    return h, simulate(ctrl, plant, seconds=4.0)


def test_a1_converges_to_closed_form_optimum(linear_run):
    h, res = linear_run
    w0T = 2 * math.pi * 150.0 / 2500.0
    taps = np.arange(128)
    c, s = np.cos(w0T * taps), np.sin(w0T * taps)
    H = np.sum(h * np.exp(-1j * w0T * np.arange(h.size)))
    target = -1.0 / H
    z = np.exp(-1j * w0T * taps)
    A = np.array([[np.sum(c * z).real, np.sum(s * z).real],
                  [np.sum(c * z).imag, np.sum(s * z).imag]])
    ab = np.linalg.solve(A, [target.real, target.imag])
    w_opt = ab[0] * c + ab[1] * s
    w = res.weights
    basis, _ = np.linalg.qr(np.column_stack([c, s]))
    w_proj = basis @ (basis.T @ w)
    assert np.linalg.norm(w_proj - w_opt) <= 1e-9 * np.linalg.norm(w_opt)
    assert abs(np.sum(w * z) - target) <= 1e-9 * abs(target)


def test_a1_linear_attenuation_at_least_60_db(linear_run):
    _, res = linear_run
    assert res.attenuation_db >= 60.0
    assert np.all(np.isfinite(res.e)) and np.all(np.isfinite(res.u))
