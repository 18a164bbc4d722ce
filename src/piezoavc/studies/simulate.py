"""``piezoavc simulate``: one closed-loop run of A1, A2 or H, written to an output folder."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from piezoavc.errors import require
from piezoavc.studies._output import staged_output, write_json

__all__ = ["run_simulation"]


def run_simulation(controller: str, *, out: str | Path, mu: float | None = None,
                   seconds: float = 6.0, config: Any = None, seed: int = 0,
                   figures: bool = True) -> dict[str, Any]:
    """Run ``controller`` on the plant (paper stack or ``config``) and write the results.

    Parameters
    ----------
    controller
        ``"A1"``, ``"A2"`` or ``"H"``.
    out
        Output directory: ``result.json``, ``levels.csv``, figures, ``summary.md`` (staged;
        nothing is written if the run fails or diverges).
    mu
        Step size as the README defines it: the normalised FxLMS step ``mu_bar`` for A1/A2
        (default 0.05), the Gauss-Newton step factor for H (default 1).
    seconds
        Adaptation time before freezing, s.
    config
        A loaded :class:`~piezoavc.config.PiezoavcConfig` (its stack and Preisach model,
        including ``interpolation``), or None for the paper's continuous plant.
    seed
        Seed of the secondary-path identification noise (A1).
    figures
        Write the PNG figures.

    Raises
    ------
    DivergenceError
        If the run diverges (the CLI turns it into exit code 3).
    """
    from piezoavc.control.base import get_controller
    from piezoavc.simulation.plant import Plant
    from piezoavc.simulation.runner import simulate

    get_controller(controller)  # validates the name
    require(seconds >= 1.0, "seconds", seconds, ">= 1 s")
    if mu is not None:
        require(mu > 0, "mu", mu, "> 0")
    plant = Plant(config.build_actuator()) if config is not None else Plant.paper()
    kw = {} if mu is None else {"mu": mu}
    res = simulate(controller, plant, seconds=seconds, seed=seed, **kw)
    data = res.to_dict()
    with staged_output(out) as tmp:
        write_json(tmp / "result.json", data)
        lines = ["harmonic,frequency_hz,off_db,level_db,band_level_db"]
        for k in range(1, res.amplitude.size + 1):
            key = str(k)
            lines.append(f"{k},{k * res.f0:g},{res.off_level_db[key]:.6g},"
                         f"{res.level_db[key]:.6g},{res.band_level_db[key]:.6g}")
        (tmp / "levels.csv").write_text("\n".join(lines) + "\n")
        figs: list[str] = []
        if figures:
            from piezoavc.plotting.control import save_control_figures

            figs = save_control_figures({res.controller: res}, tmp)
        lv, bl = res.level_db, res.band_level_db
        (tmp / "summary.md").write_text("\n".join([
            f"# piezoavc simulate --controller {controller}", "",
            f"Plant: {res.info['interpolation']} Preisach; adaptation {seconds:g} s, "
            f"mu = {res.info.get('mu')}; then frozen, 0.2 s settle, 1 s measured.", "",
            "Levels dB re the control-off fundamental "
            f"({res.reference:.6g} m/s^2): primary = frozen weights (exact bins), "
            "secondary = band +-25 Hz over the last adapting second.", "",
            "| harmonic | primary | secondary |", "|---|---|---|",
            *[f"| {k} | {lv[k]:.1f} | {bl[k]:.1f} |" for k in lv], "",
            f"Attenuation at f0: {res.attenuation_db:.1f} dB.", "",
            "Figures: " + ", ".join(figs), ""]))
    return data
