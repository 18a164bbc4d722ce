"""Figures: the only layer that imports matplotlib.

The package never selects a matplotlib backend: figures written to files are made without
pyplot (:func:`piezoavc.plotting.style.new_figure`), and the ``plot(ax=None)`` methods of the
result objects draw into a pyplot figure of the user's backend (Jupyter's inline backend, a
GUI, or Agg).  The ``piezoavc`` command selects Agg for itself.  One style module
(:mod:`piezoavc.plotting.style`) sets the resolution, the unit notation and the file format
(PNG, SVG or PDF) of every figure.
"""

from __future__ import annotations
