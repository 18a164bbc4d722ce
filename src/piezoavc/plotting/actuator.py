"""Figures of the actuator study: the paper's Figs 6-8 without the measurement."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from piezoavc.plotting.style import label, new_figure, save

__all__ = ["plot_displacement_loop", "plot_displacement_time", "plot_pe_loop"]


def _save(fig, path: Path) -> str:
    return save(fig, path)


def plot_pe_loop(field: np.ndarray, polarization: np.ndarray, p_tilde: np.ndarray,
                 path: Path) -> str:
    """P-E loop (Fig. 6): Preisach polarization and its irreversible part vs field."""
    fig, ax = new_figure(figsize=(5.5, 4.2))
    ax.plot(field * 1e-5, polarization * 1e3, label=r"$P_\mathrm{pres}$ (eq. 12)")
    ax.plot(field * 1e-5, p_tilde * 1e3, "--",
            label=r"$\tilde P = P_\mathrm{pres}-\beta E$ (eq. 13)")
    ax.set_xlabel(label("field $E_3$", "field"))
    ax.set_ylabel(label("polarization", "polarization"))
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title("Polarization vs field, steady cycle")
    return _save(fig, path)


def plot_displacement_loop(field: np.ndarray, disp_nl: np.ndarray, disp_lin: np.ndarray,
                           path: Path) -> str:
    """Displacement-field loop (Fig. 7), nonlinear and linear models."""
    fig, ax = new_figure(figsize=(5.5, 4.2))
    ax.plot(field * 1e-5, disp_nl * 1e6, label="nonlinear (eqs. 8-10, 13)")
    ax.plot(field * 1e-5, disp_lin * 1e6, "--", label="linear (eq. 11)")
    ax.set_xlabel(label("field $E_3$", "field"))
    ax.set_ylabel(label("free displacement", "displacement_um"))
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title("Displacement vs field, steady cycle")
    return _save(fig, path)


def plot_displacement_time(time: np.ndarray, disp_nl: np.ndarray, disp_lin: np.ndarray,
                           path: Path) -> str:
    """Displacement vs time (Fig. 8), nonlinear and linear models, and their difference."""
    fig, (ax, ax2) = new_figure(2, 1, figsize=(6.5, 5.0), sharex=True,
                                gridspec_kw={"height_ratios": [2, 1]})
    ax.plot(time * 1e3, disp_nl * 1e6, label="nonlinear")
    ax.plot(time * 1e3, disp_lin * 1e6, "--", label="linear")
    ax.set_ylabel(label("displacement", "displacement_um"))
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right")
    ax2.plot(time * 1e3, (disp_nl - disp_lin) * 1e9, color="C3")
    ax2.set_xlabel(label("time", "time_ms"))
    ax2.set_ylabel(label("nonlinear − linear", "displacement_nm"))
    ax2.grid(alpha=0.3)
    return _save(fig, path)
