"""Time-domain FxLMS controllers A1 and A2 (docs §10.2-10.4, paper eqs. 35-39).

``A1``
    Single-frequency reference ``x(n) = a_b(n)`` (the base acceleration), FIR ``w`` of
    ``n_W`` taps, filtered reference ``r = H_hat * x`` with the identified FIR ``H_hat``
    (docs §10.3).
``A2``
    Multi-harmonic reference ``x_h(n)`` from the *harmonic generator*: an independent copy of
    the nonlinear plant (own demagnetised Preisach state) driven by
    ``u_g = U_g a_b / (w0^2 X0)``, its free-end acceleration rescaled to the amplitude of
    ``a_b`` (docs §10.4).  Adaptation with the real gain ``G`` of eq. (39),
    ``w <- w - 2 mu G x_h e``.  Variants (``variant=``):

    * ``"delayed"`` (default, spec "A2-d"): ``G x_h(n-1)``, i.e. a secondary-path model
      ``G z^-1``.  The causal second difference lags the k-th harmonic by ``k w0 T``; a
      delay-free real gain is stable only below ``fs/4`` and the generator output contains all
      harmonics and aliased lines, so
    * ``"literal"``: ``G x_h(n)`` as printed; this diverges (docs §10.4) and is kept to show it.

Both are :class:`FxLMS` instances: A2 is FxLMS with reference = generator output and
``H_hat = [0, G]`` (or ``[G]``), so one kernel serves both.

Step size (the CLI's ``--mu``): the *normalised* step ``mu_bar``; the update uses
``mu = mu_bar / (|r|^2 + eps)`` with ``|r|^2`` the energy of the ``n_W`` filtered-reference
samples in the update, so ``mu_bar = 0.05`` is the spec's default
``mu = 0.05 / (n_W mean(r^2))`` (docs §10.3, §12.11).  With ``normalised=False`` ``mu`` is used
as given (units (V/(m/s^2)) / (m/s^2)^2 ...).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from piezoavc.actuator import StackActuator
from piezoavc.actuator import _kernels as AK
from piezoavc.actuator.family_plant import stack_plant
from piezoavc.analysis.filters import butter_lowpass_sos, sos_filter
from piezoavc.analysis.harmonics import db, harmonic_amplitudes, whole_periods
from piezoavc.control import _kernels as K
from piezoavc.control.base import (
    ArrayStateMixin,
    ControllerState,
    NonNegative,
    NonNegativeInt,
    Positive,
    PositiveInt,
    register,
)
from piezoavc.control.path import PathModel, normalised_step
from piezoavc.errors import require, require_finite
from piezoavc.hysteresis import _kernels as HK
from piezoavc.interfaces import Capabilities
from piezoavc.lti import is_lti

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
    u_max
        Command range ``|u| <= u_max``, command unit (V): output-constrained FxLMS, the
        command clipped and the weights projected back into the range (docs §10.9;
        ``inf``: unconstrained).
    """

    n_taps: int = 128
    mu: float = 0.05
    leak: float = 0.0
    normalised: bool = True
    eps: float = 1e-12
    u_max: float = math.inf

    def __post_init__(self) -> None:
        require(isinstance(self.n_taps, int) and self.n_taps >= 1, "n_taps", self.n_taps,
                "an integer >= 1")
        mu = require_finite("mu", self.mu)
        require(mu >= 0, "mu", mu, ">= 0")
        require(require_finite("leak", self.leak) >= 0, "leak", self.leak, ">= 0")
        require(require_finite("eps", self.eps) >= 0, "eps", self.eps, ">= 0")
        require(isinstance(self.u_max, (int, float)) and self.u_max > 0, "u_max", self.u_max,
                "> 0 (inf: unconstrained)")


class FxLMS(ArrayStateMixin):
    """Filtered-reference LMS controller (streaming; see :mod:`piezoavc.control.base`).

    Parameters
    ----------
    h
        Secondary-path model ``H_hat`` (error unit per command unit, e.g. (m/s^2)/V) used
        to filter the reference: FIR taps, a
        :class:`~piezoavc.control.path.PathModel`, or a scipy.signal / python-control LTI
        system (converted once to ``n_h`` taps by :func:`piezoavc.lti.to_fir`; a discrete
        system gives ``fs`` its ``1/dt``, a continuous one needs ``fs``).
    params
        :class:`FxLMSParams`.
    generator
        Optional harmonic-generator plant (a :class:`~piezoavc.simulation.plant.Plant`);
        when given the reference entering the filter is
        ``generator_scale * generator.step(generator_gain * x)``.  A Preisach plant runs
        inside the compiled step; a plant without compiled loops (``compiled_loops =
        False``: a PI or any family's stack, docs §16.14) is stepped here and its state
        (``snapshot`` / ``restore_arrays``) joins :attr:`state` as ``generator.*``.
    generator_gain, generator_scale
        V per (m/s^2) of reference, and the rescaling of the generator's acceleration (-).
    generator_sos
        Optional low-pass of the generator output, second-order sections ``(n, 6)`` in
        scipy's ``sos`` layout (``a0 = 1``), at most 8 sections.
    name
        Registry name (``"A1"``, ``"A2"``).
    fs
        Sampling rate the controller was designed for, Hz (a loop at another rate refuses it;
        None: not checked).  With an LTI ``h``: the rate it is discretised at (a discrete
        system's ``1/dt`` when None).
    n_h
        Taps of the FIR an LTI ``h`` is converted to (ignored for taps and path models).
    """

    _state_names = ("w", "xbuf", "rbuf", "st", "gX", "gS", "gM", "gZ", "fp")
    # fp carries the adapt/freeze flag and the (tapered) step: a frozen snapshot restores
    # frozen

    def __init__(self, h: np.ndarray, params: FxLMSParams = FxLMSParams(), *,
                 generator=None, generator_gain: float = 0.0, generator_scale: float = 1.0,
                 generator_sos: np.ndarray | None = None,
                 name: str = "fxlms", info: dict | None = None,
                 fs: float | None = None, n_h: int = 100) -> None:
        if isinstance(h, PathModel) or is_lti(h):  # converted once, here (docs §10.3)
            path = PathModel.from_system(h, fs, n_taps=None if isinstance(h, PathModel)
                                         else n_h)
            h, fs = path.h, path.fs
        h = np.array(h, dtype=float).ravel()  # an own writable copy (one numba signature)
        require(h.size >= 1 and bool(np.all(np.isfinite(h))), "h", f"{h.size} taps",
                "a non-empty finite FIR")
        self.h = h
        self.params = params
        self.name = name
        self.fs = None if fs is None else float(fs)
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
        self.fp[K.FP_UMAX] = p.u_max
        if generator_sos is not None:
            sos = np.asarray(generator_sos, dtype=float).reshape(-1, 6)
            require(1 <= sos.shape[0] <= K.FP_MAXSEC and bool(np.all(sos[:, 3] == 1.0)),
                    "generator_sos", f"{sos.shape[0]} sections",
                    f"1 ... {K.FP_MAXSEC} second-order sections with a0 = 1")
            self.fp[K.FP_NSEC] = sos.shape[0]
            for i, (b0, b1, b2, _, a1, a2) in enumerate(sos):
                self.fp[K.FP_SOS + 5 * i: K.FP_SOS + 5 * i + 5] = (b0, b1, b2, a1, a2)
        self.streamed = generator is not None and not getattr(generator, "compiled_loops", True)
        g_mode = 0 if generator is None else (2 if self.streamed else 1)
        self.ip = np.array([p.n_taps, h.size, g_mode], dtype=np.int64)
        self.reset()

    def reset(self) -> None:
        """The initial state: zero weights and history, adapting at the full step (a freeze
        or a taper undone), the generator (if any) back to its demagnetised state."""
        self.fp[K.FP_ADAPT] = 1.0
        self.fp[K.FP_MU] = self.params.mu
        n_w = self.params.n_taps
        n_x = max(n_w, self.h.size)
        self.w = np.zeros(n_w)
        self.xbuf = np.zeros(2 * n_x)
        self.rbuf = np.zeros(2 * n_w)
        self.st = np.zeros(K.ST_SIZE)
        if self.generator is not None:
            self.generator.reset()
        if self.generator is not None and not self.streamed:
            g = self.generator
            # writable copies of the generator's read-only constants: a deep copy of this
            # controller (the real-time runner warms one up) then has the same numba
            # signature (a read-only array is another type, so the original's first step
            # would otherwise compile or load a second specialisation, ~5-10 ms)
            self.gpf, self.gnodes, self.gtable = g.pf, np.array(g.nodes), np.array(g.table)
            self.gX, self.gS, self.gM, self.gN, self.gZ = g.X, g.S, g.M, g.N, g.Z
        else:  # typed placeholders, never touched
            self.gpf = np.zeros(AK.PF_SIZE)
            self.gnodes = np.zeros(2)
            self.gtable = np.zeros((2, 2))
            self.gX, self.gS = np.zeros(4), np.zeros(4)
            self.gM, self.gN, self.gZ = np.zeros(HK.META_SIZE), np.zeros((3, 0)), np.zeros(2)

    @property
    def state(self) -> ControllerState:
        """Snapshot of the runtime arrays (a streamed generator's as ``generator.*``)."""
        st = ArrayStateMixin.state.fget(self)
        if self.streamed:
            st.arrays.update({f"generator.{k}": v
                              for k, v in self.generator.snapshot().items()})
        return st

    def restore(self, state: ControllerState) -> None:
        """Continue from a snapshot taken by :attr:`state`."""
        if self.streamed and isinstance(state, ControllerState):
            gen = {k[10:]: v for k, v in state.arrays.items() if k.startswith("generator.")}
            rest = {k: v for k, v in state.arrays.items() if not k.startswith("generator.")}
            ArrayStateMixin.restore(self, ControllerState(state.name, rest))
            self.generator.restore_arrays(gen)
            return
        ArrayStateMixin.restore(self, state)

    def _after_restore(self) -> None:
        # the generator model works on the restored arrays
        if self.generator is not None and not self.streamed:
            g = self.generator
            g.X, g.S, g.M, g.Z = self.gX, self.gS, self.gM, self.gZ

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
        if self.streamed:  # the generator's acceleration enters the compiled step
            x = self.generator.step(self.fp[K.FP_GU] * float(x), 0.0)
        elif self.generator is not None and not AK.plant_room(self.gX, self.gM):
            self._grow_generator()
        return float(K.fx_step(*self.kernel_args, float(x), float(e_prev)))

    def freeze(self) -> None:
        """Stop adapting (weights kept)."""
        self.fp[K.FP_ADAPT] = 0.0

    def set_step_scale(self, scale: float) -> None:
        """Scale the step to ``scale * mu`` (the runner's taper before freezing; 1 restores)."""
        self.fp[K.FP_MU] = self.params.mu * float(scale)

    def unfreeze(self) -> None:
        """Resume adapting."""
        self.fp[K.FP_ADAPT] = 1.0

    @property
    def weights(self) -> np.ndarray:
        """Current weights ``w`` (V/(m/s^2)), a copy."""
        return self.w.copy()

    @property
    def u_max(self) -> float:
        """The command range ``|u| <= u_max`` the controller holds, V (inf: none)."""
        return float(self.fp[K.FP_UMAX])

    @property
    def n_saturated(self) -> int:
        """Samples since :meth:`reset` whose command the range constrained (docs §10.9)."""
        return int(self.st[K.ST_NSAT])

    @property
    def live_weights(self) -> np.ndarray:
        """The weight array itself (the runner averages it before freezing)."""
        return self.w

    def __repr__(self) -> str:
        return (f"FxLMS(name={self.name!r}, n_taps={self.params.n_taps}, n_h={self.h.size}, "
                f"mu={self.params.mu:g}, generator={self.generator is not None})")


def default_taps(f0: float, fs: float, *, minimum: int = 128, limit: int = 4096) -> int:
    """Default FIR length ``n_W`` for an operating point.

    At least ``minimum`` taps and two periods of ``f0``, and a whole number of half periods
    where one is near.  The normalised step divides by the filtered reference's energy over
    the ``n_W``-sample window.  For a sinusoid that energy is constant only over whole half
    periods; otherwise it oscillates at ``2 f0`` by about ``1 / (2 n_W sin(w0 T))``
    relative, and multiplied with the harmonics the controller cannot cancel (A1's 2f0,
    3f0) it biases the f0 update, so the weights settle short of cancellation.  Measured on
    the paper plant at fs = 10 kHz, f0 = 60 Hz (a period is 167 samples): A1's frozen f0
    level -13.3 dB with 16 taps, -26.3 dB with 128, -46.4 dB with 512; this rule gives 500
    taps (six half periods, exact) and -55 dB.
    """
    half = fs / (2.0 * f0)
    need = max(int(minimum), int(math.ceil(2.0 * fs / f0)))
    m0 = max(1, int(math.ceil(need / half - 1e-9)))
    for m in range(m0, m0 + 64):
        n = int(round(m * half))
        if n > limit:
            break
        if n >= need and abs(m * half - n) < 0.02:
            return n
    return min(need, limit)


def with_latency(path, latency: int):
    """The path model with ``latency`` samples of pure delay in front (a backend's)."""
    require(isinstance(latency, int) and latency >= 0, "latency", latency, "an integer >= 0")
    if latency == 0:
        return path
    return PathModel(np.r_[np.zeros(latency), path.h], path.fs,
                     {**path.info, "latency": latency})


def command_range(design, u_max: float | None) -> float:
    """The command range a controller holds: ``u_max`` or the design's (the plant's), V.

    A given ``u_max`` may only narrow the plant's range (docs §10.9).
    """
    lim = float(getattr(design, "u_max", math.inf))
    if u_max is None:
        return lim
    require(0 < u_max <= lim, "u_max", u_max, f"0 < u_max <= {lim:g} (the plant's range)")
    return float(u_max)


def _step(design, path, mu, time_constant, margin, share: float = 1.0):
    """``(mu_bar, info)``: the given step, or the rate-invariant default from the path.

    ``info["tau_s"]`` is the f0 line's time constant of the step used (docs §10.11):
    ``2 / (share mu_bar fs)``, also for a given ``mu``.
    """
    mu_d, info = normalised_step(path, design.f0, fs=design.fs, time_constant=time_constant,
                                 margin=margin, share=share)
    if mu is None:
        return mu_d, {**info, "mu_rule": "time constant"}
    mu = float(mu)
    return mu, {**info, "mu_rule": "given", "tau_s": 2.0 / (mu * design.fs * share),
                "cap_binds": False}


@register("A1", capabilities=Capabilities(reference=True))
def make_a1(design, *, mu: Positive | None = None, time_constant: Positive = 0.05,
            margin: Positive = 1.0, n_taps: PositiveInt | None = None,
            leak: NonNegative = 0.0, normalised: bool = True, h: Any = None,
            n_h: PositiveInt = 100, identification: Literal["ls", "lms", "linear"] = "ls",
            latency: NonNegativeInt = 0, u_max: Positive | None = None) -> FxLMS:
    """A1: single-frequency FxLMS with an identified FIR ``H_hat`` (docs §10.3).

    Parameters
    ----------
    design
        :class:`~piezoavc.control.base.Design` (operating point, path identification).
    mu
        Normalised step ``mu_bar``; default: from ``time_constant`` and the path
        (:func:`~piezoavc.control.path.normalised_step`), so the convergence time does not
        depend on ``fs`` or ``f0``.
    time_constant, margin
        Convergence time constant of the default step, s, and its stability margin (-).
    n_taps, leak, normalised
        Filter length ``n_W`` (default :func:`default_taps`: >= 128 taps, >= two periods, a
        whole number of half periods where one is near; the paper: 128), leakage, step
        normalisation.
    h
        A secondary-path model to use instead of identifying one: a
        :class:`~piezoavc.control.path.PathModel` (at ``design.fs``), FIR taps at
        ``design.fs`` (used as given), or a scipy.signal / python-control LTI system
        (discretised at ``design.fs`` if continuous, converted to ``n_h`` taps by
        :meth:`~piezoavc.control.path.PathModel.from_system`).
    n_h, identification
        Identified FIR length and method (``"ls"``, ``"lms"``; ``"linear"`` is the paper
        plant's linear model and needs a plant that has one).
    latency
        A backend's command latency, samples, not seen by the identification: the model
        gets ``z^-latency`` in front.
    u_max
        Command range held by design (output-constrained FxLMS, docs §10.9), V; default
        the plant's (``design.u_max``), a given one may only narrow it.
    """
    if h is None:
        path = design.secondary_path(n_taps=n_h, method=identification)
    elif isinstance(h, PathModel):
        h.check_rate(design.fs, what="A1")
        path = h
    else:
        path = PathModel.from_system(h, design.fs, n_taps=n_h if is_lti(h) else None)
    path = with_latency(path, latency)
    mu_bar, info = _step(design, path, mu, time_constant, margin)
    info["secondary_path"] = path
    n_taps = default_taps(design.f0, design.fs) if n_taps is None else n_taps
    info["n_taps"] = n_taps
    return FxLMS(path.h, FxLMSParams(n_taps=n_taps, mu=mu_bar, leak=leak,
                                     normalised=normalised,
                                     u_max=command_range(design, u_max)),
                 name="A1", info=info, fs=design.fs)


def harmonic_generator(stack, *, fs: float, f0: float, u_g: float, n_harmonics: int = 1):
    """A2's harmonic generator: a free-stack model and the scale of its output (docs §10.4).

    The generator is the stack *model* (a :class:`~piezoavc.actuator.StackActuator`, e.g. one
    identified from the user's measurements, ``load_model``, or a
    :class:`~piezoavc.actuator.family_plant.FamilyStack` of any hysteresis family, docs
    §16.14; its plant by :func:`~piezoavc.actuator.family_plant.stack_plant`) as a
    per-sample free-stack acceleration model at ``fs``.  Driven with ``u_g sin(w0 t)`` its
    fundamental has the amplitude ``A_g``, measured here over one second; ``1 / A_g``
    rescales its output so the reference entering the filter has unit fundamental (times
    the reference amplitude).

    Returns
    -------
    (generator, A)
        The model (demagnetised) and the amplitudes of its harmonics ``1..n_harmonics``,
        m/s^2 (``A[0]`` the fundamental).
    """
    gen = stack_plant(stack, fs=fs)
    n = whole_periods(1.0, f0, fs)
    t = np.arange(2 * n) / fs
    a = gen.copy().run(u_g * np.sin(2 * math.pi * f0 * t))
    amps = harmonic_amplitudes(a[-n:], fs, f0, n_harmonics)
    require(amps[0] > 0 and math.isfinite(amps[0]), "u_g", u_g,
            "a drive that moves the generator")
    return gen, amps


def reference_filter(amps, path, *, f0: float, fs: float, lowpass: bool = True,
                     equalise: bool = True, max_boost_db: float = 40.0) -> np.ndarray | None:
    """Second-order sections that shape A2's generator output (docs §10.4; docs §10.4).

    ``equalise``: one peaking section per harmonic ``k = 2..K`` (RBJ cookbook, ``Q = 2k``)
    that brings line ``k`` of the filtered reference ``r = H_hat x_h`` to the level of the
    fundamental, ``g_k = A_1 |H_hat(f0)| / (A_k |H_hat(k f0)|)`` (within
    ``+-max_boost_db``: a boost or a cut).  With a normalised step every line adapts at a rate
    proportional to its share of ``|r|^2``; the generator's 2f0 is about 30 dB below its
    fundamental, so unequalised the 2f0 mode is tens of times slower than f0.  Its 3f0 through
    the acceleration path (``|H(3 f0)| ~ 9 |H(f0)|``) is above the fundamental: boosting
    only, 3f0 held 71-78 % of ``|r|^2`` and f0 3-5 % (measured at six operating points), so
    f0 converged 4-7x slower than the equal share assumed; the cut restores it (docs §10.11).  ``lowpass``: a 4th-order Butterworth at
    ``(K + 1/2) f0`` (at most 0.45 fs) removes the generator's broadband content.  The
    controller's own filter absorbs the sections' gain and phase at the harmonics.
    """
    sos = []
    K = len(amps)
    if equalise and K > 1:
        H = np.abs(path.response(f0 * np.arange(1, K + 1)))
        for k in range(2, K + 1):
            a_k = float(amps[k - 1])
            if not (math.isfinite(a_k) and k * f0 < 0.45 * fs):
                continue
            ratio = amps[0] * H[0] / max(a_k * H[k - 1], 1e-300)
            g_db = float(np.clip(db(ratio, 1.0), -max_boost_db, max_boost_db))
            if abs(g_db) < 0.5:
                continue
            A = 10 ** (g_db / 40)
            w = 2 * math.pi * k * f0 / fs
            alpha = math.sin(w) / (2 * 2 * k)
            b = np.array([1 + alpha * A, -2 * math.cos(w), 1 - alpha * A])
            a = np.array([1 + alpha / A, -2 * math.cos(w), 1 - alpha / A])
            sos.append(np.r_[b / a[0], 1.0, a[1:] / a[0]])
    if lowpass:
        f_c = min((K + 0.5) * f0, 0.45 * fs)
        sos.extend(butter_lowpass_sos(4, f_c, fs))
    return np.array(sos) if sos else None


def reference_share(gen, h: np.ndarray, sos: np.ndarray | None, *, f0: float, fs: float,
                    u_g: float) -> float:
    """The f0 line's fraction of the filtered reference's power, ``s`` (-), docs §10.11.

    The generator (a copy, demagnetised) is driven with ``u_g sin(w0 t)`` for two seconds of
    whole periods; its output, shaped by ``sos`` and filtered by the path FIR ``h``, is A2's
    filtered reference ``r``; ``s = (A_1^2 / 2) / mean(r^2)`` over the second half.  The
    normalised step then gives f0 the time constant ``2 / (s mu_bar fs)``
    (:func:`~piezoavc.control.path.normalised_step`).
    """
    n = whole_periods(1.0, f0, fs)
    t = np.arange(2 * n) / fs
    g = gen.copy()
    g.reset()
    x = g.run(u_g * np.sin(2 * math.pi * f0 * t))
    if sos is not None:
        x = sos_filter(sos, x)
    r = np.convolve(x, np.asarray(h, dtype=float))[: x.size][-n:]
    p = float(np.mean(r ** 2))
    a1 = float(harmonic_amplitudes(r, fs, f0, 1)[0])
    if not (p > 0 and math.isfinite(p) and math.isfinite(a1)):
        return 1.0
    return float(min(1.0, max(1e-6, a1 * a1 / 2 / p)))


@register("A2", capabilities=Capabilities(reference=True, stack_model=True,
                                          harmonics=True))
def make_a2(design, *, mu: Positive | None = None, time_constant: Positive = 0.05,
            margin: Positive = 1.0, n_taps: PositiveInt | None = None,
            leak: NonNegative = 0.0, normalised: bool = True,
            variant: Literal["fir", "delayed", "literal"] = "fir", u_g: Positive = 36.0,
            stack=None, gain: float | None = None, delay: NonNegativeInt | None = None,
            n_h: PositiveInt = 100, latency: NonNegativeInt = 0, lowpass: bool | None = None,
            equalise: bool | None = None, u_max: Positive | None = None) -> FxLMS:
    """A2: harmonic-generator reference, real gain ``G`` (eq. 39), docs §10.4.

    Parameters
    ----------
    design
        :class:`~piezoavc.control.base.Design`.
    mu, time_constant, margin, n_taps, leak, normalised
        As for A1 (the default step uses the identified path).  The reference's lines share
        the normalised step, so the default is ``1 / s`` times A1's for the same
        ``time_constant`` of the f0 line (under the same stability cap), ``s`` the f0 line's
        measured share of the filtered reference's power (:func:`reference_share`; about
        ``1 / n_harmonics`` with the equaliser); measured at 150 Hz, three harmonics, a
        +-2 % drift at 1 Hz/s: the shared step kept 24.2 dB in the worst 1 s window, the
        per-line step 32.7 dB (docs §10.4, §10.8, §10.11).
    variant
        ``"fir"`` (default): the generator's output filtered by the identified FIR, as A1
        filters its reference.  ``"delayed"`` (A2-d, the paper's point): the real gain with
        the path's delay, ``G z^-D`` (eq. 39).  ``"literal"``: ``G`` as printed (diverges,
        kept to show it).  Why not A2-d by default: the generator's output is not a few
        lines but carries broadband content (its slope changes at the Everett grid nodes,
        amplified by the second difference ``fs^2``), and ``G z^-D`` matches the path only
        near the harmonics; where the phase misfit passes 90 deg (above ``fs/4`` for a
        one-sample error in ``D``) that content adapts the wrong way.  Measured: A2-d with
        the default step diverges at fs = 5 kHz (f0 = 60, 100 Hz) and 10 kHz (60-150 Hz),
        where the small-signal path's hysteresis lag puts ``D`` one sample late; the FIR
        model follows the path over the whole band (docs §10.4).
    u_g
        Generator drive amplitude, V.
    stack
        The stack model of the generator (default: the paper's stack, continuous Preisach):
        a :class:`~piezoavc.actuator.StackActuator` (Preisach or PI operator) or a
        :class:`~piezoavc.actuator.family_plant.FamilyStack` (any family's model file,
        docs §16.14).
    gain, delay
        ``G`` (error unit per V) and ``D`` (samples); default: the real gain and delay that
        match the identified path at the harmonics
        (:meth:`~piezoavc.control.path.PathModel.gain_delay`).
    n_h
        Taps of the identified path the gain and delay are read from.
    latency
        A backend's command latency, samples (added to the path model).
    lowpass, equalise
        Shape the generator output (:func:`reference_filter`); default: both on for
        ``variant="fir"``, off for the paper's A2-d.  The controller's filter compensates any
        fixed linear filter on its reference at the harmonics.  The low-pass removes the
        generator's broadband content, whose energy through the path's high-frequency gain
        would otherwise dominate the normalisation ``|r|^2`` (at fs = 10 kHz, f0 = 100 Hz the
        f0 line then does not adapt); the equaliser gives every harmonic the same rate.
    u_max
        Command range held by design (docs §10.9), V; default the plant's.
    """
    require(variant in ("fir", "delayed", "literal"), "variant", variant,
            "'fir', 'delayed' or 'literal'")
    path = with_latency(design.secondary_path(n_taps=n_h), latency)
    G, D = path.gain_delay(design.f0, design.n_harmonics)
    G = G if gain is None else float(gain)
    D = D if delay is None else int(delay)
    require(D >= 0, "delay", D, "an integer >= 0")
    h = {"fir": path.h, "delayed": np.r_[np.zeros(D), G], "literal": np.array([G])}[variant]
    eq = (variant == "fir") if equalise is None else bool(equalise)
    n_lines = int(design.n_harmonics) if eq else 1
    if stack is None:
        stack = StackActuator.paper()
    gen, amps = harmonic_generator(stack, fs=design.fs, f0=design.f0, u_g=u_g,
                                   n_harmonics=design.n_harmonics)
    n_taps = default_taps(design.f0, design.fs) if n_taps is None else n_taps
    fir = variant == "fir"
    sos = reference_filter(amps, path, f0=design.f0, fs=design.fs,
                           lowpass=fir if lowpass is None else lowpass, equalise=eq)
    # the step from the f0 line's measured share of |r|^2 (docs §10.11): the lines (and the
    # generator's broadband rest) share the normalisation
    share = reference_share(gen, h, sos, f0=design.f0, fs=design.fs, u_g=u_g)
    mu_bar, info = _step(design, path, mu, time_constant, margin, share=share)
    info["lines_sharing_the_step"] = n_lines
    info["secondary_path"] = path
    amp = float(amps[0])
    x_amp = float(design.reference_amplitude)
    require(x_amp > 0, "design.reference_amplitude", x_amp, "> 0")
    info.update({"G": G, "delay_samples": D, "variant": variant, "u_g": u_g,
                 # the stack's own harmonics at a pure-f0 drive, dB re its fundamental: about
                 # where a single-frequency controller leaves 2f0, 3f0 (docs §10.11)
                 "generator_level_db": [float(v) for v in 20 * np.log10(
                     np.maximum(np.asarray(amps, dtype=float), 1e-300) / amp)]})
    info["n_taps"] = n_taps
    info["reference_sections"] = 0 if sos is None else int(sos.shape[0])
    return FxLMS(h, FxLMSParams(n_taps=n_taps, mu=mu_bar, leak=leak, normalised=normalised,
                                u_max=command_range(design, u_max)),
                 generator=gen, generator_gain=u_g / x_amp, generator_scale=x_amp / amp,
                 generator_sos=sos, name="A2", info=info, fs=design.fs)
