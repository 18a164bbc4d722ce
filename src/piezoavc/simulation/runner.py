"""The one closed loop: any controller on any loop plant, with divergence detection.

:class:`ClosedLoop` runs a controller against a loop plant (the protocol of
:class:`~piezoavc.simulation.plant.DisturbedPlant`: the paper plant, the virtual
:class:`~piezoavc.simulation.rig.Rig`, a hardware adapter).  On the paper plant with A1, A2
or H, and on the rig itself with A1, A2, H or INV (:mod:`piezoavc.simulation._rig_loops`), it
uses the compiled whole-run kernels; otherwise, or with ``compiled=False``, it steps sample by
sample through the same compiled per-sample functions (identical signals).

:func:`simulate` is the measurement protocol every command uses (docs §10.5, §13.8):

1. build the controller from a :class:`~piezoavc.control.base.Design` (operating point +
   the secondary path identified through the plant protocol);
2. adapt for ``scenario.seconds``; the FIR weights are finally averaged over the whole
   periods of f0 in ``scenario.average`` seconds (0.1 s), so the frozen weights do not
   depend on the freeze instant (the periodic jitter of the weights cancels; the spread of
   the frozen f0 level over 20 consecutive instants is measured in the tests); an optional
   ``scenario.taper`` lowers the step geometrically to 1 % before that;
3. secondary measurement: band levels over ``scenario.band`` seconds before the average;
4. freeze, settle ``scenario.settle`` s, measure ``scenario.measure`` s (primary, whole
   periods, exact bins or least-squares lines);
5. control off: the same plant, reset, with ``u = 0``.

``keep="levels"`` (``"auto"`` above a size) runs every phase, and the control-off run, in
blocks through the same loop and keeps only what the result needs
(:mod:`piezoavc.simulation.stream`): the same result, memory independent of the length.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from typing import Any

import numpy as np

from piezoavc import __version__, _warm
from piezoavc.actuator import _kernels as AK
from piezoavc.actuator.family_plant import stack_plant
from piezoavc.analysis.harmonics import (
    band_amplitudes,
    harmonic_amplitudes,
    period_samples,
    spectrum_amplitude,
)
from piezoavc.control import _kernels as K
from piezoavc.control.base import capabilities_of, get_controller
from piezoavc.control.fxlms import FxLMS
from piezoavc.control.harmonic import HarmonicController
from piezoavc.control.inverse import InversePreisachFxLMS
from piezoavc.control.online import Supervision, controlled_harmonics
from piezoavc.control.path import path_report
from piezoavc.errors import DivergenceError, ParameterError, require
from piezoavc.interfaces import check_meeting
from piezoavc.paper import PAPER_FS
from piezoavc.simulation import _rig_loops as RL
from piezoavc.simulation import convergence as CV
from piezoavc.simulation.disturbance import apply_scenario
from piezoavc.simulation.plant import DisturbedPlant, Plant, make_design
from piezoavc.simulation.result import SimulationResult
from piezoavc.simulation.rig import Rig
from piezoavc.simulation.robustness import robust_controller, run_windows
from piezoavc.simulation.scenario import Scenario
from piezoavc.simulation.stream import STREAM_BLOCK, RunStream, resolve_keep

__all__ = ["SCENARIO_KEYWORDS", "STACK_SECTIONS", "ClosedLoop", "TAPER_FLOOR", "TAPER_STEPS",
           "configured_stack", "simulate"]

_CAUSES = {
    K.ST_VOLTAGE: "command beyond the actuator voltage range",
    K.ST_ENERGY: "error energy grew beyond the divergence threshold",
    K.ST_NONFINITE: "non-finite command or error",
}

_RIG_MIN_COMPILED = 16
"""Shorter rig calls (the runner's one-sample averaging steps) stream: the compiled loop's
fixed cost per call (its arguments, the block's noise) exceeds a few samples' Python calls."""

TAPER_STEPS = 10
"""Chunks of the step-size taper."""
TAPER_FLOOR = 0.01
"""Step scale reached at the end of the taper."""


class ClosedLoop:
    """A controller on a loop plant, as a stream.

    Parameters
    ----------
    plant
        A loop plant (reset on :meth:`reset`).
    controller
        A streaming controller (``step(x, e_prev) -> u``, ``reset``, ``freeze``, ``fs``).
    divergence_db
        Stop when the error energy of a window exceeds that of the first window (the
        control-off level, since control starts from zero) by this many dB.
    window
        Window of the energy monitor, s.
    reset
        Reset the plant and the controller now (False: take both as they are, e.g. a
        hardware backend and a controller restored from a saved state).

    Raises
    ------
    ParameterError
        If the controller was built for another sampling rate than the plant's.
    """

    def __init__(self, plant, controller, *, divergence_db: float = 20.0,
                 window: float = 0.1, reset: bool = True, supervisor=None) -> None:
        fs_c = getattr(controller, "fs", None)
        if fs_c is not None and abs(float(fs_c) - plant.fs) > 1e-9 * plant.fs:
            raise ParameterError(f"controller.fs={float(fs_c):g} is invalid: the plant runs at "
                                 f"fs={plant.fs:g} Hz; allowed a controller built for "
                                 f"{plant.fs:g} Hz")
        self.plant = plant
        self.controller = controller
        n_win = max(1, int(round(window * plant.fs)))
        self.mp = np.array([plant.u_max, float(n_win), 10.0 ** (divergence_db / 10.0)])
        self.supervisor = supervisor  # control.online.Supervision: windows, recoveries
        if reset:
            self.reset()
        else:
            self._restart_monitor()

    def reset(self) -> None:
        """Plant at rest, controller initial, sample counter 0."""
        self.plant.reset()
        self.controller.reset()
        if self.supervisor is not None:
            self.supervisor.reset()
        self._restart_monitor()

    def _restart_monitor(self) -> None:
        self.mon = np.zeros(K.MON_SIZE)
        self.lstate = np.zeros(1)
        self.n = 0

    @property
    def compiled_capable(self) -> bool:
        """True if the compiled whole-run kernels serve this plant and controller."""
        # a stack (PIPlant, FamilyPlant), an inverse (PIInverse, FamilyInverse) or A2's
        # generator without compiled loops streams
        inner = getattr(self.plant, "plant", None)
        inverse = getattr(self.controller, "inverse", None)
        generator = getattr(self.controller, "generator", None)
        return (_compiled_capable(type(self.plant), type(self.controller))
                and getattr(inner, "compiled_loops", True)
                and getattr(inverse, "compiled_loops", True)
                and getattr(generator, "compiled_loops", True))

    def run(self, n_samples: int, *, compiled: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Advance ``n_samples``; returns ``(u, e)`` (command and error units of the plant).

        ``e[k]`` is the error the command ``u[k]`` produced (the controller adapts with it at
        ``k + 1``).

        Raises
        ------
        DivergenceError
            With ``sample`` (global index) and ``cause``; ``exc.u``/``exc.e`` hold the finite
            signals up to the stop.
        """
        n = int(n_samples)
        u = np.zeros(n)
        e = np.zeros(n)
        if self.supervisor is not None:
            return self._supervised(u, e, compiled)
        if compiled and self.compiled_capable:
            status, k = self._compiled(u, e)
        else:
            status, k = self._streaming(self.plant.reference(n), u, e)
        self._settle(status, k, u, e)
        return u, e

    def _supervised(self, u, e, compiled: bool):
        """:meth:`run` window by window under the graceful supervisor (docs §10.8).

        The windows are the energy monitor's (aligned to the loop's sample counter); a full
        window goes to ``supervisor.observe``; a trip or a monitor stop goes to
        ``supervisor.recover`` and the loop goes on from the sample not done.  A healthy run
        gives the same signals as one call (the kernels carry their state).
        """
        sup = self.supervisor
        n_win = int(self.mp[1])
        n = u.size
        a = 0
        while a < n:
            sup.tick(self.n + a)
            b = min(n, a + n_win - (self.n + a) % n_win)
            uc, ec = u[a:b], e[a:b]
            if compiled and self.compiled_capable:
                status, k = self._compiled(uc, ec)
            else:
                status, k = self._streaming(self.plant.reference(b - a), uc, ec)
            if status != K.ST_DONE:
                if not sup.recover(_CAUSES[status], self.n + a + k):
                    self._settle(status, a + k, u, e)  # raises: the last resort
                self.mon[0] = self.mon[1] = 0.0  # the monitor's window starts again
                if status != K.ST_ENERGY:
                    # the refused sample: the controller has taken it (its state moved on),
                    # the plant has not; it gets u = 0 (control off for one sample)
                    e[a + k] = self.lstate[0] = float(self.plant.step(0.0))
                    u[a + k] = 0.0
                    k += 1
                a += k
                continue
            end = self.n + b
            if end % n_win == 0 and b - a == n_win and sup.observe(ec, end):
                cause = f"error energy {sup.trip_db:g} dB above control-off"
                if not sup.recover(cause, end):
                    sample = end - 1
                    self.n += b
                    exc = DivergenceError(
                        f"diverged at sample {sample} (t = {sample / self.plant.fs:.4f} s): "
                        f"{cause} after {sup.recoveries} recoveries of the supervisor",
                        sample=sample, cause=cause)
                    exc.u, exc.e = u[:b], e[:b]  # type: ignore[attr-defined]
                    raise exc
            a = b
        self.n += n
        return u, e

    def process(self, x: np.ndarray, e: np.ndarray) -> np.ndarray:
        """One block of a backend: references ``x`` and measured errors ``e`` in, commands out.

        The same stepping and monitoring as :meth:`run` (one code path), with the errors
        measured instead of produced by a plant's ``step``: ``e[k]`` is the error the
        controller adapts with at sample ``k`` (the :class:`~piezoavc.realtime.backend.Backend`
        timing contract) and is monitored with ``u[k]``.

        Raises
        ------
        DivergenceError
            As :meth:`run`; ``exc.u`` holds the commands before the fault.
        """
        x = np.asarray(x, dtype=float)
        e_in = np.asarray(e, dtype=float)
        u = np.zeros(x.size)
        e_log = np.zeros(x.size)
        status, k = self._streaming(x, u, e_log, e_in)
        self._settle(status, k, u, e_log)
        return u

    def _settle(self, status: int, k: int, u: np.ndarray, e: np.ndarray) -> None:
        """Advance the sample counter; raise :class:`DivergenceError` on a monitor stop."""
        if status != K.ST_DONE:
            sample = self.n + (k - 1 if status == K.ST_ENERGY else k)
            self.n += k
            why = ""
            if status == K.ST_VOLTAGE:  # the last line of defence (docs §10.9)
                c_max = float(getattr(getattr(self.controller, "core", self.controller),
                                      "u_max", math.inf))
                why = ("; the controller holds no command range" if not math.isfinite(c_max)
                       else f"; the controller's own range is +-{c_max:g}")
            elif status == K.ST_ENERGY:
                n_sat = _n_saturated(getattr(self.controller, "core", self.controller))
                if n_sat:
                    why = (f"; the command was held at its range in {n_sat} samples: an "
                           "unstable adaptation, which the range does not explain")
            sup = self.supervisor
            if sup is not None:
                why += f"; after {sup.recoveries} recoveries of the supervisor"
            exc = DivergenceError(
                f"diverged at sample {sample} (t = {sample / self.plant.fs:.4f} s): "
                f"{_CAUSES[status]} (|u| limit {self.mp[0]:g}, energy threshold "
                f"{10 * math.log10(self.mp[2]):g} dB{why})", sample=sample,
                cause=_CAUSES[status])
            exc.u, exc.e = u[:k], e[:k]  # type: ignore[attr-defined]
            raise exc
        self.n += u.size

    def _compiled(self, u, e):
        if type(self.plant) is not DisturbedPlant:
            return self._compiled_rig(u, e)
        dp: DisturbedPlant = self.plant
        # one evaluation of the base motion: its acceleration is the reference (unless the
        # reference is off the disturbance frequency); H takes no reference
        xb, ab = dp.base(u.size)
        c = self.controller
        if isinstance(c, FxLMS) and dp.f_ref != dp.f0:
            ab = dp.reference(u.size)
        k = 0
        while True:
            p = dp.plant
            if isinstance(c, FxLMS):
                st, k = K.fx_loop(*p.kernel_args, *c.kernel_args, self.mon, self.mp, xb, ab, u,
                                  e, self.lstate, k)
            else:
                _warm.wait()  # a cold cache's H loop compiled in the background (issue 24)
                st, k = K.h_loop(*p.kernel_args, *c.kernel_args, self.mon, self.mp, xb, u, e,
                                 self.lstate, k)
            if int(st) != K.ST_ROOM:
                break
            if not AK.plant_room(p.X, p.M):
                p.grow()
            if isinstance(c, FxLMS) and c.generator is not None and not AK.plant_room(c.gX,
                                                                                      c.gM):
                c._grow_generator()
        dp.n += int(k)
        return int(st), int(k)

    def _compiled_rig(self, u, e):
        """:meth:`_compiled` on the virtual rig (:mod:`piezoavc.simulation._rig_loops`).

        The same signals as :meth:`_streaming` bit for bit: the rig's reference and noise
        of the block, the kernels' ``ST_ROOM`` protocol (grow, call again), and the noise
        of the samples not done given back.
        """
        rig, c = self.plant, self.controller
        if u.size < _RIG_MIN_COMPILED:  # the same signals; a short call costs less this way
            return self._streaming(rig.reference(u.size), u, e)

        inv = type(c) is InversePreisachFxLMS
        fx = c.linear if inv else c
        if inv:
            m, iv = c.inverse.model, c.inverse
            ivp = np.array([iv.slope, iv.amp_gain, 1.0 if iv.slope > 0 else -1.0, iv.u_limit,
                            iv.tol])
            ic = np.array([float(c.n_sat), c.last_v])
        x = rig.reference(u.size) if isinstance(c, (FxLMS, InversePreisachFxLMS)) else None
        work = np.empty(RL.work_size(rig))
        st, a = K.ST_DONE, 0
        while a < u.size and st == K.ST_DONE:  # blocks: the noise of a block is OS x larger
            b = min(u.size, a + RL.BLOCK)
            ub, eb = u[a:b], e[a:b]
            noise, mark = rig._noise_ahead(b - a)
            k = 0
            while True:
                ra = rig.kernel_args
                if inv:
                    st, k = RL.rig_inv_loop(
                        *ra, *fx.kernel_args, m.pf, m.nodes, m.table, m.X, m.S, m.M, m.N,
                        iv._Xt, iv._St, iv._Mt, ivp, iv.n_iter, ic, self.mon, self.mp,
                        x[a:b], noise, ub, eb, self.lstate, k, work)
                elif x is not None:
                    st, k = RL.rig_fx_loop(*ra, *c.kernel_args, self.mon, self.mp, x[a:b],
                                           noise, ub, eb, self.lstate, k, work)
                else:
                    st, k = RL.rig_h_loop(*ra, *c.kernel_args, self.mon, self.mp, noise, ub,
                                          eb, self.lstate, k, work)
                if int(st) != K.ST_ROOM:
                    break
                if not RL.rig_room(rig.ip, rig.px, rig.pmeta):
                    rig._grow()
                if getattr(fx, "generator", None) is not None and not AK.plant_room(fx.gX,
                                                                                    fx.gM):
                    fx._grow_generator()
                if inv:
                    iv._room()
            rig._noise_used(mark, int(k), b - a)  # the noise of the samples not done back
            a += int(k)
            st = int(st)
        if inv:
            c.n_sat, c.last_v = int(ic[RL.IC_NSAT]), float(ic[RL.IC_LASTV])
        return st, a

    def _streaming(self, x, u, e, e_in=None):
        """Sample by sample: the one stepping and monitoring path.

        ``e_in`` None: the plant's ``step`` makes each error; given: the measured error of
        each sample (:meth:`process`).
        """
        step = self.controller.step
        pstep = self.plant.step if e_in is None else None
        mon, mp, monitor = self.mon, self.mp, K.monitor
        u_max = mp[0]
        e_prev = self.lstate[0]
        for k in range(x.size):
            if pstep is None:
                e_prev = e_in[k]
            uk = step(x[k], e_prev)
            if not math.isfinite(uk) or abs(uk) > u_max:
                self.lstate[0] = e_prev
                return int(monitor(mon, mp, uk, 0.0)), k
            ek = pstep(uk) if pstep is not None else e_prev
            code = int(monitor(mon, mp, uk, ek))
            u[k], e[k] = uk, ek
            e_prev = ek
            if code != K.ST_DONE:
                self.lstate[0] = e_prev
                return code, k + 1
        self.lstate[0] = e_prev
        return K.ST_DONE, x.size


@functools.cache
def _compiled_capable(plant: type, controller: type) -> bool:
    """:attr:`ClosedLoop.compiled_capable` by type: the paper plant with A1/A2 or H, the rig
    itself (not a wrapper around it) with A1/A2, H or INV."""
    if plant is DisturbedPlant:
        return controller in (FxLMS, HarmonicController)

    return plant is Rig and controller in (FxLMS, HarmonicController, InversePreisachFxLMS)


def paper_plant(scenario: Scenario, *, interpolation: str = "linear",
                linear: bool = False, actuator=None) -> DisturbedPlant:
    """The paper's plant (or ``actuator``'s) with the scenario's disturbance.

    ``actuator``: any stack model :func:`~piezoavc.actuator.family_plant.stack_plant` takes
    (a Preisach or PI :class:`~piezoavc.actuator.StackActuator`, a
    :class:`~piezoavc.actuator.family_plant.FamilyStack`).
    """
    p = (stack_plant(actuator, fs=scenario.fs, linear=linear) if actuator is not None
         else Plant.paper(interpolation=interpolation, linear=linear,  # type: ignore[arg-type]
                          fs=scenario.fs))
    return DisturbedPlant(p, f0=scenario.f0, x0=scenario.x0)


STACK_SECTIONS = ("material", "stack", "preisach", "coefficients")
"""Configuration sections that describe the stack model (docs §0, §4-§8)."""


def configured_stack(config):
    """The stack model a configuration sets, or None when it leaves the preset's.

    ``config`` (a :class:`~piezoavc.config.PiezoavcConfig` or None) sets the model when a value
    of :data:`STACK_SECTIONS` is the user's (source tag ``USER``: a ``--config`` file or an
    override); then its :meth:`~piezoavc.config.PiezoavcConfig.build_actuator`.
    """
    if config is None:
        return None
    user = any(src.tag == "USER" for key, src in config.sources.items()
               if key.partition(".")[0] in STACK_SECTIONS)
    return config.build_actuator() if user else None


SCENARIO_KEYWORDS = tuple(f.name for f in dataclasses.fields(Scenario)
                       if f.init and f.name != "fs")
"""Scenario fields ``simulate`` takes as keywords (``fs`` is the plant's)."""


def simulate(
    controller: str | Any = "A1",
    plant=None,
    scenario: Scenario | None = None,
    *,
    compiled: bool = True,
    divergence_db: float = 20.0,
    seed: int = 0,
    path=None,
    paths=None,
    e_off: np.ndarray | None = None,
    keep: str = "auto",
    **options: Any,
) -> SimulationResult:
    """Adapt, taper, freeze, settle, measure; and the control-off run (module docstring).

    Parameters
    ----------
    controller
        A registry name (``"A1"``, ``"A2"``, ``"H"``, ``"INV"``; built from the design with
        ``options``) or a controller object.
    plant
        A loop plant (default: the paper's continuous plant at ``scenario.fs``); a bare
        :class:`~piezoavc.simulation.plant.Plant` gets the scenario's base disturbance.
    scenario
        The operating point (default :class:`Scenario` at the plant's rate).  Scenario fields
        (``f0``, ``x0``, ``seconds``, ``n_harmonics`` ...) may also be given as keywords.
    compiled
        Use the compiled loop where it applies (identical results).
    divergence_db
        Error-energy growth over the first 0.1 s window reported as divergence, dB.
    seed
        Seed of the secondary-path identification.
    path
        A :class:`~piezoavc.control.path.PathModel` to build from instead of identifying.
    paths
        The operating point's :class:`~piezoavc.control.path.PathStore`: the path is
        identified once there (with the store's seed) and shared with the other runs of the
        point (a sweep's ``identify = "per-point"``, docs/runs.md).
    e_off
        The control-off error of this plant (reset, ``u = 0``) over the run's samples, when
        the caller already has it (several controllers on one plant and scenario); otherwise
        it is computed.
    keep
        ``"all"``: the result holds every signal; ``"levels"``: the run is streamed in blocks
        (:mod:`piezoavc.simulation.stream`; memory independent of its length, the same
        result bit for bit) and ``e``, ``u``, ``e_off`` hold only the frozen measurement,
        with the error envelope; ``"auto"``: all up to
        :data:`~piezoavc.simulation.stream.AUTO_KEEP_SAMPLES` samples.  The result says which
        (``res.kept``, ``result.json``'s ``signals``).
    **options
        Controller options (``mu``, ``n_taps``, ``variant`` ...); unknown ones raise
        ``TypeError``.

    Raises
    ------
    DivergenceError
        If the adaptation diverges (sample index and cause in the message).
    """
    sc_over = {k: options.pop(k) for k in list(options) if k in SCENARIO_KEYWORDS}
    if scenario is None:
        fs = plant.fs if plant is not None else PAPER_FS
        scenario = Scenario(fs=fs, **sc_over)
    elif sc_over:
        scenario = scenario.replace(**sc_over)
    if plant is None:
        plant = paper_plant(scenario)
    elif isinstance(plant, Plant):
        plant = DisturbedPlant(plant, f0=scenario.f0, x0=scenario.x0)
    require(abs(plant.fs - scenario.fs) <= 1e-9 * scenario.fs, "scenario.fs", scenario.fs,
            f"the plant's rate {plant.fs:g} Hz")
    if isinstance(plant, DisturbedPlant) and (plant.f0 != scenario.f0
                                              or plant.x0 != scenario.x0):
        f_ref = None if plant.f_ref == plant.f0 else plant.f_ref
        plant = DisturbedPlant(plant.plant, f0=scenario.f0, x0=scenario.x0, f_ref=f_ref)
    f_plant = getattr(plant, "f0", None)  # a plant with its own disturbance (LinearPlant)
    if (not isinstance(plant, DisturbedPlant) and isinstance(f_plant, float)
            and abs(f_plant - scenario.f0) > 1e-9 * scenario.f0):
        raise ParameterError(f"scenario.f0={scenario.f0:g} is invalid: the plant's disturbance "
                             f"is at {f_plant:g} Hz; allowed {f_plant:g}")

    resolve_keep(keep, 0, scenario)  # a bad keep fails before the identification
    plant = apply_scenario(plant, scenario)
    # where the controller meets the plant: its declared needs (piezoavc.interfaces)
    check_meeting(controller if isinstance(controller, str) else getattr(controller, "name", "?"),
                  capabilities_of(controller), plant)
    t0 = time.perf_counter()
    plant.reset()
    if isinstance(controller, str):
        design = make_design(plant, scenario, seed=seed, path=path, paths=paths)
        ctrl = get_controller(controller)(design, **options)
        ctrl = _robust(ctrl, design, scenario, plant, seed)
    else:
        if options:
            raise ParameterError(f"options {sorted(options)} are invalid with a controller "
                                 "object: allowed none")
        ctrl = controller
    seq = _measurement_sequence(ctrl, plant, scenario, compiled=compiled,
                                divergence_db=divergence_db, keep=keep, e_off=e_off, t0=t0)
    return _result(seq, options=options, seed=seed, compiled=compiled)


@dataclasses.dataclass
class _Sequence:
    """What the measurement sequence produced (:func:`_measurement_sequence`), for
    :func:`_result`: the signals kept, the phase lengths (samples) and the controller's
    cumulative saturation counts at the phase ends."""

    ctrl: Any
    core: Any
    plant: Any
    loop: Any
    sup: Any
    sc: Scenario
    pred: Any
    seconds_rule: str
    kept: str
    kept_why: str
    stream: Any
    u: np.ndarray
    e: np.ndarray
    e_off: np.ndarray
    off_true: np.ndarray | None
    n_main: int
    n_set: int
    n_meas: int
    n_band: int
    n_total: int
    n_sat_main: int
    n_sat_adapt: int
    n_sat: int
    wall: float


def _measurement_sequence(ctrl, plant, scenario: Scenario, *, compiled: bool,
                          divergence_db: float, keep: str, e_off, t0: float) -> _Sequence:
    """Adapt, taper, average, freeze, settle, measure; and the control-off run (module
    docstring): the loop's part of :func:`simulate`."""
    core = getattr(ctrl, "core", ctrl)  # the controller inside a tracking/online wrapper

    pred = CV.predicted(ctrl)
    seconds_rule = "given"
    if scenario.auto_seconds:  # the run length follows the controller (docs §10.11)
        scenario = scenario.replace(seconds=CV.default_seconds(pred, scenario))
        seconds_rule = "auto"
    sup = _supervision(ctrl, scenario, plant)
    loop = ClosedLoop(plant, ctrl, divergence_db=divergence_db, supervisor=sup)
    sc = scenario
    n_taper = sc.n_taper if hasattr(ctrl, "set_step_scale") else 0
    live = getattr(ctrl, "live_weights", None)
    n_avg = 0
    if live is not None and sc.n_average:
        # FIR weights: whole periods of ``scenario.average``; H: at least its own window
        # (several Gauss-Newton iterates, ``average_samples``)
        n_avg = max(sc.n_average, int(getattr(ctrl, "average_samples", 0)))
        n_avg = min(n_avg, sc.n_adapt // 2)
        n_taper = max(0, n_taper - n_avg)  # the average closes the taper
    n_main = sc.n_adapt - n_taper - n_avg
    n_set, n_meas, n_band = sc.n_settle, sc.n_measure, sc.n_band
    n_total = sc.n_adapt + n_set + n_meas

    kept, kept_why = resolve_keep(keep, n_total, sc)
    stream = (RunStream(n_total, n_adapt=sc.n_adapt, n_main=n_main, n_band=n_band,
                        n_measure=n_meas, fs=sc.fs, f0=sc.f0,
                        u_max=getattr(plant, "u_max", None)) if kept == "levels" else None)
    u_parts, e_parts = [], []

    def run(n: int) -> None:  # one phase: whole (kept), or in blocks into the stream
        if stream is None:
            un, en = loop.run(n, compiled=compiled)
            u_parts.append(un)
            e_parts.append(en)
            return
        for a in range(0, n, STREAM_BLOCK):
            stream.on(*loop.run(min(STREAM_BLOCK, n - a), compiled=compiled))

    run(n_main)
    n_sat_main = _n_saturated(core)
    if n_taper:
        edges = np.linspace(0, n_taper, TAPER_STEPS + 1).round().astype(int)
        for j in range(TAPER_STEPS):
            ctrl.set_step_scale(TAPER_FLOOR ** ((j + 1) / TAPER_STEPS))
            run(int(edges[j + 1] - edges[j]))
        ctrl.set_step_scale(1.0)
    if n_avg:
        # Polyak average over whole periods of f0: the periodic weight jitter of the last
        # adapting samples cancels, so the frozen level does not depend on the instant
        acc = np.zeros_like(live)
        for _ in range(n_avg):
            run(1)
            acc += live
        live[:] = acc / n_avg
    if sup is not None:
        sup.release()
    ctrl.freeze()
    n_sat_adapt = _n_saturated(core)
    run(n_set + n_meas)
    n_sat = _n_saturated(core)
    if stream is None:
        u = np.concatenate(u_parts)
        e = np.concatenate(e_parts)
    wall = time.perf_counter() - t0
    off_true = None
    if e_off is None:
        off = plant.copy()
        off.reset()
        if stream is None:
            e_off = off.run(np.zeros(u.size))
            if hasattr(off, "true_error"):
                off_true = off.true_error()
        else:
            for a in range(0, n_total, STREAM_BLOCK):
                stream.off(off.run(np.zeros(min(STREAM_BLOCK, n_total - a))))
    else:
        require(np.shape(e_off) == (n_total,), "e_off", f"{np.size(e_off)} samples",
                f"the run's {n_total} samples")
        if stream is not None:
            for a in range(0, n_total, STREAM_BLOCK):
                stream.off(np.asarray(e_off[a: a + STREAM_BLOCK], dtype=float))
    if stream is not None:
        # the kept signals: the frozen measurement (the result's e[-n_measure:] as ever)
        u, e, e_off = stream.u_tail, stream.e_tail, stream.off_tail
    return _Sequence(ctrl=ctrl, core=core, plant=plant, loop=loop, sup=sup, sc=sc, pred=pred,
                     seconds_rule=seconds_rule, kept=kept, kept_why=kept_why, stream=stream,
                     u=u, e=e, e_off=e_off, off_true=off_true, n_main=n_main, n_set=n_set,
                     n_meas=n_meas, n_band=n_band, n_total=n_total, n_sat_main=n_sat_main,
                     n_sat_adapt=n_sat_adapt, n_sat=n_sat, wall=wall)


def _result(seq: _Sequence, *, options: dict[str, Any], seed: int,
            compiled: bool) -> SimulationResult:
    """The :class:`~piezoavc.simulation.result.SimulationResult` of a measurement sequence:
    levels, warnings, saturation, windows and the convergence assessment."""
    ctrl, core, plant, loop, sup, sc = seq.ctrl, seq.core, seq.plant, seq.loop, seq.sup, seq.sc
    u, e, e_off, off_true, stream = seq.u, seq.e, seq.e_off, seq.off_true, seq.stream
    n_main, n_set, n_meas, n_band, n_total = (seq.n_main, seq.n_set, seq.n_meas, seq.n_band,
                                              seq.n_total)
    n_sat_main, n_sat_adapt, n_sat = seq.n_sat_main, seq.n_sat_adapt, seq.n_sat
    wall, pred, seconds_rule, kept, kept_why = (seq.wall, seq.pred, seq.seconds_rule, seq.kept,
                                                seq.kept_why)
    meas = e[-n_meas:]
    n_rep = sc.n_harmonics
    warnings: list[str] = []
    info: dict[str, Any] = {"scenario": sc.to_dict(), "seed": seed, "version": __version__,
                            "compiled": compiled and loop.compiled_capable,
                            "plant": repr(plant), "wall_s": wall,
                            "plant_description": getattr(plant, "description",
                                                         type(plant).__name__),
                            "u_rms_frozen": float(np.sqrt(np.mean(u[-n_meas:] ** 2)))}
    info.update({k: getattr(plant, k) for k in ("error_unit", "command_unit")
                 if isinstance(getattr(plant, k, None), str)})
    info.update({k: v for k, v in options.items() if _plain(v)})
    cinfo = getattr(ctrl, "info", {})
    windows = None
    if not (sc.stationary and sc.ideal_sensor):
        # the vibration itself: a sensor's noise, which the controllers partly write into
        # the plant (an LMS cancels the noise within its bandwidth at f0), is not in it
        truth = getattr(plant, "true_error", None)
        e_true = truth() if truth is not None else e
        e_off_true = off_true if off_true is not None else e_off
        windows = run_windows(e_true, e_off_true, sc)
    for k, v in cinfo.items():
        if k == "secondary_path":
            info["secondary_path"] = path_report(v)
            info["secondary_path_fit_percent"] = v.info.get("fit_percent")
            info["_secondary_path"] = v
        elif _plain(v) or (isinstance(v, list) and all(isinstance(x, float) for x in v)):
            info[k] = v
    if hasattr(core, "params") and hasattr(core.params, "mu"):
        info["mu"] = core.params.mu
    info["supervisor_recoveries"] = sup.recoveries if sup is not None else 0
    if sup is not None and sup.message():
        warnings.append(sup.message())
    if isinstance(core, HarmonicController):
        info["mu"] = core.params.alpha
        info["frequency_correction_hz"] = core.frequency_correction
        info["frequency_restarts"] = core.frequency_restarts
        info["n_identifications"] = core.n_identifications
        info["n_updates"] = core.n_updates
        info["block_samples"] = core.B
        if core.n_updates == 0:
            warnings.append(
                f"H made no Gauss-Newton update in {sc.seconds:g} s (one Jacobian "
                f"identification takes {core.identification_time:.3g} s at block "
                f"{core.B} samples): its levels are the control-off levels")
    sat = _saturation(core, n_total, sc.n_adapt, n_sat_main, n_sat_adapt, n_sat)
    if sat["range_limited"]:
        warnings.append(
            f"range-limited: the command was held within +-{sat['u_max']:g} "
            f"{info.get('command_unit', 'V')} (docs §10.9) in "
            f"{100 * sat['saturated_fraction']:.1f} % of the samples (frozen: "
            f"{100 * sat['saturated_fraction_frozen']:.1f} %); the attenuation is the best "
            "this controller reaches within the actuator's range, not its unconstrained "
            "optimum")
    info.update({k: v for k, v in sat.items() if k != "u_max" or math.isfinite(v)})
    off_amp = harmonic_amplitudes(e_off[-n_meas:], sc.fs, sc.f0, n_rep)
    amp = harmonic_amplitudes(meas, sc.fs, sc.f0, n_rep)
    warnings.extend(_worse_than_off(getattr(ctrl, "name", "?"), off_amp, amp, sc))
    warnings.extend(_raised_lines(ctrl, off_amp, amp, sc, meas=meas,
                                  off_meas=e_off[-n_meas:]))
    warnings.extend(_capped_step_warning(getattr(ctrl, "name", "?"), info, off_amp, amp, sc))
    per = period_samples(sc.f0, sc.fs)
    resid = (float(np.max(np.abs(meas[per:] - meas[:-per]))) if 0 < per < meas.size
             else float("nan"))
    n_band_end = n_main
    band_seg = (e[max(0, n_band_end - n_band): n_band_end] if stream is None
                else stream.band)
    info["seconds_rule"] = seconds_rule
    if isinstance(core, HarmonicController):
        info["n_controlled"] = core.params.n_harmonics
    res = SimulationResult(
        controller=getattr(ctrl, "name", "?"), fs=sc.fs, f0=sc.f0, e=e, u=u,
        n_adapt=sc.n_adapt, n_settle=n_set, n_measure=n_meas,
        off_amplitude=off_amp, amplitude=amp,
        band_amplitude=band_amplitudes(band_seg, sc.fs, sc.f0, n_rep,
                                       half_width=min(25.0, sc.f0 / 6)),
        periodic_residual=resid,
        weights=core.weights if hasattr(core, "weights") else None,
        gains=core.gains if isinstance(core, HarmonicController) else None,
        phi=core.phi_magnitude() if isinstance(core, HarmonicController) else None,
        e_off=e_off, info=info, scenario=sc, warnings=warnings, windows=windows,
        saturated_fraction=sat["saturated_fraction"],
        saturated_fraction_frozen=sat["saturated_fraction_frozen"],
        range_limited=sat["range_limited"], u_max=sat["u_max"],
        supervision=sup.report if sup is not None else {"on": False},
        kept=kept, signals_start=n_total - e.size,
        envelope=None if stream is None else stream.envelope.values(),
        envelope_block=0 if stream is None else stream.envelope.block)
    res.info["signals_kept"] = kept
    res.info["signals_kept_why"] = kept_why
    res.convergence, more = CV.assess(
        res, pred, u_max=getattr(plant, "u_max", None), path=cinfo.get("secondary_path"),
        levels=None if stream is None else stream.line_levels(),
        at_range=None if stream is None else stream.at_range)
    res.warnings.extend(more)
    return res


def _n_saturated(core) -> int:
    """The controller's count of range-constrained samples (0 if it keeps none)."""
    return int(getattr(core, "n_saturated", 0))


def _saturation(core, n_total: int, n_adapt: int, n_main_end: int, n_adapt_end: int,
                n_end: int) -> dict[str, Any]:
    """Saturation of a run (docs §10.9) from the controller's cumulative counts.

    Range-limited: the constraint acted after the main adaptation (while the weights are
    averaged or tapered, or frozen), i.e. on the result that is measured.
    """
    n_frozen = max(1, n_total - n_adapt)
    return {"u_max": float(getattr(core, "u_max", math.inf)),
            "saturated_samples": int(n_end),
            "saturated_fraction": n_end / max(1, n_total),
            "saturated_fraction_frozen": (n_end - n_adapt_end) / n_frozen,
            "range_limited": bool(n_end > n_main_end)}


WORSE_DB = 1.0
"""A frozen f0 this far above its control-off level (dB) is said to be made worse."""


def _worse_than_off(name: str, off_amp, amp, sc: Scenario) -> list[str]:
    """A frozen f0 line above its control-off level, said first and in those words.

    Every controller addresses f0; one that leaves it higher than control-off (a cancelling
    phase not found: a path model wrong at f0, or a run that ended mid-way) must say so,
    whatever reasons the other warnings give.  The stack's own harmonics, which a
    single-frequency controller raises by driving the stack, are in the summary's share of
    the uncontrolled lines, not here.
    """
    if not (off_amp.size and amp.size and off_amp[0] > 0 and amp[0] > 0):
        return []
    d = 20.0 * math.log10(amp[0] / off_amp[0])
    if d <= WORSE_DB:
        return []
    return [f"worse than control-off: {name} raised {sc.f0:g} Hz by {d:.1f} dB (frozen "
            "weights against the control-off run)"]


RAISED_FLOOR_DB = -80.0
"""A control-off harmonic below this level (dB re the control-off f0) is no line of the
disturbance: a harmonic above it with control on is the driven stack's own, not made worse."""


LINE_SNR = 3.0
"""A harmonic is a line (of the disturbance with control off, of the run with it on) where its
amplitude is at least this many times the rms of the neighbouring bins (about 10 dB)."""


def _line_floor(e: np.ndarray, fs: float, f0: float, ks) -> np.ndarray:
    """The rms amplitude of the DFT bins 2..8 bins either side of each ``k f0`` (none of them a
    harmonic), per ``k``; zeros where the record is not whole periods (no exact bins)."""
    per_f = e.size * f0 / fs
    out = np.zeros(len(ks))
    if not (abs(per_f - round(per_f)) < 1e-9 and round(per_f) >= 1):
        return out
    per = int(round(per_f))
    _, X = spectrum_amplitude(e, fs)
    for j, k in enumerate(ks):
        bins = [b for m in range(2, 9) for b in (k * per - m, k * per + m)
                if 0 < b < X.size and b % per]
        if bins:
            out[j] = float(np.sqrt(np.mean(X[bins] ** 2)))
    return out


def _raised_lines(ctrl, off_amp, amp, sc: Scenario, *, meas=None, off_meas=None) -> list[str]:
    """Harmonics ``k >= 2`` a controller drives (its lines, ``controlled_harmonics``) left
    above their control-off level, in one warning with each level.

    A single-frequency controller (A1) drives f0 only; the harmonics it raises through the
    stack are the summary's share of the uncontrolled lines.  A2 (its generator's lines),
    INV (the linearised stack) and H (its K lines) address ``2 f0 ...``: one that leaves such
    a line higher than control-off made it worse, and says so.
    """
    if not (off_amp.size and amp.size and off_amp[0] > 0):
        return []
    name = getattr(ctrl, "name", "?")
    ks = [k for k in controlled_harmonics(ctrl, amp.size)
          if 2 <= k <= min(amp.size, off_amp.size)]
    zeros = np.zeros(len(ks))
    fl_on = zeros if meas is None else _line_floor(np.asarray(meas), sc.fs, sc.f0, ks)
    fl_off = zeros if off_meas is None else _line_floor(np.asarray(off_meas), sc.fs, sc.f0, ks)
    raised = []
    for j, k in enumerate(ks):
        if not (off_amp[k - 1] > LINE_SNR * fl_off[j] and amp[k - 1] > LINE_SNR * fl_on[j]
                and off_amp[k - 1] > 0):
            continue  # not a line both ways: the measurement's noise, not a raised harmonic
        d = 20.0 * math.log10(max(amp[k - 1], 1e-300) / off_amp[k - 1])
        lv = 20.0 * math.log10(max(amp[k - 1], 1e-300) / off_amp[0])
        lo = 20.0 * math.log10(off_amp[k - 1] / off_amp[0])
        # a line the disturbance itself holds (the rig's); without one (the paper plant's
        # pure base sine) every driven stack makes its harmonics, A1's more than A2's
        if d > WORSE_DB and lo > RAISED_FLOOR_DB:
            raised.append(f"{k * sc.f0:g} Hz by {d:.1f} dB (to {lv:.1f} dB re the off f0; "
                          f"control-off {lo:.1f} dB)")
    if not raised:
        return []
    core = getattr(ctrl, "core", ctrl)
    why = ("its lines there come from its harmonic generator, a model of the stack alone "
           "(docs §10.4): harmonics of the plant's own (a shaker's, a loose seat's) are not "
           "in it" if getattr(core, "generator", None) is not None else
           "the line did not settle at a cancelling gain")
    return [f"worse than control-off at a harmonic it drives: {name} raised "
            + "; ".join(raised) + f"; {why}. A1 (f0 only) leaves the harmonics near their "
            "control-off level; H drives each of its lines towards its own target"]


CAPPED_STEP_WARN_DB = 10.0
"""A run whose default step sat at the stability cap and lowered f0 by less than this warns."""


def _capped_step_warning(name: str, info: dict, off_amp, amp, sc: Scenario) -> list[str]:
    """Why a default-step FxLMS run barely attenuated f0: its step sat at a stability bound.

    The bounds of :func:`~piezoavc.control.path.normalised_step` are the per-sample cap
    ``margin |H_hat(f0)| / max|H_hat|`` (over the path's trusted band, docs §10.3.1) and
    half the equivalent loop's limit (docs §10.3.2); both are small where the path's gain at
    f0 is far below its peak (low ``f0 / fs`` on an acceleration path).  The step is then
    ``mu_time / mu_stab`` times smaller than the one of the stated time constant, and the
    run can end before the controller converges.
    """
    mu_time = info.get("mu_time")
    bounds = [b for b in (info.get("mu_cap"), info.get("mu_loop")) if b is not None]
    if info.get("mu_rule") != "time constant" or not bounds or mu_time is None:
        return []
    mu_stab = min(bounds)
    if not mu_stab < mu_time or not (off_amp.size and amp.size and amp[0] > 0):
        return []
    att = 20.0 * math.log10(off_amp[0] / amp[0])
    if att >= CAPPED_STEP_WARN_DB:
        return []
    did = f"lowered {sc.f0:g} Hz by {att:.1f} dB" if att >= 0 else f"raised {sc.f0:g} Hz by " \
        f"{-att:.1f} dB"
    if info.get("stability_bound") == "loop":  # normalised_step's choice, one home
        held = (f"is held at half the stability limit of its loop, mu_bar = {mu_stab:.3g} "
                f"(the path peaks far above its gain at f0 at fs = {sc.fs:g} Hz, docs "
                "§10.3.2)")
    else:
        held = (f"is held at the stability cap margin |H(f0)|/max|H| = {mu_stab:.3g} (the "
                f"secondary path's gain at f0 is far below its peak at fs = {sc.fs:g} Hz, "
                "docs §10.3.1)")
    return [f"{name} {did} in {sc.seconds:g} s: its default step {held}, "
            f"{mu_time / mu_stab:.3g}x below the step of its time constant, so it "
            "converges that much slower; lengthen --seconds, or use H"]


def _robust(ctrl, design, scenario: Scenario, plant, seed: int):
    """The controller with the scenario's frequency tracking and online adaptation."""
    return robust_controller(ctrl, design, scenario, u_max=plant.u_max,
                             std=plant.identification_std, clip=plant.identification_clip,
                             seed=seed)


def _supervision(ctrl, scenario: Scenario, plant):
    """The graceful supervisor of a run (``scenario.supervise``; docs §10.8), or None.

    On for every controller with adaptive weights (A1, A2, H, INV and their wrappers); off
    for a controller without them and with ``scenario.online``, whose own supervisor
    (:class:`~piezoavc.control.online.Supervisor`) restores the weights and re-identifies
    the path (a second one acting on the same trips would freeze and slow the controller in
    the middle of that identification: measured, A2's path step then no longer recovers).
    """
    if not scenario.supervise or scenario.online:
        return None

    try:
        # the kept weights: least energy in the lines the controller addresses (docs §10.8)
        return Supervision(ctrl, window=max(1, int(round(0.1 * plant.fs))), fs=plant.fs,
                           f0=scenario.f0,
                           harmonics=controlled_harmonics(ctrl, scenario.n_harmonics))
    except TypeError:
        return None


def _plain(v: Any) -> bool:
    return isinstance(v, (str, int, float, bool, type(None)))
