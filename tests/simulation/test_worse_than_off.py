"""A controller that leaves f0 above its control-off level says so in those words."""

import numpy as np

from piezoavc.simulation.runner import WORSE_DB, _capped_step_warning, _worse_than_off
from piezoavc.simulation.scenario import Scenario

SC = Scenario(f0=40.0, fs=20000.0, seconds=6.0)

def test_a_raised_f0_is_said_with_its_level():
    off, on = np.array([2.0e-3, 1e-4]), np.array([2.0e-3 * 10 ** (14.1 / 20), 1e-6])
    (w,) = _worse_than_off("A1", off, on, SC)
    assert w.startswith("worse than control-off: A1 raised 40 Hz by 14.1 dB")

def test_a_lowered_f0_or_one_within_the_margin_is_not():
    off = np.array([2.0e-3, 1e-4])
    assert _worse_than_off("A1", off, off * 0.5, SC) == []
    just = off * 10 ** (0.99 * WORSE_DB / 20)
    assert _worse_than_off("A1", off, just, SC) == []
    # a raised harmonic alone (the stack's own, driven by a single-frequency controller) is
    # the summary's business, not this warning's
    assert _worse_than_off("A1", off, np.array([1e-4, 1.0]), SC) == []

def test_the_capped_step_warning_says_raised_not_lowered_by_a_negative_number():
    info = {"mu_rule": "time constant", "mu_cap": 0.002, "mu_time": 0.005}
    (w,) = _capped_step_warning("INV", info, np.array([1.0]), np.array([10 ** (19.5 / 20)]),
                                SC)
    assert "raised 40 Hz by 19.5 dB" in w and "lowered" not in w
    (w,) = _capped_step_warning("INV", info, np.array([1.0]), np.array([10 ** (-3 / 20)]), SC)
    assert "lowered 40 Hz by 3.0 dB" in w


def test_a_driven_harmonic_raised_above_control_off_is_said_with_its_levels():
    from piezoavc.control.fxlms import FxLMS, FxLMSParams
    from piezoavc.simulation.plant import Plant
    from piezoavc.simulation.runner import _raised_lines

    h, p = np.array([0.0, 1.0]), FxLMSParams(n_taps=4, mu=0.1)
    a2 = FxLMS(h, p, generator=Plant.paper(fs=3000.0), generator_gain=1.0,
               generator_scale=1.0, fs=3000.0, name="A2")
    a1 = FxLMS(h, p, fs=3000.0, name="A1")
    off = np.array([1.0, 10 ** (-48.9 / 20), 10 ** (-39.1 / 20)])
    on = np.array([10 ** (-31.3 / 20), 10 ** (-48.4 / 20), 10 ** (-33.7 / 20)])
    (w,) = _raised_lines(a2, off, on, SC)
    assert "A2 raised 120 Hz by 5.4 dB (to -33.7 dB re the off f0; control-off -39.1" in w
    assert "80 Hz" not in w and "generator" in w  # 2f0 within the margin; the cause named
    assert _raised_lines(a1, off, on, SC) == []  # A1 drives f0 only
    assert _raised_lines(a2, off, off, SC) == []
    # without a disturbance line there (the paper plant's pure base sine: control-off 2f0 at
    # -270 dB) the driven stack's own harmonic is not "raised"
    assert _raised_lines(a2, np.array([1.0, 1e-13, 1e-14]), np.array([1e-3, 3e-4, 1e-4]),
                         SC) == []


def test_a_harmonic_is_raised_only_where_it_is_a_line_both_ways():
    from piezoavc.analysis.harmonics import harmonic_amplitudes
    from piezoavc.control.fxlms import FxLMS, FxLMSParams
    from piezoavc.simulation.plant import Plant
    from piezoavc.simulation.runner import _raised_lines

    a2 = FxLMS(np.array([0.0, 1.0]), FxLMSParams(n_taps=4, mu=0.1),
               generator=Plant.paper(fs=3000.0), generator_gain=1.0, generator_scale=1.0,
               fs=3000.0, name="A2")
    sc = Scenario(f0=60.0, fs=3000.0, seconds=6.0)
    t = np.arange(3000) / sc.fs  # 1 s, whole periods
    rng = np.random.default_rng(1)

    def rec(a1, a3):
        return (a1 * np.sin(2 * np.pi * 60 * t) + a3 * np.sin(2 * np.pi * 180 * t + 0.3)
                + 1e-3 * rng.standard_normal(t.size))

    def said(off, on):
        amp = harmonic_amplitudes(on, sc.fs, sc.f0, 3)
        off_amp = harmonic_amplitudes(off, sc.fs, sc.f0, 3)
        return _raised_lines(a2, off_amp, amp, sc, meas=on, off_meas=off)

    (w,) = said(rec(1.0, 0.01), rec(1e-3, 0.02))  # a real 3f0 line doubled
    assert "A2 raised 180 Hz by 6.0 dB" in w
    assert said(rec(1.0, 0.0), rec(1e-3, 0.02)) == []  # no disturbance line there
    assert said(rec(1.0, 0.0), rec(1e-3, 0.0)) == []  # noise against noise


def test_a_result_repr_is_one_short_line_without_the_signals():
    from piezoavc.simulation.runner import simulate

    res = simulate("A1", None, Scenario(f0=90.0, fs=3200.0, seconds=0.5))
    text = repr(res)
    assert "\n" not in text and len(text) < 160
    assert text.startswith("SimulationResult(A1 at f0=90 Hz, fs=3200 Hz:")
    assert f"{res.attenuation_db:.1f} dB at f0" in text and "array" not in text
