"""Frequency-domain multi-harmonic controller ``H`` (docs §10.1, paper eqs. 29-34).

The command is a sum of harmonics of the disturbance frequency with gains ``Gamma_k``,
``u(t) = sum_k Re(Gamma_k e^{j k w0 t})``, parameterised by real numbers
``theta = [a_1, b_1, ..., a_K, b_K]`` with ``u = sum_k a_k cos(k w0 t) + b_k sin(k w0 t)``
(``Gamma_k = a_k - j b_k``).  The error is described by its real harmonic vector
``eps = [e_0, a_1, b_1, ..., a_N, b_N]`` demodulated over a block of ``B`` samples holding an
integer number of periods (B = 50 = 3 periods at 150 Hz / 2.5 kHz), so the bins are exact.

Schedule (all on the running plant, so it is real-time compatible):

1. *Identification* of the real Jacobian ``J = d eps / d theta`` (the real form of the
   sensitivity matrix ``Phi`` of eqs. 31-33): for each parameter, ``theta + delta e_i`` and
   ``theta - delta e_i`` are applied for one settling block and one measurement block each
   and ``J[:, i] = (eps_+ - eps_-) / (2 delta)`` (central differences on the steady periodic
   response, docs §10.1/§10.6).  ``delta = max(rel_step |Gamma_k|, min_step)``.
2. *Iterations*: apply ``theta`` for a settling and a measurement block, then the
   Gauss-Newton step ``theta <- theta - alpha (J^T W J + reg tr/n I)^-1 J^T W eps`` with
   ``W = diag(1, 1/2, 1/2, ...)`` (the weights reproducing eq. 22).
3. After ``reidentify_every`` iterations, back to 1 around the new operating point.

Why Gauss-Newton rather than the gradient step of eq. (34): the harmonic gains of the
acceleration plant grow like ``k^2`` (|H_k|^2 spread about 1 : 67 : 178 for k = 1 : 3 : 4, spec
§10.6), so ``J^T W J`` is badly conditioned and a single step size ``mu`` that is stable for
the 3rd harmonic takes hundreds of iterations on the fundamental.  The Gauss-Newton step
rescales every direction by its own curvature; for a locally linear plant with ``alpha = 1``
it reaches the least-squares optimum in one iteration, and the re-identification keeps ``J``
valid as the hysteretic operating point moves.  ``alpha`` (the CLI's ``--mu`` for ``H``)
below 1 damps the step.  With ``N > K`` the harmonics above ``K`` are observed but cannot be
cancelled; they enter the least-squares problem so that they are not made worse.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from piezoavc.analysis.harmonics import period_samples
from piezoavc.control import _kernels as K
from piezoavc.control.base import ArrayStateMixin, NonNegativeInt, Positive, PositiveInt, register
from piezoavc.control.fxlms import command_range
from piezoavc.errors import require, require_finite, require_positive
from piezoavc.interfaces import Capabilities
from piezoavc.paper import PAPER_F0, PAPER_FS

__all__ = ["HarmonicController", "HarmonicParams", "MultiHarmonic", "folded_frequency",
           "line_count", "make_h", "make_multi_h"]

FE_RATE = 0.002
"""Largest change of the frequency correction per tracking update, relative to f0 (-)."""
FE_LAMBDA = 0.8
"""Forgetting factor of the acquisition's lag-product average (memory 5 block pairs)."""
FE_RHO = 0.05
"""Largest rotation-to-perturbation ratio accepted in an identification (docs §10.10)."""
FE_RESTARTS = 3
"""Largest number of identifications the acquisition starts again."""


def folded_frequency(k: int, f0: float, fs: float) -> float:
    """The frequency in ``[0, fs/2]`` at which harmonic ``k`` of ``f0`` appears sampled, Hz.

    A sampled sinusoid at ``k f0`` is the same sequence as one at ``|k f0 - m fs|`` for the
    nearest integer ``m`` (aliasing); the demodulation and the command of harmonic ``k`` use
    ``cos(k w0 T n)``, which is that sequence, so H drives and observes the folded line.
    """
    f = math.fmod(k * f0, fs)
    return min(f, fs - f)


def line_count(f0: float, fs: float, block: int, *, limit: int | None = None) -> int:
    """The largest ``K`` such that harmonics ``1..K`` of f0 are separable lines.

    At most ``limit`` (default: 64, or every harmonic below ``fs/2`` if there are more).

    Harmonic ``k`` appears at :func:`folded_frequency` (above ``fs/2`` the stack's harmonics
    fold back into the sampled error: at the paper's point, fs/f0 = 50/3, harmonics 1..24
    land on the 24 distinct bins of the 50-sample period besides DC and fs/2).  The lines of
    one block are separable when every folded line is at least one bin ``fs / B`` from every
    other, and from its own mirror image about DC and fs/2 (``2 f`` and ``2 (fs/2 - f)`` at
    least one bin): otherwise the Jacobian of H is singular (two equal lines; a line at DC or
    fs/2 has no sine part) or ill-conditioned.
    """
    bin_hz = fs / block
    tol = 1e-9 * bin_hz
    if limit is None:
        limit = max(64, int(math.ceil(fs / 2 / f0)))
    lines: list[float] = []
    for k in range(1, limit + 1):
        f = folded_frequency(k, f0, fs)
        if 2 * f < bin_hz - tol or 2 * (fs / 2 - f) < bin_hz - tol or any(
                abs(f - g) < bin_hz - tol for g in lines):
            return k - 1
        lines.append(f)
    return limit


@dataclass(frozen=True)
class HarmonicParams:
    """Options of controller ``H``.

    Parameters
    ----------
    n_harmonics
        ``K``: controlled harmonics 1..K.
    n_error
        ``N``: demodulated error harmonics 0..N (``N >= K``; ``N w0 < pi fs``).
    alpha
        Gauss-Newton step factor (0, 2).
    rel_step, min_step
        Finite-difference perturbation ``max(rel_step |Gamma_k|, min_step)``, (-) and V.
    reg
        Relative Tikhonov regulariser of ``J^T W J``.
    reidentify_every
        Iterations between Jacobian identifications (0: identify once).
    f0, fs
        Disturbance frequency and sampling rate, Hz; ``block`` samples must hold an integer
        number of periods.
    block
        Samples per block ``B`` (default: the shortest integer-period block, 50; with the
        continuous oscillator the shortest block of at least three periods).
    oscillator
        ``"block"`` (default): the command and demodulation use tables over one block, which
        must hold an integer number of periods (exact bins).  ``"continuous"``: a
        continuous-phase oscillator ``k w0 T n`` on the sample counter, so ``f0`` may be any
        frequency (e.g. a reference that is off the disturbance, the frequency-mismatch
        study); the bins of a block without whole periods leak by ``O(1 / (B w0 T))`` and the
        identified Jacobian carries the same leakage, so the Gauss-Newton fixed point is
        unchanged for a disturbance at ``f0``.
    u_max
        Command range ``|u| <= u_max``, V (``inf``: unconstrained): the projected
        Gauss-Newton step scales the gains so the command's peak stays within
        ``u_max - max(rel_step 4/pi u_max, min_step)``, which leaves room for the
        identification's perturbations (docs §10.9).
    track_frequency
        Estimate the disturbance's frequency error and correct the oscillator (default on;
        docs §10.10, :func:`~piezoavc.control._kernels._h_freq`): an acquisition during the
        first identification (the error phasor's rotation between blocks), a restart of the
        identification at the corrected frequency when its rotation would spoil the Jacobian,
        then a tracking loop on the rotation of the gains ``Gamma_1`` between iterations.
        Blocks that no longer hold whole periods are demodulated by least squares.
    track_span
        The correction is held within ``f0 (1 +- track_span)`` (-).
    track_gain
        Tracking-loop gain ``g`` (default ``alpha / 4``: the critically damped loop of the
        Gauss-Newton lag ``1 - alpha`` and the frequency integrator, docs §10.10).
    """

    n_harmonics: int = 3
    n_error: int = 3
    alpha: float = 1.0
    rel_step: float = 0.01
    min_step: float = 0.5
    reg: float = 1e-9
    reidentify_every: int = 10
    f0: float = PAPER_F0
    fs: float = PAPER_FS
    block: int | None = None
    oscillator: str = "block"
    u_max: float = math.inf
    track_frequency: bool = True
    track_span: float = 0.02
    track_gain: float | None = None

    def __post_init__(self) -> None:
        require(isinstance(self.n_harmonics, int) and self.n_harmonics >= 1, "n_harmonics",
                self.n_harmonics, "an integer >= 1")
        require(isinstance(self.n_error, int) and self.n_error >= self.n_harmonics, "n_error",
                self.n_error, f"an integer >= n_harmonics = {self.n_harmonics}")
        a = require_finite("alpha", self.alpha)
        require(0 < a < 2, "alpha", a, "0 < alpha < 2 (Gauss-Newton step factor)")
        require_positive("rel_step", self.rel_step)
        require_positive("min_step", self.min_step)
        require(require_finite("reg", self.reg) >= 0, "reg", self.reg, ">= 0")
        require(isinstance(self.reidentify_every, int) and self.reidentify_every >= 0,
                "reidentify_every", self.reidentify_every, "an integer >= 0")
        f0 = require_positive("f0", self.f0)
        fs = require_positive("fs", self.fs)
        require(self.oscillator in ("block", "continuous"), "oscillator", self.oscillator,
                "'block' or 'continuous'")
        u_max = self.u_max
        room = (u_max == math.inf or u_max - max(self.rel_step * 4 / math.pi * u_max,
                                                 self.min_step) > 0)
        require(isinstance(u_max, (int, float)) and u_max > 0 and room,
                "u_max", u_max, f"> 0 and above the identification's perturbation "
                f"max(rel_step 4/pi u_max, min_step = {self.min_step:g} V) (inf: unconstrained)")
        require(isinstance(self.track_frequency, bool), "track_frequency",
                self.track_frequency, "true or false")
        span = require_finite("track_span", self.track_span)
        require(0 < span <= 0.1, "track_span", span, "0 < track_span <= 0.1 (relative)")
        if self.track_gain is not None:
            g = require_finite("track_gain", self.track_gain)
            require(0 < g < 1, "track_gain", g, "0 < track_gain < 1")
        b = self.block_samples
        if b is not None:
            n_max = line_count(f0, fs, b)
            require(self.n_error <= n_max, "n_error", self.n_error,
                    f"<= {n_max}: the harmonics 1..N of f0 = {f0:g} Hz, folded into "
                    f"0..fs/2 = {fs / 2:g} Hz, must be distinct lines of a {b}-sample block")
        if self.oscillator == "continuous":
            require(b is not None and b >= 2, "block", self.block, "an integer >= 2")
        else:
            require(b is not None, "block", self.block,
                    "an integer number of samples holding an integer number of periods "
                    "(or oscillator='continuous')")

    @property
    def block_samples(self) -> int | None:
        """``B``: the block length in samples."""
        if self.oscillator == "continuous":
            if self.block is not None:
                return int(self.block) if int(self.block) == self.block else None
            return max(2, int(math.ceil(3.0 * self.fs / self.f0 - 1e-9)))
        if self.block is not None:
            b = int(self.block)
            per = b * self.f0 / self.fs
            return b if abs(per - round(per)) < 1e-9 and round(per) >= 1 else None

        return period_samples(self.f0, self.fs) or None


class HarmonicController(ArrayStateMixin):
    """Controller ``H``: Gauss-Newton on an identified harmonic Jacobian (see module doc).

    The reference ``x`` of :meth:`step` is ignored (the time base is the sample counter,
    synchronous with the disturbance as a tachometer signal would be).
    """

    _state_names = ("theta", "theta_app", "delta", "acc", "eps_p", "eps_m", "jac",
                    "last_eps", "fz", "ip", "hp")  # hp: the adapt flag and the (tapered) step

    n_actuators = 1
    """Commands per sample (the platform's :class:`MultiHarmonic`: one per stack)."""
    n_sensors = 1
    """Errors per sample."""

    def __init__(self, params: HarmonicParams = HarmonicParams(), *, name: str = "H") -> None:
        self.params = params
        self.name = name
        self.fs = float(params.fs)
        p = params
        self.B = int(p.block_samples)  # type: ignore[arg-type]
        Kh, N, B = p.n_harmonics, p.n_error, self.B
        j = np.arange(B)
        w0T = 2 * math.pi * p.f0 / p.fs
        m = np.arange(N + 1)[:, None]
        self.cosb = np.cos(m * w0T * j) * (2.0 / B)
        self.cosb[0] = 1.0 / B
        self.sinb = np.sin(m * w0T * j) * (2.0 / B)
        k = np.arange(1, Kh + 1)[:, None]
        self.ucos = np.ascontiguousarray(np.cos(k * w0T * j))
        self.usin = np.ascontiguousarray(np.sin(k * w0T * j))
        self.werr = np.tile(np.concatenate([[1.0], np.full(2 * N, 0.5)]), self.n_sensors)
        self.eb = np.zeros(self.n_sensors)  # the kernel's error and command buffers
        self.ub = np.zeros(self.n_actuators)
        self.hp = np.zeros(K.HP_SIZE)
        self.hp[:K.HP_FE] = [p.alpha, p.rel_step, p.min_step, p.reg, 1.0, w0T,
                             1.0 if p.oscillator == "continuous" else 0.0, 0.0, 0.0]
        self.hp[K.HP_UMAX] = p.u_max
        self.reset()

    def reset(self) -> None:
        """Zero gains, identification first."""
        p = self.params
        n_p = 2 * p.n_harmonics * self.n_actuators
        n_e = (2 * p.n_error + 1) * self.n_sensors
        self.theta = np.zeros(n_p)
        self.theta_app = np.zeros(n_p)
        self.delta = np.zeros(n_p)
        self.acc = np.zeros(n_e)
        self.eps_p = np.zeros((n_p, n_e))
        self.eps_m = np.zeros((n_p, n_e))
        self.jac = np.zeros((n_e, n_p))
        self.last_eps = np.zeros(n_e)
        self.fz = np.zeros(2 * max(self.n_actuators, self.n_sensors))
        self.ip = np.zeros(K.HI_SIZE + 2 * self.n_actuators, dtype=np.int64)
        self.ip[K.HI_K], self.ip[K.HI_N], self.ip[K.HI_B] = p.n_harmonics, p.n_error, self.B
        self.ip[K.HI_M] = p.reidentify_every
        self.ip[K.HI_NA], self.ip[K.HI_MS] = self.n_actuators, self.n_sensors
        self.hp[K.HP_ADAPT] = 1.0
        self._reset_frequency()
        K._h_set_deltas(self.hp, self.ip, self.theta, self.delta)
        K._h_apply(self.ip, self.theta, self.theta_app, self.delta)

    def _reset_frequency(self) -> None:
        """Nominal oscillator, estimator in acquisition (docs §10.10)."""
        p, hp = self.params, self.hp
        w0T = 2 * math.pi * p.f0 / p.fs
        hp[K.HP_W0T], hp[K.HP_PH0], hp[K.HP_N0] = w0T, 0.0, 0.0
        hp[K.HP_CONT] = 1.0 if p.oscillator == "continuous" else 0.0
        hp[K.HP_FE:K.HP_UMAX] = 0.0  # the estimator's block (HP_UMAX follows it)
        hp[K.HP_FE] = 1.0 if p.track_frequency else 0.0
        hp[K.HP_FE_W0] = w0T
        hp[K.HP_FE_PREV] = -1.0
        # alpha / (4 N): see MultiHarmonic (N = 1: the single-axis alpha / 4)
        hp[K.HP_FE_GAIN] = (p.alpha / (4 * self.n_actuators) if p.track_gain is None
                            else p.track_gain)
        hp[K.HP_FE_RATE] = FE_RATE * w0T
        hp[K.HP_FE_SPAN] = p.track_span * w0T
        hp[K.HP_FE_LAM] = FE_LAMBDA
        hp[K.HP_FE_RHO] = FE_RHO
        hp[K.HP_FE_MAXRST] = FE_RESTARTS

    @property
    def frequency_correction(self) -> float:
        """The estimator's correction of the oscillator frequency, Hz (docs §10.10)."""
        return float(self.hp[K.HP_FE_DW]) * self.fs / (2 * math.pi)

    @property
    def frequency_restarts(self) -> int:
        """Identifications the frequency acquisition started again."""
        return int(self.hp[K.HP_FE_NRST])

    @property
    def kernel_args(self) -> tuple:
        """Arguments of :func:`~piezoavc.control._kernels.h_step` (its error and command
        buffers ``eb``, ``ub`` last)."""
        return (self.hp, self.ip, self.theta, self.theta_app, self.delta, self.cosb, self.sinb,
                self.ucos, self.usin, self.acc, self.eps_p, self.eps_m, self.jac, self.werr,
                self.last_eps, self.fz, self.eb, self.ub)

    def step(self, x: float = 0.0, e_prev: float = 0.0) -> float:
        """Consume the previous error ``e_prev`` (m/s^2) and return the command (V)."""
        self.eb[0] = e_prev
        K.h_step(*self.kernel_args)
        return float(self.ub[0])

    def freeze(self) -> None:
        """Stop adapting: no more perturbations or updates; the gains are kept."""
        self.hp[K.HP_ADAPT] = 0.0
        self.ip[K.HI_PHASE] = 1
        self.theta_app[:] = self.theta

    def set_step_scale(self, scale: float) -> None:
        """Scale the Gauss-Newton factor to ``scale * alpha`` (the runner's taper)."""
        self.hp[K.HP_ALPHA] = self.params.alpha * float(scale)

    def unfreeze(self) -> None:
        """Resume adapting (with a fresh identification)."""
        self.hp[K.HP_ADAPT] = 1.0
        self.ip[K.HI_PHASE] = 0
        self.ip[K.HI_SUB] = 0
        # the schedule runs in pairs of a settling and a measurement block; the next block
        # end belongs to the pair in progress (at a pair boundary: the one just ended) and is
        # discarded (h_step), except at the very start, before any block
        self.ip[K.HI_DISCARD] = int(self.ip[K.HI_COUNT] != 0)
        K._h_set_deltas(self.hp, self.ip, self.theta, self.delta)
        K._h_apply(self.ip, self.theta, self.theta_app, self.delta)

    @property
    def gains(self) -> np.ndarray:
        """Complex gains ``Gamma_k = a_k - j b_k`` (V), shape (K,) (:class:`MultiHarmonic`:
        (N, K), a row per actuator)."""
        g = self.theta[0::2] - 1j * self.theta[1::2]
        return g if self.n_actuators == 1 else g.reshape(self.n_actuators, -1)

    @property
    def jacobian(self) -> np.ndarray:
        """The last identified real Jacobian ``d eps / d theta``, (2N+1, 2K)."""
        return self.jac.copy()

    def phi_magnitude(self) -> np.ndarray:
        """``|Phi|[k, n]``: magnitude of the sensitivity of error harmonic n to Gamma_k.

        From the real Jacobian: the RMS of the 2x2 block (or 1x2 for n = 0), (K, N+1),
        (m/s^2)/V (:class:`MultiHarmonic`: (M, N_act, K, N+1), sensor by actuator).
        """
        p = self.params
        n_e = 2 * p.n_error + 1
        out = np.zeros((self.n_sensors, self.n_actuators, p.n_harmonics, p.n_error + 1))
        for j in range(self.n_sensors):
            for i in range(self.n_actuators):
                for k in range(p.n_harmonics):
                    c0 = 2 * (i * p.n_harmonics + k)
                    cols = self.jac[n_e * j: n_e * (j + 1), c0: c0 + 2]
                    out[j, i, k, 0] = float(np.sqrt(np.mean(cols[0] ** 2)))
                    for n in range(1, p.n_error + 1):
                        blk = cols[2 * n - 1: 2 * n + 1]
                        out[j, i, k, n] = float(np.sqrt(np.sum(blk**2) / 2.0))
        return out[0, 0] if self.n_sensors == self.n_actuators == 1 else out

    @property
    def live_weights(self) -> np.ndarray:
        """The gain vector ``theta`` itself (the runner averages it before freezing)."""
        return self.theta

    @property
    def average_samples(self) -> int:
        """Samples over which the runner averages ``theta`` before freezing: 10 blocks.

        Five Gauss-Newton iterates at most: each uses one block of the error, whose noise
        (sensor noise on the rig, the plant's broadband content) the average reduces.
        """
        return 10 * self.B

    @property
    def identification_time(self) -> float:
        """Time of one Jacobian identification and the first update, s.

        Each of the ``2 K N`` parameters (``N`` actuators) is perturbed both ways for a
        settling and a measurement block (``8 K N`` blocks), then an iteration takes two
        blocks.
        """
        return (8 * self.params.n_harmonics * self.n_actuators + 2) * self.B / self.fs

    @property
    def n_identifications(self) -> int:
        """Number of completed Jacobian identifications."""
        return int(self.ip[K.HI_NJAC])

    @property
    def n_updates(self) -> int:
        """Number of Gauss-Newton updates."""
        return int(self.ip[K.HI_NUPD])

    @property
    def u_max(self) -> float:
        """The command range ``|u| <= u_max`` the controller holds, V (inf: none)."""
        return float(self.hp[K.HP_UMAX])

    @property
    def n_saturated(self) -> int:
        """Samples since :meth:`reset` with range-limited gains or a clipped command (of any
        actuator)."""
        return int(self.ip[K.HI_NSAT])

    @property
    def n_saturated_each(self) -> np.ndarray:
        """:attr:`n_saturated` per actuator, (N,)."""
        n = self.n_actuators
        return self.ip[K.HI_SIZE + n: K.HI_SIZE + 2 * n].copy()

    def __repr__(self) -> str:
        p = self.params
        return (f"HarmonicController(K={p.n_harmonics}, N={p.n_error}, alpha={p.alpha:g}, "
                f"block={self.B})")


class MultiHarmonic(HarmonicController):
    """Controller H for ``N`` actuators and ``M`` sensors (docs/platform.md, "Multichannel H").

    The single-axis H's schedule and kernel (:func:`~piezoavc.control._kernels.h_step`) on the
    gains of every actuator, ``theta[2 K i + 2 k + (0, 1)] = (a, b)`` of actuator ``i`` at
    harmonic ``k + 1``, and the lines of every sensor: the identification perturbs each of
    the ``2 K N`` gains both ways and measures the block Jacobian ``d eps / d theta``
    (``(2 N_e + 1) M x 2 K N``, the real form of the block ``Phi`` over sensors x harmonics
    and actuators x harmonics), the Gauss-Newton step and its safeguards (re-identification,
    the projected step of the command range, the frequency estimator, the discarded block
    after a restart) are the single-axis ones.  At ``N = M = 1`` it is the single-axis H bit
    for bit.  :meth:`step` takes the errors (M,) m/s^2 and returns the commands (N,) V.

    One difference of default: the frequency tracking's gain is ``alpha / (4 N)`` instead of
    ``alpha / 4`` (``params.track_gain`` overrides it).  An identification takes ``8 K N``
    blocks, during which a residual frequency error turns the disturbance by ``N`` times the
    single-axis angle; the gains catch that turn up in the first iterations after it, which
    the tracking reads as a frequency error ``N`` times too large.  Measured on the default
    platform at f0 = 173 Hz, fs = 2.5 kHz (continuous oscillator, reference 0.3 % off):
    with ``alpha / 4`` the correction oscillates away from the true -0.519 Hz and H stops
    (divergence) after 10 s; with ``alpha / 12`` it settles on -0.518 Hz and f0 stays
    36-42 dB down on every sensor for references 0.1 %, -0.3 % and 1 % off.
    """

    def __init__(self, params: HarmonicParams = HarmonicParams(), *, n_actuators: int,
                 n_sensors: int, name: str = "H") -> None:
        for field, v in (("n_actuators", n_actuators), ("n_sensors", n_sensors)):
            require(isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= 1,
                    field, v, "an integer >= 1")
        self.n_actuators, self.n_sensors = int(n_actuators), int(n_sensors)
        super().__init__(params, name=name)

    def step(self, x: float = 0.0, e_prev=0.0) -> np.ndarray:  # type: ignore[override]
        """Consume the previous errors ``e_prev`` (M,) m/s^2; return the commands (N,) V."""
        self.eb[:] = e_prev
        K.h_step(*self.kernel_args)
        return self.ub.copy()

    def __repr__(self) -> str:
        p = self.params
        return (f"MultiHarmonic({self.n_actuators} x {self.n_sensors}, K={p.n_harmonics}, "
                f"N={p.n_error}, alpha={p.alpha:g}, block={self.B})")


def near_whole_block(minimum: int, f0: float, fs: float) -> int:
    """The block length in ``[minimum, 2 minimum]`` samples closest to whole periods of f0.

    With the continuous oscillator a block of ``B`` samples need not hold whole periods, but
    the leakage between the demodulated lines then depends on the oscillator's phase at the
    block start, which turns from block to block, so the Jacobian and the Gauss-Newton steps
    see a varying error.  Measured at f0 = 173 Hz, fs = 2.5 kHz on the converged plant: with
    50-sample blocks (3.46 periods) H diverges for every step factor and number of
    harmonics; the nearest whole-period block (58 samples, 4.01 periods) converges.
    """
    best, best_err = minimum, math.inf
    for b in range(int(minimum), 2 * int(minimum) + 1):
        per = b * f0 / fs
        err = abs(per - round(per)) if round(per) >= 1 else math.inf
        if err < best_err - 1e-12:
            best, best_err = b, err
        if err < 1e-9:
            break
    return best


@register("H", capabilities=Capabilities(reference=False, harmonics=True))
def make_h(design, *, mu: Positive | None = None, n_controlled: PositiveInt | None = None,
           n_error: PositiveInt | None = None, rel_step: Positive = 0.01,
           min_step: Positive = 0.5, reg: Positive = 1e-9,
           reidentify_every: NonNegativeInt = 10, block_time: Positive = 0.02,
           oscillator: Literal["continuous", "block"] = "continuous",
           u_max: Positive | None = None,
           track_frequency: bool = True) -> HarmonicController:
    """Controller ``H`` for the design's operating point.

    Parameters
    ----------
    design
        :class:`~piezoavc.control.base.Design` (``f0``, ``fs``, ``n_harmonics``).
    mu
        Gauss-Newton step factor ``alpha`` (default 0.25).  The first Jacobian is identified
        at zero command on the demagnetised stack, where the converged continuous Preisach
        operator has its small-signal (Rayleigh) gain; the full step ``alpha = 1`` from it
        overshoots past the 100 V range on the paper plant (measured: diverges at 0.6 s).
        Each step also uses one block of the error, whose broadband content (the second
        difference of the stack's displacement, growing like ``fs^2``) enters the demodulated
        lines as noise: ``alpha = 0.5`` diverges at fs = 10 kHz, f0 = 60 Hz, ``0.25``
        converges everywhere in the operating envelope (f0..3f0 below -160 dB).
    n_controlled
        ``K``, controlled harmonics (default: every harmonic below ``fs / 2`` up to the 8th,
        and at least the scenario's ``n_harmonics``).  The stack's nonlinearity turns the
        command's lines into every other harmonic (and, above ``fs / 2``, into aliased
        lines); lines H does not drive are not held down.  Measured on the paper plant, 20 s:
        with K = 3 the 5f0 line rises from below -250 dB to -12 dB re the off f0 and the
        total error RMS is 0.162 m/s^2 (the default A2: 0.073); K = 5 gives 0.083, K = 8
        0.042 m/s^2, with f0..3f0 below -240 dB.  ``K`` may go beyond ``fs / 2``: harmonic
        ``k`` is then its folded line (:func:`folded_frequency`), up to :func:`line_count` separable
        lines; what remains of the error at K = 8 are harmonics 9..16 folded back (to 1150,
        1000 ... 100 Hz), and K = 16 / 24 give 0.011 / 0.008 m/s^2 at the paper's point
        (f0..3f0 still below -150 / -110 dB; bench/bench_h_lines.py).  The default stops at
        the 8th because one Jacobian identification takes ``8 K`` blocks.
    n_error
        ``N >= K``, observed harmonics (default ``K``).  Observing more lines than are driven
        makes the Gauss-Newton fixed point a compromise over lines whose response to the
        gains is strongly nonlinear; on the paper plant ``N = K + 2`` leaves f0 at -27 dB
        instead of below -200 dB and does not lower the total error.
    rel_step, min_step, reg, reidentify_every
        See :class:`HarmonicParams`.
    block_time
        Block length, s (at least three periods of ``f0`` are used: with the continuous
        oscillator a block of two periods leaks enough between the lines that H diverges at
        f0 = 60 Hz, fs = 1 kHz).
    oscillator
        ``"continuous"`` (default; any ``fs / f0``; evaluated from tables over one block when
        the block holds whole periods) or ``"block"`` (the shortest whole-period tables).
    u_max
        Command range held by the projected Gauss-Newton step (docs §10.9), V; default the
        plant's (``design.u_max``), a given one may only narrow it.
    track_frequency
        The frequency-error estimator (default on; docs §10.10, :class:`HarmonicParams`).
    """
    f0, fs = design.f0, design.fs
    block = _block(f0, fs, block_time)
    n_below = max(1, int(math.ceil(fs / 2 / f0)) - 1)  # harmonics below fs/2
    n_max = max(1, line_count(f0, fs, block))  # separable lines, folded ones included
    k = int(min(n_below, n_max, max(design.n_harmonics, 8)) if n_controlled is None
            else n_controlled)
    require(1 <= k <= n_max, "n_controlled", k, f"1 ... {n_max} (harmonics of f0 = {f0:g} Hz "
            f"that are separable lines at fs = {fs:g} Hz, folded ones included)")
    n = k if n_error is None else int(n_error)
    block, oscillator = _oscillator(block, oscillator, f0, fs)
    return HarmonicController(HarmonicParams(
        n_harmonics=k, n_error=n, alpha=0.25 if mu is None else mu, rel_step=rel_step,
        min_step=min_step, reg=reg, reidentify_every=reidentify_every, f0=f0, fs=fs,
        block=block, oscillator=oscillator, u_max=command_range(design, u_max),
        track_frequency=bool(track_frequency)))


def _block(f0: float, fs: float, block_time: float) -> int:
    """H's block: at least ``block_time`` and three periods, near whole periods, samples."""
    return near_whole_block(max(int(round(require_positive("block_time", block_time) * fs)),
                                int(math.ceil(3.0 * fs / f0))), f0, fs)


def _oscillator(block: int, oscillator: str, f0: float, fs: float) -> tuple[int | None, str]:
    """``(block, oscillator)`` of :class:`HarmonicParams` for a block of ``block`` samples."""
    if oscillator == "block":
        return None, "block"
    if abs(block * f0 / fs - round(block * f0 / fs)) < 1e-9:
        # whole periods: the continuous oscillator's phases repeat every block, so its cos/sin
        # are read from tables over one block (equal to rounding, tested; twice as fast)
        return block, "block"
    return block, oscillator


def make_multi_h(n_actuators: int, n_sensors: int, *, f0: float, fs: float,
                 n_harmonics: int = 3, alpha: float = 0.5, block_time: float = 0.02,
                 u_max: float = math.inf, min_step: float = 0.5, reidentify_every: int = 10,
                 track_frequency: bool = True) -> MultiHarmonic:
    """The multichannel H for ``n_actuators`` x ``n_sensors`` at ``f0``, ``fs`` (Hz).

    Harmonics 1..``n_harmonics`` driven and observed, Gauss-Newton factor ``alpha``, blocks
    of at least ``block_time`` s and three periods (the single-axis rule, :func:`make_h`),
    the command range ``u_max`` V per actuator held by the projected step (docs §10.9), the
    identification's smallest perturbation ``min_step`` V (:class:`HarmonicParams`).  One
    identification takes ``8 K N`` blocks (:attr:`~HarmonicController.identification_time`).
    """
    block, oscillator = _oscillator(_block(f0, fs, block_time), "continuous", f0, fs)
    return MultiHarmonic(HarmonicParams(
        n_harmonics=n_harmonics, n_error=n_harmonics, alpha=alpha, f0=f0, fs=fs, block=block,
        oscillator=oscillator, u_max=u_max, min_step=min_step,
        reidentify_every=reidentify_every, track_frequency=bool(track_frequency)),
        n_actuators=n_actuators, n_sensors=n_sensors)
