"""CLI-facing identification studies: synthetic data, Preisach/FORC/stack fits into --out DIR.

Each ``identify`` study writes ``model.json`` (:mod:`piezoavc.identification.modelfile`),
``fit_report.json``, ``summary.md`` (the fit report) and PNG figures.  Everything is staged
in a temporary folder and moved in only when the fit succeeded: bad data or a failed fit
leave no output.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from piezoavc.errors import ParameterError, require
from piezoavc.hysteresis import PreisachModel
from piezoavc.hysteresis.creep import log_creep, log_eigenvalues
from piezoavc.hysteresis.fit_creep import fit_pi_creep, staircase
from piezoavc.identification.compare import (
    FAMILY_NAMES,
    PEContext,
    VxContext,
    compare_families,
    random_family_model,
    save_family_model,
    synthesize_family,
)
from piezoavc.identification.fit import fit_preisach
from piezoavc.identification.forc import fit_forc, fit_forc_record, synthesize_forc
from piezoavc.identification.layouts import LAYOUTS, write_layout
from piezoavc.identification.measurements import average_cycles, load_measurement
from piezoavc.identification.modelfile import load_model, save_model
from piezoavc.identification.plausibility import check_polarization, check_record, check_stroke
from piezoavc.identification.readers import ImportOptions
from piezoavc.identification.result import FitError
from piezoavc.identification.stack_fit import fit_stack
from piezoavc.identification.synthetic import SensorModel, synthesize
from piezoavc.identification.vx import (
    VX_NOTE,
    _displacement_record,
    fit_preisach_vx,
    fit_stack_vx,
    polarization_equivalent,
)
from piezoavc.paper import PAPER_F0
from piezoavc.plotting.compare import plot_comparison
from piezoavc.plotting.identification import save_fit_figures
from piezoavc.studies._output import (
    check_file_output,
    check_output,
    staged_file,
    staged_output,
    write_json,
)

__all__ = ["import_options", "load_record", "run_identify_compare", "run_identify_forc",
           "run_identify_preisach", "run_identify_stack", "run_measure_synth"]


def import_options(columns: list[str] | None = None, units: list[str] | None = None) -> Any:
    """:class:`~piezoavc.identification.readers.ImportOptions` from ``NAME=VALUE`` strings.

    ``columns``: ``time="Time (s)"``; ``units``: ``displacement="10 um/V"``.
    """
    def pairs(items: list[str] | None, what: str) -> dict[str, str]:
        out: dict[str, str] = {}
        for item in items or []:
            name, sep, value = str(item).partition("=")
            name, value = name.strip(), value.strip().strip('"').strip("'")
            if not sep or not name or not value:
                raise ParameterError(f"--{what} {item!r} is invalid: allowed NAME=VALUE, e.g. "
                                     + ('time="Time (s)"' if what == "column"
                                        else 'displacement="10 um/V"'))
            if name in out:
                raise ParameterError(f"--{what} {name} is given twice: allowed once")
            out[name] = value
        return out

    return ImportOptions(columns=pairs(columns, "column"), units=pairs(units, "unit"))


def load_record(config: Any, data: Path, *, require: list[str], columns: list[str] | None = None,
                units: list[str] | None = None, description: Path | None = None,
                series_capacitance: float | None = None, frequency: float | None = None,
                uniform: bool = True, steps: bool = False) -> Any:
    """Load and validate ``data`` with the configuration's geometry, then check plausibility.

    Before any fit, :func:`~piezoavc.identification.plausibility.check_record` checks the
    layer field against the ceramic's breakdown, the stroke against the stack's height and
    its linear free stroke, the Sawyer-Tower capacitor against the stack's capacitance and
    the polarization against the material's saturation and permittivity.  A velocity record
    is checked on its cycle-averaged displacement (when it has a period).
    """
    meas = load_measurement(data, geometry=config.build_geometry(), require=require,
                            series_capacitance=series_capacitance, frequency=frequency,
                            options=import_options(columns, units), description=description,
                            uniform=uniform, steps=steps)
    material = config.build_material()
    check_record(meas, material, source=str(data))
    if meas.velocity is not None and meas.displacement is None and uniform:
        try:
            cyc = average_cycles(meas)
        except ParameterError:
            cyc = None  # not periodic: the fit's own step reports it
        if cyc is not None and cyc.displacement is not None:
            u = meas.metadata.get("units", {}).get("velocity")
            check_stroke(cyc.field, cyc.displacement, meas.geometry, material.d33,
                         source=str(data), unit_note=(f" (from the velocity, given in {u!r})"
                                                      if u else " (from the velocity)"))
    return meas


def run_measure_synth(
    config: Any,
    *,
    out: Path,
    kind: str = "stack",
    noise: float = 0.0,
    offset: float = 0.0,
    adc_bits: int | None = None,
    amplitude: float | None = None,
    frequency: float = PAPER_F0,
    samples_per_cycle: int = 60,
    n_cycles: int = 8,
    n_transient: int = 2,
    forc: bool = False,
    seed: int = 0,
    layout: str | None = None,
    model: str | None = None,
    step: dict[str, Any] | None = None,
    stack: tuple[Any, float] | None = None,
) -> list[Path]:
    """Write a synthetic measurement of the configured actuator; returns the files written.

    ``stack``: ``(actuator, gain)`` of a platform's stack instead of the configured actuator
    (:meth:`~piezoavc.actuator.platform.Platform.stack_actuator`: its own Preisach surface and
    stroke gain) with ``kind`` ``"stack"``, ``"vx"`` or ``"preisach"`` (the same programme
    as for the single stack, so ``identify stack`` / ``identify preisach`` fit it).

    ``kind="stack"``: the full actuator (Sawyer-Tower + vibrometer columns); ``"vx"``: a
    voltage-displacement record (no charge channel); ``"preisach"``: the Preisach model
    alone; ``"pe"`` (with ``model``): a P-E record of a family model on the field.
    ``forc=True`` writes a FORC excitation response instead
    (:func:`piezoavc.identification.forc.forc_excitation`; with ``kind="vx"`` the stack's
    displacement).  ``layout`` (default: by the suffix of ``out``) is one of
    :data:`piezoavc.identification.layouts.LAYOUTS`, or ``"all"``: then ``out`` is a folder
    that receives one file per layout.  Scope and WAV layouts get a description file
    ``<file>.toml`` (pass it with ``--description``).

    ``model`` (with ``kind="vx"``): a record of a random model of that hysteresis family
    instead of the stack (one of :data:`~piezoavc.identification.compare.FAMILY_NAMES`;
    parameters drawn from ``seed``, docs §16.9), under the amplitude-swinging sine of
    :func:`~piezoavc.identification.compare.family_excitation`; ``noise`` on the
    displacement only (the voltage column is the drive as commanded).  ``kind="pe"`` with
    ``model``: the same family's model as an operator on the field (``E`` V/m -> ``P``
    C/m^2, :class:`~piezoavc.identification.compare.PEContext`, docs §16.9.1), columns
    ``time``, ``field``, ``polarization``; ``amplitude`` is then the field amplitude (V/m)
    and ``noise`` on the polarization.

    ``kind="step"``: a step/staircase programme (docs §16.11): ``step`` holds ``levels``
    (V, held in turn from rest), ``dwell`` (s per level), ``fs`` (Hz) and ``gamma`` (creep
    per decade); the creep-free displacement (the stack's, or with ``model`` the family
    model's) gets the logarithmic creep of each step (:func:`~piezoavc.hysteresis.creep.
    log_creep`, ``t0 = 0.1`` s), ``noise`` on the displacement.  Columns ``time``,
    ``voltage``, ``displacement``; :func:`~piezoavc.hysteresis.fit_creep.fit_pi_creep`
    identifies from it.
    """
    if kind not in ("stack", "preisach", "vx", "pe", "step"):
        raise ParameterError(f"kind={kind!r} is invalid: allowed 'stack', 'vx', 'preisach', "
                             "'pe' or 'step'")
    if kind == "pe" and model is None:
        raise ParameterError("--kind pe is invalid without --model: allowed --kind pe --model "
                             f"NAME ({', '.join(FAMILY_NAMES)}); the configured stack's P-E "
                             "record is --kind preisach")
    if kind == "step":
        if step is None or forc:
            raise ParameterError("--kind step is invalid without its programme (levels, "
                                 "dwell, fs, gamma) or with --forc: allowed --levels, "
                                 "--dwell, --sample-rate, --creep")
        if offset or adc_bits is not None:
            raise ParameterError("--offset/--adc-bits are invalid with --kind step: allowed "
                                 "--noise (on the displacement)")
    elif model is not None:
        if model not in FAMILY_NAMES:
            raise ParameterError(f"--model {model!r} is invalid: allowed "
                                 f"{', '.join(FAMILY_NAMES)}")
        if kind not in ("vx", "pe") or forc:
            raise ParameterError(f"--model {model} is invalid with --kind {kind}"
                                 f"{' --forc' if forc else ''}: allowed with --kind vx (a "
                                 "voltage-displacement record) or pe (a P-E record), without "
                                 "--forc")
        if offset or adc_bits is not None:
            raise ParameterError("--offset/--adc-bits are invalid with --model: allowed "
                                 "--noise (on the voltage and the displacement)")
    gain = 1.0
    if stack is not None:
        if kind not in ("stack", "vx", "preisach") or forc or model is not None:
            raise ParameterError(f"--platform-stack is invalid with --kind {kind}"
                                 f"{' --forc' if forc else ''}"
                                 f"{' --model ' + model if model else ''}: allowed --kind "
                                 "stack, vx or preisach (the sine programme of one stack)")
        act, gain = stack
    else:
        act = config.build_actuator()
    out = Path(out)
    if layout is None:
        by_suffix = {".csv": "csv", ".txt": "txt", ".npz": "npz", ".mat": "mat",
                     ".tdms": "tdms", ".wav": "wav", ".nc": "nc"}
        layout = by_suffix.get(out.suffix.lower())
        if layout is None:
            raise ParameterError(f"out={str(out)!r} has suffix {out.suffix!r}: allowed "
                                 f"{', '.join(sorted(by_suffix))}, or give --layout")
    if layout != "all" and layout not in LAYOUTS:
        raise ParameterError(f"layout={layout!r} is invalid: allowed {', '.join(LAYOUTS)} or "
                             "'all'")
    if layout == "all":
        check_output(out, "measure synth")
    else:
        check_file_output(out)
    if kind == "step":
        cols, meta = _step_record(config, act, step, model=model, noise=noise, seed=seed), {}
    elif model is not None:
        ctx = (VxContext if kind == "vx" else PEContext).from_config(config)
        rec = synthesize_family(model, seed=seed, noise=noise, amplitude=amplitude,
                                frequency=frequency, samples_per_cycle=samples_per_cycle,
                                n_cycles=n_cycles, n_transient=n_transient, ctx=ctx)
        cols, meta = dict(rec["columns"]), {}
    elif forc:
        s = synthesize_forc(act.hysteresis, geometry=act.geometry, noise=noise, seed=seed)
        cols, meta = dict(s.columns), dict(s.metadata)
        if kind == "vx":  # the stack's displacement under the same programme
            E = s.truth["field"]
            d = np.asarray(act.copy().simulate(act.geometry.voltage(E)).displacement)
            cols.pop("polarization")
            cols["displacement"] = SensorModel(noise=noise).apply(
                d, np.random.default_rng(seed + 1))
    else:
        model = act.hysteresis if kind == "preisach" else act
        s = synthesize(model, amplitude=amplitude, frequency=frequency,
                       samples_per_cycle=samples_per_cycle, n_cycles=n_cycles,
                       n_transient=n_transient, geometry=act.geometry, noise=noise,
                       offset=offset, adc_bits=adc_bits, seed=seed,
                       polarization_sensor="direct" if kind == "vx" else "sawyer_tower",
                       motion_sensor={"stack": "velocity", "vx": "displacement",
                                      "preisach": "none"}[kind], gain=gain)
        cols, meta = dict(s.columns), dict(s.metadata)
        if kind == "vx":
            cols.pop("polarization")
    written: list[Path] = []
    if layout == "all":
        with staged_output(out, "measure synth") as tmp:
            for name, suffix in LAYOUTS.items():
                f, desc = write_layout(tmp / f"record.{name}{suffix}", cols, name,
                                       metadata=meta)
                written += [out / f.name] + ([out / desc.name] if desc is not None else [])
        return written
    with staged_file(out) as tmp:
        f, desc = write_layout(tmp, cols, layout, metadata=meta)
        written += [out.parent / f.name] + ([out.parent / desc.name] if desc is not None
                                           else [])
    return written


def _step_record(config: Any, act: Any, step: dict[str, Any], *, model: str | None,
                 noise: float, seed: int) -> dict[str, np.ndarray]:
    """The columns of a step/staircase record with logarithmic creep (docs §16.11)."""
    lv = np.asarray(step["levels"], dtype=float)
    u_lo, u_hi = act.voltage_range
    require(lv.size >= 1 and bool(np.all((lv >= u_lo) & (lv <= u_hi))), "--levels",
            step["levels"], f"voltages within the stack's range [{u_lo:g}, {u_hi:g}] V")
    fs = float(step["fs"])
    u = staircase(lv, float(step["dwell"]), fs)
    if model is None:
        x = np.asarray(act.copy().simulate(u).displacement, dtype=float)
    else:
        require(model in FAMILY_NAMES, "--model", model, f"one of {', '.join(FAMILY_NAMES)}")
        _, predict = random_family_model(model, np.random.default_rng(seed),
                                         amplitude=float(np.max(np.abs(lv))),
                                         ctx=VxContext.from_config(config))
        x = np.asarray(predict(u), dtype=float)
    y = log_creep(x, fs, gamma=float(step["gamma"]), t0=0.1)
    y = SensorModel(noise=noise).apply(y, np.random.default_rng(seed + 1))
    return {"time": np.arange(u.size) / fs, "voltage": u, "displacement": y}


def _write_fit(tmp: Path, fit: Any, model: Any, *, kind: str, period: float | None,
               extra: dict[str, Any]) -> None:
    save_model(tmp / "model.json", model, kind=kind, fit=fit)
    report = fit.to_dict()
    report.update(extra)
    write_json(tmp / "fit_report.json", report)
    md = fit.to_markdown()
    if extra:
        md += "\n## Data\n\n" + "\n".join(f"- {k}: {v}" for k, v in extra.items()
                                          if not isinstance(v, dict)) + "\n"
    figs = save_fit_figures(fit, tmp, period=period)
    md += ("\n## Files\n\n`model.json` (the model, for `load_model`), `fit_report.json` (every "
           "number), figures: " + ", ".join(f"`{f}`" for f in (figs or [])) + ".\n")
    (tmp / "summary.md").write_text(md, encoding="utf-8")


def _grid(config: Any, E: Any) -> dict[str, Any]:
    p = config.preisach
    lo, hi = float(E.min()), float(E.max())
    tol = 0.02 * (p.e_max - p.e_min)
    if p.e_min - tol <= lo and hi <= p.e_max + tol:
        return {"e_min": p.e_min, "e_max": p.e_max, "n": p.n}
    e = max(abs(lo), abs(hi))
    return {"e_min": -e, "e_max": e, "n": p.n}


def _has_output(meas: Any, data: Path) -> str:
    """``"polarization"`` (P-E record) or ``"displacement"`` (V-x record)."""
    if meas.polarization is not None:
        return "polarization"
    if meas.displacement is not None or meas.velocity is not None:
        return "displacement"
    raise ParameterError(f"{data}: missing column 'polarization' or 'sawyer_tower_voltage' "
                         "(P-E record) or 'displacement' or 'velocity' (V-x record): allowed "
                         "columns time, voltage or field, and one of those (SI units, or map "
                         "them with --column / --unit)")


def _beta(config: Any) -> float:
    """The configured polarization rate beta (F/m), held by V-x fits."""
    return float(config.build_actuator().coefficients.beta)


def _check_fitted(fit: Any, data: Path) -> None:
    """Fail (naming the file) when the fit failed or its loop is implausible."""
    if not fit.success:
        raise FitError(f"{data}: {fit.kind} fit failed: {fit.message}")
    if fit.success and fit.model is not None:
        model = fit.model.hysteresis if fit.kind == "stack" else fit.model
        E = np.linspace(model.e_min, model.e_max, 201)
        m = model.copy()
        m.reset()
        check_polarization(m.run(np.concatenate([E[::-1], E])), what="the fitted model's "
                           "loop (at full range)", source=str(data))


def run_identify_preisach(
    config: Any,
    data: Path,
    *,
    out: Path,
    frequency: float | None = None,
    kappa: float = 1.0,
    threshold: float = 0.05,
    series_capacitance: float | None = None,
    columns: list[str] | None = None,
    units: list[str] | None = None,
    description: Path | None = None,
) -> Any:
    """Parametric Preisach fit of the P-E loop, or of a V-x record's equivalent; into ``out``.

    The grid and normalisation come from the configuration (``[preisach]``), the geometry
    from ``[stack]``.  A record without a charge channel is fitted through its polarization
    equivalent (:func:`~piezoavc.identification.vx.fit_preisach_vx`, ``beta`` held at the
    configured value).  Returns the :class:`~piezoavc.identification.result.FitResult`.
    """
    # --frequency is a scalar like the others: it must agree with a file's value
    check_output(out, "identify preisach")
    meas = load_record(config, data, require=[], columns=columns, units=units,
                       description=description, series_capacitance=series_capacitance,
                       frequency=frequency)
    kind = _has_output(meas, data)
    cyc = average_cycles(meas)
    opts = dict(normalisation=config.preisach.normalisation, kappa=kappa,
                interpolation="linear", nrmse_threshold=threshold, **_grid(config, cyc.field))
    if kind == "polarization":
        fit = fit_preisach(cyc, **opts)
        model = None
    else:
        fit, model = _preisach_vx(config, meas, cyc, opts, threshold, data)
    _check_fitted(fit, data)
    with staged_output(out, "identify preisach") as tmp:
        _write_fit(tmp, fit, model if model is not None else fit.model, kind="preisach",
                   period=cyc.period,
                   extra={"data": str(data), "channel": kind, "cycles": cyc.to_dict()})
    return fit


def _preisach_vx(config: Any, meas: Any, cyc: Any, opts: dict[str, Any], threshold: float,
                 data: Path) -> tuple[Any, Any]:
    """A Preisach model from a V-x record: the parametric surface, else a free Everett table.

    The surface of eqs. (15)-(16) has positive weights: its loop rises with the field.  A
    record whose displacement falls as ``E3 = field_sign U / h`` rises (a stack that extends
    with the voltage under ``field_sign = -1``, any textbook loop of another model) or whose
    shape the surface cannot follow is fitted as ``identify stack`` does: the Everett table
    freely on the whole record (:func:`~piezoavc.identification.vx.fit_stack_vx`).  Returns
    the fit and the Preisach model to write (None: the fit's own model).
    """
    import dataclasses

    geom, material, beta = config.build_geometry(), config.build_material(), _beta(config)
    E = np.asarray(cyc.field, float)
    x = np.asarray(cyc.displacement, float)
    Ec = E - E.mean()
    slope = float(Ec @ (x - x.mean())) * material.d33
    if slope < 0:
        why = (f"the displacement falls as the field E3 = {'-' if geom.field_sign < 0 else ''}"
               "U/h rises, the surface's loop rises with the field")
    else:
        try:
            fit = fit_preisach_vx(cyc, geometry=geom, material=material, beta=beta, **opts)
        except ParameterError as exc:
            why = str(exc)
        else:
            if fit.success:
                return fit, None
            why = fit.message
    sf = fit_stack_vx(meas, geometry=geom, material=material, beta=beta,
                      e_min=opts["e_min"], e_max=opts["e_max"], n=opts["n"],
                      nrmse_threshold=threshold)
    if not sf.success:
        raise FitError(f"{data}: identify preisach: neither the parametric surface of eqs. "
                       f"(15)-(16) ({why}) nor a free Everett table ({sf.message}) reproduce "
                       "this voltage-displacement record; `piezoavc identify stack` fits the "
                       "stack model to it (the same free table, with its own --threshold)")
    note = (f"the parametric surface of eqs. (15)-(16) does not represent this loop: {why}; "
            "the Everett table is fitted freely to the whole record, as `identify stack` "
            "does (the model file holds the table, not surface parameters).")
    msg = sf.message.removeprefix("V-x stack model; ")
    fit = dataclasses.replace(sf, message=f"free Everett table (the parametric surface does "
                              f"not fit: {why}); {msg}", notes=(note, *sf.notes))
    return fit, sf.model.hysteresis


def run_identify_forc(
    config: Any,
    data: Path,
    *,
    out: Path,
    smoothing: float | None = None,
    threshold: float = 0.05,
    series_capacitance: float | None = None,
    columns: list[str] | None = None,
    units: list[str] | None = None,
    description: Path | None = None,
) -> Any:
    """Everett table from a record with reversal curves (:mod:`.forc`); writes into ``out``.

    Any sampling (also irregular); a V-x record is fitted through its polarization
    equivalent (``beta`` held, :mod:`piezoavc.identification.vx`).
    """
    check_output(out, "identify forc")
    meas = load_record(config, data, require=[], columns=columns, units=units,
                       description=description, series_capacitance=series_capacitance,
                       uniform=False)
    kind = _has_output(meas, data)
    if kind == "polarization":
        fit = fit_forc(meas, n=config.preisach.n, smoothing=smoothing,
                       nrmse_threshold=threshold)
    else:
        b = _beta(config)
        y = polarization_equivalent(_displacement_record(meas), geometry=meas.geometry,
                                    material=config.build_material(), beta=b)
        fit = fit_forc_record(meas, n=config.preisach.n, smoothing=smoothing,
                              nrmse_threshold=threshold, output="polarization equivalent",
                              signal=y)
        import dataclasses

        fit = dataclasses.replace(fit, notes=(VX_NOTE.format(beta=b), *fit.notes))
    _check_fitted(fit, data)
    with staged_output(out, "identify forc") as tmp:
        _write_fit(tmp, fit, fit.model, kind="forc", period=None,
                   extra={"data": str(data), "channel": kind})
    return fit


def run_identify_stack(
    config: Any,
    data: Path,
    *,
    preisach: Path | None,
    out: Path,
    frequency: float | None = None,
    threshold: float = 0.05,
    series_capacitance: float | None = None,
    correct_preisach: bool = True,
    columns: list[str] | None = None,
    units: list[str] | None = None,
    description: Path | None = None,
) -> Any:
    """Stack model: coefficient fit (:func:`.stack_fit.fit_stack`) or V-x fit; into ``out``.

    With a charge channel, ``preisach`` (a Preisach/FORC model file) is required and the
    coefficients of eqs. (8), (13), (14) are fitted.  A V-x record (no charge channel) gives
    :func:`~piezoavc.identification.vx.fit_stack_vx`: the Everett table fitted to the record
    (or ``preisach`` rescaled), ``beta`` held at the configured value, ``d = g = 0``.
    """
    pre = None
    if preisach is not None:
        pre = load_model(preisach)
        if not isinstance(pre, PreisachModel):
            raise ParameterError(f"preisach={str(preisach)!r} is invalid: allowed a Preisach or "
                                 "FORC model file (kind 'preisach' or 'forc')")
    geom = config.build_geometry()
    check_output(out, "identify stack")
    meas = load_record(config, data, require=["displacement"], columns=columns, units=units,
                       description=description, series_capacitance=series_capacitance,
                       frequency=frequency)
    kind = _has_output(meas, data)
    period = None
    extra: dict[str, Any] = {"data": str(data), "channel": kind}
    if kind == "polarization":
        if pre is None:
            raise ParameterError(f"{data}: a record with a charge channel needs --preisach "
                                 "MODEL.json (identify preisach or forc first)")

        cyc = average_cycles(meas)
        fit = fit_stack(cyc, pre, geometry=geom, material=config.build_material(),
                        nrmse_threshold=threshold, correct_preisach=correct_preisach)
        period = cyc.period
        extra["cycles"] = cyc.to_dict()
    else:
        p = config.preisach
        fit = fit_stack_vx(meas, geometry=geom, material=config.build_material(),
                           beta=_beta(config), preisach=pre, e_min=p.e_min, e_max=p.e_max,
                           n=p.n, nrmse_threshold=threshold)
        period = float(meas.time[-1] - meas.time[0]) * meas.n_samples / max(
            meas.n_samples - 1, 1)
    if preisach is not None:
        extra["preisach_model"] = str(preisach)
    _check_fitted(fit, data)
    with staged_output(out, "identify stack") as tmp:
        _write_fit(tmp, fit, fit.model, kind="stack", period=period, extra=extra)
    return fit


def run_identify_compare(
    config: Any,
    data: Path,
    *,
    out: Path,
    holdout: float = 0.3,
    plays: int = 10,
    dead_zones: int = 2,
    families: list[str] | None = None,
    columns: list[str] | None = None,
    units: list[str] | None = None,
    description: Path | None = None,
) -> Any:
    """Every hysteresis family fitted on a V-x or P-E record, compared (docs §16.9); into ``out``.

    The route follows the record: a polarization (or Sawyer-Tower) column makes it a P-E
    record, fitted field (V/m) -> polarization (C/m^2) with
    :class:`~piezoavc.identification.compare.PEContext` (every model file an operator on the
    field, for ``simulate --stack``, docs §16.9.1); otherwise a V-x record, voltage (V) ->
    displacement (m) with :class:`~piezoavc.identification.compare.VxContext`.  The first
    ``1 - holdout`` of the record trains every family
    (:func:`~piezoavc.identification.compare.compare_families`), the rest is held out.
    Writes ``model_<family>.json`` per family, ``comparison.json`` and ``comparison.csv``
    (the table), ``loops.png`` (the held-out loops overlaid) and ``summary.md``.  Returns the
    :class:`~piezoavc.identification.compare.Comparison`.
    """
    fams = tuple(families) if families else FAMILY_NAMES
    for f in fams:
        if f not in FAMILY_NAMES:
            raise ParameterError(f"--family {f!r} is invalid: allowed {', '.join(FAMILY_NAMES)}")
    if len(set(fams)) != len(fams):
        raise ParameterError(f"--family {list(fams)} is invalid: allowed each family once")
    check_output(out, "identify compare")
    meas = load_record(config, data, require=[], columns=columns, units=units,
                       description=description)
    if _has_output(meas, data) == "polarization":
        u, y = np.asarray(meas.field, float), np.asarray(meas.polarization, float)
        n_tr = int(round((1.0 - holdout) * u.size))  # the training part, as compare's
        Et, Pt = u[:n_tr], y[:n_tr]
        if float((Et - Et.mean()) @ (Pt - Pt.mean())) < 0.0:
            raise ParameterError(f"{data}: column 'polarization' falls as the field rises: "
                                 "allowed a P-E record whose polarization P3 (C/m^2) rises "
                                 "with the field E3 (V/m); check the column's sign (or the "
                                 "geometry's field_sign for a voltage column)")
        ctx: Any = PEContext.from_config(config)
    else:
        u = (np.asarray(meas.voltage, float) if meas.voltage is not None
             else np.asarray(meas.geometry.voltage(meas.field), float))
        y = _displacement_record(meas)
        ctx = VxContext.from_config(config)
    cmp = compare_families(u, y, ctx=ctx, train_fraction=1.0 - holdout, families=fams,
                           n_plays=plays, n_dead_zones=dead_zones)
    with staged_output(out, "identify compare") as tmp:
        files = []
        for name, fit in cmp.fits.items():
            fn = f"model_{name.replace('-', '_')}.json"
            save_family_model(tmp / fn, fit, output_sign=cmp.output_sign,
                              extra={"data": str(data), "n_train": cmp.n_train})
            files.append(fn)
        doc = {"data": str(data), "holdout": holdout, **cmp.to_dict(), "model_files": files}
        write_json(tmp / "comparison.json", doc)
        (tmp / "comparison.csv").write_text(cmp.to_csv(), encoding="utf-8")
        fig = plot_comparison(cmp, tmp / "loops.png")
        md = [f"# Hysteresis families compared on {data.name}", "", cmp.to_markdown()]
        if cmp.route == "pe":
            md.append("P-E record: each model file maps the field E3 (V/m) to the "
                      "polarization P3 (C/m^2); `simulate --stack FILE` puts it in the "
                      "stack law as the field operator (docs §16.9.1, §16.14).\n")
        if cmp.output_sign < 0:
            md.append("The displacement falls as the voltage rises: every family was fitted "
                      "to the negated displacement (`output_sign` -1 in the model files).\n")
        md.append("## Files\n\n" + ", ".join(f"`{f}`" for f in files) + " (one model file "
                  "per family: `load_family_model`), `comparison.json`, `comparison.csv` "
                  f"(the table), `{fig}` (held-out loops and residuals).\n")
        (tmp / "summary.md").write_text("\n".join(md), encoding="utf-8")
    return cmp


def run_identify_creep(
    config: Any,
    data: Path,
    *,
    out: Path,
    plays: int = 8,
    per_decade: int = 2,
    columns: list[str] | None = None,
    units: list[str] | None = None,
    description: Path | None = None,
) -> Any:
    """A PI operator with creep operators fitted to a step/staircase record (docs §16.11).

    :func:`~piezoavc.hysteresis.fit_creep.fit_pi_creep` on the record's voltage and
    displacement (the displacement's direction first: a stack that contracts is fitted on
    the negated displacement, ``output_sign`` -1), creep time constants from 5 sample
    periods to the record's length, ``per_decade`` per decade.  Writes ``model.json`` (a
    ``hysteresis_with_creep`` model file: ``simulate --stack`` or ``--creep-model`` take
    it), ``fit_report.json`` and ``summary.md`` into ``out``.  Returns the
    :class:`~piezoavc.hysteresis.fit_creep.CreepFit`.
    """
    check_output(out, "identify creep")
    meas = load_record(config, data, require=["displacement"], columns=columns,
                       units=units, description=description, steps=True)
    if meas.voltage is None or meas.displacement is None:
        raise ParameterError(f"{data}: missing column 'voltage' or 'displacement': allowed a "
                             "step/staircase record (columns time, voltage, displacement; "
                             "map them with --column / --unit)")
    u = np.asarray(meas.voltage, dtype=float)
    y = np.asarray(meas.displacement, dtype=float)
    t = np.asarray(meas.time, dtype=float)
    fs = 1.0 / float(np.median(np.diff(t)))
    sign = -1.0 if float(np.dot(u - u.mean(), y - y.mean())) < 0.0 else 1.0
    lam = log_eigenvalues(5.0 / fs, u.size / fs, per_decade)
    fit = fit_pi_creep(u, sign * y, fs, eigenvalues=lam, n_plays=plays)
    cr = fit.model.creep
    n_h = fit.model.hysteresis.weights.size
    report = {"data": str(data), "fs_hz": fs, "output_sign": sign, "offset_m": fit.offset,
              "nrmse": fit.nrmse, "rms_m": fit.rms, "n_samples": fit.n_samples,
              "thresholds_v": fit.model.hysteresis.thresholds.tolist(),
              "play_weights_m_per_v": fit.model.hysteresis.weights.tolist(),
              "play_weight_stderr": [None if not np.isfinite(v) else float(v)
                                     for v in fit.stderr[:n_h]],
              "time_constants_s": (1.0 / cr.eigenvalues).tolist(),
              "creep_weights_m_per_v": cr.weights.tolist(),
              "creep_weight_stderr": [None if not np.isfinite(v) else float(v)
                                      for v in fit.stderr[n_h:]]}
    with staged_output(out, "identify creep") as tmp:
        save_model(tmp / "model.json", fit.model, fit=report, offset=fit.offset,
                   output_sign=sign)
        write_json(tmp / "fit_report.json", report)
        md = [f"# PI operator with creep operators fitted to {data.name}", "",
              f"{u.size} samples at {fs:g} Hz; {n_h} plays, {cr.eigenvalues.size} creep "
              f"operators (time constants {1 / cr.eigenvalues[-1]:.3g} .. "
              f"{1 / cr.eigenvalues[0]:.3g} s); NRMSE {fit.nrmse:.3%} of the record's "
              f"peak-to-peak; output sign {sign:+g}.", "",
              "| time constant (s) | weight (m/V) | standard error |", "|---|---|---|",
              *[f"| {1 / lv:.4g} | {w:.4g} | {se:.2g} |" for lv, w, se in
                zip(cr.eigenvalues, cr.weights, fit.stderr[n_h:], strict=True)], "",
              "## Files\n\n`model.json` (a `hysteresis_with_creep` model file for `load_model`, "
              "`simulate --stack` or `--creep-model`), `fit_report.json`.\n"]
        (tmp / "summary.md").write_text("\n".join(md), encoding="utf-8")
    return fit
