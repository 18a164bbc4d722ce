"""Controllers at a card's rate (48 kHz) or resampled to about 2.5 kHz (docs §15.4).

Per control sample: A1's step with a secondary-path FIR of the same duration (79 ms, the
path identified through JACK at 2.5 kHz has 198 taps) at 2.5 kHz and at 48 kHz, and the
sound-card backend's resampling (decimation of two inputs, interpolation of the command) per
block at R = 20.  Prints the per-sample costs and the share of one core each needs.
"""

import numpy as np
from _timing import best_of

from piezoavc.control.base import Design, get_controller
from piezoavc.control.path import PathModel

DURATION_S = 198 / 2500.0
N = 20_000


def a1_cost(fs: float) -> tuple[float, int]:
    taps = int(round(DURATION_S * fs))
    n = np.arange(taps)
    h = np.exp(-n / (taps / 8)) * np.sin(2 * np.pi * 150 * n / fs)
    h[: int(0.0168 * fs)] = 0.0  # the measured round trip, 16.8 ms
    c = get_controller("A1")(Design(f0=150.0, fs=fs, n_harmonics=4,
                                    path=PathModel.from_fir(h, fs)), mu=0.01)
    x = np.sin(0.3 * np.arange(N))
    for k in range(2000):
        c.step(float(x[k]), 0.0)

    def run():
        for k in range(N):
            c.step(float(x[k]), 1e-3)

    t, _ = best_of(run)
    return t / N, taps


def resample_cost(R: int = 20, block: int = 10) -> float:
    from scipy.signal import firwin, lfilter

    from piezoavc.realtime.sounddevice_backend import RESAMPLE_TAPS_PER_R

    fs = 2400.0
    fir = firwin(RESAMPLE_TAPS_PER_R * R + 1, 0.45 * fs, fs=R * fs)
    zi_in, zi_out = np.zeros((fir.size - 1, 2)), np.zeros(fir.size - 1)
    blk = np.random.default_rng(0).normal(size=(block * R, 2))
    u = np.zeros(block * R)

    def run():
        nonlocal zi_in, zi_out
        for _ in range(500):
            y, zi_in = lfilter(fir, 1.0, blk, axis=0, zi=zi_in)
            y = y[R - 1::R]
            u[::R] = 1.0
            _, zi_out = lfilter(fir, 1.0, u, zi=zi_out)

    t, _ = best_of(run)
    return t / 500 / block


if __name__ == "__main__":
    for fs in (2500.0, 48000.0):
        dt, taps = a1_cost(fs)
        print(f"A1 at {fs:g} Hz ({taps} path taps): {dt * 1e6:.2f} us/sample = "
              f"{100 * dt * fs:.1f} % of one core")
    r = resample_cost()
    print(f"resampling 48 kHz <-> 2.4 kHz (R = 20): {r * 1e6:.2f} us per control sample = "
          f"{100 * r * 2400:.2f} % of one core")
