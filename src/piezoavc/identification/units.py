"""Unit strings of lab files -> SI factors (the one place where non-SI units are converted).

A unit expression is an optional number followed by a unit: ``"ms"``, ``"kV"``, ``"µm"``,
``"V/mm"``, ``"uC/cm^2"``, ``"mm/s"``, ``"Volt"``, ``"10 µm/V"``.  :func:`parse_unit` returns
its SI factor and its dimension (exponents of s, V, m, C).  A column whose target unit is,
say, m may be given in ``"µm"`` (a length) or as a sensor calibration ``"10 µm/V"`` (a
length per volt): the column then holds the sensor's output voltage, itself in the unit the
file states (V by default, or mV, ...), and its SI value is ``x * f_column * f_calibration``.
"""

from __future__ import annotations

import re
from functools import lru_cache

from piezoavc.errors import ParameterError

__all__ = ["DIMENSIONS", "column_factor", "parse_unit"]

_Dim = tuple[int, int, int, int]
"""Exponents of (s, V, m, C)."""

_BASE: dict[str, tuple[float, _Dim]] = {
    "s": (1.0, (1, 0, 0, 0)),
    "V": (1.0, (0, 1, 0, 0)),
    "m": (1.0, (0, 0, 1, 0)),
    "C": (1.0, (0, 0, 0, 1)),
    "F": (1.0, (0, -1, 0, 1)),
    "Hz": (1.0, (-1, 0, 0, 0)),
}
_WORDS = {"sec": "s", "secs": "s", "second": "s", "seconds": "s", "volt": "V", "volts": "V",
          "meter": "m", "meters": "m", "metre": "m", "metres": "m", "coulomb": "C",
          "farad": "F", "hertz": "Hz"}
_PREFIX = {"T": 1e12, "G": 1e9, "M": 1e6, "k": 1e3, "": 1.0, "d": 1e-1, "c": 1e-2, "m": 1e-3,
           "u": 1e-6, "µ": 1e-6, "μ": 1e-6, "n": 1e-9, "p": 1e-12}
_SUPERSCRIPT = str.maketrans({"²": "^2", "³": "^3", "⁻": "^-", "¹": "1"})

DIMENSIONS: dict[str, _Dim] = {
    "s": (1, 0, 0, 0),
    "V": (0, 1, 0, 0),
    "V/m": (0, 1, -1, 0),
    "C/m^2": (0, 0, -2, 1),
    "m": (0, 0, 1, 0),
    "m/s": (-1, 0, 1, 0),
    "F": (0, -1, 0, 1),
    "m^2": (0, 0, 2, 0),
    "Hz": (-1, 0, 0, 0),
}
"""Dimension of every SI unit a measurement column or scalar has."""

_NUMBER = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)?\s*(.*?)\s*$")


def _token(tok: str, expr: str) -> tuple[float, _Dim]:
    m = re.fullmatch(r"([^\^\d-]+)(?:\^?(-?\d+))?", tok)
    if not m:
        raise ValueError(tok)
    name, power = m.group(1), int(m.group(2) or 1)
    name = _WORDS.get(name.lower(), name)
    if name in _BASE:
        f, d = _BASE[name]
    else:
        for p in sorted(_PREFIX, key=len, reverse=True):
            if p and name.startswith(p) and name[len(p):] in _BASE:
                f0, d = _BASE[name[len(p):]]
                f = _PREFIX[p] * f0
                break
        else:
            raise ValueError(tok)
    return f**power, tuple(power * x for x in d)  # type: ignore[return-value]


@lru_cache(maxsize=256)
def parse_unit(expr: str) -> tuple[float, _Dim]:
    """SI factor and dimension of a unit expression (``"mV"``, ``"10 µm/V"``, ``"V/mm"``).

    Raises
    ------
    ValueError
        The expression is not a unit this module knows (the message lists examples).
    """
    text = str(expr).translate(_SUPERSCRIPT).replace("·", "*").strip()
    m = _NUMBER.match(text)
    assert m is not None
    factor = float(m.group(1)) if m.group(1) else 1.0
    rest = m.group(2)
    if not rest:
        if m.group(1):
            return factor, (0, 0, 0, 0)
        raise ValueError(f"unit {expr!r} is empty")
    parts = rest.split("/")
    dim = [0, 0, 0, 0]
    try:
        for k, part in enumerate(parts):
            sign = 1 if k == 0 else -1
            for tok in filter(None, re.split(r"[*\s]+", part)):
                f, d = _token(tok, expr)
                factor *= f if sign > 0 else 1.0 / f
                for i in range(4):
                    dim[i] += sign * d[i]
    except ValueError:
        raise ValueError(f"unit {expr!r} is not recognised: allowed SI units with prefixes, "
                         "e.g. s, ms, us, V, mV, kV, V/m, kV/mm, m, mm, um, nm, m/s, mm/s, "
                         "C/m^2, uC/cm^2, F, uF, or a calibration such as '10 um/V'") from None
    return factor, tuple(dim)  # type: ignore[return-value]


def column_factor(name: str, target: str, unit: str | None, column_unit: str | None,
                  source: str) -> float:
    """SI factor of a column: values in the file times this give ``target`` units.

    Parameters
    ----------
    name
        Measurement column (for messages).
    target
        Its SI unit (a key of :data:`DIMENSIONS`).
    unit
        The unit the user (option or description file) gave, or None.
    column_unit
        The unit the file itself states for the column (header, units row, channel
        property), or None.
    source
        File name, for messages.

    Raises
    ------
    ParameterError
        Unknown unit, or a unit of the wrong dimension (naming the file, column and unit).
    """
    want = DIMENSIONS[target]

    def parse(u: str) -> tuple[float, _Dim]:
        try:
            return parse_unit(u)
        except ValueError as exc:
            raise ParameterError(f"{source}: column {name!r}: {exc}") from None

    if unit is None and column_unit is None:
        return 1.0
    if unit is None:
        f, d = parse(column_unit)  # type: ignore[arg-type]
        if d == want:
            return f
        raise ParameterError(
            f"{source}: column {name!r} is in {column_unit!r} (from the file): allowed a unit "
            f"of {target}; if it is a sensor's output, give its calibration, e.g. "
            f"--unit {name}='10 um/V'")
    f, d = parse(unit)
    if d == want:
        return f
    per_volt = tuple(w - v for w, v in zip(want, DIMENSIONS["V"], strict=True))
    if d == per_volt:  # a calibration: the column holds a voltage
        fc, dc = parse(column_unit) if column_unit is not None else (1.0, DIMENSIONS["V"])
        if dc != DIMENSIONS["V"]:
            raise ParameterError(f"{source}: column {name!r} has calibration {unit!r} (per volt) "
                                 f"but the file gives it in {column_unit!r}: allowed a column "
                                 "in volts for a per-volt calibration")
        return f * fc
    raise ParameterError(f"{source}: column {name!r} unit {unit!r} is invalid: allowed a unit "
                         f"of {target} (e.g. with a prefix) or a calibration in {target} per V")
