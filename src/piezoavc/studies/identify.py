"""CLI-facing identification studies: synthetic data, Preisach/FORC/stack fits into --out DIR.

Each ``identify`` study writes ``model.json`` (:mod:`piezoavc.identification.modelfile`),
``fit_report.json``, ``fit_report.md`` and PNG figures.  Everything is staged in a temporary
folder and moved in only when the fit succeeded: bad data or a failed fit leave no output.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from piezoavc.errors import ParameterError
from piezoavc.studies._output import staged_output, write_json

__all__ = ["run_identify_forc", "run_identify_preisach", "run_identify_stack",
           "run_measure_synth"]


def run_measure_synth(
    config: Any,
    *,
    out: Path,
    kind: str = "stack",
    noise: float = 0.0,
    offset: float = 0.0,
    adc_bits: int | None = None,
    amplitude: float | None = None,
    frequency: float = 150.0,
    samples_per_cycle: int = 60,
    n_cycles: int = 8,
    n_transient: int = 2,
    forc: bool = False,
    seed: int = 0,
) -> Path:
    """Write a synthetic measurement of the configured actuator to ``out`` (.csv/.npz/.mat).

    ``kind="stack"``: the full actuator (Sawyer-Tower + vibrometer columns); ``"preisach"``:
    the Preisach model alone.  ``forc=True`` writes a FORC excitation response instead
    (:func:`piezoavc.identification.forc.forc_excitation`).
    """
    from piezoavc.identification.synthetic import synthesize

    act = config.build_actuator()
    model = act if kind == "stack" else act.hysteresis
    if kind not in ("stack", "preisach"):
        raise ParameterError(f"kind={kind!r} is invalid: allowed 'stack' or 'preisach'")
    out = Path(out)
    if forc:
        from piezoavc.identification.forc import synthesize_forc

        s = synthesize_forc(act.hysteresis, geometry=act.geometry, noise=noise, seed=seed)
    else:
        s = synthesize(model, amplitude=amplitude, frequency=frequency,
                       samples_per_cycle=samples_per_cycle, n_cycles=n_cycles,
                       n_transient=n_transient, geometry=act.geometry, noise=noise,
                       offset=offset, adc_bits=adc_bits, seed=seed,
                       motion_sensor="velocity" if kind == "stack" else "none")
    out.parent.mkdir(parents=True, exist_ok=True)
    return s.write(str(out))


def _write_fit(tmp: Path, fit: Any, model: Any, *, kind: str, period: float | None,
               extra: dict[str, Any]) -> None:
    from piezoavc.identification.modelfile import save_model
    from piezoavc.plotting.identification import save_fit_figures

    save_model(tmp / "model.json", model, kind=kind, fit=fit)
    report = fit.to_dict()
    report.update(extra)
    write_json(tmp / "fit_report.json", report)
    md = fit.to_markdown()
    if extra:
        md += "\n## Data\n\n" + "\n".join(f"- {k}: {v}" for k, v in extra.items()
                                          if not isinstance(v, dict)) + "\n"
    (tmp / "fit_report.md").write_text(md, encoding="utf-8")
    save_fit_figures(fit, tmp, period=period)


def _grid(config: Any, E: Any) -> dict[str, Any]:
    p = config.preisach
    lo, hi = float(E.min()), float(E.max())
    tol = 0.02 * (p.e_max - p.e_min)
    if p.e_min - tol <= lo and hi <= p.e_max + tol:
        return {"e_min": p.e_min, "e_max": p.e_max, "n": p.n}
    e = max(abs(lo), abs(hi))
    return {"e_min": -e, "e_max": e, "n": p.n}


def run_identify_preisach(
    config: Any,
    data: Path,
    *,
    out: Path,
    frequency: float | None = None,
    kappa: float = 1.0,
    threshold: float = 0.05,
    series_capacitance: float | None = None,
) -> Any:
    """Parametric Preisach fit of the P-E loop in ``data``; writes into ``out``.

    The grid and normalisation come from the configuration (``[preisach]``), the geometry
    from ``[stack]``.  Returns the :class:`~piezoavc.identification.result.FitResult`.
    """
    from piezoavc.identification.fit import fit_preisach
    from piezoavc.identification.measurements import average_cycles, load_measurement

    geom = config.build_geometry()
    meas = load_measurement(data, geometry=geom, require=["polarization"],
                            series_capacitance=series_capacitance)
    cyc = average_cycles(meas, frequency=frequency)
    fit = fit_preisach(cyc, normalisation=config.preisach.normalisation, kappa=kappa,
                       interpolation="linear", nrmse_threshold=threshold,
                       **_grid(config, cyc.field))
    fit.raise_if_failed()
    with staged_output(out) as tmp:
        _write_fit(tmp, fit, fit.model, kind="preisach", period=cyc.period,
                   extra={"data": str(data), "cycles": cyc.to_dict()})
    return fit


def run_identify_forc(
    config: Any,
    data: Path,
    *,
    out: Path,
    smoothing: float | None = None,
    threshold: float = 0.05,
    series_capacitance: float | None = None,
) -> Any:
    """Everett table from FORC data (:mod:`piezoavc.identification.forc`); writes into ``out``."""
    from piezoavc.identification.forc import fit_forc
    from piezoavc.identification.measurements import load_measurement

    geom = config.build_geometry()
    meas = load_measurement(data, geometry=geom, require=["polarization"],
                            series_capacitance=series_capacitance)
    fit = fit_forc(meas, n=config.preisach.n, smoothing=smoothing, nrmse_threshold=threshold)
    fit.raise_if_failed()
    with staged_output(out) as tmp:
        _write_fit(tmp, fit, fit.model, kind="forc", period=None, extra={"data": str(data)})
    return fit


def run_identify_stack(
    config: Any,
    data: Path,
    *,
    preisach: Path,
    out: Path,
    frequency: float | None = None,
    threshold: float = 0.05,
    series_capacitance: float | None = None,
    correct_preisach: bool = True,
) -> Any:
    """Ferro-electro-elastic coefficient fit (:func:`.stack_fit.fit_stack`); writes into ``out``."""
    from piezoavc.hysteresis import PreisachModel
    from piezoavc.identification.measurements import average_cycles, load_measurement
    from piezoavc.identification.modelfile import load_model
    from piezoavc.identification.stack_fit import fit_stack

    pre = load_model(preisach)
    if not isinstance(pre, PreisachModel):
        raise ParameterError(f"preisach={str(preisach)!r} is invalid: allowed a Preisach or "
                             "FORC model file (kind 'preisach' or 'forc')")
    geom = config.build_geometry()
    meas = load_measurement(data, geometry=geom, require=["polarization", "displacement"],
                            series_capacitance=series_capacitance)
    cyc = average_cycles(meas, frequency=frequency)
    fit = fit_stack(cyc, pre, geometry=geom, material=config.build_material(),
                    nrmse_threshold=threshold, correct_preisach=correct_preisach)
    fit.raise_if_failed()
    with staged_output(out) as tmp:
        _write_fit(tmp, fit, fit.model, kind="stack", period=cyc.period,
                   extra={"data": str(data), "preisach_model": str(preisach),
                          "cycles": cyc.to_dict()})
    return fit
