"""Secondary-path identification: FIR model ``H_hat`` of voltage -> platform acceleration.

Spec §10.3: least squares (default) or LMS fit of an ``n_taps`` FIR from broadband excitation
(Gaussian white noise, std 10 V clipped at +-30 V, 20 000 samples, base at rest) through the
*nonlinear* plant, with a fit report.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from piezoavc.errors import require

__all__ = ["SecondaryPathEstimate", "identify_secondary_path"]


@dataclass(frozen=True, eq=False)
class SecondaryPathEstimate:
    """An identified FIR secondary path and its fit report.

    Attributes
    ----------
    h
        FIR taps, (m/s^2)/V, shape (n_taps,).
    method
        ``"ls"``, ``"lms"`` or ``"linear"`` (the linear model ``[1, -2, 1] n d33 / T^2``).
    fit_percent
        ``100 (1 - |e - H_hat u| / |e - mean(e)|)`` on the identification data (NRMSE fit).
    residual_rms
        RMS of the output residual, m/s^2.
    linear_fir
        The linear model's taps for comparison, (m/s^2)/V.
    info
        Excitation settings (std, clip, n_samples, seed).
    """

    h: np.ndarray
    method: str
    fit_percent: float
    residual_rms: float
    linear_fir: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)

    def report(self) -> str:
        """A short text fit report."""
        lin = self.linear_fir
        return (f"secondary path ({self.method}, {self.h.size} taps): fit {self.fit_percent:.2f} %,"
                f" residual {self.residual_rms:.4g} m/s^2; first taps "
                f"{np.array2string(self.h[:3], precision=4)} vs linear "
                f"{np.array2string(lin[:3], precision=4)}")

    def to_dict(self) -> dict[str, Any]:
        """Plain-data export."""
        return {"h": self.h.tolist(), "method": self.method, "fit_percent": self.fit_percent,
                "residual_rms": self.residual_rms, "info": dict(self.info)}


def _regressor(u: np.ndarray, n_taps: int) -> np.ndarray:
    n = u.size
    R = np.zeros((n, n_taps))
    for k in range(n_taps):
        R[k:, k] = u[: n - k]
    return R


def identify_secondary_path(
    plant,
    *,
    n_taps: int = 100,
    n_samples: int = 20_000,
    std: float = 10.0,
    clip: float = 30.0,
    method: Literal["ls", "lms", "linear"] = "ls",
    mu: float = 0.01,
    seed: int = 0,
) -> SecondaryPathEstimate:
    """Fit a FIR ``H_hat`` to a copy of ``plant`` driven by clipped Gaussian noise (spec §10.3).

    Parameters
    ----------
    plant
        A :class:`~piezoavc.simulation.plant.Plant`; a reset copy is used (base at rest).
    n_taps
        FIR length ``n_H`` (paper: 100).
    n_samples, std, clip
        Excitation: ``n_samples`` of N(0, std^2) volts clipped to +-clip.
    method
        ``"ls"`` least squares, ``"lms"`` normalised LMS (one pass, step ``mu``),
        ``"linear"`` the linear model (no data).
    mu
        NLMS step of ``method="lms"`` (-).
    seed
        Seed of the excitation.
    """
    require(int(n_taps) >= 3, "n_taps", n_taps, "an integer >= 3")
    require(int(n_samples) > 2 * int(n_taps), "n_samples", n_samples, f"> 2 n_taps = {2*n_taps}")
    require(method in ("ls", "lms", "linear"), "method", method, "'ls', 'lms' or 'linear'")
    n_taps = int(n_taps)
    lin = plant.linear_fir(n_taps)
    rng = np.random.default_rng(seed)
    u = np.clip(rng.normal(0.0, std, int(n_samples)), -clip, clip)
    p = plant.copy()
    p.reset()
    y = p.run(u)
    R = _regressor(u, n_taps)
    if method == "ls":
        h = np.linalg.lstsq(R, y, rcond=None)[0]
    elif method == "lms":
        h = np.zeros(n_taps)
        for k in range(u.size):
            r = R[k]
            e = y[k] - h @ r
            h += mu * e * r / (r @ r + 1e-12)
    else:
        h = lin.copy()
    res = y - R @ h
    fit = 100.0 * (1.0 - np.linalg.norm(res) / np.linalg.norm(y - y.mean()))
    return SecondaryPathEstimate(h=h, method=method, fit_percent=float(fit),
                                 residual_rms=float(np.sqrt(np.mean(res**2))), linear_fir=lin,
                                 info={"std": std, "clip": clip, "n_samples": int(n_samples),
                                       "seed": seed})
