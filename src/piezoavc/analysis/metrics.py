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

