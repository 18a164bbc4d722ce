"""Preisach hysteresis engine: polarization vs field of the ferroelectric stack (docs §8).

Public names: :class:`PreisachModel`, :class:`PreisachState`,
:class:`PreisachRangeWarning`; weighting surfaces in :mod:`.weights`; the
brute-force relay-grid oracle in :mod:`.reference`; the per-sample kernel for your own
numba loops in :mod:`.kernels` (:func:`~piezoavc.hysteresis.kernels.preisach_step`).
"""

from piezoavc.hysteresis import kernels
from piezoavc.hysteresis.preisach import PreisachModel, PreisachRangeWarning, PreisachState

__all__ = ["PreisachModel", "PreisachRangeWarning", "PreisachState", "kernels"]
