"""Identification from bench data: measurements, Preisach fits, stack coefficients, model files.

Layers: above :mod:`piezoavc.hysteresis` and :mod:`piezoavc.actuator`; no matplotlib here.
"""

from piezoavc.identification.fit import fit_preisach
from piezoavc.identification.measurements import (
    CycleAverage,
    Measurement,
    average_cycles,
    load_measurement,
)
from piezoavc.identification.result import FitError, FitResult
from piezoavc.identification.synthetic import SensorModel, synthesize

__all__ = [
    "CycleAverage",
    "FitError",
    "FitResult",
    "Measurement",
    "SensorModel",
    "average_cycles",
    "fit_preisach",
    "load_measurement",
    "synthesize",
]
