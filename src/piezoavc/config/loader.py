"""Load configurations: built-in presets (package data) deep-merged with a user TOML file.

Every failure is a :class:`~piezoavc.errors.ConfigError` (a ``ValueError``) with a one-line
message: a missing file, a TOML syntax error (with its line), an unknown preset (listing the
known ones) or an invalid value (naming the dotted field, its value and the allowed range).
"""

from __future__ import annotations

import functools
import os
import tomllib
from collections.abc import Mapping
from importlib import resources
from typing import Any

from piezoavc.config.schema import (
    OPERATING_POINT_IN_PLATFORM,
    OPERATING_POINT_IN_RIG,
    PLATFORM_OPERATING_POINT_HINT,
    RIG_OPERATING_POINT_HINT,
    SECTIONS,
    PiezoavcConfig,
    validate_config,
)
from piezoavc.errors import ConfigError
from piezoavc.simulation.rig import RigParams

__all__ = ["available_presets", "build_rig", "load_config", "load_rig", "platform_preset",
           "platform_table", "platform_values", "preset_text", "read_toml", "rig_preset",
           "rig_table"]

_PRESET_PACKAGE = "piezoavc.config"
_PRESET_DIR = "presets"
_PRESET_LABELS = {"presets": "preset", "rigs": "rig preset",
                  "platforms": "platform preset"}  # folder -> name in messages


def available_presets(folder: str = _PRESET_DIR) -> tuple[str, ...]:
    """Names of the built-in presets (``<folder>/<name>.toml`` shipped with the package).

    ``folder`` is ``"presets"`` (model configurations), ``"rigs"`` (virtual rigs,
    :func:`load_rig`) or ``"platforms"`` (multichannel platforms, :func:`platform_values`).
    """
    here = resources.files(_PRESET_PACKAGE).joinpath(folder)
    return tuple(
        sorted(p.name[: -len(".toml")] for p in here.iterdir() if p.name.endswith(".toml"))
    )


def preset_text(name: str, folder: str = _PRESET_DIR) -> str:
    """The TOML text of the built-in preset ``name`` (in ``folder``, see :func:`available_presets`).

    Raises
    ------
    ConfigError
        If there is no such preset; the message lists the known ones.
    """
    known = available_presets(folder)
    if name not in known:
        raise ConfigError(
            f"{_PRESET_LABELS.get(folder, 'preset')}={name!r} is invalid: allowed one of "
            + ", ".join(repr(k) for k in known)
        )
    return resources.files(_PRESET_PACKAGE).joinpath(folder, f"{name}.toml").read_text("utf-8")


def _parse(text: str, where: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        # tomllib's message ends with "(at line L, column C)".
        raise ConfigError(f"{where}: invalid TOML: {exc}".replace("\n", " ")) from None


def read_toml(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Parse a TOML file into a dict, with :class:`ConfigError` for I/O and syntax errors."""
    where = os.fspath(path)
    try:
        with open(path, "rb") as fh:
            raw = fh.read()
    except FileNotFoundError:
        raise ConfigError(f"config file {where!r} not found") from None
    except IsADirectoryError:
        raise ConfigError(f"config file {where!r} is a directory: allowed a TOML file") from None
    except OSError as exc:
        raise ConfigError(f"config file {where!r} cannot be read: {exc.strerror}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"{where}: not UTF-8 text (byte {exc.start}): allowed a TOML file"
        ) from None
    return _parse(text, where)


def _deep_merge(base: Mapping[str, Any], top: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` updated by ``top``, recursing into tables present in both."""
    out = dict(base)
    for key, value in top.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = _deep_merge(out[key], value)
        else:
            out[key] = value
    return out


def _user_sources(user: Mapping[str, Any], source: str) -> dict[str, Any]:
    """``USER`` provenance for every known value the user file sets without its own source."""
    given = user.get("sources")
    given = given if isinstance(given, Mapping) else {}
    out: dict[str, Any] = {}
    for section, cls in SECTIONS.items():
        table = user.get(section)
        if not isinstance(table, Mapping):
            continue
        for name in table:
            key = f"{section}.{name}"
            if name in cls.model_fields and key not in given:
                out[key] = {"source": source, "tag": "USER"}
    return out


def load_config(
    path: str | os.PathLike[str] | None = None, *, preset: str | None = "paper"
) -> PiezoavcConfig:
    """Load a configuration: the ``preset``, overridden field by field by the file at ``path``.

    Parameters
    ----------
    path
        A user TOML file with any subset of ``[material]``, ``[stack]``, ``[preisach]``,
        ``[coefficients]`` (SI units) and optionally ``[sources]``.  ``None``: the preset alone.
    preset
        Name of a built-in preset (see :func:`available_presets`), or ``None`` for no preset,
        in which case the file must give every field without a schema default.

    Returns
    -------
    PiezoavcConfig
        The validated, frozen configuration.  Values taken from the file get the source
        ``"user file <path>"`` with tag ``USER`` unless the file's ``[sources]`` table says
        otherwise.

    Raises
    ------
    ConfigError
        Missing file, TOML syntax error (with line), unknown preset, or an invalid field
        (one line naming the dotted field, its value and the allowed range).

    Examples
    --------
    >>> cfg = load_config()  # the paper's values (docs §§5-8)
    >>> cfg.stack.n_layers, cfg.preisach.kappa
    (50, 'match')
    """
    if path is None and preset is None:
        raise ConfigError("path=None and preset=None is invalid: allowed a file, a preset or both")
    if path is None:  # a copy: the tables (control, rig, platform, sources) are dicts
        return _preset_config(preset).model_copy(deep=True)
    data: dict[str, Any] = {}
    where = None
    if preset is not None:
        data = _parse(preset_text(preset), f"preset {preset!r}")
        where = f"preset {preset!r}"
    if path is not None:
        where = os.fspath(path)
        user = read_toml(path)
        provenance = _user_sources(user, f"user file {where}")
        data = _deep_merge(data, user)
        sources = data.get("sources", {})
        if provenance and isinstance(sources, Mapping):
            data["sources"] = {**sources, **provenance}
    return validate_config(data, where=where)


@functools.lru_cache(maxsize=16)
def _preset_config(preset: str) -> PiezoavcConfig:
    """A built-in preset alone, parsed and validated once per process.

    ``reproduce table1`` asked for the paper preset 8 times, 8 ms of TOML each; the caller
    gets a deep copy (1 ms).
    """
    return validate_config(_parse(preset_text(preset), f"preset {preset!r}"),
                           where=f"preset {preset!r}")


def rig_preset(name: str = "paper") -> dict[str, Any]:
    """The built-in rig preset ``name`` as parsed TOML (``{"rig": ..., "sources": ...}``)."""
    import tomllib

    return tomllib.loads(preset_text(name, folder="rigs"))


def rig_table(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The ``[rig]`` table of the TOML file ``path`` (a rig file or a whole configuration).

    Raises
    ------
    ConfigError
        Unreadable or invalid TOML, or a file without a ``[rig]`` table or with unknown
        sections.
    """
    user = read_toml(path)
    extra = sorted(set(user) - {"rig", "sources", "control", *SECTIONS})
    if "rig" not in user or extra:
        raise ConfigError(f"{os.fspath(path)}: expected a [rig] table (in a rig file or a "
                          f"whole configuration); found {sorted(user)}")
    for key in OPERATING_POINT_IN_RIG:
        if key in user["rig"]:
            raise ConfigError(f"{os.fspath(path)}: rig.{key}={user['rig'][key]!r} is invalid: "
                              "allowed " + RIG_OPERATING_POINT_HINT.format(key=key))
    return dict(user["rig"])


def load_rig(path: str | os.PathLike[str] | None = None, *, preset: str = "paper",
             overrides: Mapping[str, Any] | None = None):  # -> RigParams
    """The rig preset with the ``[rig]`` table of the file ``path`` and ``overrides`` on top.

    ``path`` is a rig file or a whole configuration file (its ``[rig]`` table is used, its
    other sections are ignored here); the preset is ``config/rigs/<preset>.toml``.

    Raises
    ------
    ConfigError
        Unreadable or invalid TOML, a file without a ``[rig]`` table or with unknown keys
        (the message names the key and lists the allowed ones).
    ParameterError
        A value out of range (named, with the allowed range).
    """
    values = {} if path is None else rig_table(path)
    values.update(overrides or {})
    return RigParams.from_mapping(values, base=rig_preset(preset)["rig"])


def build_rig(*, config: Any = None, rig_file: str | os.PathLike[str] | None = None,
              preset: str = "paper"):  # -> RigParams
    """The virtual rig's device, each layer over the one before.

    The preset, then ``[rig]`` of ``config`` (a loaded
    :class:`~piezoavc.config.PiezoavcConfig`), then the ``[rig]`` table of ``rig_file``.
    The device is bound to an operating point (``[scenario]`` f0 and fs) by
    :func:`piezoavc.runs.build_run` only; until then it carries the
    :class:`~piezoavc.simulation.rig.RigParams` defaults.  Raises as :func:`load_rig`.
    """
    values: dict[str, Any] = dict(config.rig) if config is not None else {}
    if rig_file is not None:
        values.update(rig_table(rig_file))
    return load_rig(preset=preset, overrides=values)


def platform_preset(name: str = "default") -> dict[str, Any]:
    """The built-in platform preset ``name`` (``{"platform": ..., "sources": ...}``)."""
    return tomllib.loads(preset_text(name, folder="platforms"))


def platform_table(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The ``[platform]`` table of the TOML file ``path`` (a platform file or a configuration).

    Raises
    ------
    ConfigError
        Unreadable or invalid TOML, a file without a ``[platform]`` table or with unknown
        sections, or an operating point (f0, fs, n_harmonics) in the table.
    """
    user = read_toml(path)
    extra = sorted(set(user) - {"platform", "rig", "sources", "control", *SECTIONS})
    if "platform" not in user or extra:
        raise ConfigError(f"{os.fspath(path)}: expected a [platform] table (in a platform "
                          f"file or a whole configuration); found {sorted(user)}")
    for key in OPERATING_POINT_IN_PLATFORM:
        if key in user["platform"]:
            raise ConfigError(f"{os.fspath(path)}: platform.{key}="
                              f"{user['platform'][key]!r} is invalid: allowed "
                              + PLATFORM_OPERATING_POINT_HINT.format(key=key))
    return dict(user["platform"])


def platform_values(*, config: Any = None, platform_file: str | os.PathLike[str] | None = None,
                    preset: str = "default") -> tuple[dict[str, Any], dict[str, dict[str, str]]]:
    """The platform's ``[platform]`` values and their sources, each layer over the one before.

    The preset (``config/platforms/<preset>.toml``), then ``[platform]`` of ``config`` (a
    loaded :class:`~piezoavc.config.PiezoavcConfig`), then the ``[platform]`` table of
    ``platform_file``.  Returns ``(values, sources)`` with ``sources["platform.KEY"] =
    {"tag": ..., "source": ...}``; the values are
    :class:`~piezoavc.actuator.platform.PlatformParams` fields (built by
    :func:`piezoavc.runs.build_run`, bound there to the scenario's f0 and fs).
    """
    base = platform_preset(preset)
    values = dict(base["platform"])
    sources = {k: dict(v) for k, v in base.get("sources", {}).items()}
    layers = []
    if config is not None and config.platform:
        layers.append((dict(config.platform), "the configuration's [platform]"))
    if platform_file is not None:
        layers.append((platform_table(platform_file), f"user file {os.fspath(platform_file)}"))
    for table, where in layers:
        for k, v in table.items():
            values[k] = v
            sources[f"platform.{k}"] = {"tag": "USER", "source": where}
    return values, sources
