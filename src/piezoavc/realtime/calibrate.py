"""Calibration and secondary-path identification through any backend (docs/hardware.md).

Both drive a :class:`~piezoavc.realtime.backend.BackendPlant` (a backend as a loop plant)
with the function the simulation uses,
:func:`~piezoavc.control.secondary_path.identify_path`, so a path identified on hardware is
the same kind of :class:`~piezoavc.control.path.PathModel` the controllers are built from in
simulation, with the backend's latency and the card's round trip inside it.

:func:`calibrate` measures:

* the **round-trip latency** in samples: the whole-sample delay ``D`` of the real gain and
  delay ``G z^-D`` that match the identified path at the harmonics of ``f0``
  (:meth:`PathModel.gain_delay`, the A2-d model; on a loopback cable ``D`` is the peak tap).
  The harmonics fix ``D`` only modulo ``P = fs / gcd(f0, fs)`` samples (50 at 150 Hz and
  2.5 kHz); of those candidates the one nearest the FIR's peak tap is taken;
  ``D`` counts from the command computed for sample ``n`` to the error sample it first
  changes, minus one (the closed loop's convention: ``D = 0`` is a per-sample loop);
* the **channel gains**: the path's magnitude and phase at the harmonics (error V per
  command V; 1 at 0 deg on a loopback of a calibrated card) and ``G``;
* the **noise floor** of both inputs with the command at zero: rms (V) and the median
  amplitude density (V/sqrt(Hz)).
"""

from __future__ import annotations

import math
from fractions import Fraction
from typing import Any

import numpy as np

from piezoavc.realtime.backend import BackendPlant

__all__ = ["calibrate", "identify_through", "noise_floor"]


def noise_floor(plant: BackendPlant, seconds: float = 0.5) -> dict[str, Any]:
    """Inputs with the command at zero: rms (V) and median amplitude density (V/sqrt(Hz))."""
    from scipy.signal import welch

    n = max(256, int(round(seconds * plant.fs)))
    e, x = plant.run(np.zeros(n), return_reference=True)
    out: dict[str, Any] = {"seconds": n / plant.fs}
    for name, v in (("error", e), ("reference", x)):
        _, p = welch(v - v.mean(), fs=plant.fs, nperseg=min(256, v.size))
        out[f"{name}_rms_v"] = float(np.sqrt(np.mean((v - v.mean()) ** 2)))
        out[f"{name}_mean_v"] = float(v.mean())
        out[f"{name}_density_v_per_rthz"] = float(np.sqrt(np.median(p)))
    return out


def identify_through(plant: BackendPlant, *, f0: float, n_harmonics: int, n_taps: int,
                     n_samples: int, seed: int = 0):
    """The secondary path through the backend (identify_path on the backend plant)."""
    from piezoavc.control.secondary_path import identify_path

    path = identify_path(plant, n_taps=n_taps, n_samples=n_samples, f0=f0,
                         n_harmonics=n_harmonics, seed=seed)
    path.info.update({"backend": repr(plant.backend), "backend_latency": plant.backend.latency,
                      "block": plant.backend.block, "late_blocks": plant.counters["missed"],
                      "xruns": plant.counters["xruns"]})
    return path


def calibrate(plant: BackendPlant, *, f0: float, n_harmonics: int = 4, n_taps: int | None = None,
              n_samples: int = 10_000, seed: int = 0) -> dict[str, Any]:
    """Latency, channel gains and noise floor through ``plant`` (module docstring).

    The returned dict holds the identified FIR under ``"_h"`` (for a figure; not a result).
    """
    be = plant.backend
    taps = n_taps if n_taps is not None else be.latency + 4 * be.block + 128
    floor = noise_floor(plant.quiet(seed=seed))  # the disturbance off, as for the path
    path = identify_through(plant, f0=f0, n_harmonics=n_harmonics, n_taps=taps,
                            n_samples=n_samples, seed=seed)
    g, d = path.gain_delay(f0, n_harmonics)
    peak = int(np.argmax(np.abs(path.h)))
    ratio = Fraction(plant.fs).limit_denominator(10**6) / Fraction(f0).limit_denominator(10**6)
    period = int(ratio.numerator)  # samples after which every harmonic's phase repeats
    d = int(d + period * round((peak - d) / period))
    return {
        "fs": plant.fs, "f0": f0, "block": be.block, "backend_latency": be.latency,
        "latency_samples": int(d), "peak_tap": peak, "gain": float(g),
        "harmonics_hz": [k * f0 for k in range(1, len(path.info["magnitude"]) + 1)],
        "magnitude": path.info["magnitude"], "phase_deg": path.info["phase_deg"],
        "fit_percent": path.info["fit_percent"], "excitation_std_v": path.info["std"],
        "noise_floor": floor, "late_blocks": path.info["late_blocks"],
        "xruns": path.info["xruns"], "backend": repr(be),
        "device_latency_s": list(getattr(be, "device_latency_s", None) or []),
        "round_trip_s": (d + 1) / plant.fs if math.isfinite(d) else float("nan"),
        "_h": path.h.tolist(),
    }
