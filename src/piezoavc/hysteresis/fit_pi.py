"""Least-squares identification of Prandtl-Ishlinskii weights from a record (docs §16.7).

For fixed thresholds ``r_i`` the PI output ``y(k) = sum_i w_i z_i(k)`` is linear in the
weights, and the play outputs ``z_i(k)`` depend on the input alone.  So with the regressor
matrix ``Z[k, i] = play_{r_i}[u](k)`` (plus a column of ones for an offset) the weights are
the linear least-squares solution, bounded to ``w_i >= 0`` by default (a monotone,
invertible operator; ``scipy.optimize.lsq_linear``).  Thresholds default to Kuhnen's
uniform grid ``r_i = i / n * max|u - mid(u)|``, ``i = 0..n-1``.

The play outputs start from the relaxed state (input 0).  A record that starts elsewhere
is handled by ``skip``: after the input has swept a range wider than ``2 r_max`` every play
forgets its initial value, so fitting only the samples after ``skip`` removes the unknown
initial memory.

Standard errors are those of the unconstrained least-squares problem on the parameters
that are not at their bound (``sigma^2 (Z^T Z)^-1``, ``sigma^2`` the residual variance);
a weight at its bound gets NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from piezoavc.errors import require
from piezoavc.hysteresis._family import check_record, check_vector
from piezoavc.hysteresis.prandtl_ishlinskii import PIModel, PIParams, PIState, pi_run

__all__ = ["PIFit", "fit_pi", "play_matrix", "uniform_thresholds"]


def uniform_thresholds(u: np.ndarray, n_plays: int) -> np.ndarray:
    """Kuhnen's grid ``r_i = i / n * max|u - mid(u)|`` (V), ``i = 0..n-1``."""
    u = check_record(u)
    require(isinstance(n_plays, (int, np.integer)) and n_plays >= 1, "n_plays", n_plays,
            "an integer >= 1")
    half = 0.5 * float(np.ptp(u))
    require(half > 0.0, "u", "a constant record", "an input that varies")
    return half * np.arange(n_plays) / n_plays


def play_matrix(u: np.ndarray, thresholds: np.ndarray) -> np.ndarray:
    """``Z[k, i]``: the output (V) of the play of threshold ``r_i`` at sample ``k``.

    Computed by the compiled PI kernel with unit weights, one play at a time, from the
    relaxed state.
    """
    u = check_record(u)
    r = check_vector(thresholds, "thresholds")
    z = np.empty((u.size, r.size))
    col = np.empty(u.size)
    for i, ri in enumerate(r):
        pi_run(PIParams(np.array([ri]), np.ones(1)), PIState(np.zeros(1)), u, col)
        z[:, i] = col
    return z


@dataclass(frozen=True)
class PIFit:
    """A fitted PI operator and the statistics of the fit.

    Attributes
    ----------
    model
        The fitted :class:`PIModel` (thresholds V, weights m/V), relaxed state.
    offset
        Output offset, m (``y = PI[u] + offset``).
    stderr
        Standard errors of the weights (m/V; NaN for a weight at its bound).
    offset_stderr
        Standard error of the offset, m (NaN without an offset).
    rms
        Residual RMS over the fitted samples, m.
    nrmse
        ``rms / ptp(y)`` over the fitted samples.
    n_samples
        Number of fitted samples.
    """

    model: PIModel
    offset: float
    stderr: np.ndarray
    offset_stderr: float
    rms: float
    nrmse: float
    n_samples: int

    def predict(self, u: np.ndarray) -> np.ndarray:
        """The fitted operator's output (m) for ``u`` (V) from the relaxed state."""
        m = self.model.copy()
        m.reset()
        return m.run(u) + self.offset


def fit_pi(u: np.ndarray, y: np.ndarray, thresholds: np.ndarray | None = None, *,
           n_plays: int = 10, nonnegative: bool = True, offset: bool = True,
           skip: int = 0) -> PIFit:
    """Fit the weights of a PI operator to a voltage-displacement record.

    Parameters
    ----------
    u, y
        Input (V) and output (m) samples, 1-D, of one length.
    thresholds
        Play thresholds (V), ``r_0 = 0``, increasing; default :func:`uniform_thresholds`
        with ``n_plays``.
    nonnegative
        Bound the weights to ``>= 0`` (monotone loading, analytic inverse when
        ``w_0 > 0``); ``False`` fits them free.
    offset
        Fit an output offset too.
    skip
        Leading samples left out of the fit (they still drive the plays).

    Returns
    -------
    PIFit
    """
    from scipy.optimize import lsq_linear

    u = check_record(u, "u", "V")
    y = check_record(y, "y", "m")
    require(y.size == u.size, "y", f"{y.size} samples", f"{u.size} samples (as u)")
    r = uniform_thresholds(u, n_plays) if thresholds is None else thresholds
    model = PIModel(r, np.ones(np.size(r)))  # validates the thresholds
    r = model.thresholds
    require(isinstance(skip, (int, np.integer)) and 0 <= skip, "skip", skip, "an integer >= 0")
    n_par = r.size + int(offset)
    require(u.size - skip > n_par, "skip", skip,
            f"< {u.size - n_par} (more fitted samples than the {n_par} parameters)")
    z = play_matrix(u, r)[skip:]
    a = np.column_stack([z, np.ones(z.shape[0])]) if offset else z
    target = y[skip:]
    lower = np.full(n_par, 0.0 if nonnegative else -np.inf)
    if offset:
        lower[-1] = -np.inf
    # columns are in V, the target in m: scale the columns to unit RMS for the solver
    scale = np.sqrt(np.mean(a ** 2, axis=0))
    scale[scale == 0.0] = 1.0
    sol = lsq_linear(a / scale, target, bounds=(lower * scale, np.full(n_par, np.inf)),
                     method="bvls", lsmr_tol="auto")
    p = sol.x / scale
    resid = target - a @ p
    dof = max(target.size - n_par, 1)
    sigma2 = float(resid @ resid) / dof
    free = ~(np.isclose(p, 0.0, atol=0.0) & (lower == 0.0))
    se = np.full(n_par, np.nan)
    if np.any(free):
        af = a[:, free] / scale[free]
        cov = sigma2 * np.linalg.pinv(af.T @ af)
        se[free] = np.sqrt(np.diag(cov)) / scale[free]
    w = p[:r.size]
    rms = float(np.sqrt(np.mean(resid ** 2)))
    ptp = float(np.ptp(target))
    return PIFit(model=PIModel(r, w), offset=float(p[-1]) if offset else 0.0,
                 stderr=se[:r.size], offset_stderr=float(se[-1]) if offset else np.nan,
                 rms=rms, nrmse=rms / ptp if ptp > 0 else np.inf, n_samples=int(target.size))
