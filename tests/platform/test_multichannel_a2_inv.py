"""Multichannel A2 and INV against plain-numpy oracles (issue 22).

A2's oracle: each stack's generator evaluated independently of the compiled bank (the stack's
Preisach model through :meth:`StackActuator.simulate`, the free stroke of docs §4.5), scaled
and shaped by the bank's sections with ``scipy.signal.sosfilt``, then the textbook
multiple-error FxLMS (Elliott, Stothers and Nelson 1987) with one reference per actuator,
``w_i <- w_i - mu_i sum_j e_j r_ji``, ``r_ji = H_hat_ji * x_i``, driving the platform sample
by sample through its public ``step``.  INV's oracle: the same textbook update on one shared
reference, its outputs through the inverses (:class:`Linearised`) into the platform; and the
inverses themselves checked against the forward model (:meth:`StackActuator.simulate` of the
commanded voltages realises the linear law's stroke to the bisection tolerance).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import sosfilt

from piezoavc.actuator import PAPER_COEFFICIENTS, PAPER_GEOMETRY, StackActuator
from piezoavc.actuator.platform import Platform, PlatformParams
from piezoavc.control import multichannel as MC
from piezoavc.errors import ParameterError
from piezoavc.materials import PZT5H
from piezoavc.simulation.plant import Plant

FS = 2500.0
F0 = 150.0
N_SAMPLES = 10000


@pytest.fixture(scope="module")
def plat_path():
    plat = Platform(PlatformParams(), fs=FS, f0=F0, seed=1)
    path = MC.identify_multipath(plat, n_taps=32, n_samples=8000, seed=1)
    return plat, path


def _rel(a, b):
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def _free_stroke(plat, i, u):
    act = StackActuator(PAPER_GEOMETRY, PZT5H, PAPER_COEFFICIENTS, plat.models[i].copy())
    return act.simulate(u).displacement


def _sections(par):
    sos = []
    for k in range(int(par[2])):
        b0, b1, b2, a1, a2 = par[3 + 5 * k: 8 + 5 * k]
        sos.append([b0, b1, b2, 1.0, a1, a2])
    return np.array(sos)


def _textbook(plant, h, mu, n_w, xr, front=None):
    """Multiple-error FxLMS with references ``xr`` (n, N); commands through ``front``."""
    n_s, n_a, n_h = h.shape
    n = xr.shape[0]
    w = np.zeros((n_a, n_w))
    xh = np.zeros((n_a, max(n_w, n_h)))
    r = np.zeros((n_s, n_a, n_w))
    e_prev = np.zeros(n_s)
    U = np.zeros((n, n_a))
    E = np.zeros((n, n_s))
    for k in range(n):
        if k >= n_h + n_w - 1:  # the windows full (the single-axis FxLMS's start, §10.3)
            w = w - mu[:, None] * np.einsum("j,jil->il", e_prev, r)
        xh = np.concatenate([xr[k][:, None], xh[:, :-1]], axis=1)
        r_new = np.einsum("jil,il->ji", h, xh[:, :n_h])
        r = np.concatenate([r_new[:, :, None], r[:, :, :-1]], axis=2)
        v = np.sum(w * xh[:, :n_w], axis=1)
        U[k] = v if front is None else front(v)
        E[k] = plant.step(U[k])
        e_prev = E[k]
    return U, E


def test_a2_compiled_loop_matches_the_numpy_oracle(plat_path):
    plat, path = plat_path
    x = plat.reference(N_SAMPLES)
    ctrl = MC.make_a2(path, plat, F0, x[:2500], n_taps=32, mu_bar=0.003)
    par = ctrl.front.consts.par.copy()
    mu = ctrl.consts.mu.copy()
    got = MC.run_closed_loop(plat.copy(), ctrl, x)
    assert not got.diverged
    # the generators, independently: stack i's model at u_g x, scaled, shaped
    xr = np.column_stack([sosfilt(_sections(par[i]), par[i, 1] * _free_stroke(plat, i,
                                                                             par[i, 0] * x))
                          for i in range(3)])
    # the generators carry the stack's harmonics: 2f0 and 3f0 at the fundamental's level
    # (the shaping sections), measured on the last second
    c = np.exp(-2j * np.pi * F0 * np.arange(2500) / FS)
    for i in range(3):
        lines = [abs(xr[-2500:, i] @ c**k) for k in (1, 2, 3)]
        assert lines[1] > 0.01 * lines[0] and lines[2] > 0.01 * lines[0], lines
    U, E = _textbook(plat.copy(), path.h, mu, 32, xr)
    print(f"A2 relative agreement over {N_SAMPLES} samples: u {_rel(got.u, U):.2e}, "
          f"e {_rel(got.e, E):.2e}")
    assert _rel(got.u, U) < 1e-9
    assert _rel(got.e, E) < 1e-9


@pytest.mark.parametrize("kind", ["A2", "INV"])
def test_streaming_step_equals_the_compiled_loop(plat_path, kind):
    plat, path = plat_path
    x = plat.reference(1500)
    if kind == "A2":
        ctrl = MC.make_a2(path, plat, F0, x[:1000], n_taps=16, mu_bar=0.003)
    else:
        ctrl = MC.make_inv(path, MC.inverse_bank(plat), x[:1000], n_taps=16, mu_bar=0.003)
    twin = ctrl.copy()
    got = MC.run_closed_loop(plat.copy(), ctrl, x)
    p = plat.copy()
    e = np.zeros(3)
    U = np.zeros((x.size, 3))
    for k in range(x.size):
        U[k] = twin.step(x[k], e)
        e = p.step(U[k])
    assert np.array_equal(U, got.u)
    assert np.array_equal(twin.w, ctrl.w)


def test_inverses_realise_the_linear_stroke(plat_path):
    plat, _ = plat_path
    bank = MC.inverse_bank(plat, tol=1e-7)
    t = np.arange(3000) / FS
    v = np.column_stack([40 * np.sin(2 * np.pi * F0 * t + ph) for ph in (0.0, 1.0, 2.0)])
    u = bank.run(v)
    slope = bank.consts.par[:, 0]
    for i in range(3):
        d = _free_stroke(plat, i, u[:, i])
        # the bisection's tolerance in V, through the largest local slope (< 3x the linear)
        assert np.max(np.abs(d - slope[i] * v[:, i])) < 3 * abs(slope[i]) * 1e-7
        # and it is not the identity: hysteresis is being inverted
        assert np.max(np.abs(u[:, i] - v[:, i])) > 0.5


def test_inv_compiled_loop_matches_the_numpy_oracle(plat_path):
    # the inverses return a voltage anywhere within their tolerance of the root, and the
    # numpy update sums in another order than the compiled one (1e-16 relative in v): at the
    # default tol = 1e-6 V the commands then agree to about tol / |u| (5.5e-8 measured); at
    # 1e-11 V the comparison sees the controllers
    plat, _ = plat_path
    bank = MC.inverse_bank(plat, tol=1e-11)
    lin = MC.Linearised(plat, bank)
    path = MC.identify_multipath(lin, n_taps=32, n_samples=8000, seed=1)
    x = plat.reference(N_SAMPLES)
    ctrl = MC.make_inv(path, bank, x[:2500], n_taps=32, mu_bar=0.003)
    mu = ctrl.consts.mu.copy()
    got = MC.run_closed_loop(plat.copy(), ctrl, x)
    assert not got.diverged
    inv = bank.copy()
    inv.reset()
    U, E = _textbook(plat.copy(), path.h, mu, 32, np.repeat(x[:, None], 3, axis=1),
                     front=lambda v: inv.run(v[None])[0])
    print(f"INV relative agreement over {N_SAMPLES} samples: u {_rel(got.u, U):.2e}, "
          f"e {_rel(got.e, E):.2e}")
    assert _rel(got.u, U) < 1e-9
    assert _rel(got.e, E) < 1e-9


def test_bad_banks_are_refused(plat_path):
    plat, path = plat_path
    with pytest.raises(ParameterError, match="u_g"):
        MC.harmonic_bank(plat, path, F0, u_g=-1.0)
    with pytest.raises(ParameterError, match="u_limit"):
        MC.inverse_bank(plat, u_limit=10 * plat.u_max)
    with pytest.raises(ParameterError, match="output.*'stroke' or 'acceleration'"):
        MC.harmonic_bank(plat, path, F0, output="jerk")
    with pytest.raises(ParameterError, match="par"):  # a bank of one model needs (1, _PAR)
        MC.StackBank.of_stack_plant(Plant.paper(), MC.BANK_ACCEL, np.zeros((2, MC._PAR)))
    gen = MC.harmonic_bank(plat, path, F0)
    with pytest.raises(ParameterError, match="bank"):
        MC.make_inv(path, gen, np.sin(np.arange(100.0)))


def test_a_tolerance_below_the_double_spacing_terminates(plat_path):
    plat, _ = plat_path
    bank = MC.inverse_bank(plat, tol=1e-300)
    v = np.column_stack([np.linspace(0.0, 30.0, 20)] * 3)
    u = bank.run(v)
    slope = bank.consts.par[0, 0]
    d = _free_stroke(plat, 0, u[:, 0])
    # the voltage to the last bits: the stroke within a few double spacings of the target's
    assert np.max(np.abs(d - slope * v[:, 0])) < 1e-12 * abs(slope) * 30.0
