"""The multichannel controllers at N = M = 1 are the single-axis A1, A2 and H (issue 22, "1 x 1").

The platform needs at least three stacks (rigid-body kinematics), so the 1 x 1 check drives
the multichannel controller (:class:`MultiFxLMS`, its compiled :func:`mfx_step`) with one
actuator and one sensor on the single-axis paper plant (:class:`DisturbedPlant`) and
compares it with the single-axis compiled A1 loop (:class:`ClosedLoop` over
:func:`piezoavc.control._kernels.fx_step`) with the same fixed step: the commands and the
errors are equal bit for bit.  The multichannel step size is fixed per actuator (a
normalised ``mu_bar / (n_W mean r^2)`` set once, :func:`normalised_mu`); the single-axis A1's
default normalises per sample by the running ``|r|^2``, so the comparison is against its
``normalised=False`` form, the same update.  A2: the same FxLMS behind an acceleration
generator bank of the single-axis generator.  H: :class:`MultiHarmonic` with one actuator
and one sensor (the platform's H, :func:`~piezoavc.control._kernels.h_step` with its channel
counts) against the single-axis :class:`HarmonicController` in its compiled loop.
"""

from __future__ import annotations

import numpy as np
import pytest

from piezoavc.control import multichannel as MC
from piezoavc.control.fxlms import FxLMS, FxLMSParams, harmonic_generator, reference_filter
from piezoavc.control.harmonic import HarmonicController, HarmonicParams, MultiHarmonic
from piezoavc.control.path import PathModel, normalised_step
from piezoavc.simulation.plant import DisturbedPlant, Plant
from piezoavc.simulation.runner import ClosedLoop

X0 = 1e-6  # base displacement amplitude, m


def _streamed(multi, f0, fs, n):
    """The multichannel controller's streaming step on the single-axis paper plant, one
    sample at a time: the reference, the commands and the errors."""
    dp = DisturbedPlant(Plant.paper(fs=fs), f0=f0, x0=X0)
    x = dp.reference(n)
    u = np.zeros(n)
    e = np.zeros(n)
    err = 0.0
    for k in range(n):
        u[k] = multi.step(x[k], np.array([err]))[0]
        err = e[k] = dp.step(u[k])
    return x, u, e


@pytest.mark.parametrize("f0, fs, n_w, n_h, shrink, u_max", [
    (150.0, 2500.0, 128, 100, 0.0, np.inf),
    (97.0, 5000.0, 100, 120, 1e-4, np.inf),
    (150.0, 2500.0, 128, 100, 0.0, 32.0)])  # binds (docs §10.9): the free run needs 38 V
def test_one_by_one_multichannel_is_the_single_axis_a1(f0, fs, n_w, n_h, shrink, u_max, rng):
    plant = Plant.paper(fs=fs)
    h = plant.linear_fir(n_h)
    h = h + 5e-4 * np.max(np.abs(h)) * rng.standard_normal(n_h)  # every tap matters
    n = 10_000
    probe = DisturbedPlant(Plant.paper(fs=fs), f0=f0, x0=X0)
    x = probe.reference(n)
    # the step by the single-axis rule with its stability caps (docs §10.3.2)
    mu_bar = normalised_step(PathModel.from_fir(h, fs), f0, fs=fs, time_constant=0.05)[0]
    mu = float(MC.normalised_mu(h[None, None], x[:2000], n_taps=n_w, mu_bar=mu_bar)[0])
    leak = shrink / mu  # leakage gamma with a per-update shrink mu gamma = shrink
    single = FxLMS(h, FxLMSParams(n_taps=n_w, mu=mu, leak=leak, normalised=False,
                                  u_max=u_max), name="A1")
    u1, e1 = ClosedLoop(DisturbedPlant(Plant.paper(fs=fs), f0=f0, x0=X0), single).run(
        n, compiled=True)
    multi = MC.MultiFxLMS(h[None, None], np.array([mu]), n_taps=n_w, leak=leak, fs=fs,
                          v_max=u_max)
    xr, u2, e2 = _streamed(multi, f0, fs, n)
    # it controls (the comparison is not of two idle loops) ...
    c = np.exp(-2j * np.pi * f0 * np.arange(2000) / fs)
    print(f"f0 line: {20 * np.log10(abs(e1[:2000] @ c) / abs(e1[-2000:] @ c)):.1f} dB down")
    # (at a binding range less: the command is held below what cancellation needs)
    assert abs(e1[-2000:] @ c) < (0.3 if np.isinf(u_max) else 0.7) * abs(e1[:2000] @ c)
    # ... and the two are the same loop, bit for bit
    assert np.array_equal(xr, x)
    assert np.array_equal(u1, u2), float(np.max(np.abs(u1 - u2)))
    assert np.array_equal(e1, e2)
    assert np.array_equal(single.weights, multi.w[0])
    assert single.n_saturated == int(multi.n_saturated[0])
    assert (single.n_saturated > 0) == np.isfinite(u_max)


@pytest.mark.parametrize("f0, fs, n_w, n_h, u_g", [(150.0, 2500.0, 128, 100, 36.0),
                                                   (97.0, 5000.0, 100, 120, 50.0)])
def test_one_by_one_multichannel_a2_is_the_single_axis_a2(f0, fs, n_w, n_h, u_g, rng):
    """A2 at N = M = 1: the multichannel FxLMS on an acceleration generator bank of the
    single-axis A2's own generator (the free stack's acceleration, scaled and shaped by the
    same sections) is the single-axis A2 (generator inside ``fx_step``), bit for bit."""
    plant = Plant.paper(fs=fs)
    h = plant.linear_fir(n_h)
    h = h + 5e-4 * np.max(np.abs(h)) * rng.standard_normal(n_h)
    gen, amps = harmonic_generator(plant.actuator, fs=fs, f0=f0, u_g=u_g, n_harmonics=3)
    sos = reference_filter(amps, PathModel.from_fir(h, fs), f0=f0, fs=fs)
    scale = 1.0 / amps[0]
    n = 10_000
    x = DisturbedPlant(Plant.paper(fs=fs), f0=f0, x0=X0).reference(n)
    par = np.zeros((1, MC._PAR))
    par[0, :3] = (u_g, scale, sos.shape[0])
    for k, (b0, b1, b2, _, a1, a2) in enumerate(sos):
        par[0, 3 + 5 * k: 8 + 5 * k] = (b0, b1, b2, a1, a2)
    bank = MC.StackBank.of_stack_plant(gen, MC.BANK_ACCEL, par)
    xr = bank.copy().run(x[:2000])
    mu = float(MC.normalised_mu(h[None, None], xr, n_taps=n_w, mu_bar=0.002)[0])
    single = FxLMS(h, FxLMSParams(n_taps=n_w, mu=mu, normalised=False), name="A2",
                   generator=gen.copy(), generator_gain=u_g, generator_scale=scale,
                   generator_sos=sos)
    u1, e1 = ClosedLoop(DisturbedPlant(Plant.paper(fs=fs), f0=f0, x0=X0), single).run(
        n, compiled=True)
    multi = MC.MultiFxLMS(h[None, None], np.array([mu]), n_taps=n_w, fs=fs, front=bank,
                          name="A2")
    _, u2, e2 = _streamed(multi, f0, fs, n)
    c = np.exp(-2j * np.pi * f0 * np.arange(2000) / fs)
    down = 20 * np.log10(abs(e1[:2000] @ c) / abs(e1[-2000:] @ c))
    print(f"A2 1x1: f0 line {down:.1f} dB down")
    assert down > 6.0  # it controls (not two idle loops) ...
    assert np.array_equal(u1, u2), float(np.max(np.abs(u1 - u2)))  # ... as the same loop
    assert np.array_equal(e1, e2)
    assert np.array_equal(single.weights, multi.w[0])


@pytest.mark.parametrize("f0, fs, opts", [
    (150.0, 2500.0, dict(alpha=0.25, u_max=32.0)),  # the range binds (38 V free)
    # continuous oscillator, a reference 0.3 % off: the frequency estimator restarts and tracks
    (97.0, 5000.0, dict(f0=97.0 * 1.003, fs=5000.0, alpha=0.25, oscillator="continuous",
                        block=155))])
def test_one_by_one_multichannel_h_is_the_single_axis_h(f0, fs, opts):
    params = HarmonicParams(**{"f0": f0, "fs": fs, **opts})
    n = 20_000
    single = HarmonicController(params)
    u1, e1 = ClosedLoop(DisturbedPlant(Plant.paper(fs=fs), f0=f0, x0=X0), single).run(
        n, compiled=True)
    multi = MultiHarmonic(params, n_actuators=1, n_sensors=1)
    _, u2, e2 = _streamed(multi, f0, fs, n)
    c = np.exp(-2j * np.pi * f0 * np.arange(2000) / fs)
    down = 20 * np.log10(abs(e1[:2000] @ c) / abs(e1[-2000:] @ c))
    print(f"H 1x1: f0 line {down:.1f} dB down, {single.n_saturated} saturated, "
          f"correction {single.frequency_correction:.3f} Hz")
    # it controls (not two idle loops; at a binding range less: the command is held) ...
    assert down > (6.0 if "u_max" in opts else 40.0) and single.n_updates > 5
    assert np.array_equal(u1, u2), float(np.max(np.abs(u1 - u2)))  # ... as the same loop
    assert np.array_equal(e1, e2)
    assert np.array_equal(single.theta, multi.theta) and np.array_equal(single.jac, multi.jac)
    assert single.n_saturated == multi.n_saturated == int(multi.n_saturated_each[0])
    assert single.frequency_correction == multi.frequency_correction
    if "u_max" in opts:
        assert single.n_saturated > 0
    else:
        assert single.frequency_restarts >= 1 and single.frequency_correction != 0.0
