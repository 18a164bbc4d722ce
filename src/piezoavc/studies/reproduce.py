"""``piezoavc reproduce table1``: the paper's Table 1 simulation, plus controller H.

Runs control off, A1, A2 (A2-d) and H on the continuous plant (the physical plant, primary
numbers) and on the paper's 51x51 relay staircase, with the paper's defaults (docs §10.5:
f0 = 150 Hz, fs = 2.5 kHz, X0 = 1 um, n_W = 128, n_H = 100).  Every run adapts for
``seconds``, then the weights are frozen, the loop settles for 0.2 s and the exactly periodic
steady state is measured over 1 s (150 periods, exact bins): the **primary** levels.  The
**secondary** levels are the band power within +-25 Hz of each line over the last second of
the adaptation (still adapting).  All levels are dB re the control-off fundamental amplitude,
since the paper's dB reference is unknown (docs §11.1).
"""

from __future__ import annotations

import contextlib
import math
from pathlib import Path
from typing import Any

from piezoavc import __version__
from piezoavc.plotting.control import control_figure_jobs
from piezoavc.plotting.parallel import FigureWorker
from piezoavc.runs import build_run
from piezoavc.simulation.plant import Plant
from piezoavc.studies._output import (
    check_output,
    check_owned_file,
    json_text,
    staged_output,
    write_json,
    write_owned_file,
)

__all__ = ["PAPER_TABLE1", "reproduce_table1", "table1_markdown", "table1_plan"]

_PAPER_OFF = {"A1": -38.7, "A2": -38.1}  # implied control-off levels (docs §11.1)
PAPER_TABLE1: dict[str, dict[int, float]] = {
    name: {1: lv[0] - _PAPER_OFF[name], 2: lv[1] - _PAPER_OFF[name],
           3: lv[2] - _PAPER_OFF[name]}
    for name, lv in {"A1": (-63.7, -56.7, -45.6), "A2": (-78.7, -71.1, -77.5)}.items()
}
"""Paper's Table 1 levels relative to its implied control-off level (dB), keyed by harmonic 1-3."""

REFERENCE = ("dB re the control-off fundamental amplitude (peak) at f0 of the same plant; "
             "'level_db' = frozen weights, exactly periodic steady state, exact bins "
             "(primary); 'band_level_db' = band power within +-25 Hz of each line over the "
             "last second while still adapting (secondary)")


STAIRCASE_H = {"rel_step": 0.05, "min_step": 2.0, "mu": 0.5}
"""H on the relay staircase: the docs §10.6 perturbation (>= 5 %, floor 2 V; 1 % gives a useless
Jacobian there) and a damped Gauss-Newton step (the undamped step leaves the voltage range)."""


PAPER_SETTINGS: dict[str, dict[str, Any]] = {"A1": {"mu": 0.05, "n_taps": 128},
                                             "A2": {"mu": 0.05, "variant": "delayed",
                                                    "n_taps": 128},
                                             "H": {"n_controlled": 3}}
"""The paper's controller settings (docs §10.5): normalised step 0.05 for A1/A2 (faster
than the package's rate-invariant default, ``tau`` = 16 ms at 2.5 kHz), A2's real gain with
the path's delay (A2-d, eq. 39), three harmonics for H.  A2's harmonic generator is the
plant's own stack model (the paper's assumption of an exact model)."""


def table1_plan(name: str, seconds: float, *, options: dict[str, Any] | None = None):
    """The Table 1 run of ``name`` (:func:`piezoavc.runs.build_run`): the paper preset's
    operating point (docs §10.5: 150 Hz, 2.5 kHz, X0 = 1 um), five harmonics and ``seconds``
    of adaptation (the study's protocol), then the paper's settings and ``options``."""
    return build_run(name, plant="paper",
                     protocol={"n_harmonics": 5, "seconds": seconds},
                     protocol_source="the Table 1 study's protocol (docs §10.5)",
                     options={**PAPER_SETTINGS.get(name, {}), **(options or {})},
                     options_source="the paper's settings (docs §10.5)")


def _run_all(interpolation: str, seconds: float, seed: int, mu: dict[str, float | None]):
    out = {}
    plant = None
    for name in ("A1", "A2", "H"):
        kw: dict[str, Any] = {}
        if name == "H" and interpolation == "none":
            kw.update(STAIRCASE_H)
        if mu.get(name) is not None:
            kw["mu"] = mu[name]
        plan = table1_plan(name, seconds, options=kw)
        if plant is None:
            plant = Plant.paper(interpolation=interpolation,  # type: ignore[arg-type]
                                fs=plan.scenario.fs)
        if name == "A2":  # its generator is the plant's own stack model (docs §10.5)
            plan = table1_plan(name, seconds, options={**kw, "stack": plant.actuator})
        out[name] = plan.run(seed=seed, plant=plant)
    return plant, out


def _block(results) -> dict[str, Any]:
    first = next(iter(results.values()))
    d: dict[str, Any] = {"off": {"level_db": {k: v for k, v in first.off_level_db.items()
                                              if k <= 3},
                                 "reference_m_s2": first.reference}}
    for name, r in results.items():
        d[name] = r.summary(3)
    return d


def table1_markdown(data: dict[str, Any]) -> str:
    """Markdown table of our levels next to the paper's (dB re control-off f0)."""
    rows = ["| Plant | Algorithm | 150 Hz | 300 Hz | 450 Hz | band 150 | band 300 | band 450 "
            "| paper 150 | paper 300 | paper 450 |",
            "|---|---|---|---|---|---|---|---|---|---|---|"]

    def fmt(x: float) -> str:
        return f"{x:.1f}"

    for plant, block in (("continuous", data), ("staircase", data["staircase"])):
        off = block["off"]["level_db"]
        rows.append(f"| {plant} | off | {fmt(off[1])} | {fmt(off[2])} | {fmt(off[3])} "
                    "| | | | 0.0 | | |")
        for name in ("A1", "A2", "H"):
            r = block[name]
            lv, bl = r["level_db"], r["band_level_db"]
            p = PAPER_TABLE1.get(name, {})
            ps = [fmt(p[k]) if k in p else "–" for k in (1, 2, 3)]
            rows.append(f"| {plant} | {name} | {fmt(lv[1])} | {fmt(lv[2])} | "
                        f"{fmt(lv[3])} | {fmt(bl[1])} | {fmt(bl[2])} | {fmt(bl[3])} | "
                        f"{' | '.join(ps)} |")
    return "\n".join(rows)


def reproduce_table1(out: str | Path, *, json_path: str | Path | None = None,
                     seconds: float = 20.0, seed: int = 0, figures: bool = True,
                     mu: dict[str, float | None] | None = None) -> dict[str, Any]:
    """Run the Table 1 study and write ``table1.json``, ``table1.csv``, figures, ``summary.md``.

    Parameters
    ----------
    out
        Output directory (complete or untouched: staged in a temp folder, then moved).
    json_path
        Extra copy of the JSON (the issue's schema) at this path.
    seconds
        Adaptation time before freezing, s (same for every algorithm).
    seed
        Seed of the secondary-path identification noise.
    figures
        Write the PNG figures.
    mu
        Step sizes per algorithm (``None``: the defaults, normalised 0.05 for A1/A2 and the
        Gauss-Newton factor 1 for H).

    Returns
    -------
    dict
        The JSON data (continuous plant at top level, ``"staircase"`` for the relay plant).
    """
    mu = dict(mu or {})
    check_output(out, "reproduce table1")
    if json_path is not None:
        check_owned_file(json_path, out, "reproduce table1")
    with FigureWorker() if figures else contextlib.nullcontext() as worker, \
            staged_output(out, "reproduce table1") as tmp:
        data, md = _table1(tmp, worker, seconds=seconds, seed=seed, mu=mu)
    if json_path is not None:
        write_owned_file(json_path, json_text(data), out)
    data["_markdown"] = md
    return data


def _table1(tmp: Path, worker, *, seconds, seed, mu) -> tuple[dict[str, Any], str]:
    """:func:`reproduce_table1` into its staging folder ``tmp``.

    ``worker``: the figure worker (``None``: no figures); the continuous plant's figures
    start in it while the staircase plant runs.
    """
    _, cont = _run_all("linear", seconds, seed, mu)
    if worker is not None:
        worker.submit(control_figure_jobs(cont, tmp))
    _, stair = _run_all("none", seconds, seed, mu)
    data: dict[str, Any] = {"kind": "table1", "reference": REFERENCE}  # piezoavc.results
    data.update(_block(cont))
    data["staircase"] = _block(stair)
    plant = Plant.paper()
    a2_short = table1_plan("A2", 6.0, options={"stack": plant.actuator}).run(seed=seed,
                                                                               plant=plant)
    sc = a2_short.scenario
    data["settings"] = {"seconds": seconds, "seed": seed, "f0_hz": sc.f0, "fs_hz": sc.fs,
                        "x0_m": sc.x0, "n_w": 128, "n_h": 100, "a2_variant": "delayed (A2-d)",
                        "mu": {k: v.info.get("mu") for k, v in cont.items()},
                        "version": __version__,
                        "secondary_path": cont["A1"].info.get("secondary_path"),
                        "staircase_H": STAIRCASE_H}
    data["notes"] = {"A2_after_6s": a2_short.summary(3)}
    md = table1_markdown(data)
    write_json(tmp / "table1.json", data)
    lines = ["plant,algorithm,measurement,h1_db,h2_db,h3_db"]
    for plant, block in (("continuous", data), ("staircase", data["staircase"])):
        o = block["off"]["level_db"]
        lines.append(f"{plant},off,primary,{o[1]:.6g},{o[2]:.6g},{o[3]:.6g}")
        for name in ("A1", "A2", "H"):
            for meas, key in (("primary", "level_db"), ("secondary", "band_level_db")):
                v = block[name][key]
                lines.append(f"{plant},{name},{meas},{v[1]:.6g},{v[2]:.6g},{v[3]:.6g}")
    (tmp / "table1.csv").write_text("\n".join(lines) + "\n")
    figs: list[str] = []
    if worker is not None:  # the two plants' figures on two cores (plotting.parallel)
        worker.submit(control_figure_jobs(stair, tmp, prefix="staircase_"))
        figs += worker.finish()
    a1, a2, h = data["A1"], data["A2"], data["H"]
    summary = [
        "# Table 1 reproduction (piezoavc reproduce table1)", "",
        f"Reference: {REFERENCE}.", "",
        f"Adaptation {seconds:g} s per algorithm, then frozen; 0.2 s settle, 1 s measured.",
        "", md, "",
        "## Findings", "",
        f"* A1 attenuates f0 by {a1['attenuation_db']:.1f} dB; its 2f0/3f0 levels are "
        f"{a1['level_db'][2]:.1f} / {a1['level_db'][3]:.1f} dB (paper "
        f"{PAPER_TABLE1['A1'][2]:.1f} / {PAPER_TABLE1['A1'][3]:.1f}).",
        f"* A2 (A2-d) attenuates f0 by {a2['attenuation_db']:.1f} dB; 2f0/3f0 lower than "
        f"A1 by {a1['level_db'][2] - a2['level_db'][2]:.1f} / "
        f"{a1['level_db'][3] - a2['level_db'][3]:.1f} dB (paper 14.4 / 32). After "
        f"only 6 s: {a1['level_db'][2] - data['notes']['A2_after_6s']['level_db'][2]:.1f}"
        f" / {a1['level_db'][3] - data['notes']['A2_after_6s']['level_db'][3]:.1f} dB "
        "(the 2f0 mode of the reference is ~30 dB weaker and converges slowly).",
        f"* H: f0/2f0/3f0 at {h['level_db'][1]:.1f} / {h['level_db'][2]:.1f} / "
        f"{h['level_db'][3]:.1f} dB.",
        "* Staircase plant: the output only moves when a grid node is crossed, so the "
        "map from the command to the harmonics is a jump function; no controller gets "
        "far below -25 ... -45 dB there (see the staircase rows).", "",
        *_total_error_lines(cont, stair), "",
        "Figures: " + ", ".join(figs), ""]
    (tmp / "summary.md").write_text("\n".join(summary))
    return data, md


def _total_error_lines(cont, stair) -> list[str]:
    """The whole frozen error (every frequency), and which controller raises it."""
    lines = ["## Total error", "",
             "RMS of the whole frozen error signal (every frequency, not only the lines "
             "above), m/s^2:", "", "| plant | off | A1 | A2 | H |", "|---|---|---|---|---|"]
    raised = []
    for plant, res in (("continuous", cont), ("staircase", stair)):
        off = next(iter(res.values())).off_rms
        lines.append(f"| {plant} | {off:.4g} | " + " | ".join(
            f"{res[n].error_rms:.4g}" for n in ("A1", "A2", "H")) + " |")
        raised += [f"{n} on the {plant} plant" for n in ("A1", "A2", "H")
                   if res[n].error_rms > off]
    lines.append("")
    lines.append("Raises the total vibration above control-off: " + (", ".join(raised)
                                                                    if raised else "none") +
                 ".")
    return lines


def _finite(x: float) -> bool:
    return math.isfinite(x)
