"""Time-domain FxLMS controllers A1 and A2 (spec §10.2-10.4, paper eqs. 35-39).

``A1``
    Single-frequency reference ``x(n) = a_b(n)`` (the base acceleration), FIR ``w`` of
    ``n_W`` taps, filtered reference ``r = H_hat * x`` with the identified FIR ``H_hat``
    (spec §10.3).
``A2``
    Multi-harmonic reference ``x_h(n)`` from the *harmonic generator*: an independent copy of
    the nonlinear plant (own demagnetised Preisach state) driven by
    ``u_g = U_g a_b / (w0^2 X0)``, its free-end acceleration rescaled to the amplitude of
    ``a_b`` (spec §10.4).  Adaptation with the real gain ``G`` of eq. (39),
    ``w <- w - 2 mu G x_h e``.  Variants (``variant=``):

    * ``"delayed"`` (default, spec "A2-d"): ``G x_h(n-1)``, i.e. a secondary-path model
      ``G z^-1``.  The causal second difference lags the k-th harmonic by ``k w0 T``; a
      delay-free real gain is stable only below ``fs/4`` and the generator output contains all
      harmonics and aliased lines, so
    * ``"literal"``: ``G x_h(n)`` as printed; this diverges (spec §10.4) and is kept to show it.

Both are :class:`FxLMS` instances: A2 is FxLMS with reference = generator output and
``H_hat = [0, G]`` (or ``[G]``), so one kernel serves both.

Step size (the CLI's ``--mu``): the *normalised* step ``mu_bar``; the update uses
``mu = mu_bar / (|r|^2 + eps)`` with ``|r|^2`` the energy of the ``n_W`` filtered-reference
samples in the update, so ``mu_bar = 0.05`` is the spec's default
``mu = 0.05 / (n_W mean(r^2))`` (spec §10.3, §12.11).  With ``normalised=False`` ``mu`` is used
as given (units (V/(m/s^2)) / (m/s^2)^2 ...).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from piezoavc.control import _kernels as K
from piezoavc.control.base import ArrayStateMixin, register
from piezoavc.errors import require, require_finite
from piezoavc.hysteresis import _kernels as HK

__all__ = ["FxLMS", "FxLMSParams", "make_a1", "make_a2"]


@dataclass(frozen=True)
class FxLMSParams:
    """FxLMS options.

    Parameters
    ----------
    n_taps
        Control filter length ``n_W`` (paper: 128).
    mu
        Step size: normalised ``mu_bar`` (default 0.05) or raw when ``normalised=False``.
    leak
        Leakage ``gamma``: ``w <- (1 - mu gamma) w - mu r e`` (0: none).
    normalised
        Normalise the step by the filtered-reference energy.
    eps
        Regulariser of the normalisation, (m/s^2)^2.
    """

    n_taps: int = 128
    mu: float = 0.05
    leak: float = 0.0
    normalised: bool = True
    eps: float = 1e-12

    def __post_init__(self) -> None:
        require(isinstance(self.n_taps, int) and self.n_taps >= 1, "n_taps", self.n_taps,
                "an integer >= 1")
        mu = require_finite("mu", self.mu)
        require(mu >= 0, "mu", mu, ">= 0")
        require(require_finite("leak", self.leak) >= 0, "leak", self.leak, ">= 0")
        require(require_finite("eps", self.eps) >= 0, "eps", self.eps, ">= 0")


class FxLMS(ArrayStateMixin):
    """Filtered-reference LMS controller (streaming; see :mod:`piezoavc.control.base`).

    Parameters
    ----------
    h
        Secondary-path FIR ``H_hat`` (m/s^2)/V used to filter the reference.
    params
        :class:`FxLMSParams`.
    generator
        Optional harmonic-generator plant (a :class:`~piezoavc.simulation.plant.Plant`);
        when given the reference entering the filter is
        ``generator_scale * generator.step(generator_gain * x)``.
    generator_gain, generator_scale
        V per (m/s^2) of reference, and the rescaling of the generator's acceleration (-).
    name
        Registry name (``"A1"``, ``"A2"``).
    """

    _state_names = ("w", "xbuf", "rbuf", "st", "gX", "gS", "gM", "gZ")

    def __init__(self, h: np.ndarray, params: FxLMSParams = FxLMSParams(), *,
                 generator=None, generator_gain: float = 0.0, generator_scale: float = 1.0,
                 name: str = "fxlms", info: dict | None = None) -> None:
        h = np.ascontiguousarray(np.asarray(h, dtype=float).ravel())
        require(h.size >= 1 and bool(np.all(np.isfinite(h))), "h", f"{h.size} taps",
                "a non-empty finite FIR")
        self.h = h
        self.params = params
        self.name = name
        self.info = dict(info or {})
        self.generator = generator
        p = params
        self.fp = np.zeros(K.FP_SIZE)
        self.fp[K.FP_MU] = p.mu
        self.fp[K.FP_LEAK] = p.leak
        self.fp[K.FP_NORM] = 1.0 if p.normalised else 0.0
        self.fp[K.FP_EPS] = p.eps
        self.fp[K.FP_GSCALE] = generator_scale
        self.fp[K.FP_GU] = generator_gain
        self.fp[K.FP_ADAPT] = 1.0
        self.ip = np.array([p.n_taps, h.size, 1 if generator is not None else 0], dtype=np.int64)
        self.reset()

    def reset(self) -> None:
        """Zero weights and history; the generator (if any) back to its demagnetised state."""
        n_w = self.params.n_taps
        n_x = max(n_w, self.h.size)
        self.w = np.zeros(n_w)
        self.xbuf = np.zeros(2 * n_x)
        self.rbuf = np.zeros(2 * n_w)
        self.st = np.zeros(4)
        if self.generator is not None:
            self.generator.reset()
            g = self.generator
            # writable copies of the generator's read-only constants: a deep copy of this
            # controller (the real-time runner warms one up) then has the same numba
            # signature (a read-only array is another type, so the original's first step
            # would otherwise compile or load a second specialisation, ~5-10 ms)
            self.gpf, self.gnodes, self.gtable = g.pf, np.array(g.nodes), np.array(g.table)
            self.gX, self.gS, self.gM, self.gN, self.gZ = g.X, g.S, g.M, g.N, g.Z
        else:  # typed placeholders, never touched
            self.gpf = np.zeros(K.PF_SIZE)
            self.gnodes = np.zeros(2)
            self.gtable = np.zeros((2, 2))
            self.gX, self.gS = np.zeros(4), np.zeros(4)
            self.gM, self.gN, self.gZ = np.zeros(HK.META_SIZE), np.zeros((3, 0)), np.zeros(2)

    def _grow_generator(self) -> None:
        self.generator.X, self.generator.S = self.gX, self.gS
        self.generator.grow()
        self.gX, self.gS = self.generator.X, self.generator.S

    @property
    def kernel_args(self) -> tuple:
        """Arguments of :func:`~piezoavc.control._kernels.fx_step` after the plant's."""
        return (self.fp, self.ip, self.w, self.h, self.xbuf, self.rbuf, self.st, self.gpf,
                self.gnodes, self.gtable, self.gX, self.gS, self.gM, self.gN, self.gZ)

    def step(self, x: float, e_prev: float = 0.0) -> float:
        """Adapt with the previous error ``e_prev`` (m/s^2), take ``x`` (m/s^2), return u (V)."""
        if self.generator is not None and not K.plant_room(self.gX, self.gM):
            self._grow_generator()
        return float(K.fx_step(*self.kernel_args, float(x), float(e_prev)))

    def freeze(self) -> None:
        """Stop adapting (weights kept)."""
        self.fp[K.FP_ADAPT] = 0.0

    def unfreeze(self) -> None:
        """Resume adapting."""
        self.fp[K.FP_ADAPT] = 1.0

    @property
    def weights(self) -> np.ndarray:
        """Current weights ``w`` (V/(m/s^2)), a copy."""
        return self.w.copy()

    def __repr__(self) -> str:
        return (f"FxLMS(name={self.name!r}, n_taps={self.params.n_taps}, n_h={self.h.size}, "
                f"mu={self.params.mu:g}, generator={self.generator is not None})")


@register("A1")
def make_a1(plant, *, mu: float = 0.05, n_taps: int = 128, leak: float = 0.0,
            normalised: bool = True, h: np.ndarray | None = None, n_h: int = 100,
            identification: Literal["ls", "lms", "linear"] = "ls", seed: int = 0,
            **_: object) -> FxLMS:
    """A1: single-frequency FxLMS with an identified FIR ``H_hat`` (spec §10.3)."""
    info: dict = {}
    if h is None:
        from piezoavc.control.secondary_path import identify_secondary_path

        est = identify_secondary_path(plant, n_taps=n_h, method=identification, seed=seed)
        h = est.h
        info["secondary_path"] = est
    return FxLMS(h, FxLMSParams(n_taps=n_taps, mu=mu, leak=leak, normalised=normalised),
                 name="A1", info=info)


@register("A2")
def make_a2(plant, *, mu: float = 0.05, n_taps: int = 128, leak: float = 0.0,
            normalised: bool = True, variant: Literal["delayed", "literal"] = "delayed",
            u_g: float = 36.0, f0: float = 150.0, x0: float = 1e-6, **_: object) -> FxLMS:
    """A2: harmonic-generator reference, real gain ``G`` (eq. 39), spec §10.4.

    ``G = w0^2 |d delta/du|`` ((m/s^2)/V, 0.02634 for the paper's stack, spec §9.3);
    ``variant="delayed"`` uses ``G z^-1`` (stable A2-d), ``"literal"`` the printed ``G``.
    """
    require(variant in ("delayed", "literal"), "variant", variant, "'delayed' or 'literal'")
    w0 = 2 * math.pi * f0
    lg = plant.linear_gain()  # d delta / du, m/V (negative for the paper's convention)
    G = -w0**2 * lg
    h = np.array([0.0, G]) if variant == "delayed" else np.array([G])
    gen = plant.copy()
    gen.reset()
    gain = u_g / (w0**2 * x0)
    scale = -x0 / (lg * u_g)
    return FxLMS(h, FxLMSParams(n_taps=n_taps, mu=mu, leak=leak, normalised=normalised),
                 generator=gen, generator_gain=gain, generator_scale=scale, name="A2",
                 info={"G": G, "variant": variant, "u_g": u_g})
