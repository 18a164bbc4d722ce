"""Preisach weighting surfaces and Everett tables (docs §§8.2-8.3b).

Conventions: a grid of ``n`` nodes ``e_k = e_min + k * delta``; the hysteron
(i, j) has up-threshold ``alpha_i = e_i`` and down-threshold ``beta_j = e_j``,
``i >= j``.  Weights ``w[i, j]`` are in C/m^2 (the cell's share of the
polarization swing: a relay switching from -1 to +1 adds ``2 * w[i, j]``).
The Everett table is ``C[i, j] = sum_{j <= j' <= i' <= i} w[i', j']``, the weight
of the triangle ``{beta_j <= beta <= alpha <= alpha_i}`` (zero for ``i < j``).
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

from piezoavc.errors import ParameterError, require, require_finite, require_positive

Normalisation = Literal["finite", "infinite", "infinite2"]
NORMALISATIONS: tuple[str, ...] = ("finite", "infinite", "infinite2")


def grid_nodes(e_min: float, e_max: float, n: int) -> np.ndarray:
    """Return the ``n`` equidistant threshold nodes on ``[e_min, e_max]`` in V/m."""
    e_min = require_finite("e_min", e_min)
    e_max = require_finite("e_max", e_max)
    require(isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n >= 2, "n", n,
            "an integer >= 2")
    require(e_min < e_max, "e_min", e_min, f"< e_max={e_max:.6g}")
    nodes = np.linspace(e_min, e_max, int(n))
    if e_min == -e_max:
        # exactly antisymmetric, so the anti-diagonal cells alpha + beta = 0 of the
        # demagnetised state (docs §8.3) are found by exact comparison
        half = int(n) // 2
        nodes[int(n) - half:] = -nodes[:half][::-1]
        if int(n) % 2:
            nodes[half] = 0.0
    return nodes


def everett_from_weights(w: np.ndarray) -> np.ndarray:
    """Everett table ``C`` from hysteron weights (lower triangle of ``w`` used).

    ``C[i, j] = sum_{i' <= i} sum_{j' >= j} tril(w)[i', j']``: a cumulative sum over
    ``alpha`` of a reverse cumulative sum over ``beta``.
    """
    w = np.tril(np.asarray(w, dtype=float))
    c = np.cumsum(np.cumsum(w[:, ::-1], axis=1)[:, ::-1], axis=0)
    return np.tril(c)


def weights_from_everett(c: np.ndarray) -> np.ndarray:
    """Inverse of :func:`everett_from_weights` (mixed second difference of ``C``)."""
    c = np.tril(np.asarray(c, dtype=float))
    n = c.shape[0]
    cp = np.zeros((n + 1, n + 1))
    cp[1:, :n] = c  # cp[i+1, j] = C[i, j]; C[-1, j] = 0 and C[i, n] = 0
    w = cp[1:, :n] - cp[:-1, :n] - cp[1:, 1:] + cp[:-1, 1:]
    return np.tril(w)


def _check_surface(p_max: float, chi: float, e0: float, c: float, kappa: float) -> None:
    require_positive("p_max", p_max)
    require_positive("chi", chi)
    require_positive("e0", e0)
    require_finite("c", c)
    require(0.0 <= c <= 1.0, "c", c, "0 <= c <= 1")
    require_positive("kappa", kappa)


def lorentz_width(p_max: float, chi: float) -> float:
    """Width ``w = 2 P_max / (pi chi)`` of the Lorentzian ``L`` in V/m (docs §8.2)."""
    return 2.0 * p_max / (math.pi * chi)


def gaussian_integral(e0: float) -> float:
    """``I_G = int_0^inf exp(-((E_c - E0)/E0)^2) dE_c = E0 sqrt(pi)/2 (1 + erf 1)``.

    ``math.erf``: correctly rounded here (2.5e-17 from erf(1); scipy.special's is 8.6e-17
    off, one ulp), and importing scipy.special cost every command 0.15 s of start-up.
    """
    return e0 * math.sqrt(math.pi) / 2.0 * (1.0 + math.erf(1.0))


def parametric_weights(
    nodes: np.ndarray,
    *,
    p_max: float,
    chi: float,
    e0: float,
    c: float,
    normalisation: Normalisation = "infinite",
    kappa: float = 1.0,
) -> np.ndarray:
    """Hysteron weights of the parameterised surface, eqs. (15)-(16), docs §8.3.

    Parameters
    ----------
    nodes
        Grid nodes in V/m (equidistant).
    p_max
        Surface amplitude ``P_max`` in C/m^2.
    chi
        Initial polarisation rate in F/m (sets the Lorentzian width).
    e0
        Centre and width of the coercive-field Gaussian in V/m.
    c
        Reversible/irreversible split ``c_w`` (0..1): the diagonal carries ``1 - c``.
    normalisation
        ``"finite"`` (as printed: normalised by the discrete sums), ``"infinite"``
        (analytic normalisation over the infinite plane, off-diagonal cell area
        ``delta^2 / 2`` in (E_i, E_c) coordinates) or ``"infinite2"`` (cell area
        ``delta^2``, the Jacobian slip).  Spec §8.3, §8.4.
    kappa
        Amplitude factor applied to all weights (docs §8.4, recommended default
        chosen so that ``P_pres(E_max) = beta E_max``).

    Returns
    -------
    numpy.ndarray
        ``w[i, j]`` in C/m^2, shape (n, n), zero above the diagonal.
    """
    _check_surface(p_max, chi, e0, c, kappa)
    require(normalisation in NORMALISATIONS, "normalisation", normalisation,
            f"one of {NORMALISATIONS}")
    nodes = np.asarray(nodes, dtype=float)
    delta = nodes[1] - nodes[0]
    width = lorentz_width(p_max, chi)
    alpha = nodes[:, None]
    beta = nodes[None, :]
    e_int = 0.5 * (alpha + beta)
    e_c = 0.5 * (alpha - beta)
    lor = 1.0 / (1.0 + (e_int / width) ** 2)
    gauss = np.exp(-(((e_c - e0) / e0) ** 2))
    lower = np.tril(np.ones_like(lor, dtype=bool), k=-1)
    l_diag = 1.0 / (1.0 + (nodes / width) ** 2)
    irr = np.where(lower, gauss * lor, 0.0)
    if normalisation == "finite":
        w_diag = p_max * (1.0 - c) * l_diag / l_diag.sum()
        total = irr.sum()
        if total <= 0.0:
            raise ParameterError("e0 leaves no irreversible weight on this grid: allowed e0 "
                                 "comparable to the grid spacing or larger")
        w_off = p_max * c * irr / total
    else:
        w_diag = p_max * (1.0 - c) * l_diag * delta / (math.pi * width)
        area = delta**2 / 2.0 if normalisation == "infinite" else delta**2
        w_off = p_max * c * irr * area / (math.pi * width * gaussian_integral(e0))
    w = w_off
    w[np.diag_indices_from(w)] = w_diag
    return kappa * w


def everett_exact(
    alpha: np.ndarray,
    beta: np.ndarray,
    *,
    p_max: float,
    chi: float,
    e0: float,
    c: float,
    normalisation: Literal["infinite", "infinite2"] = "infinite",
    kappa: float = 1.0,
    n_quad: int = 64,
) -> np.ndarray:
    """Everett function of the continuous parameterised surface, docs §8.3b.

    ``F(alpha, beta)`` is the weight of the triangle ``{beta <= b <= a <= alpha}``,
    in C/m^2, for the N-infinite densities (line density on the diagonal and the
    areal density of eq. 16).  The irreversible part is a 1-D Gauss-Legendre
    integral over the coercive field; ``int L dE_i = w arctan(E_i / w)`` is analytic.
    Zero where ``alpha <= beta``.
    """
    _check_surface(p_max, chi, e0, c, kappa)
    require(normalisation in ("infinite", "infinite2"), "normalisation", normalisation,
            "'infinite' or 'infinite2' (the exact Everett function needs an analytic density)")
    a, b = np.broadcast_arrays(np.asarray(alpha, float), np.asarray(beta, float))
    width = lorentz_width(p_max, chi)
    half = np.maximum(0.5 * (a - b), 0.0)
    f_rev = p_max * (1.0 - c) / math.pi * (np.arctan(a / width) - np.arctan(b / width))
    xg, wg = np.polynomial.legendre.leggauss(n_quad)
    # E_c = half * (xg + 1) / 2 on [0, half]
    ec = half[..., None] * 0.5 * (xg + 1.0)
    jac = half[..., None] * 0.5
    gauss = np.exp(-(((ec - e0) / e0) ** 2))
    inner = width * (np.arctan((a[..., None] - ec) / width)
                     - np.arctan((b[..., None] + ec) / width))
    integral = np.sum(wg * jac * gauss * inner, axis=-1)
    factor = 1.0 if normalisation == "infinite" else 2.0
    f_irr = factor * p_max * c * integral / (math.pi * width * gaussian_integral(e0))
    return np.where(a > b, kappa * (f_rev + f_irr), 0.0)
