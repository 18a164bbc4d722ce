"""Figures (the only layer that imports matplotlib; the Agg backend, no display needed)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
