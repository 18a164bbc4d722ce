"""Figures of the control studies (Figs 14-15 of the paper and more).

``plot_*(res, ax=None)`` draw into ``ax`` or, without one, into a new pyplot figure of the
user's backend; :func:`save_control_figures` writes files through :mod:`.style` (no backend).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from piezoavc.analysis.harmonics import db, spectrum_amplitude
from piezoavc.plotting.style import (
    UNITS,
    caption,
    folded_harmonics_note,
    label,
    level_range,
    new_figure,
    save,
    subplots,
)

__all__ = ["plot_error_envelope", "plot_error_spectrum", "plot_phi", "plot_weights",
           "control_figure_jobs", "save_control_figures", "spectrum_caption"]


def _spec_db(e: np.ndarray, fs: float, ref: float) -> tuple[np.ndarray, np.ndarray]:
    f, X = spectrum_amplitude(e, fs)
    return f, db(X, ref)


def _plant(res) -> str:
    return res.info.get("plant_description") or "plant"


def _error_unit(res) -> str:
    if res.info.get("error_unit"):
        return res.info["error_unit"]
    return UNITS["adc"] if _plant(res) == "virtual rig" else UNITS["acceleration"]


def _spectra(res) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = res.n_measure
    f, off = _spec_db(res.e_off[-n:], res.fs, res.reference)
    _, on = _spec_db(res.e[-n:], res.fs, res.reference)
    return f, off, on


def spectrum_caption(results: Mapping[str, object]) -> str:
    """What a reader of the error spectra asks: the clipped range and the lines between."""
    res = next(iter(results.values()))
    levels = [x for r in results.values() for x in _spectra(r)[1:]]
    lo = min(level_range(*_spectra(r)[1:])[0] for r in results.values())
    bottom = min(float(np.min(x)) for x in levels)
    clipped = (f"levels below {lo:g} dB (down to {bottom:.0f} dB) are drawn at the bottom "
               "edge. " if bottom < lo else "")
    return (f"Frozen weights, the last {res.n_measure / res.fs:g} s; {clipped}"
            + folded_harmonics_note(res.f0, res.fs))


def plot_error_spectrum(res, ax=None):
    """Error spectrum, control off and on (frozen steady state), dB re the off fundamental.

    The level axis spans the useful range (:func:`~piezoavc.plotting.style.level_range`);
    lines below it are drawn at its bottom edge.
    """
    if ax is None:
        _, ax = subplots(figsize=(7, 3.5))
    f, off, on = _spectra(res)
    lo, hi = level_range(off, on)
    ax.plot(f, np.maximum(off, lo), lw=0.8, label="control off", color="0.5")
    ax.plot(f, np.maximum(on, lo), lw=0.8, label=f"{res.controller} (frozen)")
    ax.set_ylim(lo - 2, hi)
    ax.set_xlim(0, res.fs / 2)
    ax.set_xlabel(label("frequency", "frequency"))
    ax.set_ylabel(label("level", "level"))
    ax.set_title(f"{res.controller} on the {_plant(res)}: error spectrum", fontsize=10)
    ax.legend(fontsize=8, loc="upper right")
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
    ax[0].set_title(f"{res.controller} on the {_plant(res)}: control filter weights",
                    fontsize=10)
    W = np.abs(np.fft.rfft(w, 4096))
    f = np.fft.rfftfreq(4096, 1 / res.fs)
    ax[1].plot(f, db(np.maximum(W, 1e-300 + W.max() * 1e-15), W.max()))
    ax[1].set_xlabel(label("frequency", "frequency"))
    ax[1].set_ylabel("|W| (dB re max)")
    for k in range(1, int(res.fs / 2 // res.f0) + 1):
        ax[1].axvline(k * res.f0, color="0.75", lw=0.6, ls=":")
    ax[1].set_xlim(0, res.fs / 2)
    ax[1].set_title(f"frequency response (dotted: harmonics of f0 = {res.f0:g} Hz)",
                    fontsize=9)
    ax[1].grid(alpha=0.3)
    return ax


def plot_error_envelope(results: Mapping[str, object], ax=None):
    """Error envelope (max |e| per 50-sample block) vs time for several runs.

    A streamed run (``res.kept == "levels"``) draws the envelope it kept (max |e| per
    ``res.envelope_block`` samples).
    """
    if ax is None:
        _, ax = subplots(figsize=(7, 3.5))
    blocks = set()
    for name, res in results.items():
        if getattr(res, "envelope", None) is not None:
            env, B = res.envelope, int(res.envelope_block)
            nb = env.size
        else:
            e = res.e
            B = 50
            nb = e.size // B
            env = np.max(np.abs(e[: nb * B].reshape(nb, B)), axis=1)
        blocks.add(B)
        t = (np.arange(nb) + 0.5) * B / res.fs
        ax.semilogy(t, np.maximum(env, 1e-16), lw=0.8, label=name)
        ax.axvline(res.n_adapt / res.fs, color="0.7", lw=0.5)
    res = next(iter(results.values()))
    ax.set_xlabel(label("time", "time_s"))
    per = ", ".join(str(b) for b in sorted(blocks))
    ax.set_ylabel(f"max |e| per {per} samples ({_error_unit(res)})")
    ax.set_title(f"error envelope on the {_plant(res)} (vertical line: weights frozen)",
                 fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return ax


def plot_phi(res, ax=None, *, span_db: float = 80.0):
    """``|Phi|`` map of controller H: sensitivity of error harmonic n to gain k, dB.

    The colour scale spans ``span_db`` below the largest entry; smaller entries (the DC
    column, couplings the plant does not make) take the bottom colour.
    """
    if ax is None:
        _, ax = subplots(figsize=(5, 3.5))
    phi = db(np.maximum(res.phi, 1e-300), 1.0)
    top = float(np.max(phi))
    img = ax.imshow(phi, aspect="auto", origin="lower", cmap="viridis",
                    vmin=top - span_db, vmax=top)
    ax.grid(False)  # grid lines at the ticks would cut every cell in half
    ax.set_xlabel("error harmonic n (0: DC)")
    ax.set_ylabel("control harmonic k")
    ax.set_yticks(range(phi.shape[0]), [str(k + 1) for k in range(phi.shape[0])])
    ax.set_xticks(range(phi.shape[1]), [str(n) for n in range(phi.shape[1])])  # n = 0 is DC
    ax.set_title("H: sensitivity |Φ| of error harmonic n to control harmonic k", fontsize=9)
    ax.figure.colorbar(img, ax=ax, extend="min",
                       label=f"|Φ| (dB re 1 ({_error_unit(res)})/V)")
    return ax


def save_control_figures(results: Mapping[str, object], out: Path, *,
                         prefix: str = "") -> list[str]:
    """Write the control figures for ``results`` (name -> SimulationResult) into ``out``.

    Returns the file names (their suffix follows :func:`piezoavc.plotting.style.save`'s format).
    """
    return [name for fn, args in control_figure_jobs(results, out, prefix=prefix)
            for name in fn(*args)]


def control_figure_jobs(results: Mapping[str, object], out: Path, *,
                        prefix: str = "") -> list[tuple]:
    """The figures of :func:`save_control_figures` as separate jobs ``(function, args)``.

    For :class:`piezoavc.plotting.parallel.FigureWorker`: each job writes one figure and
    returns its name.
    """
    results = dict(results)
    out = Path(out)
    jobs: list[tuple] = [(_save_control_figure, ("spectra", results, out, prefix, None))]
    if any(getattr(r, "weights", None) is not None for r in results.values()):
        jobs.append((_save_control_figure, ("weights", results, out, prefix, None)))
    jobs.append((_save_control_figure, ("envelope", results, out, prefix, None)))
    for name, res in results.items():
        if getattr(res, "phi", None) is not None:
            jobs.append((_save_control_figure, ("phi", {name: res}, out, prefix, name)))
    return jobs


def _save_control_figure(kind: str, results: dict, out: Path, prefix: str,
                         name: str | None) -> list[str]:
    """One figure of :func:`control_figure_jobs`; returns ``[file name]``."""
    if kind == "spectra":
        fig, axes = new_figure(len(results), 1, figsize=(7, 2.8 * len(results)), squeeze=False)
        for ax, res in zip(axes[:, 0], results.values(), strict=True):
            plot_error_spectrum(res, ax=ax)
        caption(fig, spectrum_caption(results))
        return [save(fig, out / f"{prefix}fig14_error_spectra.png")]
    if kind == "weights":
        fx = {k: r for k, r in results.items() if getattr(r, "weights", None) is not None}
        fig, axes = new_figure(2, len(fx), figsize=(5 * len(fx), 5), squeeze=False)
        for j, res in enumerate(fx.values()):
            plot_weights(res, ax=axes[:, j])
        return [save(fig, out / f"{prefix}fig15_weights.png")]
    if kind == "envelope":
        fig, ax = new_figure(figsize=(7, 3.5))
        plot_error_envelope(results, ax=ax)
        return [save(fig, out / f"{prefix}error_envelope.png")]
    res = results[name]
    fig, ax = new_figure(figsize=(5, 3.5))
    plot_phi(res, ax=ax)
    return [save(fig, out / f"{prefix}phi_{res.controller}.png")]
