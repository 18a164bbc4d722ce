"""The 3 x 3 platform through PortAudio: the sound-card backend with N outputs and M inputs.

:class:`~piezoavc.realtime.multichannel_backend.SoundDeviceMultiBackend` opens one
full-duplex PortAudio stream (4 inputs: the reference and 3 sensors; 3 outputs) on the JACK
device, whose channels are the server's physical ports: CI's server runs the dummy driver with
4 capture and 4 playback ports (``jackd -d dummy -C 4 -P 4``); with fewer the test skips.
The served platform (``rig serve --jack --platform --peer PortAudio``) wires itself to the
stream's ports.  Shown here: the 3 x 3 path identified through the card (one transport delay
on every pair, the in-process path's shape behind it), then the multiple-error A1 on it
against the measured baseline (the issue's target for a hardware run: 30 dB at f0 on every
sensor).
"""

from __future__ import annotations

import json
import signal

import numpy as np
import pytest

from piezoavc.actuator.platform import Platform
from piezoavc.analysis.harmonics import harmonic_amplitudes
from piezoavc.config.schema import HardwareSection
from piezoavc.control import multichannel as MC
from piezoavc.errors import ParameterError
from piezoavc.realtime import units as U
from piezoavc.realtime.multichannel_backend import (
    MultiBackendPlant,
    SoundDeviceMultiBackend,
    run_loop,
)

from ._served import serve, switch

FS, F0 = 2500.0, 150.0
HW = HardwareSection()
AMP = U.gain(HW.amplifier_gain)  # stack V per DAC V
CARD_V = U.gain(HW.error_conditioner_gain) / U.sensitivity(HW.error_sensitivity)[0]


def _jack_device_channels() -> tuple[int, int]:
    import sounddevice as sd

    from piezoavc.realtime.sounddevice_backend import _find_device

    dev = _find_device(HW.device)
    if dev is None:  # the default devices, which the stream opens
        return (int(sd.query_devices(kind="input")["max_input_channels"]),
                int(sd.query_devices(kind="output")["max_output_channels"]))
    d = sd.query_devices(dev)
    return int(d["max_input_channels"]), int(d["max_output_channels"])


@pytest.fixture(scope="module")
def served(jack_server, tmp_path_factory):
    fs, _ = jack_server
    if fs != FS:
        pytest.skip(f"the JACK server runs at {fs:g} Hz; this test needs {FS:g}")
    n_in, n_out = _jack_device_channels()
    if n_in < 4 or n_out < 3:
        pytest.skip(f"PortAudio's JACK device has {n_in} in / {n_out} out (the server's "
                    "physical ports); a 3 x 3 stream needs 4 / 3: jackd -d dummy -C 4 -P 4")
    d = tmp_path_factory.mktemp("served_platform_pa")
    status = d / "status.json"
    with serve(["--jack", "--platform", "--no-shaker", "--seed", "1", "--peer", "PortAudio"],
               status, what="the served platform (PortAudio peer)") as proc:
        yield proc, json.loads(status.read_text()), d


def test_identify_3x3_and_run_a1_through_a_portaudio_card(served):
    proc, st, d = served
    plat = Platform(fs=FS, f0=F0)
    be = SoundDeviceMultiBackend(HW, fs=FS, error_channels=[2, 3, 4],
                                 command_channels=[1, 2, 3], block=10, latency=30)
    assert (be.n_actuators, be.n_sensors) == (3, 3) and be.backend_name == "sounddevice-multi"
    mp = MultiBackendPlant(be, u_max=plat.u_max / AMP,
                           identification_std=plat.identification_std / AMP)
    n_taps = 64
    through = MC.identify_multipath(mp, n_taps=n_taps + 96, n_samples=8000, seed=3)
    assert mp.counters["missed"] == 0
    here = MC.identify_multipath(plat, n_taps=n_taps, n_samples=8000, seed=3)
    hp = AMP * CARD_V * here.h
    # one transport delay for every pair (the stream's ring latency, PortAudio's buffers and
    # the JACK cycle break): the misfit against the in-process FIR is smallest there
    misfit = np.array([[[np.linalg.norm(through.h[j, i, s:s + n_taps] - hp[j, i])
                         for s in range(97)] for i in range(3)] for j in range(3)])
    delay = misfit.argmin(axis=2)
    err = misfit.min(axis=2) / np.linalg.norm(hp, axis=2)
    print("transport delay per pair, samples:\n", delay, "\nFIR rms relative error:\n",
          np.round(err, 4), "\ndevice latency (in, out) s:", be.device_latency_s)
    assert len(set(delay.ravel().tolist())) == 1 and delay[0, 0] >= be.latency
    assert np.all(err < 0.02), err
    # A1 on the path refined at f0 through the card; the baseline first, then 4 s of control
    path = MC.refine_at_harmonics(through, mp, F0, amplitude=20.0 / AMP)
    switch(proc, d / "status.json", "base", True, signal.SIGUSR1, what="the served platform")
    try:
        base = run_loop(be, None, seconds=2.0)
        ctrl = MC.make_multichannel(path, base["x"][-1250:], n_taps=128,
                                    mu_bar=MC.stable_mu_bar(path, F0, time_constant=0.1))
        on = run_loop(be, ctrl, seconds=4.0)
    finally:
        switch(proc, d / "status.json", "base", False, signal.SIGUSR1,
               what="the served platform")
    n = int(FS)
    a_off = np.array([harmonic_amplitudes(base["e"][-n:, j], FS, F0, 1)[0] for j in range(3)])
    a_on = np.array([harmonic_amplitudes(on["e"][-n:, j], FS, F0, 1)[0] for j in range(3)])
    att = 20 * np.log10(a_off / a_on)
    print("A1 through PortAudio: attenuation at f0 per sensor, dB", np.round(att, 1),
          "late blocks", on["missed"], "xruns", on["xruns"])
    assert not on["diverged"], on["cause"]
    assert np.all(att >= 30.0), att
    assert on["missed"] <= 0.01 * on["e"].shape[0] / be.block


def test_bad_layouts_and_devices_are_refused_in_one_line():
    with pytest.raises(ParameterError, match="error_channels"):
        SoundDeviceMultiBackend(HW, fs=FS, error_channels=[2, 2], command_channels=[1])
    with pytest.raises(ParameterError, match="settle_s"):
        SoundDeviceMultiBackend(HW, fs=FS, error_channels=[2], command_channels=[1],
                                settle_s=5.0)
    # built from [hardware] as the JACK backend (the CLI's --backend sounddevice-multi)
    from piezoavc.realtime.backend import BackendSettings, make_backend

    hw = HW.model_copy(update={"error_channels": [2, 3, 4], "command_channels": [1, 2, 3]})
    be = make_backend("sounddevice-multi", BackendSettings(fs=FS, block=10, hardware=hw))
    assert isinstance(be, SoundDeviceMultiBackend)
    assert (be.n_in_ch, be.n_out_ch, be.n_sensors, be.n_actuators) == (4, 3, 3, 3)
    with pytest.raises(ParameterError, match="for --backend sounddevice-multi"):
        make_backend("sounddevice-multi", BackendSettings(fs=FS, hardware=HW))
