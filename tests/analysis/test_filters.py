"""Butterworth sections and SOS filtering against scipy.signal (their oracles).

:mod:`piezoavc.analysis.filters` exists to keep scipy.signal's 1.3 s import out of a
command's start-up; these tests hold it to scipy's results away from A2's operating points:
orders 1-8, corners from near DC to near Nyquist, other rates.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from piezoavc.analysis.filters import butter_lowpass_sos, sos_filter
from piezoavc.errors import ParameterError


@settings(max_examples=60, deadline=None)
@given(order=st.integers(1, 8), frac=st.floats(0.002, 0.45), fs=st.floats(500.0, 96000.0))
def test_sections_have_scipys_frequency_response(order, frac, fs):
    f_c = frac * fs
    ours = butter_lowpass_sos(order, f_c, fs)
    ref = signal.butter(order, f_c, fs=fs, output="sos")
    assert ours.shape == ref.shape
    f = np.concatenate([np.linspace(0, 0.999 * fs / 2, 400), [f_c]])
    _, h1 = signal.sosfreqz(ours, worN=f, fs=fs)
    _, h0 = signal.sosfreqz(ref, worN=f, fs=fs)
    assert np.max(np.abs(h1 - h0)) <= 1e-9 * max(1.0, float(np.max(np.abs(h0))))
    assert abs(abs(h1[-1]) - 2 ** -0.5) < 1e-9  # -3 dB at the corner
    assert np.allclose(ours[:, 3], 1.0)


@settings(max_examples=30, deadline=None)
@given(order=st.integers(1, 6), frac=st.floats(0.01, 0.45), seed=st.integers(0, 2**32 - 1),
       n=st.integers(1, 4000))
def test_filtering_equals_sosfilt(order, frac, seed, n):
    sos = signal.butter(order, frac * 2, output="sos")  # any sections: scipy's own
    x = np.random.default_rng(seed).standard_normal(n)
    want = signal.sosfilt(sos, x)
    got = sos_filter(sos, x)
    assert np.max(np.abs(got - want)) <= 1e-12 * max(1.0, float(np.max(np.abs(want))))


def test_bad_sections_and_corners_are_refused():
    with pytest.raises(ParameterError, match="f_c"):
        butter_lowpass_sos(4, 1300.0, 2500.0)
    with pytest.raises(ParameterError, match="order"):
        butter_lowpass_sos(0, 100.0, 2500.0)
    with pytest.raises(ParameterError, match="sos"):
        sos_filter(np.ones((2, 5)), np.zeros(10))
