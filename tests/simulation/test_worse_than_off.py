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
