"""The operating point of a closed-loop run, in one place (docs §10.5, §13.8).

A :class:`Scenario` holds what every part of a run needs to agree on: the disturbance
frequency ``f0``, the sampling rate ``fs``, the disturbance amplitude, the harmonics measured
and the lengths of the adapt / taper / freeze / settle / measure protocol.  The plants, the
controller factories, the runner, the studies and every label and file they write take their
numbers from it.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from typing import Any

from piezoavc.analysis.harmonics import whole_periods
from piezoavc.errors import require, require_positive

__all__ = ["Scenario"]


@dataclass(frozen=True)
class Scenario:
    """Operating point and measurement protocol of a closed-loop run (SI units).

    Parameters
    ----------
    f0
        Disturbance (fundamental) frequency, Hz.
    fs
        Control sampling rate, Hz.
    x0
        Base displacement amplitude of the paper plant's disturbance, m (the rig's shaker
        amplitude is a rig parameter).
    n_harmonics
        Harmonics ``1..n_harmonics`` of ``f0`` measured and reported (all must lie below
        ``fs / 2``; default: up to five, as many as lie below ``fs / 2``).
    seconds
        Adaptation time, s (the taper is its last part).
    taper
        Length of the step-size taper at the end of the adaptation, s: the adaptive
        controllers' step falls geometrically to ``1 %`` over it, so the frozen weights are an
        average and not the instant's (default 0: off; the weight average below removes the
        instant's jitter exactly in a periodic steady state, which a taper, making the
        weights non-stationary, does not: at the paper's point the frozen f0 level of A1
        spreads 25 dB over 20 consecutive freeze instants with neither, 5.3 dB with a 1 s
        taper and the average, 0.00 dB with the average alone).
    settle, measure
        Frozen settling and frozen measurement times, s.
    band
        Length of the secondary (band, still adapting) measurement before the taper, s
        (default ``min(1 s, seconds / 2)``).
    average
        The FIR controllers' weights are averaged over the whole periods of f0 nearest this
        time at the end of the taper, s (0: no average).
    """

    f0: float = 150.0
    fs: float = 2500.0
    x0: float = 1e-6
    n_harmonics: int | None = None
    seconds: float = 6.0
    taper: float = 0.0
    settle: float = 0.2
    measure: float = 1.0
    band: float | None = None
    average: float = 0.1
    _auto: tuple[str, ...] = field(default=(), init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        f0 = require_positive("scenario.f0", self.f0)
        fs = require_positive("scenario.fs", self.fs)
        require_positive("scenario.x0", self.x0)
        require(f0 < fs / 2, "scenario.f0", f0, f"< fs / 2 = {fs / 2:g} Hz")
        auto = []
        if self.n_harmonics is None:
            object.__setattr__(self, "n_harmonics", min(5, int(math.ceil(fs / 2 / f0)) - 1))
            auto.append("n_harmonics")
        n = self.n_harmonics
        require(isinstance(n, int) and not isinstance(n, bool) and n >= 1,
                "scenario.n_harmonics", n, "an integer >= 1")
        require(n * f0 < fs / 2, "scenario.f0", f0,
                f"n_harmonics * f0 < fs / 2 = {fs / 2:g} Hz (f0 < {fs / 2 / n:g} Hz for "
                f"{n} harmonics at fs = {fs:g} Hz)")
        sec = require_positive("scenario.seconds", self.seconds)
        if self.band is None:
            object.__setattr__(self, "band", min(1.0, sec / 2))
            auto.append("band")
        object.__setattr__(self, "_auto", tuple(auto))
        for name in ("seconds", "measure", "band"):
            require_positive(f"scenario.{name}", getattr(self, name))
        for name in ("taper", "settle", "average"):
            v = float(getattr(self, name))
            require(math.isfinite(v) and v >= 0, f"scenario.{name}", v, "a finite number >= 0")
        require(self.taper + self.band + self.average <= self.seconds, "scenario.seconds",
                self.seconds, f">= taper + band + average = "
                f"{self.taper + self.band + self.average:g} s")
        require(self.measure * f0 >= 1.0, "scenario.measure", self.measure,
                f">= one period 1/f0 = {1 / f0:g} s")

    # ---- sample counts ----------------------------------------------------------------------
    def samples(self, seconds: float) -> int:
        """``round(seconds * fs)``."""
        return int(round(float(seconds) * self.fs))

    @property
    def n_adapt(self) -> int:
        """Adaptation samples (taper included)."""
        return self.samples(self.seconds)

    @property
    def n_taper(self) -> int:
        """Taper samples (the end of the adaptation)."""
        return self.samples(self.taper)

    @property
    def n_settle(self) -> int:
        """Frozen settling samples."""
        return self.samples(self.settle)

    @property
    def n_measure(self) -> int:
        """Frozen measurement samples: the whole periods of ``f0`` nearest ``measure``."""
        return whole_periods(self.measure, self.f0, self.fs)

    @property
    def n_average(self) -> int:
        """Weight-average samples: whole periods nearest ``average`` (0 if ``average`` = 0)."""
        return whole_periods(self.average, self.f0, self.fs) if self.average > 0 else 0

    @property
    def n_band(self) -> int:
        """Band-measurement samples (whole periods nearest ``band``)."""
        return whole_periods(self.band, self.f0, self.fs)

    @property
    def harmonic_frequencies(self) -> list[float]:
        """``k f0`` for the harmonics measured, Hz."""
        return [k * self.f0 for k in range(1, self.n_harmonics + 1)]

    def label(self, k: int) -> str:
        """``"300 Hz"`` for harmonic ``k`` (labels and column names take these)."""
        return f"{k * self.f0:g} Hz"

    def replace(self, **changes: Any) -> Scenario:
        """A validated copy with ``changes``; defaulted fields are derived again."""
        again = {k: None for k in self._auto if k not in changes}
        return replace(self, **again, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Plain-data export."""
        d = asdict(self)
        d.pop("_auto")
        return d
