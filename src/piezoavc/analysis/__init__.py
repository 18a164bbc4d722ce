"""Signal analysis beyond the harmonic levels (which live in :mod:`piezoavc.analysis.harmonics`).

Pure numpy, SI units.
"""

from piezoavc.analysis.metrics import convergence_time, loop_area

__all__ = ["convergence_time", "loop_area"]
