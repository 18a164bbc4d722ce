"""Parametric Preisach fit: identification round trips (simulate, add noise, fit, recover)."""

from __future__ import annotations

import numpy as np
import pytest

from piezoavc.actuator import paper_hysteresis
from piezoavc.hysteresis import PreisachModel
from piezoavc.identification import FitError, average_cycles, fit_preisach, synthesize
from piezoavc.identification.fit import simulate_periodic
from piezoavc.identification.result import nrmse
from piezoavc.identification.synthetic import excitation

GRID = {"e_min": -2.5e5, "e_max": 2.5e5, "n": 51}


def _unseen(model_a, model_b):
    """NRMSE of b against a on an unseen excitation: 70 % amplitude, two-tone (1 + 3)."""
    _, e = excitation(amplitude=0.7 * 2.5e5, n_cycles=4, n_transient=1, harmonic=(3, 0.4))
    a, b = model_a.copy(), model_b.copy()
    a.reset()
    b.reset()
    return nrmse(b.run(e), a.run(e))


@pytest.fixture(scope="module")
def truth():
    # the fitted model class: the package's continuous default, the exact-integral Everett
    # table (fit_preisach's table="auto" is the table the default plant uses)
    return paper_hysteresis()


def test_round_trip_paper_preset_one_percent_noise(truth):
    s = synthesize(truth, noise=0.01, n_cycles=8, seed=11)  # Sawyer-Tower, 2 soft-start cycles
    cyc = average_cycles(s.measurement())
    fr = fit_preisach(cyc, kappa=truth.parameters["kappa"], **GRID)
    assert fr.success, fr.message
    assert _unseen(truth, fr.model) <= 0.01
    weak = set(fr.weakly_identifiable)
    assert weak == {"p_max"}  # N-infinite: amplitude ~ kappa*chi, p_max only via w >> E_max
    for k in set(fr.parameters) - weak:
        true = truth.parameters[k]
        err = fr.parameters[k] - true
        assert abs(err) <= 0.05 * abs(true), k
        # the standard error covers the error (measured |err|/SE <= 2.4 over 13 seeds)
        assert abs(err) <= 3 * fr.standard_errors[k], k


def test_paper_case_one_period_noise_free(truth):
    # one period at 150 Hz, 60 samples (the paper's identification data)
    E = 2.5e5 * np.sin(2 * np.pi * np.arange(60) / 60)
    P = simulate_periodic(truth, E)
    fr = fit_preisach((E, P), kappa=truth.parameters["kappa"], **GRID)
    assert fr.success and fr.nrmse < 1e-6
    for k in ("chi", "e0", "c"):
        assert fr.parameters[k] == pytest.approx(truth.parameters[k], rel=1e-5)


def test_finite_normalisation_recovers_the_surface():
    # N-finite: the amplitude is kappa*p_max; chi enters only through w = 2 p_max/(pi chi).
    # Measured: chi stays identifiable (10 % change -> 0.57 % loop change), unlike p_max
    # under N-infinite (0.01 %).
    m = PreisachModel.from_parameters(0.0074, 1.558e-8, 2.877e4, 0.645, normalisation="finite")
    E = 2.5e5 * np.sin(2 * np.pi * np.arange(60) / 60)
    fr = fit_preisach((E, simulate_periodic(m, E)), normalisation="finite", **GRID)
    assert fr.success
    for k, v in {"p_max": 0.0074, "chi": 1.558e-8, "e0": 2.877e4, "c": 0.645}.items():
        assert fr.parameters[k] == pytest.approx(v, rel=1e-4)


def test_kappa_fold_reproduces_the_loop(truth):
    # kappa held at 1: p_max and chi absorb kappa, the loop is the same
    E = 2.5e5 * np.sin(2 * np.pi * np.arange(60) / 60)
    fr = fit_preisach((E, simulate_periodic(truth, E)), kappa=1.0, **GRID)
    assert fr.success
    k = truth.parameters["kappa"]
    assert fr.parameters["chi"] == pytest.approx(k * truth.parameters["chi"], rel=1e-4)
    assert _unseen(truth, fr.model) < 1e-4


def test_a_wrong_loop_is_a_failed_fit(rng):
    E = 2.5e5 * np.sin(2 * np.pi * np.arange(60) / 60)
    square = np.sign(np.sin(2 * np.pi * np.arange(60) / 60 + 1.0))
    P = 7e-3 * square + 1e-3 * rng.standard_normal(60)
    fr = fit_preisach((E, P), **GRID)
    assert not fr.success
    assert "NRMSE" in fr.message or "converge" in fr.message
    with pytest.raises(FitError, match="preisach fit failed"):
        _ = fr.model
    d = fr.to_dict()
    assert d["success"] is False and set(d["parameters"]) == {"p_max", "chi", "e0", "c"}
