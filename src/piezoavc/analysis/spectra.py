"""Harmonic levels of periodic signals on exact DFT bins.

A record that holds an integer number of periods of ``f0`` puts every harmonic
``k f0`` on a DFT bin, so no window is needed and the levels are exact
(spec §10.5): amplitude ``|X_k| = 2 |FFT[k m]| / N`` for ``m`` periods in ``N`` samples.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from piezoavc.errors import ParameterError, require, require_positive


@dataclass(frozen=True)
class HarmonicLevels:
    """Amplitudes and phases of the harmonics ``k f0``, ``k = 1..n_harmonics``.

    Attributes
    ----------
    f0
        Fundamental frequency, Hz.
    amplitude
        Peak amplitude of each harmonic, in the signal's unit, shape (n_harmonics,).
    phase
        Phase of each harmonic (cosine reference), rad.
    mean
        The DC component, in the signal's unit.
    n_periods
        Number of whole periods analysed.
    """

    f0: float
    amplitude: np.ndarray
    phase: np.ndarray
    mean: float
    n_periods: int

    def level_db(self, reference: float) -> np.ndarray:
        """``20 log10(amplitude / reference)`` in dB (``-inf`` for an exactly zero line)."""
        reference = require_positive("reference", reference)
        with np.errstate(divide="ignore"):
            return 20.0 * np.log10(self.amplitude / reference)

    def relative_db(self) -> np.ndarray:
        """Levels in dB relative to the fundamental."""
        return self.level_db(float(self.amplitude[0]))


def harmonic_levels(signal: np.ndarray, fs: float, f0: float,
                    n_harmonics: int = 5) -> HarmonicLevels:
    """Harmonic amplitudes of the last whole number of periods of ``signal``.

    Parameters
    ----------
    signal
        Samples, 1-D, any unit.
    fs
        Sampling rate, Hz.
    f0
        Fundamental, Hz; ``fs / f0`` need not be an integer, but the analysed
        record (the last ``m`` periods) must span an integer number of samples:
        the largest ``m`` with ``m fs / f0`` integral (to 1e-9) is used.
    n_harmonics
        Number of harmonics to report (below Nyquist).
    """
    x = np.asarray(signal, dtype=float)
    require(x.ndim == 1 and x.size > 0, "signal", f"shape {x.shape}", "a non-empty 1-D array")
    require(bool(np.all(np.isfinite(x))), "signal", "non-finite samples", "finite numbers")
    fs = require_positive("fs", fs)
    f0 = require_positive("f0", f0)
    require(isinstance(n_harmonics, (int, np.integer)) and n_harmonics >= 1, "n_harmonics",
            n_harmonics, "an integer >= 1")
    require(n_harmonics * f0 < fs / 2, "n_harmonics", n_harmonics,
            f"harmonics below Nyquist ({fs / 2:.6g} Hz), i.e. <= {int((fs / 2) // f0)}")
    samples_per_period = fs / f0
    m = int(np.floor(x.size / samples_per_period + 1e-9))
    while m > 0:
        n = m * samples_per_period
        if abs(n - round(n)) < 1e-9 * max(1.0, n):
            break
        m -= 1
    if m == 0:
        raise ParameterError(
            f"signal has {x.size} samples: allowed a record holding a whole number of periods "
            f"of f0={f0:.6g} Hz at fs={fs:.6g} Hz in an integer number of samples")
    n = int(round(m * samples_per_period))
    spec = np.fft.rfft(x[-n:]) / n
    bins = m * np.arange(1, n_harmonics + 1)
    amp = 2.0 * np.abs(spec[bins])
    return HarmonicLevels(f0=f0, amplitude=amp, phase=np.angle(spec[bins]),
                          mean=float(spec[0].real), n_periods=m)
