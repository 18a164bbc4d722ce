"""The equivalent loop's step limit of FxLMS with a sinusoidal reference (docs §10.3.2).

Two oracles, neither of which uses :func:`piezoavc.control.path.loop_step_limit`'s
frequency-grid method: the closed-loop poles themselves (the roots of the characteristic
polynomial, scanned over the step), and the textbook FxLMS of ``numpy_reference`` run on a
linear FIR plant on both sides of the limit.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy_reference import NumpyFxLMS
from scipy import signal

from piezoavc.control.fxlms import default_taps
from piezoavc.control.path import LOOP_MARGIN, PathModel, loop_step_limit, normalised_step


def _resonant_path(fs: float, f_p: float, zeta: float, delay: int, n: int) -> np.ndarray:
    """An acceleration-like path: ``s^2 / (s^2 + 2 zeta w s + w^2)`` at ``f_p`` Hz after
    ``delay`` samples, as ``n`` FIR taps."""
    w = 2 * math.pi * f_p
    b, a = signal.bilinear([1.0, 0.0, 0.0], [1.0, 2 * zeta * w, w * w], fs)
    imp = np.zeros(n)
    imp[delay] = 1.0
    return signal.lfilter(b, a, imp)


def _pole_radius(h: np.ndarray, f0: float, fs: float, mu_bar: float) -> float:
    """Largest closed-loop pole radius of the averaged FxLMS loop, from its polynomial."""
    w0 = 2 * math.pi * f0 / fs
    h0 = np.sum(h * np.exp(-1j * w0 * np.arange(h.size)))
    a, phi = abs(h0), np.angle(h0)
    hn = np.convolve(h, [0.0, math.cos(w0 - phi), -math.cos(phi)])
    c = np.zeros(hn.size)
    c[:3] = [1.0, -2 * math.cos(w0), 1.0]
    c = c + (mu_bar / a) * hn  # ascending in q = 1/z: z^(m) c(1/z) is c read descending
    return float(np.max(np.abs(np.roots(c))))


def _scanned_limit(h: np.ndarray, f0: float, fs: float, guess: float) -> float:
    """First unstable step on a log scan around ``guess``, refined by bisection."""
    grid = guess * np.logspace(-3, 3, 121)
    stable = [_pole_radius(h, f0, fs, m) < 1.0 for m in grid]
    assert stable[0], "the loop must be stable at a small step"
    j = stable.index(False)
    lo, hi = grid[j - 1], grid[j]
    for _ in range(30):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if _pole_radius(h, f0, fs, mid) < 1.0 else (lo, mid)
    return lo


@settings(max_examples=12, deadline=None, derandomize=True)
@given(fs=st.sampled_from([1000.0, 3200.0, 8000.0, 20000.0]),
       f0_frac=st.floats(0.004, 0.08), fp_frac=st.floats(0.03, 0.4),
       zeta=st.floats(0.02, 0.2), delay=st.integers(0, 3), n=st.integers(30, 70))
def test_the_grid_limit_is_where_a_closed_loop_pole_reaches_the_unit_circle(
        fs, f0_frac, fp_frac, zeta, delay, n):
    f0 = f0_frac * fs
    h = _resonant_path(fs, fp_frac * fs, zeta, delay, n)
    lim = loop_step_limit(PathModel(h, fs, {}), f0)
    assert math.isfinite(lim) and lim > 0
    ref = _scanned_limit(h, f0, fs, lim)
    assert abs(lim - ref) <= 0.02 * ref, (lim, ref)


def _run(h: np.ndarray, f0: float, fs: float, mu_bar: float, seconds: float) -> np.ndarray:
    """The textbook FxLMS (exact model) against the FIR plant ``h``; the error, m/s^2."""
    c = NumpyFxLMS(h, n_taps=default_taps(f0, fs), mu=mu_bar)
    n = int(seconds * fs)
    t = np.arange(n) / fs
    x, d = np.sin(2 * math.pi * f0 * t), 0.3 * np.sin(2 * math.pi * f0 * t + 1.0)
    ubuf, e_prev, e = np.zeros(h.size), 0.0, np.empty(n)
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(n):
            ubuf = np.roll(ubuf, 1)
            ubuf[0] = c.step(x[k], e_prev)
            e[k] = e_prev = d[k] + h @ ubuf
    return e


def test_fxlms_converges_below_the_limit_and_diverges_above_it_where_the_peak_cap_allows():
    # a path peaking at 300 Hz, f0 = 50 Hz, fs = 8 kHz: the resonator's skirt meets the
    # peak long before the per-sample cap |H(f0)| / max|H| binds
    fs, f0 = 8000.0, 50.0
    h = _resonant_path(fs, 300.0, 0.05, 2, 400)
    path = PathModel(h, fs, {})
    lim = loop_step_limit(path, f0)
    cap = abs(path.response(f0)[0]) / path.peak_gain()
    assert cap > 2 * lim  # the old cap alone would have allowed a diverging step
    period = int(round(fs / f0))
    for factor, converges in ((0.7, True), (1.4, False)):
        e = _run(h, f0, fs, factor * lim, 1.5)
        first = np.sqrt(np.mean(e[:5 * period] ** 2))
        last = np.sqrt(np.mean(e[-5 * period:] ** 2))
        if converges:
            assert last < 0.1 * first, (factor, first, last)
        else:
            assert not last < 10 * first, (factor, first, last)
    # the default step takes the lower bound, with the margin, and says which bound it was
    mu, info = normalised_step(path, f0, fs=fs, time_constant=1e-3, margin=1.0)
    assert mu == info["mu_loop"] == LOOP_MARGIN * lim and info["stability_bound"] == "loop"
    assert info["cap_binds"]


def test_the_limit_scales_with_the_share_of_a_multi_line_reference():
    fs, f0 = 3200.0, 90.0
    path = PathModel(_resonant_path(fs, 600.0, 0.05, 1, 200), fs, {})
    assert math.isclose(loop_step_limit(path, f0, share=0.25),
                        4 * loop_step_limit(path, f0), rel_tol=1e-12)
