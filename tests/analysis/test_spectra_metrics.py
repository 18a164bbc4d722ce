import numpy as np
import pytest

from piezoavc.analysis import harmonic_levels, loop_area, nrmse


def test_harmonic_levels_recover_known_lines_on_exact_bins(rng):
    fs, f0 = 2500.0, 150.0  # 2500/150 is not an integer: 3 periods = 50 samples
    t = np.arange(2517) / fs
    amps = np.array([1.0, 0.1, 0.03])
    phases = rng.uniform(-np.pi, np.pi, 3)
    x = 0.5 + sum(a * np.cos(2 * np.pi * (k + 1) * f0 * t + p)
                  for k, (a, p) in enumerate(zip(amps, phases, strict=True)))
    h = harmonic_levels(x, fs, f0, 4)
    assert h.n_periods == 150
    np.testing.assert_allclose(h.amplitude[:3], amps, rtol=1e-10)
    assert h.amplitude[3] < 1e-12
    assert h.mean == pytest.approx(0.5, rel=1e-12)
    np.testing.assert_allclose(h.relative_db()[1], 20 * np.log10(0.1), rtol=1e-10)


def test_harmonic_levels_reject_too_short_or_bad_input():
    with pytest.raises(ValueError, match="signal"):
        harmonic_levels(np.ones(10), 2500.0, 150.0)
    with pytest.raises(ValueError, match="n_harmonics"):
        harmonic_levels(np.ones(5000), 2500.0, 150.0, 9)
    with pytest.raises(ValueError, match="signal"):
        harmonic_levels(np.array([1.0, np.nan] * 100), 2500.0, 150.0)


def test_loop_area_of_an_ellipse():
    th = np.linspace(0, 2 * np.pi, 2001)[:-1]
    assert loop_area(3 * np.cos(th), 2 * np.sin(th)) == pytest.approx(6 * np.pi, rel=1e-5)


def test_nrmse_is_scale_free():
    a = np.sin(np.linspace(0, 7, 100))
    assert nrmse(a, a) == 0.0
    assert nrmse(10 * a, 10 * a + 0.2) == pytest.approx(nrmse(a, a + 0.02))
