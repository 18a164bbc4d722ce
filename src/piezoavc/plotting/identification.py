"""Figures of the identification: measured vs model loops (Figs 6-8) and residuals."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from piezoavc.plotting.style import label, new_figure, save, subplots

__all__ = ["plot_fit", "save_fit_figures"]


def plot_fit(result: Any, ax: Any = None) -> Any:
    """Measured vs model P-E loop of a Preisach/FORC fit, or displacement-field for a stack fit."""
    if ax is None:
        _, ax = subplots(figsize=(5.5, 4.2))
    s = result.signals

    def closed(a):  # one period: join its end to its start so the loop has no gap
        a = np.asarray(a)
        return np.append(a, a[:1]) if result.kind != "forc" else a

    if result.kind == "stack":
        ax.plot(s["field"] * 1e-5, s["displacement"] * 1e6, ".", ms=3, label="measured")
        ax.plot(closed(s["field"]) * 1e-5, closed(s["model"]) * 1e6, "-",
                label="nonlinear model")
        ax.plot(closed(s["field"]) * 1e-5, closed(s["linear"]) * 1e6, "--",
                label="linear model (eq. 11)")
        ax.set_ylabel(label("displacement, mean removed", "displacement_um"))
    else:
        ax.plot(s["field"] * 1e-5, s["polarization"] * 1e3, ".", ms=3, label="measured")
        ax.plot(closed(s["field"]) * 1e-5, closed(s["model"]) * 1e3, "-",
                label=f"{result.kind} model")
        ax.set_ylabel(label("polarization, mean removed", "polarization"))
    ax.set_xlabel(label("field $E_3$", "field"))
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(f"{result.kind} fit: NRMSE {result.nrmse:.2%}")
    return ax


def _save(fig: Any, path: Path) -> str:
    return save(fig, path)


def save_fit_figures(result: Any, out: str | Path, *, period: float | None = None) -> list[str]:
    """Write the report figures of ``result`` into ``out``; returns the file names.

    Preisach/FORC: ``pe_loop.png`` (Fig 6) and ``residuals.png``.  Stack:
    ``displacement_field.png`` (Fig 7), ``displacement_time.png`` (Fig 8, linear and
    nonlinear model) and ``residuals.png``.
    """
    out = Path(out)
    names: list[str] = []
    s = result.signals
    m = s["field"].size
    t = np.arange(m) * (period / m if period else 1.0)
    t_label = label("time", "time_ms") if period else "sample"
    t_scale = 1e3 if period else 1.0
    fig, ax = new_figure(figsize=(5.5, 4.2))
    plot_fit(result, ax=ax)
    name = "displacement_field.png" if result.kind == "stack" else "pe_loop.png"
    names.append(_save(fig, out / name))
    if result.kind == "stack":
        fig, ax = new_figure(figsize=(6.5, 4.0))
        ax.plot(t * t_scale, s["displacement"] * 1e6, ".", ms=3, label="measured")
        ax.plot(t * t_scale, s["model"] * 1e6, "-", label="nonlinear model")
        ax.plot(t * t_scale, s["linear"] * 1e6, "--", label="linear model (eq. 11)")
        ax.set_xlabel(t_label)
        ax.set_ylabel(label("displacement, mean removed", "displacement_um"))
        ax.grid(alpha=0.3)
        ax.legend()
        ax.set_title("Displacement vs time (Fig 8 comparison)")
        names.append(_save(fig, out / "displacement_time.png"))
    fig, ax = new_figure(figsize=(6.5, 3.5))
    if result.kind == "stack":
        ax.plot(t * t_scale, s["residual"] * 1e9, label="nonlinear")
        ax.plot(t * t_scale, (s["linear"] - s["displacement"]) * 1e9, "--", label="linear")
        ax.set_ylabel(label("model − measured", "displacement_nm"))
        ax.legend()
    else:
        ax.plot(t * t_scale, s["residual"] * 1e3)
        ax.set_ylabel(label("model − measured", "polarization"))
    ax.set_xlabel(t_label)
    ax.grid(alpha=0.3)
    ax.set_title("Residuals")
    names.append(_save(fig, out / "residuals.png"))
    return names
