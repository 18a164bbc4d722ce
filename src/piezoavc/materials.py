"""Piezoelectric material constants (Voigt notation, SI units).

The only material of the paper is PZT-5H (eqs. 17-19).  Derived matrices follow
docs §5: ``c = s^-1``, ``e = d c`` and the clamped permittivity
``eps_S = eps_T - d c d^T``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from piezoavc.errors import ParameterError

EPSILON_0 = 8.854e-12
"""Vacuum permittivity in F/m, the value the paper uses (docs §1)."""


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class PiezoMaterial:
    """Linear piezoelectric constants of a poled ceramic, Voigt notation, axis 3 = poling.

    Parameters
    ----------
    name
        Human-readable name.
    compliance_E
        Elastic compliance at constant field ``s^E``, shape (6, 6), in 1/Pa.
    strain_constants_d
        Piezoelectric strain constants ``d``, shape (3, 6), in C/N (= m/V).
    permittivity_T
        Free (constant-stress) permittivity ``eps^T``, shape (3, 3), in F/m.
    source
        Where the numbers come from.
    """

    name: str
    compliance_E: np.ndarray
    strain_constants_d: np.ndarray
    permittivity_T: np.ndarray
    source: str = ""

    def __post_init__(self) -> None:
        for attr, shape in (
            ("compliance_E", (6, 6)),
            ("strain_constants_d", (3, 6)),
            ("permittivity_T", (3, 3)),
        ):
            a = np.asarray(getattr(self, attr), dtype=float)
            if a.shape != shape:
                raise ParameterError(f"{attr} has shape {a.shape}: allowed {shape}")
            if not np.all(np.isfinite(a)):
                raise ParameterError(f"{attr} contains non-finite values: allowed finite numbers")
            object.__setattr__(self, attr, _frozen(a))
        if not np.allclose(self.compliance_E, self.compliance_E.T, rtol=1e-12, atol=0.0):
            raise ParameterError("compliance_E is not symmetric: allowed a symmetric 6x6 matrix")
        if np.any(np.linalg.eigvalsh(self.compliance_E) <= 0):
            raise ParameterError("compliance_E is not positive definite: allowed s^E > 0")

    @cached_property
    def stiffness_E(self) -> np.ndarray:
        """Elastic stiffness at constant field ``c^E = (s^E)^-1``, shape (6, 6), in Pa."""
        return _frozen(np.linalg.inv(self.compliance_E))

    @cached_property
    def stress_constants_e(self) -> np.ndarray:
        """Piezoelectric stress constants ``e = d c^E``, shape (3, 6), in C/m^2."""
        return _frozen(self.strain_constants_d @ self.stiffness_E)

    @cached_property
    def permittivity_S(self) -> np.ndarray:
        """Clamped (constant-strain) permittivity ``eps^S = eps^T - d c d^T``, (3, 3), F/m."""
        d = self.strain_constants_d
        return _frozen(self.permittivity_T - d @ self.stiffness_E @ d.T)

    # Convenience scalars used by the stack model (docs §4.2 notation).
    @property
    def c11(self) -> float:
        """``c^E_11`` in Pa."""
        return float(self.stiffness_E[0, 0])

    @property
    def c12(self) -> float:
        """``c^E_12`` in Pa."""
        return float(self.stiffness_E[0, 1])

    @property
    def c13(self) -> float:
        """``c^E_13`` in Pa."""
        return float(self.stiffness_E[0, 2])

    @property
    def c33(self) -> float:
        """``c^E_33`` in Pa."""
        return float(self.stiffness_E[2, 2])

    @property
    def e31(self) -> float:
        """``e_31`` in C/m^2."""
        return float(self.stress_constants_e[2, 0])

    @property
    def e33(self) -> float:
        """``e_33`` in C/m^2."""
        return float(self.stress_constants_e[2, 2])

    @property
    def d33(self) -> float:
        """``d_33`` in m/V."""
        return float(self.strain_constants_d[2, 2])

    @property
    def s33(self) -> float:
        """``s^E_33`` in 1/Pa."""
        return float(self.compliance_E[2, 2])

    @property
    def eps33_S(self) -> float:
        """Clamped ``eps^S_33`` in F/m (used in the e-form model, docs §5.3)."""
        return float(self.permittivity_S[2, 2])

    @property
    def eps33_T(self) -> float:
        """Free ``eps^T_33`` in F/m."""
        return float(self.permittivity_T[2, 2])


def _pzt5h() -> PiezoMaterial:
    s = np.zeros((6, 6))
    s11, s12, s13, s33, s44, s66 = 16.5, -4.78, -8.45, 20.7, 43.5, 42.6
    s[0, 0] = s[1, 1] = s11
    s[0, 1] = s[1, 0] = s12
    s[0, 2] = s[2, 0] = s[1, 2] = s[2, 1] = s13
    s[2, 2] = s33
    s[3, 3] = s[4, 4] = s44
    s[5, 5] = s66
    d = np.zeros((3, 6))
    d[2, 0] = d[2, 1] = -274.0
    d[2, 2] = 593.0
    d[0, 4] = d[1, 3] = 741.0
    eps = EPSILON_0 * np.diag([3130.0, 3130.0, 3400.0])
    return PiezoMaterial(
        name="PZT-5H",
        compliance_E=s * 1e-12,
        strain_constants_d=d * 1e-12,
        permittivity_T=eps,
        source="paper eqs. (17)-(19) [PAPER]; docs §5.1",
    )


PZT5H: PiezoMaterial = _pzt5h()
"""PZT-5H, the paper's stack material (eqs. 17-19)."""
