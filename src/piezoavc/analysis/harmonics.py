"""Harmonic levels on exact bins and band power (docs §10.5).

Levels are peak amplitudes ``2 |X_k| / N`` of a rectangular DFT over an integer number of
periods, so every harmonic of ``f0`` falls on a bin and no window is needed.  In dB they are
``20 log10(amplitude / reference)``; the reference is stated by the caller (``1 m/s^2`` or the
control-off fundamental).
"""

from __future__ import annotations

import math

import numpy as np

from piezoavc.errors import require

__all__ = ["band_amplitudes", "check_integer_periods", "db", "harmonic_amplitudes",
           "period_samples", "whole_periods",
           "spectrum_amplitude"]


def whole_periods(seconds: float, f0: float, fs: float) -> int:
    """Samples of the whole number of periods of ``f0`` closest to ``seconds`` (>= 1 period).

    With ``fs / f0`` rational (``p / q``) and ``seconds`` a multiple of ``q / f0`` the block
    holds exactly whole periods and the harmonic bins are exact; otherwise
    :func:`harmonic_amplitudes` fits the lines by least squares.
    """
    periods = max(1, int(round(float(seconds) * f0)))
    return max(1, int(round(periods * fs / f0)))


def period_samples(f0: float, fs: float, limit: int = 100_000) -> int:
    """Samples of the shortest block of whole periods of ``f0`` at ``fs`` (0: none <= limit)."""
    for b in range(1, limit + 1):
        per = b * f0 / fs
        if abs(per - round(per)) < 1e-9 and round(per) >= 1:
            return b
    return 0


def check_integer_periods(n_samples: int, f0: float, fs: float) -> int:
    """Number of periods in ``n_samples`` (ParameterError unless it is an integer)."""
    per = n_samples * f0 / fs
    require(abs(per - round(per)) < 1e-9 and round(per) >= 1, "n_samples", n_samples,
            f"an integer number of periods of f0={f0:g} Hz at fs={fs:g} Hz")
    return int(round(per))


def spectrum_amplitude(e: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray]:
    """One-sided amplitude spectrum ``(f, 2|X|/N)`` (DC and Nyquist as ``|X|/N``)."""
    e = np.asarray(e, dtype=float)
    n = e.size
    X = np.abs(np.fft.rfft(e)) / n
    X[1:] *= 2.0
    if n % 2 == 0:
        X[-1] /= 2.0
    return np.fft.rfftfreq(n, 1.0 / fs), X


def harmonic_amplitudes(e: np.ndarray, fs: float, f0: float, n_harmonics: int = 5) -> np.ndarray:
    """Peak amplitudes of harmonics ``1..n_harmonics`` of ``f0``, shape (n,).

    On a record of whole periods the amplitudes are read on exact DFT bins.  Otherwise (``fs /
    f0`` not rational with a small denominator, e.g. 137 Hz at 2.5 kHz) they are the least-
    squares amplitudes of ``DC + sum_k a_k cos(k w0 t) + b_k sin(k w0 t)`` over every harmonic
    below Nyquist; for an exactly periodic signal both give the line amplitudes.
    Harmonics at or above ``fs / 2`` are NaN.
    """
    e = np.asarray(e, dtype=float)
    per_f = e.size * f0 / fs
    if not (abs(per_f - round(per_f)) < 1e-9 and round(per_f) >= 1):
        return _ls_amplitudes(e, fs, f0, n_harmonics)
    per = int(round(per_f))
    _, X = spectrum_amplitude(e, fs)
    out = np.full(n_harmonics, np.nan)
    for k in range(1, n_harmonics + 1):
        b = k * per
        if b < X.size:
            out[k - 1] = X[b]
    return out


def _ls_amplitudes(e: np.ndarray, fs: float, f0: float, n_harmonics: int) -> np.ndarray:
    k_max = int(math.ceil(fs / 2 / f0)) - 1
    require(k_max >= 1, "f0", f0, f"< fs/2 = {fs / 2:g} Hz")
    require(e.size * f0 / fs >= 1.0 - 1e-9, "n_samples", e.size,
            f">= one period of f0={f0:g} Hz at fs={fs:g} Hz")
    t = np.arange(e.size) / fs
    ks = np.arange(1, k_max + 1)
    ph = 2 * math.pi * f0 * np.outer(t, ks)
    A = np.hstack([np.ones((e.size, 1)), np.cos(ph), np.sin(ph)])
    c = np.linalg.lstsq(A, e, rcond=None)[0]
    amp = np.hypot(c[1: k_max + 1], c[k_max + 1:])
    out = np.full(n_harmonics, np.nan)
    m = min(n_harmonics, k_max)
    out[:m] = amp[:m]
    return out


def band_amplitudes(e: np.ndarray, fs: float, f0: float, n_harmonics: int = 5,
                    half_width: float = 25.0) -> np.ndarray:
    """RMS-equivalent peak amplitude of the band ``k f0 +- half_width`` for k = 1..n.

    ``sqrt(sum over the band of (2|X_m|/N)^2)``: equal to the line amplitude for a pure line,
    larger when adaptation chatter spreads the residual into sidebands.
    """
    f, X = spectrum_amplitude(e, fs)
    out = np.full(n_harmonics, np.nan)
    for k in range(1, n_harmonics + 1):
        sel = np.abs(f - k * f0) <= half_width + 1e-9
        if np.any(sel) and k * f0 < fs / 2:
            out[k - 1] = math.sqrt(float(np.sum(X[sel] ** 2)))
    return out


def db(amplitude: np.ndarray | float, reference: float) -> np.ndarray:
    """``20 log10(amplitude / reference)`` with a floor at -400 dB (never -inf or NaN)."""
    a = np.maximum(np.abs(np.asarray(amplitude, dtype=float)), reference * 1e-20)
    return 20.0 * np.log10(a / reference)
