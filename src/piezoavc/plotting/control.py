"""Figures of the control studies (Figs 14-15 of the paper and more).

``plot_*(res, ax=None)`` draw into ``ax`` or, without one, into a new pyplot figure of the
user's backend; :func:`save_control_figures` writes files through :mod:`.style` (no backend).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from piezoavc.analysis.harmonics import db
from piezoavc.plotting.style import label, new_figure, save, subplots

__all__ = ["plot_error_envelope", "plot_error_spectrum", "plot_phi", "plot_weights",
           "save_control_figures"]


def _spec_db(e: np.ndarray, fs: float, ref: float) -> tuple[np.ndarray, np.ndarray]:
    from piezoavc.analysis.harmonics import db, spectrum_amplitude

    f, X = spectrum_amplitude(e, fs)
    return f, db(X, ref)


def plot_error_spectrum(res, ax=None):
    """Error spectrum, control off and on (frozen steady state), dB re the off fundamental."""
    if ax is None:
        _, ax = subplots(figsize=(7, 3.5))
    n = res.n_measure
    f, off = _spec_db(res.e_off[-n:], res.fs, res.reference)
    _, on = _spec_db(res.e[-n:], res.fs, res.reference)
    ax.plot(f, off, lw=0.8, label="control off", color="0.5")
    ax.plot(f, on, lw=0.8, label=f"{res.controller} (frozen)")
    ax.set_ylim(max(min(on.min(), -150), -300) - 5, 10)
    ax.set_xlabel(label("frequency", "frequency"))
    ax.set_ylabel(label("level", "level"))
    ax.set_title(f"{res.controller}: error spectrum ({res.info.get('interpolation')})")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return ax


def plot_weights(res, ax=None):
    """FIR weights ``w`` (top) and their magnitude spectrum (bottom), paper Fig. 15."""
    if ax is None:
        _, ax = subplots(2, 1, figsize=(7, 5))
    w = res.weights
    ax[0].plot(np.arange(w.size), w, ".-", lw=0.8)
    ax[0].set_xlabel("tap")
    ax[0].set_ylabel(label("w", "weights"))
    ax[0].set_title(f"{res.controller}: control filter weights")
    W = np.abs(np.fft.rfft(w, 4096))
    f = np.fft.rfftfreq(4096, 1 / res.fs)
    ax[1].plot(f, db(np.maximum(W, 1e-300 + W.max() * 1e-15), W.max()))
    ax[1].set_xlabel(label("frequency", "frequency"))
    ax[1].set_ylabel("|W| (dB re max)")
    for k in range(1, 8):
        ax[1].axvline(k * res.f0, color="0.8", lw=0.5)
    ax[1].grid(alpha=0.3)
    return ax


def plot_error_envelope(results: Mapping[str, object], ax=None):
    """Error envelope (max |e| per 50-sample block) vs time for several runs."""
    if ax is None:
        _, ax = subplots(figsize=(7, 3.5))
    for name, res in results.items():
        e = res.e
        B = 50
        nb = e.size // B
        env = np.max(np.abs(e[: nb * B].reshape(nb, B)), axis=1)
        t = (np.arange(nb) + 0.5) * B / res.fs
        ax.semilogy(t, np.maximum(env, 1e-16), lw=0.8, label=name)
        ax.axvline(res.n_adapt / res.fs, color="0.7", lw=0.5)
    ax.set_xlabel(label("time", "time_s"))
    ax.set_ylabel(label("max |e| per block", "acceleration"))
    ax.set_title("error envelope (vertical line: weights frozen)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return ax


def plot_phi(res, ax=None):
    """``|Phi|`` map of controller H: sensitivity of error harmonic n to gain k, dB."""
    if ax is None:
        _, ax = subplots(figsize=(5, 3.5))
    phi = res.phi
    img = ax.imshow(db(np.maximum(phi, 1e-12), 1.0), aspect="auto", origin="lower",
                    cmap="viridis")
    ax.set_xlabel("error harmonic n")
    ax.set_ylabel("control harmonic k")
    ax.set_yticks(range(phi.shape[0]), [str(k + 1) for k in range(phi.shape[0])])
    ax.set_xticks(range(phi.shape[1]), [str(n) for n in range(phi.shape[1])])  # n = 0 is DC
    ax.set_title("H: |Φ| (dB re 1 (m/s²)/V)")
    ax.figure.colorbar(img, ax=ax, label="|Φ| (dB re 1 (m/s²)/V)")
    return ax


def save_control_figures(results: Mapping[str, object], out: Path, *,
                         prefix: str = "") -> list[str]:
    """Write the control figures for ``results`` (name -> SimulationResult) into ``out``.

    Returns the file names (their suffix follows :func:`piezoavc.plotting.style.save`'s format).
    """
    out = Path(out)
    names: list[str] = []
    fig, axes = new_figure(len(results), 1, figsize=(7, 2.8 * len(results)), squeeze=False)
    for ax, res in zip(axes[:, 0], results.values(), strict=True):
        plot_error_spectrum(res, ax=ax)
    names.append(save(fig, out / f"{prefix}fig14_error_spectra.png"))
    fx = {k: r for k, r in results.items() if getattr(r, "weights", None) is not None}
    if fx:
        fig, axes = new_figure(2, len(fx), figsize=(5 * len(fx), 5), squeeze=False)
        for j, res in enumerate(fx.values()):
            plot_weights(res, ax=axes[:, j])
        names.append(save(fig, out / f"{prefix}fig15_weights.png"))
    fig, ax = new_figure(figsize=(7, 3.5))
    plot_error_envelope(results, ax=ax)
    names.append(save(fig, out / f"{prefix}error_envelope.png"))
    for res in results.values():
        if getattr(res, "phi", None) is not None:
            fig, ax = new_figure(figsize=(5, 3.5))
            plot_phi(res, ax=ax)
            names.append(save(fig, out / f"{prefix}phi_{res.controller}.png"))
    return names
