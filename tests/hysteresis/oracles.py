"""Independent slow evaluations of the Preisach operator for the tests.

:func:`memory_curve` keeps an explicit Python list of turning points, applies
the wiping-out rule after every sample and recomputes the whole Mayergoyz sum
each time (no prefix sums, no in-place stacks) with any Everett function ``F``.
It shares no code with the numba kernel.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import RegularGridInterpolator

E_MAX = 2.5e5
PAPER = dict(p_max=0.063, chi=1.558e-8, e0=2.877e4, c=0.645)


def push(points: list[float], v: float) -> list[float]:
    """Add the input ``v`` to the turning-point list ``points`` (``points[0]`` = base e_min)."""
    pts = list(points)
    if v == pts[-1]:
        return pts
    if len(pts) >= 2 and (v > pts[-1]) == (pts[-1] > pts[-2]):
        pts[-1] = v  # the monotone segment goes on
    else:
        pts.append(v)
    while len(pts) >= 4:
        rising = pts[-1] > pts[-2]
        if (rising and pts[-1] >= pts[-3]) or (not rising and pts[-1] <= pts[-3]):
            del pts[-3:-1]  # wiping-out of the pair (pts[-3], pts[-2])
        else:
            break
    return pts


def output(everett, f_tot: float, pts: list[float]) -> float:
    """``2 * sum(+-F(hi, lo)) - F_tot`` over the segments of ``pts``."""
    p_plus = 0.0
    for i in range(1, len(pts)):
        lo, hi = min(pts[i - 1], pts[i]), max(pts[i - 1], pts[i])
        p_plus += (1.0 if pts[i] > pts[i - 1] else -1.0) * float(everett(hi, lo))
    return 2.0 * p_plus - f_tot


def history_points(e_min: float, history) -> list[float]:
    pts = [e_min]
    for v in history:
        pts = push(pts, float(v))
    return pts


def memory_curve(everett, f_tot: float, starts: list[list[float]], inputs) -> np.ndarray:
    """Output after each input; ``starts`` are one or more turning-point lists (averaged)."""
    states = [list(s) for s in starts]
    out = np.empty(len(inputs))
    for k, v in enumerate(inputs):
        states = [push(s, float(v)) for s in states]
        out[k] = np.mean([output(everett, f_tot, s) for s in states])
    return out


def relay_everett(weights: np.ndarray, nodes: np.ndarray):
    """Everett function of the relay grid by explicit summation over hysterons."""
    w = np.tril(weights)
    a_grid = nodes[:, None]
    b_grid = nodes[None, :]

    def f(a: float, b: float) -> float:
        if a < b:
            return 0.0
        return float(np.sum(w[(a_grid <= a) & (b_grid >= b)]))

    return f


def linear_everett(table: np.ndarray, nodes: np.ndarray):
    """Everett function of the linear mode, built on scipy's bilinear interpolator.

    Square cells: ``RegularGridInterpolator`` on the table with a zero diagonal;
    cells cut by the diagonal: ``F = T[i+1, i] (a - b) / delta``.
    """
    t = np.tril(table, k=-1)
    interp = RegularGridInterpolator((nodes, nodes), t, method="linear")
    delta = nodes[1] - nodes[0]
    n = nodes.size

    def f(a: float, b: float) -> float:
        if a <= b:
            return 0.0
        ia = min(int(np.searchsorted(nodes, a, side="right")) - 1, n - 2)
        ib = min(int(np.searchsorted(nodes, b, side="right")) - 1, n - 2)
        if ia == ib:
            return float(t[ia + 1, ia] * (a - b) / delta)
        return float(interp([[a, b]])[0])

    return f


def demag_histories(nodes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two decaying-AC histories whose mean is the demagnetised state (docs §8.3).

    B: +a1, -a1, +a2, -a2, ..., 0 puts the anti-diagonal cells at -1; A (its mirror,
    starting from positive saturation) puts them at +1.  Amplitudes are all |node|.
    """
    amps = np.unique(np.abs(nodes))
    amps = amps[(amps > 0) & (amps <= min(-nodes[0], nodes[-1]))][::-1]
    hist_b = np.ravel(np.column_stack([amps, -amps]))
    hist_b = np.concatenate([hist_b, [0.0]])
    hist_a = np.concatenate([[nodes[-1]], -hist_b[:-1], [0.0]])
    return hist_a, hist_b
