"""Rig speed and accuracy: wall time per simulated second (one core) and OS vs 4x OS levels.

Prints figures and ratios; never fails.  Usage: ``PYTHONPATH=src python bench/bench_rig.py``.
"""

import time

import numpy as np

from piezoavc.simulation.harmonics import harmonic_amplitudes
from piezoavc.simulation.rig import Rig, RigParams

FS, F0 = 2500.0, 150.0


def levels(e):
    return 20 * np.log10(harmonic_amplitudes(e[-2500:], FS, F0, 4))


def main(seconds: float = 4.0) -> None:
    n = int(seconds * FS)
    k = np.arange(n)
    drives = {"control off": np.zeros(n),
              "stack driven": 0.15 * np.sin(2 * np.pi * F0 * k / FS + 1.0)}
    Rig().run(np.zeros(10))  # compile
    print(f"rig speed ({seconds:g} s simulated, noise on, whole-run kernel and step loop)")
    for os_ in (32, 64, 128, 256):
        r = Rig(RigParams(oversampling=os_))
        t = time.perf_counter()
        r.run(np.zeros(n))
        dt = time.perf_counter() - t
        r = Rig(RigParams(oversampling=os_))
        t = time.perf_counter()
        for v in np.zeros(n // 4):
            r.step(v)
        ds = (time.perf_counter() - t) * 4
        print(f"  OS={os_:4d}: run {dt / seconds:.3f} s per simulated s ({seconds / dt:.1f}x real"
              f" time); step loop {ds / seconds:.3f} s/s ({seconds / ds:.1f}x)")
    print("accuracy (noise off): max |level(OS) - level(4 OS)| at 150..600 Hz, dB")
    for name, u in drives.items():
        for os_ in (32, 64, 128):
            a = levels(Rig(RigParams(oversampling=os_), noise=False).run(u))
            b = levels(Rig(RigParams(oversampling=4 * os_), noise=False).run(u))
            print(f"  {name:13s} OS={os_:4d}: levels {np.round(a, 2)} dBV, "
                  f"max diff {np.max(np.abs(a - b)):.3f} dB")


if __name__ == "__main__":
    main()
