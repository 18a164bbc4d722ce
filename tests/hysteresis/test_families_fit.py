"""Least-squares PI identification (docs §16.7): recovery and fits to other families' data.

Oracles: known weights of a simulated PI operator recovered within their own standard errors
(1 % noise); for data from a different model (PI with other thresholds, Bouc-Wen, Preisach),
the fitted operator's error on a held-out record at another frequency, against the
noise-free truth, below the measurement noise (the fit averages the noise out and the
family captures the loop).  Records: 37 Hz (fit) and 23 Hz (held out) at 2 kHz, 110 V.
"""

from __future__ import annotations

import numpy as np
import pytest

from piezoavc.errors import ParameterError
from piezoavc.hysteresis import BoucWenModel, PIModel, PreisachModel
from piezoavc.hysteresis.fit_pi import fit_pi, play_matrix
from piezoavc.hysteresis.prandtl_ishlinskii import prandtl_ishlinskii

NOISE = 0.01  # of the record's peak-to-peak


def record(rng, f: float, n: int = 4000, fs: float = 2000.0, amp: float = 110.0):
    t = np.arange(n) / fs
    env = amp * (0.55 + 0.45 * np.sin(2 * np.pi * 1.3 * t + rng.uniform(0.0, 2 * np.pi)))
    return env * np.sin(2 * np.pi * f * t)


def noisy(rng, y):
    return y + NOISE * np.ptp(y) * rng.normal(size=y.size)


def test_play_matrix_columns_are_single_plays_and_reproduce_the_operator(rng):
    u = record(rng, 37.0, n=500)
    r = np.array([0.0, 10.0, 40.0])
    w = np.array([1e-7, 2e-7, -5e-8])
    z = play_matrix(u, r)
    np.testing.assert_array_equal(z[:, 0], u)  # r = 0: the identity play
    y, _ = prandtl_ishlinskii(PIModel(r, w).params, PIModel(r, w).kernel_state(), u)
    np.testing.assert_allclose(z @ w, y, rtol=1e-13, atol=1e-20)


def test_known_weights_are_recovered_within_their_standard_errors(rng):
    r = np.linspace(0.0, 100.0, 9)
    w = 5e-8 * np.exp(-r / 40.0)
    u = record(rng, 37.0)
    y = PIModel(r, w).run(u) + 2e-6
    sigma = NOISE * np.ptp(y)
    # unbounded: the standard errors are those of ordinary least squares (a bounded fit can
    # put the weakly excited widest play on its bound, where its error is not defined)
    fit = fit_pi(u, noisy(rng, y), r, nonnegative=False)
    z = (fit.model.weights - w) / fit.stderr
    assert np.all(np.isfinite(fit.stderr)) and np.max(np.abs(z)) < 4.0
    assert abs(fit.offset - 2e-6) < 4.0 * fit.offset_stderr
    # the residual is the noise: its RMS within 5 % (about 4.5 standard deviations) of sigma
    assert fit.rms / sigma == pytest.approx(1.0, abs=0.05)
    assert fit.n_samples == u.size


def _other(name):
    if name == "pi_other_thresholds":
        m = PIModel([0.0, 7.0, 19.0, 33.0, 52.0, 80.0, 95.0],
                    1e-7 * np.array([1.0, 0.5, 0.4, 0.3, 0.3, 0.2, 0.4]))
        return m.run
    if name == "bouc_wen":
        return BoucWenModel(d=1.4e-7, alpha=0.42, beta=0.015, gamma=0.005).run
    pm = PreisachModel.from_parameters(p_max=0.05, chi=2e-8, e0=3.3e4, c=0.55, e_min=-3e5,
                                       e_max=3e5, n=31)
    return lambda u: 1e-4 * pm.run(2500.0 * u)  # field 2.5 kV/m per V; a displacement proxy


@pytest.mark.parametrize("name", ["pi_other_thresholds", "bouc_wen", "preisach"])
def test_fit_to_another_models_data_predicts_a_held_out_record_below_the_noise(name, rng):
    model = _other(name)
    u, u_held = record(rng, 37.0), record(rng, 23.0)
    y = model(u)
    truth_held = _other(name)(u_held)
    fit = fit_pi(u, noisy(rng, y), n_plays=12)
    assert np.all(fit.model.weights >= 0.0)
    err = np.sqrt(np.mean((fit.predict(u_held) - truth_held) ** 2)) / np.ptp(truth_held)
    assert err < NOISE
    # and far below the best straight line through the same held-out record
    a = np.column_stack([u_held, np.ones_like(u_held)])
    line = a @ np.linalg.lstsq(a, truth_held, rcond=None)[0]
    assert err < 0.5 * np.sqrt(np.mean((line - truth_held) ** 2)) / np.ptp(truth_held)


def test_nonnegative_fit_is_invertible(rng):
    u = record(rng, 37.0)
    fit = fit_pi(u, noisy(rng, BoucWenModel(d=1.4e-7, alpha=0.42, beta=0.015,
                                            gamma=0.005).run(u)), n_plays=8)
    inv = fit.model.inverse()
    np.testing.assert_allclose(inv.run(fit.model.run(u)), u, rtol=0, atol=1e-9 * 110.0)


@pytest.mark.parametrize("call, field", [
    (lambda u: fit_pi(u, u[:-1]), "y"),
    (lambda u: fit_pi(u, np.where(u > 0, np.nan, u)), r"y\[\d+\]=nan"),
    (lambda u: fit_pi(u[:5], u[:5]), "skip"),
    (lambda u: fit_pi(np.zeros(50), np.zeros(50)), "u"),
    (lambda u: fit_pi(u, u, [0.0, 5.0, 5.0]), "thresholds"),
    (lambda u: fit_pi(u, u, n_plays=0), "n_plays"),
])
def test_bad_records_raise_naming_the_field(call, field, rng):
    with pytest.raises(ParameterError, match=field):
        call(record(rng, 37.0, n=200))


def test_inverse_of_the_fit_compensates_a_bouc_wen_plant(rng):
    """Feedforward through the fitted operator's analytic inverse: the tracking error is the
    fit's own prediction error (the inverse is exact) and a fraction of the best linear
    compensator's."""
    def plant(u):
        return BoucWenModel(d=1.4e-7, alpha=0.42, beta=0.015, gamma=0.005).run(u)

    u = record(rng, 37.0)
    fit = fit_pi(u, noisy(rng, plant(u)), n_plays=12)
    target = 0.8 * plant(record(rng, 23.0))  # a reachable displacement, m
    command = fit.model.inverse().run(target - fit.offset)
    err = plant(command) - target
    np.testing.assert_allclose(fit.predict(command), target, rtol=0,
                               atol=1e-9 * np.ptp(target))
    slope, icpt = np.polyfit(u, plant(u), 1)
    err_linear = plant((target - icpt) / slope) - target
    rms, rms_linear = (np.sqrt(np.mean(e ** 2)) / np.ptp(target) for e in (err, err_linear))
    assert rms < NOISE and rms < rms_linear / 3.0
