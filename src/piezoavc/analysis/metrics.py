"""Scalar metrics of signals and loops: loop area, convergence time."""

from __future__ import annotations

import numpy as np

from piezoavc.analysis.harmonics import period_samples
from piezoavc.errors import require


def loop_area(x: np.ndarray, y: np.ndarray) -> float:
    """Signed area of the closed polygon ``(x, y)`` (shoelace formula), in x-unit * y-unit.

    For a P-E loop (E in V/m, P in C/m^2) this is the energy dissipated per unit
    volume and cycle, J/m^3; positive for a counter-clockwise loop.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    require(x.shape == y.shape and x.ndim == 1 and x.size >= 3, "x, y",
            f"shapes {x.shape}, {y.shape}", "two 1-D arrays of equal length >= 3")
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def convergence_time(e: np.ndarray, e_off: np.ndarray, *, fs: float, f0: float,
                     window: float = 0.1, tol_db: float = 3.0,
                     floor_db: float = -60.0) -> float:
    """Settling time of the adapting error level, s (NaN if there is no attenuation).

    The level of window ``j`` is ``L_j = 20 log10(rms(e_j) / rms(e_off_j))`` dB over windows of
    ``window`` s rounded up to whole disturbance periods (where ``f0/fs`` allows), clipped
    below at ``floor_db`` (deeper attenuation counts as converged).  With ``L_f`` the level of
    the last window, the convergence time is the start of the first window from which on every
    level stays within ``tol_db`` of ``L_f`` (so it is late by less than
    one window).  NaN when ``L_f > -tol_db`` (no attenuation).

    Parameters
    ----------
    e, e_off
        Error with control (adapting phase only) and without control, m/s^2, same length.
    fs, f0
        Sampling rate and disturbance frequency, Hz.
    window
        Window of the level, s.
    tol_db
        Settling band around the final level, dB.
    floor_db
        Levels below this count as this (dB re control off).
    """
    n = min(e.size, e_off.size)
    w = max(1, int(round(window * fs)))
    per = period_samples(f0, fs) if f0 > 0 else 0  # whole-period block, samples
    if 0 < per <= w:
        w = -(-w // per) * per
    m = n // w
    if m < 2:
        return float("nan")
    r_on = np.sqrt(np.mean(e[: m * w].reshape(m, w) ** 2, axis=1))
    r_off = np.sqrt(np.mean(e_off[: m * w].reshape(m, w) ** 2, axis=1))
    with np.errstate(divide="ignore", invalid="ignore"):
        lev = 20 * np.log10(r_on / r_off)
    lev = np.maximum(np.nan_to_num(lev, nan=0.0, neginf=floor_db), floor_db)
    final = lev[-1]
    if final > -tol_db:
        return float("nan")
    bad = np.nonzero(lev > final + tol_db)[0]
    j = 0 if bad.size == 0 else int(bad[-1]) + 1
    return float(j * w / fs)
