"""The compiled closed loops equal plain-numpy textbook controllers on the nonlinear plant.

Oracle: :mod:`numpy_reference` (A1/A2 = normalised leaky FxLMS, H = block harmonic
Gauss-Newton controller), written from the equations, not from the kernels.  Each oracle
drives its own continuous nonlinear paper plant (:meth:`Plant.paper`, sample by sample through
``Plant.step``) with the same base motion and initial history as
:class:`~piezoavc.simulation.runner.ClosedLoop`; the compiled loop (``run(compiled=True)``)
must give the same commands and errors to ``RTOL`` relative (max abs difference / max abs
value) over more than 10^4 samples, adapting and then frozen.

Why not bit for bit: the kernels sum with vectorised partial sums (``_dot``), keep the
filtered-reference energy as a running sum and solve the Gauss-Newton system by their own
elimination; the oracle uses ``np.dot``, a fresh ``|r|^2`` and LAPACK.  Those differ in the
last bits (~1e-16 relative per operation); the closed loops stay within a few 1e-12 of
each other (measured: at most 3.4e-12, H with re-identification every 3 steps).

The command range (docs §10.9) is compared in saturating runs: the same controllers with a
``u_max`` well below the command the disturbance needs, so the clip and the projection of the
weights (FxLMS) or of the Gauss-Newton step (H) act on a large share of the samples; the
tolerance is the same ``RTOL``, and both implementations must count the same saturated
samples (to within the rare sample whose ``|u|`` lies within rounding of ``u_max``).

The controllers are built with explicit parameters (not the registry factories) so that a
change of defaults does not change what is compared.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy_reference import NumpyFxLMS, NumpyHarmonic, run_closed_loop

from piezoavc.control import _kernels as K
from piezoavc.control.fxlms import FxLMS, FxLMSParams
from piezoavc.control.harmonic import HarmonicController, HarmonicParams
from piezoavc.simulation.plant import DisturbedPlant, Plant, base_motion, initial_history
from piezoavc.simulation.runner import ClosedLoop

RTOL = 1e-9
X0 = 1e-6  # base displacement amplitude, m


def rel(a, b):
    """Largest absolute difference relative to the largest magnitude of ``b``."""
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def oracle_plant(f0, fs):
    """A fresh continuous paper plant at rest with the closed loop's initial history."""
    p = Plant.paper(fs=fs)
    p.reset()
    p.set_history(*initial_history(f0=f0, fs=fs, x0=X0))
    return p


def compare(ctrl, oracle, *, f0, fs, n_adapt, n_frozen):
    """Run the compiled loop and the oracle loop: adapt ``n_adapt``, freeze, ``n_frozen``."""
    loop = ClosedLoop(DisturbedPlant(Plant.paper(fs=fs), f0=f0, x0=X0), ctrl)
    u1, e1 = loop.run(n_adapt, compiled=True)
    ctrl.freeze()
    u2, e2 = loop.run(n_frozen, compiled=True)
    u, e = np.concatenate([u1, u2]), np.concatenate([e1, e2])

    plant = oracle_plant(f0, fs)
    xb, ab = base_motion(n_adapt + n_frozen, f0=f0, fs=fs, x0=X0)
    uo1, eo1, e_last = run_closed_loop(oracle, plant, xb[:n_adapt], ab[:n_adapt])
    oracle.freeze()
    uo2, eo2, _ = run_closed_loop(oracle, plant, xb[n_adapt:], ab[n_adapt:], e_last)
    uo, eo = np.concatenate([uo1, uo2]), np.concatenate([eo1, eo2])
    return u, e, uo, eo


def assert_close(u, e, uo, eo):
    assert u.size >= 10_000
    assert np.all(np.isfinite(u)) and np.any(u != 0.0)
    ru, re_ = rel(u, uo), rel(e, eo)
    assert ru <= RTOL and re_ <= RTOL, f"relative difference u {ru:.3g}, e {re_:.3g}"


def a1_fir(plant, n_h, rng):
    """The linear secondary path with seeded small extra taps (so every tap matters)."""
    h = plant.linear_fir(n_h)
    return h + 5e-4 * np.max(np.abs(h)) * rng.standard_normal(n_h)


# ------------------------------------------------------------------------------ A1
A1_CASES = {
    # f0, fs, n_taps, n_h, mu_bar, per-update leak shrink mu gamma, n_adapt, n_frozen
    "paper-point": (150.0, 2500.0, 128, 100, 0.05, 0.0, 10_000, 2_500),
    "fs5k-f97-leaky-long-h": (97.0, 5000.0, 48, 120, 0.005, 1e-3, 12_000, 3_000),
}


@pytest.mark.parametrize("case", sorted(A1_CASES))
def test_a1_compiled_loop_equals_numpy_fxlms(case, rng):
    f0, fs, n_w, n_h, mu, leak_factor, n_adapt, n_frozen = A1_CASES[case]
    h = a1_fir(Plant.paper(fs=fs), n_h, rng)
    # leakage gamma in the units of |r|^2: a per-update shrink mu gamma of about leak_factor
    w0 = 2 * math.pi * f0
    r_energy = n_w * 0.5 * (w0**2 * X0 * np.abs(np.sum(h * np.exp(-1j * w0 / fs *
                                                                   np.arange(n_h))))) ** 2
    leak = leak_factor * r_energy / mu
    ctrl = FxLMS(h, FxLMSParams(n_taps=n_w, mu=mu, leak=leak, normalised=True, eps=1e-12),
                 name="A1")
    oracle = NumpyFxLMS(h, n_taps=n_w, mu=mu, leak=leak, normalised=True, eps=1e-12)
    assert_close(*compare(ctrl, oracle, f0=f0, fs=fs, n_adapt=n_adapt, n_frozen=n_frozen))


# ------------------------------------------------------------------------------ A2
def a2_constants(plant, f0, u_g=36.0):
    """``(h, gain, scale)`` of A2 (docs §10.4): ``h = [0, G]`` with the real gain
    ``G = w0^2 |d delta/du|`` and one sample of delay, the generator drive ``u_g a_b /
    (w0^2 X0)`` (V) and the rescaling of its acceleration to the amplitude of ``a_b``."""
    w0 = 2 * math.pi * f0
    slope = plant.linear_gain()  # d delta / du, m/V
    return np.array([0.0, -w0**2 * slope]), u_g / (w0**2 * X0), -X0 / (slope * u_g)


A2_CASES = {
    # f0, fs, n_taps, mu_bar, n_adapt, n_frozen
    "paper-point": (150.0, 2500.0, 128, 0.05, 10_000, 2_500),
    "fs5k-f97": (97.0, 5000.0, 64, 0.005, 12_000, 3_000),
}


@pytest.mark.parametrize("case", sorted(A2_CASES))
def test_a2_compiled_loop_equals_numpy_fxlms_with_generator(case):
    f0, fs, n_w, mu, n_adapt, n_frozen = A2_CASES[case]
    h, gain, scale = a2_constants(Plant.paper(fs=fs), f0)
    ctrl = FxLMS(h, FxLMSParams(n_taps=n_w, mu=mu), generator=Plant.paper(fs=fs),
                 generator_gain=gain, generator_scale=scale, name="A2")
    generator = Plant.paper(fs=fs)  # the oracle's own generator: demagnetised, at rest
    generator.reset()
    oracle = NumpyFxLMS(h, n_taps=n_w, mu=mu, generator=generator, generator_gain=gain,
                        generator_scale=scale)
    assert_close(*compare(ctrl, oracle, f0=f0, fs=fs, n_adapt=n_adapt, n_frozen=n_frozen))


# ------------------------------------------------------------------------------ H
H_CASES = {
    # f0, fs, HarmonicParams options, n_adapt, n_frozen
    "paper-point-block": (150.0, 2500.0, dict(n_harmonics=3, n_error=3), 12_000, 2_500),
    "paper-point-block-N5-reid3": (150.0, 2500.0, dict(n_harmonics=2, n_error=5, alpha=0.7,
                                                       reidentify_every=3, reg=1e-6),
                                   12_000, 2_500),
    "fs5k-f97-continuous": (97.0, 5000.0, dict(n_harmonics=3, n_error=4, oscillator="continuous",
                                               reidentify_every=4), 20_000, 3_000),
}


@pytest.mark.parametrize("case", sorted(H_CASES))
def test_h_compiled_loop_equals_numpy_gauss_newton(case):
    f0, fs, opts, n_adapt, n_frozen = H_CASES[case]
    params = HarmonicParams(f0=f0, fs=fs, **{"alpha": 0.5, "rel_step": 0.01, "min_step": 0.5,
                                             "reg": 1e-9, "reidentify_every": 10, **opts})
    ctrl = HarmonicController(params)
    # the oracle's block: whole periods (block) or the shortest block of >= 3 periods
    if params.oscillator == "block":
        block = next(b for b in range(2, 10_000) if abs(b * f0 / fs - round(b * f0 / fs)) < 1e-9)
    else:
        block = math.ceil(3 * fs / f0)
    oracle = NumpyHarmonic(f0=f0, fs=fs, block=block, n_harmonics=params.n_harmonics,
                           n_error=params.n_error, alpha=params.alpha,
                           rel_step=params.rel_step, min_step=params.min_step, reg=params.reg,
                           reidentify_every=params.reidentify_every,
                           oscillator=params.oscillator)
    u, e, uo, eo = compare(ctrl, oracle, f0=f0, fs=fs, n_adapt=n_adapt, n_frozen=n_frozen)
    assert ctrl.n_updates >= 2 and ctrl.n_identifications >= 2  # the schedule was exercised
    assert_close(u, e, uo, eo)


# ------------------------------------------------------------------- command range
SAT_CASES = {
    # controller, f0, fs, u_max (V), n_adapt, n_frozen
    "A1-f0-133-fs3k-15V": ("A1", 133.0, 3000.0, 15.0, 12_000, 3_000),
    "A2-f0-97-fs5k-12V": ("A2", 97.0, 5000.0, 12.0, 12_000, 3_000),
    "H-f0-150-block-20V": ("H", 150.0, 2500.0, 20.0, 12_000, 2_500),
    "H-f0-97-fs5k-continuous-9V": ("H", 97.0, 5000.0, 9.0, 20_000, 3_000),
}


@pytest.mark.parametrize("case", sorted(SAT_CASES))
def test_constrained_compiled_loops_equal_numpy(case, rng):
    kind, f0, fs, u_max, n_adapt, n_frozen = SAT_CASES[case]
    if kind == "A1":
        h = a1_fir(Plant.paper(fs=fs), 64, rng)
        ctrl = FxLMS(h, FxLMSParams(n_taps=96, mu=0.02, u_max=u_max), name="A1")
        oracle = NumpyFxLMS(h, n_taps=96, mu=0.02, u_max=u_max)
    elif kind == "A2":
        h, gain, scale = a2_constants(Plant.paper(fs=fs), f0)
        ctrl = FxLMS(h, FxLMSParams(n_taps=64, mu=0.005, u_max=u_max),
                     generator=Plant.paper(fs=fs), generator_gain=gain,
                     generator_scale=scale, name="A2")
        generator = Plant.paper(fs=fs)
        generator.reset()
        oracle = NumpyFxLMS(h, n_taps=64, mu=0.005, generator=generator,
                            generator_gain=gain, generator_scale=scale, u_max=u_max)
    else:
        osc = "continuous" if "continuous" in case else "block"
        params = HarmonicParams(f0=f0, fs=fs, n_harmonics=3, n_error=3, alpha=0.5,
                                reidentify_every=4, oscillator=osc, u_max=u_max)
        ctrl = HarmonicController(params)
        oracle = NumpyHarmonic(f0=f0, fs=fs, block=ctrl.B, n_harmonics=3, n_error=3,
                               alpha=0.5, reidentify_every=4, oscillator=osc, u_max=u_max)
    u, e, uo, eo = compare(ctrl, oracle, f0=f0, fs=fs, n_adapt=n_adapt, n_frozen=n_frozen)
    n = u.size
    # the range acted (on a large share of the samples), and held
    assert ctrl.n_saturated >= 0.05 * n, ctrl.n_saturated
    assert abs(ctrl.n_saturated - oracle.n_saturated) <= 2
    assert np.max(np.abs(u)) <= u_max
    if kind != "H":
        assert np.max(np.abs(u)) == u_max
# ------------------------------------------------------------------ H frequency estimator
H_MISMATCH_CASES = {
    # disturbance f0, fs, reference offset, HarmonicParams options, n_adapt, n_frozen
    "fs5k-f97-ref+0.4%": (97.0, 5000.0, 0.004, dict(n_harmonics=2, n_error=3,
                                                    reidentify_every=4), 24_000, 3_000),
    "fs3k-f131-ref-0.7%": (131.0, 3000.0, -0.007, dict(n_harmonics=3, n_error=3,
                                                       reidentify_every=6), 20_000, 3_000),
}


@pytest.mark.parametrize("case", sorted(H_MISMATCH_CASES))
def test_h_frequency_estimator_equals_numpy(case):
    """H built for ``f_ref = f0 (1 + offset)`` against a disturbance at ``f0``: the compiled
    estimator (acquisition, restart, tracking, least-squares lines) equals the numpy one to
    ``RTOL``, and it has acted: a restart and a correction towards ``f0 - f_ref``."""
    f0, fs, offset, opts, n_adapt, n_frozen = H_MISMATCH_CASES[case]
    f_ref = f0 * (1 + offset)
    block = math.ceil(3 * fs / f_ref)
    params = HarmonicParams(f0=f_ref, fs=fs, alpha=0.25, block=block, oscillator="continuous",
                            **opts)
    ctrl = HarmonicController(params)
    oracle = NumpyHarmonic(f0=f_ref, fs=fs, block=block, n_harmonics=params.n_harmonics,
                           n_error=params.n_error, alpha=params.alpha,
                           reidentify_every=params.reidentify_every, oscillator="continuous")
    u, e, uo, eo = compare(ctrl, oracle, f0=f0, fs=fs, n_adapt=n_adapt, n_frozen=n_frozen)
    assert ctrl.frequency_restarts >= 1 and ctrl.n_updates >= 4
    assert abs(ctrl.frequency_correction - (f0 - f_ref)) < 0.1 * abs(f0 - f_ref)
    assert_close(u, e, uo, eo)


# ------------------------------------------------------------------ H restarted from outside
def test_h_restart_inside_a_block_pair_equals_numpy():
    """Adapt, freeze, restore other gains, unfreeze inside a block pair (a supervisor's
    restore), adapt, freeze: compiled == numpy to ``RTOL``, through the dropped pair."""
    f0, fs = 97.0, 5000.0
    params = HarmonicParams(f0=f0, fs=fs, n_harmonics=2, n_error=3, alpha=0.5,
                            reidentify_every=4, oscillator="continuous")
    ctrl = HarmonicController(params)
    oracle = NumpyHarmonic(f0=f0, fs=fs, block=ctrl.B, n_harmonics=2, n_error=3, alpha=0.5,
                           reidentify_every=4, oscillator="continuous")
    segments = [6_000, 1_234, 6_000, 1_500]  # adapt, frozen, adapt again, frozen
    assert (sum(segments[:2]) % (2 * ctrl.B)) not in (0, 1)
    loop = ClosedLoop(DisturbedPlant(Plant.paper(fs=fs), f0=f0, x0=X0), ctrl)
    plant = oracle_plant(f0, fs)
    xb, ab = base_motion(sum(segments), f0=f0, fs=fs, x0=X0)
    us, es, uos, eos, e_last, k = [], [], [], [], 0.0, 0
    for i, n in enumerate(segments):
        u, e = loop.run(n, compiled=True)
        uo, eo, e_last = run_closed_loop(oracle, plant, xb[k:k + n], ab[k:k + n], e_last)
        us += [u]
        es += [e]
        uos += [uo]
        eos += [eo]
        k += n
        if i == 1:
            ctrl.theta[:] *= 0.5  # the restored gains
            oracle.theta[:] *= 0.5
            ctrl.unfreeze()
            oracle.unfreeze()
            n_jac = ctrl.n_identifications
        else:
            ctrl.freeze()
            oracle.freeze()
    assert ctrl.n_identifications > n_jac and ctrl.ip[K.HI_DISCARD] == 0  # dropped, went on
    assert_close(np.concatenate(us), np.concatenate(es), np.concatenate(uos),
                 np.concatenate(eos))
