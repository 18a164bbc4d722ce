"""Stack coefficient fit: round trip on synthetic Sawyer-Tower + vibrometer data, 1 % noise."""

from __future__ import annotations

import numpy as np
import pytest

from piezoavc.actuator import FerroCoefficients, StackActuator, paper_hysteresis
from piezoavc.identification import average_cycles, fit_preisach, fit_stack, synthesize
from piezoavc.materials import PZT5H

ZERO_START = FerroCoefficients(0, 0, 0, 0, 0, 0, beta=PZT5H.eps33_T)


@pytest.fixture(scope="module")
def cycle():
    s = synthesize(StackActuator.paper(), noise=0.01, n_cycles=8, seed=5)
    return average_cycles(s.measurement())


@pytest.mark.parametrize("start", [None, ZERO_START], ids=["paper-start", "zero-start"])
def test_stack_fit_with_the_true_preisach(cycle, start):
    fr = fit_stack(cycle, paper_hysteresis(), start=start, correct_preisach=False)
    assert fr.success, fr.message
    assert fr.metrics["nrmse_displacement"] <= 0.02
    assert fr.metrics["linear_over_nonlinear"] >= 3
    assert fr.parameters["beta"] == pytest.approx(2.94e-8, rel=0.01)
    # only beta and one stiffness combination are visible in free-stack data
    assert {"d311", "d312", "g331", "g333"} <= set(fr.weakly_identifiable)


def test_stack_fit_chain_from_the_fitted_p3_loop(cycle):
    # the Preisach model fitted to the measured P3 is not P_pres: the affine correction
    pre = fit_preisach(cycle, e_min=-2.5e5, e_max=2.5e5).model
    fr = fit_stack(cycle, pre, start=ZERO_START)
    assert fr.success, fr.message
    assert fr.metrics["nrmse_displacement"] <= 0.02
    assert fr.metrics["linear_over_nonlinear"] >= 3
    act = fr.model
    res = act.simulate(100 * np.sin(np.linspace(0, 2 * np.pi, 61)))
    assert res.displacement.shape == (61,)
