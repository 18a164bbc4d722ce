"""Identification from bench data: measurements, Preisach fits, stack coefficients, model files.

>>> from piezoavc.identification import load_model   # doctest: +SKIP
>>> model = load_model("DIR/model.json")  # PreisachModel (Preisach/FORC fit) or StackActuator

Layers: above :mod:`piezoavc.hysteresis` and :mod:`piezoavc.actuator`; no matplotlib here.
"""

from piezoavc.identification.fit import fit_preisach
from piezoavc.identification.measurements import (
    CycleAverage,
    Measurement,
    average_cycles,
    load_measurement,
)
from piezoavc.identification.modelfile import load_model, save_model
from piezoavc.identification.result import FitError, FitResult
from piezoavc.identification.stack_fit import fit_stack
from piezoavc.identification.synthetic import SensorModel, synthesize

__all__ = [
    "CycleAverage",
    "FitError",
    "FitResult",
    "Measurement",
    "SensorModel",
    "average_cycles",
    "fit_preisach",
    "fit_stack",
    "load_measurement",
    "load_model",
    "save_model",
    "synthesize",
]
