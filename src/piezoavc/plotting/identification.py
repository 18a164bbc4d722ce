"""Figures of the identification: measured vs model loops (Figs 6-8) and residuals."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from piezoavc.plotting.style import label, new_figure, save, subplots

__all__ = ["plot_fit", "plot_forc_diagram", "save_fit_figures"]


_FIT_NAME = {"preisach": "Preisach fit (eqs. 15-16)", "forc": "FORC identification",
             "stack": "stack model fit"}
_MODEL_NAME = {"preisach": "Preisach model", "forc": "Preisach model from the FORC table"}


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
        closed = result.kind == "preisach"  # one period: close the loop
        fx = np.append(s["field"], s["field"][:1]) if closed else s["field"]
        fy = np.append(s["model"], s["model"][:1]) if closed else s["model"]
        ax.plot(fx * 1e-5, fy * 1e3, "-", label=_MODEL_NAME.get(result.kind, result.kind))
        if result.fixed.get("channel") == "displacement" or "equivalent" in str(
                result.fixed.get("output", "")):
            ax.set_ylabel(label(r"polarization equivalent $\beta\delta/(n h d_{33})$",
                                "polarization"))
        else:
            ax.set_ylabel(label("polarization, mean removed", "polarization"))
    ax.set_xlabel(label("field $E_3$", "field"))
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(f"{_FIT_NAME.get(result.kind, result.kind)}: NRMSE {result.nrmse:.2%}")
    return ax


def plot_forc_diagram(model: Any, ax: Any = None) -> Any:
    """FORC diagram: the Preisach density over ``(E_c, E_i)`` (docs §8.1-8.2).

    The density ``mu(alpha, beta)`` (C/m^2 per (V/m)^2) is the mixed second difference of
    the Everett table over the cell area (``mu = (1/2) d^2 f / d alpha d beta``, docs §8.1),
    drawn in the field's usual axes: coercive field ``E_c = (alpha - beta)/2`` horizontally,
    interaction (bias) field ``E_i = (alpha + beta)/2`` vertically.
    """
    import matplotlib.tri as mtri

    if ax is None:
        _, ax = new_figure(figsize=(5.5, 4.5))
    F = np.tril(model.everett_table, -1)
    nodes = model.nodes
    d = float(nodes[1] - nodes[0])
    # cell (i, j) between nodes i-1..i (alpha) and j..j+1 (beta): mixed difference of F
    mu = (F[1:, :-1] - F[:-1, :-1] - F[1:, 1:] + F[:-1, 1:]) / d**2
    ac = 0.5 * (nodes[1:] + nodes[:-1])
    bc = 0.5 * (nodes[:-1] + nodes[1:])
    ii, jj = np.tril_indices(mu.shape[0], k=-1)
    a, b = ac[ii], bc[jj]
    ec, ei = 0.5 * (a - b) * 1e-6, 0.5 * (a + b) * 1e-6  # kV/mm
    z = mu[ii, jj]
    lim = float(np.max(np.abs(z))) or 1.0
    tri = mtri.Triangulation(ec, ei)
    cs = ax.tricontourf(tri, z, levels=np.linspace(-lim, lim, 25), cmap="RdBu_r")
    ax.tricontour(tri, z, levels=[0.0], colors="k", linewidths=0.4)
    from matplotlib.ticker import MaxNLocator

    cb = ax.figure.colorbar(cs, ax=ax, label=label(r"Preisach density $\mu$",
                                                   "C/m² per (V/m)²"))
    cb.locator = MaxNLocator(7, symmetric=True)
    cb.update_ticks()
    ax.set_xlabel(r"coercive field $E_c = (\alpha-\beta)/2$ (kV/mm)")
    ax.set_ylabel(r"interaction field $E_i = (\alpha+\beta)/2$ (kV/mm)")
    ax.set_xlim(0, None)
    ax.set_title("FORC diagram")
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
    if result.kind == "forc" and result.success:
        fig, ax = new_figure(figsize=(5.5, 4.5))
        plot_forc_diagram(result.model, ax=ax)
        names.append(_save(fig, out / "forc_diagram.png"))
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
