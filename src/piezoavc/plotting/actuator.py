"""Figures of the actuator study: the paper's Figs 6-8 without the measurement."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import piezoavc.plotting  # noqa: F401  (selects the Agg backend)


def _save(fig: plt.Figure, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_pe_loop(field: np.ndarray, polarization: np.ndarray, p_tilde: np.ndarray,
                 path: Path) -> None:
    """P-E loop (Fig. 6): Preisach polarization and its irreversible part vs field."""
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    ax.plot(field * 1e-5, polarization * 1e3, label=r"$P_\mathrm{pres}$ (eq. 12)")
    ax.plot(field * 1e-5, p_tilde * 1e3, "--",
            label=r"$\tilde P = P_\mathrm{pres}-\beta E$ (eq. 13)")
    ax.set_xlabel("field $E_3$ (10$^5$ V/m)")
    ax.set_ylabel("polarization (10$^{-3}$ C/m$^2$)")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title("Polarization vs field, steady cycle")
    _save(fig, path)


def plot_displacement_loop(field: np.ndarray, disp_nl: np.ndarray, disp_lin: np.ndarray,
                           path: Path) -> None:
    """Displacement-field loop (Fig. 7), nonlinear and linear models."""
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    ax.plot(field * 1e-5, disp_nl * 1e6, label="nonlinear (eqs. 8-10, 13)")
    ax.plot(field * 1e-5, disp_lin * 1e6, "--", label="linear (eq. 11)")
    ax.set_xlabel("field $E_3$ (10$^5$ V/m)")
    ax.set_ylabel("free displacement (µm)")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title("Displacement vs field, steady cycle")
    _save(fig, path)


def plot_displacement_time(time: np.ndarray, disp_nl: np.ndarray, disp_lin: np.ndarray,
                           path: Path) -> None:
    """Displacement vs time (Fig. 8), nonlinear and linear models, and their difference."""
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(6.5, 5.0), sharex=True,
                                  gridspec_kw={"height_ratios": [2, 1]})
    ax.plot(time * 1e3, disp_nl * 1e6, label="nonlinear")
    ax.plot(time * 1e3, disp_lin * 1e6, "--", label="linear")
    ax.set_ylabel("displacement (µm)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right")
    ax2.plot(time * 1e3, (disp_nl - disp_lin) * 1e9, color="C3")
    ax2.set_xlabel("time (ms)")
    ax2.set_ylabel("nonlinear − linear (nm)")
    ax2.grid(alpha=0.3)
    _save(fig, path)
