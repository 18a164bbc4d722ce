"""Secondary-path identification through the loop-plant protocol (docs §10.3, §13.6).

One function, :func:`identify_path`, for every plant: it asks the plant for a quiet copy
(disturbance off: the paper plant's base at rest, the rig's shaker off, on hardware the
disturbance source switched off), drives it with clipped Gaussian noise at the plant's safe
excitation level and fits an ``n_taps`` FIR by least squares (default) or one pass of
normalised LMS.  The result is a :class:`~piezoavc.control.path.PathModel` with the fit
report in its ``info``.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

from piezoavc.analysis.harmonics import db
from piezoavc.control.path import PathModel
from piezoavc.errors import ParameterError, require

__all__ = ["identify_path", "path_report"]


def _regressor(u: np.ndarray, n_taps: int) -> np.ndarray:
    """Toeplitz regressor ``R[n, k] = u[n - k]`` (zero before the start), (n, n_taps)."""
    from scipy.linalg import toeplitz

    first_row = np.zeros(n_taps)
    first_row[0] = u[0]
    return toeplitz(u, first_row)


def identify_path(
    plant,
    *,
    n_taps: int = 100,
    n_samples: int = 20_000,
    std: float | None = None,
    clip: float | None = None,
    method: Literal["ls", "lms", "linear"] = "ls",
    mu: float = 0.01,
    seed: int = 0,
    linearise=None,
    f0: float | None = None,
    n_harmonics: int = 4,
    refine: bool = True,
) -> PathModel:
    """Fit the FIR ``H_hat`` of command -> error on a quiet copy of ``plant``.

    Parameters
    ----------
    plant
        A loop plant (``quiet``, ``run``, ``fs``, ``identification_std``/``_clip``).
    n_taps
        FIR length ``n_H`` (paper: 100).
    n_samples
        Excitation length, samples.
    std, clip
        Excitation std and clip, command units (default: the plant's safe level).
    method
        ``"ls"`` least squares, ``"lms"`` one pass of normalised LMS (step ``mu``),
        ``"linear"`` the plant's linear model (paper plant only; no data).
    mu
        NLMS step of ``method="lms"`` (-).
    seed
        Seed of the excitation (and of the quiet plant's noise).
    linearise
        A linearising pre-inverse (``step``/``run``/``reset``, e.g.
        :class:`~piezoavc.control.inverse.InversePreisach`): the noise is then the linearised
        command ``v`` and the plant gets ``linearise.run(v)``, so the FIR is the path
        ``v -> e`` a controller in front of the inverse sees.
    f0, n_harmonics
        If given, the response at ``k f0`` (k = 1..n_harmonics) goes into the report.
    refine
        With ``f0``: measure the response at the harmonics with a multisine (the same rms
        level, Schroeder phases, whole periods) and correct the FIR by the minimum-norm tap
        change that gives it exactly that response there.  White noise spreads its power
        evenly, while an acceleration path's gain at a low ``f0`` can be thousands of times
        below its peak (fs = 10 kHz, f0 = 60 Hz: 2800x), so the broadband fit's ``|H(f0)|``
        is off by a factor 0.8-2.5 with the seed; the controllers' step and A2's gain are
        set from it.

    Returns
    -------
    PathModel
        ``h`` and, in ``info``: ``method``, ``fit_percent`` (``100 (1 - |e - R h| / |e -
        mean e|)``), ``residual_rms``, ``residual_db`` (re the output), the excitation and,
        with ``f0``, ``magnitude`` and ``phase_deg`` at the harmonics.
    """
    require(isinstance(n_taps, int) and n_taps >= 3, "n_taps", n_taps, "an integer >= 3")
    require(int(n_samples) > 2 * n_taps, "n_samples", n_samples, f"> 2 n_taps = {2 * n_taps}")
    require(method in ("ls", "lms", "linear"), "method", method, "'ls', 'lms' or 'linear'")
    std = float(plant.identification_std if std is None else std)
    clip = float(plant.identification_clip if clip is None else clip)
    require(std > 0 and math.isfinite(std), "std", std, "a finite excitation std > 0")
    require(clip > 0 and math.isfinite(clip), "clip", clip, "a finite clip level > 0")
    info: dict = {"method": method, "std": std, "clip": clip, "n_samples": int(n_samples),
                  "seed": int(seed), "fs": float(plant.fs)}
    if method == "linear":
        if not hasattr(plant, "linear_fir"):
            raise ParameterError("method='linear' is invalid for this plant: allowed 'ls' or "
                                 "'lms' (the plant has no linear model)")
        h = plant.linear_fir(n_taps)
        info.update({"fit_percent": float("nan"), "residual_rms": float("nan"),
                     "residual_db": float("nan")})
        return _with_response(PathModel(h, plant.fs, info), f0, n_harmonics)
    rng = np.random.default_rng(seed)
    v = np.clip(rng.normal(0.0, std, int(n_samples)), -clip, clip)
    y = _drive(plant.quiet(seed=seed), v, linearise)
    R = _regressor(v, n_taps)
    if method == "ls":
        h = np.linalg.lstsq(R, y, rcond=None)[0]
    else:
        h = np.zeros(n_taps)
        for k in range(v.size):
            r = R[k]
            h += mu * (y[k] - h @ r) * r / (r @ r + 1e-12)
    res = y - R @ h
    ny = float(np.linalg.norm(y - y.mean()))
    if refine and f0 is not None:
        h = _refine_at_harmonics(plant, h, f0=float(f0), n_harmonics=n_harmonics, std=std,
                                 seed=seed, linearise=linearise, info=info)
    info["fit_percent"] = float(100.0 * (1.0 - np.linalg.norm(res) / ny))
    info["residual_rms"] = float(np.sqrt(np.mean(res**2)))
    info["residual_db"] = float(db(np.linalg.norm(res), max(float(np.linalg.norm(y)), 1e-300)))
    return _with_response(PathModel(h, plant.fs, info), f0, n_harmonics)


def _drive(quiet_plant, v: np.ndarray, linearise) -> np.ndarray:
    """The quiet plant's error for the excitation ``v`` (through ``linearise`` if given)."""
    if linearise is None:
        return quiet_plant.run(v)
    linearise.reset()
    y = quiet_plant.run(linearise.run(v))
    linearise.reset()
    return y


def _refine_at_harmonics(plant, h: np.ndarray, *, f0: float, n_harmonics: int, std: float,
                         seed: int, linearise, info: dict) -> np.ndarray:
    """FIR with its response at ``k f0`` set to a multisine measurement (see ``refine``)."""
    fs = float(plant.fs)
    ks = np.array([k for k in range(1, n_harmonics + 1) if k * f0 < 0.45 * fs])
    if ks.size == 0:
        return h
    n_per = max(1, int(round(0.2 * f0)))  # whole periods in about 0.2 s
    n_meas = int(round(n_per * fs / f0))
    n_lead = n_meas  # one window to settle
    t = np.arange(n_lead + n_meas) / fs
    phases = np.pi * ks * (ks - 1) / ks.size  # Schroeder: low crest factor
    amp = std * np.sqrt(2.0 / ks.size)
    u = sum(amp * np.cos(2 * np.pi * k * f0 * t + p) for k, p in zip(ks, phases, strict=True))
    y = _drive(plant.quiet(seed=seed + 1), u, linearise)
    tm, ym = t[n_lead:], y[n_lead:]
    H = np.empty(ks.size, dtype=complex)
    for i, (k, p) in enumerate(zip(ks, phases, strict=True)):
        ph = np.exp(-1j * (2 * np.pi * k * f0 * tm))
        Y = 2.0 * np.mean(ym * ph)  # complex line of the output at k f0
        H[i] = Y / (amp * np.exp(1j * p))
    n = np.arange(h.size)
    A = np.exp(-2j * np.pi * np.outer(ks * f0, n) / fs)  # response rows
    Ar = np.vstack([A.real, A.imag])
    dr = np.concatenate([(H - A @ h).real, (H - A @ h).imag])
    dh = np.linalg.lstsq(Ar, dr, rcond=None)[0]
    info["refined_at_hz"] = (ks * f0).tolist()
    info["refine_change"] = float(np.linalg.norm(dh) / max(np.linalg.norm(h), 1e-300))
    return h + dh


def _with_response(path: PathModel, f0: float | None, n_harmonics: int) -> PathModel:
    if f0 is not None:
        ks = [k for k in range(1, n_harmonics + 1) if k * f0 < path.fs / 2]
        H = path.response(np.array(ks, dtype=float) * f0)
        path.info["magnitude"] = np.abs(H).tolist()
        path.info["phase_deg"] = np.degrees(np.angle(H)).tolist()
    return path


def path_report(path: PathModel) -> str:
    """A one-line fit report of an identified path."""
    i = path.info
    return (f"secondary path ({i.get('method', '?')}, {path.n_taps} taps at {path.fs:g} Hz): "
            f"fit {i.get('fit_percent', float('nan')):.2f} %, residual "
            f"{i.get('residual_rms', float('nan')):.4g}; first taps "
            f"{np.array2string(path.h[:3], precision=4)}")
