"""Multichannel identification and the multiple-error FxLMS against plain-numpy oracles.

Oracles: a known FIR matrix recovered by the identification (analytic); the multiple-error
filtered-x LMS written here from the textbook update (Elliott, Stothers and Nelson 1987:
``w_i <- w_i - mu sum_j e_j(n) r_ji(n)``, ``r_ji = H_hat_ji * x``) with numpy arrays, driving
the platform sample by sample through its public ``step``; N independent single-channel
FxLMS loops for the decentralised baseline.
"""

from __future__ import annotations

import numpy as np
import pytest

from piezoavc.actuator.platform import Platform, PlatformParams
from piezoavc.control import multichannel as MC
from piezoavc.errors import ParameterError

FS = 2500.0
F0 = 150.0


class FIRPlant:
    """A quiet M x N FIR matrix plant (the identification's analytic case)."""

    identification_std = 1.0
    identification_clip = 3.0
    fs = FS

    def __init__(self, h, noise=0.0, seed=0):
        self.h = h
        self.n_sensors, self.n_actuators = h.shape[:2]
        self.noise_std = noise
        self.seed = seed

    def quiet(self, *, seed=0):
        return FIRPlant(self.h, self.noise_std, seed)

    def run(self, u):
        y = np.zeros((u.shape[0], self.n_sensors))
        for j in range(self.n_sensors):
            for i in range(self.n_actuators):
                y[:, j] += np.convolve(u[:, i], self.h[j, i])[: u.shape[0]]
        return y + self.noise_std * np.random.default_rng(self.seed).normal(size=y.shape)


def test_identification_recovers_a_known_fir_matrix(rng):
    h = rng.normal(size=(4, 3, 10)) * np.exp(-np.arange(10) / 3)
    h[2, 1] = 0.0  # a pair with no path
    path = MC.identify_multipath(FIRPlant(h), n_taps=12, n_samples=5000)
    np.testing.assert_allclose(path.h[:, :, :10], h, atol=1e-12)
    assert np.max(np.abs(path.h[:, :, 10:])) < 1e-12
    # with noise: the pair without a path has the worst quality, the others resolve
    noisy = MC.identify_multipath(FIRPlant(h, noise=0.05), n_taps=12, n_samples=20000)
    assert np.argmax(noisy.quality_db) == np.ravel_multi_index((2, 1), (4, 3))
    q = noisy.quality_db.copy()
    q[2, 1] = -np.inf
    assert np.max(q) < -10
    # response of the FIR matrix at a frequency, from its definition
    f = 123.0
    want = np.sum(h * np.exp(-2j * np.pi * f * np.arange(10) / FS), axis=2)
    np.testing.assert_allclose(path.response(f)[0], want, atol=1e-10)


@pytest.fixture(scope="module")
def platform_path():
    plat = Platform(PlatformParams(), fs=FS, f0=F0)
    return plat, MC.identify_multipath(plat, n_taps=64, n_samples=20000)


def test_identified_platform_path_predicts_a_fresh_excitation(platform_path):
    plat, path = platform_path
    rng = np.random.default_rng(7)
    u = np.clip(rng.normal(0, 10.0, (5000, 3)), -30, 30)
    y = plat.quiet(seed=9).run(u)
    pred = FIRPlant(path.h).run(u)
    res = 10 * np.log10(np.sum((y - pred) ** 2, axis=0) / np.sum(y**2, axis=0))
    assert np.all(res < -12), res
    # co-located sensors: each stack's own path dominates at f0
    g = np.abs(path.response(F0)[0])
    assert np.all(np.diag(g) > 5 * (g.sum(axis=0) - np.diag(g)))


def oracle_multiple_error(plant, h, mu, n_w, x, leak=0.0, v_max=np.inf):
    """The textbook multiple-error FxLMS, one sample at a time with numpy (module doc).

    With ``v_max``, the output-constrained form of docs §10.9 (Qiu & Hansen's active-set
    projection): an output beyond the range projects its filter onto ``|w_i . x| = v_max``
    and is clipped there.
    """
    n_s, n_a, n_h = h.shape
    w = np.zeros((n_a, n_w))
    xh = np.zeros(max(n_w, n_h))
    r = np.zeros((n_s, n_a, n_w))
    e_prev = np.zeros(n_s)
    U = np.zeros((x.size, n_a))
    E = np.zeros((x.size, n_s))
    for n in range(x.size):
        if n >= n_h + n_w - 1:  # the windows full (the single-axis FxLMS's start, §10.3)
            grad = np.einsum("j,jil->il", e_prev, r)  # sum_j e_j r_ji
            w = (1.0 - mu[:, None] * leak) * w - mu[:, None] * grad
        xh = np.concatenate([[x[n]], xh[:-1]])
        r_new = np.einsum("jil,l->ji", h, xh[:n_h])
        r = np.concatenate([r_new[:, :, None], r[:, :, :-1]], axis=2)
        U[n] = w @ xh[:n_w]
        for i in np.flatnonzero(np.abs(U[n]) > v_max):
            excess = U[n, i] - np.sign(U[n, i]) * v_max
            if n >= n_h + n_w - 1:  # adapting: the projection, frozen/idle: the clip only
                w[i] -= excess * xh[:n_w] / (xh[:n_w] @ xh[:n_w])
            U[n, i] = np.sign(U[n, i]) * v_max
        E[n] = plant.step(U[n])
        e_prev = E[n]
    return U, E


def _rel(a, b):
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def test_compiled_loop_matches_the_numpy_oracle(platform_path):
    plat0, path = platform_path
    n = 10000
    x = plat0.reference(n)
    ctrl = MC.make_multichannel(path, x[:2500], n_taps=64, mu_bar=0.01, leak=1e-4)
    mu = ctrl.consts.mu.copy()
    got = MC.run_closed_loop(plat0.copy(), ctrl, x)
    assert not got.diverged
    U, E = oracle_multiple_error(plat0.copy(), path.h, mu, 64, x, leak=1e-4)
    print(f"relative agreement: u {_rel(got.u, U):.2e}, e {_rel(got.e, E):.2e}")
    assert _rel(got.u, U) < 1e-9
    assert _rel(got.e, E) < 1e-9
    # and it controls: the f0 line is far down on every sensor at the end
    k = np.arange(2500)
    c = np.exp(-2j * np.pi * F0 * k / FS)
    before = np.abs(plat0.copy().run(np.zeros((2500, 3))).T @ c)
    after = np.abs(got.e[-2500:].T @ c)
    assert np.all(after < 0.1 * before)


def test_the_command_range_holds_by_projection_as_the_oracle(platform_path):
    """A range below the unconstrained command: the loop runs to its end at the range
    (not stopped), the projection as the textbook oracle's, counted per actuator."""
    plat0, path = platform_path
    n = 10000
    x = plat0.reference(n)
    free = MC.run_closed_loop(plat0.copy(), MC.make_multichannel(path, x[:2500], n_taps=64,
                                                                 mu_bar=0.01), x)
    peak = np.max(np.abs(free.u[-2500:]), axis=0)
    v_max = 0.6 * float(np.min(peak))  # binds on every stack
    ctrl = MC.make_multichannel(path, x[:2500], n_taps=64, mu_bar=0.01, v_max=v_max)
    mu = ctrl.consts.mu.copy()
    got = MC.run_closed_loop(plat0.copy(), ctrl, x)
    assert not got.diverged
    assert np.max(np.abs(got.u)) <= v_max
    assert np.all(got.saturated > 0) and np.array_equal(got.saturated, ctrl.n_saturated)
    U, E = oracle_multiple_error(plat0.copy(), path.h, mu, 64, x, v_max=v_max)
    print(f"constrained: u {_rel(got.u, U):.2e}, e {_rel(got.e, E):.2e}, "
          f"held {got.saturated} samples of {n}")
    assert _rel(got.u, U) < 1e-9
    assert _rel(got.e, E) < 1e-9
    # a range that does not bind changes nothing, bit for bit
    wide = MC.run_closed_loop(plat0.copy(), MC.make_multichannel(
        path, x[:2500], n_taps=64, mu_bar=0.01, v_max=2 * float(np.max(np.abs(free.u)))), x)
    assert np.array_equal(wide.u, free.u) and not np.any(wide.saturated)


def test_streaming_step_equals_the_compiled_loop(platform_path):
    plat0, path = platform_path
    x = plat0.reference(3000)
    ctrl = MC.make_multichannel(path, x[:2500], n_taps=32)
    twin = ctrl.copy()
    got = MC.run_closed_loop(plat0.copy(), ctrl, x)
    plat = plat0.copy()
    e = np.zeros(3)
    U = np.zeros((x.size, 3))
    for n in range(x.size):
        U[n] = twin.step(x[n], e)
        e = plat.step(U[n])
    assert np.array_equal(U, got.u)
    assert np.array_equal(twin.w, ctrl.w)


def test_decentralised_is_n_single_axis_loops(platform_path):
    plat0, path = platform_path
    pairs = MC.decentralised_pairs(plat0.stacks_xy, plat0.sensors_xy)
    assert list(pairs) == [0, 1, 2]
    n, n_w = 10000, 32
    x = plat0.reference(n)
    ctrl = MC.make_decentralised(path, x[:2500], pairs, n_taps=n_w, mu_bar=0.01)
    got = MC.run_closed_loop(plat0.copy(), ctrl, x)
    # oracle: N independent single-channel FxLMS, each on its own sensor and path
    plat = plat0.copy()
    n_h = path.h.shape[2]
    r_own = [np.convolve(x, path.h[pairs[i], i])[:n] for i in range(3)]
    mu = [0.01 / (n_w * np.mean(np.convolve(x[:2500], path.h[pairs[i], i])[n_h - 1:2500] ** 2))
          for i in range(3)]
    w = np.zeros((3, n_w))
    e_prev = np.zeros(3)
    U = np.zeros((n, 3))
    for k in range(n):
        for i in range(3):
            rv = np.array([r_own[i][k - 1 - l] if k - 1 - l >= 0 else 0.0 for l in range(n_w)])
            if k >= n_h + n_w - 1:  # the windows full (the single-axis FxLMS's start)
                w[i] -= mu[i] * e_prev[pairs[i]] * rv
            xv = np.array([x[k - l] if k - l >= 0 else 0.0 for l in range(n_w)])
            U[k, i] = w[i] @ xv
        e_prev = plat.step(U[k])
    print(f"decentralised relative agreement: u {_rel(got.u, U):.2e}")
    assert _rel(got.u, U) < 1e-9


def test_divergence_is_reported_not_nan(platform_path):
    plat0, path = platform_path
    x = plat0.reference(5000)
    ctrl = MC.make_multichannel(path, x[:2500], n_taps=32, mu_bar=10.0)
    got = MC.run_closed_loop(plat0.copy(), ctrl, x)
    assert got.diverged and 0 < got.sample < 5000 and got.cause
    assert np.all(np.isfinite(got.u)) and np.all(np.isfinite(got.e))
    assert np.all(got.u[got.sample:] == 0.0)
    # after the stop the errors are the uncontrolled plant's own (continuing its state)
    assert np.max(np.abs(got.u[: got.sample])) > 0


def test_channel_counts_and_bad_options_are_refused(platform_path):
    plat0, path = platform_path
    ctrl = MC.MultiFxLMS(np.zeros((2, 3, 4)), 0.1, n_taps=8)
    with pytest.raises(ParameterError, match="actuator"):
        MC.run_closed_loop(plat0.copy(), ctrl, np.zeros(10))
    with pytest.raises(ParameterError, match="n_taps"):
        MC.MultiFxLMS(path.h, 0.1, n_taps=0)
    with pytest.raises(ParameterError, match="mu"):
        MC.MultiFxLMS(path.h, -1.0)
    with pytest.raises(ParameterError, match="v_max"):
        MC.MultiFxLMS(path.h, 0.1, v_max=0.0)
    with pytest.raises(ParameterError, match="pairs"):
        MC.make_decentralised(path, np.sin(np.arange(100.0)), np.array([0, 1, 7]))
    with pytest.raises(ParameterError, match="n_samples"):
        MC.identify_multipath(plat0, n_taps=64, n_samples=100)


def test_refinement_matches_the_measured_harmonic_responses(rng):
    # a linear FIR matrix plant: the sine responses are its own frequency response; a
    # perturbed model is corrected to it at every harmonic, by a correction of minimum norm
    h = rng.normal(size=(3, 3, 10)) * np.exp(-np.arange(10) / 3)
    plant = FIRPlant(h)
    bad = MC.MultiPath(h + 0.05 * rng.normal(size=h.shape), FS, np.zeros((3, 3)), np.zeros(3))
    fixed = MC.refine_at_harmonics(bad, plant, F0, harmonics=(1, 2, 3), amplitude=1.0)
    for k in (1, 2, 3):
        want = np.sum(h * np.exp(-2j * np.pi * k * F0 * np.arange(10) / FS), axis=2)
        np.testing.assert_allclose(fixed.measured[k * F0], want, atol=1e-12)
        np.testing.assert_allclose(fixed.response(k * F0)[0], want, atol=1e-12)
    dh = fixed.h - bad.h
    # minimum norm: the correction lies in the span of the harmonic rows
    rows = np.array([f(2 * np.pi * k * F0 / FS * np.arange(10)) for k in (1, 2, 3)
                     for f in (np.cos, np.sin)])
    proj = rows.T @ np.linalg.lstsq(rows.T, dh.reshape(9, 10).T, rcond=None)[0]
    np.testing.assert_allclose(proj.T.reshape(dh.shape), dh, atol=1e-12)
