"""Stack actuator models: geometry, the nonlinear Pasco law (eqs. 8-10), its linear limit (eq. 11).

See :mod:`piezoavc.actuator.stack`.
"""

from piezoavc.actuator.stack import (
    PAPER_COEFFICIENTS,
    PAPER_GEOMETRY,
    PAPER_PREISACH,
    FerroCoefficients,
    HysteresisModel,
    StackActuator,
    StackConstants,
    StackGeometry,
    StackResult,
    eq10_constants,
    matched_kappa,
    paper_hysteresis,
    polarization_linear,
    polarization_nonlinear,
    strain_linear,
    strain_nonlinear,
)

__all__ = [
    "FerroCoefficients",
    "HysteresisModel",
    "PAPER_COEFFICIENTS",
    "PAPER_GEOMETRY",
    "PAPER_PREISACH",
    "StackActuator",
    "StackConstants",
    "StackGeometry",
    "StackResult",
    "eq10_constants",
    "matched_kappa",
    "paper_hysteresis",
    "polarization_linear",
    "polarization_nonlinear",
    "strain_linear",
    "strain_nonlinear",
]
