"""Datasheet units of the bench's sensor and amplifier (``[hardware]``), read with pint.

A sensor's sensitivity is given as its datasheet writes it: volts per measured quantity
(``"100 mV/g"``, ``"10 mV/um"``, ``"1 V/(m/s)"``) or the quantity per volt (``"10 um/V"``);
``g`` is standard gravity (9.80665 m/s^2), never the gram.  Gains are dimensionless
(``"100 V/V"``, ``"20"``).  :func:`sensitivity` returns the SI quantity per volt at the card
and its unit (``m/s^2``, ``m/s`` or ``m``), so logs, figures and reports can state the error at
the sensor and the command at the stack (``amplifier_gain`` V per card V).
"""

from __future__ import annotations

import re
from functools import lru_cache

__all__ = ["SI_UNITS", "charge_sensitivity", "displacement_sensitivity", "gain", "sensitivity"]

SI_UNITS = {"[length] / [time] ** 2": "m/s^2", "[length] / [time]": "m/s", "[length]": "m"}
"""The measured quantities a sensor may report, by pint dimensionality, and their SI unit."""


@lru_cache(maxsize=1)
def _registry():
    import pint

    return pint.UnitRegistry()


def _parse(text: str):
    import pint

    t = re.sub(r"(?<![A-Za-z_])g(?![A-Za-z_0-9])", "g_n", str(text).strip())  # g = gravity
    try:
        return _registry().Quantity(t)
    except (pint.errors.PintError, ValueError, TypeError, AttributeError, SyntaxError) as exc:
        raise ValueError(f"not a quantity ({type(exc).__name__})") from None


def sensitivity(text: str) -> tuple[float, str]:
    """``(SI units per card volt, SI unit)`` of a sensor sensitivity (module docstring).

    Raises ValueError naming the dimension found when it is neither ``V per quantity`` nor
    ``quantity per V`` for an acceleration, a velocity or a displacement.
    """
    q = _parse(text)
    for unit in SI_UNITS.values():
        target = unit.replace("^", "**") + " / V"
        for per_volt in (1 / q, q):  # V per quantity, or quantity per V
            try:
                return float(per_volt.to(target).magnitude), unit
            except Exception:  # noqa: BLE001 - pint's DimensionalityError: try the next
                continue
    raise ValueError(f"{text!r} is neither volts per m/s^2, m/s or m nor its inverse")


def gain(text: str | float) -> float:
    """A dimensionless gain (``"100 V/V"``, ``"20"``, a number)."""
    if isinstance(text, int | float) and not isinstance(text, bool):
        return float(text)
    q = _parse(text)
    try:
        return float(q.to("dimensionless").magnitude)
    except Exception:  # noqa: BLE001 - pint's DimensionalityError
        raise ValueError(f"{text!r} is not dimensionless (V/V)") from None


def _per_volt(text: str, unit: str, what: str) -> float:
    """SI ``unit`` per card volt of a sensitivity written either way round (V per quantity or
    quantity per V)."""
    q = _parse(text)
    for per_volt in (1 / q, q):
        try:
            return float(per_volt.to(f"{unit} / V").magnitude)
        except Exception:  # noqa: BLE001 - pint's DimensionalityError: try the other way
            continue
    raise ValueError(f"{text!r} is neither volts per {what} nor {what} per volt")


def displacement_sensitivity(text: str) -> float:
    """Metres per card volt of a displacement sensor (``"10 mV/um"``, ``"100 nm/V"``)."""
    return _per_volt(text, "m", "metre")


def charge_sensitivity(text: str) -> float:
    """Coulombs per card volt of a charge input (``"1 V/uC"``; a Sawyer-Tower capacitor
    ``"10 uC/V"``, or its capacitance ``"10 uF"``: C per V)."""
    return _per_volt(text, "C", "coulomb")
