"""piezoavc: active vibration isolation with hysteretic piezoelectric stack actuators.

Layers, lowest first: :mod:`piezoavc.materials` -> :mod:`piezoavc.hysteresis`,
:mod:`piezoavc.actuator` (pure numerics) -> identification, control, simulation,
analysis -> plotting, cli, config (the edges).  A lower layer never imports a higher one.

Glossary (SI units everywhere)::

    E        electric field, V/m (axis 3 is the stack axis and poling direction)
    P        polarization, C/m^2; ``P_pres`` the Preisach output, ``P_tilde`` its
             irreversible part ``P_pres - beta * E`` (eq. 13)
    U        applied voltage, V; the paper's convention is ``E3 = -U / h``
    gamma    strain (Voigt, engineering shear), dimensionless
    sigma    stress, Pa
    delta    stack extension, m
    x, d, e, y, u   reference, disturbance, error, plant output, command
    w        adaptive weights; ``mu`` step size; ``fs`` sampling rate in Hz
    n_taps, n_harmonics, n_samples   counts

References: "docs" are the model pages in this repository's ``docs/`` folder (the
paper's equations reconstructed, with the source and confidence of every constant), cited as
"docs §N" (tags written "docs §N" use the same numbers); "paper" is Pasco & Berry, J. Sound
Vib. (2005), whose equation numbers are cited as "eq. N".
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("piezoavc")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
