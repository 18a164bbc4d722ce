"""Inverse-Preisach feedforward linearisation + linear FxLMS (the classic alternative)."""

import numpy as np
import pytest

from piezoavc.control.inverse import InversePreisach, InversePreisachFxLMS
from piezoavc.simulation.plant import Plant


def _signal(n=1500, fs=2500.0):
    t = np.arange(n) / fs
    return 0.3 * np.sin(2 * np.pi * 150 * t) + 0.05 * np.sin(2 * np.pi * 37 * t)


def test_inverse_linearises_the_hysteretic_stack():
    inv = InversePreisach(amp_gain=10.0, u_limit=100.0)
    v = _signal()
    u = inv.run(v)
    a = Plant.paper(interpolation="linear").run(10.0 * u)  # the same model, fresh memory
    b = Plant.paper(interpolation="linear", linear=True).run(10.0 * v)  # eq. 11 law
    raw = Plant.paper(interpolation="linear").run(10.0 * v)  # no inverse
    err = np.linalg.norm(a - b) / np.linalg.norm(b)
    err_raw = np.linalg.norm(raw - b) / np.linalg.norm(b)
    assert err < 1e-4
    assert err_raw > 0.2


def test_inverse_saturates_at_the_voltage_limit_and_resets():
    inv = InversePreisach(amp_gain=1.0, u_limit=50.0)
    assert abs(inv.step(1e4)) == pytest.approx(50.0)
    inv.reset()
    first = inv.step(0.1)
    inv.reset()
    assert inv.step(0.1) == first
    with pytest.raises(Exception, match="u_limit"):
        InversePreisach(u_limit=1e6)


def test_controller_protocol_and_linear_cancellation():
    # secondary path = inverse + the same model + second difference: linear, so the FxLMS
    # with the linear FIR cancels a pure tone
    model = Plant.paper(interpolation="linear")
    ctrl = InversePreisachFxLMS(-model.linear_fir(3), inverse=InversePreisach(model))
    plant = Plant.paper(interpolation="linear")
    fs, n = 2500.0, 8000
    t = np.arange(n) / fs
    x = np.sin(2 * np.pi * 150 * t)
    d = 0.5 * np.sin(2 * np.pi * 150 * t + 0.7)
    e = 0.0
    es = np.empty(n)
    for k in range(n):
        u = ctrl.step(x[k], e)
        e = d[k] - plant.step(u)
        es[k] = e
    assert np.sqrt(np.mean(es[-500:] ** 2)) < 1e-3 * np.sqrt(np.mean(d**2))
    twin = ctrl.copy()
    assert twin.step(0.3, 0.01) == ctrl.step(0.3, 0.01)
    ctrl.freeze()
    w = ctrl.weights
    ctrl.step(1.0, 1.0)
    assert np.array_equal(ctrl.weights, w)
    ctrl.reset()
    assert not np.any(ctrl.weights)
