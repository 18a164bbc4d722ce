"""Figures of the robustness study (``piezoavc sweep --study robustness``, docs §10.8).

Every function takes the tidy results table of a sweep whose rows carry the time-resolved
windows (``windows_json``, :func:`piezoavc.simulation.robustness.window_metrics`); failed
or diverged runs are marked, never dropped.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from piezoavc.plotting.style import label, new_figure, save

__all__ = ["save_robustness_figures", "save_window_figure"]

_COLORS = {"A1": "C0", "A2": "C1", "H": "C2"}


def _name(row) -> str:
    """Legend name of a run: controller, reference, options that differ from the default."""
    parts = [str(row["run.controller"])]
    ref = row.get("run.reference")
    if isinstance(ref, str) and ref != "sine":
        parts.append(f"ref={ref}")
    if row.get("run.online") is True:
        parts.append("online")
    tc = row.get("run.time_constant")
    if tc is not None and np.isfinite(float(tc)):
        parts.append(f"tau={float(tc):g} s")
    plant = row.get("run.plant")
    if isinstance(plant, str) and plant != "paper":
        parts.append(plant)
    return " ".join(parts)


def _col(df, name):
    return df[name] if name in df.columns else None


def _time_axes(ax, rows, title: str, marks: list[float] | None = None) -> None:
    for _, r in rows.iterrows():
        c = _COLORS.get(str(r["run.controller"]), "C3")
        if r["status"] not in ("ok", "warning") or not isinstance(r.get("windows_json"), str):
            ax.plot([], [], "x", color=c, label=f"{_name(r)}: {r['status']}")
            continue
        w = json.loads(r["windows_json"])
        ls = "--" if r.get("run.reference") == "none" or r.get("run.online") is True else "-"
        ax.plot(w["t_s"], w["atten_db"]["1"], ls, marker=".", color=c, label=_name(r))
    for m in marks or []:
        ax.axvline(m, color="0.5", lw=0.8, ls=":")
    ax.set_title(title, fontsize=10)
    ax.set_xlabel(label("time, window centre", "time_s"))
    ax.set_ylabel(label("attenuation at the instantaneous f0", "dB"))
    ax.set_ylim(bottom=-10, top=min(120.0, ax.get_ylim()[1]))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)


def save_robustness_figures(df: Any, out: Path) -> list[str]:
    """Write the study's three figures into ``out``; returns their file names.

    ``robustness_time.png`` (attenuation vs time through each scenario),
    ``robustness_drift_rate.png`` (worst window after 5 s vs drift rate) and
    ``robustness_snr.png`` (attenuation vs sensor SNR, paper plant and rig).
    """
    figs: list[str] = []
    drift = df[_col(df, "run.drift") == "sine"] if "run.drift" in df.columns else df.iloc[:0]
    step = (df[df["run.path_gain"].fillna(1.0) != 1.0] if "run.path_gain" in df.columns
            else df.iloc[:0])
    snr = df[df["run.snr"].notna()] if "run.snr" in df.columns else df.iloc[:0]
    if len(snr) and "run.path_gain" in snr.columns:
        snr = snr[snr["run.path_gain"].fillna(1.0) == 1.0]
    panels = []
    if len(drift):
        fastest = drift[drift["run.drift_rate"] == drift["run.drift_rate"].max()]
        amp = float(fastest["run.drift_amplitude"].iloc[0])
        panels.append((fastest, f"drift +-{100 * amp:g} % at "
                       f"{float(fastest['run.drift_rate'].iloc[0]):g} Hz/s", None))
    if len(step):
        t_step = float(step["run.path_time"].iloc[0])
        panels.append((step, f"path step x{float(step['run.path_gain'].iloc[0]):g}, "
                       f"+{1e3 * float(step['run.path_delay'].iloc[0]):.3g} ms at "
                       f"{t_step:g} s", [t_step]))
    if len(snr):
        lo = snr[snr["run.snr"] == snr["run.snr"].min()]
        panels.append((lo, f"sensor SNR {float(lo['run.snr'].iloc[0]):g} dB", None))
    if panels:
        fig, axes = new_figure(1, len(panels), figsize=(6.0 * len(panels), 4.6), squeeze=False)
        for ax, (rows, title, marks) in zip(axes[0], panels, strict=True):
            _time_axes(ax, rows, title, marks)
        fig.suptitle("Attenuation at f0 in 1 s windows through each scenario "
                     "(adapting; the last window is frozen)")
        figs.append(save(fig, out / "robustness_time.png"))
    if len(drift):
        fig, axes = new_figure(1, 2, figsize=(12, 4.4), squeeze=False)
        for key, sub in drift.groupby(drift.apply(_name, axis=1)):
            sub = sub.sort_values("run.drift_rate")
            ok = sub["status"].isin(["ok", "warning"]).to_numpy()
            x = sub["run.drift_rate"].to_numpy(float)
            c = _COLORS.get(str(sub["run.controller"].iloc[0]), "C3")
            ls = "s--" if "ref=none" in key or "online" in key else "o-"
            col = ("win_min_h1_after10_db" if "ref=none" in key else "win_min_h1_after5_db")
            axes[0, 0].plot(x[ok], sub[col].to_numpy(float)[ok], ls, color=c, label=key)
            axes[0, 0].plot(x[~ok], np.zeros(int((~ok).sum())), "x", color=c)
            for k, m in ((2, "^"), (3, "v")):
                name = f"win_level_max_h{k}_after5_db"
                if name in sub.columns:
                    axes[0, 1].plot(x[ok], sub[name].to_numpy(float)[ok], m + ls[1:], color=c,
                                    label=f"{key} {k}f0")
        axes[0, 0].axhline(25, color="0.4", lw=0.8, ls=":")
        axes[0, 0].set_ylabel(label("worst 1 s window at f0 (after 5 s; no ref: 10 s)", "dB"))
        axes[0, 0].set_title("attenuation at the instantaneous f0")
        axes[0, 1].axhline(-10, color="0.4", lw=0.8, ls=":")
        axes[0, 1].set_ylabel(label("largest 2f0 / 3f0 window level after 5 s", "level"))
        axes[0, 1].set_title("harmonics")
        for ax in axes[0]:
            ax.set_xlabel(label("drift rate |df/dt|", "Hz/s"))
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
        fig.suptitle("Frequency drift (sine) against its rate")
        figs.append(save(fig, out / "robustness_drift_rate.png"))
    if len(snr):
        plants = sorted(set(snr.get("run.plant", ["paper"]).fillna("paper")))
        fig, axes = new_figure(1, len(plants), figsize=(6.0 * len(plants), 4.4),
                               squeeze=False)
        for ax, pl in zip(axes[0], plants, strict=True):
            sub_p = snr[snr.get("run.plant", "paper").fillna("paper") == pl]
            for name, sub in sub_p.groupby("run.controller"):
                sub = sub.sort_values("run.snr")
                ok = sub["status"].isin(["ok", "warning"]).to_numpy()
                x = sub["run.snr"].to_numpy(float)
                c = _COLORS.get(str(name), "C3")
                ax.plot(x[ok], sub["win_final_h1_db"].to_numpy(float)[ok], "o-", color=c,
                        label=f"{name} f0")
                ax.plot(x[~ok], np.zeros(int((~ok).sum())), "x", color=c)
            ax.plot(x, x, color="0.6", lw=0.8, ls=":", label="SNR")
            ax.set_title(f"{'the paper plant' if pl == 'paper' else 'the virtual rig'}")
            ax.set_xlabel(label("sensor SNR re the control-off f0 line", "dB"))
            ax.set_ylabel(label("attenuation at f0, last 3 adapting windows", "dB"))
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
        fig.suptitle("Attenuation against sensor noise")
        figs.append(save(fig, out / "robustness_snr.png"))
    return figs


def save_window_figure(res, out: Path) -> str:
    """``windows.png``: a run's attenuation (f0, 2f0, 3f0) and frequency in time windows."""
    w = res.windows
    fig, axes = new_figure(2, 1, figsize=(8, 6), sharex=True, squeeze=False)
    ax = axes[0, 0]
    for k in list(w["atten_db"])[:3]:
        ax.plot(w["t_s"], w["level_db"][k], ".-", label=f"{k}f0 level")
    ax.axvline(res.n_adapt / res.fs, color="0.5", ls=":", lw=0.8)
    ax.set_ylabel(label("level in the window", "level"))
    ax.set_title(f"{res.controller}: levels at the instantaneous harmonics "
                 "(frozen after the dotted line)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax = axes[1, 0]
    ax.plot(w["t_s"], w["frequency_hz"], ".-", color="C3")
    ax.set_ylabel(label("mean disturbance frequency", "Hz"))
    ax.set_xlabel(label("time, window centre", "time_s"))
    ax.grid(alpha=0.3)
    return save(fig, out / "windows.png")
