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
from piezoavc.control.path import PATH_SNR_MIN, PathModel
from piezoavc.errors import ParameterError, require

__all__ = ["identify_path", "path_report"]


def _regressor(u: np.ndarray, n_taps: int) -> np.ndarray:
    """Toeplitz regressor ``R[n, k] = u[n - k]`` (zero before the start), (n, n_taps)."""
    from scipy.linalg import toeplitz

    first_row = np.zeros(n_taps)
    first_row[0] = u[0]
    return toeplitz(u, first_row)


N_REALISATIONS = 4
"""Random-phase multisine realisations of the harmonic measurement (docs §10.3.1)."""
COHERENCE_MIN = 0.5
"""Smallest band coherence of a trusted frequency (the linear part at least half the output)."""
AGREEMENT = 0.5
"""Largest relative distance ``| |H_hat| / |S_uy/S_uu| - 1 |`` of a trusted frequency."""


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
    excitation: np.ndarray | None = None,
    check: bool = True,
) -> PathModel:
    """Fit the FIR ``H_hat`` of command -> error on a quiet copy of ``plant`` (docs §10.3.1).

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
        ``"ls"`` regularised least squares (default), ``"lms"`` one pass of normalised LMS
        (step ``mu``), ``"linear"`` the plant's linear model (paper plant only; no data).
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
        If given, the response at ``k f0`` (k = 1..n_harmonics below 0.45 fs) is measured,
        put into the model (``refine``) and its uncertainty into :attr:`PathModel.quality`.
    refine
        With ``f0``: measure the response at the harmonics with :data:`N_REALISATIONS`
        random-phase multisines (the same rms level, whole periods) and update the FIR with
        that measurement as a linear-Gaussian observation of the taps (docs §10.3.1).  White
        noise spreads its power evenly, while an acceleration path's gain at a low ``f0`` can
        be thousands of times below its peak (fs = 10 kHz, f0 = 60 Hz: 2800x), so the
        broadband fit alone has a standard error at ``f0`` larger than the response.  The
        update weighs every change of the taps by the broadband data's precision, so it
        does not buy an exact match at harmonics closer than the FIR's resolution ``fs /
        n_taps`` with gain between them: the exact minimum-norm correction did (fs = 20 kHz,
        f0 = 40 Hz, five harmonics: 660 at 720 Hz against a true 0.6, 24x the path's peak).
    excitation
        The command sequence to identify with (command units; default clipped white noise of
        ``std``/``clip`` and ``n_samples`` samples).  A narrow-band excitation leaves the
        bands it does not excite to the regulariser (their gain shrinks to zero, and they are
        not in the trusted band).
    check
        Refuse (:class:`~piezoavc.errors.PathError`) a model whose SNR at a harmonic is
        below :data:`~piezoavc.control.path.PATH_SNR_MIN`.

    Returns
    -------
    PathModel
        ``h`` and, in ``info``: ``method``, ``fit_percent`` (``100 (1 - |e - R h| / |e -
        mean e|)``), ``residual_rms``, ``residual_db`` (re the output), ``ridge`` (the
        Tikhonov weight, by generalised cross-validation), the excitation, with ``f0``
        ``magnitude`` and ``phase_deg`` at the harmonics, and ``quality``
        (:attr:`PathModel.quality`).

    Raises
    ------
    PathError
        With ``check``: the model cannot be trusted at a harmonic (one line: the harmonic,
        its SNR and the bound).
    """
    require(isinstance(n_taps, int) and n_taps >= 3, "n_taps", n_taps, "an integer >= 3")
    require(method in ("ls", "lms", "linear"), "method", method, "'ls', 'lms' or 'linear'")
    std = float(plant.identification_std if std is None else std)
    clip = float(plant.identification_clip if clip is None else clip)
    require(std > 0 and math.isfinite(std), "std", std, "a finite excitation std > 0")
    require(clip > 0 and math.isfinite(clip), "clip", clip, "a finite clip level > 0")
    fs = float(plant.fs)
    if excitation is not None:
        v = np.asarray(excitation, dtype=float).ravel()
        require(bool(np.all(np.isfinite(v))) and bool(np.any(v != 0)), "excitation",
                f"{v.size} samples", "a finite, non-zero command sequence")
        n_samples = v.size
    require(int(n_samples) > 2 * n_taps, "n_samples", n_samples, f"> 2 n_taps = {2 * n_taps}")
    info: dict = {"method": method, "std": std, "clip": clip, "n_samples": int(n_samples),
                  "seed": int(seed), "fs": fs}
    if method == "linear":
        if not hasattr(plant, "linear_fir"):
            raise ParameterError("method='linear' is invalid for this plant: allowed 'ls' or "
                                 "'lms' (the plant has no linear model)")
        h = plant.linear_fir(n_taps)
        info.update({"fit_percent": float("nan"), "residual_rms": float("nan"),
                     "residual_db": float("nan")})
        return _with_response(PathModel(h, plant.fs, info), f0, n_harmonics)
    if excitation is None:
        rng = np.random.default_rng(seed)
        v = np.clip(rng.normal(0.0, std, int(n_samples)), -clip, clip)
    y = _drive(plant.quiet(seed=seed), v, linearise)
    G, b = _normal_equations(v, y, n_taps)
    h, P, lam = _ridge(G, b, float(y @ y), y.size)
    if method == "lms":
        R = _regressor(v, n_taps)
        h = np.zeros(n_taps)
        for k in range(v.size):
            r = R[k]
            h += mu * (y[k] - h @ r) * r / (r @ r + 1e-12)
    res = y - np.convolve(v, h)[: v.size]  # y - R h
    ny = float(np.linalg.norm(y - y.mean()))
    info["ridge"] = lam
    meas = None
    if f0 is not None and refine:
        meas = _measure_harmonics(plant, f0=float(f0), n_harmonics=n_harmonics, std=std,
                                  seed=seed, linearise=linearise)
        if meas is not None:
            h, P = _update(h, P, fs, *meas, info=info)
    info["fit_percent"] = float(100.0 * (1.0 - np.linalg.norm(res) / max(ny, 1e-300)))
    info["residual_rms"] = float(np.sqrt(np.mean(res**2)))
    info["residual_db"] = float(db(np.linalg.norm(res), max(float(np.linalg.norm(y)), 1e-300)))
    path = _with_response(PathModel(h, plant.fs, info), f0, n_harmonics)
    info["quality"] = _quality(path, v, y, P, meas)
    if check:
        path.check_trusted()
    return path


def _normal_equations(v: np.ndarray, y: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``(R^T R, R^T y)`` of the Toeplitz regressor ``R[k, i] = v[k - i]`` without forming ``R``.

    ``R^T R`` is Toeplitz but for the start of the record: ``(R^T R)_{i, i+d} = r_d -
    sum_{t<i} w_t w_{t+d}`` with ``r_d = sum_m v_{m+d} v_m`` the autocorrelation and ``w`` the
    record reversed (the rows the shifted column loses at the end).  The correlations come
    from FFTs (``scipy.signal.correlate``), the corrections from one cumulative sum: O(N log
    N + n^2) instead of the O(N n^2) of ``R.T @ R`` (the dense product is the oracle in the
    tests).  Needs ``N >= 2 n``.
    """
    from numpy.lib.stride_tricks import sliding_window_view
    from scipy.signal import correlate

    N = v.size
    r = correlate(v, v, mode="full")[N - 1: N - 1 + n]
    b = correlate(y, v, mode="full")[N - 1: N - 1 + n]
    w = v[::-1][: 2 * n]
    prod = sliding_window_view(w, n)[:n] * w[:n, None]  # prod[t, d] = w_t w_{t+d}
    C = np.vstack([np.zeros((1, n)), np.cumsum(prod, axis=0)[:-1]])  # C[i, d] = sum_{t<i}
    i, j = np.triu_indices(n)
    G = np.empty((n, n))
    G[i, j] = r[j - i] - C[i, j - i]
    G[j, i] = G[i, j]
    return G, b


def _ridge(G: np.ndarray, b: np.ndarray, yy: float, N: int
           ) -> tuple[np.ndarray, np.ndarray, float]:
    """Tikhonov least squares ``min |y - R h|^2 + lam |h|^2``, ``lam`` by GCV (docs §10.3.1).

    Takes the normal equations ``G = R^T R``, ``b = R^T y``, ``yy = y^T y`` and the record
    length ``N`` (:func:`_normal_equations`).  Returns the taps, their posterior covariance
    ``s^2 (R^T R + lam I)^-1`` (``s^2`` the residual variance over the residual degrees of
    freedom) and ``lam``.  From one eigendecomposition ``R^T R = V diag(g) V^T``: with ``c =
    V^T R^T y`` the estimate is ``V c / (g + lam)`` and the generalised cross-validation score
    (Golub, Heath & Wahba 1979) ``N |y - R h|^2 / (N - sum g / (g + lam))^2`` is minimised over
    a log grid.
    """
    g, V = np.linalg.eigh(G)
    g = np.clip(g, 0.0, None)
    c = V.T @ b
    top = max(float(g.max()), 1e-300)
    lams = top * np.logspace(-14, 0, 57)
    A = c / (g + lams[:, None])  # one row per candidate weight
    rss = np.maximum(yy - 2.0 * (A @ c) + (A * A) @ g, 0.0)
    dofs = np.sum(g / (g + lams[:, None]), axis=1)
    score = N * rss / np.maximum(N - dofs, 1.0) ** 2
    i = int(np.argmin(score))  # the first of equal minima, as a scan would keep
    lam, rss, dof = float(lams[i]), float(rss[i]), float(dofs[i])
    h = V @ (c / (g + lam))
    s2 = rss / max(N - dof, 1.0)
    P = (V / (g + lam)) @ V.T * s2
    return h, P, lam


def _drive(quiet_plant, v: np.ndarray, linearise) -> np.ndarray:
    """The quiet plant's error for the excitation ``v`` (through ``linearise`` if given)."""
    if linearise is None:
        return quiet_plant.run(v)
    linearise.reset()
    y = quiet_plant.run(linearise.run(v))
    linearise.reset()
    return y


def _measure_harmonics(plant, *, f0: float, n_harmonics: int, std: float, seed: int,
                       linearise):
    """``(f, H, sigma)``: the response at the harmonics from random-phase multisines.

    :data:`N_REALISATIONS` multisines of rms ``std`` with lines at ``k f0`` (k =
    1..n_harmonics below 0.45 fs), independent uniform phases, played back to back in one
    record; each runs one window to settle and one window of whole periods (about 0.2 s) to
    measure.  ``H`` is the mean of the
    realisations' line ratios and ``sigma`` its standard error (the spread over realisations
    over sqrt(M)): noise and the part of the nonlinear distortion that lands on the lines,
    which changes with the phases (the best linear approximation of Pintelon & Schoukens,
    System Identification, 2nd ed., ch. 3).
    """
    fs = float(plant.fs)
    ks = np.array([k for k in range(1, n_harmonics + 1) if k * f0 < 0.45 * fs])
    if ks.size == 0:
        return None
    n_per = max(1, int(round(0.2 * f0)))  # whole periods in about 0.2 s
    n_meas = int(round(n_per * fs / f0))
    t = np.arange(2 * n_meas) / fs
    tm = t[n_meas:]
    amp = std * np.sqrt(2.0 / ks.size)
    rng = np.random.default_rng([seed, 1])
    E = np.exp(-2j * np.pi * np.outer(ks * f0, tm))
    phases = rng.uniform(0.0, 2 * np.pi, (N_REALISATIONS, ks.size))
    # one record, the realisations back to back (one opening of a backend)
    u = np.concatenate([amp * np.cos(2 * np.pi * np.outer(t, ks * f0) + p).sum(axis=1)
                        for p in phases])
    y = _drive(plant.quiet(seed=seed + 1), u, linearise).reshape(N_REALISATIONS, t.size)
    Y = 2.0 * (y[:, n_meas:] @ E.T) / tm.size  # complex lines of the output at k f0
    Hm = Y / (amp * np.exp(1j * phases))
    H = Hm.mean(axis=0)
    sigma = np.sqrt(np.sum(np.abs(Hm - H) ** 2, axis=0) / (N_REALISATIONS - 1)
                    / N_REALISATIONS)
    return ks * f0, H, sigma


def _rows(f: np.ndarray, n: int, fs: float) -> np.ndarray:
    """Real and imaginary response rows ``[Re a(f); Im a(f)]``, ``a(f)_k = e^{-j2pi f k/fs}``."""
    A = np.exp(-2j * np.pi * np.outer(f, np.arange(n)) / fs)
    return np.vstack([A.real, A.imag])


def _update(h, P, fs, f, H, sigma, *, info: dict):
    """Taps and covariance after observing ``H = a(f) h + noise(sigma)`` (docs §10.3.1).

    The linear-Gaussian (Kalman / Gauss-Markov) update of the broadband estimate
    ``h ~ N(h, P)`` by the harmonic measurement, real and imaginary parts each with variance
    ``sigma^2 / 2`` (floored at ``(1e-6 |H|)^2``): ``K = P A^T (A P A^T + S)^-1``,
    ``h' = h + K (H - A h)``, ``P' = P - K A P``.
    """
    A = _rows(f, h.size, fs)  # [Re H; Im H] = A h for an exact model
    d = np.concatenate([H.real, H.imag]) - A @ h
    s2 = np.maximum(sigma**2 / 2.0, (1e-6 * np.abs(H)) ** 2 + 1e-300)
    S = np.diag(np.concatenate([s2, s2]))
    PA = P @ A.T
    K = np.linalg.solve(A @ PA + S, PA.T).T
    dh = K @ d
    info["refined_at_hz"] = np.asarray(f).tolist()
    info["refine_change"] = float(np.linalg.norm(dh) / max(np.linalg.norm(h), 1e-300))
    P2 = P - K @ PA.T
    return h + dh, 0.5 * (P2 + P2.T)


def welch_pair(x: np.ndarray, y: np.ndarray, *, fs: float, nperseg: int
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Welch's averaged auto- and cross-spectra of two records from one pass of segments.

    The segments, window and detrending of :func:`scipy.signal.welch` / ``csd`` /
    ``coherence`` with their defaults (periodic Hann, half overlap, the mean removed per
    segment, no padding), each record's segments transformed once: ``(f, S_xx, S_yy, S_xy)``
    with ``S_xy = mean conj(X) Y`` in scipy's density scaling (one-sided).  scipy computes the
    three spectra of ``coherence`` and the two of ``H1 = S_xy / S_xx`` from five transforms
    of the same segments; the tests compare every spectrum with scipy's.
    """
    from numpy.lib.stride_tricks import sliding_window_view
    from scipy.signal import get_window

    step = nperseg - nperseg // 2
    win = get_window("hann", nperseg)
    segs = []
    for r in (x, y):
        seg = sliding_window_view(np.asarray(r, dtype=float), nperseg)[::step]
        seg = seg - seg.mean(axis=1, keepdims=True)
        segs.append(np.fft.rfft(seg * win, axis=1))
    X, Y = segs
    scale = 1.0 / (fs * float(win @ win))
    sxx = np.mean(np.abs(X) ** 2, axis=0) * scale
    syy = np.mean(np.abs(Y) ** 2, axis=0) * scale
    sxy = np.mean(np.conj(X) * Y, axis=0) * scale
    one = np.ones(sxx.size)
    one[1: sxx.size - (1 if nperseg % 2 == 0 else 0)] = 2.0  # one-sided: DC (and Nyquist) once
    return np.fft.rfftfreq(nperseg, 1.0 / fs), sxx * one, syy * one, sxy * one


def _quality(path: PathModel, v: np.ndarray, y: np.ndarray, P: np.ndarray, meas) -> dict:
    """The quality record of :attr:`PathModel.quality` (docs §10.3.1)."""
    fs = path.fs
    nper = int(min(1024, max(64, 2 ** int(math.log2(max(v.size // 8, 64))))))
    f, Suu, Syy, Suy = welch_pair(v, y, fs=fs, nperseg=nper)
    coh = np.abs(Suy) ** 2 / np.maximum(Suu * Syy, 1e-300)
    H1 = Suy / np.maximum(Suu, 1e-300)
    # the model on the Welch bins: its zero-padded DFT (the same sum as ``response``)
    Hm = (np.abs(np.fft.rfft(path.h, nper)) if nper >= path.n_taps
          else np.abs(path.response(f)))
    ok = (coh >= COHERENCE_MIN) & (np.abs(Hm / np.maximum(np.abs(H1), 1e-300) - 1.0)
                                   <= AGREEMENT)
    ok[0] = False  # DC: no excitation of a zero-mean record
    step = f[1] - f[0]
    trusted, i = [], 0
    while i < f.size:
        if ok[i]:
            j = i
            while j + 1 < f.size and ok[j + 1]:
                j += 1
            trusted.append([float(max(f[i] - step / 2, 0.0)), float(min(f[j] + step / 2,
                                                                         fs / 2))])
            i = j + 1
        else:
            i += 1
    edges = np.geomspace(f[1], fs / 2, 13)  # 12 log bands from the first Welch bin
    band_coh = []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        sel = (f >= lo) & (f < hi) if hi < fs / 2 else (f >= lo) & (f <= hi)
        band_coh.append(float(np.mean(coh[sel])) if sel.any() else float("nan"))
    q: dict = {"band_edges_hz": edges.tolist(), "coherence": band_coh,
               "coherence_min": COHERENCE_MIN, "agreement": AGREEMENT, "trusted_hz": trusted,
               "snr_min": PATH_SNR_MIN, "nperseg": nper}
    if meas is not None:
        fk, Hk, sk = meas
        Hh = path.response(fk)
        A = _rows(fk, path.n_taps, fs)
        n = fk.size
        # standard error of the complex response: sqrt(var Re + var Im)
        se = np.sqrt(np.maximum([np.trace(A[[i, i + n]] @ P @ A[[i, i + n]].T)
                                 for i in range(n)], 0.0))
        q.update({"harmonics_hz": np.asarray(fk).tolist(), "magnitude": np.abs(Hh).tolist(),
                  "phase_deg": np.degrees(np.angle(Hh)).tolist(),
                  "std_error": se.tolist(), "measurement_std": np.asarray(sk).tolist(),
                  "snr": (np.abs(Hh) / np.maximum(se, 1e-300)).tolist()})
    return q


def _with_response(path: PathModel, f0: float | None, n_harmonics: int) -> PathModel:
    if f0 is not None:
        ks = [k for k in range(1, n_harmonics + 1) if k * f0 < path.fs / 2]
        H = path.response(np.array(ks, dtype=float) * f0)
        path.info["magnitude"] = np.abs(H).tolist()
        path.info["phase_deg"] = np.degrees(np.angle(H)).tolist()
    return path


def path_report(path: PathModel) -> str:
    """A one-line fit and quality report of an identified path."""
    i = path.info
    line = (f"secondary path ({i.get('method', '?')}, {path.n_taps} taps at {path.fs:g} Hz): "
            f"fit {i.get('fit_percent', float('nan')):.2f} %, residual "
            f"{i.get('residual_rms', float('nan')):.4g}; first taps "
            f"{np.array2string(path.h[:3], precision=4)}")
    q = path.quality
    if q is not None:
        if q.get("snr"):
            line += "; SNR at " + ", ".join(
                f"{f:g} Hz {s:.3g}" for f, s in zip(q["harmonics_hz"], q["snr"], strict=True))
            line += f" (min {q['snr_min']:.3g})"
        band = q.get("trusted_hz", [])
        if band:
            line += (f"; trusted {band[0][0]:.4g}-{band[-1][1]:.4g} Hz in {len(band)} "
                     f"interval(s), peak gain there {path.trusted_peak_gain():.4g} (whole band "
                     f"{path.peak_gain():.4g})")
    return line
