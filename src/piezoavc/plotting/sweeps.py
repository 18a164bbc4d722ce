"""Figures of sweeps: the built-in studies and a generic one-parameter view.

Every function takes the tidy results table of :func:`piezoavc.sweeps.runner.write_tables`
(a pandas DataFrame) and writes figure files (PNG unless
:func:`piezoavc.plotting.style.figure_format` says otherwise).  Runs that diverged or failed
have no level: they are drawn as crosses on the bottom edge of the axes (labelled, never at a
level they did not reach) and never silently dropped; runs with a warning are drawn with
hollow markers at their levels.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from piezoavc.plotting.style import caption, label, new_figure, save

__all__ = ["save_amplitude_figures", "save_mismatch_figures", "save_step_size_figures",
           "save_sweep_overview"]

_COLORS = {"A1": "C0", "A2": "C1", "H": "C2", "INV": "C4"}


def _save(fig, path: Path) -> str:
    if getattr(fig, "_piezoavc_capped", False):
        caption(fig, f"Attenuations above {ATTENUATION_CAP_DB:g} dB (a harmonic at the "
                "simulation's numerical floor, near -290 dB re the control-off fundamental, "
                "such as every harmonic but f0 of a run whose controller made no update) are "
                f"drawn at {ATTENUATION_CAP_DB:g} dB.")
    return save(fig, path)


def _by_x0(df: Any):
    """Per controller, sorted by the base amplitude: ``(name, rows, X0 in um, status, colour)``."""
    for name, sub in _by_controller(df):
        sub = sub.sort_values("run.x0")
        yield (name, sub, 1e6 * sub["run.x0"].to_numpy(float), _status(sub),
               _COLORS.get(name, "C3"))


def _by_controller(df: Any):
    col = "run.controller"
    if col not in df.columns:
        yield "run", df
        return
    for name in ["A1", "A2", "H", *sorted(set(df[col].dropna()) - {"A1", "A2", "H"})]:
        sub = df[df[col] == name]
        if len(sub):
            yield name, sub


_NO_LEVEL = ("diverged", "failed")


def _status(sub: Any) -> np.ndarray:
    return sub["status"].astype(str).to_numpy()


ATTENUATION_CAP_DB = 150.0
"""Attenuations above this (a harmonic more than 150 dB below the control-off fundamental: the
simulation's numerical floor, near -290 dB on the paper plant) are drawn at the cap."""


def _plot_levels(ax, x, y, status, fmt: str, color: str, label: str | None = None,
                 cap: float | None = None, **kw: Any) -> None:
    """The runs with a level: a line through them, hollow markers on the warning runs.

    With ``cap``, values above it are drawn at it and the figure's caption says so.
    """
    has = ~np.isin(status, _NO_LEVEL)
    if cap is not None and np.any(y[has] > cap):
        y = np.minimum(y, cap)
        ax.figure._piezoavc_capped = True  # read by _save: a caption says so
    ax.plot(x[has], y[has], fmt, color=color, label=label, **kw)
    warn = has & (status == "warning")
    if np.any(warn):
        ax.plot(x[warn], y[warn], fmt[0], color=color, mfc="w", ms=8, mew=1.5,
                label="warning (see summary)")


def _no_level_marks(ax, x, status, color: str) -> None:
    """Diverged / failed runs: crosses on the bottom edge of ``ax`` (no level to draw)."""
    bad = np.isin(status, _NO_LEVEL)
    if np.any(bad):
        ax.plot(x[bad], np.full(int(bad.sum()), 0.02), "x", color=color, ms=8, mew=1.5,
                transform=ax.get_xaxis_transform(), clip_on=False,
                label="diverged / failed (no level)")


def _log_ticks(ax) -> None:
    """Major ticks labelled only: the minor labels of a short log axis overlap."""
    from matplotlib.ticker import NullFormatter

    ax.xaxis.set_minor_formatter(NullFormatter())


def _legend(ax, **kw: Any) -> None:
    handles, labels = ax.get_legend_handles_labels()
    seen: dict[str, Any] = {}
    for h, lab in zip(handles, labels, strict=True):
        seen.setdefault(lab, h)
    if seen:
        ax.legend(list(seen.values()), list(seen), **kw)


_STEP_NAME = {"H": "Gauss-Newton factor α"}


def save_step_size_figures(df: Any, out: Path) -> list[str]:
    """``step_size.png``: convergence time and final attenuation vs mu, a column per controller."""
    groups = list(_by_controller(df))
    fig, axes = new_figure(2, len(groups), figsize=(4.2 * len(groups), 6.6), squeeze=False,
                           sharex="col")
    for j, (name, sub) in enumerate(groups):
        sub = sub.sort_values("run.mu")
        x = sub["run.mu"].to_numpy(float)
        st = _status(sub)
        c = _COLORS.get(name, "C3")
        step = _STEP_NAME.get(name, "normalised step size μ̄")
        ax = axes[0, j]
        _plot_levels(ax, x, sub["convergence_time_s"].to_numpy(float), st, "o-", c)
        _no_level_marks(ax, x, st, "k")
        ax.set_xscale("log")
        ax.set_ylabel(label("convergence time", "time_s"))
        ax.set_title(f"{name}: {step}", fontsize=10)
        ax.grid(alpha=0.3, which="both")
        ax = axes[1, j]
        for k, ls in ((1, "o-"), (2, "s--"), (3, "^:")):
            _plot_levels(ax, x, sub[f"atten_h{k}_db"].to_numpy(float), st, ls, c,
                         label=f"harmonic {k}", cap=ATTENUATION_CAP_DB,
                         alpha=1.0 if k == 1 else 0.6)
        _no_level_marks(ax, x, st, "k")
        ax.set_xscale("log")
        _log_ticks(ax)
        ax.set_xlabel(step)
        ax.set_ylabel(label("attenuation, frozen", "level"))
        ax.grid(alpha=0.3, which="both")
        _legend(ax, fontsize=8)
    fig.suptitle("Step size: convergence time and final attenuation")
    return [_save(fig, out / "step_size.png")]


def save_mismatch_figures(df: Any, out: Path) -> list[str]:
    """``frequency_mismatch.png``: attenuation vs reference offset (adapting band and frozen)."""
    fig, axes = new_figure(1, 2, figsize=(10, 4.2))
    for name, sub in _by_controller(df):
        sub = sub.sort_values("run.f_ref_offset")
        x = 100 * sub["run.f_ref_offset"].to_numpy(float)
        st = _status(sub)
        c = _COLORS.get(name, "C3")
        for ax, col in zip(axes, ("band_atten_h1_db", "atten_h1_db"), strict=True):
            _plot_levels(ax, x, sub[col].to_numpy(float), st, "o-", c, label=name,
                         cap=ATTENUATION_CAP_DB)
            _no_level_marks(ax, x, st, c)
    axes[0].set_title("adapting: band ±25 Hz around f0, last second")
    axes[1].set_title("frozen weights, exact bin at f0")
    for ax in axes:
        ax.set_xlabel(label("reference offset (f_ref − f0)/f0", "%"))
        ax.set_ylabel(label("attenuation of f0", "level"))
        ax.grid(alpha=0.3)
        _legend(ax, fontsize=8)
    fig.suptitle("Frequency mismatch between reference and disturbance")
    return [_save(fig, out / "frequency_mismatch.png")]


def save_path_change_figures(rows: Any, out: Path) -> list[str]:
    """``path_change.png``: recovery time and worst window after each path step.

    ``rows``: :func:`piezoavc.sweeps.studies.path_change_rows`; one panel per step (gain,
    phase), operating points along x, one marker per controller; a run that did not come
    back within the run is drawn at the top (hollow), a diverged one as an x.
    """
    import numpy as np

    steps = sorted({(g, p) for g, p in zip(rows["gain"], rows["phase_deg"], strict=True)})
    fig, axes = new_figure(2, len(steps), figsize=(3.3 * len(steps), 6.2), squeeze=False)
    pts = sorted({(f, s) for f, s in zip(rows["f0"], rows["fs"], strict=True)},
                 key=lambda p: (p[1], p[0]))
    xlab = [f"{f:g}/{s / 1000:g}k" for f, s in pts]
    for j, (g, p) in enumerate(steps):
        sub = rows[(rows["gain"] == g) & (rows["phase_deg"] == p)]
        for i, (name, d) in enumerate(sub.groupby("controller")):
            c = _COLORS.get(name, f"C{i + 3}")
            x = np.array([pts.index((f, s)) for f, s in zip(d["f0"], d["fs"], strict=True)],
                         dtype=float) + 0.12 * (i - 1.5)
            rec = d["recovery_s"].to_numpy(float)
            top = 6.0
            ok = np.isfinite(rec)
            ax = axes[0, j]
            ax.plot(x[ok], rec[ok], "o", color=c, label=name)
            ax.plot(x[~ok], np.full((~ok).sum(), top), "o", mfc="none", color=c)
            div = (d["status"] == "diverged").to_numpy()
            ax.plot(x[div], np.full(div.sum(), top), "x", color=c, ms=9)
            axes[1, j].plot(x, d["worst_db"].to_numpy(float), "o", color=c, label=name)
        axes[0, j].set_title(f"gain x{g:g}, {p:+.0f} deg at f0", fontsize=10)
        for ax in axes[:, j]:
            ax.set_xticks(range(len(pts)), xlab, rotation=30, fontsize=8)
            ax.grid(alpha=0.3)
        axes[1, j].set_xlabel("f0 (Hz) / fs")
    axes[0, 0].set_ylabel(label("recovery to 20 dB (or -3 dB re before)", "s"))
    axes[1, 0].set_ylabel(label("worst f0 window after the step", "dB"))
    _legend(axes[0, 0], fontsize=8)
    fig.suptitle("Secondary-path step at 6 s (hollow at 6 s: not back within the run)")
    return [_save(fig, out / "path_change.png")]


def save_amplitude_figures(df: Any, out: Path) -> list[str]:
    """``amplitude.png``: attenuation of harmonics 1-3 and convergence time vs X0 (um)."""
    fig, axes = new_figure(1, 3, figsize=(13, 4.2))
    for name, sub, x, st, c in _by_x0(df):
        _plot_levels(axes[0], x, sub["atten_h1_db"].to_numpy(float), st, "o-", c, label=name,
                     cap=ATTENUATION_CAP_DB)
        for k, ls in ((2, "s--"), (3, "^:")):
            _plot_levels(axes[1], x, sub[f"atten_h{k}_db"].to_numpy(float), st, ls, c,
                         label=f"{name}, harmonic {k}", cap=ATTENUATION_CAP_DB)
        _plot_levels(axes[2], x, sub["convergence_time_s"].to_numpy(float), st, "o-", c,
                     label=name)
        for ax in axes:
            _no_level_marks(ax, x, st, c)
    axes[0].set_title("fundamental")
    axes[1].set_title("harmonics 2 and 3")
    axes[2].set_title("convergence time")
    for ax in axes[:2]:
        ax.set_ylabel(label("attenuation, frozen", "level"))
    axes[2].set_ylabel(label("convergence time", "time_s"))
    for ax in axes:
        ax.set_xlabel(label("base amplitude X0", "amplitude_um"))
        ax.grid(alpha=0.3)
        _legend(ax, fontsize=8)
    fig.suptitle("Disturbance amplitude")
    return [_save(fig, out / "amplitude.png")]


def save_saturation_figures(df: Any, optimum: Any, out: Path) -> list[str]:
    """``saturation.png``: f0 attenuation and the saturated share of samples vs X0 (um).

    ``optimum``: a table with ``x0`` (m) and ``optimum_db`` (the best f0 attenuation of a
    sinusoidal command within the range, :func:`piezoavc.sweeps.studies.range_optimum`).
    """
    fig, axes = new_figure(1, 2, figsize=(10, 4.2))
    for name, sub, x, st, c in _by_x0(df):
        _plot_levels(axes[0], x, sub["atten_h1_db"].to_numpy(float), st, "o-", c, label=name,
                     cap=ATTENUATION_CAP_DB)
        _plot_levels(axes[1], x, 100 * sub["saturated_fraction"].to_numpy(float), st, "o-",
                     c, label=name)
        for ax in axes:
            _no_level_marks(ax, x, st, c)
    opt = optimum.sort_values("x0")
    xo = 1e6 * opt["x0"].to_numpy(float)
    yo = opt["optimum_db"].to_numpy(float)
    fin = np.isfinite(yo)
    axes[0].plot(xo[fin], yo[fin], "k--", label="best sinusoidal command within the range")
    axes[0].set_yscale("log")
    axes[0].set_title("fundamental (frozen)")
    axes[1].set_title("samples held at the range (H: range-limited gains)")
    axes[0].set_ylabel(label("attenuation at f0", "level"))
    axes[1].set_ylabel("saturated samples (%)")
    for ax in axes:
        ax.set_xlabel(label("base amplitude X0", "amplitude_um"))
        ax.grid(alpha=0.3, which="both")
        _legend(ax, fontsize=8)
    fig.suptitle("Disturbance beyond the command range")
    return [_save(fig, out / "saturation.png")]


def save_sweep_overview(df: Any, out: Path, *, swept: list[str]) -> list[str]:
    """``overview.png``: fundamental attenuation vs each numeric swept parameter."""
    from pandas.api.types import is_bool_dtype, is_numeric_dtype

    # pandas' own test: a text column may be a StringDtype, which numpy cannot interpret
    num = [c for c in swept if c in df.columns and c != "run.controller"
           and is_numeric_dtype(df[c].dtype) and not is_bool_dtype(df[c].dtype)]
    if not num:
        return []
    fig, axes = new_figure(1, len(num), figsize=(4.5 * len(num), 3.8), squeeze=False)
    for ax, c in zip(axes[0], num, strict=True):
        for name, sub in _by_controller(df):
            st = _status(sub)
            x = sub[c].to_numpy(float)
            _plot_levels(ax, x, sub["atten_h1_db"].to_numpy(float), st, "o",
                         _COLORS.get(name, "C3"), label=name, cap=ATTENUATION_CAP_DB,
                         alpha=0.7)
            _no_level_marks(ax, x, st, _COLORS.get(name, "C3"))
        ax.set_xlabel(c)
        ax.set_ylabel(label("attenuation of f0", "level"))
        ax.grid(alpha=0.3)
        _legend(ax, fontsize=8)
    return [_save(fig, out / "overview.png")]


def _heat(ax, checks, col: str, title: str, ctrl: str | None, *, fmt: str = "{:.0f}",
          cmap: str = "viridis", vmin=None, vmax=None, label_: str = "dB") -> None:
    """One heat map over (f0, fs): values in the cells, the controller's verdict as frames."""
    from matplotlib.patches import Rectangle

    f0s = sorted(checks["f0"].unique())
    fss = sorted(checks["fs"].unique())
    grid = np.full((len(fss), len(f0s)), np.nan)
    for _, r in checks.iterrows():
        grid[fss.index(r["fs"]), f0s.index(r["f0"])] = r[col]
    im = ax.imshow(grid, origin="lower", aspect="auto", cmap=cmap, vmin=vmin, vmax=vmax)
    mid = np.nanmean(grid) if np.any(np.isfinite(grid)) else 0.0
    for _, r in checks.iterrows():
        i, j = fss.index(r["fs"]), f0s.index(r["f0"])
        v = grid[i, j]
        st = r.get(f"{ctrl}_status", "ok") if ctrl else "ok"
        txt = ("div" if st == "diverged" else "err" if st == "error"
               else "-" if not np.isfinite(v) else fmt.format(v))
        dark = cmap == "viridis" and np.isfinite(v) and v < mid  # dark cells: white text
        ax.text(j, i, txt, ha="center", va="center", fontsize=7, color="w" if dark else "k")
        if ctrl is None:
            continue
        meets = bool(r.get(f"{ctrl}_meets", True))
        warned = bool(r.get(f"{ctrl}_warnings", ""))
        edge = (None if meets and st in ("ok", "warning") else
                "orange" if warned else "red")
        if edge is not None:
            ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, edgecolor=edge,
                                   lw=2))
    for i, fs in enumerate(fss):  # cells not run (f0 > fs/6)
        for j, f0 in enumerate(f0s):
            if not ((checks["f0"] == f0) & (checks["fs"] == fs)).any():
                ax.text(j, i, "n/a", ha="center", va="center", fontsize=7, color="0.5")
    ax.set_xticks(range(len(f0s)), [f"{f:g}" for f in f0s])
    ax.set_yticks(range(len(fss)), [f"{f / 1000:g}k" for f in fss])
    ax.set_xlabel("f0 (Hz)")
    ax.set_ylabel("fs (Hz)")
    ax.set_title(title, fontsize=9)
    ax.figure.colorbar(im, ax=ax, label=label_)


def save_envelope_figures(checks, fig_dir) -> list[str]:
    """Heat maps of the operating envelope per plant and controller, and the convergence.

    ``operating_envelope_<plant>.png``: A1, A2, INV at f0, A2's 2f0/3f0 level below A1's
    (the smaller), H's worst of f0..3f0 and the adaptation time the runs took; a red frame
    marks a target missed without a warning, an orange one a target missed with a warning,
    ``div`` a diverged run; ``n/a`` cells (f0 > fs/6) are not run.
    ``envelope_convergence.png``: measured / predicted f0 time constant per controller and
    plant (log colour scale, 1 = as predicted).
    """
    from pathlib import Path

    checks = checks.copy()
    checks["A2_margin_db"] = checks[["A2_margin_2_db", "A2_margin_3_db"]].min(axis=1)
    checks["max_seconds"] = checks[[f"{c}_seconds" for c in ("A1", "A2", "H", "INV")]].max(
        axis=1)
    out = []
    panels = [("A1_f0_db", "A1: attenuation at f0 (dB)", "A1"),
              ("A2_f0_db", "A2: attenuation at f0 (dB)", "A2"),
              ("A2_margin_db", "A2 below A1 at 2f0/3f0, the smaller (dB)", "A2"),
              ("H_min_db", "H: worst of f0..3f0 below the off f0 (dB)", "H"),
              ("INV_f0_db", "INV: attenuation at f0 (dB)", "INV"),
              ("max_seconds", "adaptation time of the slowest run (s)", None)]
    for plant in sorted(checks["plant"].unique()):
        sub = checks[checks["plant"] == plant]
        fig, axes = new_figure(2, 3, figsize=(15, 7.5))
        for ax, (col, title, ctrl) in zip(np.ravel(axes), panels, strict=True):
            vmin = 0.0 if col != "max_seconds" else None
            vmax = 150.0 if col.endswith("_db") and col != "A2_margin_db" else None
            _heat(ax, sub, col, title, ctrl, vmin=vmin if col != "A2_margin_db" else None,
                  vmax=vmax, label_="s" if col == "max_seconds" else "dB")
        fig.suptitle(f"Operating envelope, {plant}: CLI defaults (run length from the "
                     "controller's convergence), frozen levels; red frame: a target missed (or div: diverged) "
                     "silently, orange: missed with a warning", fontsize=10)
        out.append(_save(fig, Path(fig_dir) / f"operating_envelope_{plant}.png"))
    plants = sorted(checks["plant"].unique())
    fig, axes = new_figure(len(plants), 4, figsize=(17, 3.6 * len(plants)))
    axes = np.atleast_2d(axes)
    for pi, plant in enumerate(plants):
        sub = checks[checks["plant"] == plant].copy()
        for ci, c in enumerate(("A1", "A2", "H", "INV")):
            sub[f"{c}_log_ratio"] = np.log2(sub[f"{c}_tau_ratio"].astype(float))
            _heat(axes[pi, ci], sub, f"{c}_log_ratio",
                  f"{plant} {c}: log2(measured / predicted tau)", None, fmt="{:+.1f}",
                  cmap="coolwarm", vmin=-2, vmax=2, label_="log2 ratio")
    fig.suptitle("Convergence time constant of the f0 line, measured / predicted (docs "
                 "§10.11): |log2| <= 1 is within 2x", fontsize=10)
    out.append(_save(fig, Path(fig_dir) / "envelope_convergence.png"))
    return out
