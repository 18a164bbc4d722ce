"""Typed configuration schema: frozen pydantic models of the TOML sections (SI units).

A configuration has five value sections, ``[material]``, ``[stack]``, ``[preisach]``,
``[coefficients]`` and ``[scenario]`` (the operating point), the controller options
``[control.A1]``, ``[control.A2]``, ... (checked against each controller's factory), the
rig's ``[rig]`` table (over the rig preset), the platform's ``[platform]`` table (over the
platform preset ``config/platforms/default.toml``, docs/platform.md), and one metadata table ``[sources]`` recording,
for every value, where it
comes from and the spec's confidence tag (``PAPER``, ``RECON``, ``DECODED``, ``DERIVED``,
``ASSUMED``; ``USER`` for a value set by the user).  Unknown fields are rejected.

Validation errors raised by pydantic are turned into one-line
:class:`~piezoavc.errors.ConfigError` messages by :func:`validate_config`, which names the
dotted field, its value and the allowed range, e.g.
``preisach.n=1 is invalid: allowed an integer >= 2``.

The builders (:meth:`MaterialSection.build`, :meth:`PiezoavcConfig.build_actuator`, ...)
return the numerical layers' objects (:mod:`piezoavc.materials`, :mod:`piezoavc.actuator`,
:mod:`piezoavc.hysteresis`, :mod:`piezoavc.simulation.scenario`).  :meth:`PiezoavcConfig.to_toml`
writes TOML with no extra dependency (:func:`dump_config`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from piezoavc._limits import MAX_FS as _MAX_FS
from piezoavc.actuator.stack import FerroCoefficients, StackActuator, StackGeometry
from piezoavc.control.base import validate_options
from piezoavc.errors import ConfigError, ParameterError
from piezoavc.hysteresis import PreisachModel
from piezoavc.materials import PiezoMaterial
from piezoavc.paper import PAPER_F0, PAPER_FS, PAPER_X0
from piezoavc.realtime import units as U
from piezoavc.realtime.limits import Limits
from piezoavc.simulation.scenario import Scenario

__all__ = [
    "SECTIONS",
    "SOURCE_TAGS",
    "SPEC_TAGS",
    "CoefficientsSection",
    "FieldSource",
    "HardwareSection",
    "MaterialSection",
    "PiezoavcConfig",
    "PreisachSection",
    "ScenarioSection",
    "StackSection",
    "field_paths",
    "validate_config",
]

SPEC_TAGS: tuple[str, ...] = ("PAPER", "RECON", "DECODED", "DERIVED", "ASSUMED")
"""Confidence tags of the spec (``docs/``, header)."""

SOURCE_TAGS: tuple[str, ...] = (*SPEC_TAGS, "USER")
"""Allowed tags of a :class:`FieldSource`; ``USER`` marks a value set by the user."""

Tag = Literal["PAPER", "RECON", "DECODED", "DERIVED", "ASSUMED", "USER"]


class _FieldError(ValueError):
    """Raised inside validators to blame one field (relative to the model being validated)."""

    def __init__(self, field: str, value: Any, allowed: str) -> None:
        super().__init__(f"{field}={_fmt(value)} is invalid: allowed {allowed}")
        self.field = field
        self.value = value
        self.allowed = allowed


def _fmt(value: Any) -> str:
    """A value as the user would write it in TOML (shortest round-tripping float)."""
    if isinstance(value, float):
        return format_float(value)
    return repr(value)


def format_float(v: float) -> str:
    """Shortest round-tripping TOML float; scientific outside ``[1e-3, 1e5)`` (``1.65e-11``)."""
    if not math.isfinite(v):
        return repr(v)
    if v == 0.0 or 1e-3 <= abs(v) < 1e5:
        return repr(v)
    for digits in range(17):
        text = f"{v:.{digits}e}"
        if float(text) == v:
            break
    mantissa, exponent = text.split("e")
    return f"{mantissa}e{int(exponent)}"


def _field(
    default: Any = ...,
    *,
    unit: str,
    allowed: str,
    description: str,
    default_source: tuple[str, str] | None = None,
    **constraints: Any,
) -> Any:
    """A pydantic ``Field`` carrying the unit, the allowed range and the default's source."""
    extra: dict[str, Any] = {"unit": unit, "allowed": allowed}
    if default_source is not None:
        extra["default_source"] = {"source": default_source[0], "tag": default_source[1]}
    return Field(
        default, description=f"{description} Unit: {unit}.", json_schema_extra=extra, **constraints
    )


_FINITE = "a finite number"
_POSITIVE = "a finite number > 0"


class _Section(BaseModel):
    """Common settings: frozen, unknown fields rejected, no implicit str/float -> int, finite."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)

    @classmethod
    def allowed(cls, name: str) -> str:
        """Human-readable allowed range of field ``name``."""
        extra = cls.model_fields[name].json_schema_extra
        assert isinstance(extra, dict)
        return str(extra["allowed"])

    @classmethod
    def unit(cls, name: str) -> str:
        """SI unit of field ``name`` (``"-"`` for dimensionless)."""
        extra = cls.model_fields[name].json_schema_extra
        assert isinstance(extra, dict)
        return str(extra["unit"])


# ---------------------------------------------------------------------------------------------
# [material]
# ---------------------------------------------------------------------------------------------
class MaterialSection(_Section):
    """Linear constants of a transversely isotropic (6mm) poled ceramic, axis 3 = poling.

    Voigt notation, engineering shear strains; the symmetric partners are implied:
    ``s22 = s11``, ``s23 = s13``, ``s55 = s44``, ``d32 = d31``, ``d24 = d15``,
    ``eps22 = eps11`` (paper eqs. 17-19, docs §5.1).  ``cfg.material()`` (or :meth:`build`)
    returns the :class:`~piezoavc.materials.PiezoMaterial`.
    """

    name: str = _field(
        unit="-", allowed="a non-empty string", description="Material name.", min_length=1
    )
    s11_E: float = _field(
        unit="1/Pa", allowed=_POSITIVE, gt=0,
        description="Elastic compliance at constant field s^E_11 = s^E_22.",
    )
    s12_E: float = _field(
        unit="1/Pa", allowed=_FINITE, description="Elastic compliance s^E_12."
    )
    s13_E: float = _field(
        unit="1/Pa", allowed=_FINITE, description="Elastic compliance s^E_13 = s^E_23."
    )
    s33_E: float = _field(
        unit="1/Pa", allowed=_POSITIVE, gt=0, description="Elastic compliance s^E_33."
    )
    s44_E: float = _field(
        unit="1/Pa", allowed=_POSITIVE, gt=0, description="Shear compliance s^E_44 = s^E_55."
    )
    s66_E: float = _field(
        unit="1/Pa", allowed=_POSITIVE, gt=0, description="Shear compliance s^E_66."
    )
    d31: float = _field(
        unit="m/V", allowed=_FINITE, description="Piezoelectric strain constant d_31 = d_32."
    )
    d33: float = _field(
        unit="m/V", allowed=_FINITE, description="Piezoelectric strain constant d_33."
    )
    d15: float = _field(
        unit="m/V", allowed=_FINITE, description="Piezoelectric strain constant d_15 = d_24."
    )
    eps11_T: float = _field(
        unit="F/m", allowed=_POSITIVE, gt=0,
        description="Free (constant-stress) permittivity eps^T_11 = eps^T_22.",
    )
    eps33_T: float = _field(
        unit="F/m", allowed=_POSITIVE, gt=0,
        description="Free (constant-stress) permittivity eps^T_33.",
    )

    @model_validator(mode="after")
    def _positive_definite(self) -> MaterialSection:
        # s^E is block-diagonal; its 3x3 normal block has eigenvalues s11 - s12 and those of
        # [[s11 + s12, sqrt(2) s13], [sqrt(2) s13, s33]].
        s11, s12, s13, s33 = self.s11_E, self.s12_E, self.s13_E, self.s33_E
        if not abs(s12) < s11:
            raise _FieldError("s12_E", s12, f"|s12_E| < s11_E={s11:.6g} (s^E positive definite)")
        bound = math.sqrt((s11 + s12) * s33 / 2.0)
        if not abs(s13) < bound:
            raise _FieldError(
                "s13_E", s13,
                f"|s13_E| < sqrt((s11_E+s12_E)*s33_E/2)={bound:.6g} (s^E positive definite)",
            )
        return self

    def build(self) -> PiezoMaterial:
        """The :class:`~piezoavc.materials.PiezoMaterial` of this section (6x6, 3x6, 3x3)."""
        import numpy as np

        s = np.zeros((6, 6))
        s[0, 0] = s[1, 1] = self.s11_E
        s[0, 1] = s[1, 0] = self.s12_E
        s[0, 2] = s[2, 0] = s[1, 2] = s[2, 1] = self.s13_E
        s[2, 2] = self.s33_E
        s[3, 3] = s[4, 4] = self.s44_E
        s[5, 5] = self.s66_E
        d = np.zeros((3, 6))
        d[2, 0] = d[2, 1] = self.d31
        d[2, 2] = self.d33
        d[0, 4] = d[1, 3] = self.d15
        eps = np.diag([self.eps11_T, self.eps11_T, self.eps33_T])
        return PiezoMaterial(
            name=self.name,
            compliance_E=s,
            strain_constants_d=d,
            permittivity_T=eps,
            source="piezoavc configuration [material]",
        )

    __call__ = build


# ---------------------------------------------------------------------------------------------
# [stack]
# ---------------------------------------------------------------------------------------------
class StackSection(_Section):
    """Geometry and field convention of the multilayer stack (docs §0, §4.1, §6).

    ``E3 = field_sign * U / h``; the paper's convention is ``field_sign = -1``.
    """

    n_layers: int = _field(
        unit="-", allowed="an integer >= 1", ge=1, description="Number of layers n."
    )
    layer_thickness: float = _field(
        0.4e-3,
        unit="m", allowed=_POSITIVE, gt=0,
        description=(
            "Layer thickness h.  The paper prints 0.2 mm; 0.4 mm is the spec's choice "
            "(±2.5e5 V/m at ±100 V, 50 x 0.4 mm = 2 cm, docs §6)."
        ),
        default_source=(
            "docs §6/§12.3: paper prints 0.2 mm; 0.4 mm fits E=±2.5e5 V/m at ±100 V "
            "and the 2 cm height", "ASSUMED",
        ),
    )
    electrode_area: float = _field(
        1e-4,
        unit="m^2", allowed=_POSITIVE, gt=0,
        description=(
            "Electrode area S.  FLAG: 1 cm^2 is inconsistent with the stated 150 N useful force "
            "(implies ~0.28 cm^2, docs §6); S does not enter the free-displacement model."
        ),
        default_source=(
            "paper §5: 1 cm x 1 cm section; FLAG: inconsistent with 150 N (~0.28 cm^2), "
            "docs §6/§12.13", "PAPER",
        ),
    )
    field_sign: int = _field(
        -1,
        unit="-", allowed="-1 or +1",
        description="Sign s of the field convention E3 = s * U / h (paper: U = -h E3).",
        default_source=(
            "paper §3.2: U = -h E3; docs §0/§12.7 (changes phases only)", "PAPER",
        ),
    )

    @field_validator("field_sign")
    @classmethod
    def _sign(cls, v: int) -> int:
        if v not in (-1, 1):
            raise ValueError("field_sign must be -1 or +1")
        return v

    def build(self) -> StackGeometry:
        """The :class:`~piezoavc.actuator.stack.StackGeometry` of this section."""
        return StackGeometry(
            n_layers=self.n_layers,
            layer_thickness=self.layer_thickness,
            electrode_area=self.electrode_area,
            field_sign=self.field_sign,
        )

    __call__ = build


# ---------------------------------------------------------------------------------------------
# [preisach]
# ---------------------------------------------------------------------------------------------
class PreisachSection(_Section):
    """Parameterised Preisach surface of eqs. (15)-(16) on an ``n x n`` grid (docs §8)."""

    p_max: float = _field(
        unit="C/m^2", allowed=_POSITIVE, gt=0, description="Surface amplitude P_max."
    )
    chi: float = _field(
        unit="F/m", allowed=_POSITIVE, gt=0, description="Initial polarisation rate chi."
    )
    e0: float = _field(
        unit="V/m", allowed=_POSITIVE, gt=0,
        description="Centre and width E_0 of the coercive-field Gaussian.",
    )
    c: float = _field(
        unit="-", allowed="a number in [0, 1]", ge=0, le=1,
        description="Reversible/irreversible split c_w (0: all reversible, 1: all irreversible).",
    )
    e_min: float = _field(
        unit="V/m", allowed=_FINITE, description="Lower end of the grid (field range)."
    )
    e_max: float = _field(
        unit="V/m", allowed=_FINITE, description="Upper end of the grid (field range)."
    )
    n: int = _field(
        51,
        unit="-", allowed="an integer >= 2", ge=2,
        description="Number of grid nodes per axis (n x n relay grid).",
        default_source=(
            "paper: 51 x 51 grid (spacing 1e4 V/m, 1326 relays); node placement docs §8.3",
            "PAPER",
        ),
    )
    normalisation: Literal["finite", "infinite", "infinite2"] = _field(
        "infinite",
        unit="-", allowed="one of 'finite', 'infinite', 'infinite2'",
        description="Normalisation of the surface (docs §8.3).",
        default_source=(
            "docs §8.4/§12.5: N-infinite (the printed N-finite over-predicts the loop ~8.5x)",
            "ASSUMED",
        ),
    )
    kappa: Annotated[float, Field(gt=0)] | Literal["match"] = _field(
        "match",
        unit="-", allowed="a finite number > 0 or the string 'match'",
        description=(
            "Amplitude factor of the surface; 'match' chooses it so that "
            "P_pres(e_max) = beta * e_max (docs §8.4)."
        ),
        default_source=(
            "docs §8.4/§12.5: P_pres(E_max) = beta*E_max (about 2.080 on the 51-grid, "
            "N-infinite); kappa = 1 takes the paper literally", "ASSUMED",
        ),
    )
    interpolation: Literal["none", "linear"] = _field(
        "linear",
        unit="-", allowed="one of 'none', 'linear'",
        description=(
            "'none': relay staircase (reproduces the paper's 50 Hz artefact lines); "
            "'linear': continuous output from the interpolated Everett table (docs §8.3b)."
        ),
        default_source=(
            "docs §8.3b: continuous Everett interpolation; 'none' is the paper's relay "
            "staircase (docs §8.4 artefact)", "ASSUMED",
        ),
    )

    table: Literal["auto", "weights", "exact"] = _field(
        "auto",
        unit="-", allowed="one of 'auto', 'weights', 'exact'",
        description=(
            "Everett table: 'exact' integral of the continuous surface (converged), 'weights' "
            "the paper's discrete cell weights; 'auto': exact for 'linear' (N-infinite), weights "
            "for 'none' or the finite normalisation."
        ),
        default_source=(
            "docs §8.3b: exact Everett integral for the continuous operator (2f0/3f0 within "
            "0.01 dB of an 801-node grid); the paper's cell weights for the staircase",
            "DERIVED",
        ),
    )

    @model_validator(mode="after")
    def _range(self) -> PreisachSection:
        if not self.e_min < self.e_max:
            raise _FieldError("e_min", self.e_min, f"a value < e_max={format_float(self.e_max)}")
        return self

    def build(self, *, beta: float | None = None) -> PreisachModel:
        """The :class:`~piezoavc.hysteresis.PreisachModel` of this section.

        Parameters
        ----------
        beta
            Linear rate of eq. (13) in F/m; required when ``kappa == "match"``.
        """
        kappa = self.resolved_kappa(beta=beta)
        return PreisachModel.from_parameters(**self._surface_kwargs(), kappa=kappa)

    __call__ = build

    def resolved_kappa(self, *, beta: float | None = None) -> float:
        """``kappa`` as a number: as given, or ``beta * e_max / P_sat(kappa=1)`` for ``"match"``.

        Parameters
        ----------
        beta
            Linear rate of eq. (13) in F/m; required when ``kappa == "match"``.

        Returns
        -------
        float
            The amplitude factor (dimensionless).
        """
        if self.kappa != "match":
            return float(self.kappa)
        if beta is None:
            raise ParameterError(
                "beta=None is invalid: allowed a number > 0 (F/m) when preisach.kappa='match'"
            )

        unit = PreisachModel.from_parameters(**self._surface_kwargs(), kappa=1.0)
        p_sat = float(unit.saturation_polarization)
        if not (math.isfinite(p_sat) and p_sat > 0):
            raise ParameterError(
                f"saturation_polarization={p_sat:.6g} is invalid: allowed > 0 for "
                "preisach.kappa='match'"
            )
        return float(beta) * self.e_max / p_sat

    def _surface_kwargs(self) -> dict[str, Any]:
        return {
            "p_max": self.p_max,
            "chi": self.chi,
            "e0": self.e0,
            "c": self.c,
            "e_min": self.e_min,
            "e_max": self.e_max,
            "n": self.n,
            "normalisation": self.normalisation,
            "interpolation": self.interpolation,
            "table": self.table,  # "auto": PreisachModel.from_parameters resolves it
        }


# ---------------------------------------------------------------------------------------------
# [coefficients]
# ---------------------------------------------------------------------------------------------
class CoefficientsSection(_Section):
    """Ferro-electro-elastic coefficients of the Pasco law (eq. 4; docs §3.5, §7, eqs. 13-14).

    ``alpha31``/``alpha33`` left out (``None``) are derived from eq. (14),
    ``alpha = e / beta``, when the actuator is built.
    """

    d311: float = _field(unit="N/C", allowed=_FINITE, description="Stiffness correction d_311.")
    d312: float = _field(unit="N/C", allowed=_FINITE, description="Stiffness correction d_312.")
    d313: float = _field(unit="N/C", allowed=_FINITE, description="Stiffness correction d_313.")
    d333: float = _field(unit="N/C", allowed=_FINITE, description="Stiffness correction d_333.")
    g331: float = _field(
        unit="-", allowed=_FINITE, description="Piezo correction g_331 (dimensionless)."
    )
    g333: float = _field(
        unit="-", allowed=_FINITE, description="Piezo correction g_333 (dimensionless)."
    )
    beta: float = _field(
        unit="F/m", allowed=_POSITIVE, gt=0,
        description="Linear polarisation rate removed from the Preisach output (eq. 13).",
    )
    a333: float = _field(
        0.0,
        unit="m/V", allowed=_FINITE,
        description="Dielectric correction a_333 (not identified; unused by the free stack).",
        default_source=(
            "docs §7/§12.6: not identified, not used by the free-stack model; set to 0",
            "ASSUMED",
        ),
    )
    alpha31: float | None = _field(
        None,
        unit="N/C", allowed="a finite number, or omitted to derive e31/beta (eq. 14)",
        description="Stress-polarisation coupling alpha_31; omitted: e31 / beta (eq. 14).",
        default_source=(
            "eq. (14) alpha31 = e31/beta (about -2.2527e8 N/C for PZT-5H); printed "
            "-2.25e8 N/C [PAPER], docs §7", "RECON",
        ),
    )
    alpha33: float | None = _field(
        None,
        unit="N/C", allowed="a finite number, or omitted to derive e33/beta (eq. 14)",
        description="Stress-polarisation coupling alpha_33; omitted: e33 / beta (eq. 14).",
        default_source=(
            "eq. (14) alpha33 = e33/beta (about 7.905e8 N/C for PZT-5H); OCR '7.90 x 105' "
            "decoded 7.90e8 N/C, docs §7", "RECON",
        ),
    )

    def build(self) -> FerroCoefficients:
        """The :class:`~piezoavc.actuator.stack.FerroCoefficients` of this section."""
        return FerroCoefficients(
            d311=self.d311,
            d312=self.d312,
            d313=self.d313,
            d333=self.d333,
            g331=self.g331,
            g333=self.g333,
            beta=self.beta,
            a333=self.a333,
            alpha31=self.alpha31,
            alpha33=self.alpha33,
        )

    __call__ = build


# ---------------------------------------------------------------------------------------------
# [sources] and the whole configuration
# ---------------------------------------------------------------------------------------------
class FieldSource(BaseModel):
    """Provenance of one configuration value: a free-text source and a confidence tag."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    source: str = Field(min_length=1, description="Where the value comes from.")
    tag: Tag = Field(description="Spec confidence tag, or USER for a user-set value.")


class ScenarioSection(_Section):
    """Operating point and measurement protocol of a closed-loop run (docs §10.5).

    The fields of :class:`piezoavc.simulation.scenario.Scenario`; ``n_harmonics`` omitted
    means up to five harmonics below ``fs / 2``.
    """

    f0: float = _field(
        PAPER_F0, unit="Hz", allowed=_POSITIVE, gt=0, description="Disturbance frequency f0.",
        default_source=("paper: 150 Hz disturbance (docs §10.5)", "PAPER"),
    )
    fs: float = _field(
        PAPER_FS, unit="Hz", allowed=f"a finite number, 0 < fs <= {_MAX_FS:.0e}".replace("e+0", "e"), gt=0,
        le=_MAX_FS, description="Control sampling rate.",
        default_source=("paper: 2.5 kHz sampling (docs §10.5)", "PAPER"),
    )
    x0: float = _field(
        PAPER_X0, unit="m", allowed=_POSITIVE, gt=0,
        description="Base displacement amplitude of the paper plant's disturbance.",
        default_source=("paper: base displacement amplitude 1 um (docs §10.5)", "PAPER"),
    )
    n_harmonics: int | None = _field(
        None, unit="-", allowed="an integer >= 1 (omitted: up to five below fs/2)", ge=1,
        description="Harmonics of f0 measured and reported.",
        default_source=("docs §10.5: up to five harmonics below fs/2", "DERIVED"),
    )
    seconds: float | None = _field(
        None, unit="s", allowed="> 0 (omitted: from the controller's convergence time)", gt=0,
        description="Adaptation time.",
        default_source=("docs §10.11: twice the predicted convergence time, 6-120 s",
                        "DERIVED"),
    )
    settle: float = _field(
        0.2, unit="s", allowed="a finite number >= 0", ge=0, description="Frozen settling.",
        default_source=("docs §10.5: frozen settling before the measurement", "ASSUMED"),
    )
    measure: float = _field(
        1.0, unit="s", allowed=_POSITIVE, gt=0, description="Frozen measurement time.",
        default_source=("docs §10.5: 1 s of whole periods (exact bins)", "ASSUMED"),
    )
    average: float = _field(
        0.1, unit="s", allowed="a finite number >= 0", ge=0,
        description="Weight average over whole periods before freezing.",
        default_source=("docs §10.5: weights averaged over whole periods before freezing",
                        "DERIVED"),
    )

    drift: Literal["none", "sine", "ramp", "step", "walk"] = _field(
        "none", unit="-", allowed="none | sine | ramp | step | walk",
        description="Disturbance-frequency drift trajectory (docs §10.8).",
        default_source=("paper: a fixed 150 Hz disturbance", "PAPER"),
    )
    drift_amplitude: float = _field(
        0.0, unit="-", allowed="0 <= A < 0.5", ge=0, lt=0.5,
        description="Relative drift amplitude A: f in f0 (1 +- A).",
        default_source=("docs §10.8: no drift", "ASSUMED"),
    )
    drift_rate: float = _field(
        1.0, unit="Hz/s", allowed=_POSITIVE, gt=0,
        description="Largest |df/dt| of the drift (random walk: its rms).",
        default_source=("docs §10.8: drift rates up to 1 Hz/s", "ASSUMED"),
    )
    drift_start: float = _field(
        0.0, unit="s", allowed="a finite number >= 0", ge=0, description="Start of the drift.",
        default_source=("docs §10.8: from the start", "ASSUMED"),
    )
    am_depth: float = _field(
        0.0, unit="-", allowed="0 <= m < 1", ge=0, lt=1,
        description="Amplitude-modulation depth of the disturbance.",
        default_source=("docs §10.8: no modulation", "ASSUMED"),
    )
    am_frequency: float = _field(
        0.5, unit="Hz", allowed=_POSITIVE, gt=0, description="Amplitude-modulation frequency.",
        default_source=("docs §10.8: a slow modulation", "ASSUMED"),
    )
    path_gain: float = _field(
        1.0, unit="-", allowed="0 < g <= 10", gt=0, le=10,
        description="Gain factor of the secondary path from path_time on.",
        default_source=("docs §10.8: an unchanged path", "ASSUMED"),
    )
    path_delay: float = _field(
        0.0, unit="s", allowed="a finite number >= 0", ge=0,
        description="Delay added to the secondary path from path_time on.",
        default_source=("docs §10.8: an unchanged path", "ASSUMED"),
    )
    path_time: float = _field(
        0.0, unit="s", allowed="a finite number >= 0", ge=0,
        description="Time of the secondary-path change.",
        default_source=("docs §10.8: from the start", "ASSUMED"),
    )
    path_ramp: float = _field(
        0.0, unit="s", allowed="a finite number >= 0 (0: a step)", ge=0,
        description="Duration of a linear secondary-path drift (0: a step).",
        default_source=("docs §10.8: a step", "ASSUMED"),
    )
    snr: float | None = _field(
        None, unit="dB", allowed="-20 ... 200 (omitted: no noise)", ge=-20, le=200,
        description="Sensor SNR re the control-off f0 line (white noise on the error).",
        default_source=("docs §10.8: an ideal sensor", "ASSUMED"),
    )
    quant_bits: int = _field(
        0, unit="bit", allowed="an integer 0 ... 32 (0: off)", ge=0, le=32,
        description="Quantisation of the measured error.",
        default_source=("docs §10.8: no quantisation", "ASSUMED"),
    )
    quant_range: float = _field(
        4.0, unit="-", allowed=_POSITIVE, gt=0,
        description="Quantiser full scale re the control-off f0 amplitude.",
        default_source=("docs §10.8: 4x the control-off line", "ASSUMED"),
    )
    reference: Literal["sine", "tacho", "none"] = _field(
        "sine", unit="-", allowed="sine | tacho | none",
        description="The controller's reference signal.",
        default_source=("paper: the shaker drive is the reference", "PAPER"),
    )
    tracking: Literal["auto", "off", "pll", "notch"] = _field(
        "auto", unit="-", allowed="auto | off | pll | notch",
        description="Frequency tracking of the controllers.",
        default_source=("docs §10.8: on where the frequency varies", "ASSUMED"),
    )
    window: float = _field(
        1.0, unit="s", allowed=_POSITIVE, gt=0,
        description="Window of the time-resolved attenuation.",
        default_source=("docs §10.8: 1 s windows", "ASSUMED"),
    )
    disturbance_seed: int = _field(
        0, unit="-", allowed="an integer >= 0", ge=0,
        description="Seed of the random-walk drift and the sensor noise.",
        default_source=("docs §10.8: a fixed seed", "ASSUMED"),
    )

    online: bool = _field(
        False, unit="-", allowed="true | false",
        description="Online path modelling (A1, A2), Broyden Jacobian (H), supervisor.",
        default_source=("docs §10.8: the paper identifies offline", "PAPER"),
    )
    supervise: bool = _field(
        True, unit="-", allowed="true | false",
        description="Graceful supervision: restore the best weights, halve the step, stop "
        "only if that fails.",
        default_source=("docs §10.8: a controller left running must not run away",
                        "ASSUMED"),
    )

    @model_validator(mode="after")
    def _nyquist(self) -> ScenarioSection:
        # f0 and its measured harmonics below fs/2 (as Scenario checks; here at load time,
        # so a file is refused before any work starts, naming the field)
        half = self.fs / 2
        if not self.f0 < half:
            raise _FieldError("f0", self.f0, f"a value < fs/2 = {format_float(half)} Hz "
                              f"(Nyquist, fs = {format_float(self.fs)} Hz)")
        n = self.n_harmonics
        if n is not None and not n * self.f0 < half:
            raise _FieldError("n_harmonics", n, f"n_harmonics * f0 < fs/2 = "
                              f"{format_float(half)} Hz (f0 = {format_float(self.f0)} Hz)")
        return self

    def build(self):  # -> piezoavc.simulation.scenario.Scenario
        """The :class:`~piezoavc.simulation.scenario.Scenario` of this section."""
        return Scenario(**self.model_dump())


_LIMITS = Limits()


_DEFAULT_UNITS: dict[str, Any] = {"error_sensitivity": (9.80665, "m/s^2"),
                                  "error_conditioner_gain": 100.0, "amplifier_gain": 10.0}
"""What :mod:`piezoavc.realtime.units` makes of the ``[hardware]`` defaults (1000 mV/g = 1 V per
9.80665 m/s^2; tests/realtime check it with pint)."""


_CHANNEL_LIST = ("[] (none: the single-axis layout) or a list of distinct {what} >= 1"
                 "{other}, both lists given together")


class HardwareSection(_Section):
    """A sound card or DAQ in the loop: device, channel map, calibration, safety limits.

    Read by the hardware backends (:mod:`piezoavc.realtime`) and the served virtual rig;
    the commands are DAC volts, the error and reference ADC volts (docs/hardware.md).
    Channels are numbered from 1 (the card's first input/output).  The safety limits'
    defaults are :class:`piezoavc.realtime.limits.Limits`'.
    """

    device: str = _field(
        "", unit="-", allowed="a device name (part of it) or index; empty: the default device",
        description="Audio/DAQ device (piezoavc devices lists them).",
        default_source=("docs/hardware.md: the system's default device", "ASSUMED"),
    )
    card_rate: float = _field(
        0.0, unit="Hz", allowed="0 (the card runs at [scenario] fs) or an integer multiple "
        "of fs", ge=0, description="The card's sampling rate; the backend resamples to fs.",
        default_source=("docs §15.4: the controllers' rate (no resampling)", "ASSUMED"),
    )
    dc_block_hz: float = _field(
        0.0, unit="Hz", allowed="0 (off) or a corner frequency > 0 below fs/100", ge=0,
        description="First-order DC blocker on both inputs (a DC-coupled card's offset; "
        "an AC-coupled card's drift after a step); 0: off.",
        default_source=("docs §15.1: cards are AC-coupled already; off", "ASSUMED"),
    )
    reference_channel: int = _field(
        1, unit="-", allowed="an integer >= 1", ge=1, description="Input channel of the "
        "reference (shaker drive or base accelerometer).",
        default_source=("docs/hardware.md: wiring, input 1 = reference", "ASSUMED"),
    )
    error_channel: int = _field(
        2, unit="-", allowed="an integer >= 1", ge=1,
        description="Input channel of the error (payload accelerometer).",
        default_source=("docs/hardware.md: wiring, input 2 = error", "ASSUMED"),
    )
    command_channel: int = _field(
        1, unit="-", allowed="an integer >= 1", ge=1,
        description="Output channel of the command (to the amplifier).",
        default_source=("docs/hardware.md: wiring, output 1 = command", "ASSUMED"),
    )
    error_channels: list[int] = _field(
        [], unit="-", allowed=_CHANNEL_LIST.format(what="inputs", other=" other than "
                                                   "reference_channel"),
        description="Input channels of the M errors of a multichannel backend (one sensor "
        "each, in the order of the path's rows; --backend jack-multi, docs/platform.md); "
        "empty: the single-axis layout (error_channel).",
        default_source=("docs/platform.md: a single-axis rig has no channel lists", "ASSUMED"),
    )
    command_channels: list[int] = _field(
        [], unit="-", allowed=_CHANNEL_LIST.format(what="outputs", other=""),
        description="Output channels of the N commands of a multichannel backend (one "
        "amplifier and stack each, in the order of the path's columns; command i is "
        "calibrated on error i); empty: the single-axis layout (command_channel).",
        default_source=("docs/platform.md: a single-axis rig has no channel lists", "ASSUMED"),
    )
    reference_v_per_fs: float = _field(
        2.0, unit="V", allowed=_POSITIVE, gt=0,
        description="Reference input: volts at full scale (1.0 of the card).",
        default_source=("the served rig's reference scale (docs/hardware.md)", "ASSUMED"),
    )
    error_v_per_fs: float = _field(
        10.0, unit="V", allowed=_POSITIVE, gt=0,
        description="Error input: volts at full scale.",
        default_source=("the virtual rig's ADC range, 10 V (docs §13)", "ASSUMED"),
    )
    command_v_per_fs: float = _field(
        10.0, unit="V", allowed=_POSITIVE, gt=0,
        description="Command output: volts at full scale.",
        default_source=("the virtual rig's DAC range, 10 V (docs §13)", "ASSUMED"),
    )
    error_sensitivity: str = _field(
        "1000 mV/g", unit="V per m/s^2, m/s or m, or its inverse",
        allowed="a quantity as the datasheet gives it, e.g. '100 mV/g' (g: standard gravity), "
        "'10 mV/um', '10 um/V'",
        description="Sensitivity of the error sensor (accelerometer, velocity or displacement "
        "sensor): logs, figures and reports give the error in its quantity.",
        default_source=("the virtual rig's accelerometer, 1000 mV/g (docs §13)", "ASSUMED"),
    )
    error_conditioner_gain: str = _field(
        "100 V/V", unit="V/V", allowed="a dimensionless quantity > 0, e.g. '100 V/V' or '10'",
        description="Gain of the sensor's conditioner between the sensor and the card.",
        default_source=("the virtual rig's conditioner gain, 100 (docs §13)", "ASSUMED"),
    )
    amplifier_gain: str = _field(
        "10 V/V", unit="V/V", allowed="a dimensionless quantity > 0, e.g. '20 V/V'",
        description="Piezo amplifier: volts at the stack per command volt at the card.",
        default_source=("the virtual rig's amplifier gain, 10 V/V (docs §13)", "ASSUMED"),
    )
    displacement_channel: int = _field(
        0, unit="-", allowed="0 (none) or an integer >= 1 other than reference_channel", ge=0,
        description="Input channel of a displacement sensor at the stack (capacitive gauge, "
        "vibrometer in displacement mode; the served rig's stack stroke): what measure "
        "backend vx/forc records; 0: none (measure refuses).",
        default_source=("docs/hardware.md §15.3: no displacement sensor wired", "ASSUMED"),
    )
    displacement_sensitivity: str = _field(
        "10 mV/um", unit="V per m, or m per V", allowed="a displacement sensitivity as the "
        "datasheet gives it, e.g. '10 mV/um' or '100 nm/V'",
        description="Sensitivity of the displacement sensor at the card (conditioner "
        "included).", default_source=("the served rig's displacement port, 10 mV/um "
                                      "(docs/hardware.md §15.3)", "ASSUMED"),
    )
    charge_channel: int = _field(
        0, unit="-", allowed="0 (none) or an integer >= 1 other than error_channel", ge=0,
        description="Input channel of the stack's charge (a charge amplifier, or the "
        "Sawyer-Tower capacitor's voltage): what measure backend pe records; 0: none.",
        default_source=("docs/hardware.md §15.3: no charge input wired", "ASSUMED"),
    )
    charge_sensitivity: str = _field(
        "100 mV/uC", unit="V per C, or C per V", allowed="a charge sensitivity, e.g. '1 V/uC' "
        "(a charge amplifier) or '10 uC/V' (a 10 uF Sawyer-Tower capacitor: C per V = C)",
        description="Volts at the card per coulomb of the stack's charge (or its inverse).",
        default_source=("the served rig's charge port, 100 mV/uC (docs/hardware.md §15.3)",
                        "ASSUMED"),
    )
    monitor_v_per_fs: float = _field(
        10.0, unit="V", allowed=_POSITIVE, gt=0,
        description="Displacement and charge inputs: volts at full scale.",
        default_source=("the virtual rig's ADC range, 10 V (docs §13)", "ASSUMED"),
    )
    command_limit: float = _field(
        _LIMITS.command_limit, unit="V", allowed=_POSITIVE, gt=0,
        description="Watchdog: |command| beyond this ramps down and stops (exit 3).",
        default_source=("the virtual rig's DAC range, 10 V (docs §13)", "ASSUMED"),
    )
    slew_limit: float = _field(
        _LIMITS.slew_limit, unit="V/s", allowed=_POSITIVE, gt=0,
        description="Watchdog: a command step beyond slew_limit / fs per sample stops.",
        default_source=("docs/hardware.md: safety limits (measured A1/A2/H runs x 5)",
                        "ASSUMED"),
    )
    runaway_db: float = _field(
        _LIMITS.runaway_db, unit="dB", allowed=_POSITIVE, gt=0,
        description="Watchdog: error energy of a 0.1 s window this far above the first.",
        default_source=("the closed loop's divergence threshold (docs §10.5)", "ASSUMED"),
    )
    max_xruns: int = _field(
        _LIMITS.max_xruns, unit="-", allowed="an integer >= 1", ge=1,
        description="Watchdog: this many device xruns or late blocks within xrun_window_s "
        "stop.",
        default_source=("docs §15.6: a budget over a window (a loaded PC's scattered xruns "
                        "pass, a steady stream stops)", "ASSUMED"),
    )
    xrun_window_s: float = _field(
        _LIMITS.xrun_window_s, unit="s", allowed="0.1 <= s <= 3600", ge=0.1, le=3600.0,
        description="Watchdog: the sliding window of the xrun budget max_xruns.",
        default_source=("docs §15.6: a budget over a window", "ASSUMED"),
    )
    dead_input_s: float = _field(
        _LIMITS.dead_input_s, unit="s", allowed=_POSITIVE, gt=0,
        description="Watchdog: an error input flat for this long is dead (disconnected).",
        default_source=("docs/hardware.md: safety limits", "ASSUMED"),
    )
    dead_input_v: float = _field(
        _LIMITS.dead_input_v, unit="V", allowed=_POSITIVE, gt=0,
        description="Watchdog: error rms below this over dead_input_s is a dead input.",
        default_source=("below any card's noise floor (piezoavc calibrate measures it)",
                        "ASSUMED"),
    )
    ramp: float = _field(
        _LIMITS.ramp, unit="s", allowed=_POSITIVE, gt=0,
        description="Ramp of the command to zero on a stop or a watchdog trip.",
        default_source=("docs/hardware.md: safety limits", "ASSUMED"),
    )

    @model_validator(mode="after")
    def _distinct_inputs(self) -> HardwareSection:
        for name in ("error_channels", "command_channels"):
            chans = getattr(self, name)
            if any(c < 1 for c in chans) or len(set(chans)) != len(chans) or (
                    name == "error_channels" and self.reference_channel in chans):
                raise _FieldError(name, chans, type(self).allowed(name).replace(
                    "reference_channel", f"reference_channel = {self.reference_channel}"))
        if bool(self.error_channels) != bool(self.command_channels):
            name = "command_channels" if self.error_channels else "error_channels"
            raise _FieldError(name, getattr(self, name), type(self).allowed(name))
        if self.reference_channel == self.error_channel:
            raise _FieldError("error_channel", self.error_channel,
                              f"an input other than reference_channel = "
                              f"{self.reference_channel}")
        for name, other in (("displacement_channel", "reference_channel"),
                            ("charge_channel", "error_channel")):
            ch = getattr(self, name)
            if ch and ch == getattr(self, other):
                raise _FieldError(name, ch, f"0 or an input other than {other} = {ch}")
        if self.displacement_channel and self.displacement_channel == self.charge_channel:
            raise _FieldError("charge_channel", self.charge_channel,
                              f"0 or an input other than displacement_channel = "
                              f"{self.displacement_channel}")
        if self.command_limit > self.command_v_per_fs:  # the card would clip below the limit
            raise _FieldError("command_limit", self.command_limit,
                              f"<= command_v_per_fs = {self.command_v_per_fs:g} V (the card's "
                              "full scale)")
        self.units()  # the datasheet quantities parse and have their dimensions
        if self.displacement_channel or self.charge_channel:
            self.monitors()
        return self

    def units(self) -> dict[str, Any]:
        """The physical scales (pint, :mod:`piezoavc.realtime.units`): ``error_per_v`` (the
        sensor's quantity per card volt), ``error_unit`` (``m/s^2``, ``m/s`` or ``m``) and
        ``stack_v_per_v`` (stack volts per command volt)."""
        vals = {}
        for name, fn in (("error_sensitivity", U.sensitivity),
                         ("error_conditioner_gain", U.gain), ("amplifier_gain", U.gain)):
            text = getattr(self, name)
            if text == type(self).model_fields[name].default:  # no pint import for these
                vals[name] = _DEFAULT_UNITS[name]
                continue
            try:
                vals[name] = fn(text)
            except ValueError as exc:
                raise _FieldError(name, text, f"{type(self).allowed(name)} ({exc})") from None
            if name != "error_sensitivity" and not vals[name] > 0:
                raise _FieldError(name, text, type(self).allowed(name))
        per_v, unit = vals["error_sensitivity"]
        if not per_v > 0:
            raise _FieldError("error_sensitivity", self.error_sensitivity,
                              type(self).allowed("error_sensitivity"))
        return {"error_per_v": per_v / vals["error_conditioner_gain"], "error_unit": unit,
                "stack_v_per_v": vals["amplifier_gain"]}

    def monitors(self) -> dict[str, float]:
        """The scales of the displacement and charge inputs (pint,
        :mod:`piezoavc.realtime.units`): ``displacement_m_per_v`` and ``charge_c_per_v``."""
        out = {}
        for name, key, fn in (("displacement_sensitivity", "displacement_m_per_v",
                               U.displacement_sensitivity),
                              ("charge_sensitivity", "charge_c_per_v", U.charge_sensitivity)):
            text = getattr(self, name)
            try:
                out[key] = fn(text)
            except ValueError as exc:
                raise _FieldError(name, text, f"{type(self).allowed(name)} ({exc})") from None
            if not out[key] > 0:
                raise _FieldError(name, text, type(self).allowed(name))
        return out


SECTIONS: dict[str, type[_Section]] = {
    "material": MaterialSection,
    "stack": StackSection,
    "preisach": PreisachSection,
    "coefficients": CoefficientsSection,
    "scenario": ScenarioSection,
    "hardware": HardwareSection,
}
"""Value sections of a configuration, in file order, mapped to their models."""


def field_paths() -> tuple[str, ...]:
    """Every dotted value field, e.g. ``"preisach.n"``, in file order."""
    return tuple(f"{s}.{f}" for s, cls in SECTIONS.items() for f in cls.model_fields)


_UNRECORDED = {"source": "set in Python, not recorded", "tag": "USER"}


OPERATING_POINT_IN_RIG = ("f0", "fs")
"""Keys a ``[rig]`` table no longer takes: the operating point's one home is ``[scenario]``."""
RIG_OPERATING_POINT_HINT = ("no operating point in [rig]: set scenario.{key} (or --{key}); "
                            "a rig file describes the device only")


OPERATING_POINT_IN_PLATFORM = ("f0", "fs", "n_harmonics")
"""Keys a ``[platform]`` table refuses: the operating point's one home is ``[scenario]``."""
PLATFORM_OPERATING_POINT_HINT = ("no operating point in [platform]: set scenario.{key} (or "
                                 "--{key}); a platform file describes the device only")


def _platform_value(v: Any) -> bool:
    """A ``[platform]`` value: a number or boolean, or a (nested) list of numbers."""
    if isinstance(v, list):
        return all(_platform_value(a) and not isinstance(a, bool) for a in v)
    return isinstance(v, (bool, int, float))


class PiezoavcConfig(BaseModel):
    """A complete, validated piezoavc configuration (frozen).

    Build one with :func:`piezoavc.config.load_config`.  Every value has an entry in
    :attr:`sources`; missing entries are filled in at validation (the field's documented
    default source when the value is the schema default, else ``USER``).

    Examples
    --------
    >>> from piezoavc.config import load_config
    >>> cfg = load_config()
    >>> cfg.preisach.n, cfg.sources["preisach.chi"].tag
    (51, 'DECODED')
    >>> cfg.with_overrides({"preisach.n": 101}).preisach.n
    101
    """

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    material: MaterialSection
    stack: StackSection
    preisach: PreisachSection
    coefficients: CoefficientsSection
    scenario: ScenarioSection = Field(default_factory=ScenarioSection)
    hardware: HardwareSection = Field(default_factory=HardwareSection)
    control: dict[str, dict[str, Any]] = Field(
        default_factory=dict,
        description="Controller options: [control.A1] mu = ..., checked against the "
                    "controller's factory when it is built.",
    )
    rig: dict[str, Any] = Field(
        default_factory=dict,
        description="Virtual-rig parameters over the rig preset ([rig], RigParams fields).",
    )
    platform: dict[str, Any] = Field(
        default_factory=dict,
        description="Platform parameters over the platform preset ([platform], "
                    "PlatformParams fields, SI units; docs/platform.md).",
    )
    sources: dict[str, FieldSource] = Field(
        default_factory=dict,
        description="Provenance of every value, keyed by dotted field name.",
    )

    @field_validator("sources")
    @classmethod
    def _known_source_keys(cls, v: dict[str, FieldSource]) -> dict[str, FieldSource]:
        known = set(field_paths())
        for key in v:
            if key not in known:
                raise _FieldError(
                    json.dumps(key), key, "a dotted value field such as 'preisach.n'"
                )
        return v

    @field_validator("control")
    @classmethod
    def _control_tables(cls, v: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
        for name, opts in v.items():
            if not isinstance(opts, dict):
                raise _FieldError(f"control.{name}", opts,
                                  "a table [control.NAME] of controller options")
            for key, val in opts.items():
                if not isinstance(val, (bool, int, float, str)):
                    raise _FieldError(f"control.{name}.{key}", val,
                                      "a number, a string or a boolean")
        return v

    @field_validator("rig")
    @classmethod
    def _rig_table(cls, v: dict[str, Any]) -> dict[str, Any]:
        for key, val in v.items():
            if key in OPERATING_POINT_IN_RIG:
                raise _FieldError(key, val, RIG_OPERATING_POINT_HINT.format(key=key))
            if not isinstance(val, (bool, int, float, str)):
                raise _FieldError(key, val, "a number, a string or a boolean")
        return v

    @field_validator("platform")
    @classmethod
    def _platform_table(cls, v: dict[str, Any]) -> dict[str, Any]:
        for key, val in v.items():
            if key in OPERATING_POINT_IN_PLATFORM:
                raise _FieldError(key, val, PLATFORM_OPERATING_POINT_HINT.format(key=key))
            if not _platform_value(val):
                raise _FieldError(key, val,
                                  "a number, a boolean or a list of numbers (SI units)")
        return v

    @model_validator(mode="after")
    def _complete_sources(self) -> PiezoavcConfig:
        for section, cls in SECTIONS.items():
            values = getattr(self, section)
            for name, info in cls.model_fields.items():
                key = f"{section}.{name}"
                if key in self.sources:
                    continue
                extra = info.json_schema_extra
                assert isinstance(extra, dict)
                default_source = extra.get("default_source")
                if default_source is not None and getattr(values, name) == info.default:
                    entry = default_source
                else:
                    entry = _UNRECORDED
                self.sources[key] = FieldSource.model_validate(entry)
        return self

    # -- derived variants ---------------------------------------------------------------------
    def with_overrides(
        self, overrides: Mapping[str, Any], *, source: str = "override"
    ) -> PiezoavcConfig:
        """A copy with dotted fields replaced, validated again; their sources become ``USER``.

        Parameters
        ----------
        overrides
            ``{"preisach.n": 101, "stack.field_sign": 1, ...}``, values in SI units.
            ``None`` removes an optional value (``coefficients.alpha31``).
        source
            Source text recorded for the overridden values.

        Raises
        ------
        ConfigError
            An unknown field, or a value outside the allowed range.
        """
        data = self.model_dump(mode="python")
        for key, value in overrides.items():
            section, _, name = str(key).partition(".")
            if section not in SECTIONS or name not in SECTIONS[section].model_fields:
                raise ConfigError(_unknown_field_message(str(key)))
            data[section][name] = value
            data["sources"][key] = {"source": source, "tag": "USER"}
        for section in SECTIONS:  # None means "omitted" in TOML; keep dicts TOML-shaped
            data[section] = {k: v for k, v in data[section].items() if v is not None}
        return validate_config(data)

    def values(self) -> dict[str, Any]:
        """The values only (no sources), as ``{"section.field": value}``."""
        return {
            f"{s}.{f}": getattr(getattr(self, s), f)
            for s, cls in SECTIONS.items()
            for f in cls.model_fields
        }

    # -- builders ---------------------------------------------------------------------------
    def build_material(self) -> PiezoMaterial:
        """The linear material (:class:`~piezoavc.materials.PiezoMaterial`)."""
        return self.material.build()

    def build_geometry(self) -> StackGeometry:
        """The stack geometry (:class:`~piezoavc.actuator.stack.StackGeometry`)."""
        return self.stack.build()

    def build_coefficients(self) -> FerroCoefficients:
        """The ferro-electro-elastic coefficients (``alpha`` left ``None`` if omitted)."""
        return self.coefficients.build()

    def resolved_kappa(self) -> float:
        """The Preisach amplitude factor with ``"match"`` resolved using ``coefficients.beta``."""
        return self.preisach.resolved_kappa(beta=self.coefficients.beta)

    def build_hysteresis(self) -> PreisachModel:
        """The Preisach model, ``kappa`` resolved against ``coefficients.beta`` (docs §8.4)."""
        return self.preisach.build(beta=self.coefficients.beta)

    def build_actuator(self) -> StackActuator:
        """The nonlinear stack actuator (:class:`~piezoavc.actuator.stack.StackActuator`)."""
        return StackActuator(
            geometry=self.build_geometry(),
            material=self.build_material(),
            coefficients=self.build_coefficients(),
            hysteresis=self.build_hysteresis(),
        )

    def build_scenario(self, **changes: Any):  # -> Scenario
        """The :class:`~piezoavc.simulation.scenario.Scenario` of ``[scenario]`` (+ changes)."""
        sc = self.scenario.build()
        return sc.replace(**changes) if changes else sc

    def control_options(self, name: str) -> dict[str, Any]:
        """The options of ``[control.NAME]``, checked against the registered factory.

        Raises
        ------
        ConfigError
            An option the controller does not have (named with the allowed ones), or a
            value outside the option's schema.
        """
        opts = dict(self.control.get(name, {}))
        if not opts:
            return opts

        try:
            validate_options(name, opts, where=f"control.{name}.", data=True)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
        return opts

    # -- serialisation ------------------------------------------------------------------------
    def to_toml(self, *, sources: bool = True, header: str | None = None) -> str:
        """Serialise to TOML that :func:`~piezoavc.config.load_config` reads back unchanged.

        Parameters
        ----------
        sources
            Add a ``# [TAG] unit | source`` comment to every value and the machine-readable
            ``[sources]`` table (needed for the provenance to survive the round trip).
        header
            Optional comment lines put at the top.

        Returns
        -------
        str
            The TOML document.
        """
        return dump_config(self, sources=sources, header=header)


# ---------------------------------------------------------------------------------------------
# TOML writer (no extra dependency).  Only the value types of the schema occur: ``str``,
# ``int``, finite ``float`` and ``None`` (omitted).  ``repr(float)`` is the shortest string
# that round-trips, so dump -> ``tomllib`` -> validate gives back the same floats bit for bit.
# ---------------------------------------------------------------------------------------------
def toml_value(value: Any) -> str:
    """TOML literal of a scalar (``bool``, ``int``, finite ``float``, ``str``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return format_float(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    raise TypeError(f"cannot write {type(value).__name__} to TOML")  # pragma: no cover


def _toml_list(value: Any) -> str:
    """TOML literal of a scalar or a (nested) list of scalars."""
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_list(v) for v in value) + "]"
    return toml_value(value)


def _derived_alpha(cfg: PiezoavcConfig) -> dict[str, float]:
    """``alpha_3a = e_3a / beta`` (eq. 14) for the comments of omitted alphas."""
    try:
        material = cfg.material.build()
    except ValueError:  # pragma: no cover - material validated already
        return {}
    beta = cfg.coefficients.beta
    return {"alpha31": material.e31 / beta, "alpha33": material.e33 / beta}


def dump_config(cfg: PiezoavcConfig, *, sources: bool = True, header: str | None = None) -> str:
    """TOML text of ``cfg``; see :meth:`PiezoavcConfig.to_toml`."""
    lines: list[str] = []
    if header:
        lines.extend(f"# {h}".rstrip() for h in header.splitlines())
        lines.append("")
    derived = _derived_alpha(cfg) if sources else {}
    for section, cls in SECTIONS.items():
        values = getattr(cfg, section)
        lines.append(f"[{section}]")
        body: list[tuple[str, str]] = []
        for name in cls.model_fields:
            v = getattr(values, name)
            src = cfg.sources[f"{section}.{name}"]
            comment = f"# [{src.tag}] {cls.unit(name)} | {src.source}"
            if v is None:
                if not sources:
                    continue
                note = f"# {name} omitted"
                if name in derived:
                    note += f": eq. (14) gives {derived[name]:.6g} {cls.unit(name)}"
                body.append((note, comment))
            else:
                body.append((f"{name} = {_toml_list(v)}", comment))
        width = min(max((len(c) for c, _ in body if not c.startswith("#")), default=0), 34)
        for code, comment in body:
            lines.append(f"{code:<{width}}  {comment}" if sources else code)
        lines.append("")
    for name, opts in cfg.control.items():
        lines.append(f"[control.{name}]")
        lines.extend(f"{k} = {toml_value(v)}" + ("  # [USER] controller option" if sources
                                                  else "") for k, v in opts.items())
        lines.append("")
    if cfg.rig:
        lines.append("[rig]  # over the rig preset (piezoavc rig show lists every field)")
        lines.extend(f"{k} = {toml_value(v)}" + ("  # [USER] rig parameter" if sources else "")
                     for k, v in cfg.rig.items())
        lines.append("")
    if cfg.platform:
        lines.append("[platform]  # over the platform preset (piezoavc platform show lists "
                     "every field)")
        lines.extend(f"{k} = {_toml_list(v)}" + ("  # [USER] platform parameter" if sources
                                                  else "") for k, v in cfg.platform.items())
        lines.append("")
    if sources:
        lines.append("# Provenance of every value: free-text source and the spec's confidence tag")
        lines.append("# (PAPER, RECON, DECODED, DERIVED, ASSUMED; USER = set by the user).")
        lines.append("[sources]")
        for key in field_paths():
            src = cfg.sources[key]
            lines.append(
                f"{toml_value(key)} = {{ tag = {toml_value(src.tag)}, "
                f"source = {toml_value(src.source)} }}"
            )
        lines.append("")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# Validation with one-line errors
# ---------------------------------------------------------------------------------------------
def _unknown_field_message(dotted: str) -> str:
    section, _, name = dotted.partition(".")
    if section not in SECTIONS:
        return (
            f"{section!s} is not a known section: allowed "
            + ", ".join(f"[{s}]" for s in (*SECTIONS, "sources"))
        )
    if not name:
        return f"{dotted} is not a field: allowed a dotted name such as '{section}.<field>'"
    return f"{dotted} is not a known field: allowed " + ", ".join(SECTIONS[section].model_fields)


def _error_message(err: Mapping[str, Any]) -> str:
    loc = tuple(str(x) for x in err["loc"])
    typ = err["type"]
    value = err.get("input")
    ctx_error = (err.get("ctx") or {}).get("error")
    if isinstance(ctx_error, _FieldError):
        path = ".".join((*loc, ctx_error.field))
        return f"{path}={_fmt(ctx_error.value)} is invalid: allowed {ctx_error.allowed}"
    if not loc:
        return str(err.get("msg", "invalid configuration"))
    section = loc[0]
    if section == "sources":
        if len(loc) == 1:
            return f"sources={_fmt(value)} is invalid: allowed a table of {{source, tag}} entries"
        key = json.dumps(loc[1])
        if len(loc) == 2:
            if typ == "model_type":
                return f"sources.{key}={_fmt(value)} is invalid: allowed {{source=..., tag=...}}"
            return f"sources.{key} is invalid: {err.get('msg')}"
        sub = loc[2]
        allowed = {
            "source": "a non-empty string",
            "tag": "one of " + ", ".join(SOURCE_TAGS),
        }.get(sub)
        if allowed is None:
            return f"sources.{key}.{sub} is not a known field: allowed source, tag"
        if typ == "missing":
            return f"sources.{key}.{sub} is missing: allowed {allowed}"
        return f"sources.{key}.{sub}={_fmt(value)} is invalid: allowed {allowed}"
    if section not in SECTIONS:
        return _unknown_field_message(section)
    cls = SECTIONS[section]
    if len(loc) == 1:
        table = f"a table [{section}] with fields " + ", ".join(cls.model_fields)
        if typ == "missing":
            return f"[{section}] is missing: allowed {table}"
        return f"{section}={_fmt(value)} is invalid: allowed {table}"
    name = loc[1]
    if name not in cls.model_fields:
        return _unknown_field_message(f"{section}.{name}")
    allowed = cls.allowed(name)
    unit = cls.unit(name)
    unit_note = "" if unit == "-" else f" (unit {unit})"
    if typ == "missing":
        return f"{section}.{name} is missing: allowed {allowed}{unit_note}"
    return f"{section}.{name}={_fmt(value)} is invalid: allowed {allowed}{unit_note}"


def config_error(exc: ValidationError, *, where: str | None = None) -> ConfigError:
    """Turn a pydantic ``ValidationError`` into a one-line :class:`ConfigError`.

    Parameters
    ----------
    exc
        The pydantic error (may hold several problems; they are joined with ``"; "``).
    where
        Optional context (a file name) put in front of the message.
    """
    messages: list[str] = []
    for err in exc.errors(include_url=False):
        msg = _error_message(err)
        if msg not in messages:
            messages.append(msg)
    text = "; ".join(messages).replace("\n", " ")
    return ConfigError(f"{where}: {text}" if where else text)


def validate_config(data: Mapping[str, Any], *, where: str | None = None) -> PiezoavcConfig:
    """Validate a TOML-shaped mapping into a :class:`PiezoavcConfig`.

    Parameters
    ----------
    data
        ``{"material": {...}, "stack": {...}, "preisach": {...}, "coefficients": {...},
        "sources": {"preisach.n": {"source": ..., "tag": ...}, ...}}``.
    where
        Context put in front of error messages (e.g. the file name).

    Raises
    ------
    ConfigError
        With a one-line message naming the dotted field, its value and the allowed range.
    """
    try:
        return PiezoavcConfig.model_validate(dict(data))
    except ValidationError as exc:
        raise config_error(exc, where=where) from None
