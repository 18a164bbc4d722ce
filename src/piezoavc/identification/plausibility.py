"""Plausibility checks on physical values that a fit cannot catch by its residual.

A wrong scalar scales a channel and still gives a converged, well-fitting loop (a
Sawyer-Tower capacitor given as 1 F instead of 10 µF multiplies the polarization by 10^5).
These checks compare what the data imply with the stack's nominal values and fail with a
message naming the scalar and the file.
"""

from __future__ import annotations

import numpy as np

from piezoavc.errors import ParameterError

__all__ = ["CAPACITANCE_FACTOR", "POLARIZATION_LIMIT", "check_polarization",
           "check_sawyer_tower"]

CAPACITANCE_FACTOR = 10.0
"""The stack capacitance implied by a Sawyer-Tower record must lie within this factor of
the nominal ``n eps33^T S / h`` (the free permittivity of PZT grades spans about 1000 to
5000 eps0; a factor 10 also leaves room for the hysteretic part of the charge)."""

POLARIZATION_LIMIT = 1.0
"""C/m^2.  A loop swinging beyond this is not a ferroelectric ceramic's: the spontaneous
polarization of PZT ceramics is of order 0.3-0.5 C/m^2, and the paper's loop peaks near
7e-3 C/m^2 (docs §8.4).  Twice the upper end leaves no doubt."""


def check_sawyer_tower(measurement, eps33_T: float, *, source: str | None = None) -> float:
    """Stack capacitance implied by the Sawyer-Tower channel vs the nominal one.

    ``C_meas = c0 * <dU0, dUs> / <dUs, dUs>`` (least-squares slope of the capacitor charge
    ``c0 U0`` over the stack voltage ``Us = U - U0``, means removed, docs §6) against
    ``C_nom = n eps33^T S / h``.

    Parameters
    ----------
    measurement
        A :class:`~piezoavc.identification.measurements.Measurement` built from a
        ``sawyer_tower_voltage`` column (others pass unchecked).
    eps33_T
        Free permittivity of the material, F/m.
    source
        File name for the message (default: the measurement's).

    Returns
    -------
    float
        ``C_meas / C_nom`` (1 for a record without Sawyer-Tower channel).

    Raises
    ------
    ParameterError
        The ratio is outside ``[1/CAPACITANCE_FACTOR, CAPACITANCE_FACTOR]``.
    """
    m = measurement
    c0 = m.metadata.get("series_capacitance")
    if c0 is None or m.voltage is None or m.polarization is None:
        return 1.0
    g = m.geometry
    src = source or m.metadata.get("source", "<measurement>")
    # U0 back from the converted columns: U - U0 = s h E (field across a layer)
    us = g.voltage(m.field)
    u0 = m.voltage - us
    dus, du0 = us - us.mean(), u0 - u0.mean()
    c_meas = float(c0) * float(du0 @ dus) / float(dus @ dus)
    c_nom = g.n_layers * eps33_T * g.electrode_area / g.layer_thickness
    ratio = c_meas / c_nom
    if not (1 / CAPACITANCE_FACTOR <= ratio <= CAPACITANCE_FACTOR):
        raise ParameterError(
            f"{src}: series_capacitance={c0:g} F is implausible: with it the stack capacitance "
            f"c0*U0/(U-U0) is {c_meas:.3g} F, {ratio:.3g} x the stack's nominal "
            f"n*eps33T*S/h = {c_nom:.3g} F: allowed within a factor {CAPACITANCE_FACTOR:g}; "
            "check the capacitor's value and unit (F, not uF) and electrode_area")
    return ratio


def check_polarization(polarization: np.ndarray, *, what: str, source: str) -> None:
    """Fail when a (measured or fitted) polarization swing exceeds :data:`POLARIZATION_LIMIT`.

    Parameters
    ----------
    polarization
        C/m^2.
    what
        What it is, for the message ("the measured polarization", "the fitted model").
    source
        File name.
    """
    p = np.asarray(polarization, float)
    amp = 0.5 * float(np.max(p) - np.min(p))
    if not np.isfinite(amp) or amp > POLARIZATION_LIMIT:
        raise ParameterError(
            f"{source}: {what} swings +-{amp:.3g} C/m^2: allowed <= {POLARIZATION_LIMIT:g} C/m^2 "
            "(a ferroelectric ceramic saturates near 0.3-0.5 C/m^2); check series_capacitance, "
            "electrode_area and the polarization column's unit")
