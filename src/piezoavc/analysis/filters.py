"""Digital Butterworth low-pass sections and second-order-section filtering (docs §10.4).

A2's reference filter (:func:`piezoavc.control.fxlms.reference_filter`) needs one 4th-order
Butterworth low-pass per operating point and one pass of its sections over two seconds of
the generator's output.  ``scipy.signal.butter`` / ``sosfilt`` do both, but importing
:mod:`scipy.signal` alone costs 1.3 s of every command's start-up (it loads
:mod:`scipy.stats`; measured in docs/measured.md), more than the simulation of a whole A2
run; so these two are here, with scipy's as their test oracles
(``tests/analysis/test_filters.py``: the same frequency response to 1e-12 and the same
output to 1e-12 relative).

Sections are rows ``[b0, b1, b2, a0, a1, a2]`` with ``a0 = 1`` (scipy's ``sos`` layout).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from piezoavc.errors import require

__all__ = ["butter_lowpass_sos", "sos_filter"]


def butter_lowpass_sos(order: int, f_c: float, fs: float) -> np.ndarray:
    """Digital Butterworth low-pass of ``order`` with its -3 dB corner at ``f_c`` Hz.

    The analog prototype's poles ``s_k = w_a exp(j pi (2k + order + 1) / (2 order))``
    (left half-plane), the corner pre-warped ``w_a = 2 fs tan(pi f_c / fs)`` rad/s, mapped
    by the bilinear transform ``z = (2 fs + s) / (2 fs - s)``; the ``order`` zeros at
    ``z = -1``.  One section per conjugate pole pair (and a first-order one for an odd
    order), each with unit gain at DC, the pairs ordered from the farthest to the closest
    to the unit circle (as ``scipy.signal.zpk2sos``).  Returns an ``(ceil(order / 2), 6)``
    array.
    """
    require(isinstance(order, int) and order >= 1, "order", order, "an integer >= 1")
    require(math.isfinite(fs) and fs > 0, "fs", fs, "> 0 Hz")
    require(math.isfinite(f_c) and 0 < f_c < fs / 2, "f_c", f_c, f"0 < f_c < fs/2 = {fs / 2:g} Hz")
    w_a = 2 * fs * math.tan(math.pi * f_c / fs)
    rows = []
    for k in range(order // 2):
        s = w_a * complex(math.cos(math.pi * (2 * k + order + 1) / (2 * order)),
                          math.sin(math.pi * (2 * k + order + 1) / (2 * order)))
        z = (2 * fs + s) / (2 * fs - s)
        a1, a2 = -2 * z.real, abs(z) ** 2
        g = (1 + a1 + a2) / 4  # unit DC gain: b(1) = a(1), b = g [1, 2, 1]
        rows.append([g, 2 * g, g, 1.0, a1, a2])
    if order % 2:
        z = (2 * fs - w_a) / (2 * fs + w_a)  # the real pole s = -w_a
        g = (1 - z) / 2
        rows.append([g, g, 0.0, 1.0, -z, 0.0])
    rows.sort(key=lambda r: r[5])  # |z|^2 of the pair: the farthest from the circle first
    return np.array(rows)


@njit(cache=True)
def _sos_run(sos, x, out):
    """Transposed direct form II, section after section, from zero state."""
    n_sec = sos.shape[0]
    z = np.zeros((n_sec, 2))
    for k in range(x.shape[0]):
        v = x[k]
        for i in range(n_sec):
            b0, b1, b2 = sos[i, 0], sos[i, 1], sos[i, 2]
            a1, a2 = sos[i, 4], sos[i, 5]
            y = b0 * v + z[i, 0]
            z[i, 0] = b1 * v - a1 * y + z[i, 1]
            z[i, 1] = b2 * v - a2 * y
            v = y
        out[k] = v


def sos_filter(sos: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``x`` (n,) through the second-order sections ``sos`` (m, 6) from rest.

    ``scipy.signal.sosfilt``'s result with its default zero initial state.
    """
    sos = np.ascontiguousarray(np.asarray(sos, dtype=float))
    require(sos.ndim == 2 and sos.shape[1] == 6 and bool(np.all(sos[:, 3] == 1.0)), "sos",
            f"<shape {sos.shape}>", "rows [b0, b1, b2, 1, a1, a2]")
    x = np.ascontiguousarray(np.asarray(x, dtype=float))
    out = np.empty_like(x)
    _sos_run(sos, x, out)
    return out
