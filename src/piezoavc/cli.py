"""Command-line interface: ``piezoavc`` (console script) and ``python -m piezoavc``.

Commands
--------
``piezoavc --version``
    Print the package version.
``piezoavc config show [--preset paper] [--file my.toml] [--sources/--no-sources]``
    Print the effective configuration as TOML, optionally with the source and confidence
    tag of every value.
``piezoavc config validate my.toml [--preset paper]``
    Check a user file; print ``ok: ...`` or fail.
``piezoavc actuator [--preset paper] [--file F] [--amplitude 100] [--frequency 150] --out DIR``
    The actuator study, delegated to :func:`piezoavc.studies.actuator.run_actuator_study`.
``piezoavc rig show [--rig my_rig.toml]``
    The virtual rig's parameters with their sources (preset ``config/rigs/paper.toml``);
    ``--rig`` also selects the rig of ``reproduce experiment`` and ``run``.

Error boundary
--------------
Every command runs inside one boundary (:class:`_BoundaryGroup`): a ``ValueError`` (which
includes :class:`~piezoavc.errors.ParameterError` and :class:`~piezoavc.errors.ConfigError`)
becomes a single line ``error: <message>`` on stderr and exit code 2, without a traceback.
Set ``PIEZOAVC_DEBUG=1`` to let the exception propagate with its traceback.  Usage errors
(unknown option, bad option type) are click's and also exit with code 2.

Extending
---------
Add a command with ``@app.command()`` (or a sub-app with ``app.add_typer``) and import the
numerical layers *inside* the command function, so ``piezoavc --help`` stays fast and the CLI
never pulls matplotlib in at import time.
"""

from __future__ import annotations

import enum
import os
import sys
from pathlib import Path
from typing import Any

import click
import typer
from typer.core import TyperGroup

from piezoavc import __version__
from piezoavc.paper import PAPER_F0

__all__ = ["app", "main"]

EXIT_BAD_INPUT = 2
"""Exit code for invalid input (bad values, bad files, usage errors)."""

_NO_PRESET = "none"


class _BoundaryGroup(TyperGroup):
    """Root command group: the single place where ``ValueError`` becomes ``error: ...``."""

    def invoke(self, ctx: click.Context) -> Any:
        from piezoavc.studies._output import command_scope, run_identity

        token = run_identity.set(_cli_identity)
        blas = _one_blas_thread()
        try:
            with command_scope():  # every --out stays locked until the command ends
                return super().invoke(ctx)
        except ValueError as exc:
            if os.environ.get("PIEZOAVC_DEBUG"):
                raise
            message = " ".join(str(exc).split()) or type(exc).__name__
            typer.echo(f"error: {message}", err=True)
            raise typer.Exit(EXIT_BAD_INPUT) from None
        except MemoryError:
            if os.environ.get("PIEZOAVC_DEBUG"):
                raise
            typer.echo("error: not enough memory for this run: allowed a shorter --seconds "
                       "or fewer runs", err=True)
            raise typer.Exit(EXIT_BAD_INPUT) from None
        except OSError as exc:  # unwritable/unreadable paths: one line, no traceback
            if os.environ.get("PIEZOAVC_DEBUG"):
                raise
            where = f": {exc.filename}" if exc.filename else ""
            typer.echo(f"error: {exc.strerror or exc}{where}", err=True)
            raise typer.Exit(EXIT_BAD_INPUT) from None
        finally:
            blas.restore_original_limits()
            run_identity.reset(token)


def _one_blas_thread() -> Any:
    """Pin BLAS to one thread for the command (threadpoolctl, as a sweep's runs are).

    The commands' least squares (path identification, fits) are small: a multithreaded
    BLAS only spins against other processes on a shared machine (bench/bench_blas_pin.py).
    numpy is imported first so that its BLAS is loaded and limited; a BLAS loaded later
    (scipy's) reads ``OPENBLAS_NUM_THREADS``, set here unless the user set it.
    """
    from threadpoolctl import threadpool_limits

    for var in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    import numpy  # noqa: F401  (loads numpy's BLAS, so the limit covers it)

    return threadpool_limits(limits=1, user_api="blas")


_NOT_IDENTITY = frozenset({"out", "force", "allow_long", "progress"})


def _cli_identity() -> dict[str, Any] | None:
    """The running command and its options (what an output folder's marker records)."""
    try:  # typer >= 0.29 runs its own copy of click
        from typer._click.globals import get_current_context
    except ImportError:
        from click import get_current_context
    ctx = get_current_context(silent=True)
    if ctx is None:
        return None
    opts = {k: v.value if isinstance(v, enum.Enum) else str(v) if isinstance(v, Path) else v
            for k, v in ctx.params.items() if k not in _NOT_IDENTITY}
    inputs = [str(v) for k, v in ctx.params.items() if isinstance(v, Path) and k != "out"]
    return {"command": " ".join(ctx.command_path.split()[1:]), "options": opts,
            "force": bool(ctx.params.get("force")), "inputs": inputs}


app = typer.Typer(
    name="piezoavc",
    cls=_BoundaryGroup,
    help="Hysteretic piezo-stack actuators: Preisach model, stack model and studies.",
    no_args_is_help=True,
    add_completion=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # plain click help: rich mode ate "[rig]" and showed "<bool>" flags
)

config_app = typer.Typer(
    help="Show and validate configurations (TOML, SI units).",
    no_args_is_help=True,
    rich_markup_mode=None,
)
app.add_typer(config_app, name="config")


class _FigureFormat(enum.StrEnum):
    png = "png"
    svg = "svg"
    pdf = "pdf"


class _SignalFormat(enum.StrEnum):
    json = "json"
    netcdf = "netcdf"


class _Keep(enum.StrEnum):
    auto = "auto"
    all = "all"
    levels = "levels"


_KEEP_HELP = ("Signals the run keeps: all (every sample of e, u, control-off e in signals.npz), "
              "levels (streamed: memory independent of the run's length, the same levels; "
              "the files keep the frozen measurement and the error envelope), auto (all up "
              "to a size, else levels; result.json and summary.md say which).")

_FORMAT_HELP = ("json: the JSON/CSV results; netcdf: also the signals as signals.nc next to "
                "the JSON (time in s, units and provenance as attributes; needs xarray).")


def _version_callback(value: bool) -> None:
    if value:
        typer.echo(f"piezoavc {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    ctx: typer.Context,
    version: bool = typer.Option(
        False,
        "--version",
        callback=_version_callback,
        is_eager=True,
        help="Print the version and exit.",
    ),
    verbose: int = typer.Option(0, "--verbose", "-v", count=True, show_default=False,
                                help="More log output on stderr: -v info, -vv debug."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Log errors only."),
    figure_format: _FigureFormat = typer.Option(
        "png", "--figure-format", help="File format of the figures a command writes."),
) -> None:
    """Hysteretic piezo-stack actuators: Preisach model, stack model and studies."""
    from piezoavc._log import configure_cli_logging

    configure_cli_logging(verbose, quiet)
    if figure_format.value != "png":
        from piezoavc.plotting.style import figure_format as _figure_format

        ctx.with_resource(_figure_format(figure_format.value))


# Shared options -----------------------------------------------------------------------------
_PRESET_OPTION = typer.Option(
    "paper",
    "--preset",
    help=f"Built-in preset the file overrides ('{_NO_PRESET}': the file must be complete).",
)
_FORCE_OPTION = typer.Option(
    False, "--force", help="Replace a non-empty --out as a whole (default: refuse a folder "
    "another run wrote; a re-run of the same command replaces its own).")
_ALLOW_LONG = typer.Option(False, "--allow-long", help="Allow runs longer than 3600 s of "
                           "simulated time.")
_FILE_OPTION = typer.Option(
    None,
    "--file",
    "-f",
    help="User TOML file; its values override the preset.",
    dir_okay=False,
)


def _compile_notice() -> None:
    """One line on stderr when the numba kernels are compiled for the first time."""
    from piezoavc._progress import compile_notice

    compile_notice()


def _load(preset: str, file: Path | None) -> Any:
    from piezoavc.config import load_config

    return load_config(file, preset=None if preset.lower() == _NO_PRESET else preset)


# config -------------------------------------------------------------------------------------
@config_app.command("show")
def config_show(
    preset: str = _PRESET_OPTION,
    file: Path | None = _FILE_OPTION,
    sources: bool = typer.Option(
        True,
        "--sources/--no-sources",
        help="Annotate every value with its source and confidence tag (and add [sources]).",
    ),
) -> None:
    """Print the effective configuration (preset overridden by --file) as TOML."""
    cfg = _load(preset, file)
    origin = f"preset {preset!r}" + (f" + file {str(file)!r}" if file is not None else "")
    header = f"piezoavc {__version__}: effective configuration ({origin}); SI units"
    typer.echo(cfg.to_toml(sources=sources, header=header), nl=False)


@config_app.command("validate")
def config_validate(
    file: Path = typer.Argument(..., help="User TOML file to check.", dir_okay=False),
    preset: str = _PRESET_OPTION,
    allow_long: bool = typer.Option(False, "--allow-long", help="Accept [scenario] seconds "
                                    "beyond 3600 s (the commands then need --allow-long)."),
) -> None:
    """Check a user TOML file against the schema (exit code 2 and one line if invalid)."""
    cfg = _load(preset, file)
    from piezoavc._limits import check_seconds

    # the caps of the options apply to the file's values too ([scenario] f0, fs: the schema)
    check_seconds(cfg.scenario.seconds, allow_long=allow_long,
                  name=f"{file}: [scenario] seconds")
    for name in cfg.control:  # options against each controller's factory
        cfg.control_options(name)
    from piezoavc.runs import build_run

    # the operating point (named by its file and field) and, with a [rig], the device at it
    build_run(None, plant="rig" if cfg.rig else "paper", config=cfg)
    typer.echo(f"ok: {file} is a valid piezoavc configuration (preset {preset!r})")


# actuator -----------------------------------------------------------------------------------
@app.command("actuator")
def actuator(
    out: Path = typer.Option(..., "--out", "-o", help="Output directory.", file_okay=False),
    force: bool = _FORCE_OPTION,
    preset: str = _PRESET_OPTION,
    file: Path | None = _FILE_OPTION,
    amplitude: float = typer.Option(100.0, "--amplitude", help="Voltage amplitude, V."),
    frequency: float = typer.Option(PAPER_F0, "--frequency", help="Drive frequency, Hz."),
) -> None:
    """Simulate the stack actuator under a sinusoidal voltage and write results to --out."""
    from piezoavc._limits import check

    check("--amplitude", amplitude, lo=0.0, lo_open=True, unit="V")
    check("--frequency", frequency, lo=0.0, lo_open=True, unit="Hz")
    from piezoavc.studies.actuator import run_actuator_study

    cfg = _load(preset, file)
    _compile_notice()
    run_actuator_study(cfg, amplitude=amplitude, frequency=frequency, out=out)


# measure / identify (numerics in piezoavc.studies.identify, imported lazily) -----------------
measure_app = typer.Typer(help="Bench measurements (SI columns): synthetic, or played "
                          "through a backend.",
                          no_args_is_help=True, rich_markup_mode=None)
identify_app = typer.Typer(help="Identify models from measurements; writes model.json, a fit "
                           "report and figures into --out.", no_args_is_help=True,
                           rich_markup_mode=None)
app.add_typer(measure_app, name="measure")
app.add_typer(identify_app, name="identify")


_PLATFORM_HELP = ("TOML file with a [platform] table over the platform preset (see "
                  "`piezoavc platform show`); no operating point (that is [scenario]'s).")
_CONFIG_RIG_HELP = ("User TOML (the one configuration schema); this command reads its "
                    "[scenario] (the operating point) and its [rig] table (the device, over "
                    "the rig preset and under --rig).")


@measure_app.command("synth")
def measure_synth(
    out: Path = typer.Option(..., "--out", "-o", help="Output file (.csv/.txt/.npz/.mat/"
                             ".tdms/.wav), or a folder with --layout all."),
    force: bool = _FORCE_OPTION,
    preset: str = _PRESET_OPTION,
    file: Path | None = _FILE_OPTION,
    noise: float = typer.Option(0.0, "--noise", help="Relative RMS sensor noise (0.01 = 1 %)."),
    offset: float = typer.Option(0.0, "--offset", help="Relative DC offset of the sensors."),
    adc_bits: int | None = typer.Option(None, "--adc-bits", help="ADC resolution, bits."),
    amplitude: float | None = typer.Option(None, "--amplitude", help="Voltage amplitude, V "
                                           "(with --kind pe: the field amplitude, V/m)."),
    frequency: float = typer.Option(PAPER_F0, "--frequency", help="Excitation frequency, Hz."),
    samples_per_cycle: int = typer.Option(60, "--samples-per-cycle"),
    n_cycles: int | None = typer.Option(None, "--cycles", help="Cycles, including the soft "
                                        "start (default 8; 20 with --model)."),
    forc: bool = typer.Option(False, "--forc", help="A FORC excitation instead of a sine."),
    seed: int = typer.Option(0, "--seed", help="Seed of the sensor noise."),
    kind: str = typer.Option("stack", "--kind", help="stack (Sawyer-Tower + vibrometer), vx "
                             "(voltage + displacement only), preisach (P-E only), pe (with "
                             "--model: a family's P-E record, field + polarization) or step (a "
                             "step/staircase programme, voltage + displacement with creep: "
                             "--levels, --dwell, --sample-rate, --creep)."),
    layout: str | None = typer.Option(None, "--layout", help="File layout: csv, csv-units, "
                                      "csv-eu, txt, rigol, tektronix, npz, mat, mat73, tdms, "
                                      "wav, or all (default: by the suffix of --out)."),
    model: str | None = typer.Option(None, "--model", help="With --kind vx or pe: a record "
                                     "of a random model of this hysteresis family instead of "
                                     "the stack: preisach, pi, mpi, bouc-wen or duhem "
                                     "(parameters drawn from --seed; --noise on the "
                                     "displacement or the polarization, the voltage or field "
                                     "as commanded; docs/families.md)."),
    levels: str = typer.Option("45,100,20,75", "--levels", help="With --kind step: the "
                               "voltages held in turn from rest, V (separated by commas; one "
                               "value is a single step)."),
    dwell: float = typer.Option(100.0, "--dwell", help="With --kind step: time each level is "
                                "held, s."),
    sample_rate: float = typer.Option(10.0, "--sample-rate", help="With --kind step: the "
                                      "record's sampling rate, Hz."),
    creep: float = typer.Option(0.025, "--creep", help="With --kind step: the logarithmic "
                                "creep per decade of time, gamma (Jung and Gweon 2000; "
                                "t0 = 0.1 s; docs/families.md §16.11)."),
    platform_stack: int | None = typer.Option(None, "--platform-stack", help="Measure stack "
                                              "I (0 ... N-1) of the platform instead of the "
                                              "configured stack: its own Preisach surface "
                                              "and stroke gain (the manufacturing spread; "
                                              "--kind stack, vx or preisach; "
                                              "docs/platform.md)."),
    platform_file: Path | None = typer.Option(None, "--platform", help="With "
                                              "--platform-stack: " + _PLATFORM_HELP,
                                              dir_okay=False),
) -> None:
    """Simulate the configured stack on a bench and write the data (any supported layout)."""
    from piezoavc._limits import check
    from piezoavc.studies.identify import run_measure_synth

    check("--noise", noise, lo=0.0, hi=1.0)
    check("--offset", offset, lo=-1.0, hi=1.0)
    check("--adc-bits", adc_bits, lo=2, hi=32, integer=True)
    check("--amplitude", amplitude, lo=0.0, lo_open=True, unit="V")
    check("--frequency", frequency, lo=0.0, lo_open=True, hi=5e3, unit="Hz")
    check("--samples-per-cycle", samples_per_cycle, lo=8, hi=100_000, integer=True)
    if n_cycles is None:
        n_cycles = 8 if model is None else 20
    check("--cycles", n_cycles, lo=3, hi=10_000, integer=True,
          hint="two soft-start cycles and at least one measured")
    check("--seed", seed, lo=0, integer=True)
    step = None
    if kind == "step":
        try:
            lv = [float(x) for x in levels.split(",") if x.strip()]
        except ValueError:
            raise ValueError(f"--levels={levels!r} is invalid: allowed comma-separated "
                             "voltages, e.g. 45,100,20,75") from None
        check("--dwell", dwell, lo=0.0, lo_open=True, hi=1e5, unit="s")
        check("--sample-rate", sample_rate, lo=0.0, lo_open=True, hi=1e6, unit="Hz")
        check("--creep", creep, lo=0.0, hi=1.0)
        step = {"levels": lv, "dwell": dwell, "fs": sample_rate, "gamma": creep}
    cfg = _load(preset, file)
    stack = None
    if platform_stack is not None or platform_file is not None:
        from piezoavc.runs import build_run

        if platform_stack is None:
            raise ValueError("--platform is invalid without --platform-stack: allowed "
                             "--platform-stack I with it (the stack to measure)")
        plant = build_run(None, plant="platform", config=cfg,
                          platform_file=platform_file).loop_plant()
        check("--platform-stack", platform_stack, lo=0, hi=plant.n_actuators - 1,
              integer=True, hint=f"the platform's {plant.n_actuators} stacks")
        stack = plant.stack_actuator(platform_stack)
    _compile_notice()
    paths = run_measure_synth(cfg, out=out, noise=noise, offset=offset,
                              adc_bits=adc_bits, amplitude=amplitude, frequency=frequency,
                              samples_per_cycle=samples_per_cycle, n_cycles=n_cycles, forc=forc,
                              seed=seed, kind=kind, layout=layout, model=model, step=step,
                              stack=stack)
    typer.echo("wrote " + ", ".join(str(p) for p in paths))


_DATA_ARG = typer.Argument(..., help="Measurement: .csv/.txt/.dat (delimiter, decimal comma, "
                           "units in headers, Rigol/Tektronix exports), .npz, .mat (v7.3 needs "
                           "the 'lab' extra), .tdms ('lab' extra), .wav.", dir_okay=False)
_OUT_DIR = typer.Option(..., "--out", "-o", help="Output directory.", file_okay=False)
_C0_OPTION = typer.Option(None, "--series-capacitance",
                          help="Sawyer-Tower capacitor, F. Scalars (this, electrode_area, "
                          "frequency) may come from the data file, the --description file or "
                          "an option; where two give one they must agree, else the command "
                          "fails naming both: nothing silently overrides.")
_COLUMN_OPTION = typer.Option(None, "--column", help='Map a measurement column to the file\'s '
                              'column, e.g. --column time="Time (s)" (repeatable).')
_UNIT_OPTION = typer.Option(None, "--unit", help="Unit of a column, e.g. --unit time=ms or a "
                            "sensor calibration --unit displacement='10 um/V' (repeatable); "
                            "wins over the unit in the file's header.")
_DESC_OPTION = typer.Option(None, "--description", help="TOML measurement description with "
                            "tables columns, units, scalars, csv, wav (see README).",
                            dir_okay=False)
_THRESHOLD = typer.Option(0.05, "--threshold", help="NRMSE above which the fit fails.")


@identify_app.command("preisach")
def identify_preisach(
    data: Path = _DATA_ARG,
    out: Path = _OUT_DIR,
    force: bool = _FORCE_OPTION,
    preset: str = _PRESET_OPTION,
    file: Path | None = _FILE_OPTION,
    frequency: float | None = typer.Option(None, "--frequency", help="Hz (default: detected)."),
    kappa: float = typer.Option(1.0, "--kappa", help="Amplitude factor held fixed."),
    threshold: float = _THRESHOLD,
    series_capacitance: float | None = _C0_OPTION,
    column: list[str] | None = _COLUMN_OPTION,
    unit: list[str] | None = _UNIT_OPTION,
    description: Path | None = _DESC_OPTION,
) -> None:
    """Fit P_max, chi, E0, c (eqs. 15-16) to the P-E loop (or a V-x record's) by LM."""
    from piezoavc._limits import check
    from piezoavc.studies.identify import run_identify_preisach

    check("--frequency", frequency, lo=0.0, lo_open=True, unit="Hz")
    check("--kappa", kappa, lo=0.0, lo_open=True)
    check("--threshold", threshold, lo=0.0, lo_open=True)
    check("--series-capacitance", series_capacitance, lo=0.0, lo_open=True, unit="F")
    _compile_notice()
    fit = run_identify_preisach(_load(preset, file), data, out=out, frequency=frequency,
                                kappa=kappa, threshold=threshold,
                                series_capacitance=series_capacitance, columns=column,
                                units=unit, description=description)
    typer.echo(f"{fit.message}; wrote {out}/model.json")


@identify_app.command("forc")
def identify_forc(
    data: Path = _DATA_ARG,
    out: Path = _OUT_DIR,
    force: bool = _FORCE_OPTION,
    preset: str = _PRESET_OPTION,
    file: Path | None = _FILE_OPTION,
    smoothing: float | None = typer.Option(None, "--smoothing",
                                           help="Regularisation weight (default: automatic)."),
    threshold: float = _THRESHOLD,
    series_capacitance: float | None = _C0_OPTION,
    column: list[str] | None = _COLUMN_OPTION,
    unit: list[str] | None = _UNIT_OPTION,
    description: Path | None = _DESC_OPTION,
) -> None:
    """Everett table from any record with first-order reversal curves -> Preisach model."""
    from piezoavc._limits import check
    from piezoavc.studies.identify import run_identify_forc

    check("--smoothing", smoothing, lo=0.0)
    check("--threshold", threshold, lo=0.0, lo_open=True)
    check("--series-capacitance", series_capacitance, lo=0.0, lo_open=True, unit="F")
    from piezoavc._progress import activity

    cfg = _load(preset, file)
    _compile_notice()
    with activity(f"identify forc {data.name}"):
        fit = run_identify_forc(cfg, data, out=out, smoothing=smoothing,
                                threshold=threshold, series_capacitance=series_capacitance,
                                columns=column, units=unit, description=description)
    typer.echo(f"{fit.message}; wrote {out}/model.json")


@identify_app.command("stack")
def identify_stack(
    data: Path = _DATA_ARG,
    preisach: Path | None = typer.Option(None, "--preisach", help="Preisach model.json "
                                         "(required with a charge channel; optional for a "
                                         "V-x record).", dir_okay=False),
    out: Path = _OUT_DIR,
    force: bool = _FORCE_OPTION,
    preset: str = _PRESET_OPTION,
    file: Path | None = _FILE_OPTION,
    frequency: float | None = typer.Option(None, "--frequency", help="Hz (default: detected)."),
    threshold: float = _THRESHOLD,
    series_capacitance: float | None = _C0_OPTION,
    column: list[str] | None = _COLUMN_OPTION,
    unit: list[str] | None = _UNIT_OPTION,
    description: Path | None = _DESC_OPTION,
) -> None:
    """Stack model: d311..d333, g331, g333, beta (eqs. 8, 13, 14), or from a V-x record."""
    from piezoavc._limits import check
    from piezoavc.studies.identify import run_identify_stack

    check("--frequency", frequency, lo=0.0, lo_open=True, unit="Hz")
    check("--threshold", threshold, lo=0.0, lo_open=True)
    check("--series-capacitance", series_capacitance, lo=0.0, lo_open=True, unit="F")
    _compile_notice()
    fit = run_identify_stack(_load(preset, file), data, preisach=preisach, out=out,
                             frequency=frequency, threshold=threshold,
                             series_capacitance=series_capacitance, columns=column,
                             units=unit, description=description)
    typer.echo(f"{fit.message}; wrote {out}/model.json")


@identify_app.command("compare")
def identify_compare(
    data: Path = _DATA_ARG,
    out: Path = _OUT_DIR,
    force: bool = _FORCE_OPTION,
    preset: str = _PRESET_OPTION,
    file: Path | None = _FILE_OPTION,
    holdout: float = typer.Option(0.3, "--holdout", help="Fraction of the record, at its end, "
                                  "held out of the fits and scored (0.05 .. 0.8)."),
    plays: int = typer.Option(10, "--plays", help="Plays of the PI and modified PI fits."),
    dead_zones: int = typer.Option(2, "--dead-zones", help="Dead zones per side of the "
                                   "modified PI fit."),
    family: list[str] | None = typer.Option(None, "--family", help="Fit only this family "
                                            "(repeatable): preisach, pi, mpi, bouc-wen, "
                                            "duhem; default all."),
    column: list[str] | None = _COLUMN_OPTION,
    unit: list[str] | None = _UNIT_OPTION,
    description: Path | None = _DESC_OPTION,
) -> None:
    """Fit every hysteresis family to a V-x or P-E record; held-out error, BIC, ranking, loops.

    The route follows the record's columns: a polarization (or Sawyer-Tower) column fits
    field -> polarization (each model file a field operator for simulate --stack),
    otherwise voltage -> displacement.
    """
    from piezoavc._limits import check
    from piezoavc.studies.identify import run_identify_compare

    check("--holdout", holdout, lo=0.05, hi=0.8)
    check("--plays", plays, lo=2, hi=100, integer=True)
    check("--dead-zones", dead_zones, lo=1, hi=10, integer=True)
    _compile_notice()
    cmp = run_identify_compare(_load(preset, file), data, out=out, holdout=holdout,
                               plays=plays, dead_zones=dead_zones, families=family,
                               columns=column, units=unit, description=description)
    best = cmp.rows[0]
    typer.echo(f"best by BIC: {best['family']} (held-out NRMSE {best['heldout_nrmse']:.3%}); "
               f"wrote {out}/summary.md")


@identify_app.command("creep")
def identify_creep(
    data: Path = _DATA_ARG,
    out: Path = _OUT_DIR,
    force: bool = _FORCE_OPTION,
    preset: str = _PRESET_OPTION,
    file: Path | None = _FILE_OPTION,
    plays: int = typer.Option(8, "--plays", help="Plays of the PI operator."),
    per_decade: int = typer.Option(2, "--per-decade", help="Creep operators per decade of "
                                   "time constant (5 sample periods to the record's length)."),
    column: list[str] | None = _COLUMN_OPTION,
    unit: list[str] | None = _UNIT_OPTION,
    description: Path | None = _DESC_OPTION,
) -> None:
    """Fit a PI operator with creep operators to a step/staircase record (V, displacement)."""
    from piezoavc._limits import check
    from piezoavc.studies.identify import run_identify_creep

    check("--plays", plays, lo=2, hi=100, integer=True)
    check("--per-decade", per_decade, lo=1, hi=10, integer=True)
    _compile_notice()
    fit = run_identify_creep(_load(preset, file), data, out=out, plays=plays,
                             per_decade=per_decade, columns=column, units=unit,
                             description=description)
    typer.echo(f"creep fit: NRMSE {fit.nrmse:.3%}, {fit.model.creep.eigenvalues.size} creep "
               f"operators; wrote {out}/model.json")


def main() -> None:
    """The command line: parse ``sys.argv`` and run the command (``SystemExit`` at the end).

    The command writes figures to files and never shows them: it selects matplotlib's Agg
    backend for its own process (the library never selects one).
    """
    os.environ["MPLBACKEND"] = "Agg"
    app(prog_name="piezoavc")


def run() -> None:
    """The process entry (console script, ``python -m piezoavc``): :func:`main`, then :func:`_leave`.

    A caller of :func:`main` from Python gets its ``SystemExit`` as before.
    """
    try:
        main()
    except SystemExit as exc:
        _leave(exc.code)
    _leave(0)


def _leave(code: Any) -> None:
    """End the process without tearing its modules down, when that is safe.

    Python's own exit frees every object of every module one by one: 0.35-0.5 s after a
    ``reproduce table1`` (numba, llvmlite, matplotlib and the runs' arrays; docs/measured.md
    "Start-up"), an eighth of its warm time.  When this is the only thread left, the exit
    handlers run (logging's flush, the background compile's stop, ``piezoavc._warm``), the
    standard streams are flushed, and ``os._exit`` ends the process with the command's code.
    The package's own files are closed by then (written inside ``with`` blocks; the
    real-time log writer is a thread, so its runs take the normal exit).  Otherwise, or with
    ``PIEZOAVC_FAST_EXIT=0``, the normal exit.
    """
    import atexit
    import threading

    if threading.active_count() > 1 or os.environ.get("PIEZOAVC_FAST_EXIT") == "0":
        raise SystemExit(code)
    if code is None:
        code = 0
    elif not isinstance(code, int):  # SystemExit("message"): the message, then code 1
        print(code, file=sys.stderr)
        code = 1
    try:
        atexit._run_exitfuncs()
        sys.stdout.flush()
        sys.stderr.flush()
    except Exception:  # noqa: BLE001 - a stream that cannot flush: the normal exit reports it
        raise SystemExit(code) from None
    os._exit(code)


# control ----------------------------------------------------------------------------
EXIT_DIVERGED = 3
"""Exit code when an adaptive run diverged (the message names the sample and the cause)."""

reproduce_app = typer.Typer(help="Reproduce the paper's results.", no_args_is_help=True,
                            rich_markup_mode=None)
app.add_typer(reproduce_app, name="reproduce")


def _diverged(exc: Exception) -> None:
    typer.echo(f"error: {exc} [sample {getattr(exc, 'sample', '?')}, cause: "
               f"{getattr(exc, 'cause', '?')}]", err=True)
    raise typer.Exit(EXIT_DIVERGED) from None


@reproduce_app.command("table1")
def reproduce_table1_cmd(
    out: Path = typer.Option(..., "--out", "-o", help="Output directory.", file_okay=False),
    force: bool = _FORCE_OPTION,
    json_file: Path | None = typer.Option(None, "--json", help="Also write the JSON here.",
                                          dir_okay=False),
    seconds: float = typer.Option(20.0, "--seconds", help="Adaptation time per run, s."),
    allow_long: bool = _ALLOW_LONG,
) -> None:
    """Table 1 (A1, A2) plus H on the continuous and the staircase plant; prints Markdown."""
    from piezoavc._limits import check_seconds

    check_seconds(seconds, allow_long=allow_long)
    from piezoavc._progress import activity
    from piezoavc.errors import DivergenceError
    from piezoavc.studies.reproduce import reproduce_table1

    _compile_notice()
    from piezoavc import _warm

    _warm.start()  # cold cache: H's loop compiles on the other core while A1/A2 run
    try:
        with activity("reproduce table1"):
            data = reproduce_table1(out, json_path=json_file, seconds=seconds)
    except DivergenceError as exc:
        _diverged(exc)
    typer.echo(data["_markdown"])


_RIG_HELP = ("TOML file with a [rig] table overriding the rig preset (see `piezoavc rig show`).")
_BACKEND_HELP = ("I/O backend: virtual (the rig in this process), sounddevice (a sound "
                 "card through PortAudio: JACK, ALSA, CoreAudio, WASAPI; see docs/hardware.md) "
                 "or jack-multi / sounddevice-multi (N commands and M errors through a JACK "
                 "client or a PortAudio card, the [hardware] lists command_channels and "
                 "error_channels; docs/platform.md).")
_CONFIG_HELP = ("Configuration TOML over the paper preset: [hardware] (device, channels, volts "
                "per full scale, safety limits), [scenario] (f0, fs), [control.NAME], [rig].")


@app.command("simulate")
def simulate_cmd(
    controller: str = typer.Option(..., "--controller", help="A1, A2, H or INV."),
    out: Path = typer.Option(..., "--out", "-o", help="Output directory.", file_okay=False),
    force: bool = _FORCE_OPTION,
    mu: float | None = typer.Option(None, "--mu", help="Step size (README: normalised "
                                    "mu_bar for A1/A2/INV, Gauss-Newton factor for H)."),
    seconds: float | None = typer.Option(None, "--seconds", help="Adaptation time, s "
                                         "(default: [scenario] seconds; omitted there: twice "
                                         "the controller's predicted convergence time, "
                                         "6-120 s, docs §10.11)."),
    f0: float | None = typer.Option(None, "--f0", help="Disturbance frequency, Hz "
                                    "(default: [scenario] f0, 150, on every plant)."),
    fs: float | None = typer.Option(None, "--fs", help="Sampling rate, Hz (default: "
                                    "[scenario] fs, 2500, on every plant)."),
    plant: str = typer.Option("paper", "--plant", help="paper (the nonlinear stack on a "
                              "moving base), rig (the virtual isolator) or platform (a "
                              "payload on three stacks, M sensors; A1, A2, H or INV)."),
    platform_file: Path | None = typer.Option(None, "--platform", help=_PLATFORM_HELP,
                                              dir_okay=False),
    decentralised: bool = typer.Option(False, "--decentralised", help="--plant platform "
                                       "with A1: N single-axis loops, each stack with its "
                                       "nearest sensor (the baseline), not the multiple-error "
                                       "algorithm."),
    config: Path | None = typer.Option(None, "--config", help="User TOML over the paper "
                                       "preset: [scenario], [control.NAME], [rig] and the "
                                       "stack's sections.", dir_okay=False),
    rig_file: Path | None = typer.Option(None, "--rig", help=_RIG_HELP, dir_okay=False),
    seed: int = typer.Option(0, "--seed", help="Identification (and rig noise) seed."),
    fmt: _SignalFormat = typer.Option("json", "--format", help=_FORMAT_HELP),
    keep: _Keep = typer.Option("auto", "--keep", help=_KEEP_HELP),
    allow_long: bool = _ALLOW_LONG,
    scenario: list[str] = typer.Option([], "--scenario", help="A [scenario] field, "
                                       "KEY=VALUE (repeatable; TOML values), e.g. "
                                       "drift=sine, drift_amplitude=0.02, snr=60, "
                                       "path_gain=0.6, reference=none, online=true."),
    stack_files: list[Path] | None = typer.Option(
        None, "--stack", dir_okay=False, help="A model file (`piezoavc identify stack`, "
        "`identify preisach`, or any family's file of `identify compare`: PI, modified PI, "
        "Bouc-Wen, Duhem, with rate or creep): the stack of the paper plant and of A2's "
        "generator and INV's inverse (docs/families.md). On the platform (A2, INV): "
        "repeated, one `identify stack` model per stack, for the generators or inverses "
        "(docs/platform.md)."),
    creep_file: Path | None = typer.Option(
        None, "--creep-model", dir_okay=False, help="A model file with creep operators "
        "(creep_lags or hysteresis_with_creep, e.g. fitted to a `measure synth --kind step` "
        "record): its creep goes beside the stack (--stack or the configured one) in the "
        "plant and A2's generator (docs/families.md §16.14)."),
) -> None:
    """One closed-loop run (paper plant, rig or platform); writes JSON, CSV, figures, summary."""
    from piezoavc._limits import check, check_seconds, origin

    check_seconds(seconds, allow_long=allow_long)
    check("--mu", mu, lo=0.0, lo_open=True)
    check("--seed", seed, lo=0, integer=True)
    cfg = _load("paper", config) if config is not None else None
    if scenario:
        cfg = _scenario_overrides(cfg, scenario)
    stack_files = list(stack_files or [])
    if plant == "platform" or platform_file is not None or decentralised:
        _simulate_platform(controller, out=out, cfg=cfg, plant=plant, platform_file=platform_file,
                           decentralised=decentralised, mu=mu, seconds=seconds, f0=f0, fs=fs,
                           seed=seed, rig_file=rig_file, stack_files=stack_files,
                           creep_file=creep_file)
        return
    if len(stack_files) > 1:
        raise ValueError(f"--stack given {len(stack_files)} times is invalid with --plant "
                         f"{plant}: allowed once (one stack; repeated only on the platform, "
                         "one per stack)")
    stack_file = stack_files[0] if stack_files else None
    def src(key: str) -> Any:  # where a [scenario] value came from: --scenario, the file
        given = any(i.partition("=")[0].strip() == key for i in scenario)
        return "--scenario" if given else config

    sc = (cfg or _load("paper", None)).scenario
    # a value from the file is capped as the option is, and named as the file's field
    check_seconds(sc.seconds if seconds is None else seconds, allow_long=allow_long,
                  name=origin("--seconds", seconds, "[scenario] seconds", src("seconds")))
    from piezoavc._progress import activity
    from piezoavc.errors import DivergenceError
    from piezoavc.studies.simulate import run_simulation

    _compile_notice()
    try:
        with activity(f"simulate {controller}"):
            data = run_simulation(controller, out=out, mu=mu, seconds=seconds, config=cfg,
                                  f0=f0, fs=fs, plant=plant, rig_file=rig_file, seed=seed,
                                  netcdf=fmt is _SignalFormat.netcdf, keep=keep.value,
                                  stack=_stack_model(stack_file, cfg, plant=plant,
                                                     creep_file=creep_file))
    except DivergenceError as exc:
        _diverged(exc)
    lv = data["level_db"]
    sc = data["scenario"]
    typer.echo(f"{data['controller']}: attenuation {data['attenuation_db']:.1f} dB at "
               f"{sc['f0']:g} Hz; levels (dB re off f0, frozen) "
               + ", ".join(f"{int(k) * sc['f0']:g} Hz {v:.1f}" for k, v in lv.items()))
    for w in data.get("warnings", []):
        typer.echo(f"warning: {w}", err=True)


def _simulate_platform(controller: str, *, out: Path, cfg: Any, plant: str,
                       platform_file: Path | None, decentralised: bool, mu: float | None,
                       seconds: float | None, f0: float | None, fs: float | None, seed: int,
                       rig_file: Path | None, stack_files: list[Path],
                       creep_file: Path | None) -> None:
    """``simulate --plant platform`` (:func:`piezoavc.studies.platform.run_platform_simulation`)."""
    from piezoavc.errors import DivergenceError
    from piezoavc.studies.platform import run_platform_simulation

    if plant != "platform":
        opt = "--platform" if platform_file is not None else "--decentralised"
        raise ValueError(f"{opt} is invalid with --plant {plant}: allowed with --plant platform")
    for opt, given in (("--rig", rig_file), ("--creep-model", creep_file)):
        if given is not None:
            raise ValueError(f"{opt}={str(given)!r} is invalid with --plant platform: allowed "
                             "--platform FILE (the platform's stacks are its preset's)")
    _compile_notice()
    try:
        data = run_platform_simulation(controller, out=out, decentralised=decentralised,
                                       config=cfg, platform_file=platform_file, f0=f0, fs=fs,
                                       seconds=seconds, mu=mu, seed=seed,
                                       stack_models=stack_files or None)
    except DivergenceError as exc:
        _diverged(exc)
    f0_hz = data["scenario"]["f0"]
    typer.echo(f"{data['controller']} on the platform: attenuation at {f0_hz:g} Hz per sensor "
               + ", ".join(f"{j}: {a:.1f} dB" for j, a in data["attenuation_db"].items())
               + f" (worst {data['worst_f0_db']:.1f} dB); {out}/summary.md")


def _scenario_overrides(cfg: Any, items: list[str]) -> Any:
    """``cfg`` (default: the paper preset) with ``--scenario KEY=VALUE`` applied."""
    import tomllib

    from piezoavc.config import load_config
    from piezoavc.errors import ConfigError

    over: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ConfigError(f"--scenario {item!r} is invalid: allowed KEY=VALUE, e.g. snr=60")
        try:
            value = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = text.strip()  # a bare word: a string (drift=sine)
        over[f"scenario.{key}"] = value
    return (cfg if cfg is not None else load_config()).with_overrides(over, source="--scenario")


# sweeps and reports -----------------------------------------------------------------
@app.command("sweep")
def sweep_cmd(
    spec_file: Path | None = typer.Argument(None, help="SWEEP.toml (or use --study).",
                                            dir_okay=False),
    out: Path = typer.Option(..., "--out", "-o", help="Run folder (resumed if it exists).",
                             file_okay=False),
    force: bool = typer.Option(False, "--force", help="Start over: replace an existing run "
                               "folder (of another sweep, or of anything) as a whole."),
    study: str | None = typer.Option(None, "--study", help="Built-in study: "
                                     "frequency-mismatch, path-change, step-size, "
                                     "amplitude, robustness, operating-envelope."),
    workers: int | None = typer.Option(None, "--workers", help="LocalCluster worker processes "
                                        "(default: serial below 24 runs to do, else one per "
                                        "CPU, at most 8)."),
    scheduler: str | None = typer.Option(None, "--scheduler", help="Address of a running dask "
                                         "scheduler, e.g. tcp://127.0.0.1:8786."),
    serial: bool = typer.Option(False, "--serial", help="Run in this process (no dask)."),
    seconds: float | None = typer.Option(None, "--seconds", help="Adaptation time of a "
                                         "--study's runs, s (default 6)."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Progress bar."),
    allow_long: bool = _ALLOW_LONG,
) -> None:
    """Run or resume a parameter sweep; writes results.csv (.parquet with pyarrow), a row per run.

    Exit code 3 when any run diverged or failed (the summary lists them).
    """
    from piezoavc._limits import check, check_seconds
    from piezoavc.sweeps.cli_support import sweep_command

    check_seconds(seconds, allow_long=allow_long)
    check("--workers", workers, lo=1, hi=256, integer=True)
    _compile_notice()
    text, failed = sweep_command(spec_file, out, study=study, workers=workers,
                                 scheduler=scheduler, serial=serial, seconds=seconds,
                                 progress=progress, force=force, allow_long=allow_long)
    typer.echo(text)
    if failed:
        raise typer.Exit(EXIT_DIVERGED)


@app.command("report")
def report_cmd(
    folder: Path = typer.Argument(..., help="A run folder (actuator, identify, reproduce, "
                                  "simulate, sweep ...).", file_okay=False),
    output: Path | None = typer.Option(None, "--output", help="HTML file (default "
                                       "FOLDER/report.html).", dir_okay=False),
    force: bool = typer.Option(False, "--force", help="Replace an existing --output that is "
                               "not a report (default: refuse it; a report is replaced)."),
) -> None:
    """Write a self-contained HTML report (figures embedded) of a run folder."""
    from piezoavc.report import write_report
    from piezoavc.studies._output import check_run_folder

    check_run_folder(folder)

    typer.echo(f"report: {write_report(folder, output=output, force=force)}")


# rig experiment and real-time loop ---------------------------------------------------


@app.command("rig")
def rig_cmd(
    action: str = typer.Argument("show", help="show: print the rig preset with its sources; "
                                 "serve: run the rig as a JACK client (--jack)."),
    rig_file: Path | None = typer.Option(None, "--rig", help=_RIG_HELP, dir_okay=False),
    jack: bool = typer.Option(False, "--jack", help="serve: as a JACK client (ports command "
                              "in; reference and error out), paced by the JACK server."),
    config: Path | None = typer.Option(None, "--config", help=_CONFIG_RIG_HELP + " serve: "
                                       "also its [hardware] (volts per full scale, channels).",
                                       dir_okay=False),
    seconds: float = typer.Option(0.0, "--seconds", help="serve: stop after this long, s "
                                  "(0: until Ctrl-C / SIGTERM)."),
    status: Path | None = typer.Option(None, "--status", dir_okay=False,
                                       help="serve: keep a status JSON here (latency, xruns)."),
    shaker: bool = typer.Option(True, "--shaker/--no-shaker", help="serve: the shaker (the "
                                "disturbance) on or off at the start (off to identify the "
                                "path); SIGUSR1 switches it."),
    seed: int = typer.Option(0, "--seed", help="serve: sensor-noise seed."),
    peer: str | None = typer.Option(None, "--peer", help="serve: JACK clients to wire to "
                                    "(regular expression of the client name; default "
                                    "PortAudio, with --platform piezoavc-multichannel)."),
    platform: bool = typer.Option(False, "--platform", help="serve: the platform on N stacks "
                                  "instead of the rig (ports command_1..N in; reference, "
                                  "sensor_1..M out; docs/platform.md), from the platform "
                                  "preset and --config's [platform]."),
) -> None:
    """Print the virtual rig's parameters (preset, --config's [rig], --rig file), or serve it.

    serve --jack: the rig as a JACK client in this process (docs/hardware.md); SIGUSR1
    switches the shaker, SIGUSR2 swaps the [hardware] displacement/charge monitors onto the
    error/reference port whose channel they share.  serve --jack --platform: the platform
    (docs/platform.md); SIGUSR1 switches its base motion.
    """
    from piezoavc.config import load_config, rig_preset, rig_table
    from piezoavc.simulation.rig import Rig

    if action not in ("show", "serve"):
        raise ValueError(f"action={action!r} is invalid: allowed 'show' or 'serve'")
    if platform:
        if action != "serve" or rig_file is not None:
            raise ValueError("--platform is invalid here: allowed with rig serve --jack and "
                             "no --rig (the platform's file is --config's [platform]; "
                             "piezoavc platform show lists it)")
        _platform_serve(jack, config, seconds, status, shaker, seed, peer)
        return
    p = _rig_device(rig_file, config=config)
    if action == "serve":
        _rig_serve(p, jack, config, seconds, status, shaker, seed, peer or "PortAudio")
        return
    src = dict(rig_preset()["sources"])
    if config is not None:
        src.update({f"rig.{k}": {"tag": "USER", "source": str(config)}
                    for k in _load("paper", config).rig})
    if rig_file is not None:
        src.update({f"rig.{k}": {"tag": "USER", "source": str(rig_file)}
                    for k in rig_table(rig_file)})
    rig = Rig(p, noise=False)
    scen = _load("paper", config).sources if config is not None else load_config().sources
    for k, v in p.to_dict().items():
        if k == "derived":
            continue
        s = src.get(f"rig.{k}", {})
        if k in ("f0", "fs"):  # the operating point the device is bound to: [scenario]'s
            at = scen[f"scenario.{k}"]
            s = {"tag": at.tag, "source": f"[scenario] {k} (the run's operating point, not "
                 f"the rig's): {at.source}"}
        if k == "c_s" and v is None:
            s = {"tag": "DERIVED", "source": f"from q_m: k_s0 / (Q_m w_s) = "
                 f"{rig.stack_damping:.4g} N s/m (spec table: 1483)"}
        if k == "oversampling" and v is None:
            s = {"tag": "DERIVED", "source": f"from integration_rate / fs: {p.substeps} RK4 "
                 "substeps per sample (docs §13.4)"}
        typer.echo(f"{k} = {v!r}  # [{s.get('tag', '?')}] {s.get('source', '')}")
    for k, v in p.to_dict()["derived"].items():
        typer.echo(f"# derived: {k} = {v:.6g}")
    typer.echo(f"# derived: k_s0 = {rig.k_s0:.6g} N/m, chain_delay = "
               f"{p.chain_delay * p.fs:.3f} samples, A2-d delay D = {p.chain_delay_samples}")


def _platform_serve(jack: bool, config, seconds, status, base, seed, peer) -> None:
    """``rig serve --jack --platform``: the platform as a JACK client (docs/platform.md)."""
    import signal

    from piezoavc._limits import check
    from piezoavc.realtime.served_platform import PlatformServer
    from piezoavc.runs import build_run

    if not jack:
        raise ValueError("--jack=False is invalid: allowed rig serve --jack --platform (the "
                         "only server)")
    check("--seconds", seconds, lo=0.0, unit="s")
    cfg = _load("paper", config)
    plan = build_run(None, plant="platform", config=cfg)
    hw = cfg.hardware  # the peer's ports: the [hardware] lists when given (jack-multi's)
    server = PlatformServer(hw, plan.platform, f0=plan.scenario.f0, seed=seed, base=base,
                            reference_channel=hw.reference_channel,
                            sensor_channels=list(hw.error_channels) or None,
                            command_channels=list(hw.command_channels) or None,
                            peer=peer or "piezoavc-multichannel")
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: server.stop())
    signal.signal(signal.SIGUSR1, lambda *_: server.set_base(not server.base))

    def ready(st):
        typer.echo(f"rig serve --platform: JACK client at {st['fs']:g} Hz, period "
                   f"{st['period']} samples, {st['n_actuators']} stacks, {st['n_sensors']} "
                   f"sensors, base motion {'on' if st['base'] else 'off'}", err=True)

    st = server.serve(seconds, status_path=status, on_ready=ready)
    typer.echo(f"rig serve --platform: {st.get('periods', '?')} periods, "
               f"{st.get('xruns', '?')} xruns")


def _rig_serve(params, jack: bool, config, seconds, status, shaker, seed, peer) -> None:
    import signal

    from piezoavc._limits import check
    from piezoavc.config import load_config

    if not jack:
        raise ValueError("--jack=False is invalid: allowed rig serve --jack (the only server)")
    check("--seconds", seconds, lo=0.0, unit="s")
    from piezoavc.realtime.served_rig import RigServer

    cfg = load_config(config)
    server = RigServer(params, cfg.hardware, seed=seed, shaker=shaker, peer=peer)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: server.stop())
    signal.signal(signal.SIGUSR1, lambda *_: server.set_shaker(not server.shaker))
    signal.signal(signal.SIGUSR2, lambda *_: server.set_swapped(not server.swapped))

    def ready(st):
        typer.echo(f"rig serve: JACK client {st['ports']} at {st['fs']:g} Hz, period "
                   f"{st['period']} samples, rig delay D = {st['rig_delay_samples']} samples, "
                   f"latency reported {st['latency_samples']} samples (D + one period), "
                   f"shaker {'on' if st['shaker'] else 'off'}"
                   + (f", monitors {st['ports'][3:]}, swapped onto the error/reference port by "
                      "SIGUSR2" if st.get("monitor_delay_samples") is not None else ""),
                   err=True)

    st = server.serve(seconds, status_path=status, on_ready=ready)
    typer.echo(f"rig serve: {st['periods']} periods, {st['xruns']} xruns, max process "
               f"{1e3 * st['max_process_s']:.2f} ms of {1e3 * st['period_s']:.2f} ms")


@app.command("platform")
def platform_cmd(
    action: str = typer.Argument("show", help="show: print the platform's parameters with "
                                 "their sources."),
    platform_file: Path | None = typer.Option(None, "--platform", help=_PLATFORM_HELP,
                                              dir_okay=False),
    config: Path | None = typer.Option(None, "--config", help="User TOML: its [platform] "
                                       "table (over the preset, under --platform) and its "
                                       "[scenario] (the operating point).", dir_okay=False),
) -> None:
    """Print the platform's parameters (preset, --config's [platform], --platform file)."""
    import dataclasses

    from piezoavc.runs import build_run

    if action != "show":
        raise ValueError(f"action={action!r} is invalid: allowed 'show'")
    plan = build_run(None, plant="platform", config=_load("paper", config) if config else None,
                     platform_file=platform_file)
    values = dataclasses.asdict(plan.platform)
    for k, v in values.items():
        src = plan.sources.get(f"platform.{k}")
        if src is None:
            what = ("3 on stack_radius_m at 120 deg" if k == "stack_positions_m" else
                    "one per stack at the stack angles + sensor_offset_deg"
                    if k == "sensor_positions_m" else "stack_radius_m")
            src = f"DERIVED: omitted, {what} (docs/platform.md)"
        typer.echo(f"{k} = {v!r}  # {src}")
    for k in ("f0", "fs", "n_harmonics"):
        typer.echo(f"# operating point (not the platform's): scenario.{k} = "
                   f"{getattr(plan.scenario, k)!r}  # {plan.sources[f'scenario.{k}']}")
    p = plan.loop_plant()
    def xy(a):
        return ", ".join(f"({x:.4g}, {y:.4g})" for x, y in (a + 0.0).round(12))

    typer.echo(f"# derived: {p.n_actuators} stacks at {xy(p.stacks_xy)} m, "
               f"{p.n_sensors} sensors at {xy(p.sensors_xy)} m, "
               f"stack spring k = {p.k:.6g} N/m, u_max = {p.u_max:g} V")


study_app = typer.Typer(help="Built-in studies on a plant of their own: study platform NAME.",
                        no_args_is_help=True, rich_markup_mode=None)
app.add_typer(study_app, name="study")


@study_app.command("platform")
def study_platform_cmd(
    name: str = typer.Argument(..., help="coupling, spread, sensors or stack-failure."),
    out: Path = typer.Option(..., "--out", "-o", help="Output directory.", file_okay=False),
    force: bool = _FORCE_OPTION,
    seconds: float | None = typer.Option(None, "--seconds", help="Each run's length, s "
                                         "(default: [scenario] seconds, else 4)."),
    seed: int = typer.Option(0, "--seed", help="Noise and identification seed."),
    config: Path | None = typer.Option(None, "--config", help="User TOML: [scenario] (the "
                                       "operating point) and [platform].", dir_okay=False),
    platform_file: Path | None = typer.Option(None, "--platform", help=_PLATFORM_HELP,
                                              dir_okay=False),
) -> None:
    """A platform study (docs/platform.md): results.json, results.csv, a figure, summary.md."""
    from piezoavc._limits import check
    from piezoavc.studies.platform import run_platform_study

    check("--seconds", seconds, lo=0.0, lo_open=True, unit="s")
    check("--seed", seed, lo=0, integer=True)
    _compile_notice()
    data = run_platform_study(name, out=out, config=_load("paper", config) if config else None,
                              platform_file=platform_file, seconds=seconds, seed=seed)
    for p in data["points"]:
        typer.echo(f"{data['x_name']} = {p['x']}, {p['controller']}: worst sensor at f0 "
                   f"{p['worst_f0_db']:.1f} dB" + (" (diverged)" if p["diverged"] else ""))
    typer.echo(f"{out}/summary.md")


@reproduce_app.command("experiment")
def reproduce_experiment_cmd(
    out: Path = typer.Option(..., "--out", "-o", help="Output directory.", file_okay=False),
    force: bool = _FORCE_OPTION,
    json_file: Path | None = typer.Option(None, "--json", help="Also write the JSON here.",
                                          dir_okay=False),
    seeds: int = typer.Option(3, "--seeds", help="Number of noise/identification seeds."),
    seconds: float = typer.Option(12.0, "--seconds", help="Adaptation time per run, s."),
    f0: float | None = typer.Option(None, "--f0", help="Shaker frequency, Hz (default: "
                                    "[scenario] f0, 150)."),
    fs: float | None = typer.Option(None, "--fs", help="Sampling rate, Hz (default: "
                                    "[scenario] fs, 2500)."),
    rig_file: Path | None = typer.Option(None, "--rig", help=_RIG_HELP, dir_okay=False),
    config: Path | None = typer.Option(None, "--config", help=_CONFIG_RIG_HELP,
                                       dir_okay=False),
    allow_long: bool = _ALLOW_LONG,
) -> None:
    """The §5 experiment on the virtual rig: A1e, A2e, H, INV (Fig 17, attenuation table)."""
    from piezoavc._limits import check, check_seconds
    from piezoavc.studies.experiment import run_experiment_study

    check("--seeds", seeds, lo=1, hi=100, integer=True)
    check_seconds(seconds, allow_long=allow_long)
    params = _rig_device(rig_file, config=config, f0=f0, fs=fs)
    from piezoavc._progress import progress_bar

    _compile_notice()
    with progress_bar(4 * seeds, "reproduce experiment", unit="run") as bar:
        def progress(c, seed, r):
            bar.set_postfix_str(f"done {c} seed {seed}")
            bar.update(1)

        s = run_experiment_study(out=out, json_path=json_file, seeds=tuple(range(seeds)),
                                 seconds=seconds, params=params, progress=progress)
    keys = list(s["A1e"]["attenuation_db"])
    typer.echo("| controller | " + " | ".join(f"{params.f0 * int(k):g} Hz" for k in keys)
               + " | (paper) |")
    typer.echo("|---|" + "---|" * (len(keys) + 1))
    for c in ("A1e", "A2e", "H", "INV"):
        a, p = s[c]["attenuation_db"], s[c]["paper_attenuation_db"]
        paper = " / ".join(f"{p[k]:.1f}" for k in keys) if p else "-"
        typer.echo(f"| {c} | " + " | ".join(f"{a[k]:.1f}" for k in keys) + f" | {paper} |")
        for w in s[c]["warnings"]:
            typer.echo(f"warning: {c}: {w}", err=True)


def _rig_device(rig_file: Path | None, *, config: Path | None = None,
                f0: float | None = None, fs: float | None = None):
    """The virtual rig's device at the run's operating point (:func:`piezoavc.runs.build_run`:
    preset, ``--config``'s ``[scenario]`` and ``[rig]``, ``--rig``, then ``--f0``/``--fs``),
    range-checked with each value named by its source."""
    from piezoavc.runs import build_run

    return build_run(None, plant="rig", config=_load("paper", config) if config else None,
                     rig_file=rig_file, scenario={"f0": f0, "fs": fs},
                     scenario_source={"f0": "--f0", "fs": "--fs"}).device


def _hardware_setup(backend: str, config: Path | None, rig_file: Path | None, block: int,
                    latency: int | None, realtime: bool, seed: int, seconds: float,
                    f0: float | None = None):
    """The set-up of a hardware command (:func:`piezoavc.runs.build_run`, no controller yet)
    and its backend at the scenario's rate."""
    from piezoavc._limits import check
    from piezoavc.realtime.backend import backend_names
    from piezoavc.runs import build_run
    from piezoavc.studies.hardware import backend_from_config

    if backend not in backend_names():
        raise ValueError(f"backend={backend!r} is invalid: allowed "
                         f"{', '.join(repr(b) for b in backend_names())}")
    setup = build_run(None, plant="backend", backend=backend,
                      config=_load("paper", config) if config else None, rig_file=rig_file,
                      scenario={"f0": f0}, scenario_source="--f0")
    fs = setup.scenario.fs
    max_block = min(1000, int(seconds * fs))
    check("--block", block, lo=1, hi=max(1, max_block), integer=True, unit="samples",
          hint=f"at most 1000 and at most the run, {seconds:g} s x {fs:g} Hz")
    check("--latency", latency, lo=max(0, block - 1), hi=max(block - 1, 10 * block),
          integer=True, unit="samples")
    be = backend_from_config(backend, setup, block=block, latency=latency, paced=realtime,
                             seed=seed)
    return setup, be


@app.command("run")
def run_cmd(
    backend: str = typer.Option("virtual", "--backend", help=_BACKEND_HELP),
    realtime: bool = typer.Option(False, "--realtime/--fast", help="Pace in wall-clock time "
                                  "(a sound card is always paced)."),
    controller: str = typer.Option("A2", "--controller",
                                   help="A1, A2, H or INV (inverse Preisach + FxLMS)."),
    seconds: float = typer.Option(60.0, "--seconds", help="Run time, s."),
    block: int = typer.Option(10, "--block", help="Samples per block."),
    latency: int | None = typer.Option(None, "--latency", help="Command latency, samples "
                                       "(default 3 x block)."),
    path_file: Path | None = typer.Option(
        None, "--path", dir_okay=False, help="path.json of `piezoavc identify path --backend "
        "...` (required with a sound card): the controller is built from it."),
    config: Path | None = typer.Option(None, "--config", help=_CONFIG_HELP, dir_okay=False),
    out: Path | None = typer.Option(None, "--out", "-o", help="Result folder (log).",
                                    file_okay=False),
    force: bool = _FORCE_OPTION,
    seed: int = typer.Option(0, "--seed", help="Noise / identification seed."),
    rig_file: Path | None = typer.Option(None, "--rig", help=_RIG_HELP, dir_okay=False),
    fmt: _SignalFormat = typer.Option("json", "--format", help=_FORMAT_HELP),
    allow_long: bool = _ALLOW_LONG,
    baseline_seconds: float | None = typer.Option(
        None, "--baseline-seconds", help="Control-off baseline measured first, s (the "
        "attenuation is against it; default 3 s, at most the run's --seconds)."),
    baseline: Path | None = typer.Option(None, "--baseline", file_okay=False, help="Take the "
                                         "baseline of an earlier run folder instead."),
    stack_file: Path | None = typer.Option(
        None, "--stack", dir_okay=False, help="model.json of `piezoavc identify stack` (e.g. "
        "of a `measure backend vx` record), or any family's model file of `identify "
        "compare`: the stack model of INV's inverse and A2's generator, over --config's."),
) -> None:
    """Run a controller in the real-time loop; Ctrl-C / SIGTERM ramps down and stops cleanly.

    First the control-off baseline (--baseline-seconds with the command at zero, or
    --baseline DIR); the attenuation per harmonic and of the total against it goes into the
    summary, run.json (attenuation_db), attenuation.csv and spectrum.png.

    A watchdog (limits in [hardware]) ramps down and exits 3 on a command beyond
    command_limit, a slew beyond slew_limit, a non-finite value, a runaway error, repeated
    xruns or a dead input, and on a log writer that fails (a full disk).  Signals stream into
    --out itself (signals.bin, readable while running); a killed or failed run keeps its
    folder (marked incomplete or failed; `piezoavc report` reads it), which no later command
    replaces without --force.

    On a rig (docs/hardware.md): `piezoavc devices`; a config with [hardware] (device,
    channels, volts per full scale, limits) and [scenario] f0/fs, checked by `piezoavc
    config validate`; shaker off: `piezoavc calibrate --backend sounddevice --config C
    --out cal` and `piezoavc identify path --backend sounddevice --config C --out path`;
    shaker on: `piezoavc run --backend sounddevice --config C --path path/path.json`.
    """
    from piezoavc._limits import check, check_seconds
    from piezoavc.realtime import RealtimeRunner

    check_seconds(seconds, allow_long=allow_long)
    check("--seed", seed, lo=0, integer=True)
    if out is not None:  # refused (or locked) before the backend is touched
        from piezoavc.studies._output import check_output

        check_output(out, "run")
    check("--baseline-seconds", baseline_seconds, lo=0.5, hi=600.0, unit="s")
    if baseline_seconds is None:
        baseline_seconds = max(0.5, min(3.0, seconds))
    setup, be = _hardware_setup(backend, config, rig_file, block, latency, realtime,
                                seed, seconds)
    if getattr(be, "multichannel", False):
        _run_multi(be, setup, controller=controller, seconds=seconds,
                   baseline_seconds=baseline_seconds, path_file=path_file, out=out,
                   baseline=baseline, stack_file=stack_file, netcdf=fmt is _SignalFormat.netcdf)
        return
    cfg = setup.config
    _compile_notice()
    from piezoavc.runs import build_run

    # the one run builder: the plant's tunings (the rig's on the virtual backend, hardware
    # tunings on a card; the step derated for the latency), the configured stack, then
    # [control.NAME] of --config, then --stack
    plan = build_run(controller, plant="backend", backend=backend, config=cfg,
                     rig_file=rig_file, latency=be.latency,
                     options=_stack_model_options(stack_file, controller, cfg),
                     options_source="--stack")
    f0 = plan.scenario.f0
    if path_file is not None:
        from piezoavc.studies.hardware import load_path, path_controller

        ctrl, _ = path_controller(plan, load_path(path_file), be)
    elif backend == "virtual":
        from piezoavc.simulation.rig import Rig, rig_controller

        ctrl = rig_controller(controller, Rig(plan.device, seed=seed), latency=be.latency,
                              seed=seed, scenario=plan.scenario, **plan.options)
    else:
        raise ValueError(f"--path=None is invalid with --backend {backend}: allowed the "
                         "path.json of `piezoavc identify path --backend ...` (docs/hardware.md)")
    if out is None:
        out = Path(f"run-{ctrl.name}-{'paced' if be.paced else 'fast'}")
    from piezoavc.studies import hardware as hwst

    base = (hwst.load_baseline(baseline, fs=be.fs, f0=f0) if baseline is not None
            else None)  # an earlier folder's: checked before anything is created
    from piezoavc._progress import progress_bar
    from piezoavc.studies._output import live_output

    folder = None
    try:
        # the log goes into the visible folder as it comes (never lost: kept on any error),
        # the control-off baseline first
        with live_output(out, "run") as folder, \
                progress_bar(None, f"run {ctrl.name}", unit="block") as bar:
            tmp = folder.path
            if base is None:
                typer.echo(f"run: control-off baseline ({baseline_seconds:g} s) into {tmp}",
                           err=True)
                base = hwst.measure_baseline(be, cfg, seconds=baseline_seconds, f0=f0)
            hwst.save_baseline(tmp, base)
            typer.echo(f"run: log while running in {tmp}/signals.bin, blocks.csv", err=True)

            def progress(j, n_blocks):
                bar.total = n_blocks
                bar.update(1)

            log = RealtimeRunner(be, ctrl, out=tmp, limits=cfg.hardware, f0=f0).run(
                seconds, progress=progress)
            if fmt is _SignalFormat.netcdf:
                from piezoavc.export import write_signals

                write_signals(log, tmp, seed=seed)
            if log.info.get("log_error"):
                folder.incomplete(f"log writer failed: {log.info['log_error']['message']}")
            t = log.timing()
            units = cfg.hardware.units()  # the error at the sensor, the command at the stack
            log.info["units"] = units
            n_run = int(log.info.get("run_samples", log.e.size))
            if n_run >= int(0.4 * be.fs):
                att = hwst.attenuation(base, log.e, run_samples=n_run, f0=f0,
                                       n_harmonics=plan.scenario.n_harmonics,
                                       scale=units["error_per_v"], unit=units["error_unit"])
                levels = hwst.write_attenuation(tmp, base, log.e, att, units=units)
            else:
                levels = "run shorter than 0.4 s of control: no attenuation"
            eps = log.late_episodes() if log.lateness.size else []
            stalls = (f" in {len(eps)} episode(s), worst "
                      f"{1e3 * max(x['max_late_s'] for x in eps):.1f} ms late" if eps else "")
            line = (f"{ctrl.name}: {log.u.size / be.fs:.1f} s, stop: {log.stop_reason}, missed "
                    f"deadlines: {log.missed}{stalls}, xruns: {log.xruns}; controller time per "
                    f"block mean {t['block_mean_s'] * 1e6:.0f} us, p99 "
                    f"{t['block_p99_s'] * 1e6:.0f} us, max {t['block_max_s'] * 1e6:.0f} us "
                    f"({t['sample_mean_s'] * 1e6:.1f} us/sample, "
                    f"{100 * t['sample_mean_s'] * be.fs:.2f} % of T); {levels}")
            _write_run_summary(tmp, log, line, realtime=be.paced, block=block,
                               latency=be.latency)
    except Exception as exc:
        if folder is None or isinstance(exc, ValueError) or os.environ.get("PIEZOAVC_DEBUG"):
            raise  # before the folder existed, or bad input: the boundary's one line
        msg = " ".join(str(exc).split()) or type(exc).__name__
        typer.echo(f"error: the run failed ({type(exc).__name__}: {msg}); what was logged is "
                   f"kept in {out} (marked failed)", err=True)
        raise typer.Exit(EXIT_DIVERGED) from None
    typer.echo(f"{line}; log in {out}")
    if log.fault:
        cause = log.stop_reason.split(":", 1)[1].strip()
        typer.echo(f"error: the run stopped on a fault ({cause}); log in {out}", err=True)
        raise typer.Exit(EXIT_DIVERGED)


def _run_multi(be, setup, *, controller: str, seconds: float, baseline_seconds: float,
               path_file: Path | None, out: Path | None, baseline: Path | None,
               stack_file: Path | None, netcdf: bool) -> None:
    """``run`` through a multichannel backend (:func:`piezoavc.studies.hardware_multi.run_multi`):
    every input checked before the backend starts, the folder staged (complete or absent)."""
    from piezoavc.studies import hardware_multi as hwm
    from piezoavc.studies._output import staged_output

    key = controller.upper()
    bname = getattr(be, "backend_name", "jack-multi")
    if key not in hwm.CONTROLLERS:
        raise ValueError(f"--controller={controller!r} is invalid with --backend {bname}: "
                         f"allowed {' or '.join(hwm.CONTROLLERS)} (A2 and INV need a hysteresis "
                         "model per stack, which a multichannel backend does not have; "
                         "simulate --plant platform runs them)")
    for opt, given in (("--baseline", baseline), ("--stack", stack_file)):
        if given is not None:
            raise ValueError(f"{opt}={str(given)!r} is invalid with --backend {bname}: "
                             "allowed without it (the baseline is measured first)")
    if netcdf:
        raise ValueError(f"--format=netcdf is invalid with --backend {bname}: allowed json "
                         "(the signals go into signals.npz)")
    if path_file is None:
        raise ValueError(f"--path=None is invalid with --backend {bname}: allowed the "
                         f"path.json of `piezoavc identify path --backend {bname}` "
                         "(docs/platform.md)")
    path, info = hwm.load_multipath(path_file)
    sc = setup.scenario
    hwm.check_multipath(path_file, path, info, be, f0=sc.f0)
    if out is None:
        out = Path(f"run-{key}-multichannel")
    _compile_notice()
    with staged_output(out, "run") as tmp:
        typer.echo(f"run: control-off baseline ({baseline_seconds:g} s), then {key} for "
                   f"{seconds:g} s through {be!r}", err=True)
        res = hwm.run_multi(be, setup.config, tmp, path=path, info=info, controller=key,
                            seconds=seconds, baseline_seconds=baseline_seconds, f0=sc.f0,
                            n_harmonics=sc.n_harmonics, measure=sc.measure,
                            path_file=str(path_file))
    typer.echo(f"{res['line']}; {out}/summary.md")
    if res["diverged"]:
        typer.echo(f"error: {key} diverged at sample {res['sample']} ({res['cause']}); its "
                   f"commands are zero from there; {out}", err=True)
        raise typer.Exit(EXIT_DIVERGED)


def _stack_model(stack_file: Path | None, cfg: Any, *, plant: str = "paper",
                 creep_file: Path | None = None) -> Any:
    """The stack model of ``--stack FILE`` and ``--creep-model FILE``
    (:func:`~piezoavc.identification.modelfile.load_stack` over the configured stack), or
    None."""
    if stack_file is None and creep_file is None:
        return None
    if plant != "paper":
        opt = "--stack" if stack_file is not None else "--creep-model"
        given = stack_file if stack_file is not None else creep_file
        raise ValueError(f"{opt}={str(given)!r} is invalid with --plant {plant}: allowed "
                         "with --plant paper (the rig's stack is the rig's)")

    from piezoavc.identification.modelfile import load_stack

    return load_stack(stack_file, actuator=(cfg or _load("paper", None)).build_actuator(),
                      creep=creep_file)


def _stack_model_options(stack_file: Path | None, controller: str, cfg: Any = None) -> dict:
    """``{"stack": model}`` of ``run --stack FILE`` (an identified stack model over the
    configured stack ``cfg``'s), or ``{}``."""
    if stack_file is None:
        return {}
    from piezoavc.control.base import get_controller

    key = controller.upper().rstrip("E")
    if "stack" not in get_controller(key).options:
        raise ValueError(f"--stack={str(stack_file)!r} is invalid with --controller "
                         f"{controller}: allowed with A2 or INV (the controllers that model "
                         "the stack)")
    return {"stack": _stack_model(stack_file, cfg)}


@app.command("devices")
def devices_cmd() -> None:
    """List the sound-card devices PortAudio sees (for [hardware] device = ...)."""
    from piezoavc.realtime.sounddevice_backend import list_devices

    devs = list_devices()
    typer.echo("| index | name | host API | inputs | outputs | default rate (Hz) |")
    typer.echo("|---|---|---|---|---|---|")
    for d in devs:
        typer.echo(f"| {d['index']} | {d['name']} | {d['hostapi']} | {d['inputs']} | "
                   f"{d['outputs']} | {d['default_samplerate']:g} |")
    if not devs:
        typer.echo("no devices (is the JACK server / sound card there?)", err=True)


def _hardware_measure(kind: str, backend: str, config, rig_file, block, latency, seed, out,
                      force, excitation, seconds, f0, average=False, repeats=None, min_fit=85.0,
                      max_disturbed=2):
    from piezoavc._limits import check
    from piezoavc.studies._output import staged_output

    check("--seconds", seconds, lo=0.5, hi=600.0, unit="s")
    setup, be = _hardware_setup(backend, config, rig_file, block, latency,
                                backend != "virtual", seed, seconds, f0=f0)
    cfg, f0 = setup.config, setup.scenario.f0
    check("--repeats", repeats, lo=1, hi=20, integer=True)
    if repeats is None:  # with the shaker on, each play meets it at another phase: more
        repeats = 6 if average else 3
    check("--min-fit", min_fit, lo=0.0, hi=100.0, unit="%")
    check("--max-disturbed", max_disturbed, lo=0, integer=True)
    n_h = setup.scenario.n_harmonics
    n = int(round(seconds * be.fs))
    _compile_notice()
    from piezoavc.studies import hardware as hwst

    study = hwst.calibrate_study if kind == "calibrate" else hwst.identify_path_study
    if getattr(be, "multichannel", False):  # N commands, M errors: per channel, M x N path
        from piezoavc.studies import hardware_multi as hwm

        study = (hwm.calibrate_multi_study if kind == "calibrate"
                 else hwm.identify_multipath_study)
    with staged_output(out, kind) as tmp:
        res = study(be, cfg, tmp, f0=f0, n_harmonics=n_h, excitation=excitation,
                    n_samples=n, seed=seed, average=average, repeats=repeats,
                    min_fit=min_fit, max_disturbed=max_disturbed)
    typer.echo(f"{res['line']}; wrote {out}")


_EXCITATION = typer.Option(0.2, "--excitation", help="Excitation std, DAC V (safe level: at "
                           "most command_limit / 3; clipped at 3 sigma).")
_HW_BACKEND = typer.Option("virtual", "--backend", help=_BACKEND_HELP)
_HW_CONFIG = typer.Option(None, "--config", help=_CONFIG_HELP, dir_okay=False)
_HW_BLOCK = typer.Option(10, "--block", help="Samples per block (use the run's).")
_HW_LATENCY = typer.Option(None, "--latency", help="Backend latency, samples (use the run's).")
_HW_SEED = typer.Option(0, "--seed", help="Excitation seed.")
_HW_RIG = typer.Option(None, "--rig", help=_RIG_HELP, dir_okay=False)
_HW_AVERAGE = typer.Option(False, "--average", help="The disturbance may run: remove it by "
                           "synchronous averaging (its harmonics fitted in 1 s of zeros before "
                           "and after each play). Without it a line on either input refuses.")
_HW_REPEATS = typer.Option(None, "--repeats", help="Repeats the measurement is split into (the "
                           "path is their mean; their spread is reported); default 3, 6 with "
                           "--average.")
_HW_MIN_FIT = typer.Option(85.0, "--min-fit", help="Quality bound: a repeat fitting below this "
                           "(%) is measured again; too few good repeats refuse.")
_HW_MAX_DISTURBED = typer.Option(2, "--max-disturbed", help="Late blocks + xruns a repeat may "
                                 "have; more: measured again.")


@measure_app.command("backend")
def measure_backend_cmd(
    programme: str = typer.Argument(..., help="vx (voltage-displacement cycles), pe (P-E "
                                    "cycles, Sawyer-Tower on the reference input) or forc."),
    backend: str = _HW_BACKEND,
    out: Path = typer.Option(..., "--out", "-o", help="Output folder (measurement.csv).",
                             file_okay=False),
    force: bool = _FORCE_OPTION,
    config: Path | None = _HW_CONFIG,
    calibration: Path | None = typer.Option(
        None, "--calibration", dir_okay=False, help="calibration.json of `piezoavc calibrate` "
        "with the same backend settings: its round-trip latency is compensated."),
    latency_samples: int | None = typer.Option(None, "--latency-samples", help="The "
                                               "round-trip latency instead, samples."),
    amplitude: float = typer.Option(..., "--amplitude", help="Voltage amplitude at the "
                                    "stack, V."),
    amplifier_gain: float = typer.Option(..., "--amplifier-gain", help="Stack volts per "
                                         "command volt (V/V)."),
    series_capacitance: float | None = typer.Option(None, "--series-capacitance",
                                                    help="pe: the Sawyer-Tower capacitor, F."),
    frequency: float = typer.Option(10.0, "--frequency", help="Sine frequency, Hz (a whole "
                                    "number of samples per cycle is used)."),
    n_cycles: int = typer.Option(8, "--cycles", help="Cycles, including the 2-cycle soft "
                                 "start."),
    block: int = _HW_BLOCK,
    latency: int | None = _HW_LATENCY,
    rig_file: Path | None = _HW_RIG,
) -> None:
    """Play an identification programme through a backend; write what `identify` reads.

    Wiring (docs/hardware.md): command output -> amplifier -> stack; displacement sensor ->
    [hardware] displacement_channel (vx, forc; scale displacement_sensitivity); the stack's
    charge (charge amplifier, Sawyer-Tower capacitor) -> charge_channel (pe; scale
    charge_sensitivity).  A programme whose input is not configured is refused.  Run
    `piezoavc calibrate` first and pass its calibration.json (the shaker off).
    """
    from piezoavc._limits import check
    from piezoavc.realtime.measure import PROGRAMMES
    from piezoavc.studies._output import staged_output

    if programme not in PROGRAMMES:
        raise ValueError(f"programme={programme!r} is invalid: allowed "
                         + ", ".join(PROGRAMMES))
    if backend == "virtual":
        raise ValueError("backend='virtual' is invalid for measure: the virtual rig has no "
                         "displacement or charge sensor (its input is the accelerometer); "
                         "allowed a sound card (sounddevice; a JACK loopback tests the wiring)")
    check("--amplitude", amplitude, lo=0.0, lo_open=True, hi=1e4, unit="V")
    check("--amplifier-gain", amplifier_gain, lo=0.0, lo_open=True, unit="V/V")
    check("--series-capacitance", series_capacitance, lo=0.0, lo_open=True, unit="F")
    check("--cycles", n_cycles, lo=3, hi=10_000, integer=True)
    check("--latency-samples", latency_samples, lo=0, hi=100_000, integer=True)
    if (calibration is None) == (latency_samples is None):
        raise ValueError("--calibration/--latency-samples: give exactly one (the round-trip "
                         "latency to compensate; piezoavc calibrate measures it)")
    from piezoavc.studies import hardware as hwst

    lat = hwst.calibrated_latency(calibration) if calibration is not None \
        else int(latency_samples)  # type: ignore[arg-type]
    setup, be = _hardware_setup(backend, config, rig_file, block, latency,
                                backend != "virtual", 0, 1.0)
    # the programme's inputs: the displacement / charge channels (refused if not wired)
    hw, _, _ = hwst.measure_hardware(setup.config.hardware, programme)
    cfg = setup.config.model_copy(update={"hardware": hw})
    import dataclasses

    be = hwst.backend_from_config(backend, dataclasses.replace(setup, config=cfg), block=block,
                                  latency=latency, paced=True)
    check("--frequency", frequency, lo=0.0, lo_open=True, hi=be.fs / 8, unit="Hz",
          hint="at least 8 samples per cycle")
    with staged_output(out, "measure backend") as tmp:
        res = hwst.measure_study(be, cfg, tmp, kind=programme, amplitude=amplitude,
                                 frequency=frequency, n_cycles=n_cycles,
                                 amplifier_gain=amplifier_gain, latency_samples=lat,
                                 series_capacitance=series_capacitance)
    typer.echo(f"{res['line']}; wrote {out}")


@app.command("calibrate")
def calibrate_cmd(
    backend: str = _HW_BACKEND,
    out: Path = typer.Option(..., "--out", "-o", help="Output folder.", file_okay=False),
    force: bool = _FORCE_OPTION,
    config: Path | None = _HW_CONFIG,
    seconds: float = typer.Option(4.0, "--seconds", help="Excitation length, s."),
    excitation: float = _EXCITATION,
    f0: float | None = typer.Option(None, "--f0", help="Frequency of the harmonics the gains "
                                    "are read at, Hz (default [scenario] f0)."),
    block: int = _HW_BLOCK,
    latency: int | None = _HW_LATENCY,
    seed: int = _HW_SEED,
    rig_file: Path | None = _HW_RIG,
    average: bool = _HW_AVERAGE,
    repeats: int | None = _HW_REPEATS,
    min_fit: float = _HW_MIN_FIT,
    max_disturbed: int = _HW_MAX_DISTURBED,
) -> None:
    """Round-trip latency (samples), channel gains and noise floor through a backend.

    Refuses with one line when a disturbance runs (the shaker on) unless --average, and
    when too few repeats are undisturbed (late blocks, xruns) or fit above --min-fit.
    """
    _hardware_measure("calibrate", backend, config, rig_file, block, latency, seed, out,
                      force, excitation, seconds, f0, average, repeats, min_fit, max_disturbed)


@identify_app.command("path")
def identify_path_cmd(
    backend: str = _HW_BACKEND,
    out: Path = typer.Option(..., "--out", "-o", help="Output folder (path.json).",
                             file_okay=False),
    force: bool = _FORCE_OPTION,
    config: Path | None = _HW_CONFIG,
    seconds: float = typer.Option(8.0, "--seconds", help="Excitation length, s."),
    excitation: float = _EXCITATION,
    f0: float | None = typer.Option(None, "--f0", help="Disturbance frequency, Hz (default "
                                    "[scenario] f0)."),
    block: int = _HW_BLOCK,
    latency: int | None = _HW_LATENCY,
    seed: int = _HW_SEED,
    rig_file: Path | None = _HW_RIG,
    average: bool = _HW_AVERAGE,
    repeats: int | None = _HW_REPEATS,
    min_fit: float = _HW_MIN_FIT,
    max_disturbed: int = _HW_MAX_DISTURBED,
) -> None:
    """Secondary path command -> error through a backend (disturbance off, or --average).

    Checked as calibrate: a running disturbance, disturbed repeats and a fit below --min-fit
    refuse with one line.
    """
    _hardware_measure("identify path", backend, config, rig_file, block, latency, seed, out,
                      force, excitation, seconds, f0, average, repeats, min_fit, max_disturbed)


def _write_run_summary(tmp: Path, log, line: str, *, realtime: bool, block: int,
                       latency: int) -> None:
    """``run_log.png`` (error and command against time) and ``summary.md`` of a run."""
    from piezoavc.plotting.rig import plot_run_log
    from piezoavc.plotting.style import new_figure, save

    fig, ax = new_figure(2, 1, figsize=(7, 4), sharex=True)
    plot_run_log(log, ax=ax)
    ax[0].set_title("range of the error and the command per 20 ms (the command ramps down "
                    "at the end)", fontsize=9)
    fig_name = save(fig, tmp / "run_log.png")
    (tmp / "summary.md").write_text("\n".join([
        "# piezoavc run", "",
        f"{'Paced (wall-clock)' if realtime else 'As fast as possible'}; blocks of {block} "
        f"samples, command latency {latency} samples.", "", line + ".", "",
        f"Files: `run.json` (timing, late blocks, settings), the signals, `{fig_name}`.", ""]),
        encoding="utf-8")
