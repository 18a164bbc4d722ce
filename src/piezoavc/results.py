"""Result folders read back into typed objects: one :func:`load` for every kind a command writes.

Every command that writes ``--out`` leaves a folder whose main JSON file names its ``kind``
(folders of older versions, without the field, are recognised by their files):

=================== =================================== ===============================
kind                written by                          loaded as
=================== =================================== ===============================
``simulate``        ``piezoavc simulate``               ``SimulationResult``
``table1``          ``piezoavc reproduce table1``       :class:`Table1Result`
``experiment``      ``piezoavc reproduce experiment``   :class:`ExperimentResult`
``sweep``           ``piezoavc sweep`` (and the studies ``SweepResult``
                    on it: envelope, drift, path change
                    ...)
``identify``        ``piezoavc identify preisach|forc|  :class:`IdentifyResult`
                    stack``
``actuator``        ``piezoavc actuator``               ``ActuatorStudy``
``run``             ``piezoavc run`` (any backend)      ``RunLog``
``calibrate``       ``piezoavc calibrate``              :class:`CalibrationResult`
``path``            ``piezoavc identify path``          :class:`PathResult`
``platform``        ``piezoavc simulate --plant         :class:`PlatformResult`
                    platform``, ``run --backend
                    jack-multi``
``platform-study``  ``piezoavc study platform NAME``    :class:`PlatformStudyResult`
``calibrate-multi`` ``piezoavc calibrate --backend      :class:`MultiCalibrationResult`
                    jack-multi``
``multipath``       ``piezoavc identify path --backend  :class:`MultiPathResult`
                    jack-multi``
=================== =================================== ===============================

(:class:`~piezoavc.simulation.result.SimulationResult`,
:class:`~piezoavc.sweeps.runner.SweepResult`, :class:`~piezoavc.studies.actuator.ActuatorStudy`,
:class:`~piezoavc.realtime.runner.RunLog` live beside the code that makes them.)

Per-harmonic values are keyed by the harmonic number (``1``, ``2`` ...; the JSON files hold
the strings ``"1"``, ``"2"`` ...).  Every object's ``repr`` is one line (no arrays).  A folder
that is none of these is a one-line :class:`~piezoavc.errors.ParameterError` naming it.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from piezoavc.control.multichannel import MultiPath
from piezoavc.control.path import PathModel
from piezoavc.errors import ParameterError
from piezoavc.identification.modelfile import load_model
from piezoavc.identification.result import FitResult
from piezoavc.realtime.runner import RunLog
from piezoavc.simulation.result import SimulationResult
from piezoavc.studies.actuator import ActuatorStudy
from piezoavc.sweeps.runner import SweepResult

__all__ = ["KINDS", "CalibrationResult", "ExperimentLine", "ExperimentResult", "IdentifyResult",
           "Levels", "MultiCalibrationResult", "MultiPathResult", "PathResult", "PlatformResult", "PlatformStudyResult", "Table1Result",
           "by_harmonic", "kind_of", "load"]

KINDS = ("simulate", "table1", "experiment", "sweep", "identify", "actuator", "run",
         "calibrate", "path", "platform", "platform-study", "calibrate-multi", "multipath")
"""The result kinds :func:`load` reads (the ``kind`` field of their main JSON file)."""

_MAIN_FILE = {"sweep": "sweep.json", "experiment": "experiment.json", "table1": "table1.json",
              "simulate": "result.json", "identify": "model.json", "actuator": "summary.json",
              "run": "run.json", "calibrate": "calibration.json", "path": "path.json",
              "platform": "result.json", "platform-study": "results.json",
              "calibrate-multi": "calibration.json", "multipath": "path.json"}
"""Kind -> the file that holds its ``kind`` field (identify: the model file's own format)."""


def by_harmonic(d: dict[Any, Any]) -> dict[int, Any]:
    """A per-harmonic dict read from JSON (keys ``"1"`` ...) keyed by the harmonic number."""
    return {int(k): v for k, v in d.items()}


def _read_json(path: Path) -> Any:
    return json.loads(path.read_text("utf-8"))


@contextmanager
def _reading(folder: Path, kind: str) -> Iterator[None]:
    """Read a ``kind`` folder: a missing or malformed file becomes :func:`_bad`'s one-line
    error naming the folder and the command that writes it."""
    try:
        yield
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise _bad(folder, kind, exc) from None


def _bad(folder: Path, kind: str, exc: Exception) -> ParameterError:
    return ParameterError(f"folder={str(folder)!r} is not a {kind} folder "
                          f"({type(exc).__name__}: {exc}): allowed the --out of the command "
                          f"that writes it ({kind})")


def kind_of(folder: str | Path) -> str:
    """The result kind of ``folder`` (one of :data:`KINDS`).

    From the ``kind`` field of its main JSON file; a folder of an older version (no field) by
    the files its command writes.  Anything else: one-line :class:`ParameterError`.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ParameterError(f"folder={str(folder)!r} is invalid: allowed an existing result "
                             "folder")
    for kind, name in _MAIN_FILE.items():
        p = folder / name
        if not p.is_file():
            continue
        try:
            data = _read_json(p)
        except (OSError, ValueError):
            continue
        if not isinstance(data, dict):
            continue
        if kind == "identify":
            if str(data.get("format", "")).startswith("piezoavc"):
                return "identify"
        elif data.get("kind") == kind:
            return kind
    # written before the kind field: by the files
    names = {p.name for p in folder.iterdir()}
    legacy = (("sweep", {"sweep.json"}), ("experiment", {"experiment.json"}),
              ("table1", {"table1.json"}), ("simulate", {"result.json", "signals.npz"}),
              ("identify", {"fit_report.json", "model.json"}),
              ("actuator", {"summary.json", "pe_loop.png"}), ("run", {"run.json"}),
              ("calibrate", {"calibration.json"}), ("path", {"path.json"}))
    for kind, files in legacy:
        if files <= names:
            return kind
    raise ParameterError(f"folder={str(folder)!r} is not a result folder (no main file with "
                         f"a kind: {', '.join(sorted(set(_MAIN_FILE.values())))}): allowed "
                         "the --out of a piezoavc command")


def load(folder: str | Path) -> Any:
    """The typed result of a folder a piezoavc command wrote (module table).

    Examples
    --------
    >>> res = load("out/sim")                # doctest: +SKIP
    >>> res.level_db[1]                      # doctest: +SKIP
    -98.9
    """
    folder = Path(folder)
    kind = kind_of(folder)
    return _LOADERS[kind](folder)


# -- table 1 -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Levels:
    """One algorithm's levels on one plant (dB re the control-off fundamental).

    ``attenuation_db`` is None for control off; ``band_level_db`` is empty there.
    """

    level_db: dict[int, float]
    band_level_db: dict[int, float] = field(default_factory=dict)
    attenuation_db: float | None = None

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Levels:
        """From the JSON of :meth:`~piezoavc.simulation.result.SimulationResult.summary`."""
        att = d.get("attenuation_db")
        return cls(level_db=by_harmonic(d["level_db"]),
                   band_level_db=by_harmonic(d.get("band_level_db", {})),
                   attenuation_db=None if att is None else float(att))


@dataclass(eq=False)
class Table1Result:
    """A ``piezoavc reproduce table1`` folder (``table1.json``).

    Attributes
    ----------
    plants
        ``{"continuous": {"off": Levels, "A1": ..., "A2": ..., "H": ...}, "staircase": ...}``.
    reference_m_s2
        Per plant: the control-off fundamental amplitude, the dB reference (m/s^2).
    reference
        What the levels are relative to (text).
    settings
        Seconds, seed, f0_hz, fs_hz, the step sizes, the version ...
    notes
        Further runs (``A2_after_6s``: :class:`Levels`).
    folder
        Where it was read from.
    """

    plants: dict[str, dict[str, Levels]]
    reference_m_s2: dict[str, float]
    reference: str
    settings: dict[str, Any]
    notes: dict[str, Levels]
    folder: Path | None = None

    @property
    def f0(self) -> float:
        """Disturbance frequency, Hz."""
        return float(self.settings["f0_hz"])

    @property
    def fs(self) -> float:
        """Sampling rate, Hz."""
        return float(self.settings["fs_hz"])

    def __repr__(self) -> str:
        c = self.plants["continuous"]
        att = ", ".join(f"{n} {c[n].attenuation_db:.1f} dB" for n in c if n != "off")
        return (f"Table1Result(f0={self.f0:g} Hz, fs={self.fs:g} Hz, "
                f"{self.settings['seconds']:g} s; continuous: {att}; "
                f"plants {'/'.join(self.plants)})")

    @classmethod
    def load(cls, folder: str | Path) -> Table1Result:
        """Read ``folder/table1.json``."""
        folder = Path(folder)
        with _reading(folder, "reproduce table1"):
            d = _read_json(folder / "table1.json")
            plants, refs = {}, {}
            for plant, block in (("continuous", d), ("staircase", d["staircase"])):
                refs[plant] = float(block["off"]["reference_m_s2"])
                plants[plant] = {"off": Levels(level_db=by_harmonic(block["off"]["level_db"]))}
                plants[plant].update({n: Levels.from_dict(block[n]) for n in ("A1", "A2", "H")})
            return cls(plants=plants, reference_m_s2=refs, reference=str(d["reference"]),
                       settings=dict(d["settings"]),
                       notes={k: Levels.from_dict(v) for k, v in d.get("notes", {}).items()},
                       folder=folder)


# -- the experiment ------------------------------------------------------------------------------
@dataclass(frozen=True)
class ExperimentLine:
    """One controller of the experiment: mean over the seeds and the spread (dB)."""

    attenuation_db: dict[int, float]
    min: dict[int, float]
    max: dict[int, float]
    band_attenuation_db: dict[int, float]
    error_rms_V: float
    off_rms_V: float
    warnings: tuple[str, ...]
    per_seed: tuple[dict[str, Any], ...]
    paper_attenuation_db: dict[int, float] | None

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ExperimentLine:
        """From one controller's entry of ``experiment.json``."""
        seeds = []
        for r in d["per_seed"]:
            r = dict(r)
            for k in ("attenuation_db", "band_attenuation_db", "off_level_dB_re_f0"):
                r[k] = by_harmonic(r[k])
            seeds.append(r)
        paper = d.get("paper_attenuation_db")
        return cls(attenuation_db=by_harmonic(d["attenuation_db"]), min=by_harmonic(d["min"]),
                   max=by_harmonic(d["max"]),
                   band_attenuation_db=by_harmonic(d["band_attenuation_db"]),
                   error_rms_V=float(d["error_rms_V"]), off_rms_V=float(d["off_rms_V"]),
                   warnings=tuple(d.get("warnings", ())), per_seed=tuple(seeds),
                   paper_attenuation_db=None if paper is None else by_harmonic(paper))


@dataclass(eq=False)
class ExperimentResult:
    """A ``piezoavc reproduce experiment`` folder (``experiment.json``).

    Attributes
    ----------
    controllers
        Controller name -> :class:`ExperimentLine`.
    control_off_db_re_f0
        ``{"rig": {k: dB}, "read_from_paper": {k: dB}}``.
    secondary_path
        Per seed (its string): the identified path's fit figures.
    settings
        Seeds, seconds, the rig parameters (``f0``, ``fs`` ...), the version.
    folder
        Where it was read from.
    """

    controllers: dict[str, ExperimentLine]
    control_off_db_re_f0: dict[str, dict[int, float]]
    secondary_path: dict[str, Any]
    settings: dict[str, Any]
    folder: Path | None = None

    @property
    def f0(self) -> float:
        """The rig's disturbance frequency, Hz."""
        return float(self.settings["rig"]["f0"])

    @property
    def fs(self) -> float:
        """The rig's sampling rate, Hz."""
        return float(self.settings["rig"]["fs"])

    def __repr__(self) -> str:
        att = ", ".join(f"{c} {line.attenuation_db[1]:.1f} dB"
                        for c, line in self.controllers.items())
        return (f"ExperimentResult(f0={self.f0:g} Hz, fs={self.fs:g} Hz, "
                f"{len(self.settings['seeds'])} seed(s), {self.settings['seconds']:g} s; "
                f"at f0: {att})")

    @classmethod
    def load(cls, folder: str | Path) -> ExperimentResult:
        """Read ``folder/experiment.json``."""
        folder = Path(folder)
        with _reading(folder, "reproduce experiment"):
            d = _read_json(folder / "experiment.json")
            lines = {c: ExperimentLine.from_dict(v) for c, v in d.items()
                     if isinstance(v, dict) and "per_seed" in v}
            off = {k: by_harmonic(v) for k, v in d["control_off_db_re_f0"].items()}
            return cls(controllers=lines, control_off_db_re_f0=off,
                       secondary_path=dict(d["secondary_path"]), settings=dict(d["settings"]),
                       folder=folder)


# -- identification --------------------------------------------------------------------------
@dataclass(eq=False)
class IdentifyResult:
    """A ``piezoavc identify preisach|forc|stack`` folder.

    Attributes
    ----------
    fit
        The :class:`~piezoavc.identification.result.FitResult` of ``fit_report.json`` (its
        ``signals`` are not written, so empty; ``fit.model`` is the model of ``model.json``).
    model
        The identified model (:func:`~piezoavc.identification.modelfile.load_model`): a
        PreisachModel or a StackActuator.
    data
        What the command added to the report about its input (file, columns ...).
    folder
        Where it was read from.
    """

    fit: Any
    model: Any
    data: dict[str, Any]
    folder: Path | None = None

    @property
    def kind(self) -> str:
        """``"preisach"``, ``"forc"`` or ``"stack"``."""
        return str(self.fit.kind)

    def __repr__(self) -> str:
        f = self.fit
        return (f"IdentifyResult({f.kind} fit, {'success' if f.success else 'FAILED'}, "
                f"NRMSE {f.nrmse:.3%}, {len(f.parameters)} parameter(s), model "
                f"{type(self.model).__name__})")

    @classmethod
    def load(cls, folder: str | Path) -> IdentifyResult:
        """Read ``folder/model.json`` and ``folder/fit_report.json``."""
        folder = Path(folder)
        with _reading(folder, "identify"):
            rep = _read_json(folder / "fit_report.json")
            model = load_model(folder / "model.json")
            fit = FitResult.from_dict(rep, model=model)
            extra = {k: v for k, v in rep.items() if k not in FitResult.REPORT_KEYS}
            return cls(fit=fit, model=model, data=extra, folder=folder)


# -- hardware: calibrate, identify path ----------------------------------------------------------
@dataclass(eq=False)
class CalibrationResult:
    """A ``piezoavc calibrate`` folder (``calibration.json``).

    Attributes
    ----------
    latency_samples
        Round-trip latency through the backend, samples.
    round_trip_s
        The same in seconds.
    gain
        Command -> error gain, V/V.
    magnitude
        ``|H|`` at the harmonics, V/V (index 0: f0).
    noise_floor
        ``error_rms_v``, ``reference_rms_v``, densities ...
    data
        Everything the file holds (repeats, hardware, physical units ...).
    folder
        Where it was read from.
    """

    latency_samples: int
    round_trip_s: float
    gain: float
    magnitude: tuple[float, ...]
    noise_floor: dict[str, Any]
    data: dict[str, Any]
    folder: Path | None = None

    def __repr__(self) -> str:
        return (f"CalibrationResult(latency {self.latency_samples} samples "
                f"({1e3 * self.round_trip_s:.3g} ms), gain {self.gain:.4g} V/V, "
                f"{len(self.magnitude)} harmonic(s), noise floor "
                f"{self.noise_floor['error_rms_v']:.3g} V rms)")

    @classmethod
    def load(cls, folder: str | Path) -> CalibrationResult:
        """Read ``folder/calibration.json``."""
        folder = Path(folder)
        with _reading(folder, "calibrate"):
            d = _read_json(folder / "calibration.json")
            return cls(latency_samples=int(d["latency_samples"]),
                       round_trip_s=float(d["round_trip_s"]), gain=float(d["gain"]),
                       magnitude=tuple(float(m) for m in d["magnitude"]),
                       noise_floor=dict(d["noise_floor"]), data=d, folder=folder)


@dataclass(eq=False)
class PathResult:
    """A ``piezoavc identify path`` folder (``path.json``).

    Attributes
    ----------
    path
        The identified :class:`~piezoavc.control.path.PathModel` (``run --path`` uses it).
    f0, n_harmonics
        The operating point it was identified for (Hz, -).
    gain, delay_samples
        Its gain (V/V) and delay (samples) at the harmonics.
    folder
        Where it was read from.
    """

    path: Any
    f0: float
    n_harmonics: int
    gain: float
    delay_samples: int
    folder: Path | None = None

    def __repr__(self) -> str:
        i = self.path.info
        fit = i.get("fit_percent")
        return (f"PathResult({self.path.h.size} taps at fs={self.path.fs:g} Hz, f0={self.f0:g} "
                f"Hz x {self.n_harmonics}, gain {self.gain:.4g} V/V, delay "
                f"{self.delay_samples} samples" + ("" if fit is None else f", fit {fit:.1f} %")
                + ")")

    @classmethod
    def load(cls, folder: str | Path) -> PathResult:
        """Read ``folder/path.json``."""
        folder = Path(folder)
        with _reading(folder, "identify path"):
            d = _read_json(folder / "path.json")
            info = dict(d["info"])
            path = PathModel(np.asarray(d["h"], dtype=float), float(d["fs"]), info)
            return cls(path=path, f0=float(info["f0"]), n_harmonics=int(info["n_harmonics"]),
                       gain=float(info["gain"]), delay_samples=int(info["delay_samples"]),
                       folder=folder)


@dataclass(frozen=True)
class MultiCalibrationResult:
    """A ``piezoavc calibrate --backend jack-multi`` folder (``calibration.json``).

    Attributes
    ----------
    latency_samples, gain
        Per calibrated pair (command i on error i), round-trip latency (samples) and gain
        (V/V).
    channels
        Per pair everything measured (channels, magnitude and phase at the harmonics, noise
        floor, late blocks ...).
    data
        Everything the file holds.
    folder
        Where it was read from.
    """

    latency_samples: tuple[int, ...]
    gain: tuple[float, ...]
    channels: tuple[dict[str, Any], ...]
    data: dict[str, Any]
    folder: Path | None = None

    def __repr__(self) -> str:
        return (f"MultiCalibrationResult({len(self.channels)} pairs, latency "
                f"{list(self.latency_samples)} samples, gain "
                f"{[round(g, 4) for g in self.gain]} V/V)")

    @classmethod
    def load(cls, folder: str | Path) -> MultiCalibrationResult:
        """Read ``folder/calibration.json``."""
        folder = Path(folder)
        with _reading(folder, "calibrate --backend jack-multi"):
            d = _read_json(folder / "calibration.json")
            ch = tuple(dict(c) for c in d["channels"])
            return cls(tuple(int(c["latency_samples"]) for c in ch),
                       tuple(float(c["gain"]) for c in ch), ch, d, folder)


@dataclass(frozen=True)
class MultiPathResult:
    """A ``piezoavc identify path --backend jack-multi`` folder (``path.json``).

    Attributes
    ----------
    path
        The M x N :class:`~piezoavc.control.multichannel.MultiPath` (``run --path`` uses it).
    info
        How it was identified (channels, f0, harmonics, excitation ...).
    folder
        Where it was read from.
    """

    path: Any
    info: dict[str, Any]
    folder: Path | None = None

    def __repr__(self) -> str:
        m, n = self.path.shape
        return (f"MultiPathResult({m} x {n}, {self.path.h.shape[2]} taps at fs="
                f"{self.path.fs:g} Hz, quality {np.min(self.path.quality_db):.1f} to "
                f"{np.max(self.path.quality_db):.1f} dB)")

    @classmethod
    def load(cls, folder: str | Path) -> MultiPathResult:
        """Read ``folder/path.json``."""
        folder = Path(folder)
        with _reading(folder, "identify path --backend jack-multi"):
            d = _read_json(folder / "path.json")
            return cls(MultiPath.from_dict(d), dict(d["info"]), folder)


# -- the platform on N stacks (docs/platform.md) ------------------------------------------------
def _by_sensor(d: dict[Any, Any]) -> dict[int, Any]:
    """A per-sensor dict read from JSON (keys ``"0"`` ...), its harmonics keyed by int too."""
    return {int(j): by_harmonic(v) if isinstance(v, dict) else float(v) for j, v in d.items()}


def _platform_fields(d: dict[str, Any]) -> dict[str, Any]:
    return {"controller": str(d["controller"]), "level_db": _by_sensor(d["level_db"]),
            "level_off_db": _by_sensor(d["level_off_db"]),
            "attenuation_db": _by_sensor(d["attenuation_db"]),
            "total_attenuation_db": _by_sensor(d["total_attenuation_db"]),
            "diverged": bool(d["diverged"]), "cause": d.get("cause")}


@dataclass(frozen=True, repr=False)
class PlatformResult:
    """A platform run, ``simulate --plant platform`` (``result.json``, docs/platform.md).

    Levels are dB re 1 m/s^2 (peak), keyed ``[sensor][harmonic]`` (sensor from 0, harmonic
    from 1); ``attenuation_db[sensor]`` at f0 and ``total_attenuation_db[sensor]`` of the
    whole error are control-off minus control-on, dB.
    """

    controller: str
    level_db: dict[int, dict[int, float]]
    level_off_db: dict[int, dict[int, float]]
    attenuation_db: dict[int, float]
    total_attenuation_db: dict[int, float]
    diverged: bool
    cause: str | None
    scenario: dict[str, Any]
    folder: Path | None = None

    @classmethod
    def load(cls, folder: str | Path) -> PlatformResult:
        """Read ``result.json`` of a platform run folder."""
        folder = Path(folder)
        with _reading(folder, "platform"):
            d = _read_json(folder / "result.json")
            return cls(**_platform_fields(d), scenario=dict(d["scenario"]), folder=folder)

    def __repr__(self) -> str:
        a = list(self.attenuation_db.values())
        state = "diverged" if self.diverged else (
            f"f0 attenuation {min(a):.1f}-{max(a):.1f} dB")
        return f"PlatformResult({self.controller}, {len(a)} sensors, {state})"


@dataclass(frozen=True, repr=False)
class PlatformStudyResult:
    """A platform study, ``study platform NAME`` (``results.json``, docs/platform.md).

    ``points``: one entry per (study value ``x``, controller) with the fields of a
    :class:`PlatformResult` (levels keyed by int sensor and harmonic).
    """

    study: str
    x_name: str
    controllers: tuple[str, ...]
    points: tuple[dict[str, Any], ...]
    folder: Path | None = None

    @classmethod
    def load(cls, folder: str | Path) -> PlatformStudyResult:
        """Read ``results.json`` of a platform study folder."""
        folder = Path(folder)
        with _reading(folder, "study platform"):
            d = _read_json(folder / "results.json")
            pts = tuple({"x": p["x"], **_platform_fields(p)} for p in d["points"])
            return cls(study=str(d["study"]), x_name=str(d["x_name"]),
                       controllers=tuple(d["controllers"]), points=pts, folder=folder)

    def __repr__(self) -> str:
        return (f"PlatformStudyResult({self.study}, {len(self.points)} points over "
                f"{self.x_name}, controllers {', '.join(self.controllers)})")


def _sweep(folder: Path) -> Any:  # the edges' modules (pandas, matplotlib): when needed
    return SweepResult.load(folder)


def _actuator(folder: Path) -> Any:
    return ActuatorStudy.load(folder)


_LOADERS = {"simulate": SimulationResult.load, "table1": Table1Result.load,
            "experiment": ExperimentResult.load, "sweep": _sweep,
            "identify": IdentifyResult.load, "actuator": _actuator, "run": RunLog.load,
            "calibrate": CalibrationResult.load, "path": PathResult.load,
            "platform": PlatformResult.load, "platform-study": PlatformStudyResult.load,
            "calibrate-multi": MultiCalibrationResult.load, "multipath": MultiPathResult.load}
assert set(_LOADERS) == set(KINDS)
