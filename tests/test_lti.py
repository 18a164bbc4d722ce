"""LTI adapters: FIR taps from arrays, scipy.signal and python-control systems.

Oracles: the taps a system was built from; scipy.signal.dimpulse (which returns taps) and
python-control's impulse_response (which returns taps / dt, issues #974/#813); for a
continuous system, each library's own discretisation.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from piezoavc.errors import ParameterError
from piezoavc.lti import is_lti, to_fir

FS = 2500.0
DT = 1 / FS

# a delayed FIR has a zero leading numerator coefficient, which scipy flags when it builds
# the transfer function; the taps are exact all the same (tested)
pytestmark = pytest.mark.filterwarnings("ignore::scipy.signal.BadCoefficients")


@pytest.fixture
def taps(rng):
    h = rng.normal(size=100) * np.exp(-np.arange(100) / 20)
    h[0] = 0.0  # a delayed path, as an identified H_hat is
    return h


@pytest.fixture
def rng():
    return np.random.default_rng(13)


def _fir_den(n: int) -> np.ndarray:
    den = np.zeros(n)
    den[0] = 1.0
    return den


def test_array_is_used_as_given(taps):
    assert np.array_equal(to_fir(taps), taps)
    assert np.array_equal(to_fir(taps, n_taps=120)[:100], taps)
    assert np.array_equal(to_fir(taps, n_taps=120)[100:], np.zeros(20))
    assert np.array_equal(to_fir(list(taps), n_taps=50), taps[:50])


def test_scipy_systems_from_the_taps_give_the_taps(taps):
    tf = signal.dlti(taps, _fir_den(taps.size), dt=DT)
    ss = tf.to_ss()
    for sys in (tf, ss):
        assert np.max(np.abs(to_fir(sys, n_taps=100, fs=FS) - to_fir(taps))) < 1e-12
    # zeros and poles: the roots of a 99th-order polynomial are ill-conditioned, so a short
    # FIR shows that the ZerosPolesGain path is right
    zpk = signal.dlti(taps[:8], _fir_den(8), dt=DT).to_zpk()
    assert np.max(np.abs(to_fir(zpk, n_taps=8) - taps[:8])) < 1e-12
    _, (y,) = signal.dimpulse(tf, n=100)
    assert np.max(np.abs(to_fir(tf, n_taps=100) - y[:, 0])) < 1e-12


def test_python_control_systems_from_the_taps_give_the_taps(taps):
    control = pytest.importorskip("control")
    tf = control.tf(taps, _fir_den(taps.size), DT)
    ss = control.ss(tf)
    for sys in (tf, ss):
        assert np.max(np.abs(to_fir(sys, n_taps=100, fs=FS) - to_fir(taps))) < 1e-12
    # python-control's own response is the taps divided by dt
    r = control.impulse_response(tf, T=np.arange(100) * DT)
    assert np.max(np.abs(to_fir(tf, n_taps=100) - np.ravel(r.outputs) * DT)) < 1e-12


def test_the_issue_example_and_the_1_over_dt_trap():
    control = pytest.importorskip("control")
    h = [0.0, 0.01, 0.005]
    sys = control.tf(h, [1, 0, 0], DT)
    raw = np.ravel(control.impulse_response(sys, T=np.arange(3) * DT).outputs)
    assert np.allclose(raw, [0.0, 25.0, 12.5])  # what python-control returns
    assert np.allclose(to_fir(sys, n_taps=3), h, rtol=0, atol=1e-15)  # what a FIR is


def test_iir_against_both_libraries():
    control = pytest.importorskip("control")
    b, a = signal.butter(4, 300, fs=FS)  # an IIR band: infinite response, truncated
    n = 400
    ours_scipy = to_fir(signal.dlti(b, a, dt=DT), n_taps=n)
    ours_control = to_fir(control.tf(b, a, DT), n_taps=n)
    _, (y,) = signal.dimpulse(signal.dlti(b, a, dt=DT), n=n)
    r = control.impulse_response(control.tf(b, a, DT), T=np.arange(n) * DT)
    assert np.max(np.abs(ours_scipy - y[:, 0])) < 1e-12
    assert np.max(np.abs(ours_control - np.ravel(r.outputs) * DT)) < 1e-12
    assert np.max(np.abs(ours_scipy - ours_control)) < 1e-12
    assert np.max(np.abs(to_fir((b, a), n_taps=n, fs=FS) - ours_scipy)) < 1e-15


def test_continuous_systems_are_discretised_like_each_library_does():
    control = pytest.importorskip("control")
    w, z = 2 * np.pi * 400.0, 0.05
    num, den = [w**2], [1.0, 2 * z * w, w**2]
    n = 300
    ours_scipy = to_fir(signal.lti(num, den), n_taps=n, fs=FS)
    ours_control = to_fir(control.tf(num, den), n_taps=n, fs=FS, tail_warning=False)
    _, (y,) = signal.dimpulse(signal.lti(num, den).to_discrete(DT, method="zoh"), n=n)
    d = control.sample_system(control.tf(num, den), DT, method="zoh")
    r = control.impulse_response(d, T=np.arange(n) * DT)
    assert np.max(np.abs(ours_scipy - y[:, 0])) < 1e-12
    assert np.max(np.abs(ours_control - np.ravel(r.outputs) * DT)) < 1e-12
    assert np.max(np.abs(ours_scipy - ours_control)) < 1e-9
    # the DC gain of the ZOH discretisation is the continuous one: sum of taps -> 1
    assert abs(to_fir(signal.lti(num, den), n_taps=5000, fs=FS).sum() - 1.0) < 1e-6


def test_truncation_is_reported(caplog):
    caplog.set_level("WARNING", logger="piezoavc")
    b, a = signal.butter(2, 10, fs=FS)  # a slow pole: 100 taps hold little of it
    to_fir(signal.dlti(b, a, dt=DT), n_taps=100)
    assert "beyond n_taps=100" in caplog.text


def test_errors_name_the_parameter(taps):
    control = pytest.importorskip("control")
    with pytest.raises(ParameterError, match="n_taps=None is invalid"):
        to_fir(signal.dlti(taps, _fir_den(100), dt=DT))
    with pytest.raises(ParameterError, match="fs=1000 is invalid .* allowed 2500 Hz"):
        to_fir(signal.dlti(taps, _fir_den(100), dt=DT), n_taps=100, fs=1000.0)
    with pytest.raises(ParameterError, match="fs=None is invalid for a continuous"):
        to_fir(control.tf([1], [1, 1]), n_taps=10)
    with pytest.raises(ParameterError, match="single-input single-output"):
        to_fir(control.ss(np.eye(2) * 0.5, np.eye(2), np.eye(2), np.zeros((2, 2)), DT),
               n_taps=10)
    with pytest.raises(ParameterError, match="causal"):
        to_fir(([1.0, 2.0, 3.0], [1.0, 0.5]), n_taps=10, fs=FS)
    with pytest.raises(ParameterError, match="system=dict is invalid"):
        to_fir({"a": 1})
    with pytest.raises(ParameterError, match="n_taps=0 is invalid"):
        to_fir(taps, n_taps=0)
    assert is_lti(control.tf([1], [1, 1])) and is_lti(signal.lti([1], [1, 1]))
    assert not is_lti(taps)


def test_fxlms_from_a_system_equals_fxlms_from_its_array(taps):
    """The FIR converted once at the edge drives the controller exactly like the array."""
    control = pytest.importorskip("control")
    from piezoavc.control.fxlms import FxLMS, FxLMSParams

    t = np.arange(2000) / FS
    x = np.sin(2 * np.pi * 150 * t)
    e = 0.3 * np.cos(2 * np.pi * 150 * t)
    outs = []
    for h in (taps, to_fir(control.tf(taps, _fir_den(100), DT), n_taps=100),
              to_fir(signal.dlti(taps, _fir_den(100), dt=DT).to_ss(), n_taps=100)):
        c = FxLMS(h, FxLMSParams(n_taps=32, mu=0.05))
        outs.append(np.array([c.step(xi, ei) for xi, ei in zip(x, e, strict=True)]))
    assert np.max(np.abs(outs[1] - outs[0])) <= 1e-9 * np.max(np.abs(outs[0]))
    assert np.max(np.abs(outs[2] - outs[0])) <= 1e-9 * np.max(np.abs(outs[0]))
