"""Multichannel identification and control for N actuators and M sensors (docs/platform.md).

:func:`identify_multipath`
    The M x N secondary path as least-squares FIR filters from uncorrelated white noise on
    all actuators at once, with a quality per (sensor, actuator) pair.
:class:`MultiFxLMS`
    The multiple-error filtered-x LMS (A1 for a platform; Elliott, Stothers and Nelson
    1987): ``w_i <- (1 - mu_i gamma) w_i - mu_i sum_j e_j(n) r_ji(n)`` with
    ``r_ji = H_hat_ji * x``.  :func:`make_multichannel` builds it with the full path model,
    :func:`make_decentralised` as N single-axis loops (stack i with its nearest sensor and
    its own path only: the same update with the path model masked to those pairs).
:func:`make_a2`, :func:`make_inv`
    The multiple-error FxLMS behind a per-stack front-end (:class:`StackBank`): A2 filters
    the output of a harmonic generator per stack (that stack's own model driven by the
    reference sine, docs §10.4); INV puts each stack's Preisach inverse between the filters
    and the stack and adapts on the path identified through the inverses (docs §10.7).
:func:`run_closed_loop`
    Controller and plant in one compiled loop, with divergence detected and reported (the
    flag and the sample; the commands are zero from there on) instead of NaN; the FIR
    controllers above or the multichannel H
    (:class:`~piezoavc.control.harmonic.MultiHarmonic`, the single-axis H's kernel with
    channel counts).

Conventions as the single-axis controllers (:mod:`piezoavc.control.base`): ``step(x,
e_prev)`` adapts with the errors the previous command produced and the filtered references of
that sample, then takes the new reference sample ``x`` and returns the N commands (V).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal, NamedTuple

import numpy as np
from numba import njit

from piezoavc._numba import NO_REFCOUNT
from piezoavc.actuator import _kernels as AK
from piezoavc.actuator import platform as PK
from piezoavc.actuator.plant import stack_params
from piezoavc.analysis.harmonics import harmonic_amplitudes, period_samples, whole_periods
from piezoavc.control import _kernels as CK
from piezoavc.control.fxlms import reference_filter
from piezoavc.control.harmonic import MultiHarmonic
from piezoavc.control.path import PathModel, normalised_step
from piezoavc.errors import ParameterError, require, require_positive
from piezoavc.paper import PAPER_FS

__all__ = ["Linearised", "LoopMonitor", "LoopResult", "MultiFxLMS", "MultiPath", "StackBank",
           "decentralised_pairs", "harmonic_bank", "identify_multipath", "inverse_bank",
           "make_a2", "make_decentralised", "make_inv", "make_multichannel", "normalised_mu",
           "refine_at_harmonics", "run_closed_loop", "stable_mu_bar"]

_NORC = NO_REFCOUNT


# ----------------------------------------------------------------------- identification
@dataclass(frozen=True, eq=False)
class MultiPath:
    """An identified M x N secondary path (FIR per pair).

    Attributes
    ----------
    h
        Taps, shape (M, N, n_taps), error unit per command unit ((m/s^2)/V).
    fs
        Sampling rate, Hz.
    quality_db
        Per pair (M, N): residual of sensor j re the part of it pair (j, i) explains, dB
        (docs/platform.md, "Multichannel identification"); lower is better.
    residual_db
        Per sensor (M,): residual re the sensor's power, dB.
    measured
        After :func:`refine_at_harmonics`: ``{frequency Hz: (M, N) complex response}`` the
        FIR was corrected to; else empty.
    """

    h: np.ndarray
    fs: float
    quality_db: np.ndarray
    residual_db: np.ndarray
    measured: dict = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int]:
        """``(n_sensors, n_actuators)``."""
        return int(self.h.shape[0]), int(self.h.shape[1])

    def to_dict(self) -> dict:
        """JSON-ready fields (``kind = "multipath"``; complex responses as re/im lists)."""
        return {"kind": "multipath", "fs": float(self.fs), "h": self.h.tolist(),
                "quality_db": self.quality_db.tolist(),
                "residual_db": self.residual_db.tolist(),
                "measured": {repr(float(f)): {"re": np.real(v).tolist(),
                                              "im": np.imag(v).tolist()}
                             for f, v in self.measured.items()}}

    @classmethod
    def from_dict(cls, d: dict) -> MultiPath:
        """The path of :meth:`to_dict`'s fields; ``ValueError`` naming what is wrong."""
        if d.get("kind") != "multipath":
            raise ValueError(f"its kind is {d.get('kind')!r}, not 'multipath'")
        h = np.asarray(d["h"], float)
        if h.ndim != 3 or not np.all(np.isfinite(h)):
            raise ValueError(f"h has shape {h.shape}, not (M, N, taps) of finite numbers")
        measured = {float(f): np.asarray(v["re"], float) + 1j * np.asarray(v["im"], float)
                    for f, v in d.get("measured", {}).items()}
        return cls(np.ascontiguousarray(h), float(d["fs"]), np.asarray(d["quality_db"], float),
                   np.asarray(d["residual_db"], float), measured)

    def response(self, f) -> np.ndarray:
        """Frequency response at ``f`` (Hz), shape (len(f), M, N), complex."""
        f = np.atleast_1d(np.asarray(f, dtype=float))
        z = np.exp(-2j * np.pi * np.outer(f, np.arange(self.h.shape[2])) / self.fs)
        return np.einsum("fl,mnl->fmn", z, self.h)


def identify_multipath(plant, *, n_taps: int = 64, n_samples: int = 20000,
                       std: float | None = None, clip: float | None = None,
                       seed: int = 0) -> MultiPath:
    """Least-squares FIR matrix of ``plant``'s M x N secondary path (docs/platform.md).

    Drives ``plant.quiet(seed=seed)`` with independent clipped white Gaussian noise on every
    actuator (``std``, ``clip`` in command units; default the plant's ``identification_std``
    and ``identification_clip``) and solves, for all sensors at once,
    ``e_j(n) = sum_i sum_l h_ji(l) u_i(n - l)`` by ``numpy.linalg.lstsq``.

    Parameters
    ----------
    plant
        A multichannel loop plant (``n_actuators``, ``n_sensors``, ``quiet``, ``run``).
    n_taps
        FIR length per pair, >= 1.
    n_samples
        Excitation length, > n_actuators * n_taps.
    std, clip
        Drive level and clip, V.
    seed
        Seed of the drive and of the quiet plant's noise.
    """
    require(isinstance(n_taps, int) and n_taps >= 1, "n_taps", n_taps, "an integer >= 1")
    n_act, n_sen = int(plant.n_actuators), int(plant.n_sensors)
    require(isinstance(n_samples, int) and n_samples > 2 * n_act * n_taps, "n_samples",
            n_samples, f"an integer > 2 n_actuators n_taps = {2 * n_act * n_taps}")
    std = require_positive("std", plant.identification_std if std is None else std)
    clip = require_positive("clip", plant.identification_clip if clip is None else clip)
    rng = np.random.default_rng([int(seed), 2202])
    u = np.clip(rng.normal(0.0, std, (n_samples, n_act)), -clip, clip)
    y = plant.quiet(seed=int(seed)).run(u)
    phi = np.zeros((n_samples, n_act * n_taps))
    for i in range(n_act):
        for lag in range(n_taps):
            phi[lag:, i * n_taps + lag] = u[: n_samples - lag, i]
    coef, *_ = np.linalg.lstsq(phi, y, rcond=None)
    h = np.ascontiguousarray(coef.T.reshape(n_sen, n_act, n_taps))
    fit = phi @ coef
    res = y - fit
    q = np.zeros((n_sen, n_act))
    for i in range(n_act):
        part = phi[:, i * n_taps:(i + 1) * n_taps] @ coef[i * n_taps:(i + 1) * n_taps]
        q[:, i] = 10 * np.log10(np.sum(res**2, axis=0) / np.maximum(np.sum(part**2, axis=0),
                                                                       1e-300))
    resid = 10 * np.log10(np.sum(res**2, axis=0) / np.maximum(np.sum(y**2, axis=0), 1e-300))
    return MultiPath(h, float(plant.fs), q, resid)


def refine_at_harmonics(path: MultiPath, plant, f0: float, *, harmonics=(1,),
                        amplitude: float = 20.0, seconds: float = 0.4,
                        seed: int = 0) -> MultiPath:
    """Correct the FIR matrix to sine responses measured at the harmonics of ``f0``.

    The least-squares FIR from white noise is biased where the path is small next to its
    peak (an acceleration path at f0 far below the payload's modes, with the stacks'
    white-noise gain, not their gain at the control amplitude; docs §13.6).  For each stack
    ``i`` alone, on the quiet plant, a sine of ``amplitude`` V at each harmonic ``k f0`` runs
    for about ``seconds`` (the second half measured, whole periods); the complex response
    ``H_ji(k f0)`` at every sensor is read on the exact bin.  Each ``h_ji`` then gets the
    minimum-norm correction ``dh`` with ``sum_l dh(l) e^{-j w_k l} = H_ji - H_hat_ji`` at
    every harmonic (``dh = A^T (A A^T)^-1 b``, two real rows per harmonic).
    """
    require_positive("amplitude", amplitude)
    require_positive("seconds", seconds)
    n_s, n_a = path.shape
    fs = path.fs
    n_taps = path.h.shape[2]
    ks = [int(k) for k in harmonics]
    rows = []
    for k in ks:
        w = 2 * math.pi * k * f0 / fs
        rows += [np.cos(w * np.arange(n_taps)), -np.sin(w * np.arange(n_taps))]
    a = np.array(rows)
    measured = {}
    h = path.h.copy()
    for k in ks:
        measured[k * f0] = np.zeros((n_s, n_a), dtype=complex)
    for i in range(n_a):
        for k in ks:
            f = k * f0
            block = period_samples(f, fs)
            require(block > 0, "f0", f0, f"harmonics with whole periods in at most 100000 "
                    f"samples at fs = {fs:g} Hz")
            n_meas = block * max(1, int(math.ceil(0.5 * seconds * fs / block)))
            n = 2 * n_meas
            t = np.arange(n)
            u = np.zeros((n, n_a))
            u[:, i] = amplitude * np.sin(2 * math.pi * f * t / fs)
            y = plant.quiet(seed=seed).run(u)[n_meas:]
            c = np.exp(-2j * math.pi * f * t[n_meas:] / fs)
            # sin input: u = Im(A e^{jwt}); the phasor ratio is the response
            measured[f][:, i] = (y.T @ c) / (u[n_meas:, i] @ c)
    for j in range(n_s):
        for i in range(n_a):
            b = []
            for k in ks:
                f = k * f0
                z = np.exp(-2j * math.pi * f * np.arange(n_taps) / fs)
                d = measured[f][j, i] - h[j, i] @ z
                b += [d.real, d.imag]
            h[j, i] += a.T @ np.linalg.solve(a @ a.T, np.array(b))
    return replace(path, h=np.ascontiguousarray(h), measured=measured)


# ----------------------------------------------------------------------- the controller
class MFXConsts(NamedTuple):
    """Constants of :func:`mfx_step`."""

    h: np.ndarray  # (M, N, n_h) path model used to filter the reference
    mu: np.ndarray  # (N,) step size per actuator
    leak: np.ndarray  # (1,) leakage gamma
    adapt: np.ndarray  # (1,) 1.0 adapting, 0.0 frozen
    active: np.ndarray  # (M, N) 1.0 where the model has a path (the others are skipped)
    v_max: np.ndarray  # (N,) range of each filter's output (inf: none), docs §10.9


class MFXState(NamedTuple):
    """State of :func:`mfx_step`: histories in double-length ring buffers.

    The newest sample sits at ``pos``, the window ``buf[pos:pos + n]`` is ``x(n), x(n-1),
    ...`` (each value is written at ``pos`` and ``pos + n``), so no history is shifted.
    """

    w: np.ndarray  # (N, n_w) control filters, V per reference unit
    xbuf: np.ndarray  # (N, 2 n_x) reference history of each actuator, n_x = max(n_w, n_h)
    r: np.ndarray  # (M, N, 2 n_w) filtered-reference histories r_ji(n), r_ji(n-1), ...
    pos: np.ndarray  # (3,) int64: positions of the newest x and r, samples taken in
    grad: np.ndarray  # (n_w,) scratch of the update
    n_sat: np.ndarray  # (N,) samples whose output the range constrained, per actuator


@njit(cache=True, **_NORC)
def mfx_step(c, s, x, e_prev, u):
    """One sample of the multiple-error FxLMS: adapt with ``e_prev`` (M,), write ``u`` (N,).

    The references ``x`` (N,) enter the histories (actuator ``i`` filters ``x_i``: A1 gives
    every actuator the same sample, A2 each stack its own generator's) and ``r_ji(n) =
    sum_l h_ji(l) x_i(n - l)`` enters the filtered histories; ``w_i <- (1 - mu_i gamma) w_i -
    sum_j (mu_i e_prev_j) r_ji`` with the filtered-reference vectors of the previous sample,
    and ``u_i = w_i . x_vec_i(n)`` with the new weights.  As the single-axis FxLMS
    (:func:`piezoavc.control._kernels.fx_step`, docs §10.3) the update waits until the
    filtered-reference windows are full (``n_h + n_w - 1`` samples taken in), and the new
    weights and the command come from one pass of the single-axis kernels' vectorised
    update-and-dot: with N = M = 1 and a fixed step this is the single-axis A1, bit for bit.

    Output range (the single-axis output-constrained FxLMS, docs §10.9), per actuator: when
    ``|u_i| > v_max_i`` the output is clipped to ``sign(u_i) v_max_i`` and, while adapting,
    ``w_i <- w_i - (u_i - sign(u_i) v_max_i) x_vec_i / |x_vec_i|^2`` (the projection onto the
    half-space ``|w_i . x_vec_i| <= v_max_i``); ``n_sat[i]`` counts those samples.  Within
    the range nothing changes, bit for bit.
    """
    n_s, n_a = c.h.shape[0], c.h.shape[1]
    n_h = c.h.shape[2]
    n_w = s.w.shape[1]
    n_x = s.xbuf.shape[1] // 2
    adapt = c.adapt[0] != 0.0 and s.pos[2] >= n_h + n_w - 1
    pr = s.pos[1]
    px = s.pos[0] - 1
    if px < 0:
        px = n_x - 1
    s.pos[0] = px
    for i in range(n_a):
        s.xbuf[i, px] = x[i]
        s.xbuf[i, px + n_x] = x[i]
    pn = pr - 1
    if pn < 0:
        pn = n_w - 1
    s.pos[1] = pn
    s.pos[2] += 1
    grad = s.grad
    for i in range(n_a):
        g = c.mu[i]
        if adapt:  # sum_j (mu_i e_j) r_ji over the previous window, before r(n) enters
            for lag in range(n_w):
                grad[lag] = 0.0
            for j in range(n_s):
                if c.active[j, i] == 0.0:
                    continue
                ge = g * e_prev[j]
                rv = s.r[j, i, pr:pr + n_w]
                for lag in range(n_w):
                    grad[lag] += ge * rv[lag]
        for j in range(n_s):
            if c.active[j, i] == 0.0:
                continue
            acc = CK._dot(c.h[j, i], 0, s.xbuf[i], px, n_h)
            s.r[j, i, pn] = acc
            s.r[j, i, pn + n_w] = acc
        if adapt:
            ui = CK._update_dot(s.w[i], 1.0 - g * c.leak[0], 1.0, grad, 0, s.xbuf[i], px,
                                n_w)
        else:
            ui = CK._dot(s.w[i], 0, s.xbuf[i], px, n_w)
        if abs(ui) > c.v_max[i]:  # False for NaN: the loop's monitor names it
            ui = CK.hold_range(s.w[i], s.xbuf[i], px, n_w, ui, c.v_max[i], adapt)
            s.n_sat[i] += 1.0
        u[i] = ui


def decentralised_pairs(stacks_xy: np.ndarray, sensors_xy: np.ndarray) -> np.ndarray:
    """For each stack the index of its nearest sensor, shape (N,)."""
    d = np.linalg.norm(np.asarray(stacks_xy)[:, None, :] - np.asarray(sensors_xy)[None], axis=2)
    return np.argmin(d, axis=1)


def _filtered_power(h: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Mean square of ``h_ji * x_i`` per pair (M, N), after the filter's start-up.

    ``x`` is one reference (n,) for every actuator or one per actuator (n, N).
    """
    n_h = h.shape[2]
    x = np.asarray(x, dtype=float)
    xs = np.broadcast_to(x[:, None] if x.ndim == 1 else x, (x.shape[0], h.shape[1]))
    out = np.zeros(h.shape[:2])
    for j in range(h.shape[0]):
        for i in range(h.shape[1]):
            r = np.convolve(xs[:, i], h[j, i])[n_h - 1: xs.shape[0]]
            out[j, i] = np.mean(r**2) if r.size else 0.0
    return out


def stable_mu_bar(path: MultiPath, f0: float, *, time_constant: float = 0.1,
                  pairs: np.ndarray | None = None) -> np.ndarray:
    """Normalised steps (N,) by the single-axis rule of docs §10.3 on each stack's path.

    For stack ``i`` the pair it is normalised on (``pairs[i]``; default the sensor where its
    path is largest at ``f0``) is taken as a single-axis path and
    :func:`piezoavc.control.path.normalised_step` gives the step for ``time_constant``
    (s), capped by the per-sample bound and the equivalent-loop limit (docs §10.3.2): the
    path's resonances far above f0 (the payload's modes) bound the step, not the time
    constant.
    """
    n_s, n_a = path.shape
    if pairs is None:
        pairs = np.argmax(np.abs(path.response(f0)[0]), axis=0)
    out = np.zeros(n_a)
    for i in range(n_a):
        model = PathModel.from_fir(path.h[int(pairs[i]), i], path.fs)
        out[i] = normalised_step(model, f0, fs=path.fs, time_constant=time_constant)[0]
    return out


def normalised_mu(h: np.ndarray, x: np.ndarray, *, n_taps: int, mu_bar,
                  pairs: np.ndarray | None = None) -> np.ndarray:
    """Step sizes (N,) from the normalised step ``mu_bar`` (docs/platform.md).

    Multichannel (``pairs`` None): ``mu_i = mu_bar / (n_taps sum_j mean(r_ji^2))``, each
    filter normalised by the power of its filtered references over the sensors it adapts on;
    decentralised: ``mu_i = mu_bar / (n_taps mean(r_{pairs_i, i}^2))``, the single-axis rule
    (docs §10.3).  On a decoupled platform with co-located sensors the two agree.  ``x`` is
    a sample of the reference (a few periods; (n,) shared or (n, N) one per actuator);
    ``mu_bar`` a number or one per actuator.
    """
    mu_bar = np.broadcast_to(np.asarray(mu_bar, dtype=float), (h.shape[1],))
    p = _filtered_power(np.asarray(h, dtype=float), np.asarray(x, dtype=float))
    if pairs is None:
        tot = np.sum(p, axis=0)
        require(bool(np.all(tot > 0)), "h", "<zero path>",
                "every actuator's path responding at the reference")
        return mu_bar / (n_taps * tot)
    own = p[np.asarray(pairs), np.arange(h.shape[1])]
    require(bool(np.all(own > 0)), "h", "<zero own path>",
            "each stack's own path responding at the reference")
    return mu_bar / (n_taps * own)


# ----------------------------------------------------------------------- per-stack front-ends
BANK_NONE = 0
BANK_GENERATOR = 1  # A2: par = [u_g V, scale, n_sec, (b0, b1, b2, a1, a2) * MAX_SECTIONS]
BANK_INVERSE = 2  # INV: par = [slope m/V, u_lim V, tol V, n_iter, 0, ...]
BANK_ACCEL = 3  # A2, the single-axis generator's output: par as BANK_GENERATOR (docs §10.4)
MAX_SECTIONS = 8
_PAR = 3 + 5 * MAX_SECTIONS


class BankConsts(NamedTuple):
    """Constants of a bank of N stack models (one per stack; :class:`StackBank`)."""

    kind: np.ndarray  # (1,) int64: BANK_*
    spf: np.ndarray  # (N, PF_SIZE) stack parameter vectors
    nodes: np.ndarray  # (N, n) Preisach nodes, V/m
    table: np.ndarray  # (N, n, n) Everett tables
    neutral: np.ndarray  # (N, 3, k) neutral cells
    par: np.ndarray  # (N, _PAR) per-stack parameters of the kind


class BankState(NamedTuple):
    """State of a bank: each model's Preisach memory, the inverse's scratch, biquad states."""

    x: np.ndarray  # (N, cap)
    s: np.ndarray  # (N, cap)
    meta: np.ndarray  # (N, 8)
    xt: np.ndarray  # (N, cap) scratch of the inverse's trial steps
    st: np.ndarray  # (N, cap)
    mt: np.ndarray  # (N, 8)
    z: np.ndarray  # (N, 2 MAX_SECTIONS) biquad states (transposed direct form II)
    zg: np.ndarray  # (N, 2) strokes z(n-1), z(n-2) of an acceleration generator (BANK_ACCEL)


@njit(cache=True, **_NORC)
def bank_room(bc, bs):
    """True if every model of the bank has room for one more sample (always without one)."""
    if bc.kind[0] == BANK_NONE:
        return True
    for i in range(bs.x.shape[0]):
        if not AK.plant_room(bs.x[i], bs.meta[i]):
            return False
    return True


@njit(cache=True, **_NORC)
def bank_reference(bc, bs, xs, x):
    """The references ``x`` (N,) of the reference sample ``xs`` (-).

    A generator bank (A2, docs §10.4): stack ``i``'s own model at the voltage ``u_g xs``
    (the stack law of docs §4.5 on its Preisach operator), its free stroke times ``scale_i``
    through its biquads; an acceleration bank the same model's free-stroke acceleration
    (:func:`~piezoavc.actuator._kernels.plant_step` with no base motion, the single-axis A2's
    generator, ``fx_step``) times ``scale_i`` through its biquads; otherwise every actuator
    takes ``xs``.
    """
    n_a = x.shape[0]
    kind = bc.kind[0]
    if kind != BANK_GENERATOR and kind != BANK_ACCEL:
        for i in range(n_a):
            x[i] = xs
        return
    for i in range(n_a):
        pf = bc.spf[i]
        p = bc.par[i]
        if kind == BANK_ACCEL:
            xr = p[1] * AK.plant_step(pf, bc.nodes[i], bc.table[i], bs.x[i], bs.s[i],
                                      bs.meta[i], bc.neutral[i], bs.zg[i], p[0] * xs, 0.0)
        else:
            d = AK.stack_sample(pf, bc.nodes[i], bc.table[i], bs.x[i], bs.s[i], bs.meta[i],
                                bc.neutral[i], pf[AK.PF_FIELD] * p[0] * xs)[0]
            xr = p[1] * d
        for sec in range(int(p[2])):
            c0 = 3 + 5 * sec
            z0 = 2 * sec
            y = p[c0] * xr + bs.z[i, z0]
            bs.z[i, z0] = p[c0 + 1] * xr - p[c0 + 3] * y + bs.z[i, z0 + 1]
            bs.z[i, z0 + 1] = p[c0 + 2] * xr - p[c0 + 4] * y
            xr = y
        x[i] = xr


@njit(cache=True, **_NORC)
def inverse_solve(pf, nodes, table, X, S, M, N, Xt, St, Mt, target, sgn, u_lim, tol, n_iter):
    """Stack voltage ``U`` (V) with ``delta(U) = target`` (m); commits the memory at ``U``.

    The single-axis inverse's problem and guarantee (:func:`piezoavc.control.inverse.
    inverse_step`: the stroke is monotone in ``U`` for the current history, sign ``sgn``;
    the root bracketed in ``[-u_lim, u_lim]``, a target beyond it gives the bound; the
    returned ``U`` is the midpoint of a bracket narrower than ``tol`` V), found by false
    position with the Illinois modification (the end kept twice in a row has its value
    halved) instead of bisection: 9 model evaluations per stack and sample instead of 30
    (``2 u_lim / tol = 2e8``; measured on the default platform at 27 V, 150 Hz); bisection
    finishes any bracket still wider than ``tol`` after ``n_iter`` steps.
    """
    lo = -u_lim
    hi = u_lim
    flo = sgn * (AK.stroke_at(pf, nodes, table, X, S, M, N, Xt, St, Mt, lo) - target)
    fhi = sgn * (AK.stroke_at(pf, nodes, table, X, S, M, N, Xt, St, Mt, hi) - target)
    if flo >= 0.0:
        u = lo
    elif fhi <= 0.0:
        u = hi
    else:
        side = 0
        q = 0.25 * tol
        for _ in range(n_iter):
            if hi - lo < tol:
                break
            u = (lo * fhi - hi * flo) / (fhi - flo)
            if u < lo + q:  # at least tol/4 inside: the bracket shrinks every step
                u = lo + q
            elif u > hi - q:
                u = hi - q
            f = sgn * (AK.stroke_at(pf, nodes, table, X, S, M, N, Xt, St, Mt, u) - target)
            if f > 0.0:
                hi = u
                fhi = f
                if side == 1:
                    flo *= 0.5
                side = 1
            elif f < 0.0:
                lo = u
                flo = f
                if side == -1:
                    fhi *= 0.5
                side = -1
            else:
                lo = u
                hi = u
        while hi - lo >= tol:
            u = 0.5 * (lo + hi)
            if u <= lo or u >= hi:  # adjacent doubles: a tolerance below their spacing
                break
            if sgn * (AK.stroke_at(pf, nodes, table, X, S, M, N, Xt, St, Mt, u) - target) > 0.0:
                hi = u
            else:
                lo = u
        u = 0.5 * (lo + hi)
    AK.stack_sample(pf, nodes, table, X, S, M, N, pf[AK.PF_FIELD] * u)
    return u


@njit(cache=True, **_NORC)
def bank_command(bc, bs, v, u):
    """The stack voltages ``u`` (N,) V for the filters' outputs ``v`` (N,).

    An inverse bank (INV, docs §10.7): stack ``i``'s Preisach inverse realises the free stroke
    ``slope_i v_i`` of the linear law on its model (:func:`inverse_solve`, the memory
    committed at the solution); otherwise ``u = v``.
    """
    if bc.kind[0] != BANK_INVERSE:
        for i in range(v.shape[0]):
            u[i] = v[i]
        return
    for i in range(v.shape[0]):
        p = bc.par[i]
        u[i] = inverse_solve(bc.spf[i], bc.nodes[i], bc.table[i], bs.x[i], bs.s[i],
                            bs.meta[i], bc.neutral[i], bs.xt[i], bs.st[i], bs.mt[i],
                            p[0] * v[i], 1.0 if p[0] > 0 else -1.0, p[1], p[2], int(p[3]))


@njit(cache=True, **_NORC)
def bank_run(bc, bs, xin, out, start):
    """Rows ``start..`` of a bank alone: generator references of ``xin`` (n,) into ``out``
    (n, N), or inverse commands of ``xin`` (n, N); returns the rows done (room)."""
    for k in range(start, out.shape[0]):
        if not bank_room(bc, bs):
            return k
        if bc.kind[0] == BANK_INVERSE:
            bank_command(bc, bs, xin[k], out[k])
        else:
            bank_reference(bc, bs, xin[k, 0], out[k])
    return out.shape[0]


class StackBank:
    """N stack models beside a multichannel controller: A2's generators or INV's inverses.

    Each model is a copy of its platform stack's own model (its Preisach operator with the
    manufacturing spread and the stack law, demagnetised; the seat and the payload are not
    part of it).  Built by :func:`harmonic_bank` or :func:`inverse_bank`.
    """

    def __init__(self, plant, kind: int, par: np.ndarray) -> None:
        pa = plant.arrays
        st = plant.quiet().state  # demagnetised memories
        self._build(kind, pa.spf, pa.nodes, pa.table, pa.neutral, st.x, st.s, st.meta, par)

    @classmethod
    def of_stack_plant(cls, plant, kind: int, par: np.ndarray) -> StackBank:
        """A bank of one model: a single-axis stack plant, demagnetised (the 1 x 1 case).

        ``plant``: a :class:`~piezoavc.actuator.plant.Plant`, e.g. A2's generator.
        """
        q = plant.copy()
        q.reset()
        new = cls.__new__(cls)
        new._build(kind, q.pf[None], q.nodes[None], q.table[None], q.N[None], q.X[None],
                   q.S[None], q.M[None], par)
        return new

    @classmethod
    def of_actuators(cls, actuators, kind: int, par: np.ndarray, *, fs: float) -> StackBank:
        """A bank of given stack models, one per stack, demagnetised: e.g. the stacks
        identified through the single-stack programmes (``measure synth --platform-stack``,
        ``identify stack``; docs/platform.md) instead of the platform's own.

        ``actuators``: :class:`~piezoavc.actuator.StackActuator` with a Preisach model each,
        all on one Preisach grid (the same ``n``); ``fs``: the loop's rate, Hz.
        """
        acts = list(actuators)
        require(len(acts) >= 1 and all(getattr(a, "hysteresis", None) is not None
                                       and hasattr(a.hysteresis, "kernel_state")
                                       for a in acts), "actuators", f"<{len(acts)} models>",
                "StackActuator models with a Preisach operator each (identify stack)")
        grids = sorted({int(a.hysteresis.n) for a in acts})
        require(len(grids) == 1, "actuators", f"<Preisach grids n = {grids}>",
                "models on one Preisach grid (fit them with the same grid)")
        sp = [stack_params(a, a.hysteresis, fs=fs) for a in acts]
        cap = 4 * grids[0] + 64
        st = [a.hysteresis.copy().kernel_state(cap) for a in acts]
        new = cls.__new__(cls)
        new._build(kind, *(np.stack([q[c] for q in sp]) for c in range(4)),
                   *(np.stack([q[c] for q in st]) for c in range(3)), par)
        return new

    def _build(self, kind, spf, nodes, table, neutral, x0, s0, m0, par) -> None:
        n = int(spf.shape[0])
        par = np.asarray(par, dtype=float)
        require(par.shape == (n, _PAR), "par", f"<shape {par.shape}>", f"shape ({n}, {_PAR})")
        self.kind = int(kind)
        self.n = n
        self.consts = BankConsts(np.array([kind], dtype=np.int64), *(
            np.ascontiguousarray(a, dtype=float) for a in (spf, nodes, table, neutral, par)))
        self._x0, self._s0, self._m0 = (np.array(a, dtype=float) for a in (x0, s0, m0))
        self.reset()

    @classmethod
    def none(cls, n: int) -> tuple[BankConsts, BankState]:
        """Typed placeholders of a controller without a front-end (never touched)."""
        z = np.zeros((n, 4))
        return (BankConsts(np.array([BANK_NONE], dtype=np.int64), np.zeros((n, AK.PF_SIZE)),
                           np.zeros((n, 2)), np.zeros((n, 2, 2)), np.zeros((n, 3, 0)),
                           np.zeros((n, _PAR))),
                BankState(z, z.copy(), np.zeros((n, 8)), z.copy(), z.copy(),
                          np.zeros((n, 8)), np.zeros((n, 2 * MAX_SECTIONS)),
                          np.zeros((n, 2))))

    def reset(self) -> None:
        """Demagnetised models, zero filter states."""
        self.state = BankState(self._x0.copy(), self._s0.copy(), self._m0.copy(),
                               np.zeros_like(self._x0), np.zeros_like(self._s0),
                               np.zeros_like(self._m0), np.zeros((self.n, 2 * MAX_SECTIONS)),
                               np.zeros((self.n, 2)))

    def grow(self) -> None:
        """Double every model's Preisach memory (and the inverse's scratch)."""
        st = self.state

        def wider(a):
            b = np.zeros((a.shape[0], 2 * a.shape[1]))
            b[:, : a.shape[1]] = a
            return b

        self.state = st._replace(x=wider(st.x), s=wider(st.s), xt=wider(st.xt),
                                 st=wider(st.st))

    def copy(self) -> StackBank:
        """An independent copy in the same state."""
        new = StackBank.__new__(StackBank)
        new.__dict__.update(self.__dict__)
        new.state = BankState(*(a.copy() for a in self.state))
        return new

    def run(self, xin: np.ndarray) -> np.ndarray:
        """Generator references (n, N) of the samples ``xin`` (n,), or inverse commands (n, N)
        V of ``xin`` (n, N); the bank advances."""
        xin = np.ascontiguousarray(np.asarray(xin, dtype=float))
        if xin.ndim == 1:
            xin = xin[:, None]
        out = np.zeros((xin.shape[0], self.n))
        k = 0
        while k < out.shape[0]:
            k = bank_run(self.consts, self.state, xin, out, k)
            if k < out.shape[0]:
                self.grow()
        return out


def _linear_slopes(spf: np.ndarray) -> np.ndarray:
    """``d delta / d u`` of each stack's linear law (eq. 11), m/V (as the single-axis plant),
    from the stacks' kernel parameters ``spf`` (N, PF_SIZE)."""
    return -spf[:, AK.PF_CSE] / spf[:, AK.PF_CSG] * spf[:, AK.PF_HEIGHT] * spf[:, AK.PF_FIELD]


def _bank(plant, kind: int, par: np.ndarray, models) -> StackBank:
    """The platform's own stack models, or ``models`` (one per stack) when given."""
    if models is None:
        return StackBank(plant, kind, par)
    models = list(models)
    require(len(models) == plant.n_actuators, "stack_models", f"<{len(models)} models>",
            f"one model per stack: {plant.n_actuators}")
    return StackBank.of_actuators(models, kind, par, fs=plant.fs)


def inverse_bank(plant, *, tol: float = 1e-6, u_limit: float | None = None,
                 models=None) -> StackBank:
    """INV's front-end: each stack's Preisach inverse (bisection to ``tol`` V within
    ``u_limit``, default the platform's voltage range; docs §10.7).  ``models``: a
    :class:`~piezoavc.actuator.StackActuator` per stack instead of the platform's own (e.g.
    identified, :meth:`StackBank.of_actuators`)."""
    tol = require_positive("tol", tol)
    u_lim = require_positive("u_limit", plant.u_max if u_limit is None else u_limit)
    require(u_lim <= plant.u_max, "u_limit", u_lim, f"<= the stacks' range {plant.u_max:g} V")
    par = np.zeros((plant.n_actuators, _PAR))
    par[:, 1] = u_lim
    par[:, 2] = tol
    par[:, 3] = int(math.ceil(math.log2(2 * u_lim / tol))) + 2
    bank = _bank(plant, BANK_INVERSE, par, models)
    bank.consts.par[:, 0] = _linear_slopes(bank.consts.spf)  # the bank's own stacks' slopes
    return bank


def harmonic_bank(plant, path: MultiPath, f0: float, *, u_g: float = 36.0,
                  n_harmonics: int = 3, pairs: np.ndarray | None = None,
                  equalise: bool = True, lowpass: bool = True,
                  output: Literal["stroke", "acceleration"] = "stroke",
                  models=None) -> StackBank:
    """A2's front-end: one harmonic generator per stack from that stack's own model.

    Generator ``i`` is stack ``i``'s model driven by ``u_g`` V times the reference sine; its
    free stroke carries the stack's harmonics (docs §10.4).  Measured over one second (after
    one second from the demagnetised state) its lines ``1..n_harmonics`` give the scale
    ``1 / A_1`` (a unit fundamental) and, on the pair stack ``i`` is normalised on
    (``pairs[i]``; default the sensor where its path is largest at f0), the single-axis
    shaping sections (:func:`piezoavc.control.fxlms.reference_filter`: peaking sections that
    bring every harmonic of the filtered reference to the fundamental's level, and a
    low-pass above the last harmonic).  ``output``: the generator's free stroke (default)
    or its acceleration, as the single-axis A2's generator (:data:`BANK_ACCEL`; with one
    stack the single-axis A2, bit for bit, ``tests/platform/test_one_by_one.py``).
    ``models``: a :class:`~piezoavc.actuator.StackActuator` per stack instead of the
    platform's own (e.g. identified, :meth:`StackBank.of_actuators`).
    """
    require(output in ("stroke", "acceleration"), "output", output,
            "'stroke' or 'acceleration'")
    kind = BANK_GENERATOR if output == "stroke" else BANK_ACCEL
    u_g = require_positive("u_g", u_g)
    require(isinstance(n_harmonics, int) and n_harmonics >= 1, "n_harmonics", n_harmonics,
            "an integer >= 1")
    fs = path.fs
    n_a = plant.n_actuators
    if pairs is None:
        pairs = np.argmax(np.abs(path.response(f0)[0]), axis=0)
    par = np.zeros((n_a, _PAR))
    par[:, 0] = u_g
    par[:, 1] = 1.0
    probe = _bank(plant, kind, par, models)
    n = whole_periods(1.0, f0, fs)
    d = probe.run(np.sin(2 * math.pi * f0 * np.arange(2 * n) / fs))[-n:]
    for i in range(n_a):
        amps = harmonic_amplitudes(d[:, i], fs, f0, n_harmonics)
        require(amps[0] > 0 and math.isfinite(amps[0]), "u_g", u_g,
                "a drive that moves every generator")
        par[i, 1] = 1.0 / amps[0]
        model = PathModel.from_fir(path.h[int(pairs[i]), i], fs)
        sos = reference_filter(amps, model, f0=f0, fs=fs, lowpass=lowpass,
                               equalise=equalise)
        if sos is not None:
            require(sos.shape[0] <= MAX_SECTIONS, "n_harmonics", n_harmonics,
                    f"at most {MAX_SECTIONS} shaping sections")
            par[i, 2] = sos.shape[0]
            for k, (b0, b1, b2, _, a1, a2) in enumerate(sos):
                par[i, 3 + 5 * k: 8 + 5 * k] = (b0, b1, b2, a1, a2)
    return _bank(plant, kind, par, models)


class Linearised:
    """The platform seen through an inverse bank: filter outputs (N,) in, sensors (M,) out.

    A multichannel loop plant for :func:`identify_multipath` and :func:`refine_at_harmonics`
    (INV's path is identified through the inverses, docs §10.7).
    """

    def __init__(self, plant, bank: StackBank) -> None:
        require(bank.kind == BANK_INVERSE, "bank", bank, "an inverse bank")
        self.plant, self.bank = plant, bank
        self.n_actuators, self.n_sensors = plant.n_actuators, plant.n_sensors
        self.fs = plant.fs
        self.identification_std = plant.identification_std
        self.identification_clip = plant.identification_clip

    def quiet(self, *, seed: int = 0) -> Linearised:
        """The quiet platform behind a fresh (demagnetised) copy of the inverses."""
        bank = self.bank.copy()
        bank.reset()
        return Linearised(self.plant.quiet(seed=seed), bank)

    def run(self, v) -> np.ndarray:
        """Sensors (n, M) m/s^2 for the linearised commands ``v`` (n, N)."""
        return self.plant.run(self.bank.run(np.asarray(v, dtype=float)))


class MultiFxLMS:
    """Multiple-error filtered-x LMS (streaming; docs/platform.md).

    Parameters
    ----------
    h
        Path model used to filter the reference, (M, N, n_h) ((m/s^2)/V), e.g.
        :attr:`MultiPath.h`, or masked (decentralised).
    mu
        Step size per actuator (N,) (raw, in (V per reference unit) / (m/s^2)^2 per
        reference unit), e.g. from :func:`normalised_mu`.
    n_taps
        Control filter length ``n_W``.
    leak
        Leakage ``gamma`` >= 0.
    name
        ``"A1"`` (multichannel), ``"decentralised"``, ``"A2"`` or ``"INV"``.
    fs
        Sampling rate, Hz.
    front
        Optional :class:`StackBank`: generators whose outputs are the references (A2) or
        inverses between the filters and the stacks (INV).
    v_max
        Range of the filters' outputs, V (scalar or (N,); ``inf``: none): the stacks' voltage
        range for A1, A2 and the decentralised loops, the inverses' ``u_limit`` for INV.  The
        output is held in it by projection (docs §10.9), so a disturbance beyond the range
        gives a range-limited run, not a stopped one.
    """

    def __init__(self, h, mu, *, n_taps: int = 128, leak: float = 0.0, name: str = "A1",
                 fs: float = PAPER_FS, front: StackBank | None = None,
                 v_max=math.inf) -> None:
        h = np.ascontiguousarray(np.asarray(h, dtype=float))
        require(h.ndim == 3 and h.shape[2] >= 1, "h", f"<shape {h.shape}>",
                "shape (n_sensors, n_actuators, n_taps)")
        mu = np.ascontiguousarray(np.broadcast_to(np.asarray(mu, dtype=float), (h.shape[1],)))
        require(bool(np.all(np.isfinite(mu) & (mu >= 0))), "mu", mu, "finite values >= 0")
        require(isinstance(n_taps, int) and n_taps >= 1, "n_taps", n_taps, "an integer >= 1")
        require(math.isfinite(leak) and leak >= 0, "leak", leak, ">= 0")
        self.name = name
        self.fs = require_positive("fs", fs)
        self.n_sensors, self.n_actuators = int(h.shape[0]), int(h.shape[1])
        require(front is None or front.n == self.n_actuators, "front", front,
                f"a bank of {self.n_actuators} stack models")
        self.front = front
        self._no_bank = StackBank.none(self.n_actuators) if front is None else None
        self.n_taps = int(n_taps)
        active = np.any(h != 0.0, axis=2).astype(float)
        v_max = np.array(np.broadcast_to(np.asarray(v_max, dtype=float), (h.shape[1],)))
        require(bool(np.all(v_max > 0)), "v_max", v_max, "values > 0 V (inf: no range)")
        self.consts = MFXConsts(h, mu.copy(), np.array([float(leak)]), np.array([1.0]),
                                active, v_max)
        self.reset()

    def reset(self) -> None:
        """Zero weights, empty histories, the front-end (if any) demagnetised."""
        n_s, n_a, n_h = self.consts.h.shape
        if self.front is not None:
            self.front.reset()
        self.state = MFXState(np.zeros((n_a, self.n_taps)),
                              np.zeros((n_a, 2 * max(self.n_taps, n_h))),
                              np.zeros((n_s, n_a, 2 * self.n_taps)),
                              np.zeros(3, dtype=np.int64), np.zeros(self.n_taps),
                              np.zeros(n_a))

    def freeze(self) -> None:
        """Stop adaptation."""
        self.consts.adapt[0] = 0.0

    def unfreeze(self) -> None:
        """Resume adaptation."""
        self.consts.adapt[0] = 1.0

    @property
    def w(self) -> np.ndarray:
        """Control filters (N, n_W) (a copy)."""
        return self.state.w.copy()

    @property
    def n_saturated(self) -> np.ndarray:
        """Samples since :meth:`reset` whose output the range constrained, per actuator."""
        return self.state.n_sat.astype(np.int64)

    def copy(self) -> MultiFxLMS:
        """An independent copy in the same state."""
        new = MultiFxLMS.__new__(MultiFxLMS)
        new.__dict__.update(self.__dict__)
        new.consts = MFXConsts(*(a.copy() for a in self.consts))
        new.state = MFXState(*(a.copy() for a in self.state))
        new.front = None if self.front is None else self.front.copy()
        return new

    @property
    def bank(self) -> tuple[BankConsts, BankState]:
        """The front-end's kernel arguments (placeholders without one)."""
        if self.front is None:
            return self._no_bank
        return self.front.consts, self.front.state

    def step(self, x: float, e_prev) -> np.ndarray:
        """Adapt with ``e_prev`` (M,) m/s^2, take the reference ``x``; the commands (N,) V."""
        e = np.ascontiguousarray(np.asarray(e_prev, dtype=float).reshape(self.n_sensors))
        if self.front is not None and not bank_room(*self.bank):
            self.front.grow()
        bc, bs = self.bank
        xr = np.empty(self.n_actuators)
        v = np.empty(self.n_actuators)
        u = np.empty(self.n_actuators)
        bank_reference(bc, bs, float(x), xr)
        mfx_step(self.consts, self.state, xr, e, v)
        bank_command(bc, bs, v, u)
        return u


def make_multichannel(path: MultiPath, x: np.ndarray, *, n_taps: int = 128,
                      mu_bar=0.01, leak: float = 0.0, v_max=math.inf) -> MultiFxLMS:
    """A1 on the platform: the full M x N path model, one normalised step.

    The commands are held within ``v_max`` V (the stacks' range; :class:`MultiFxLMS`).
    """
    mu = normalised_mu(path.h, x, n_taps=n_taps, mu_bar=mu_bar)
    return MultiFxLMS(path.h, mu, n_taps=n_taps, leak=leak, name="A1", fs=path.fs,
                      v_max=v_max)


def make_decentralised(path: MultiPath, x: np.ndarray, pairs: np.ndarray, *,
                       n_taps: int = 128, mu_bar=0.01,
                       leak: float = 0.0, v_max=math.inf) -> MultiFxLMS:
    """N single-axis FxLMS: stack i adapts on sensor ``pairs[i]`` with its own path only.

    The commands are held within ``v_max`` V (:class:`MultiFxLMS`).
    """
    pairs = np.asarray(pairs, dtype=int)
    n_s, n_a = path.shape
    require(pairs.shape == (n_a,) and bool(np.all((pairs >= 0) & (pairs < n_s))), "pairs",
            pairs, f"{n_a} sensor indices in [0, {n_s})")
    h = np.zeros_like(path.h)
    for i, j in enumerate(pairs):
        h[j, i] = path.h[j, i]
    mu = normalised_mu(path.h, x, n_taps=n_taps, mu_bar=mu_bar, pairs=pairs)
    return MultiFxLMS(h, mu, n_taps=n_taps, leak=leak, name="decentralised", fs=path.fs,
                      v_max=v_max)


def make_a2(path: MultiPath, plant, f0: float, x: np.ndarray, *, n_taps: int = 128,
            mu_bar=0.01, leak: float = 0.0, u_g: float = 36.0,
            n_harmonics: int = 3,
            output: Literal["stroke", "acceleration"] = "stroke", models=None) -> MultiFxLMS:
    """Multichannel A2: the multiple-error FxLMS on a harmonic generator per stack.

    Stack ``i``'s filter takes its own generator's output (:func:`harmonic_bank`) as the
    reference; ``r_ji = H_hat_ji * x_i``, the update and the step normalisation as A1's
    (:func:`normalised_mu` on the generators' outputs for the reference samples ``x``).
    The commands are held within the stacks' range ``plant.u_max`` (docs §10.9).
    ``output``: the generators' stroke or acceleration, ``models`` the generators' stack
    models instead of the platform's own (:func:`harmonic_bank`).
    """
    bank = harmonic_bank(plant, path, f0, u_g=u_g, n_harmonics=n_harmonics, output=output,
                         models=models)
    xr = bank.copy().run(np.asarray(x, dtype=float))
    mu = normalised_mu(path.h, xr, n_taps=n_taps, mu_bar=mu_bar)
    return MultiFxLMS(path.h, mu, n_taps=n_taps, leak=leak, name="A2", fs=path.fs,
                      front=bank, v_max=plant.u_max)


def make_inv(path: MultiPath, bank: StackBank, x: np.ndarray, *, n_taps: int = 128,
             mu_bar=0.01, leak: float = 0.0) -> MultiFxLMS:
    """Multichannel INV: A1's FxLMS in front of each stack's Preisach inverse.

    ``path`` is the M x N path identified through the inverses (``identify_multipath`` on
    :class:`Linearised`); ``bank`` the inverses (:func:`inverse_bank`).  The linearised
    commands are held within the inverses' ``u_limit`` (docs §10.9).
    """
    require(bank.kind == BANK_INVERSE, "bank", bank, "an inverse bank")
    mu = normalised_mu(path.h, x, n_taps=n_taps, mu_bar=mu_bar)
    return MultiFxLMS(path.h, mu, n_taps=n_taps, leak=leak, name="INV", fs=path.fs,
                      front=bank, v_max=bank.consts.par[:, 1])


# ----------------------------------------------------------------------- the closed loop
@njit(cache=True, inline="always", **_NORC)
def _checked(uk, mp):
    """The command check before the plant takes the sample (:func:`loop_run`)."""
    for i in range(uk.shape[0]):
        if not np.isfinite(uk[i]):
            return CK.ST_NONFINITE
        if abs(uk[i]) > mp[0]:
            return CK.ST_VOLTAGE
    return CK.ST_DONE


@njit(cache=True, inline="always", **_NORC)
def _observed(ek, e_prev, mon, mp):
    """The errors of a sample into ``e_prev`` and the divergence monitor (:func:`loop_run`)."""
    for j in range(ek.shape[0]):
        val = ek[j]
        if not np.isfinite(val):
            return CK.ST_NONFINITE
        e_prev[j] = val
        mon[0] += val * val
    mon[1] += 1.0
    if mon[1] >= mp[1]:
        if mon[2] == 0.0:
            mon[2] = max(mon[0], 1e-300)
        elif mon[0] > mp[2] * mon[2]:
            return CK.ST_ENERGY
        mon[0] = 0.0
        mon[1] = 0.0
    return CK.ST_DONE


@njit(cache=True, **_NORC)
def loop_run(pa, ps, c, s, bc, bs, x, noise, u, e, e_prev, xr, v, mon, mp, start):
    """Controller and platform from sample ``start``; returns ``(k, status)``.

    Per sample: the references of ``x[k]`` (:func:`bank_reference`), :func:`mfx_step`, the
    stack voltages (:func:`bank_command`), the platform.  ``mp = [u_max, window, growth]``:
    a command beyond ``u_max`` or non-finite (before the plant takes sample ``k``), or a
    window's error energy (all sensors) above ``growth`` times the first window's (after it:
    ``k`` is the next sample), stops the loop at ``k`` with :data:`piezoavc.control._kernels`
    ``ST_*``; ``ST_ROOM``: grow the platform's (or the bank's) memory and call again from
    ``k``.  ``mon = [acc, count, ref]``; ``xr``, ``v`` (N,) scratch.
    """
    for k in range(start, x.shape[0]):
        if not PK.platform_room(ps) or not bank_room(bc, bs):
            return k, CK.ST_ROOM
        bank_reference(bc, bs, x[k], xr)
        mfx_step(c, s, xr, e_prev, v)
        bank_command(bc, bs, v, u[k])
        st = _checked(u[k], mp)
        if st != CK.ST_DONE:
            return k, st
        PK.platform_sample(pa, ps, u[k], noise[k], e[k])
        st = _observed(e[k], e_prev, mon, mp)
        if st != CK.ST_DONE:
            return k + 1, st
    return x.shape[0], CK.ST_DONE


@njit(cache=True, **_NORC)
def h_loop_run(pa, ps, hp, ip, theta, theta_app, delta, cosb, sinb, ucos, usin, acc, eps_p,
               eps_m, jac, werr, last_eps, fz, eb, ub, noise, u, e, mon, mp, start):
    """The multichannel H (:class:`~piezoavc.control.harmonic.MultiHarmonic`, its
    :func:`~piezoavc.control._kernels.h_step`) and the platform from sample ``start``;
    returns ``(k, status)`` as :func:`loop_run` (``eb``: H's errors of the sample before)."""
    for k in range(start, u.shape[0]):
        if not PK.platform_room(ps):
            return k, CK.ST_ROOM
        CK.h_step(hp, ip, theta, theta_app, delta, cosb, sinb, ucos, usin, acc, eps_p, eps_m,
                  jac, werr, last_eps, fz, eb, ub)
        for i in range(ub.shape[0]):
            u[k, i] = ub[i]
        st = _checked(u[k], mp)
        if st != CK.ST_DONE:
            return k, st
        PK.platform_sample(pa, ps, u[k], noise[k], e[k])
        st = _observed(e[k], eb, mon, mp)
        if st != CK.ST_DONE:
            return k + 1, st
    return u.shape[0], CK.ST_DONE


_CAUSES = {CK.ST_VOLTAGE: "a command beyond the stacks' voltage range",
           CK.ST_NONFINITE: "a non-finite command or error",
           CK.ST_ENERGY: "error energy grew beyond the divergence threshold"}


@dataclass(frozen=True, eq=False)
class LoopResult:
    """A closed-loop run: commands (n, N) V, errors (n, M) m/s^2, and its divergence.

    ``diverged`` with ``sample`` (the first sample of the stop) and ``cause``; the commands
    are zero from ``sample`` on, the errors those of the plant without control.
    ``saturated`` (N,): samples of the run whose command the range held, per actuator
    (docs §10.9; a range-limited run is not a diverged one).
    """

    u: np.ndarray
    e: np.ndarray
    diverged: bool
    sample: int | None
    cause: str | None
    saturated: np.ndarray | None = None


@dataclass(eq=False)
class LoopMonitor:
    """The loop's state carried between compiled calls.

    The last errors ``e_prev`` (M,) m/s^2 and the divergence monitor ``mon = [acc, count,
    ref]`` (``ref``: the first window's energy).

    One monitor passed to consecutive :func:`run_closed_loop` calls makes them one run: the
    second call's first update uses the first call's last errors and its divergence
    threshold stays the first window's (the uncontrolled start), not a converged level.
    """

    e_prev: np.ndarray
    mon: np.ndarray

    @classmethod
    def fresh(cls, n_sensors: int) -> LoopMonitor:
        """A monitor for the start of a run on ``n_sensors`` sensors."""
        return cls(np.zeros(n_sensors), np.zeros(3))


def run_closed_loop(plant, controller: MultiFxLMS | MultiHarmonic, x: np.ndarray, *,
                    divergence_db: float = 20.0, window_s: float = 0.1,
                    monitor: LoopMonitor | None = None) -> LoopResult:
    """Run ``controller`` on the platform ``plant`` for the reference ``x`` (n,), compiled.

    Both objects advance (their state continues in time); with ``monitor``
    (:class:`LoopMonitor`) the loop's errors and divergence monitor continue too.  ``plant``
    is a :class:`~piezoavc.actuator.platform.Platform`.  A
    :class:`~piezoavc.control.harmonic.MultiHarmonic` takes no reference (its time base is
    the sample count): ``x`` gives the run's length.
    """
    x = np.ascontiguousarray(np.asarray(x, dtype=float))
    require(x.ndim == 1, "x", f"<shape {x.shape}>", "a 1-D reference")
    if (plant.n_actuators, plant.n_sensors) != (controller.n_actuators, controller.n_sensors):
        raise ParameterError(
            f"plant={plant!r} is invalid for controller {controller.name}: it has "
            f"{plant.n_actuators} actuator(s) and {plant.n_sensors} sensor(s); allowed "
            f"{controller.n_actuators} x {controller.n_sensors} (the controller's counts)")
    n = x.size
    noise = plant.noise(n)
    u = np.zeros((n, plant.n_actuators))
    e = np.zeros((n, plant.n_sensors))
    if monitor is None:
        monitor = LoopMonitor.fresh(plant.n_sensors)
    e_prev, mon = monitor.e_prev, monitor.mon
    harmonic = isinstance(controller, MultiHarmonic)
    sat0 = controller.n_saturated_each if harmonic else controller.state.n_sat.copy()
    mp = np.array([plant.u_max, max(1.0, round(window_s * plant.fs)),
                   10.0 ** (divergence_db / 10.0)])
    xr = np.zeros(plant.n_actuators)
    v = np.zeros(plant.n_actuators)
    k = 0
    if harmonic:
        controller.eb[:] = e_prev
    while True:
        if harmonic:
            k, status = h_loop_run(plant.arrays, plant.state, *controller.kernel_args, noise,
                                   u, e, mon, mp, k)
        else:
            bc, bs = controller.bank
            k, status = loop_run(plant.arrays, plant.state, controller.consts,
                                 controller.state, bc, bs, x, noise, u, e, e_prev, xr, v, mon,
                                 mp, k)
        if status == CK.ST_ROOM:
            if not PK.platform_room(plant.state):
                plant.grow()
            if not harmonic and controller.front is not None and not bank_room(bc, bs):
                controller.front.grow()
            continue
        break
    if harmonic:
        e_prev[:] = controller.eb
        saturated = (controller.n_saturated_each - sat0).astype(np.int64)
    else:
        saturated = (controller.state.n_sat - sat0).astype(np.int64)
    if status == CK.ST_DONE:
        return LoopResult(u, e, False, None, None, saturated)
    u[k:] = 0.0
    rest = np.zeros((n - k, plant.n_actuators))
    j = 0
    while j < rest.shape[0]:
        j = PK.platform_run(plant.arrays, plant.state, rest, noise[k:], e[k:], j)
        if j < rest.shape[0]:
            plant.grow()
    return LoopResult(u, e, True, int(k), _CAUSES[int(status)], saturated)
