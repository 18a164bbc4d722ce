"""The multichannel FxLMS kernel at N = M = 1 is the single-axis A1 (issue 22, "1 x 1").

The platform needs at least three stacks (rigid-body kinematics), so the 1 x 1 check drives
the multichannel controller (:class:`MultiFxLMS`, its compiled :func:`mfx_step`) with one
actuator and one sensor on the single-axis paper plant (:class:`DisturbedPlant`) and
compares it with the single-axis compiled A1 loop (:class:`ClosedLoop` over
:func:`piezoavc.control._kernels.fx_step`) with the same fixed step: the commands and the
errors are equal bit for bit.  The multichannel step size is fixed per actuator (a
normalised ``mu_bar / (n_W mean r^2)`` set once, :func:`normalised_mu`); the single-axis A1's
default normalises per sample by the running ``|r|^2``, so the comparison is against its
``normalised=False`` form, the same update.
"""

from __future__ import annotations

import numpy as np
import pytest

from piezoavc.control import multichannel as MC
from piezoavc.control.fxlms import FxLMS, FxLMSParams
from piezoavc.control.path import PathModel, normalised_step
from piezoavc.simulation.plant import DisturbedPlant, Plant
from piezoavc.simulation.runner import ClosedLoop

X0 = 1e-6  # base displacement amplitude, m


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
    dp = DisturbedPlant(Plant.paper(fs=fs), f0=f0, x0=X0)
    xr = dp.reference(n)
    u2 = np.zeros(n)
    e2 = np.zeros(n)
    e = 0.0
    for k in range(n):
        u2[k] = multi.step(xr[k], np.array([e]))[0]
        e = e2[k] = dp.step(u2[k])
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
