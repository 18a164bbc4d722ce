"""Closed-loop runner: controller + plant + disturbance, with divergence detection.

:func:`run_closed_loop` runs ``n`` samples of a :class:`ClosedLoop` either with the compiled
whole-run kernel (``compiled=True``) or sample by sample through the controllers' streaming
``step`` and :meth:`Plant.step` (``compiled=False``); both call the same compiled per-sample
functions and give identical signals.  Chunked runs equal one-shot runs.

:func:`simulate` is the standard experiment of issue 4: adapt for ``seconds``, freeze, settle,
measure the exactly periodic steady state (primary), and take the band levels of the last
second of the adaptation (secondary).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from piezoavc.control import _kernels as K
from piezoavc.control.fxlms import FxLMS
from piezoavc.control.harmonic import HarmonicController
from piezoavc.errors import DivergenceError, ParameterError, require
from piezoavc.simulation.harmonics import (
    band_amplitudes,
    check_integer_periods,
    harmonic_amplitudes,
)
from piezoavc.simulation.plant import Plant, base_motion, initial_history
from piezoavc.simulation.result import SimulationResult

__all__ = ["ClosedLoop", "simulate"]

_CAUSES = {
    K.ST_VOLTAGE: "command beyond the actuator voltage range",
    K.ST_ENERGY: "error energy grew beyond the divergence threshold",
    K.ST_NONFINITE: "non-finite command or error",
}


class ClosedLoop:
    """A plant, a controller and the base disturbance ``x_b = X0 sin(w0 n T)``, as a stream.

    Parameters
    ----------
    plant
        :class:`~piezoavc.simulation.plant.Plant` (reset on :meth:`reset`).
    controller
        A streaming controller (:class:`FxLMS` or :class:`HarmonicController`).
    f0, x0
        Disturbance frequency (Hz) and base displacement amplitude (m).
    divergence_db
        Stop when the error energy of a window exceeds that of the first window (the control-off
        level, since control starts from zero) by this many dB.
    window
        Window of the energy monitor, samples.
    """

    def __init__(self, plant: Plant, controller, *, f0: float = 150.0, x0: float = 1e-6,
                 divergence_db: float = 20.0, window: int = 250) -> None:
        require(isinstance(controller, (FxLMS, HarmonicController)), "controller",
                type(controller).__name__, "an FxLMS or HarmonicController")
        self.plant = plant
        self.controller = controller
        self.f0 = float(f0)
        self.x0 = float(x0)
        self.mp = np.array([plant.u_max, float(window), 10.0 ** (divergence_db / 10.0)])
        self.reset()

    def reset(self) -> None:
        """Plant demagnetised and at rest, controller initial, sample counter 0."""
        self.plant.reset()
        self.plant.set_history(*initial_history(f0=self.f0, fs=self.plant.fs, x0=self.x0))
        self.controller.reset()
        self.mon = np.zeros(K.MON_SIZE)
        self.lstate = np.zeros(1)
        self.n = 0

    def run(self, n_samples: int, *, compiled: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Advance ``n_samples``; returns ``(u, e)`` in V and m/s^2.

        Raises
        ------
        DivergenceError
            With ``sample`` (global index) and ``cause``; ``exc.u``/``exc.e`` hold the finite
            signals up to the stop.
        """
        n = int(n_samples)
        xb, ab = base_motion(n, f0=self.f0, fs=self.plant.fs, x0=self.x0, start=self.n)
        u = np.zeros(n)
        e = np.zeros(n)
        k = 0
        status = K.ST_DONE
        while k < n:
            if compiled:
                status, k = self._compiled(xb, ab, u, e, k)
            else:
                status, k = self._streaming(xb, ab, u, e, k)
            if status == K.ST_ROOM:
                self._grow()
                continue
            break
        if status not in (K.ST_DONE, K.ST_ROOM):
            stop = k
            sample = self.n + (k - 1 if status == K.ST_ENERGY else k)
            self.n += stop
            exc = DivergenceError(
                f"diverged at sample {sample} (t = {sample / self.plant.fs:.4f} s): "
                f"{_CAUSES[status]} (|u| limit {self.mp[0]:g} V, energy threshold "
                f"{10 * math.log10(self.mp[2]):g} dB)", sample=sample, cause=_CAUSES[status])
            exc.u, exc.e = u[:stop], e[:stop]  # type: ignore[attr-defined]
            raise exc
        self.n += n
        return u, e

    def _grow(self) -> None:
        p = self.plant
        if not K.plant_room(p.X, p.M):
            p.grow()
        c = self.controller
        if isinstance(c, FxLMS) and c.generator is not None and not K.plant_room(c.gX, c.gM):
            c._grow_generator()

    def _compiled(self, xb, ab, u, e, k):
        c = self.controller
        if isinstance(c, FxLMS):
            st, k = K.fx_loop(*self.plant.kernel_args, *c.kernel_args, self.mon, self.mp, xb,
                              ab, u, e, self.lstate, k)
        else:
            st, k = K.h_loop(*self.plant.kernel_args, *c.kernel_args, self.mon, self.mp, xb, u,
                             e, self.lstate, k)
        return int(st), int(k)

    def _streaming(self, xb, ab, u, e, k):
        c, p = self.controller, self.plant
        gen = isinstance(c, FxLMS) and c.generator is not None
        while k < xb.size:
            if not K.plant_room(p.X, p.M) or (gen and not K.plant_room(c.gX, c.gM)):
                return K.ST_ROOM, k
            uk = c.step(ab[k], self.lstate[0])
            if not math.isfinite(uk) or abs(uk) > self.mp[0]:
                return int(K.monitor(self.mon, self.mp, uk, 0.0)), k
            ek = p.step(uk, xb[k])
            code = int(K.monitor(self.mon, self.mp, uk, ek))
            u[k], e[k] = uk, ek
            self.lstate[0] = ek
            k += 1
            if code != K.ST_DONE:
                return code, k
        return K.ST_DONE, k


def make_plant(*, interpolation: str = "linear", linear: bool = False, config=None,
               fs: float = 2500.0) -> Plant:
    """The control plant: the paper's stack, or the stack of a loaded configuration."""
    if config is not None:
        act = config.build_actuator()
        if interpolation != act.hysteresis.interpolation:
            pass  # the configuration decides the Preisach mode
        return Plant(act, fs=fs, linear=linear)
    return Plant.paper(interpolation=interpolation, linear=linear, fs=fs)  # type: ignore[arg-type]


def simulate(
    controller: str | Any = "A1",
    plant: Plant | None = None,
    *,
    seconds: float = 6.0,
    settle: float = 0.2,
    measure: float = 1.0,
    f0: float = 150.0,
    x0: float = 1e-6,
    n_report: int = 5,
    compiled: bool = True,
    divergence_db: float = 20.0,
    seed: int = 0,
    **options: Any,
) -> SimulationResult:
    """Adapt ``seconds``, freeze, settle ``settle`` s, measure ``measure`` s (issue 4).

    Parameters
    ----------
    controller
        A registry name (``"A1"``, ``"A2"``, ``"H"``; built with ``options`` and ``seed``) or
        a controller object.
    plant
        The plant (default: the paper's continuous plant).
    seconds, settle, measure
        Adaptation, frozen settling and frozen measurement durations, s; ``measure`` and the
        last second of the adaptation must hold integer numbers of periods.
    n_report
        Number of harmonics measured.
    f0, x0
        Disturbance frequency (Hz) and base displacement amplitude (m).
    compiled
        Use the compiled loop (True) or the streaming Python loop (identical results).
    divergence_db
        Error-energy growth (dB over the first 0.1 s window) reported as divergence.
    seed
        Seed of the secondary-path identification (A1).
    **options
        Passed to the controller factory (``mu``, ``n_taps``, ``variant``, ...).

    Returns
    -------
    SimulationResult
        Primary levels (frozen, exact bins) and secondary band levels (last second adapting).

    Raises
    ------
    DivergenceError
        If the adaptation diverges (sample index and cause in the message).
    """
    from piezoavc import __version__
    from piezoavc.control.base import get_controller

    if plant is None:
        plant = Plant.paper()
    fs = plant.fs
    require(seconds >= 1.0, "seconds", seconds, ">= 1 s (the band measurement needs 1 s)")
    n_adapt = int(round(seconds * fs))
    n_settle = int(round(settle * fs))
    n_meas = int(round(measure * fs))
    n_band = int(round(fs))
    check_integer_periods(n_meas, f0, fs)
    check_integer_periods(n_band, f0, fs)
    if isinstance(controller, str):
        ctrl = get_controller(controller)(plant, seed=seed, f0=f0, x0=x0, **options)
    else:
        if options:
            raise ParameterError(f"options {sorted(options)} are invalid with a controller "
                                 "object: allowed none")
        ctrl = controller
    loop = ClosedLoop(plant, ctrl, f0=f0, x0=x0, divergence_db=divergence_db)
    u1, e1 = loop.run(n_adapt, compiled=compiled)
    ctrl.freeze()
    u2, e2 = loop.run(n_settle + n_meas, compiled=compiled)
    u = np.concatenate([u1, u2])
    e = np.concatenate([e1, e2])
    # control off: the same plant with u = 0
    off = plant.copy()
    off.reset()
    off.set_history(*initial_history(f0=f0, fs=fs, x0=x0))
    xb, _ = base_motion(u.size, f0=f0, fs=fs, x0=x0)
    e_off = off.run(np.zeros(u.size), xb)
    meas = e[-n_meas:]
    period = n_meas // check_integer_periods(n_meas, f0, fs)
    period = int(round(fs / math.gcd(int(round(fs)), int(round(f0))))) if fs == round(fs) and \
        f0 == round(f0) else period
    resid = float(np.max(np.abs(meas[period:] - meas[:-period]))) if meas.size > period else 0.0
    info: dict[str, Any] = {"interpolation": plant.interpolation, "linear": plant.linear,
                            "seconds": seconds, "seed": seed, "version": __version__,
                            "compiled": compiled, "x0": x0}
    info.update({k: v for k, v in options.items()})
    if isinstance(ctrl, FxLMS):
        info["mu"] = ctrl.params.mu
        info.update({k: v for k, v in ctrl.info.items() if k != "secondary_path"})
        if "secondary_path" in ctrl.info:
            info["secondary_path"] = ctrl.info["secondary_path"].report()
            info["_secondary_path"] = ctrl.info["secondary_path"]
    res = SimulationResult(
        controller=getattr(ctrl, "name", "?"), fs=fs, f0=f0, e=e, u=u, n_adapt=n_adapt,
        n_settle=n_settle, n_measure=n_meas,
        off_amplitude=harmonic_amplitudes(e_off[-n_meas:], fs, f0, n_report),
        amplitude=harmonic_amplitudes(meas, fs, f0, n_report),
        band_amplitude=band_amplitudes(e1[-n_band:], fs, f0, n_report),
        periodic_residual=resid,
        weights=ctrl.weights if isinstance(ctrl, FxLMS) else None,
        gains=ctrl.gains if isinstance(ctrl, HarmonicController) else None,
        phi=ctrl.phi_magnitude() if isinstance(ctrl, HarmonicController) else None,
        e_off=e_off, info=info)
    if isinstance(ctrl, HarmonicController):
        info["mu"] = ctrl.params.alpha
        info["n_identifications"] = ctrl.n_identifications
        info["n_updates"] = ctrl.n_updates
    return res
