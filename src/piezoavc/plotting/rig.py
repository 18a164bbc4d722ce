"""Figures of the rig experiment (the paper's Figs 16-17) and of real-time runs."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from piezoavc.plotting.style import label, new_figure, subplots

__all__ = ["plot_experiment", "plot_run_log"]


def _spec_dbv(e: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray]:
    from piezoavc.analysis.harmonics import db, spectrum_amplitude

    f, X = spectrum_amplitude(e, fs)
    return f, db(X, 1.0)


def plot_experiment(runs: Mapping[str, object], *, fs: float = 2500.0, f0: float = 150.0,
                    fmax: float = 1000.0):
    """Error spectra control off / on (frozen), one panel per controller (Fig 17), dBV at ADC.

    ``runs`` maps a controller name to its
    :class:`~piezoavc.simulation.result.SimulationResult` on the rig.
    Returns a pyplot-free :class:`matplotlib.figure.Figure` (write it with
    :func:`piezoavc.plotting.style.save` or ``fig.savefig``).
    """
    n = len(runs)
    fig, axes = new_figure(n, 1, figsize=(7, 2.6 * n), sharex=True, squeeze=False)
    for ax, (name, r) in zip(axes[:, 0], runs.items(), strict=True):
        f, off = _spec_dbv(r.e_off[-r.n_measure:], fs)
        _, on = _spec_dbv(r.e[-r.n_measure:], fs)
        ax.plot(f, off, lw=0.8, color="0.55", label="control off")
        ax.plot(f, on, lw=0.8, label=f"{name} (frozen)")
        att = r.harmonic_attenuation_db
        ax.set_title(f"{name}, seed {r.info.get('seed', 0)}: attenuation " + ", ".join(
            f"{f0 * (k + 1):g} Hz {a:.1f} dB" for k, a in enumerate(att)), fontsize=9)
        ax.set_ylabel(label("level", "dbv"))
        ax.set_xlim(0, fmax)
        ax.set_ylim(-130, 0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    axes[-1, 0].set_xlabel(label("frequency", "frequency"))
    fig.tight_layout()
    return fig


def plot_run_log(log, ax=None):
    """Error and command of a real-time run against time."""
    if ax is None:
        _, ax = subplots(figsize=(7, 3))
    fs = float(log.info.get("fs", 2500.0))
    t = np.arange(log.e.size) / fs
    ax.plot(t, log.u, lw=0.5, color="C1", label="u (V at the DAC)")
    ax.plot(t, log.e, lw=0.5, color="C0", label="e (V at the ADC)")  # in front
    ax.set_xlabel(label("time", "time_s"))
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return ax
