"""The 3 x 3 platform through a real JACK server: served in its own process, reached by the
multichannel JACK backend (issue 22, the hardware path).

The platform (3 stacks, 3 co-located accelerometers) runs as
:class:`~piezoavc.realtime.served_platform.PlatformServer` in a subprocess; this process
opens :class:`~piezoavc.realtime.multichannel_backend.JackMultiBackend` (3 outputs, 4
inputs) against it.  Oracles, all computed here: the same identification functions on the
platform in this process (no server), with the card's scales (amplifier, accelerometer,
conditioner) applied and the transport delay (the backend's latency plus one JACK period:
the cycle break of a loop through two clients) added.  Without a server: the backend's
plant adapter against a known FIR matrix behind the backend timing contract, and the
channel maps' checks.
"""

import json
import signal

import numpy as np
import pytest

from piezoavc.actuator.platform import Platform
from piezoavc.analysis.harmonics import harmonic_amplitudes
from piezoavc.config.schema import HardwareSection
from piezoavc.control import multichannel as MC
from piezoavc.control.harmonic import make_multi_h
from piezoavc.control.path import identify_path
from piezoavc.errors import ParameterError
from piezoavc.realtime import units as U
from piezoavc.realtime.calibrate import _delay
from piezoavc.realtime.multichannel_backend import (
    JackMultiBackend,
    MultiBackendPlant,
    calibrate_channels,
    run_loop,
)

from ._served import serve, switch

FS, F0 = 2500.0, 150.0
HW = HardwareSection()
AMP = U.gain(HW.amplifier_gain)  # stack V per DAC V
# card V per m/s^2: conditioner gain over the accelerometer's m/s^2 per sensor V
CARD_V = U.gain(HW.error_conditioner_gain) / U.sensitivity(HW.error_sensitivity)[0]

SERVE = ["--jack", "--platform", "--no-shaker", "--seed", "1"]
"""The command that serves the platform (``rig serve --jack --platform``): the default
platform over the paper preset's [hardware] (the schema's defaults, ``HW`` here), base motion
off, SIGUSR1 switches it."""


@pytest.fixture(scope="module")
def served(jack_server, tmp_path_factory):
    """The served default platform, base motion off; yields (process, status, folder)."""
    fs, _ = jack_server
    if fs != FS:
        pytest.skip(f"the JACK server runs at {fs:g} Hz; these tests need {FS:g} "
                    "(jackd -d dummy -r 2500 -p 10)")
    d = tmp_path_factory.mktemp("served_platform")
    status = d / "status.json"
    with serve(SERVE, status, what="the served platform") as proc:
        yield proc, json.loads(status.read_text()), d


class _Pair:
    """Stack ``i`` -> sensor ``j`` of the in-process platform in the card's units (DAC V in,
    card V out): the oracle of a :class:`ChannelPair` through the server."""

    def __init__(self, platform, i, j):
        self.p, self.i, self.j = platform, i, j
        self.fs = platform.fs
        self.u_max = platform.u_max / AMP
        self.identification_std = platform.identification_std / AMP
        self.identification_clip = min(3 * self.identification_std, self.u_max)

    def quiet(self, *, seed=0):
        return _Pair(self.p.quiet(seed=seed), self.i, self.j)

    def run(self, u):
        U_ = np.zeros((np.size(u), self.p.n_actuators))
        U_[:, self.i] = AMP * np.asarray(u, dtype=float).ravel()
        return CARD_V * self.p.run(U_)[:, self.j]


def _base(proc, d, on: bool):
    """Switch the served platform's base motion to ``on`` (SIGUSR1 toggles it)."""
    switch(proc, d / "status.json", "base", on, signal.SIGUSR1, what="the served platform")


def _response(h, f):
    """FIR matrix ``h`` (M, N, L) at ``f`` (Hz): (len(f), M, N), ``sum_l h(l) e^{-j w l T}``."""
    z = np.exp(-2j * np.pi * np.outer(f, np.arange(h.shape[-1])) / FS)
    return np.einsum("fl,mnl->fmn", z, h)


class _FirBackend:
    """An in-memory N x M backend with a known FIR matrix ``h`` (M, N, L) behind it and the
    backend timing contract: the commands of block ``j`` play from sample ``jB + latency``,
    the ADC sample ``n`` holds the response to the commands up to ``n - 1``."""

    paced = False

    def __init__(self, h, *, block=10, latency=30):
        self.h, self.block, self.latency, self.fs = h, block, latency, FS
        self.n_sensors, self.n_actuators = h.shape[:2]
        self.missed = self.xruns = 0

    def start(self):
        self.c = [np.zeros((self.latency, self.n_actuators))]
        self.j = 0

    def read(self):
        c = np.concatenate(self.c)
        B, L = self.block, self.h.shape[2]
        e = np.zeros((B, self.n_sensors))
        for k in range(B):
            n = self.j * B + k
            for lag in range(L):
                if 0 <= n - 1 - lag < c.shape[0]:
                    e[k] += self.h[:, :, lag] @ c[n - 1 - lag]
        self.j += 1
        return np.zeros(B), e

    def write(self, u):
        self.c.append(np.asarray(u, dtype=float))

    def stop(self):
        pass


def test_the_backend_plant_holds_the_latency_and_the_loop_convention():
    # oracle: a known FIR matrix behind the timing contract; identify_multipath through the
    # plant adapter returns it delayed by the latency exactly (noise-free: to rounding)
    rng = np.random.default_rng(5)
    h = rng.normal(size=(2, 3, 6))
    be = _FirBackend(h)
    got = MC.identify_multipath(MultiBackendPlant(be, u_max=1.0, identification_std=0.2),
                                n_taps=40, n_samples=1500, seed=1).h
    want = np.zeros_like(got)
    want[:, :, be.latency:be.latency + 6] = h
    assert np.max(np.abs(got - want)) < 1e-9 * np.max(np.abs(h))


@pytest.mark.parametrize(("kw", "field"), [
    (dict(error_channels=[1, 2], command_channels=[1]), "reference_channel="),
    (dict(error_channels=[2, 2], command_channels=[1]), "error_channels="),
    (dict(error_channels=[2], command_channels=[0]), "command_channels="),
    (dict(error_channels=[2], command_channels=[1], block=0), "block=")])
def test_bad_channel_maps_name_the_field(kw, field):
    with pytest.raises(ParameterError, match=field):
        JackMultiBackend(HW, fs=FS, **kw)


def test_calibrate_per_channel_identify_3x3_and_run_a1_and_h_through_jack(served):
    proc, st, d = served
    period = st["period"]
    assert (st["n_actuators"], st["n_sensors"]) == (3, 3) and st["base"] is False
    assert st["latency_samples"] == [D + period for D in st["platform_delay_samples"]]
    plat = Platform(fs=FS, f0=F0)
    be = JackMultiBackend(HW, fs=FS, error_channels=[2, 3, 4], command_channels=[1, 2, 3])
    transport = be.latency + period
    pairs = MC.decentralised_pairs(plat.stacks_xy, plat.sensors_xy)
    assert pairs.tolist() == [0, 1, 2]  # co-located sensors

    # 1. per-channel calibration (calibrate on each stack and its sensor)
    cals = calibrate_channels(be, pairs, f0=F0, u_max=plat.u_max / AMP,
                              identification_std=plat.identification_std / AMP,
                              n_harmonics=3)
    f = F0 * np.arange(1, 4)
    print("\nstack sensor peak(oracle) latency(oracle) |H| through / in process at 1..3 f0, "
          "phase difference deg")
    for c in cals:
        i, j = c["actuator"], c["sensor"]
        assert c["late_blocks"] == 0 and c["noise_floor"]["error_lines"] == []
        n_taps = len(c["_h"])
        ref = identify_path(_Pair(plat, i, j), n_taps=n_taps, n_samples=10_000 // 3, f0=F0,
                            n_harmonics=3, seed=0)
        peak = int(np.argmax(np.abs(ref.h)))
        H_in = ref.response(f) * np.exp(-2j * np.pi * f * transport / FS)
        H_be = np.asarray(c["magnitude"]) * np.exp(1j * np.radians(c["phase_deg"]))
        ratio = np.abs(H_be) / np.abs(H_in)
        dphi = np.degrees(np.angle(H_be / H_in))
        print(i, j, c["peak_tap"], f"({peak + transport})", c["latency_samples"],
              f"({_delay(ref, F0, 3) + transport})",
              np.round(ratio, 4), np.round(dphi, 2))
        # the FIR's peak is the in-process peak moved by the transport, exactly, and so is
        # the A2-d delay calibrate reports (on this acceleration path it is the gain-delay
        # fit at the harmonics, 19 samples before the peak: the path's phase is not a delay's)
        assert c["peak_tap"] == peak + transport
        assert c["latency_samples"] == _delay(ref, F0, 3) + transport
        # gains at the harmonics: within 5 % and 3 deg of the in-process path's
        assert np.all(np.abs(ratio - 1) < 0.05) and np.all(np.abs(dphi) < 3.0), (ratio, dphi)

    # 2. the 3 x 3 path through the backend (identify_multipath on the backend as a plant)
    n_taps, n_samples, seed = 64, 20_000, 3
    mp = MultiBackendPlant(be, u_max=plat.u_max / AMP,
                           identification_std=plat.identification_std / AMP)
    through = MC.identify_multipath(mp, n_taps=n_taps + transport + 24, n_samples=n_samples,
                                    seed=seed)
    assert mp.counters["missed"] == 0
    here = MC.identify_multipath(plat, n_taps=n_taps, n_samples=n_samples, seed=seed)
    g = AMP * CARD_V  # the card's scales: (card V / DAC V) per ((m/s^2) / stack V)
    hb, hp = through.h, g * here.h
    # the FIRs align at the transport delay: the misfit is smallest there
    misfit = [np.linalg.norm(hb[:, :, s:s + n_taps] - hp) for s in range(transport + 20)]
    assert int(np.argmin(misfit)) == transport
    fir_err = np.linalg.norm(hb[:, :, transport:transport + n_taps] - hp, axis=2) / \
        np.linalg.norm(hp, axis=2)
    H_be = _response(hb, [F0])[0]
    H_in = _response(hp, [F0])[0] * np.exp(-2j * np.pi * F0 * transport / FS)
    own = np.abs(np.diagonal(H_in))  # each stack's response at its own sensor
    err_f0 = np.abs(H_be - H_in) / np.abs(H_in)
    err_f0_own = np.abs(H_be - H_in) / own[None, :]
    print("FIR rms relative error per pair (sensor x stack):\n", np.round(fir_err, 4))
    print("relative error at f0 per pair:\n", np.round(err_f0, 3))
    print("error at f0 re the stack's own |H(f0)|:\n", np.round(err_f0_own, 3))
    print("|H(f0)| in process, card V/V:\n", np.round(np.abs(H_in), 4))
    # the whole FIR within 1 % rms per pair; at f0 (where the acceleration path is small
    # next to its peak, so the sensor noise weighs most) within 10 % of each stack's own
    # response
    assert np.all(fir_err < 0.01), fir_err
    assert np.all(err_f0_own < 0.10), err_f0_own
    # the taps before the transport delay hold noise only: below 2 % of each stack's own
    # pair (rms over the taps; measured 0.4 - 1.1 %)
    lead = np.linalg.norm(hb[:, :, :transport], axis=2) / \
        np.linalg.norm(np.diagonal(hp).T, axis=1)[None, :]
    print("taps before the transport delay re the stack's own FIR:\n", np.round(lead, 4))
    assert np.all(lead < 0.02), lead

    # 3. multichannel A1 through the backend on that path (refined at f0 through the backend,
    # as simulate_platform does in process): the base motion on, the baseline measured
    # first, then 5 s of control; the last second against the baseline's last second
    path = MC.refine_at_harmonics(through, mp, F0, amplitude=20.0 / AMP)
    _base(proc, d, True)
    try:
        base = run_loop(be, None, seconds=2.0)
        ctrl = MC.make_multichannel(path, base["x"][-1250:], n_taps=128,
                                    mu_bar=MC.stable_mu_bar(path, F0, time_constant=0.1))
        on = run_loop(be, ctrl, seconds=5.0)
    finally:
        _base(proc, d, False)
    n = int(FS)
    a_off = np.array([harmonic_amplitudes(base["e"][-n:, j], FS, F0, 1)[0] for j in range(3)])
    a_on = np.array([harmonic_amplitudes(on["e"][-n:, j], FS, F0, 1)[0] for j in range(3)])
    att = 20 * np.log10(a_off / a_on)
    print("A1 through JACK: attenuation at f0 per sensor, dB", np.round(att, 1),
          "baseline V", np.round(a_off, 3), "late blocks", on["missed"], "xruns", on["xruns"],
          "peak command V", round(float(np.max(np.abs(on["u"]))), 2))
    # the reference port carries the base drive (1 V amplitude); the baseline is the
    # in-process platform's control-off line at f0 in card V (within 1 %)
    assert abs(harmonic_amplitudes(base["x"][-n:], FS, F0, 1)[0] - 1.0) < 1e-3
    e_off = CARD_V * Platform(fs=FS, f0=F0, seed=1).run(np.zeros((2 * n, 3)))[n:]
    want = np.array([harmonic_amplitudes(e_off[:, j], FS, F0, 1)[0] for j in range(3)])
    assert np.all(np.abs(a_off / want - 1) < 0.01), (a_off, want)
    assert np.all(att >= 30.0), att
    assert on["missed"] <= 0.01 * on["e"].shape[0] / be.block, on["missed"]
    assert float(np.max(np.abs(on["u"]))) < HW.command_v_per_fs  # never clipped by the card

    # 4. multichannel H through the backend for 60 s (issue 22): the single-axis H's schedule
    # on every stack and sensor (MultiHarmonic: its block Jacobian identified in the loop,
    # perturbations of 1/200 of the range), streaming in the backend's loop; f0 of every
    # sensor over the last second against the baseline's last second
    lim = plat.u_max / AMP
    h_ctrl = make_multi_h(3, 3, f0=F0, fs=FS, n_harmonics=3, u_max=lim, min_step=lim / 200)
    _base(proc, d, True)
    try:
        h_on = run_loop(be, h_ctrl, seconds=60.0)
    finally:
        _base(proc, d, False)
    levels = np.array([[harmonic_amplitudes(h_on["e"][-n:, j], FS, F0, 3)[m] for m in range(3)]
                       for j in range(3)])
    ref_lv = np.array([[harmonic_amplitudes(base["e"][-n:, j], FS, F0, 3)[m] for m in range(3)]
                       for j in range(3)])
    h_att = 20 * np.log10(ref_lv / levels)
    print("H through JACK, 60 s: attenuation per sensor at f0, 2f0, 3f0, dB\n",
          np.round(h_att, 1), h_ctrl, "late blocks", h_on["missed"], "xruns", h_on["xruns"])
    assert not h_on["diverged"], (h_on["sample"], h_on["cause"])
    assert h_ctrl.n_identifications >= 1 and h_ctrl.n_updates >= 10
    assert np.all(h_att[:, 0] >= 30.0), h_att
    assert float(np.max(np.abs(h_on["u"]))) < HW.command_v_per_fs
