"""Slow plain-numpy / scipy oracles of the hysteresis families, from the textbook equations.

They share no code with the compiled kernels (docs §16): the play operator and the
dead-zone superposition written as in Brokate and Sprekels / Kuhnen 2003 with numpy over
the plays, one Python iteration per sample; Bouc-Wen (Low and Guo 1995) and Coleman-Hodgdon
(1986) integrated by ``scipy.integrate.solve_ivp`` on their differential equations in the
input, segment by segment of the piecewise-linear input.  Use them on short records.
"""

from __future__ import annotations

import numpy as np

__all__ = ["bouc_wen_reference", "coleman_hodgdon_reference", "modified_pi_reference",
           "pi_reference"]


def pi_reference(r: np.ndarray, w: np.ndarray, u: np.ndarray, z0: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """PI operator: ``z_i = max(u - r_i, min(u + r_i, z_i))``, ``y = sum w_i z_i``.

    Returns ``(y, z)``: outputs (the units of ``w`` times ``u``) and final play outputs.
    """
    r = np.asarray(r, dtype=float)
    w = np.asarray(w, dtype=float)
    z = np.zeros(r.size) if z0 is None else np.array(z0, dtype=float)
    y = np.empty(len(u))
    for k, uk in enumerate(np.asarray(u, dtype=float)):
        z = np.maximum(uk - r, np.minimum(uk + r, z))
        y[k] = float(np.dot(w, z))
    return y, z


def _dead_zone_sum(d: np.ndarray, w: np.ndarray, x: float) -> float:
    """Kuhnen's superposition: ``dz_d(x) = max(x-d, 0)`` for d > 0, x for 0, ``min(x-d, 0)``."""
    total = 0.0
    for dj, wj in zip(d, w, strict=True):
        if dj > 0:
            total += wj * max(x - dj, 0.0)
        elif dj < 0:
            total += wj * min(x - dj, 0.0)
        else:
            total += wj * x
    return total


def modified_pi_reference(r, w, d_out, w_out, u, z0=None, d_in=(0.0,), w_in=(1.0,)
                          ) -> tuple[np.ndarray, np.ndarray]:
    """``y = S_out[H[S_in[u]]]`` with dead-zone superpositions ``S``; ``(y, z)``."""
    x = np.array([_dead_zone_sum(np.asarray(d_in), np.asarray(w_in), v) for v in u])
    h, z = pi_reference(r, w, x, z0)
    y = np.array([_dead_zone_sum(np.asarray(d_out), np.asarray(w_out), v) for v in h])
    return y, z


def _segments(rhs, u: np.ndarray, u0: float, v0: float, rtol: float) -> tuple[np.ndarray, float]:
    """Integrate ``dv/du = rhs(u, v, s)`` along the piecewise-linear input from ``(u0, v0)``."""
    from scipy.integrate import solve_ivp

    out = np.empty(len(u))
    v, last = v0, u0
    for k, uk in enumerate(np.asarray(u, dtype=float)):
        if uk != last:
            s = 1.0 if uk > last else -1.0
            sol = solve_ivp(lambda x, vv, s=s: [rhs(x, vv[0], s)], (last, uk), [v],
                            method="DOP853", rtol=rtol, atol=1e-30)
            v = float(sol.y[0, -1])
        out[k] = v
        last = uk
    return out, v


def bouc_wen_reference(d: float, alpha: float, beta: float, gamma: float, u: np.ndarray,
                       u0: float = 0.0, h0: float = 0.0, rtol: float = 1e-12
                       ) -> tuple[np.ndarray, float]:
    """Bouc-Wen, Low and Guo: ``h' = alpha d u' - beta|u'|h - gamma u'|h|``, ``x = d u - h``.

    In the input on a segment of direction ``s``: ``dh/du = alpha d - s beta h - gamma|h|``.
    Returns ``(x (m), final h (m))``.
    """
    h, h_end = _segments(lambda x, hh, s: alpha * d - s * beta * hh - gamma * abs(hh),
                         u, u0, h0, rtol)
    return d * np.asarray(u, dtype=float) - h, h_end


def coleman_hodgdon_reference(alpha: float, a: float, b: float, u: np.ndarray,
                              u0: float = 0.0, y0: float = 0.0, rtol: float = 1e-12
                              ) -> tuple[np.ndarray, float]:
    """Coleman-Hodgdon: ``y' = alpha|u'|(a u - y) + b u'``; ``(y (m), final y)``.

    In the input on a segment of direction ``s``: ``dy/du = s alpha (a u - y) + b``.
    """
    return _segments(lambda x, yy, s: s * alpha * (a * x - yy) + b, u, u0, y0, rtol)
