"""AC coupling in software: the inputs' first-order DC blocker ([hardware] dc_block_hz).

Oracles: the blocker's recurrence written out in plain numpy, the RC high-pass it models,
and a real JACK loopback carrying a command with a DC offset.
"""

import math

import numpy as np
import pytest

from piezoavc.config.schema import HardwareSection
from piezoavc.errors import ParameterError
from piezoavc.realtime.sounddevice_backend import SoundDeviceBackend, dc_blocker


def test_blocker_is_the_rc_high_pass_recurrence(rng):
    from scipy.signal import freqz, lfilter

    fs, fc = 2500.0, 2.0
    b, a = dc_blocker(fc, fs)
    x = rng.normal(size=2000) + 3.0
    y_ref = np.zeros_like(x)
    p = math.exp(-2 * math.pi * fc / fs)
    g = (1 + p) / 2
    prev_x = prev_y = 0.0
    for n, xn in enumerate(x):  # y[n] = g (x[n] - x[n-1]) + p y[n-1]
        prev_y = g * (xn - prev_x) + p * prev_y
        prev_x = xn
        y_ref[n] = prev_y
    # in blocks with the state carried, as the backend reads
    zi = np.zeros(1)
    parts = []
    for k in range(0, x.size, 37):
        yk, zi = lfilter(b, a, x[k:k + 37], zi=zi)
        parts.append(yk)
    np.testing.assert_allclose(np.concatenate(parts), y_ref, rtol=0, atol=1e-12)
    f = np.array([20.0, 150.0, 600.0])
    _, h = freqz(b, a, worN=f, fs=fs)
    np.testing.assert_allclose(np.abs(h), 1 / np.sqrt(1 + (fc / f) ** 2), rtol=1e-4)
    assert abs(freqz(b, a, worN=[0.0], fs=fs)[1][0]) < 1e-12  # no DC


def test_corner_must_be_well_below_the_band():
    with pytest.raises(ParameterError, match=r"hardware\.dc_block_hz=100 is invalid"):
        SoundDeviceBackend(HardwareSection(dc_block_hz=100.0), fs=2500.0)


def test_loopback_offset_is_blocked_and_the_line_passes(jack_server):
    from piezoavc.analysis.harmonics import harmonic_amplitudes
    from piezoavc.realtime.backend import BackendPlant

    from .conftest import Wiring

    fs, _ = jack_server
    hw = HardwareSection(reference_channel=1, error_channel=2, command_channel=1,
                         command_v_per_fs=2.5, error_v_per_fs=2.5, command_limit=2.5,
                         dc_block_hz=2.0)
    be = SoundDeviceBackend(hw, fs=fs, block=8, latency=21)
    wire = Wiring(out=0, inp=1)
    try:
        plant = BackendPlant(be, u_max=2.5)
        n = int(3 * fs)
        f0 = fs / 25  # whole periods
        u = 0.5 + 0.3 * np.sin(2 * np.pi * f0 * np.arange(n) / fs)
        y = plant.run(u)
        tail = y[int(2 * fs):]  # after 2 s, ~25 time constants of the 2 Hz corner
        assert abs(float(tail.mean())) < 1e-3  # the 0.5 V offset is gone
        a1 = harmonic_amplitudes(tail, fs, f0, 1)[0]
        assert a1 == pytest.approx(0.3 / math.sqrt(1 + (2.0 / f0) ** 2), rel=2e-2)
    finally:
        wire.close()
