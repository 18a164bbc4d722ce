"""Figures of sweeps: the built-in studies and a generic one-parameter view.

Every function takes the tidy results table of :func:`piezoavc.sweeps.runner.write_tables`
(a pandas DataFrame) and writes figure files (PNG unless
:func:`piezoavc.plotting.style.figure_format` says otherwise); rows with a status other than
``"ok"`` are drawn as crosses at the bottom of the attenuation axes (diverged / failed), never
silently dropped.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from piezoavc.plotting.style import label, new_figure, save

__all__ = ["save_amplitude_figures", "save_mismatch_figures", "save_step_size_figures",
           "save_sweep_overview"]

_COLORS = {"A1": "C0", "A2": "C1", "H": "C2"}


def _save(fig, path: Path) -> str:
    return save(fig, path)


def _by_controller(df: Any):
    col = "run.controller"
    if col not in df.columns:
        yield "run", df
        return
    for name in ["A1", "A2", "H", *sorted(set(df[col].dropna()) - {"A1", "A2", "H"})]:
        sub = df[df[col] == name]
        if len(sub):
            yield name, sub


def _failed_marks(ax, x, ok, y_bottom: float, color: str) -> None:
    bad = ~ok
    if np.any(bad):
        ax.plot(x[bad], np.full(int(bad.sum()), y_bottom), "x", color=color, ms=7,
                label="diverged / failed")


def save_step_size_figures(df: Any, out: Path) -> list[str]:
    """``step_size.png``: convergence time and final attenuation vs mu, a column per controller."""
    groups = list(_by_controller(df))
    fig, axes = new_figure(2, len(groups), figsize=(4.2 * len(groups), 6.4), squeeze=False)
    for j, (name, sub) in enumerate(groups):
        sub = sub.sort_values("run.mu")
        x = sub["run.mu"].to_numpy(float)
        ok = (sub["status"] == "ok").to_numpy()
        c = _COLORS.get(name, "C3")
        ax = axes[0, j]
        ax.semilogx(x[ok], sub["convergence_time_s"].to_numpy(float)[ok], "o-", color=c)
        ax.set_ylabel(label("convergence time", "time_s"))
        ax.set_title(f"{name}: " + ("Gauss-Newton factor alpha" if name == "H"
                                     else "normalised step mu_bar"))
        ax.grid(alpha=0.3, which="both")
        ax = axes[1, j]
        for k, ls in ((1, "o-"), (2, "s--"), (3, "^:")):
            ax.semilogx(x[ok], sub[f"atten_h{k}_db"].to_numpy(float)[ok], ls, color=c,
                        alpha=1.0 if k == 1 else 0.6, label=f"harmonic {k}")
        _failed_marks(ax, x, ok, 0.0, "k")
        ax.set_xlabel("mu")
        ax.set_ylabel(label("attenuation, frozen", "level"))
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    fig.suptitle("Step size: convergence time and final attenuation")
    return [_save(fig, out / "step_size.png")]


def save_mismatch_figures(df: Any, out: Path) -> list[str]:
    """``frequency_mismatch.png``: attenuation vs reference offset (adapting band and frozen)."""
    fig, axes = new_figure(1, 2, figsize=(10, 4.2))
    for name, sub in _by_controller(df):
        sub = sub.sort_values("run.f_ref_offset")
        x = 100 * sub["run.f_ref_offset"].to_numpy(float)
        ok = (sub["status"] == "ok").to_numpy()
        c = _COLORS.get(name, "C3")
        axes[0].plot(x[ok], sub["band_atten_h1_db"].to_numpy(float)[ok], "o-", color=c,
                     label=name)
        axes[1].plot(x[ok], sub["atten_h1_db"].to_numpy(float)[ok], "o-", color=c, label=name)
        _failed_marks(axes[0], x, ok, 0.0, c)
    axes[0].set_title("adapting: band +-25 Hz around f0, last second")
    axes[1].set_title("frozen weights, exact bin at f0")
    for ax in axes:
        ax.set_xlabel(label("reference offset (f_ref − f0)/f0", "%"))
        ax.set_ylabel(label("attenuation of f0", "level"))
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle("Frequency mismatch between reference and disturbance")
    return [_save(fig, out / "frequency_mismatch.png")]


def save_amplitude_figures(df: Any, out: Path) -> list[str]:
    """``amplitude.png``: attenuation of harmonics 1-3 and convergence time vs X0 (um)."""
    fig, axes = new_figure(1, 3, figsize=(13, 4.2))
    for name, sub in _by_controller(df):
        sub = sub.sort_values("run.x0")
        x = 1e6 * sub["run.x0"].to_numpy(float)
        ok = (sub["status"] == "ok").to_numpy()
        c = _COLORS.get(name, "C3")
        axes[0].plot(x[ok], sub["atten_h1_db"].to_numpy(float)[ok], "o-", color=c, label=name)
        for k, ls in ((2, "s--"), (3, "^:")):
            axes[1].plot(x[ok], sub[f"atten_h{k}_db"].to_numpy(float)[ok], ls, color=c,
                         label=f"{name} h{k}")
        axes[2].plot(x[ok], sub["convergence_time_s"].to_numpy(float)[ok], "o-", color=c,
                     label=name)
        _failed_marks(axes[0], x, ok, 0.0, c)
    axes[0].set_title("fundamental")
    axes[1].set_title("harmonics 2 and 3")
    axes[2].set_title("convergence time")
    for ax in axes[:2]:
        ax.set_ylabel(label("attenuation, frozen", "level"))
    axes[2].set_ylabel(label("convergence time", "time_s"))
    for ax in axes:
        ax.set_xlabel(label("base amplitude X0", "amplitude_um"))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Disturbance amplitude")
    return [_save(fig, out / "amplitude.png")]


def save_sweep_overview(df: Any, out: Path, *, swept: list[str]) -> list[str]:
    """``overview.png``: fundamental attenuation vs each numeric swept parameter."""
    num = [c for c in swept if c in df.columns and c != "run.controller"
           and np.issubdtype(df[c].dtype, np.number)]
    if not num:
        return []
    fig, axes = new_figure(1, len(num), figsize=(4.5 * len(num), 3.8), squeeze=False)
    for ax, c in zip(axes[0], num, strict=True):
        for name, sub in _by_controller(df):
            ok = (sub["status"] == "ok").to_numpy()
            ax.plot(sub[c].to_numpy(float)[ok], sub["atten_h1_db"].to_numpy(float)[ok], "o",
                    color=_COLORS.get(name, "C3"), label=name, alpha=0.7)
        ax.set_xlabel(c)
        ax.set_ylabel(label("attenuation of f0", "level"))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return [_save(fig, out / "overview.png")]


def save_envelope_figures(checks, fig_dir) -> list[str]:
    """Heat maps of the operating envelope: A1 at f0, A2's margins, H's worst line (dB).

    Cells that miss a target are framed in red; ``n/a`` cells (f0 > fs/6) are not run.
    """
    from pathlib import Path

    from matplotlib.patches import Rectangle

    panels = [("A1_f0_db", "A1: attenuation at f0 (dB)"),
              ("A2_margin_2_db", "A2 below A1 at 2f0 (dB)"),
              ("A2_margin_3_db", "A2 below A1 at 3f0 (dB)"),
              ("H_min_db", "H: worst of f0..3f0 below off f0 (dB)")]
    f0s = sorted(checks["f0"].unique())
    fss = sorted(checks["fs"].unique())
    fig, axes = new_figure(1, 4, figsize=(15, 3.6))
    for ax, (col, title) in zip(axes, panels, strict=True):
        grid = np.full((len(fss), len(f0s)), np.nan)
        for _, r in checks.iterrows():
            grid[fss.index(r["fs"]), f0s.index(r["f0"])] = r[col]
        im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
        for i in range(len(fss)):
            for j in range(len(f0s)):
                txt = "n/a" if np.isnan(grid[i, j]) else f"{grid[i, j]:.0f}"
                ax.text(j, i, txt, ha="center", va="center", fontsize=8,
                        color="0.4" if np.isnan(grid[i, j]) else
                        ("w" if grid[i, j] < np.nanmean(grid) else "k"))
        for _, r in checks.iterrows():
            if not r["ok"]:  # a cell that misses a target: red frame in every panel
                ax.add_patch(Rectangle((f0s.index(r["f0"]) - 0.5, fss.index(r["fs"]) - 0.5),
                                       1, 1, fill=False, edgecolor="red", lw=2))
        ax.set_xticks(range(len(f0s)), [f"{f:g}" for f in f0s])
        ax.set_yticks(range(len(fss)), [f"{f / 1000:g}k" for f in fss])
        ax.set_xlabel("f0 (Hz)")
        ax.set_ylabel("fs (Hz)")
        ax.set_title(title, fontsize=9)
        fig.colorbar(im, ax=ax, label="dB")
    fig.suptitle("Operating envelope, default options, 20 s adaptation, frozen (n/a: f0 > "
                 "fs/6, not run; red frame: a target missed)", fontsize=10)
    return [_save(fig, Path(fig_dir) / "operating_envelope.png")]
