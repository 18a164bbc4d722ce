"""Secondary-path models: what a user can measure of the path command -> error.

A controller is built from a :class:`PathModel` (an identified FIR at a sampling rate) and the
operating point, never from a simulator's internals.  The model answers the questions the
controllers ask of it:

* the FIR itself (A1's filtered reference ``r = H_hat * x``, docs §10.3);
* its frequency response at the harmonics of ``f0`` (step sizes that do not depend on the
  rate, :func:`normalised_step`);
* a real gain and a whole-sample delay ``G z^-D`` that match it at the harmonics
  (A2's real-gain adaptation, eq. 39, the A2-d variant of docs §10.4);
* how far it can be trusted: an identified model carries a quality record
  (:attr:`PathModel.quality`: coherence per band, the band where the model agrees with the
  data, the standard error and SNR at each controlled harmonic; docs §10.3.1), the step cap
  reads its peak gain only over that band (:meth:`PathModel.trusted_peak_gain`) and
  :meth:`PathModel.check_trusted` refuses a model that cannot be trusted at the harmonics.

And how it is identified (docs §10.3, §13.6): one function, :func:`identify_path`, for every
plant.  It asks the plant for a quiet copy (disturbance off: the paper plant's base at rest,
the rig's shaker off, on hardware the disturbance source switched off), drives it with
clipped Gaussian noise at the plant's safe excitation level and fits an ``n_taps`` FIR by
least squares (default) or one pass of normalised LMS.  The result is a :class:`PathModel`
with the fit report in its ``info`` (:func:`path_report` prints it on one line).

Units: the FIR maps the controller's command unit to the error unit (V -> m/s^2 on the paper
plant, DAC V -> ADC V on the rig).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from piezoavc.analysis.harmonics import db
from piezoavc.errors import ParameterError, PathError, require, require_positive
from piezoavc.lti import is_lti, sampling_rate, to_fir

__all__ = ["LOOP_MARGIN", "PATH_SNR_MIN", "PathModel", "PathStore", "identify_path", "loop_step_limit",
           "normalised_step", "path_report"]

PATH_SNR_MIN = 3.0 / math.sin(math.radians(60.0))
"""Smallest ``|H_hat(k f0)| / se_k`` accepted at a controlled harmonic (about 3.46).

``se_k`` is the standard error of the model's complex response there; a complex error of
``3 se_k`` turns the phase by at most ``asin(3 se_k / |H_hat|)``, which this bound keeps at
60 deg, inside the 90 deg an FxLMS update tolerates before it adapts the wrong way
(docs §10.3.1)."""

LOOP_MARGIN = 0.5
"""Gain margin of the default normalised step against the equivalent loop's limit
(:func:`loop_step_limit`): the step is at most this fraction of the largest stable one
(a factor 2, 6 dB, for the path error the model does not show; docs §10.3.2)."""


@dataclass(frozen=True, eq=False)
class PathModel:
    """A secondary-path FIR ``H_hat`` identified at sampling rate ``fs``.

    Parameters
    ----------
    h
        FIR taps, error unit per command unit, shape (n_taps,).  Tap ``k`` is the error
        ``k`` samples after the command (the controllers' convention: the error produced by
        ``u(n)`` is measured at ``n``, so a path with direct feedthrough has ``h[0] != 0``).
    fs
        Sampling rate the taps belong to, Hz.
    info
        Provenance (identification settings, fit report).
    """

    h: np.ndarray
    fs: float
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        h = np.ascontiguousarray(np.asarray(self.h, dtype=float).ravel())
        require(h.size >= 1 and bool(np.all(np.isfinite(h))) and bool(np.any(h != 0)), "h",
                f"{h.size} taps", "a non-empty, finite, non-zero FIR")
        h.setflags(write=False)
        object.__setattr__(self, "h", h)
        object.__setattr__(self, "fs", require_positive("fs", self.fs))

    def __repr__(self) -> str:
        """One line: taps, rate, the largest tap's index (the taps stay out of it)."""
        return (f"PathModel({self.h.size} taps at fs={self.fs:g} Hz, peak at tap "
                f"{int(np.argmax(np.abs(self.h)))}, {len(self.info)} info key(s))")

    @classmethod
    def from_fir(cls, h, fs: float, **info: Any) -> PathModel:
        """A path model from FIR taps (error unit per command unit) at ``fs`` Hz."""
        return cls(np.asarray(h, dtype=float), fs, dict(info))

    @classmethod
    def from_system(cls, system: Any, fs: float | None = None, *, n_taps: int | None = None,
                    method: str = "zoh", **info: Any) -> PathModel:
        """A path model from FIR taps or an LTI system, converted once with :func:`to_fir`.

        Parameters
        ----------
        system
            FIR taps (error unit per command unit); a :mod:`scipy.signal` ``dlti`` /
            ``lti`` / ``TransferFunction`` / ``StateSpace`` / ``ZerosPolesGain``; a
            python-control ``TransferFunction`` / ``StateSpace``; a ``(num, den)`` pair of
            discrete coefficients; or a :class:`PathModel` (returned after a rate check).
        fs
            Sampling rate of the model, Hz.  Default: the discrete system's ``1/dt``;
            required for continuous systems (discretised at ``fs`` with ``method``), FIR
            arrays and ``(num, den)`` pairs.  A discrete system's ``1/dt`` must equal it.
        n_taps
            Taps of the model: the impulse response's first ``n_taps`` samples for a
            system (default 100, the paper's ``n_H``, docs §10.3); an array is zero-padded
            or truncated to it (default: its own length).
        method
            Discretisation of a continuous system (``"zoh"``: the DAC's hold).
        **info
            Provenance stored in :attr:`info` (``method="given"`` and the source type are
            added).

        Returns
        -------
        PathModel
            The taps ``h[k]``: the error ``k`` samples after a unit command sample (the
            unit-sample convention of :func:`piezoavc.lti.to_fir`, not python-control's
            ``impulse_response / dt``).
        """
        if isinstance(system, PathModel):
            if fs is not None:
                system.check_rate(fs, what="path model")
            return system
        lti = is_lti(system) or (isinstance(system, tuple) and len(system) == 2)
        if fs is None:
            fs = sampling_rate(system)
            if fs is None:
                raise ParameterError(f"fs=None is invalid for a {type(system).__name__}: "
                                     "allowed the sampling rate in Hz (the model has no "
                                     "sampling interval of its own)")
        if lti and n_taps is None:
            n_taps = 100
        h = to_fir(system, n_taps=n_taps, fs=fs, method=method)
        meta = {"method": "given", "source": type(system).__name__, **info}
        return cls(h, fs, meta)

    @property
    def n_taps(self) -> int:
        """Number of taps."""
        return int(self.h.size)

    def response(self, f) -> np.ndarray:
        """Complex frequency response ``H_hat(e^{j 2 pi f / fs})`` at ``f`` (Hz)."""
        f = np.atleast_1d(np.asarray(f, dtype=float))
        k = np.arange(self.h.size)
        return np.exp(-2j * math.pi * np.outer(f, k) / self.fs) @ self.h

    def peak_gain(self, n_grid: int = 4096) -> float:
        """``max_f |H_hat(f)|`` over ``0 .. fs/2`` (from a zero-padded FFT)."""
        n = max(int(n_grid), 2 * self.h.size)
        return float(np.max(np.abs(np.fft.rfft(self.h, n))))

    @property
    def quality(self) -> dict[str, Any] | None:
        """The identification's quality record (``info["quality"]``), or None if not identified.

        Keys (plain data, kept by :meth:`to_dict` and ``path.json``): ``harmonics_hz``,
        ``magnitude``/``phase_deg`` (the model there), ``std_error`` (standard error of the
        model's complex response, error unit per command unit), ``snr`` (``|H_hat| /
        std_error``), ``measurement_std`` (spread of the multisine realisations), ``snr_min``;
        ``band_edges_hz`` and ``coherence`` (mean magnitude-squared coherence of the
        excitation record per band), ``trusted_hz`` (the intervals where the coherence is at
        least ``coherence_min`` and the model is within a factor ``1 +- agreement`` of the
        data's ``S_uy / S_uu``).  Docs §10.3.1.
        """
        q = self.info.get("quality")
        return q if isinstance(q, dict) else None

    def trusted_band(self) -> list[tuple[float, float]]:
        """The frequency intervals (Hz) where the model is trusted; all of ``0..fs/2`` without
        a quality record."""
        q = self.quality
        if q is None or "trusted_hz" not in q:
            return [(0.0, self.fs / 2)]
        return [(float(lo), float(hi)) for lo, hi in q["trusted_hz"]]

    def trusted_peak_gain(self, n_grid: int = 4096) -> float:
        """``max |H_hat(f)|`` over the trusted band and the measured harmonics.

        The step cap of :func:`normalised_step` bounds the per-sample loop gain through the
        path; a gain the model shows where the data do not support it (low coherence, or the
        model away from the data) is not the path's, and would crush the cap.  Without a
        quality record: :meth:`peak_gain`.
        """
        q = self.quality
        if q is None:
            return self.peak_gain(n_grid)
        n = max(int(n_grid), 2 * self.h.size)
        f = np.arange(n // 2 + 1) * self.fs / n
        mag = np.abs(np.fft.rfft(self.h, n))
        mask = np.zeros(f.size, dtype=bool)
        for lo, hi in self.trusted_band():
            mask |= (f >= lo) & (f <= hi)
        peaks = [float(mag[mask].max())] if mask.any() else []
        if q.get("harmonics_hz"):
            peaks.append(float(np.max(np.abs(self.response(q["harmonics_hz"])))))
        return max(peaks) if peaks else self.peak_gain(n_grid)

    def check_trusted(self, n_harmonics: int | None = None) -> None:
        """PathError naming the first controlled harmonic whose SNR is below the bound.

        ``n_harmonics``: the harmonics ``1..n_harmonics`` of the record are checked (default
        all).  A model without a quality record passes (nothing to check it by).
        """
        q = self.quality
        if q is None or not q.get("snr"):
            return
        bound = float(q.get("snr_min", PATH_SNR_MIN))
        n = len(q["snr"]) if n_harmonics is None else min(int(n_harmonics), len(q["snr"]))
        for k in range(n):
            snr = float(q["snr"][k])
            if not snr >= bound:
                raise PathError(
                    f"secondary path at harmonic {k + 1} ({q['harmonics_hz'][k]:g} Hz): SNR "
                    f"{snr:.3g} (|H| {q['magnitude'][k]:.3g} +- {q['std_error'][k]:.3g}) is "
                    f"below the allowed {bound:.3g} (3-sigma phase error <= 60 deg): raise "
                    "the excitation or the identification length")

    def gain_delay(self, f0: float, n_harmonics: int = 1) -> tuple[float, int]:
        """Real gain ``G`` and delay ``D`` (samples) with ``G z^-D`` closest to the path.

        The pair minimises the phase misfit ``sum_k |H_k|^2 |wrap(arg H_k - arg G +
        k w0 T D)|^2`` over the harmonics ``k = 1..n_harmonics`` below Nyquist, over
        ``D = 0 .. n_taps - 1`` and the sign of ``G``; ``|G| = |H_hat(f0)|``.  Several
        harmonics make the delay unique (one harmonic fixes it only modulo a period).

        Delays that fit equally well (``D`` and ``D + m fs / gcd(f0, fs)`` give the same phase
        at every harmonic) are resolved to the smallest.

        Returns
        -------
        G : float
            Error unit per command unit (signed).
        D : int
            Delay, samples.
        """
        f0 = require_positive("f0", f0)
        ks = np.arange(1, max(1, int(n_harmonics)) + 1)
        ks = ks[ks * f0 < self.fs / 2]
        require(ks.size >= 1, "f0", f0, f"< fs/2 = {self.fs / 2:g} Hz")
        H = self.response(ks * f0)
        w0T = 2 * math.pi * f0 / self.fs
        D = np.arange(self.h.size)[:, None]
        best = (math.inf, 0, 1.0)
        for sign in (1.0, -1.0):
            ph = np.angle(H)[None, :] - (0.0 if sign > 0 else math.pi) + ks[None, :] * w0T * D
            mis = np.sum(np.abs(H) ** 2 * np.angle(np.exp(1j * ph)) ** 2, axis=1)
            i = int(np.flatnonzero(mis <= mis.min() + 1e-9 * (1.0 + mis.min()))[0])
            if not math.isfinite(best[0]) or mis[i] < best[0] - 1e-9 * (1.0 + best[0]):
                best = (float(mis[i]), i, sign)
        return best[2] * float(abs(H[0])), int(best[1])

    def check_rate(self, fs: float, *, what: str = "controller") -> None:
        """ParameterError unless ``fs`` equals this model's rate."""
        if abs(float(fs) - self.fs) > 1e-9 * self.fs:
            raise ParameterError(f"fs={float(fs):g} is invalid: the {what} was built for a "
                                 f"path identified at fs={self.fs:g} Hz; allowed {self.fs:g}")

    def to_dict(self) -> dict[str, Any]:
        """Plain-data export."""
        return {"h": self.h.tolist(), "fs": self.fs,
                "info": {k: v for k, v in self.info.items()
                         if isinstance(v, (int, float, str, bool, list, dict))}}


class PathStore:
    """Paths identified once per operating point and shared by the runs there (docs/runs.md).

    A study runs several controllers, step sizes and seeds at one plant and operating point;
    the secondary path they identify is the same measurement each time.  A store holds the
    paths of *one* such point: identified on the first request for a ``(n_taps, method)``
    with the store's own ``seed`` (not the run's, so the path does not depend on which run
    asked first: the identification's excitation and the quiet plant's noise both come from
    ``seed``, docs §10.3) and handed to every later run as an independent copy.  A path
    identified through a linearising pre-inverse (INV) depends on that run's inverse and is
    never stored.

    Parameters
    ----------
    key
        What the paths belong to (the plant and operating point; a
        :meth:`piezoavc.runs.RunPlan.point_key`); part of the ``repr`` and of every path's
        ``info["store"]``.
    seed
        Seed of the identification of every path in the store.
    """

    def __init__(self, key: str, seed: int) -> None:
        self.key = str(key)
        self.seed = int(seed)
        self.identified = 0
        """How many identifications the store ran (one per distinct ``(n_taps, method)``)."""
        self._paths: dict[tuple[int, str], PathModel] = {}

    def get(self, n_taps: int, method: str,
            identify: Callable[..., PathModel]) -> PathModel:
        """The stored path of ``(n_taps, method)``, identified by ``identify(n_taps=,
        method=, seed=, linearise=None)`` on the first request; a copy each time."""
        k = (int(n_taps), str(method))
        if k not in self._paths:
            path = identify(n_taps=k[0], method=k[1], seed=self.seed, linearise=None)
            path.info["store"] = {"key": self.key, "seed": self.seed}
            self._paths[k] = path
            self.identified += 1
        return copy.deepcopy(self._paths[k])

    def __repr__(self) -> str:
        return (f"PathStore(key={self.key[:12]}, seed={self.seed}, "
                f"paths={sorted(self._paths)})")


def normalised_step(path: PathModel, f0: float, *, fs: float, time_constant: float,
                    margin: float = 0.5, share: float = 1.0) -> tuple[float, dict[str, float]]:
    """The normalised FxLMS step ``mu_bar`` for a convergence time constant (rate-invariant).

    Notes
    -----
    With ``mu = mu_bar / |r|^2`` (``|r|^2`` over the ``n_W`` window) and a sinusoidal
    reference at ``f0``, averaging the update over a period gives, for the complex gain ``W``
    of the filter at ``f0``, ``Delta W = -mu_bar E / (2 R)`` per sample with ``R = H_hat X``
    the filtered-reference phasor.  The error phasor ``E = D + H X W`` then obeys
    ``E(n+1) = (1 - mu_bar H / (2 H_hat)) E(n)``: with an exact model the error decays with
    the time constant ``tau = 2 / (mu_bar fs)`` seconds, so ``mu_bar = 2 / (tau fs)`` keeps the
    convergence *time* constant when the rate changes (docs §10.3).

    That average hides the per-sample loop: the update at sample ``n`` changes the command at
    ``n + 1`` by about ``mu_bar e / |R|``, which reaches the error through the whole path,
    up to ``max_f |H_hat|``.  For a path with direct feedthrough (the paper plant's second
    difference, peak ``4 |d delta/du| fs^2`` against ``w0^2 |d delta/du|`` at f0) that
    instantaneous loop gain grows like ``mu_bar / (w0 T)^2`` and the loop diverges at low
    ``f0 / fs`` whatever the time constant.  The step is therefore also capped at
    ``margin |H_hat(f0)| / max_f |H_hat|``, and at :data:`LOOP_MARGIN` times the limit of
    the equivalent linear loop (:func:`loop_step_limit`, docs §10.3.2), which is the lower
    of the two where the path peaks far below ``fs / 2``.

    A reference of several lines (A2's generator) shares the normalisation: with ``s`` the
    fraction of ``|r|^2`` in the f0 line the f0 error decays as ``(1 - s mu_bar / 2)``, so
    ``tau = 2 / (s mu_bar fs)`` and ``mu_bar = 2 / (s tau fs)`` (``share = s``; 1 for a
    sinusoidal reference).  Measured (docs §10.11): the f0 line's fitted time constant is
    within 2x of ``tau_s`` for A1, A2 and INV across the operating envelope.

    Returns
    -------
    mu_bar : float
        The normalised step (-).
    info : dict
        ``mu_time`` (from the time constant), ``mu_cap`` (the per-sample stability cap),
        ``mu_loop`` (:data:`LOOP_MARGIN` times the loop limit), the resulting time constant
        of the f0 line ``tau_s`` (s), ``share``, ``cap_binds`` (a stability bound, not the
        time constant, set the step) and ``stability_bound`` (``"peak"`` or ``"loop"``,
        the lower of the two).
    """
    require_positive("time_constant", time_constant)
    require(0 < margin <= 2, "margin", margin, "0 < margin <= 2")
    require(0 < share <= 1, "share", share, "0 < share <= 1 (f0's fraction of |r|^2)")
    mu_time = 2.0 / (time_constant * fs * share)
    h0 = float(abs(path.response(f0)[0]))
    mu_cap = margin * h0 / path.trusted_peak_gain()
    mu_loop = LOOP_MARGIN * loop_step_limit(path, f0, share=share)
    mu = min(mu_time, mu_cap, mu_loop)
    bound = "loop" if mu_loop < mu_cap else "peak"
    return mu, {"mu_time": mu_time, "mu_cap": mu_cap, "mu_loop": mu_loop,
                "tau_s": 2.0 / (mu * fs * share), "share": float(share),
                "cap_binds": bool(min(mu_cap, mu_loop) < mu_time),
                "stability_bound": bound}


def loop_step_limit(path: PathModel, f0: float, *, share: float = 1.0,
                    model: complex | None = None) -> float:
    """The largest normalised step ``mu_bar`` for which FxLMS at ``f0`` is a stable loop on
    the path (docs §10.3.2).

    With a sinusoidal reference the FxLMS filter is a linear time-invariant feedback from the
    error to the command (Glover 1977; Elliott, *Signal Processing for Active Control*,
    §3.3): averaging ``sum_i r(m - i) x(n - i)`` over a window of whole half periods,

        u(n) = -kappa sum_{k >= 1} cos(w0 k - phi) e(n - k),   kappa = share mu_bar / |H_hat(f0)|,

    ``phi`` the phase of the model at ``f0``: a resonator at ``f0``, ``-kappa G(z)`` with
    ``G(z) = (cos(w0 - phi) z^-1 - cos(phi) z^-2) / (1 - 2 cos(w0) z^-1 + z^-2)``.  The
    closed loop ``e = d / (1 + kappa H(z) G(z))`` has the characteristic polynomial
    ``D(q) + kappa H(q) N(q)`` in ``q = z^-1`` (``N``, ``D`` the numerator and denominator of
    ``G``; ``H`` the path, here its model).  At ``kappa = 0`` its poles are the resonator's,
    on the unit circle at ``+-w0``, and a model with the right phase moves them inward; the
    limit is the smallest ``kappa > 0`` at which a pole reaches ``|z| = 1`` elsewhere: on the
    circle ``q = e^{-jw}``, ``kappa(w) = -D / (H N)`` must be real and positive, i.e. where
    ``Im g(w) = 0`` and ``Re g(w) > 0`` for ``g = -D conj(H N)`` (``kappa = Re g / |H N|^2``),
    away from the trivial root at ``w0``.

    The per-sample cap ``|H_hat(f0)| / max |H_hat|`` of :func:`normalised_step` bounds the
    loop where the path peaks near ``fs / 2`` (a factor about 4 below this limit on the paper
    plant's second difference); where it peaks far below ``fs / 2`` at a high rate (the rig's
    900 Hz at fs = 20 kHz, f0 = 40 Hz) the resonator's skirt, whose gain falls only as
    ``1 / (tau 2 pi |f - f0|)`` whatever the rate, meets that peak first, and this limit is
    the lower one.

    Parameters
    ----------
    path
        The path (its FIR stands for the plant in the loop).
    f0
        Reference frequency, Hz.
    share
        The f0 line's fraction of ``|r|^2`` (A2's multi-line reference; 1 for a sinusoid).
        The other lines' resonators are left out (an approximation for A2).
    model
        The controller's model response at ``f0`` (default the path's own).

    Returns
    -------
    float
        ``mu_bar`` at the stability limit (inf when no positive crossing exists).
    """
    require_positive("f0", f0)
    require(0 < share <= 1, "share", share, "0 < share <= 1 (f0's fraction of |r|^2)")
    h = np.asarray(path.h, dtype=float)
    w0 = 2.0 * math.pi * float(f0) / path.fs
    h0 = complex(np.ravel(path.response(f0))[0]) if model is None else complex(model)
    a, phi = abs(h0), math.atan2(h0.imag, h0.real)
    if not a > 0:
        return math.inf
    n = 1 << max(15, int(math.ceil(math.log2(128.0 * path.fs / float(f0)))))
    d = np.zeros(h.size + 2)
    d[:3] = (1.0, -2.0 * math.cos(w0), 1.0)
    hn = np.convolve(h, (0.0, math.cos(w0 - phi), -math.cos(phi)))
    D, HN = np.fft.rfft(d, n), np.fft.rfft(hn, n)  # at q = exp(-j w), w = 2 pi k / n
    g = -D * np.conj(HN)
    hn2 = np.abs(HN) ** 2
    w = 2.0 * math.pi * np.arange(D.size) / n
    im = g.imag
    i = np.nonzero(im[:-1] * im[1:] < 0)[0]  # Im g changes sign between w[i] and w[i+1]
    t = im[i] / (im[i] - im[i + 1])
    wc = w[i] + t * (w[i + 1] - w[i])
    re = g.real[i] + t * (g.real[i + 1] - g.real[i])
    k2 = hn2[i] + t * (hn2[i + 1] - hn2[i])
    keep = (re > 0) & (np.abs(wc - w0) > 2.0 * (w[1] - w[0])) & (k2 > 0)
    kappas = list(re[keep] / k2[keep])
    for j in (0, D.size - 1):  # real poles crossing at z = +1 or z = -1
        if g[j].real > 0 and hn2[j] > 0:
            kappas.append(float(g[j].real / hn2[j]))
    if not kappas:
        return math.inf
    return float(min(kappas)) * a / float(share)


# ------------------------------------------------------------------ identification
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


def _fft_length(n: int) -> int:
    """A power of two >= ``2 n - 1``: a linear (not circular) correlation of two records."""
    return 1 << max(1, 2 * n - 2).bit_length()


def _lag_products(A: np.ndarray, B: np.ndarray, n: int) -> np.ndarray:
    """``c_d = sum_m a_{m+d} b_m`` for ``d = 0..n-1`` from the records' real FFTs.

    ``A``, ``B`` of length :func:`_fft_length`: the zero and positive lags of
    ``scipy.signal.correlate(a, b, "full")``, its test oracle.  numpy's FFT instead of
    scipy.signal's, whose import alone is 1.3 s of a command's start-up (issue 24).
    """
    return np.fft.irfft(A * np.conj(B), 2 * (A.size - 1))[:n]


def _normal_equations(v: np.ndarray, y: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``(R^T R, R^T y)`` of the Toeplitz regressor ``R[k, i] = v[k - i]`` without forming ``R``.

    ``R^T R`` is Toeplitz but for the start of the record: ``(R^T R)_{i, i+d} = r_d -
    sum_{t<i} w_t w_{t+d}`` with ``r_d = sum_m v_{m+d} v_m`` the autocorrelation and ``w`` the
    record reversed (the rows the shifted column loses at the end).  The correlations come
    from FFTs (:func:`_lag_products`), the corrections from one cumulative sum: O(N log
    N + n^2) instead of the O(N n^2) of ``R.T @ R`` (the dense product is the oracle in the
    tests).  Needs ``N >= 2 n``.
    """
    from numpy.lib.stride_tricks import sliding_window_view

    V = np.fft.rfft(v, _fft_length(v.size))
    r = _lag_products(V, V, n)
    b = _lag_products(np.fft.rfft(y, _fft_length(v.size)), V, n)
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

    step = nperseg - nperseg // 2
    win = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(nperseg) / nperseg)  # periodic Hann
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
