"""Controller H's continuous-phase oscillator (``HarmonicParams(oscillator="continuous")``)."""

import numpy as np
import pytest

from piezoavc.control.harmonic import HarmonicController, HarmonicParams
from piezoavc.simulation.plant import DisturbedPlant, Plant
from piezoavc.simulation.runner import ClosedLoop


@pytest.fixture(scope="module")
def plant():
    return DisturbedPlant(Plant.paper(), f0=150.0, x0=1e-6)


def _run(plant, n, compiled=True, **kw):
    # alpha 0.5: the full Gauss-Newton step from the small-signal Jacobian overshoots on the
    # converged continuous plant (see control.harmonic.make_h)
    ctrl = HarmonicController(HarmonicParams(fs=plant.fs, **{"alpha": 0.5, **kw}))
    return ClosedLoop(plant.copy(), ctrl).run(n, compiled=compiled)


def test_continuous_equals_block_tables_when_the_block_holds_whole_periods(plant):
    # Same maths, phase from the sample counter instead of a table over one block: equal to
    # rounding (through identification, Gauss-Newton steps and the hysteretic plant).
    u_b, e_b = _run(plant, 2500)
    u_c, e_c = _run(plant, 2500, oscillator="continuous")
    np.testing.assert_allclose(e_c, e_b, rtol=0, atol=1e-9 * np.max(np.abs(e_b)))
    np.testing.assert_allclose(u_c, u_b, rtol=0, atol=1e-9 * np.max(np.abs(u_b)))


def test_continuous_streaming_equals_compiled_off_the_block_frequency(plant):
    u_c, e_c = _run(plant, 1500, f0=151.5, oscillator="continuous")
    u_s, e_s = _run(plant, 1500, compiled=False, f0=151.5, oscillator="continuous")
    np.testing.assert_allclose(e_s, e_c, rtol=0, atol=1e-12 * np.max(np.abs(e_c)))
    np.testing.assert_allclose(u_s, u_c, rtol=0, atol=1e-12 * np.max(np.abs(u_c)))


def test_continuous_command_is_the_oscillator_at_f0(plant):
    # frozen gains, no identification perturbation: u(n) = a1 cos(w n T) + b1 sin(w n T)
    f0, fs = 151.5, plant.fs
    c = HarmonicController(HarmonicParams(f0=f0, fs=fs, n_harmonics=1, n_error=1,
                                          oscillator="continuous"))
    c.theta[:] = [0.3, -0.2]
    c.freeze()
    u = np.array([c.step(0.0, 0.0) for _ in range(400)])
    n = np.arange(400)
    w = 2 * np.pi * f0 / fs
    np.testing.assert_allclose(u, 0.3 * np.cos(w * n) - 0.2 * np.sin(w * n), atol=1e-12)


def test_block_mode_rejects_a_frequency_without_whole_period_blocks():
    with pytest.raises(ValueError, match="oscillator='continuous'"):
        HarmonicParams(f0=151.5, block=50)
    p = HarmonicParams(f0=151.5, oscillator="continuous")
    assert p.block_samples == 50  # shortest block of at least three periods
    with pytest.raises(ValueError, match="oscillator"):
        HarmonicParams(oscillator="pll")
