"""The multichannel H (``MultiHarmonic``) against the textbook oracle, on the platform.

Oracle: :class:`numpy_reference.NumpyHarmonic` with ``n_actuators = n_sensors = 3``, written
from the equations (complex phasors, ``numpy.linalg.solve``, the block Jacobian by central
differences), not from the kernel.  It drives its own copy of the platform sample by sample
through ``Platform.step``; the compiled loop
(:func:`piezoavc.control.multichannel.run_closed_loop` over ``h_loop_run``) must give the
same commands and errors to ``RTOL = 1e-9`` relative (max abs difference / max abs value)
over more than 10^4 samples, adapting (two identifications of the 18 gains, Gauss-Newton
steps) and then frozen.  Why not bit for bit: as for the single-axis H
(``test_numpy_oracles``), the kernel solves by its own elimination and sums in its own
order; measured agreement a few 1e-13.

Away from the paper's point: f0 = 100 Hz at fs = 4 kHz (block tables) and f0 = 173 Hz at
2.5 kHz with the continuous oscillator, a reference 0.3 % off the disturbance (frequency
estimator) and a command range that binds on some stacks (per-stack projection).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy_reference import NumpyHarmonic

from piezoavc.actuator.platform import Platform
from piezoavc.control import multichannel as MC
from piezoavc.control.harmonic import HarmonicParams, MultiHarmonic, make_multi_h
from piezoavc.errors import ParameterError

RTOL = 1e-9

CASES = {
    # f0 (disturbance), fs, HarmonicParams options, n_adapt, n_frozen
    "f100-fs4k-block": (100.0, 4000.0, dict(block=80, alpha=0.5, reidentify_every=4),
                        14_000, 2_000),
    "f173-continuous-offset-range": (173.0, 2500.0, dict(
        f0=173.0 * 1.003, block=58, oscillator="continuous", alpha=0.5, reidentify_every=3,
        u_max=24.0), 14_000, 2_000),
}


def _rel(a, b):
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


@pytest.mark.parametrize("case", sorted(CASES))
def test_compiled_multichannel_h_equals_the_numpy_oracle(case):
    f0, fs, opts, n_adapt, n_frozen = CASES[case]
    params = HarmonicParams(**{"f0": f0, "fs": fs, **opts})
    plant = Platform(fs=fs, f0=f0, seed=5)
    ctrl = MultiHarmonic(params, n_actuators=3, n_sensors=3)
    mon = MC.LoopMonitor.fresh(3)
    p1 = plant.copy()
    a = MC.run_closed_loop(p1, ctrl, np.zeros(n_adapt), monitor=mon)
    ctrl.freeze()
    b = MC.run_closed_loop(p1, ctrl, np.zeros(n_frozen), monitor=mon)
    assert not a.diverged and not b.diverged
    u, e = np.concatenate([a.u, b.u]), np.concatenate([a.e, b.e])

    oracle = NumpyHarmonic(f0=params.f0, fs=fs, block=ctrl.B, n_harmonics=params.n_harmonics,
                           n_error=params.n_error, alpha=params.alpha,
                           rel_step=params.rel_step, min_step=params.min_step,
                           reg=params.reg, reidentify_every=params.reidentify_every,
                           oscillator=params.oscillator, u_max=params.u_max,
                           track_gain=params.alpha / 12,  # alpha / (4 N), MultiHarmonic
                           n_actuators=3, n_sensors=3)
    p2 = plant.copy()
    uo, eo = np.zeros_like(u), np.zeros_like(e)
    err = np.zeros(3)
    for k in range(u.shape[0]):
        if k == n_adapt:
            oracle.freeze()
        uo[k] = oracle.step(0.0, err)
        err = eo[k] = p2.step(uo[k])
    assert u.shape[0] >= 10_000
    assert ctrl.n_identifications >= 2 and ctrl.n_updates >= 3  # the schedule ran
    ru, re_ = _rel(u, uo), _rel(e, eo)
    print(f"{case}: relative difference u {ru:.2e}, e {re_:.2e}; saturated per stack "
          f"{ctrl.n_saturated_each}, frequency correction {ctrl.frequency_correction:.3f} Hz")
    assert ru <= RTOL and re_ <= RTOL
    assert np.array_equal(ctrl.n_saturated_each, oracle.n_saturated_each)
    if math.isfinite(params.u_max):  # the range bound some stacks, each on its own
        assert np.max(np.abs(u)) <= params.u_max
        assert np.any(ctrl.n_saturated_each > 0) and np.any(ctrl.n_saturated_each == 0)
        assert ctrl.frequency_correction != 0.0  # the estimator engaged on the offset
    # it controls: f0 on every sensor far below the uncontrolled level
    n_w = 2000
    c = np.exp(-2j * np.pi * f0 * np.arange(n_w) / fs)
    off = np.abs(plant.copy().run(np.zeros((n_w, 3))).T @ c)
    on = np.abs(e[-n_w:].T @ c)
    assert np.all(on < (0.5 if math.isfinite(params.u_max) else 0.01) * off)


def test_streaming_step_equals_the_compiled_loop():
    """``MultiHarmonic.step`` (a backend's loop, one sample at a time) is the compiled
    platform loop, bit for bit."""
    plant = Platform(fs=2500.0, f0=150.0, seed=1)
    n = 6000
    a = make_multi_h(3, 3, f0=150.0, fs=2500.0, u_max=plant.u_max)
    got = MC.run_closed_loop(plant.copy(), a, np.zeros(n))
    b = make_multi_h(3, 3, f0=150.0, fs=2500.0, u_max=plant.u_max)
    p = plant.copy()
    noise = p.noise(n)  # the loop's noise is the plant's own: step draws the same
    assert noise.shape[0] == n
    p = plant.copy()
    u, e = np.zeros((n, 3)), np.zeros((n, 3))
    err = np.zeros(3)
    for k in range(n):
        u[k] = b.step(0.0, err)
        err = e[k] = p.step(u[k])
    assert np.array_equal(got.u, u) and np.array_equal(got.e, e)
    assert np.array_equal(a.theta, b.theta) and a.n_updates == b.n_updates > 0


def test_bad_channel_counts_are_refused_in_one_line():
    with pytest.raises(ParameterError, match="n_actuators"):
        MultiHarmonic(HarmonicParams(), n_actuators=0, n_sensors=3)
    with pytest.raises(ParameterError, match="n_sensors"):
        MultiHarmonic(HarmonicParams(), n_actuators=3, n_sensors=2.5)
    plant = Platform(fs=2500.0, f0=150.0, seed=1)
    with pytest.raises(ParameterError, match="3 actuator"):
        MC.run_closed_loop(plant, make_multi_h(2, 3, f0=150.0, fs=2500.0), np.zeros(10))
