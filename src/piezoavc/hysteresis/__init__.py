"""Preisach hysteresis engine: polarization vs field of the ferroelectric stack (spec §8).

Public names: :class:`PreisachModel`, :class:`PreisachState`,
:class:`PreisachRangeWarning`; weighting surfaces in :mod:`.weights`; the
brute-force relay-grid oracle in :mod:`.reference`.
"""

from piezoavc.hysteresis.preisach import PreisachModel, PreisachRangeWarning, PreisachState

__all__ = ["PreisachModel", "PreisachRangeWarning", "PreisachState"]
