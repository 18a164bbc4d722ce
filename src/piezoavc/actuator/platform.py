"""A rigid platform on N hysteretic stacks with M accelerometers (docs/platform.md, issue 22).

The multichannel loop plant: ``n_actuators = N`` stack voltages in (V), ``n_sensors = M``
vertical accelerations out (m/s^2).  Each stack is the package's stack (its own Preisach
operator and the stack law of docs §4.5, evaluated by the one per-sample stack kernel
:func:`piezoavc.actuator._kernels.stack_sample`), a free-stroke source in series with a
seat-and-stack spring; the payload is a rigid body in heave, roll and pitch (small angles).

Discretisation (docs/platform.md, "Discretisation"): the free strokes are held over each
sample (zero-order hold) and pass a reconstruction low-pass into the mechanics; the sensors
pass an anti-alias low-pass.  This linear part (payload, filters) is advanced by its exact
ZOH discretisation ``x <- A_d x + B_d delta`` (matrix exponential, once); the base motion
enters through its exact periodic steady state, added to the sensors at the sampling
instants.  The sensors read at the end of the sample the command was held over.

Layout of the compiled state (:class:`PlatformState`) and constants
(:class:`PlatformArrays`): NamedTuples of arrays, one row per stack for the stack parts.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any, NamedTuple

import numpy as np
from numba import njit

from piezoavc._numba import NO_REFCOUNT
from piezoavc.actuator import _kernels as K
from piezoavc.actuator.plant import stack_params
from piezoavc.actuator.stack import (
    PAPER_COEFFICIENTS,
    PAPER_GEOMETRY,
    PAPER_PREISACH,
    StackActuator,
    matched_kappa,
)
from piezoavc.errors import ConfigError, ParameterError, require, require_positive
from piezoavc.hysteresis import PreisachModel
from piezoavc.materials import PZT5H
from piezoavc.paper import PAPER_F0, PAPER_FS

__all__ = ["Platform", "PlatformArrays", "PlatformParams", "PlatformState", "platform_run",
           "platform_sample"]

_NORC = NO_REFCOUNT
_NOISE_CHUNK = 4096  # noise rows drawn at a time (the stream is the same however it is cut)


def _ring(n: int, radius: float, offset_deg: float) -> tuple[tuple[float, float], ...]:
    """``n`` points on a circle of ``radius`` (m), the first at 90 deg + ``offset_deg``."""
    ang = np.deg2rad(90.0 + offset_deg + 360.0 * np.arange(n) / n)
    return tuple((float(radius * math.cos(a)), float(radius * math.sin(a))) for a in ang)


def _positions(name: str, value, min_count: int) -> np.ndarray:
    try:
        p = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"{name}={value!r} is invalid: allowed a sequence of (x, y) "
                             "positions in m") from None
    require(p.ndim == 2 and p.shape[1] == 2 and p.shape[0] >= min_count, name,
            f"<shape {p.shape}>", f"shape (n, 2) with n >= {min_count}, (x, y) in m")
    require(bool(np.all(np.isfinite(p))), name, "<non-finite>", "finite positions (m)")
    return p


@dataclass(frozen=True)
class PlatformParams:
    """The platform hardware (docs/platform.md); every field in SI units, named with them.

    Parameters
    ----------
    mass_kg
        Payload mass ``m``, kg, > 0.
    inertia_xx_kg_m2, inertia_yy_kg_m2
        Payload moments of inertia about the x and y axes through the centre, kg m^2, > 0.
        ``m r^2 / 2`` (with ``r`` the stack radius) makes each stack carry ``m / 3`` alone:
        the mass matrix seen at three stacks at 120 deg is then diagonal (docs/platform.md).
    stack_radius_m
        Radius of the default stack circle, m, > 0 (stacks at 90, 210, 330 deg).
    stack_positions_m
        Stack positions ``(x_i, y_i)``, m, at least 3 not on one line; ``None``: 3 on
        ``stack_radius_m`` at 120 deg.
    sensor_positions_m
        Accelerometer positions ``(x_j, y_j)``, m, at least as many as stacks; ``None``: one
        per stack on ``sensor_radius_m`` at the stack angles plus ``sensor_offset_deg``.
    sensor_radius_m
        Radius of the default sensor circle, m, >= 0; ``None``: the stack radius.
    sensor_offset_deg
        Angle of the default sensors relative to the stacks, degrees (0: co-located; 60:
        each sensor midway between two stacks).
    seat_stiffness_n_per_m
        Seat stiffness of each stack, N/m, > 0; in series with the stack's own ``S Y(0)/H``
        (docs §13.2) it gives the spring ``k_i``.
    damping_n_s_per_m
        Damper ``c_i`` of each stack (on the relative velocity of its two ends), N s/m, >= 0.
    base_heave_m, base_roll_rad, base_pitch_rad
        Base motion amplitudes at harmonics ``1..K`` of f0 (heave in m, roll about x and
        pitch about y in rad), each a tuple of ``K`` values >= 0 (the same ``K`` for all).
    base_heave_phase_rad, base_roll_phase_rad, base_pitch_phase_rad
        Their phases, rad: ``q_b(t) = sum_k A_k sin(k w0 t + phi_k)``.
    sensor_noise_m_s2
        Standard deviation of each sensor's white noise per sample, m/s^2, >= 0 (added at
        the sampled output).
    recon_cutoff_hz, recon_order
        Butterworth reconstruction low-pass between each stack's held stroke and the
        mechanics: -3 dB corner (Hz, > 0) and order (0: none, up to 8); docs §13.3.
    aa_cutoff_hz, aa_order
        Butterworth anti-alias low-pass of each sensor (Hz, > 0; order 0: none, up to 8).
    gain_spread
        Manufacturing spread of each stack's gain (its free stroke, as a spread in d33):
        ``g_i = 1 + gain_spread * U(-1, 1)``, in ``[0, 0.5]``.
    surface_spread
        Spread of each stack's Preisach surface parameters ``p_max, e0, c`` (docs §8.2):
        each times ``1 + surface_spread * U(-1, 1)``, in ``[0, 0.5]``.
    spread_seed
        Seed of the manufacturing spread (which stacks this platform was built with).
    """

    mass_kg: float = 2.0
    inertia_xx_kg_m2: float = 2.0e-3
    inertia_yy_kg_m2: float = 2.0e-3
    stack_radius_m: float = 0.05
    stack_positions_m: tuple[tuple[float, float], ...] | None = None
    sensor_positions_m: tuple[tuple[float, float], ...] | None = None
    sensor_radius_m: float | None = None
    sensor_offset_deg: float = 0.0
    seat_stiffness_n_per_m: float = 2.0e7
    damping_n_s_per_m: float = 350.0
    base_heave_m: tuple[float, ...] = (5e-7, 1.25e-8, 3.7e-9)
    base_roll_rad: tuple[float, ...] = (4e-6, 1e-7, 3e-8)
    base_pitch_rad: tuple[float, ...] = (4e-6, 1e-7, 3e-8)
    base_heave_phase_rad: tuple[float, ...] = (0.0, 0.5, 1.0)
    base_roll_phase_rad: tuple[float, ...] = (1.0472, 2.0, 0.3)
    base_pitch_phase_rad: tuple[float, ...] = (2.0944, -1.0, 2.5)
    sensor_noise_m_s2: float = 1e-4
    recon_cutoff_hz: float = 1000.0
    recon_order: int = 4
    aa_cutoff_hz: float = 1000.0
    aa_order: int = 4
    gain_spread: float = 0.1
    surface_spread: float = 0.1
    spread_seed: int = 0

    def __post_init__(self) -> None:
        for name in ("mass_kg", "inertia_xx_kg_m2", "inertia_yy_kg_m2", "stack_radius_m",
                     "seat_stiffness_n_per_m", "recon_cutoff_hz", "aa_cutoff_hz"):
            object.__setattr__(self, name, require_positive(name, getattr(self, name)))
        for name in ("damping_n_s_per_m", "sensor_noise_m_s2"):
            v = float(getattr(self, name))
            require(math.isfinite(v) and v >= 0, name, v, "a finite number >= 0")
        for name in ("gain_spread", "surface_spread"):
            v = float(getattr(self, name))
            require(math.isfinite(v) and 0 <= v <= 0.5, name, v, "0 <= value <= 0.5")
        require(math.isfinite(float(self.sensor_offset_deg)), "sensor_offset_deg",
                self.sensor_offset_deg, "a finite angle (deg)")
        if self.sensor_radius_m is not None:
            r = float(self.sensor_radius_m)
            require(math.isfinite(r) and r >= 0, "sensor_radius_m", r, ">= 0 (m) or None")
        for name in ("recon_order", "aa_order"):
            v = getattr(self, name)
            require(isinstance(v, int) and 0 <= v <= 8, name, v, "an integer in [0, 8]")
        require(isinstance(self.spread_seed, int) and self.spread_seed >= 0, "spread_seed",
                self.spread_seed, "an integer >= 0")
        k = len(self.base_heave_m)
        require(k >= 1, "base_heave_m", self.base_heave_m, "at least one harmonic amplitude")
        for name in ("base_heave_m", "base_roll_rad", "base_pitch_rad", "base_heave_phase_rad",
                     "base_roll_phase_rad", "base_pitch_phase_rad"):
            v = np.asarray(getattr(self, name), dtype=float)
            require(v.ndim == 1 and v.size == k, name, getattr(self, name),
                    f"{k} values (one per harmonic, as many as base_heave_m)")
            require(bool(np.all(np.isfinite(v))), name, getattr(self, name), "finite values")
            if not name.endswith("phase_rad"):
                require(bool(np.all(v >= 0)), name, getattr(self, name), "amplitudes >= 0")
            object.__setattr__(self, name, tuple(float(a) for a in v))
        stacks = self.stacks_xy()
        tm = np.column_stack([np.ones(len(stacks)), stacks[:, 1], -stacks[:, 0]])
        require(np.linalg.matrix_rank(tm) == 3, "stack_positions_m", self.stack_positions_m,
                "at least 3 stacks not on one line (heave, roll and pitch held)")
        sensors = self.sensors_xy()
        require(sensors.shape[0] >= stacks.shape[0], "sensor_positions_m",
                f"<{sensors.shape[0]} sensors>", f"at least n_stacks = {stacks.shape[0]}")

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> PlatformParams:
        """The parameters of a ``[platform]`` table (TOML lists become tuples).

        Raises
        ------
        ConfigError
            An unknown key (named, with the allowed ones).
        ParameterError
            A value out of range (named, with the allowed range).
        """
        known = {f.name for f in fields(cls)}
        for key in values:
            if key not in known:
                raise ConfigError(f"platform.{key} is unknown: allowed "
                                  + ", ".join(sorted(known)))

        def tup(v):
            return tuple(tup(a) for a in v) if isinstance(v, (list, tuple)) else v

        return cls(**{k: tup(v) for k, v in values.items()})

    def stacks_xy(self) -> np.ndarray:
        """Stack positions, shape (N, 2), m."""
        if self.stack_positions_m is None:
            return np.array(_ring(3, self.stack_radius_m, 0.0))
        return _positions("stack_positions_m", self.stack_positions_m, 3)

    def sensors_xy(self) -> np.ndarray:
        """Sensor positions, shape (M, 2), m."""
        if self.sensor_positions_m is None:
            n = len(self.stack_positions_m) if self.stack_positions_m is not None else 3
            r = self.stack_radius_m if self.sensor_radius_m is None else self.sensor_radius_m
            if self.stack_positions_m is None:
                return np.array(_ring(n, r, self.sensor_offset_deg))
            st = self.stacks_xy()
            ang = np.arctan2(st[:, 1], st[:, 0]) + np.deg2rad(self.sensor_offset_deg)
            return np.column_stack([r * np.cos(ang), r * np.sin(ang)])
        return _positions("sensor_positions_m", self.sensor_positions_m, 1)


class PlatformArrays(NamedTuple):
    """Constants of the compiled platform sample (one row per stack where stacked)."""

    spf: np.ndarray  # (N, PF_SIZE) stack parameter vectors (actuator.plant.stack_params)
    nodes: np.ndarray  # (N, n) Preisach nodes, V/m
    table: np.ndarray  # (N, n, n) Everett tables
    neutral: np.ndarray  # (N, 3, k) neutral cells of the demagnetised state
    gain: np.ndarray  # (N,) manufacturing gain of each free stroke (-)
    ad: np.ndarray  # (S, S) exact ZOH state transition of [q, q', filters]
    bd: np.ndarray  # (S, N) exact ZOH input matrix (per m of free stroke)
    cy: np.ndarray  # (M, S) sensor acceleration per state
    dy: np.ndarray  # (M, N) sensor acceleration per m of free stroke (feed-through)
    base_sin: np.ndarray  # (M, K) base steady-state acceleration: coefficient of sin(k w0 t)
    base_cos: np.ndarray  # (M, K) ... of cos(k w0 t), m/s^2
    w0t: np.ndarray  # (1,) w0 T, rad per sample


class PlatformState(NamedTuple):
    """State of the compiled platform sample (copied by :meth:`Platform.copy`)."""

    x: np.ndarray  # (N, cap) Preisach extrema per stack
    s: np.ndarray  # (N, cap) prefix sums
    meta: np.ndarray  # (N, 8) Preisach state vectors
    q: np.ndarray  # (S,) [heave m, roll rad, pitch rad, their rates, filter states]
    delta: np.ndarray  # (N,) free strokes of the last sample, m
    n: np.ndarray  # (1,) samples done (float; exact below 2^53)
    work: np.ndarray  # (S,) scratch of the state update (no allocation in the kernel)


@njit(cache=True, inline="always")
def platform_room(st):
    """True if every stack's Preisach memory has room for one more sample."""
    for i in range(st.x.shape[0]):
        if not K.plant_room(st.x[i], st.meta[i]):
            return False
    return True


@njit(cache=True, **_NORC)
def platform_sample(pa, st, u, noise, out):
    """One sample: stack voltages ``u`` (N,) V, sensor noise (M,) m/s^2 -> ``out`` (M,) m/s^2.

    ``delta_i = g_i delta_free(u_i)`` (docs §4.5, one stack kernel per stack),
    ``x(n+1) = A_d x(n) + B_d delta``, ``a_j = C_j x(n+1) + D_j delta + a_base,j((n+1)T) +
    noise_j`` (docs/platform.md; ``D = 0`` with the filters).  The caller guarantees
    :func:`platform_room`.
    """
    n_st = u.shape[0]
    for i in range(n_st):
        pf = pa.spf[i]
        d, _, _ = K.stack_sample(pf, pa.nodes[i], pa.table[i], st.x[i], st.s[i], st.meta[i],
                                 pa.neutral[i], pf[K.PF_FIELD] * u[i])
        st.delta[i] = pa.gain[i] * d
    q = st.q
    qn = st.work
    n_x = q.shape[0]
    for r in range(n_x):
        acc = 0.0
        for c in range(n_x):
            acc += pa.ad[r, c] * q[c]
        for i in range(n_st):
            acc += pa.bd[r, i] * st.delta[i]
        qn[r] = acc
    for r in range(n_x):
        q[r] = qn[r]
    st.n[0] += 1.0
    t = st.n[0] * pa.w0t[0]
    n_h = pa.base_sin.shape[1]
    for j in range(out.shape[0]):
        acc = 0.0
        for c in range(n_x):
            acc += pa.cy[j, c] * q[c]
        for i in range(n_st):
            acc += pa.dy[j, i] * st.delta[i]
        for k in range(n_h):
            ph = (k + 1) * t
            acc += pa.base_sin[j, k] * math.sin(ph) + pa.base_cos[j, k] * math.cos(ph)
        out[j] = acc + noise[j]


@njit(cache=True, **_NORC)
def platform_run(pa, st, u, noise, out, start):
    """Open-loop run of the rows ``start..`` of ``u`` (n, N); returns the rows done."""
    for k in range(start, u.shape[0]):
        if not platform_room(st):
            return k
        platform_sample(pa, st, u[k], noise[k], out[k])
    return u.shape[0]


def _stack_models(p: PlatformParams, n: int) -> tuple[list[PreisachModel], np.ndarray]:
    """The stacks' Preisach models and gains with the seeded manufacturing spread."""
    rng = np.random.default_rng([p.spread_seed, 22])
    gain = 1.0 + p.gain_spread * rng.uniform(-1.0, 1.0, n)
    spread = 1.0 + p.surface_spread * rng.uniform(-1.0, 1.0, (n, 3))
    unit = PreisachModel.from_parameters(**PAPER_PREISACH, kappa=1.0, interpolation="linear",
                                         table="exact")
    kappa = matched_kappa(unit.saturation_polarization, PAPER_COEFFICIENTS.beta,
                          float(PAPER_PREISACH["e_max"]))  # the nominal stack (docs §8.4)
    models = []
    for i in range(n):
        surf = dict(PAPER_PREISACH)
        for c, name in enumerate(("p_max", "e0", "c")):
            surf[name] = float(surf[name]) * spread[i, c]
        models.append(PreisachModel.from_parameters(**surf, kappa=kappa,
                                                    interpolation="linear", table="exact"))
    return models, gain


@dataclass
class _Noise:
    """The sensor-noise stream: rows of M values drawn ``_NOISE_CHUNK`` at a time."""

    seed: int
    m: int
    std: float
    rng: np.random.Generator = field(init=False)
    buf: np.ndarray = field(init=False)
    pos: int = 0

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng([self.seed, 2201])
        self.buf = np.zeros((0, self.m))

    def take(self, n: int) -> np.ndarray:
        out = np.empty((n, self.m))
        k = 0
        while k < n:
            if self.pos >= self.buf.shape[0]:
                self.buf = self.std * self.rng.standard_normal((_NOISE_CHUNK, self.m))
                self.pos = 0
            c = min(n - k, self.buf.shape[0] - self.pos)
            out[k:k + c] = self.buf[self.pos:self.pos + c]
            self.pos += c
            k += c
        return out

    def copy(self) -> _Noise:
        new = _Noise(self.seed, self.m, self.std)
        new.rng = np.random.default_rng()
        new.rng.bit_generator.state = self.rng.bit_generator.state
        new.buf, new.pos = self.buf.copy(), self.pos
        return new


class Platform:
    """The platform as a multichannel loop plant (:class:`piezoavc.interfaces.LoopPlant`).

    Parameters
    ----------
    params
        :class:`PlatformParams` (hardware).
    fs
        Sampling rate, Hz (the operating point).
    f0
        Fundamental of the base motion, Hz; every harmonic with a non-zero amplitude must lie
        below fs/2.
    seed
        Seed of the sensor noise.
    base
        Base motion on (False: the quiet plant of an identification).

    Examples
    --------
    Chunked runs equal one-shot runs:

    >>> import numpy as np
    >>> p = Platform(PlatformParams(), fs=2500.0, f0=150.0)
    >>> u = 20 * np.sin(2 * np.pi * 150 * np.arange(300) / 2500)[:, None] * np.ones(3)
    >>> a = p.run(u)
    >>> p.reset(); b = np.concatenate([p.run(u[:101]), p.run(u[101:])])
    >>> bool(np.array_equal(a, b))
    True
    """

    identification_std = 10.0
    """Standard deviation of the white identification drive per stack, V."""
    identification_clip = 30.0
    """Clip of the identification drive, V."""

    def __init__(self, params: PlatformParams | None = None, *, fs: float = PAPER_FS,
                 f0: float = PAPER_F0, seed: int = 0, base: bool = True) -> None:
        self.params = p = params if params is not None else PlatformParams()
        require(isinstance(p, PlatformParams), "params", p, "a PlatformParams")
        self.fs = require_positive("fs", fs)
        self.f0 = require_positive("f0", f0)
        require(isinstance(seed, int) and seed >= 0, "seed", seed, "an integer >= 0")
        self.seed = int(seed)
        self.base = bool(base)
        amps = np.array([p.base_heave_m, p.base_roll_rad, p.base_pitch_rad])
        for k in range(amps.shape[1]):
            if np.any(amps[:, k] > 0):
                require((k + 1) * self.f0 < self.fs / 2, "f0", self.f0,
                        f"harmonic {k + 1} of the base motion below fs/2 = {self.fs / 2:g} Hz")
        self.stacks_xy = p.stacks_xy()
        self.sensors_xy = p.sensors_xy()
        self.n_actuators = n = self.stacks_xy.shape[0]
        self.n_sensors = m = self.sensors_xy.shape[0]
        models, gain = _stack_models(p, n)
        act = StackActuator(PAPER_GEOMETRY, PZT5H, PAPER_COEFFICIENTS)
        self.k_stack = float(PAPER_GEOMETRY.electrode_area * act.constants.axial_modulus(0.0)
                             / PAPER_GEOMETRY.height)
        self.k = 1.0 / (1.0 / self.k_stack + 1.0 / p.seat_stiffness_n_per_m)  # N/m, each
        self.u_max = 100.0
        sp = []
        for mdl in models:
            a = StackActuator(PAPER_GEOMETRY, PZT5H, PAPER_COEFFICIENTS, mdl)
            sp.append(stack_params(a, mdl, fs=self.fs))
            lo, hi = a.voltage_range
            self.u_max = min(self.u_max, abs(lo), abs(hi))
        self.models = models
        ad, bd, cy, dy = self._linear()
        bs, bc = self._base_response() if self.base else (np.zeros((m, 1)), np.zeros((m, 1)))
        self.arrays = PlatformArrays(
            np.ascontiguousarray(np.stack([s[0] for s in sp])),
            np.ascontiguousarray(np.stack([s[1] for s in sp])),
            np.ascontiguousarray(np.stack([s[2] for s in sp])),
            np.ascontiguousarray(np.stack([s[3] for s in sp])),
            np.ascontiguousarray(gain), ad, bd, cy, dy, bs, bc,
            np.array([2 * math.pi * self.f0 / self.fs]))
        cap = 4 * models[0].n + 64
        st0 = [mdl.kernel_state(cap) for mdl in models]
        self._state0 = (np.stack([s[0] for s in st0]), np.stack([s[1] for s in st0]),
                        np.stack([s[2] for s in st0]))
        self.reset()

    # ------------------------------------------------------------------ model matrices
    def matrices(self) -> dict[str, np.ndarray]:
        """The continuous model (docs/platform.md): ``M, K_q, C_q, T, G`` and ``k, c``."""
        p = self.params
        t = np.column_stack([np.ones(self.n_actuators), self.stacks_xy[:, 1],
                             -self.stacks_xy[:, 0]])
        g = np.column_stack([np.ones(self.n_sensors), self.sensors_xy[:, 1],
                             -self.sensors_xy[:, 0]])
        k = np.full(self.n_actuators, self.k)
        c = np.full(self.n_actuators, p.damping_n_s_per_m)
        return {"M": np.diag([p.mass_kg, p.inertia_xx_kg_m2, p.inertia_yy_kg_m2]),
                "Kq": t.T @ np.diag(k) @ t, "Cq": t.T @ np.diag(c) @ t, "T": t, "G": g,
                "k": k, "c": c}

    @staticmethod
    def _lowpass(order: int, cutoff_hz: float):
        """Butterworth low-pass ``(A, B, C)`` (unit DC gain, strictly proper), or None."""
        if order == 0:
            return None
        import scipy.signal  # deferred: 1.3 s of start-up for a command without a platform

        # the unit-corner prototype, scaled in time by w_c (well conditioned): H_n(s / w_c)
        a, b, c, _ = scipy.signal.zpk2ss(*scipy.signal.butter(order, 1.0, analog=True,
                                                             output="zpk"))
        wc = 2 * math.pi * cutoff_hz
        return wc * a, wc * b, c

    def continuous(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The continuous linear part ``(A, B, C, D)``: strokes (N,) m -> sensors (M,) m/s^2.

        State: ``q, q'`` (6), then the reconstruction filter of each stack, then the
        anti-alias filter of each sensor (docs/platform.md).
        """
        mm = self.matrices()
        p = self.params
        minv = np.linalg.inv(mm["M"])
        n, m = self.n_actuators, self.n_sensors
        rec = self._lowpass(p.recon_order, p.recon_cutoff_hz)
        aa = self._lowpass(p.aa_order, p.aa_cutoff_hz)
        nr = 0 if rec is None else rec[0].shape[0]
        na = 0 if aa is None else aa[0].shape[0]
        ns = 6 + n * nr + m * na
        a = np.zeros((ns, ns))
        b = np.zeros((ns, n))
        a[:3, 3:6] = np.eye(3)
        a[3:6, :3] = -minv @ mm["Kq"]
        a[3:6, 3:6] = -minv @ mm["Cq"]
        force = minv @ mm["T"].T @ np.diag(mm["k"])  # q'' per m of (filtered) stroke
        # q'' = Aq [q, q'] + Bq (strokes reaching the mechanics)
        if rec is None:
            b[3:6] = force
        else:
            ar, br, cr = rec
            for i in range(n):
                o = 6 + i * nr
                a[o:o + nr, o:o + nr] = ar
                b[o:o + nr, i] = br[:, 0]
                a[3:6, o:o + nr] = np.outer(force[:, i], cr[0])
        acc_x = mm["G"] @ a[3:6]  # sensor acceleration per state (M, ns)
        acc_u = mm["G"] @ b[3:6]  # ... per stroke (M, N)
        if aa is None:
            return a, b, acc_x, acc_u
        aa_a, aa_b, aa_c = aa
        c = np.zeros((m, ns))
        for j in range(m):
            o = 6 + n * nr + j * na
            a[o:o + na] += np.outer(aa_b[:, 0], acc_x[j])
            a[o:o + na, o:o + na] += aa_a
            b[o:o + na] += np.outer(aa_b[:, 0], acc_u[j])
            c[j, o:o + na] = aa_c[0]
        return a, b, c, np.zeros((m, n))

    def _linear(self):
        a, b, c, d = self.continuous()
        ns, n = b.shape
        aug = np.zeros((ns + n, ns + n))
        aug[:ns, :ns] = a
        aug[:ns, ns:] = b
        import scipy.linalg  # deferred with scipy.signal (start-up)

        e = scipy.linalg.expm(aug / self.fs)  # exact ZOH (Van Loan)
        return (np.ascontiguousarray(e[:ns, :ns]), np.ascontiguousarray(e[:ns, ns:]),
                np.ascontiguousarray(c), np.ascontiguousarray(d))

    def _base_response(self) -> tuple[np.ndarray, np.ndarray]:
        """Steady-state sensor accelerations of the base motion, sin / cos coefficients."""
        p = self.params
        mm = self.matrices()
        aa = self._lowpass(p.aa_order, p.aa_cutoff_hz)
        amp = np.array([p.base_heave_m, p.base_roll_rad, p.base_pitch_rad])
        ph = np.array([p.base_heave_phase_rad, p.base_roll_phase_rad, p.base_pitch_phase_rad])
        n_h = amp.shape[1]
        bs = np.zeros((self.n_sensors, n_h))
        bc = np.zeros((self.n_sensors, n_h))
        for k in range(n_h):
            w = (k + 1) * 2 * math.pi * self.f0
            qb = amp[:, k] * np.exp(1j * ph[:, k])  # q_b = Im(qb e^{jwt})
            dyn = mm["Kq"] + 1j * w * mm["Cq"] - w**2 * mm["M"]
            q = np.linalg.solve(dyn, (mm["Kq"] + 1j * w * mm["Cq"]) @ qb)
            acc = mm["G"] @ (-(w**2) * q)  # Im(acc e^{jwt}) = Re(acc) sin + Im(acc) cos
            if aa is not None:
                aa_a, aa_b, aa_c = aa
                acc = acc * (aa_c @ np.linalg.solve(1j * w * np.eye(aa_a.shape[0]) - aa_a,
                                                    aa_b))[0, 0]
            bs[:, k], bc[:, k] = acc.real, acc.imag
        return bs, bc

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Demagnetised stacks, payload in the base motion's steady state, time 0."""
        x0, s0, m0 = self._state0
        ns = self.arrays.ad.shape[0]
        self.state = PlatformState(x0.copy(), s0.copy(), m0.copy(), np.zeros(ns),
                                   np.zeros(self.n_actuators), np.zeros(1), np.zeros(ns))
        self._noise = _Noise(self.seed, self.n_sensors, self.params.sensor_noise_m_s2)

    def grow(self) -> None:
        """Double every stack's Preisach memory (called when a kernel reports no room)."""
        st = self.state
        cap = 2 * st.x.shape[1]
        x = np.zeros((st.x.shape[0], cap))
        s = np.zeros_like(x)
        x[:, : st.x.shape[1]] = st.x
        s[:, : st.s.shape[1]] = st.s
        self.state = st._replace(x=x, s=s)

    def copy(self) -> Platform:
        """An independent copy in the same state."""
        new = Platform.__new__(Platform)
        new.__dict__.update(self.__dict__)
        new.state = PlatformState(*(a.copy() for a in self.state))
        new._noise = self._noise.copy()
        return new

    def stack_actuator(self, stack: int) -> tuple[StackActuator, float]:
        """Stack ``stack`` as a bench sees it: its actuator and its stroke gain.

        The :class:`~piezoavc.actuator.StackActuator` of the paper's geometry and law with
        this stack's Preisach model (its surface spread), demagnetised, and ``g_i`` (its gain
        spread, -): the free stroke the platform drives is ``g_i`` times the actuator's
        (:func:`platform_sample`).  A stack failure (:meth:`scale_stack`) is in the gain.
        The single-stack identification programmes (``piezoavc measure synth
        --platform-stack``, ``identify stack``) measure and fit it (docs/platform.md).
        """
        require(isinstance(stack, (int, np.integer)) and not isinstance(stack, bool)
                and 0 <= stack < self.n_actuators, "stack", stack,
                f"an integer 0 ... {self.n_actuators - 1} (the platform's stacks)")
        act = StackActuator(PAPER_GEOMETRY, PZT5H, PAPER_COEFFICIENTS,
                            self.models[int(stack)].copy())
        return act, float(self.arrays.gain[int(stack)])

    def quiet(self, *, seed: int = 0) -> Platform:
        """A reset copy with the base motion off and noise seed ``seed`` (identification)."""
        return Platform(self.params, fs=self.fs, f0=self.f0, seed=seed, base=False)

    def scale_stack(self, stack: int, factor: float) -> None:
        """Scale stack ``stack``'s free stroke by ``factor`` from the next sample on.

        A stack failure mid-run (a cracked layer, a lost amplifier channel): the stack's gain
        ``g_i`` (its manufacturing gain times every factor so far) times ``factor`` in
        ``[0, 1]``; the rest of the state continues.  :meth:`reset` keeps the failure
        (the hardware stays broken); a new :class:`Platform` has the built gains.
        """
        require(isinstance(stack, int) and 0 <= stack < self.n_actuators, "stack", stack,
                f"an integer in [0, {self.n_actuators - 1}]")
        f = float(factor)
        require(math.isfinite(f) and 0.0 <= f <= 1.0, "factor", factor, "0 <= factor <= 1")
        gain = self.arrays.gain.copy()
        gain[stack] *= f
        self.arrays = self.arrays._replace(gain=gain)

    @property
    def n_samples(self) -> int:
        """Samples done since :meth:`reset`."""
        return int(self.state.n[0])

    def reference(self, n_samples: int) -> np.ndarray:
        """The shaker drive ``sin(w0 n T)`` for the next ``n_samples`` samples (-)."""
        n = self.n_samples + np.arange(int(n_samples), dtype=float)
        return np.sin(n * (2 * math.pi * self.f0 / self.fs))

    def noise(self, n_samples: int) -> np.ndarray:
        """The next ``n_samples`` rows of sensor noise, (n, M) m/s^2 (advances the stream)."""
        return self._noise.take(int(n_samples))

    # ------------------------------------------------------------------ evaluation
    def _check(self, u: np.ndarray) -> np.ndarray:
        u = np.ascontiguousarray(np.asarray(u, dtype=float))
        require(u.ndim == 2 and u.shape[1] == self.n_actuators, "u", f"<shape {u.shape}>",
                f"shape (n, {self.n_actuators}): one voltage per stack (V)")
        require(bool(np.all(np.isfinite(u))), "u", "<non-finite>", "finite voltages (V)")
        bad = np.abs(u) > self.u_max * (1 + 1e-12)
        if np.any(bad):
            r, c = np.unravel_index(int(np.argmax(bad)), u.shape)
            raise ParameterError(f"u[{r}, {c}]={u[r, c]:.6g} V is invalid: allowed |u| <= "
                                 f"{self.u_max:.6g} V (the stacks' voltage range)")
        return u

    def run(self, u) -> np.ndarray:
        """Sensor accelerations (n, M), m/s^2, for the stack voltages ``u`` (n, N), V."""
        u = self._check(u)
        noise = self._noise.take(u.shape[0])
        out = np.empty((u.shape[0], self.n_sensors))
        k = 0
        while k < u.shape[0]:
            k = platform_run(self.arrays, self.state, u, noise, out, k)
            if k < u.shape[0]:
                self.grow()
        return out

    def step(self, u) -> np.ndarray:
        """One sample: voltages (N,) V -> accelerations (M,) m/s^2 (``run(u[None])[0]``)."""
        return self.run(np.asarray(u, dtype=float).reshape(1, -1))[0]

    def __repr__(self) -> str:
        return (f"Platform(n_actuators={self.n_actuators}, n_sensors={self.n_sensors}, "
                f"fs={self.fs:g}, f0={self.f0:g}, u_max={self.u_max:g})")
