"""Scalar metrics of signals and loops."""

from __future__ import annotations

import numpy as np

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


def nrmse(measured: np.ndarray, model: np.ndarray) -> float:
    """RMS error normalised by the peak-to-peak range of ``measured`` (dimensionless)."""
    a = np.asarray(measured, dtype=float)
    b = np.asarray(model, dtype=float)
    require(a.shape == b.shape and a.size > 0, "measured, model", f"shapes {a.shape}, {b.shape}",
            "equal, non-empty shapes")
    span = float(np.ptp(a))
    require(span > 0, "measured", "a constant signal", "a signal with non-zero range")
    return float(np.sqrt(np.mean((a - b) ** 2)) / span)
