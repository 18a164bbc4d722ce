import numpy as np
import pytest

from piezoavc.analysis import loop_area
from piezoavc.analysis.harmonics import db, harmonic_amplitudes


def test_harmonic_amplitudes_recover_known_lines_on_exact_bins(rng):
    fs, f0 = 2500.0, 150.0  # 2500/150 is not an integer: 3 periods = 50 samples
    t = np.arange(2500) / fs  # 150 periods
    amps = np.array([1.0, 0.1, 0.03])
    phases = rng.uniform(-np.pi, np.pi, 3)
    x = 0.5 + sum(a * np.cos(2 * np.pi * (k + 1) * f0 * t + p)
                  for k, (a, p) in enumerate(zip(amps, phases, strict=True)))
    h = harmonic_amplitudes(x, fs, f0, 4)
    np.testing.assert_allclose(h[:3], amps, rtol=1e-10)
    assert h[3] < 1e-12
    np.testing.assert_allclose(db(h, h[0])[1], 20 * np.log10(0.1), rtol=1e-10)


def test_harmonic_amplitudes_fit_lines_on_a_record_without_whole_periods(rng):
    # 137 Hz at 2.5 kHz: no short block holds whole periods; least-squares lines instead
    fs, f0 = 2500.0, 137.0
    t = np.arange(2517) / fs
    amps = np.array([1.0, 0.05, 0.2])
    x = 0.3 + sum(a * np.sin(2 * np.pi * (k + 1) * f0 * t + rng.uniform(-3, 3))
                  for k, a in enumerate(amps))
    np.testing.assert_allclose(harmonic_amplitudes(x, fs, f0, 3), amps, rtol=1e-9)
    with pytest.raises(ValueError, match="n_samples"):
        harmonic_amplitudes(np.ones(10), 2500.0, 137.0)  # less than one period


def test_loop_area_of_an_ellipse():
    th = np.linspace(0, 2 * np.pi, 2001)[:-1]
    assert loop_area(3 * np.cos(th), 2 * np.sin(th)) == pytest.approx(6 * np.pi, rel=1e-5)
