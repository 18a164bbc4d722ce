"""The secondary-path solve from structured normal equations (issue 24, docs §10.3.1).

Oracle: the dense Toeplitz regressor ``R[k, i] = v[k - i]`` (zero before the start) and its
products ``R.T @ R``, ``R.T @ y``, and the ridge fit from them.
"""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from piezoavc.control import path as sp


@settings(max_examples=40, deadline=None)
@given(n=st.integers(3, 60), extra=st.integers(0, 400), seed=st.integers(0, 2**32 - 1),
       offset=st.floats(-3.0, 3.0))
def test_normal_equations_equal_the_dense_products(n, extra, seed, offset):
    rng = np.random.default_rng(seed)
    N = 2 * n + extra
    v = offset + rng.standard_normal(N)  # a mean too: the start and end corrections matter
    y = rng.standard_normal(N)
    R = sp._regressor(v, n)
    G, b = sp._normal_equations(v, y, n)
    G0, b0 = R.T @ R, R.T @ y
    assert np.allclose(G, G.T, rtol=0, atol=0)
    tol = 1e-12 * np.max(np.abs(G0))
    assert np.max(np.abs(G - G0)) <= tol
    assert np.max(np.abs(b - b0)) <= 1e-12 * np.linalg.norm(v) * np.linalg.norm(y)


def test_ridge_fit_equals_the_dense_fit_off_the_paper_point():
    # a lightly damped FIR at 7.3 kHz sampling, 8000 samples, 90 taps
    rng = np.random.default_rng(11)
    fs, n, N = 7300.0, 90, 8000
    k = np.arange(n)
    h_true = np.exp(-k / 15.0) * np.sin(2 * np.pi * 610.0 * k / fs)
    v = np.clip(rng.normal(0, 0.2, N), -0.6, 0.6)
    y = np.convolve(v, h_true)[:N] + 1e-3 * rng.standard_normal(N)
    R = sp._regressor(v, n)
    h0, P0, lam0 = sp._ridge(R.T @ R, R.T @ y, float(y @ y), N)
    h, P, lam = sp._ridge(*sp._normal_equations(v, y, n), float(y @ y), N)
    assert abs(lam - lam0) <= 1e-12 * lam0  # the same grid point of the GCV search
    assert np.max(np.abs(h - h0)) <= 1e-9 * np.max(np.abs(h0))
    assert np.max(np.abs(P - P0)) <= 1e-9 * np.max(np.abs(P0))
    assert np.max(np.abs(h - h_true)) < 0.01 * np.max(np.abs(h_true))  # and it is the path


@settings(max_examples=40, deadline=None)
@given(N=st.integers(1, 3000), n=st.integers(1, 80), seed=st.integers(0, 2**32 - 1))
def test_lag_products_equal_scipy_correlate(N, n, seed):
    """The FFT lag products against scipy.signal.correlate's zero and positive lags."""
    from scipy.signal import correlate

    rng = np.random.default_rng(seed)
    a, b = rng.standard_normal(N), 1.0 + rng.standard_normal(N)
    n = min(n, N)
    L = sp._fft_length(N)
    got = sp._lag_products(np.fft.rfft(a, L), np.fft.rfft(b, L), n)
    want = correlate(a, b, mode="full")[N - 1: N - 1 + n]
    assert np.max(np.abs(got - want)) <= 1e-12 * np.linalg.norm(a) * np.linalg.norm(b)
