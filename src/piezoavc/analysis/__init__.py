"""Signal analysis beyond the harmonic levels (which live in :mod:`piezoavc.analysis.harmonics`).

Pure numpy, SI units.
"""

from piezoavc.analysis.metrics import loop_area

__all__ = ["loop_area"]
