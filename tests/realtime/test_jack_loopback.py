"""A loopback through a real JACK server: calibrated command -> input, latency and gain.

Oracle: a digital wire.  PortAudio's output 1 is connected to its input 2 through the JACK
graph, which carries full scale to full scale: the error must be the command in volts scaled
by ``error_v_per_fs / command_v_per_fs`` (2.5 V out, 4 V in: 1.6, so a calibration that is
not applied, or applied twice, shows), delayed by the backend's latency plus one
JACK period (the feedback loop's cycle break), minus the closed loop's one-sample
convention (the error a command produced is the one the controller adapts with next).
"""

import numpy as np

from piezoavc.config.schema import HardwareSection
from piezoavc.realtime.backend import BackendPlant
from piezoavc.realtime.calibrate import calibrate
from piezoavc.realtime.sounddevice_backend import SoundDeviceBackend

from .conftest import Wiring

LOOSE = {"max_disturbed": 50, "min_fit": 50.0}
"""Calibration bounds for a wire on a loaded machine (late blocks play zeros, never shift)."""

def test_loopback_calibrated_command_comes_back_with_the_latency_and_gain(wired_card, rng):
    hw, be, period = wired_card
    fs = be.fs
    plant = BackendPlant(be, u_max=2.5, identification_std=0.3)
    u = np.clip(rng.normal(0.0, 0.3, int(fs)), -0.9, 0.9)  # 1 s
    y = plant.run(u)
    expected = be.latency + period - 1
    xc = [float(np.dot(y[k:], u[:u.size - k])) for k in range(3 * expected)]
    lag = int(np.argmax(np.abs(xc)))
    assert lag == expected, (lag, expected)
    g_wire = hw.error_v_per_fs / hw.command_v_per_fs
    back, sent = y[lag:], u[:u.size - lag]
    ok = np.abs(back - g_wire * sent) <= 1e-6 * 4.0  # float32 through the server
    # a sample that is not the scaled command is a late one the card played as zero
    # (a loaded machine); it never shifts the stream
    assert np.all(back[~ok] == 0.0)
    assert ok.mean() > 0.98, ok.mean()
    if (~ok).any():
        assert plant.counters["missed"] > 0
    gain = float(np.dot(back[ok], sent[ok]) / np.dot(sent[ok], sent[ok]))
    assert abs(gain / g_wire - 1.0) < 1e-6, gain
    # the calibration through the same loopback: the same latency and gain
    # (bounds loose for a loaded machine's late blocks: the latency is tested here, the
    # checks in test_bench.py)
    res = calibrate(plant, f0=fs / 20, n_harmonics=2, n_samples=int(fs), **LOOSE)
    assert res["latency_samples"] == expected
    assert abs(res["gain"] / g_wire - 1.0) < 1e-2
    assert res["noise_floor"]["error_rms_v"] < 1e-6  # a wire in a dummy graph is silent


def test_resampling_backend_keeps_the_level_in_band_and_adds_its_filter_delay(jack_server):
    from piezoavc.analysis.harmonics import harmonic_amplitudes
    from piezoavc.realtime.sounddevice_backend import RESAMPLE_TAPS_PER_R

    card, period = jack_server
    fs = card / 2  # controllers at half the card's rate: R = 2
    hw = HardwareSection(card_rate=card, command_v_per_fs=2.0, error_v_per_fs=2.0,
                         command_limit=2.0)
    be = SoundDeviceBackend(hw, fs=fs, block=5, latency=15)
    wire = Wiring(out=0, inp=1)
    try:
        plant = BackendPlant(be, u_max=2.0)
        f = fs / 10  # 10 samples a period, whole periods in the record
        n = int(fs)
        u = 0.5 * np.sin(2 * np.pi * f * np.arange(n) / fs)
        # the filters' level, on a play the real-time loop kept whole: a play with an xrun
        # or a missed block (a loaded machine; CI measured 0.482 once) is played again
        for _ in range(3):
            y = plant.run(u)
            if plant.counters["xruns"] == 0 and plant.counters["missed"] == 0:
                break
        assert plant.counters["xruns"] == 0 and plant.counters["missed"] == 0, plant.counters
        a = harmonic_amplitudes(y[n // 2:], fs, f, 1)[0]
        assert abs(a / 0.5 - 1.0) < 0.01, a  # the level at 0.2 fs/2 passes both filters
        res = calibrate(plant, f0=fs / 25, n_harmonics=3, n_samples=n, **LOOSE)
        # each linear-phase filter delays (N - 1) / 2 card samples = TAPS_PER_R / 2 samples
        want = be.latency + period // 2 + RESAMPLE_TAPS_PER_R - 1
        assert abs(res["latency_samples"] - want) <= 1, (res["latency_samples"], want)
    finally:
        wire.close()
