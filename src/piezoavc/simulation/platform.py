"""A controlled platform run: levels per sensor at the harmonics, before and after (issue 22).

:func:`simulate_platform` identifies the M x N path on the quiet platform, records the
control-off sensors, runs a multichannel controller (A1, A2, INV, H) or the decentralised
baseline (:mod:`piezoavc.control.multichannel`) on the platform (:mod:`piezoavc.actuator.platform`)
and reads the harmonic levels of the last ``measure_s`` of the run (docs/platform.md; the
levels as docs §10.5: peak amplitudes on exact bins, dB re 1 m/s^2).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from piezoavc.actuator.platform import Platform, PlatformParams
from piezoavc.analysis.harmonics import harmonic_amplitudes, whole_periods
from piezoavc.control import multichannel as MC
from piezoavc.control.harmonic import make_multi_h
from piezoavc.errors import require, require_positive
from piezoavc.paper import PAPER_F0, PAPER_FS

__all__ = ["PlatformRun", "simulate_platform"]

Controller = Literal["A1", "A2", "INV", "H", "decentralised"]


@dataclass(frozen=True, eq=False)
class PlatformRun:
    """Result of :func:`simulate_platform`.

    Attributes
    ----------
    controller
        ``"A1"``, ``"A2"``, ``"INV"``, ``"H"`` or ``"decentralised"``.
    level_off_db, level_on_db
        ``level[sensor][harmonic]``, dB re 1 m/s^2 (peak), control off / at the end of the run.
    attenuation_db
        ``attenuation[sensor][harmonic] = level_off - level_on``, dB (positive: reduction).
    diverged, sample, cause
        Divergence of the loop (the commands are zero from ``sample`` on).
    quality_db
        The identified path's quality per (sensor, actuator) pair, dB.
    u_peak
        Largest command of the run, V.
    saturated_fraction
        Per stack, the fraction of the controlled run's samples whose command the range
        held (docs §10.9: the FIR controllers' projection, H's scaled gains); a
        range-limited run runs to its end and is not a diverged one.
    e_off, e_on
        The measured windows (n, M), m/s^2.
    f0, fs, seed, seconds
        The operating point and the run.
    """

    controller: str
    level_off_db: dict[int, dict[int, float]]
    level_on_db: dict[int, dict[int, float]]
    attenuation_db: dict[int, dict[int, float]]
    diverged: bool
    sample: int | None
    cause: str | None
    quality_db: np.ndarray
    u_peak: float
    saturated_fraction: tuple[float, ...]
    e_off: np.ndarray
    e_on: np.ndarray
    f0: float
    fs: float
    seed: int
    seconds: float

    def worst(self, harmonic: int = 1) -> float:
        """The smallest attenuation over the sensors at ``harmonic``, dB."""
        return min(a[harmonic] for a in self.attenuation_db.values())

    def to_dict(self) -> dict[str, Any]:
        """Plain, JSON-ready fields (``level_db[sensor][harmonic]`` with string keys)."""
        def keyed(d):
            return {str(s): {str(k): v for k, v in row.items()} for s, row in d.items()}
        return {"controller": self.controller, "f0": self.f0, "fs": self.fs,
                "seed": self.seed, "seconds": self.seconds,
                "level_off_db": keyed(self.level_off_db), "level_db": keyed(self.level_on_db),
                "attenuation_db": keyed(self.attenuation_db), "diverged": self.diverged,
                "sample": self.sample, "cause": self.cause, "u_peak": self.u_peak,
                "saturated_fraction": list(self.saturated_fraction),
                "quality_db": self.quality_db.tolist()}


def _levels(e: np.ndarray, fs: float, f0: float, n_h: int) -> dict[int, dict[int, float]]:
    out = {}
    for j in range(e.shape[1]):
        a = harmonic_amplitudes(e[:, j], fs, f0, n_h)
        out[j] = {k + 1: float(20 * np.log10(max(a[k], 1e-300))) for k in range(n_h)}
    return out


def simulate_platform(controller: Controller = "A1", params: PlatformParams | None = None, *,
                      f0: float = PAPER_F0, fs: float = PAPER_FS, seconds: float = 4.0,
                      seed: int = 0, n_taps: int = 128, path_taps: int = 64,
                      path_samples: int = 20000, mu_bar: float | None = None,
                      time_constant: float = 0.1, refine: bool = True,
                      refine_amplitude: float = 20.0,
                      reference_harmonics: tuple[int, ...] = (1,), n_harmonics: int = 3,
                      measure_s: float = 1.0, alpha: float = 0.5,
                      h_block_s: float = 0.02, u_g: float = 36.0,
                      fail_stack: int | None = None, fail_factor: float = 0.1,
                      fail_at_s: float | None = None, stack_models=None) -> PlatformRun:
    """Identify, control and measure the platform (module doc).

    Parameters
    ----------
    controller
        ``"A1"`` (multiple-error FxLMS with the M x N path model), ``"decentralised"``
        (N single-axis FxLMS, each stack with its nearest sensor and its own path), ``"A2"``
        (A1's update on a harmonic generator per stack, harmonics 1..n_harmonics, drive
        ``u_g`` V; the path refined at those harmonics), ``"INV"`` (A1 on the path
        identified through each stack's Preisach inverse, the inverses in front of the
        stacks) or ``"H"`` (the single-axis H on every stack and sensor, harmonics
        1..n_harmonics: the block Jacobian identified in the loop by perturbing each gain,
        Gauss-Newton steps of ``alpha`` on blocks of at least ``h_block_s`` settling +
        measuring; the last ``measure_s`` hold the gains).
    params
        :class:`~piezoavc.actuator.platform.PlatformParams` (default: the default platform).
    f0, fs
        Operating point, Hz.
    seconds
        Length of the controlled run, s (> measure_s); the last ``measure_s`` are measured.
    seed
        Seed of the sensor noise and of the identification drive.
    n_taps, path_taps, path_samples
        Control filter length, identified FIR length per pair, identification samples.
    mu_bar
        Normalised step (:func:`~piezoavc.control.multichannel.normalised_mu`); ``None``:
        per stack by the single-axis rule for ``time_constant`` (s) with its stability caps
        (:func:`~piezoavc.control.multichannel.stable_mu_bar`, docs §10.3.2).
    refine, refine_amplitude
        Correct the identified FIR matrix to sine responses at the reference harmonics,
        stack by stack at ``refine_amplitude`` V
        (:func:`~piezoavc.control.multichannel.refine_at_harmonics`).
    reference_harmonics
        Harmonics of f0 in the reference ``x(n) = sum_k sin(k w0 n T)`` (the shaker drive).
    n_harmonics
        Harmonics 1..n_harmonics measured.
    measure_s
        Measurement window, s (rounded to whole periods of f0).
    alpha, h_block_s
        H's Gauss-Newton step factor and shortest block, s (at least three periods; the
        single-axis rule, :func:`~piezoavc.control.harmonic.make_multi_h`).
    u_g
        A2's generator drive, V.
    fail_stack, fail_factor, fail_at_s
        A stack failure mid-run: stack ``fail_stack``'s gain times ``fail_factor`` from
        ``fail_at_s`` (s from the start of the controlled run, before the measured window;
        default: the middle of the run) on (:meth:`Platform.scale_stack`); the controller
        keeps its model of the healthy platform (H re-identifies its Jacobian on its own
        schedule).  The loop runs in compiled calls around the failure that continue one
        run (errors and divergence monitor carried over).
    stack_models
        A2's generators and INV's inverses from these models, one
        :class:`~piezoavc.actuator.StackActuator` per stack (e.g. identified through the
        single-stack programmes: ``measure synth --platform-stack``, ``identify stack``),
        instead of the platform's own stacks; refused for the other controllers.
    """
    require(controller in _CONTROLLERS, "controller", controller,
            " | ".join(repr(c) for c in _CONTROLLERS))
    seconds = require_positive("seconds", seconds)
    measure_s = require_positive("measure_s", measure_s)
    require(seconds > measure_s, "seconds", seconds, f"> measure_s = {measure_s:g} s")
    require(isinstance(n_harmonics, int) and n_harmonics >= 1 and n_harmonics * f0 < fs / 2,
            "n_harmonics", n_harmonics, "an integer >= 1 with n_harmonics f0 < fs/2")
    ks = tuple(int(k) for k in reference_harmonics)
    require(len(ks) >= 1 and all(k >= 1 and k * f0 < fs / 2 for k in ks),
            "reference_harmonics", reference_harmonics, "harmonics >= 1 below fs/2")
    require(stack_models is None or controller in ("A2", "INV"), "stack_models",
            "<models>", "with controller 'A2' or 'INV' (the controllers with a model per "
            "stack)")
    n = int(round(seconds * fs))
    fail = None
    if fail_stack is not None:
        at = seconds / 2 if fail_at_s is None else float(fail_at_s)
        require(math.isfinite(at) and 0 < at < seconds - measure_s, "fail_at_s", fail_at_s,
                f"0 < fail_at_s < seconds - measure_s = {seconds - measure_s:g} s")
        fail = (int(round(at * fs)), fail_stack, fail_factor)
    plant = Platform(params, fs=fs, f0=f0, seed=seed)
    if fail is not None:  # the arguments are checked before the identification
        plant.copy().scale_stack(fail_stack, fail_factor)
    n_meas = whole_periods(measure_s, f0, fs)
    e_off = plant.copy().run(np.zeros((n_meas, plant.n_actuators)))
    t = np.arange(n, dtype=float) * (2 * math.pi * f0 / fs)
    run = _Run(plant, f0, fs, n, n_meas, sum(np.sin(k * t) for k in ks), ks, seed, n_taps,
               path_taps, path_samples, mu_bar, time_constant, refine, refine_amplitude,
               n_harmonics, alpha, h_block_s, u_g, fail,
               None if stack_models is None else tuple(stack_models))
    res, path = _CONTROLLERS[controller](run)
    e_on = res.e[-n_meas:]
    off = _levels(e_off, fs, f0, n_harmonics)
    on = _levels(e_on, fs, f0, n_harmonics)
    att = {j: {k: off[j][k] - on[j][k] for k in off[j]} for j in off}
    sat = np.zeros(plant.n_actuators) if res.saturated is None else res.saturated
    return PlatformRun(controller, off, on, att, res.diverged, res.sample, res.cause,
                       path.quality_db, float(np.max(np.abs(res.u))),
                       tuple(float(v) / n for v in sat), e_off, e_on, float(f0), float(fs),
                       int(seed), float(seconds))


@dataclass(frozen=True)
class _Run:
    """The options of one :func:`simulate_platform` call a controller's runner reads."""

    plant: Platform
    f0: float
    fs: float
    n: int
    n_meas: int
    x: np.ndarray
    ks: tuple[int, ...]
    seed: int
    n_taps: int
    path_taps: int
    path_samples: int
    mu_bar: float | None
    time_constant: float
    refine: bool
    refine_amplitude: float
    n_harmonics: int
    alpha: float
    h_block_s: float
    u_g: float
    fail: tuple[int, int, float] | None = None
    """``(sample, stack, factor)`` of a stack failure, or None."""
    models: tuple | None = None
    """A2's and INV's stack models (one per stack), or None: the platform's own."""


def _path(r: _Run, plant, harmonics) -> MC.MultiPath:
    path = MC.identify_multipath(plant, n_taps=r.path_taps, n_samples=r.path_samples,
                                 seed=r.seed)
    if r.refine:
        path = MC.refine_at_harmonics(path, plant, r.f0, harmonics=harmonics,
                                      amplitude=r.refine_amplitude, seed=r.seed)
    return path


def _mu_bar(r: _Run, path: MC.MultiPath, pairs=None):
    if r.mu_bar is not None:
        return r.mu_bar
    return MC.stable_mu_bar(path, r.f0, time_constant=r.time_constant, pairs=pairs)


def _window(r: _Run) -> np.ndarray:
    return r.x[: max(r.n_meas, 1)]


def _loop(r: _Run, ctrl, *, hold_from: int | None = None) -> MC.LoopResult:
    """The compiled loop of ``ctrl``, in calls around a stack failure (``r.fail``) and, with
    ``hold_from``, a freeze of the controller from that sample (H's held command).

    The calls share one :class:`~piezoavc.control.multichannel.LoopMonitor`: one run.  After
    a stop (divergence) the rest runs without control.
    """
    plant, x = r.plant, r.x
    events = ([] if r.fail is None else [(r.fail[0], "fail")]) + (
        [] if hold_from is None else [(hold_from, "hold")])
    monitor = MC.LoopMonitor.fresh(plant.n_sensors)
    us, es = [], []
    saturated = np.zeros(plant.n_actuators, dtype=np.int64)
    stop: tuple[int, str | None] | None = None
    k0 = 0
    for k, what in sorted(events) + [(x.size, "end")]:
        if k > k0 and stop is None:
            res = MC.run_closed_loop(plant, ctrl, x[k0:k], monitor=monitor)
            us.append(res.u)
            es.append(res.e)
            saturated += res.saturated
            if res.diverged:
                stop = (k0 + int(res.sample), res.cause)
        elif k > k0:
            us.append(np.zeros((k - k0, plant.n_actuators)))
            es.append(plant.run(us[-1]))
        if what == "fail":
            plant.scale_stack(r.fail[1], r.fail[2])
        elif what == "hold":
            ctrl.freeze()
        k0 = k
    u, e = np.concatenate(us), np.concatenate(es)
    if stop is None:
        return MC.LoopResult(u, e, False, None, None, saturated)
    return MC.LoopResult(u, e, True, stop[0], stop[1], saturated)


def _run_a1(r: _Run):
    path = _path(r, r.plant, r.ks)
    ctrl = MC.make_multichannel(path, _window(r), n_taps=r.n_taps, mu_bar=_mu_bar(r, path),
                                v_max=r.plant.u_max)
    return _loop(r, ctrl), path


def _run_decentralised(r: _Run):
    path = _path(r, r.plant, r.ks)
    pairs = MC.decentralised_pairs(r.plant.stacks_xy, r.plant.sensors_xy)
    ctrl = MC.make_decentralised(path, _window(r), pairs, n_taps=r.n_taps,
                                 mu_bar=_mu_bar(r, path, pairs), v_max=r.plant.u_max)
    return _loop(r, ctrl), path


def _run_a2(r: _Run):
    ks = tuple(range(1, r.n_harmonics + 1))  # the generators' reference carries them all
    path = _path(r, r.plant, ks)
    ctrl = MC.make_a2(path, r.plant, r.f0, _window(r), n_taps=r.n_taps,
                      mu_bar=_mu_bar(r, path), u_g=r.u_g, n_harmonics=r.n_harmonics,
                      models=r.models)
    return _loop(r, ctrl), path


def _run_inv(r: _Run):
    bank = MC.inverse_bank(r.plant, models=r.models)
    path = _path(r, MC.Linearised(r.plant, bank), r.ks)
    ctrl = MC.make_inv(path, bank, _window(r), n_taps=r.n_taps, mu_bar=_mu_bar(r, path))
    return _loop(r, ctrl), path


def _run_h(r: _Run):
    """The multichannel H (:class:`~piezoavc.control.harmonic.MultiHarmonic`).

    Its block Jacobian identified in the loop, Gauss-Newton steps, the last ``measure_s`` on
    the held gains (docs/platform.md).  The FIR path is identified for its quality per pair
    only (H's model of the platform is its own Jacobian).
    """
    plant = r.plant
    ctrl = make_multi_h(plant.n_actuators, plant.n_sensors, f0=r.f0, fs=r.fs,
                        n_harmonics=r.n_harmonics, alpha=r.alpha, block_time=r.h_block_s,
                        u_max=plant.u_max)
    # an identification and ten Gauss-Newton steps before the held part, or H would end
    # the run having done nothing (its first identification applies no correction)
    need = ctrl.identification_time + 9 * 2 * ctrl.B / r.fs
    adapt = (r.n - r.n_meas) / r.fs
    require(adapt >= need, "seconds", r.n / r.fs,
            f">= {math.ceil((need + r.n_meas / r.fs) * 10) / 10:g} s for H on this platform "
            f"at f0 = {r.f0:g} Hz, fs = {r.fs:g} Hz: its identification of the "
            f"{2 * r.n_harmonics * plant.n_actuators} gains takes "
            f"{ctrl.identification_time:.3g} s ({ctrl.B}-sample blocks) and ten steps "
            f"{need - ctrl.identification_time:.3g} s before the last {r.n_meas / r.fs:g} s "
            "measured")
    path = MC.identify_multipath(plant, n_taps=r.path_taps, n_samples=r.path_samples,
                                 seed=r.seed)
    return _loop(r, ctrl, hold_from=r.n - r.n_meas), path


_CONTROLLERS: dict[str, Callable[[_Run], tuple[MC.LoopResult, MC.MultiPath]]] = {
    "A1": _run_a1, "A2": _run_a2, "INV": _run_inv, "H": _run_h,
    "decentralised": _run_decentralised}
"""The controllers :func:`simulate_platform` runs: name -> runner (identify, build, run)."""
