"""Online path knowledge and a divergence supervisor for a path that changes (docs §10.7).

:class:`OnlinePathModel` (A1, A2 with the FIR path model)
    Eriksson's auxiliary-noise method (L. J. Eriksson and M. C. Allie, "Use of random noise
    for on-line transducer modeling in an adaptive active attenuation system", J. Acoust.
    Soc. Am. 85(2), 797-802, 1989): white noise ``v`` at ``level_db`` below the running rms
    of the command (at least ``floor`` command units) is added to the command, and the FIR
    ``s_hat`` is adapted by normalised LMS on ``f(n) = e(n) - s_hat . v(n)`` (the error's
    part the noise explains); the controller's filtered reference uses ``s_hat`` (copied
    into its ``h`` every ``copy_every`` samples).  The rest of the error (the residual
    disturbance, the controller's harmonics) is noise to this LMS; the step is scaled by
    ``min(1, P_y / P_f)``, the power of the model's output ``y = s_hat . v`` over that of
    the modelling error (both over 1 s), so the model moves little while the error is
    mostly not the noise's response (the variable-step idea of M. T. Akhtar, M. Abe and
    M. Kawamata, "A new variable step size LMS algorithm-based method for improved online
    secondary path modeling in active noise control systems", IEEE Trans. Audio Speech
    Lang. Process. 14(2), 720-726, 2006, in a simpler form).  Measured on the paper plant
    (A2, path step x0.6 and 1.11 ms at 10 s, docs §10.7): with ``-30 dB`` and a fixed
    step 0.01 A2 does not converge (the disturbance drives the model); the variable step
    with ``-20 dB`` and ``mu = 0.1`` follows the step.
:class:`BroydenJacobian` (H)
    After each Gauss-Newton iteration the secant update of Broyden (C. G. Broyden, "A class
    of methods for solving nonlinear simultaneous equations", Math. Comp. 19, 577-593,
    1965), ``J <- J + beta (d_eps - J d_theta) d_theta^T / (d_theta^T d_theta)``, from the
    last two iterates' applied gains and measured error harmonics; steps smaller than
    ``min_step`` (command units) are skipped (their difference is noise), and pairs do not
    span a re-identification.  The scheduled re-identifications of H are then off
    (``reidentify=False``): the secant updates keep ``J``, and the supervisor asks for an
    identification when the error shows a changed plant.
:class:`Supervisor` (every controller)
    Divergence detection with safe recovery: every ``window`` s the error energy is compared
    with the first window's (control starts from zero, so that is the control-off level);
    the weights (FxLMS ``w``, H ``theta``) of the best window so far are kept.  A window
    ``trip_db`` above control-off, or a command beyond ``u_limit``, restores them (H then
    identifies its Jacobian afresh); a window ``rise_db`` above the best one (once the
    error is that far below control-off) marks a changed plant, and H identifies its
    Jacobian at once instead of at its next scheduled identification.  The loop's own
    divergence monitor (20 dB) stays the last line.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from piezoavc.control import _kernels as K
from piezoavc.errors import require

__all__ = ["BroydenJacobian", "OnlinePathModel", "Supervisor", "online_controller"]


class _Wrapper:
    """Forwarding base of the controller wrappers."""

    inner: Any

    def __getattr__(self, name: str) -> Any:
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)

    @property
    def core(self):
        """The controller inside (through further wrappers)."""
        return getattr(self.inner, "core", self.inner)


class OnlinePathModel(_Wrapper):
    """FxLMS with Eriksson's auxiliary-noise path modelling (module docstring).

    Parameters
    ----------
    inner
        An :class:`~piezoavc.control.fxlms.FxLMS` whose ``h`` is a full FIR path model
        (A1, A2 ``variant="fir"``); its ``h`` is the initial model.
    level_db
        Auxiliary-noise std re the running command rms, dB (default -20).
    floor
        Smallest noise std, command units.
    mu
        Normalised LMS step of the model (-).
    seed
        Noise seed.
    """

    def __init__(self, inner, *, level_db: float = -20.0, floor: float = 0.05,
                 mu: float = 0.1, seed: int = 0, copy_every: int = 16) -> None:
        require(level_db < 0, "level_db", level_db, "< 0 dB (below the command)")
        require(0 < mu < 2, "mu", mu, "0 < mu < 2")
        self.inner = inner
        self.level = 10.0 ** (level_db / 20.0)
        self.level_db = float(level_db)
        self.floor = float(floor)
        self.mu = float(mu)
        self.seed = int(seed)
        self.copy_every = int(copy_every)
        self.h0 = np.array(inner.h, dtype=float)
        self.reset()

    @property
    def info(self) -> dict:
        """The controller's info and the modelling settings."""
        return {**getattr(self.inner, "info", {}), "online_path": "eriksson",
                "aux_noise_db": self.level_db}

    def reset(self) -> None:
        """Initial model, empty noise history."""
        self.inner.reset()
        self.inner.h[:] = self.h0
        self.s_hat = self.h0.copy()
        self.vbuf = np.zeros(self.h0.size)
        self.p_y = 0.0
        self.p_f = 0.0
        self.ms_u = 0.0
        self.k = 0
        self.rng = np.random.default_rng(self.seed + 31337)
        self.a_ms = 1.0 / max(1.0, self.inner.fs or 2500.0)  # 1 s rms memory

    def step(self, x: float, e_prev: float = 0.0) -> float:
        """Model update with ``e_prev``, the controller's step, the noise added."""
        vb = self.vbuf
        if self.k > 0:
            y = float(self.s_hat @ vb)
            f = e_prev - y
            a = self.a_ms
            self.p_y += a * (y * y - self.p_y)
            self.p_f += a * (f * f - self.p_f)
            # variable step: small while the error is mostly not the noise's response
            mu = self.mu * min(1.0, self.p_y / (self.p_f + 1e-300))
            self.s_hat += mu * f / (float(vb @ vb) + 1e-30) * vb
            if self.k % self.copy_every == 0:
                self.inner.h[:] = self.s_hat
        u = self.inner.step(x, e_prev)
        self.ms_u += self.a_ms * (u * u - self.ms_u)
        sigma = max(self.level * math.sqrt(self.ms_u), self.floor)
        v = sigma * float(self.rng.standard_normal())
        vb[1:] = vb[:-1]
        vb[0] = v
        self.k += 1
        return u + v


class BroydenJacobian(_Wrapper):
    """H with Broyden's secant update of its Jacobian (module docstring)."""

    def __init__(self, inner, *, beta: float = 0.5, min_step: float | None = None,
                 reidentify: bool = False) -> None:
        require(0 < beta <= 1, "beta", beta, "0 < beta <= 1")
        self.inner = inner
        self.reidentify = bool(reidentify)
        self.beta = float(beta)
        self.min_step = float(inner.params.min_step if min_step is None else min_step)
        self.reset()

    @property
    def info(self) -> dict:
        """The controller's info and the number of secant updates."""
        return {**getattr(self.inner, "info", {}), "online_jacobian": "broyden",
                "n_broyden": self.n_broyden}

    def reset(self) -> None:
        """Controller initial, no iterate pair; no scheduled re-identification."""
        self.inner.reset()
        if not self.reidentify:
            self.inner.ip[K.HI_M] = 0  # the secant updates keep J; the supervisor asks
        self.pair: tuple[np.ndarray, np.ndarray] | None = None
        self.n_seen = 0
        self.n_broyden = 0

    def step(self, x: float, e_prev: float = 0.0) -> float:
        """The controller's step; a secant update after each Gauss-Newton iteration."""
        c = self.inner
        theta_used = c.theta_app.copy() if c.ip[K.HI_PHASE] == 1 else None
        u = c.step(x, e_prev)
        if c.n_updates != self.n_seen:
            self.n_seen = c.n_updates
            eps = c.last_eps.copy()
            if self.pair is not None and theta_used is not None:
                d_th = theta_used - self.pair[0]
                if float(np.max(np.abs(d_th))) > self.min_step:
                    d_eps = eps - self.pair[1]
                    J = c.jac
                    J += self.beta * np.outer(d_eps - J @ d_th, d_th) / float(d_th @ d_th)
                    self.n_broyden += 1
            self.pair = None if theta_used is None else (theta_used, eps)
        if c.ip[K.HI_PHASE] == 0:
            self.pair = None
        return u


class Supervisor(_Wrapper):
    """Divergence detection and safe recovery for any controller (module docstring)."""

    def __init__(self, inner, *, fs: float, u_limit: float, window: float = 0.1,
                 trip_db: float = 12.0, rise_db: float = 20.0) -> None:
        self.inner = inner
        self.rise = 10.0 ** (rise_db / 10.0)
        self.n_win = max(1, int(round(window * fs)))
        self.u_limit = float(u_limit)
        self.trip = 10.0 ** (trip_db / 10.0)
        self.trip_db = float(trip_db)
        self.reset()

    @property
    def info(self) -> dict:
        """The controller's info and the recoveries made."""
        return {**getattr(self.inner, "info", {}), "recoveries": self.recoveries,
                "plant_changes": self.changes}

    def _weights(self) -> np.ndarray:
        core = self.core
        return core.theta if hasattr(core, "theta") else core.w

    def reset(self) -> None:
        """Controller initial, monitor empty."""
        self.inner.reset()
        self.acc = 0.0
        self.count = 0
        self.ref: float | None = None
        self.best = math.inf
        self.good = self._weights().copy()
        self.recoveries = 0
        self.changes = 0
        self.recovery_samples: list[int] = []
        self.k = 0

    def _recover(self) -> None:
        core = self.core
        self._weights()[:] = self.good
        if hasattr(core, "theta") and core.hp[K.HP_ADAPT] != 0.0:
            core.unfreeze()  # a fresh Jacobian identification around the restored gains
        self.recoveries += 1
        self.recovery_samples.append(self.k)
        self.acc, self.count = 0.0, 0

    def _changed(self) -> None:
        """The error rose ``rise_db`` above its best: the plant changed; H re-identifies."""
        core = self.core
        if hasattr(core, "theta") and core.hp[K.HP_ADAPT] != 0.0 and core.ip[K.HI_PHASE] == 1:
            core.unfreeze()
        self.changes += 1
        self.best = math.inf  # the new best is found again under the changed plant

    def step(self, x: float, e_prev: float = 0.0) -> float:
        """Monitor ``e_prev``; the controller's step; restore on a trip."""
        self.k += 1
        self.acc += e_prev * e_prev
        self.count += 1
        if self.count >= self.n_win:
            energy = self.acc / self.count
            self.acc, self.count = 0.0, 0
            if self.ref is None:
                self.ref = max(energy, 1e-300)
            elif energy > self.trip * self.ref:
                self._recover()
            elif energy > self.rise * self.best and self.best < self.ref / self.rise:
                self._changed()
            elif energy < self.best:
                self.best = energy
                self.good = self._weights().copy()
        u = self.inner.step(x, e_prev)
        if not math.isfinite(u) or abs(u) > self.u_limit:
            self._recover()
            u = math.copysign(self.u_limit, u) if math.isfinite(u) else 0.0
        return u


ONLINE_OPTIONS: dict[str, float] = {"level_db": -20.0, "mu": 0.1}
"""Auxiliary-noise level (dB re the command rms) and model step of :class:`OnlinePathModel`
as :func:`online_controller` builds it."""


def online_controller(ctrl, design, *, u_max: float, seed: int = 0):
    """``ctrl`` with online path knowledge and the supervisor (module docstring)."""
    from piezoavc.control.fxlms import FxLMS
    from piezoavc.control.harmonic import HarmonicController

    if isinstance(ctrl, FxLMS) and ctrl.h.size > 1 and np.count_nonzero(ctrl.h) > 1:
        ctrl = OnlinePathModel(ctrl, seed=seed, **ONLINE_OPTIONS)
    elif isinstance(ctrl, HarmonicController):
        ctrl = BroydenJacobian(ctrl)
    return Supervisor(ctrl, fs=design.fs, u_limit=0.9 * u_max)
