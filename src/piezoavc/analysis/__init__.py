"""Signal analysis: harmonic levels on exact bins, loop areas (pure numpy, SI units)."""

from piezoavc.analysis.metrics import loop_area, nrmse
from piezoavc.analysis.spectra import HarmonicLevels, harmonic_levels

__all__ = ["HarmonicLevels", "harmonic_levels", "loop_area", "nrmse"]
