"""The platform on N stacks from the command line (docs/platform.md, issue 22).

``piezoavc simulate --plant platform`` (:func:`run_platform_simulation`) and the platform
studies ``piezoavc study platform NAME`` (:func:`run_platform_study`, :data:`STUDIES`):

``coupling``
    The inertia ratio ``rho = I / (m r^2 / 2)`` from decoupled (1) to strongly coupled
    (300): the decentralised baseline (N single-axis loops) against the multichannel A1 at
    f0 on the worst sensor.
``spread``
    Stack-to-stack spread 0, 5, 10, 20 % (gain and Preisach surface, ``gain_spread`` and
    ``surface_spread`` together): A1, decentralised and H.
``sensors``
    M = 3 sensors (on the stacks) against M = 6 (three more midway between the stacks):
    A1 and H, every sensor.
``stack-failure``
    Stack 0's gain drops to 10 % in the middle of the run (:meth:`Platform.scale_stack`,
    the controller keeps its model of the healthy platform): A1, decentralised and H,
    every sensor's remaining attenuation against the healthy run, and whether it diverged.

Every run goes through the one run builder (:func:`piezoavc.runs.build_run`, plant
``"platform"``): the operating point is ``[scenario]``'s, the platform the preset
``config/platforms/default.toml`` under ``[platform]`` of ``--config`` and ``--platform``.
Each study writes ``results.json``, ``results.csv``, a figure and ``summary.md`` into
``--out`` (staged: complete or absent, :mod:`piezoavc.studies._output`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from piezoavc.actuator.platform import PlatformParams
from piezoavc.actuator.stack import StackActuator
from piezoavc.errors import DivergenceError, ParameterError, require
from piezoavc.identification.modelfile import load_model
from piezoavc.plotting.platform import (
    peak_spectrum_db,
    save_platform_spectra,
    save_sensor_bars,
    save_study_figure,
)
from piezoavc.runs import RunPlan, build_run
from piezoavc.simulation.platform import PlatformRun, simulate_platform
from piezoavc.studies._output import check_output, staged_output, write_json

__all__ = ["STUDIES", "run_data", "run_platform_simulation", "run_platform_study",
           "write_platform_result"]

def _plan(controller: str | None, *, config: Any = None, platform_file: Any = None,
          f0: float | None = None, fs: float | None = None, seconds: float | None = None,
          mu: float | None = None) -> RunPlan:
    return build_run(controller, plant="platform", config=config, platform_file=platform_file,
                     scenario={"f0": f0, "fs": fs, "seconds": seconds},
                     scenario_source={"f0": "--f0", "fs": "--fs", "seconds": "--seconds"},
                     options={} if mu is None else {"mu": mu}, options_source="--mu")


def _simulate(name: str, params: PlatformParams, plan: RunPlan, *, seed: int,
              mu: float | None = None, **kw: Any) -> PlatformRun:
    """One platform run at the plan's operating point (``name``: A1, decentralised, H)."""
    sc = plan.scenario
    if mu is not None:
        kw["alpha" if name == "H" else "mu_bar"] = mu
    return simulate_platform(name, params, f0=sc.f0, fs=sc.fs, seconds=sc.seconds, seed=seed,
                             n_harmonics=sc.n_harmonics, measure_s=sc.measure, **kw)


def _rms_db(e: np.ndarray) -> np.ndarray:
    """Total rms of each column, dB re 1 m/s^2."""
    return 20 * np.log10(np.maximum(np.sqrt(np.mean(e**2, axis=0)), 1e-300))


def run_data(r: PlatformRun) -> dict[str, Any]:
    """The JSON fields of one platform run (per-sensor, per-harmonic dicts keyed by
    integers), simulated or through a backend."""
    off, on = _rms_db(r.e_off), _rms_db(r.e_on)
    m = r.e_on.shape[1]
    return {"controller": r.controller, "diverged": r.diverged, "sample": r.sample,
            "cause": r.cause, "u_peak_v": r.u_peak,
            "saturated_fraction": {i: f for i, f in enumerate(r.saturated_fraction)},
            "level_off_db": r.level_off_db, "level_db": r.level_on_db,
            "attenuation_db": {j: r.attenuation_db[j][1] for j in range(m)},
            "attenuation_harmonics_db": r.attenuation_db,
            "total_off_db": {j: float(off[j]) for j in range(m)},
            "total_db": {j: float(on[j]) for j in range(m)},
            "total_attenuation_db": {j: float(off[j] - on[j]) for j in range(m)},
            "worst_f0_db": r.worst(1)}


def _table(r: PlatformRun) -> list[str]:
    """Markdown: every sensor's levels at every harmonic, off / on / attenuation, and total."""
    ks = sorted(r.level_off_db[0])
    off, on = _rms_db(r.e_off), _rms_db(r.e_on)
    head = "| sensor | " + " | ".join(f"{k}f0 off / on / att (dB)" for k in ks) \
        + " | total rms off / on / att (dB) |"
    rows = [head, "|---" * (len(ks) + 2) + "|"]
    for j in sorted(r.level_off_db):
        cells = [f"{r.level_off_db[j][k]:.1f} / {r.level_on_db[j][k]:.1f} / "
                 f"**{r.attenuation_db[j][k]:+.1f}**" for k in ks]
        rows.append(f"| {j} | " + " | ".join(cells)
                    + f" | {off[j]:.1f} / {on[j]:.1f} / **{off[j] - on[j]:+.1f}** |")
    return rows


def _worse(r: PlatformRun, *, floor_db: float = -0.5) -> list[str]:
    """Where the run makes a harmonic (or the total) worse than control off, in words."""
    lines = []
    for j in sorted(r.attenuation_db):
        bad = [(k, a) for k, a in r.attenuation_db[j].items() if a < floor_db]
        if bad:
            lines.append(f"sensor {j}: " + ", ".join(f"{k}f0 {-a:.1f} dB worse" for k, a in bad))
    off, on = _rms_db(r.e_off), _rms_db(r.e_on)
    for j in range(off.size):
        if on[j] > off[j] - floor_db:
            lines.append(f"sensor {j}: the total error is {on[j] - off[j]:.1f} dB above "
                         "control off")
    return lines


def _other_lines(r: PlatformRun, n_harmonics: int, *, top: int = 3) -> list[str]:
    """Per sensor: the share of the error power outside harmonics 1..n and its top lines.

    The measured window holds whole periods of f0, so a periodic error sits on the bins of
    multiples of ``fs / period`` (the folded higher harmonics of f0, docs §10.5); the
    largest bins other than harmonics 1..n are named with their level.
    """
    lines = []
    for j in range(r.e_on.shape[1]):
        e = r.e_on[:, j]
        f, lv = peak_spectrum_db(e, r.fs)
        amp = 10 ** (lv / 20)
        power = amp**2 / 2
        power[0] = amp[0] ** 2
        total = float(np.mean(e**2))
        keep = np.ones(f.size, bool)
        for k in range(1, n_harmonics + 1):
            keep &= np.abs(f - k * r.f0) > 0.5 * (f[1] - f[0])
        keep[0] = False
        share = 1 - float(np.sum(power[~keep])) / total if total > 0 else 0.0
        idx = np.argsort(lv[keep])[::-1][:top]
        ff, ll = f[keep][idx], lv[keep][idx]
        lines.append(f"sensor {j}: {100 * share:.1f} % of the error power outside harmonics "
                     f"1..{n_harmonics}; largest lines there " + ", ".join(
                         f"{a:g} Hz {b:.1f} dB" for a, b in zip(ff, ll, strict=True)))
    return lines


def _noise_floor_db(params: PlatformParams, n: int) -> float:
    """Expected peak level of white sensor noise in one bin of ``n`` samples, dB re 1 m/s^2.

    ``|X_k| ~ sigma sqrt(n)`` (rms over realisations), the peak scale ``2 / n``: ``2 sigma /
    sqrt(n)``; a line at or below it is noise-limited (docs §10.5 levels).
    """
    return 20 * math.log10(max(2 * params.sensor_noise_m_s2 / math.sqrt(n), 1e-300))


def _describe(plan: RunPlan, r: PlatformRun, params: PlatformParams) -> list[str]:
    sc = plan.scenario
    floor = _noise_floor_db(params, r.e_on.shape[0])
    return [f"Platform: {len(params.stacks_xy())} stacks, {len(params.sensors_xy())} sensors "
            f"(docs/platform.md); f0 = {sc.f0:g} Hz ({plan.sources['scenario.f0']}), fs = "
            f"{sc.fs:g} Hz ({plan.sources['scenario.fs']}); {sc.seconds:g} s of control "
            f"({plan.sources['scenario.seconds']}), the last {sc.measure:g} s measured "
            "(whole periods); levels dB re 1 m/s^2 (peak), attenuation = off - on "
            f"(positive: a reduction); largest command {r.u_peak:.3g} V.", "",
            f"Noise floor of one bin: 2 sigma / sqrt(n) = {floor:.1f} dB re 1 m/s^2 (sensor "
            f"noise sigma = {params.sensor_noise_m_s2:g} m/s^2, n = {r.e_on.shape[0]} "
            "samples): a level near it is noise-limited, and so is its attenuation (the "
            "adapting filter notches part of the noise at f0, so a line can sit below it).",
            *_range_note(r)]


def _range_note(r: PlatformRun) -> list[str]:
    """Markdown: which stacks the command range held and how often (none: no lines)."""
    held = [f"stack {i} {100 * f:.1f} %" for i, f in enumerate(r.saturated_fraction) if f > 0]
    if not held:
        return []
    return ["", f"**Range-limited:** the command range held {', '.join(held)} of the "
            "samples (docs §10.9): the controller ran to the end at the range, and the "
            "attenuation above is the best it reaches there."]


def write_platform_result(tmp: Path, r: PlatformRun, data: dict[str, Any], *, heading: str,
                          describe: list[str], n_harmonics: int, title: str,
                          figures: bool = True) -> list[str]:
    """Write one platform run's folder: ``result.json`` (``data``), ``levels.csv``,
    ``spectra.png`` and ``summary.md``; returns the figures' names.

    The one writer of a platform run, simulated (``simulate --plant platform``) or through
    a multichannel backend (``run --backend jack-multi``, :mod:`piezoavc.studies.hardware_multi`):
    ``r`` holds the levels ``[sensor][harmonic]`` (dB re 1 m/s^2) and the measured windows
    ``e_off``, ``e_on`` (m/s^2); ``heading`` and ``describe`` open the summary.
    """
    write_json(tmp / "result.json", data)
    lines = ["sensor,harmonic,frequency_hz,off_db,level_db,attenuation_db"]
    for j in sorted(r.level_off_db):
        for k in sorted(r.level_off_db[j]):
            lines.append(f"{j},{k},{k * r.f0:g},{r.level_off_db[j][k]:.6g},"
                         f"{r.level_on_db[j][k]:.6g},{r.attenuation_db[j][k]:.6g}")
    (tmp / "levels.csv").write_text("\n".join(lines) + "\n")
    figs = []
    if figures:
        figs.append(save_platform_spectra(
            r.e_off, r.e_on, fs=r.fs, f0=r.f0, n_harmonics=n_harmonics,
            path=tmp / "spectra.png", attenuation_db=r.attenuation_db, title=title))
    worse = _worse(r)
    text = [heading, "", *describe, "", f"Worst sensor at f0: {r.worst(1):.1f} dB.", "",
            *_table(r), ""]
    if worse:
        text += ["**Where the controller makes it worse** (below control off):", "",
                 *[f"- {w}" for w in worse], ""]
    else:
        text += ["No harmonic and no sensor's total is worse than control off.", ""]
    text += ["**Outside the measured harmonics** (lines on the higher harmonics of f0 "
             "folded about fs, made by the stacks' hysteresis under the command, and the "
             "noise):", "", *[f"- {w}" for w in _other_lines(r, n_harmonics)], ""]
    if r.controller != "H":
        text += [f"{r.controller} has a single-sine reference at f0: it does not drive 2f0 "
                 "and higher; what it does there is the stacks' hysteresis under its command "
                 "(docs/platform.md).", ""]
    text += ["Figures: " + (", ".join(figs) if figs else "none"), ""]
    (tmp / "summary.md").write_text("\n".join(text))
    return figs


def _stack_models(name: str, files: list[str | Path], plan: RunPlan) -> list[Any]:
    """The ``--stack`` files of a platform run, loaded and checked (one per stack)."""
    require(name in ("A2", "INV"), "--stack", str(files[0]), "with --controller A2 or INV "
            "(a generator or an inverse per stack)")
    n = len(plan.platform.stacks_xy())
    require(len(files) == n, "--stack", f"<given {len(files)} times>",
            f"once per stack: {n} files, stack 0 first")
    models = []
    for f in files:
        m = load_model(f)
        require(isinstance(m, StackActuator) and m.hysteresis is not None
                and hasattr(m.hysteresis, "kernel_state"), "--stack", str(f),
                "a model.json of `piezoavc identify stack` (a stack with a Preisach model)")
        models.append(m)
    return models


def run_platform_simulation(controller: str, *, out: str | Path, decentralised: bool = False,
                            config: Any = None, platform_file: str | Path | None = None,
                            f0: float | None = None, fs: float | None = None,
                            seconds: float | None = None, mu: float | None = None,
                            seed: int = 0, figures: bool = True,
                            stack_models: list[str | Path] | None = None) -> dict[str, Any]:
    """``piezoavc simulate --plant platform``: one controlled platform run into ``out``.

    Parameters
    ----------
    controller
        ``"A1"`` (multiple-error FxLMS), ``"A2"`` (a harmonic generator per stack), ``"H"``
        (multichannel harmonic control) or ``"INV"`` (an inverse per stack).
    out
        Output folder: ``result.json`` (``level_db[sensor][harmonic]``, the control-off
        ``level_off_db``, per-sensor ``attenuation_db`` at f0 and
        ``attenuation_harmonics_db[sensor][harmonic]``, the sources), ``levels.csv``,
        ``spectra.png`` and ``summary.md``; written atomically.
    decentralised
        With A1: the decentralised baseline (N single-axis loops, each stack with its
        nearest sensor) instead of the multiple-error algorithm.
    config, platform_file
        A loaded configuration (``[scenario]``, ``[platform]``) and a platform file over it.
    f0, fs, seconds
        The operating point and the run length over ``[scenario]``'s.
    mu
        A1: the normalised step ``mu_bar``; H: the Gauss-Newton step factor.
    seed
        Seed of the sensor noise and the identification.
    figures
        Write ``spectra.png``.
    stack_models
        With A2 or INV: one ``identify stack`` model file per stack, for the generators or
        the inverses instead of the platform's own stacks (docs/platform.md).

    Raises
    ------
    DivergenceError
        If the loop diverged (nothing is written; the CLI exits 3).
    """
    check_output(out, "simulate")
    require(not decentralised or controller.upper() == "A1", "decentralised", decentralised,
            "with --controller A1 only (N single-axis FxLMS loops)")
    if mu is not None:
        require(math.isfinite(mu) and mu > 0, "mu", mu, "> 0")
    plan = _plan(controller, config=config, platform_file=platform_file, f0=f0, fs=fs,
                 seconds=seconds, mu=mu)
    name = "decentralised" if decentralised else plan.controller
    kw: dict[str, Any] = {}
    if stack_models:
        kw["stack_models"] = _stack_models(name, stack_models, plan)
    r = _simulate(name, plan.platform, plan, seed=seed, mu=mu, **kw)
    if r.diverged:
        raise DivergenceError(f"{name} on the platform diverged at sample {r.sample} "
                              f"({r.cause})", sample=int(r.sample or 0), cause=str(r.cause))
    sc = plan.scenario
    data = {"kind": "platform", "plant": "platform", **run_data(r),
            "scenario": {"f0": sc.f0, "fs": sc.fs, "n_harmonics": sc.n_harmonics,
                         "seconds": sc.seconds, "measure": sc.measure},
            "seed": seed, "quality_db": r.quality_db.tolist(),
            "platform": dataclasses.asdict(plan.platform), "sources": dict(plan.sources),
            "stack_models": [str(p) for p in stack_models or []]}
    heading = (f"# piezoavc simulate --plant platform --controller {plan.controller}"
               + (" --decentralised" if decentralised else ""))
    with staged_output(out, "simulate") as tmp:
        write_platform_result(tmp, r, data, heading=heading,
                              describe=_describe(plan, r, plan.platform),
                              n_harmonics=sc.n_harmonics, figures=figures,
                              title=f"{name} on the platform: every sensor, control off and on")
    return data


# ------------------------------------------------------------------------------- studies
def _point(name: str, x: Any, params: PlatformParams, plan: RunPlan, seed: int,
           **kw: Any) -> dict[str, Any]:
    r = _simulate(name, params, plan, seed=seed, **kw)
    return {"x": x, **run_data(r), "_run": r}


def _coupling(plan: RunPlan, seed: int) -> dict[str, Any]:
    base = plan.platform
    r = base.stack_radius_m
    pts = []
    for rho in (1.0, 3.0, 10.0, 30.0, 100.0, 300.0):
        inertia = rho * base.mass_kg * r**2 / 2
        p = dataclasses.replace(base, inertia_xx_kg_m2=inertia, inertia_yy_kg_m2=inertia)
        for name in ("A1", "decentralised"):
            pts.append(_point(name, rho, p, plan, seed))
    return {"x_name": "rho", "x_label": "inertia ratio rho = I / (m r^2 / 2)", "logx": True,
            "points": pts,
            "note": "rho = 1: the mass matrix at the stacks is diagonal (decoupled); rho >> 1: "
                    "a heavy-rimmed payload whose rocking modes fall below f0 (docs/platform.md)."}


def _spread(plan: RunPlan, seed: int) -> dict[str, Any]:
    pts = []
    for s in (0.0, 0.05, 0.1, 0.2):
        p = dataclasses.replace(plan.platform, gain_spread=s, surface_spread=s)
        for name in ("A1", "decentralised", "H"):
            pts.append(_point(name, 100 * s, p, plan, seed))
    return {"x_name": "spread_percent", "x_label": "stack-to-stack spread (%)",
            "logx": False, "points": pts,
            "note": "gain_spread = surface_spread = the spread: each stack's gain and Preisach "
                    "surface (p_max, e0, c) times 1 + s U(-1, 1), seeded by spread_seed."}


def _sensors(plan: RunPlan, seed: int) -> dict[str, Any]:
    base = plan.platform
    st = base.stacks_xy()
    r = float(np.hypot(*st[0]))
    ang = np.arctan2(st[:, 1], st[:, 0]) + math.pi / 3
    mid = np.column_stack([r * np.cos(ang), r * np.sin(ang)])
    six = tuple(tuple(float(v) for v in row) for row in np.vstack([base.sensors_xy(), mid]))
    pts = []
    for m, p in ((3, base), (6, dataclasses.replace(base, sensor_positions_m=six))):
        for name in ("A1", "H"):
            pts.append(_point(name, m, p, plan, seed))
    return {"x_name": "n_sensors", "x_label": "number of sensors M", "logx": False,
            "points": pts,
            "note": "M = 3: the preset's sensors; M = 6: three more midway between the stacks "
                    "on the same circle (60 deg off). The worst sensor over all M."}


FAIL_STACK = 0
FAIL_FACTOR = 0.1


def _failure(plan: RunPlan, seed: int) -> dict[str, Any]:
    pts = []
    for name in ("A1", "decentralised", "H"):
        pts.append(_point(name, "healthy", plan.platform, plan, seed))
        pts.append(_point(name, "stack 0 at 10 %", plan.platform, plan, seed,
                          fail_stack=FAIL_STACK, fail_factor=FAIL_FACTOR))
    return {"x_name": "case", "x_label": "stack 0's gain", "logx": False, "points": pts,
            "categories": ["healthy", "stack 0 at 10 %"],
            "note": f"Stack {FAIL_STACK}'s gain times {FAIL_FACTOR:g} at half the run "
                    f"({plan.scenario.seconds / 2:g} s); the controller keeps its model of "
                    "the healthy platform. Measured over the last second."}


STUDIES: dict[str, Callable[[RunPlan, int], dict[str, Any]]] = {
    "coupling": _coupling, "spread": _spread, "sensors": _sensors, "stack-failure": _failure}
"""The platform studies by name (module docstring)."""


def run_platform_study(name: str, *, out: str | Path, config: Any = None,
                       platform_file: str | Path | None = None, seconds: float | None = None,
                       seed: int = 0, figures: bool = True) -> dict[str, Any]:
    """Run the platform study ``name`` (:data:`STUDIES`) and write it into ``out``.

    ``seconds``: each run's length (default: ``[scenario] seconds``, else the platform's
    :data:`~piezoavc.runs.PLATFORM_SECONDS`); the operating point is ``[scenario]``'s.  A diverged
    run is a row of the results (``diverged``, the sample and the cause), never dropped.
    """
    if name not in STUDIES:
        raise ParameterError(f"name={name!r} is invalid: allowed "
                             + ", ".join(repr(k) for k in STUDIES))
    command = f"study platform {name}"
    check_output(out, command)
    plan = _plan(None, config=config, platform_file=platform_file, seconds=seconds)
    res = STUDIES[name](plan, seed)
    pts = res.pop("points")
    runs = [p.pop("_run") for p in pts]
    sc = plan.scenario
    data = {"kind": "platform-study", "study": name, **res, "seed": seed,
            "scenario": {"f0": sc.f0, "fs": sc.fs, "n_harmonics": sc.n_harmonics,
                         "seconds": sc.seconds, "measure": sc.measure},
            "controllers": sorted({p["controller"] for p in pts}),
            "points": pts, "sources": dict(plan.sources)}
    with staged_output(out, command) as tmp:
        write_json(tmp / "results.json", data)
        rows = [f"{res['x_name']},controller,sensor,harmonic,off_db,level_db,attenuation_db,"
                "diverged"]
        for p, r in zip(pts, runs, strict=True):
            for j in sorted(r.level_off_db):
                for k in sorted(r.level_off_db[j]):
                    rows.append(f"{p['x']},{r.controller},{j},{k},{r.level_off_db[j][k]:.6g},"
                                f"{r.level_on_db[j][k]:.6g},{r.attenuation_db[j][k]:.6g},"
                                f"{str(r.diverged).lower()}")
        (tmp / "results.csv").write_text("\n".join(rows) + "\n")
        figs = []
        if figures:
            cats = res.get("categories")
            series: dict[str, list[tuple[float, float | None]]] = {}
            for p in pts:
                x = cats.index(p["x"]) if cats else float(p["x"])
                series.setdefault(p["controller"], []).append(
                    (x, None if p["diverged"] else p["worst_f0_db"]))
            figs.append(save_study_figure(
                series, path=tmp / f"{name}.png", title=f"platform study {name}: worst "
                f"sensor at f0 = {sc.f0:g} Hz", xlabel=res["x_label"],
                ylabel="attenuation at f0, worst sensor (dB)", logx=res["logx"],
                categories=cats, note=res["note"]))
            if cats:  # per sensor: every case of every controller
                groups = {f"{p['controller']}, {p['x']}": None if p["diverged"] else
                          list(p["attenuation_db"].values()) for p in pts}
                figs.append(save_sensor_bars(
                    groups, path=tmp / f"{name}_sensors.png", title=f"platform study {name}: "
                    f"every sensor at f0 = {sc.f0:g} Hz", ylabel="attenuation at f0 (dB)",
                    note=res["note"]))
        (tmp / "summary.md").write_text("\n".join(_study_summary(name, res, pts, runs, plan,
                                                                 figs)))
    return data


def _study_summary(name: str, res: dict[str, Any], pts, runs, plan: RunPlan,
                   figs: list[str]) -> list[str]:
    sc = plan.scenario
    ms = sorted({r.e_on.shape[1] for r in runs})
    floor = _noise_floor_db(plan.platform, runs[0].e_on.shape[0])
    text = [f"# piezoavc study platform {name}", "", res["note"], "",
            f"f0 = {sc.f0:g} Hz, fs = {sc.fs:g} Hz, {sc.seconds:g} s per run, the last "
            f"{sc.measure:g} s measured; levels dB re 1 m/s^2, attenuation = off - on. A "
            "diverged run is stopped by the loop's supervisor (its cause named) and measured "
            "without control from there (about 0 dB). The noise floor of one bin is "
            f"{floor:.1f} dB (2 sigma / sqrt(n)): an attenuation that takes a line near it is "
            "noise-limited, not a property of the controller.", "",
            "## Worst sensor at f0", "",
            f"| {res['x_label']} | controller | worst f0 (dB) | per sensor at f0 (dB) | "
            "range-limited (% of samples per stack) | diverged |", "|---|---|---|---|---|---|"]
    for p in pts:
        per = ", ".join(f"{a:+.1f}" for a in p["attenuation_db"].values())
        sat = ", ".join(f"{100 * f:.1f}" for f in p["saturated_fraction"].values())
        div = f"yes, sample {p['sample']} ({p['cause']})" if p["diverged"] else "no"
        text.append(f"| {p['x']} | {p['controller']} | {p['worst_f0_db']:.1f} | {per} | "
                    f"{sat} | {div} |")
    text += ["", "## Every run: every sensor, every harmonic, the total", ""]
    for p, r in zip(pts, runs, strict=True):
        text += [f"### {res['x_label']} = {p['x']}, {r.controller}", "", *_table(r), ""]
        worse = _worse(r)
        if worse:
            text += ["Worse than control off: " + "; ".join(worse) + ".", ""]
    if len(ms) > 1:
        text += [f"Sensor counts: {ms}.", ""]
    text += ["Figures: " + (", ".join(figs) if figs else "none"), ""]
    return text
