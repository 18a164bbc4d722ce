"""Paper Fig. 15: A1's weights are a pure f0 sinusoid; A2's are multi-harmonic."""

import numpy as np
import pytest

from piezoavc.simulation.plant import Plant
from piezoavc.simulation.runner import simulate


def _outside_f0_fraction(w: np.ndarray, f0: float = 150.0, fs: float = 2500.0) -> float:
    """Energy share of ``w`` outside span{cos(w0 l), sin(w0 l)} (least-squares projection)."""
    lag = np.arange(w.size)
    basis = np.column_stack([np.cos(2 * np.pi * f0 / fs * lag), np.sin(2 * np.pi * f0 / fs * lag)])
    coef, *_ = np.linalg.lstsq(basis, w, rcond=None)
    return float(np.sum((w - basis @ coef) ** 2) / np.sum(w**2))


@pytest.mark.parametrize("interpolation", ["linear", "none"])
def test_a1_weights_are_a_pure_f0_sinusoid(interpolation):
    res = simulate("A1", Plant.paper(interpolation=interpolation), seconds=2.0, seed=0)
    assert _outside_f0_fraction(res.weights) < 1e-12


def test_a2_weights_are_multi_harmonic():
    res = simulate("A2", Plant.paper(), seconds=2.0, seed=0)
    assert _outside_f0_fraction(res.weights) > 1e-3
