"""Tabular and labelled-array exports: pandas DataFrames and xarray Datasets with units.

Conventions (shared by every ``to_dataframe()`` / ``to_xarray()`` of the package):

* values in SI units, unchanged; the unit of every column or variable is recorded —
  ``DataFrame.attrs["units"]`` (column -> unit) and the ``units`` attribute of each xarray
  variable and coordinate (the CF convention, so NetCDF readers show it);
* provenance as attributes: ``piezoavc_version``, ``source`` (file or command), ``kind``,
  and the scalars that made the object (metadata, fixed settings);
* one row per sample (signals) or per parameter / run (tables), like python-control's
  ``TimeResponseData.to_pandas``.

xarray is an optional extra (``pip install "piezoavc[xarray]"``); pandas is a dependency.
NetCDF files are written with the scipy engine (NetCDF 3, no compiled library needed):
:func:`write_netcdf`.

Sweeps: :func:`sweep_to_dataframe` and :func:`sweep_to_xarray` take a run folder (or a
:class:`~piezoavc.sweeps.runner.SweepResult`); a full grid becomes an N-dimensional array
over the swept parameters.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from piezoavc.errors import ParameterError

__all__ = ["dataframe", "dataset", "netcdf_attrs", "read_netcdf", "sweep_to_dataframe",
           "sweep_to_xarray", "write_netcdf"]

log = logging.getLogger(__name__)


def _version() -> str:
    from piezoavc import __version__

    return __version__


def netcdf_attrs(attrs: Mapping[str, Any]) -> dict[str, Any]:
    """Attributes NetCDF 3 can hold: str, finite or not float/int, 1-D numeric arrays.

    Booleans become 0/1, None and nested mappings become strings (``repr``) so nothing is lost
    silently; keys keep their names.
    """
    out: dict[str, Any] = {}
    for k, v in attrs.items():
        if isinstance(v, bool | np.bool_):
            out[k] = int(v)
        elif isinstance(v, int | float | np.integer | np.floating | str):
            out[k] = v
        elif isinstance(v, list | tuple | np.ndarray) and len(v) and all(
                isinstance(x, int | float | np.integer | np.floating)
                and not isinstance(x, bool) for x in v):
            out[k] = np.asarray(v, dtype=float)
        else:
            out[k] = repr(v) if not isinstance(v, str) else v
    return out


def dataframe(columns: Mapping[str, Any], units: Mapping[str, str], *,
              index: str | None = None, attrs: Mapping[str, Any] | None = None) -> Any:
    """A pandas DataFrame of equal-length ``columns`` with units and provenance in ``attrs``.

    Parameters
    ----------
    columns
        Name -> 1-D array (or list).
    units
        Name -> unit string (SI), for the columns that have one.
    index
        Column to use as the index (e.g. ``"time"``), or None.
    attrs
        Provenance stored in ``DataFrame.attrs`` (with ``units`` and ``piezoavc_version``).
    """
    import pandas as pd

    df = pd.DataFrame({k: np.asarray(v) for k, v in columns.items()})
    if index is not None:
        df = df.set_index(index)
    df.attrs = {"units": {k: units[k] for k in columns if k in units},
                "piezoavc_version": _version(), **dict(attrs or {})}
    return df


def dataset(data_vars: Mapping[str, tuple[tuple[str, ...], Any]],
            coords: Mapping[str, tuple[tuple[str, ...], Any]], units: Mapping[str, str], *,
            attrs: Mapping[str, Any] | None = None, long_names: Mapping[str, str] | None = None
            ) -> Any:
    """An xarray Dataset with a ``units`` attribute on every variable and coordinate."""
    try:
        import xarray as xr
    except ImportError:  # pragma: no cover - depends on the installation
        raise ImportError("to_xarray() needs xarray: pip install 'piezoavc[xarray]'") from None

    long_names = dict(long_names or {})

    def var(name: str, dims: tuple[str, ...], values: Any) -> Any:
        a = {"units": units[name]} if name in units else {}
        if name in long_names:
            a["long_name"] = long_names[name]
        return xr.Variable(dims, np.asarray(values), attrs=a)

    ds = xr.Dataset({k: var(k, d, v) for k, (d, v) in data_vars.items()},
                    coords={k: var(k, d, v) for k, (d, v) in coords.items()})
    ds.attrs = netcdf_attrs({"piezoavc_version": _version(), **dict(attrs or {})})
    return ds


def write_netcdf(ds: Any, path: str | os.PathLike[str]) -> Path:
    """Write an xarray Dataset to NetCDF 3 (scipy engine), atomically; returns the path.

    Attributes are made NetCDF-3-safe (:func:`netcdf_attrs`); booleans are written as int8 and
    64-bit integers as int32 (or float64 when they do not fit, exact below 2**53).
    """
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    ds = ds.copy()
    ds.attrs = netcdf_attrs(ds.attrs)
    for name in [*ds.data_vars, *ds.coords]:
        v = ds[name]
        attrs = netcdf_attrs(v.attrs)
        if v.dtype == bool:
            ds[name] = v.astype("int8")
        elif v.dtype.kind in "iu" and v.dtype.itemsize > 4:
            # NetCDF 3 has no 64-bit integers: int32 when the values fit, else float64 (exact
            # below 2**53, e.g. 32-bit seeds); the original type is kept as an attribute
            vals = v.values
            fits = vals.size == 0 or (vals.min() >= -2**31 and vals.max() < 2**31)
            ds[name] = v.astype("int32" if fits else "float64")
            attrs["original_dtype"] = str(v.dtype)
        ds[name].attrs = attrs
    ds.to_netcdf(tmp, engine="scipy", format="NETCDF3_64BIT")
    os.replace(tmp, path)
    log.info("wrote %s", path)
    return path


def read_netcdf(path: str | os.PathLike[str]) -> Any:
    """Read a NetCDF 3 file written by :func:`write_netcdf` (loaded into memory, closed)."""
    import xarray as xr

    with xr.open_dataset(path, engine="scipy") as ds:
        return ds.load()


# -- sweeps -------------------------------------------------------------------------------------
_SWEEP_UNITS = {"convergence_time_s": "s", "wall_s": "s", "periodic_residual": "1",
                "run.mu": "1", "run.seconds": "s", "run.f0": "Hz", "run.x0": "m",
                "run.f_ref_offset": "1"}


def _sweep_folder(sweep: Any) -> Path:
    folder = Path(getattr(sweep, "out", sweep))
    if not (folder / "sweep.json").is_file():
        raise ParameterError(f"sweep={str(folder)!r} is invalid: allowed a sweep run folder "
                             "(with sweep.json) or a SweepResult")
    return folder


def _sweep_units(columns: list[str]) -> dict[str, str]:
    u = {c: "dB" for c in columns if c.endswith("_db")}
    u.update({c: v for c, v in _SWEEP_UNITS.items() if c in columns})
    return u


def sweep_to_dataframe(sweep: Any) -> Any:
    """The results table of a sweep (one row per run) with units and the spec in ``attrs``."""
    import json

    import pandas as pd

    folder = _sweep_folder(sweep)
    df = pd.read_parquet(folder / "results.parquet") if (folder / "results.parquet").is_file() \
        else pd.read_csv(folder / "results.csv")
    man = json.loads((folder / "sweep.json").read_text("utf-8"))
    df.attrs = {"units": _sweep_units(list(df.columns)), "piezoavc_version": man.get("version"),
                "kind": "sweep", "name": man.get("name"), "spec_hash": man.get("spec_hash"),
                "swept": list(man.get("swept", [])), "source": str(folder)}
    return df


def sweep_to_xarray(sweep: Any) -> Any:
    """A sweep as an xarray Dataset over its swept parameters (a full grid) or over ``run``.

    Every numeric result column becomes a variable with its unit; ``status`` and ``error``
    are kept as string variables; the spec hash, name and version are attributes.
    """
    df = sweep_to_dataframe(sweep)
    swept = [s for s in df.attrs["swept"] if s in df.columns]
    units = df.attrs["units"]
    values = [c for c in df.columns if c not in swept and c not in ("index",)]
    levels = [sorted(set(df[s])) for s in swept]
    full = bool(swept) and math.prod(len(v) for v in levels) == len(df) and \
        not df.duplicated(subset=swept).any()
    attrs = {k: v for k, v in df.attrs.items() if k != "units"}
    attrs["swept"] = ", ".join(swept)
    if full:
        idx = df.set_index(swept).sort_index()
        shape = tuple(len(v) for v in levels)
        data = {}
        for c in values:
            col = idx[c]
            arr = col.to_numpy().reshape(shape)
            if col.dtype == object:
                arr = arr.astype(str)
            data[c] = (tuple(swept), arr)
        coords = {s: ((s,), np.asarray(v)) for s, v in zip(swept, levels, strict=True)}
    else:
        data = {c: (("run",), df[c].to_numpy().astype(str) if df[c].dtype == object
                    else df[c].to_numpy()) for c in values}
        coords = {"run": (("run",), np.arange(len(df)))}
        for s in swept:
            data[s] = (("run",), df[s].to_numpy().astype(str) if df[s].dtype == object
                       else df[s].to_numpy())
    return dataset(data, coords, units, attrs=attrs)
