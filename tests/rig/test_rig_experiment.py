"""The experiment on the rig: H_hat identified on the rig, controllers unchanged, short runs."""

import json

import numpy as np
import pytest

from piezoavc.control.fxlms import FxLMS
from piezoavc.control.harmonic import HarmonicController
from piezoavc.simulation.rig import RigParams
from piezoavc.studies.experiment import identify_rig_path, make_rig_controller, run_experiment


def test_controllers_are_the_simulation_classes():
    h = np.r_[0.0, 2.7, np.zeros(98)]
    assert type(make_rig_controller("A1e", h_hat=h)) is FxLMS
    a2 = make_rig_controller("A2e")
    assert type(a2) is FxLMS and a2.generator is not None
    assert a2.h[-1] == pytest.approx(RigParams().rig_gain)
    assert type(make_rig_controller("H")) is HarmonicController
    assert make_rig_controller("A2", latency=20).h.size == 22
    with pytest.raises(ValueError, match="controller"):
        make_rig_controller("B7")


def test_identification_on_the_rig_recovers_a_linear_fir_roughly():
    est = identify_rig_path(n_samples=6000, seed=3)
    assert est.h.size == 100
    assert 0.5 < est.info["magnitude"][0] < 10.0  # V/V at 150 Hz, order of G = 2.69
    assert est.info["residual_db"] < -1.0  # a poor linear fit, as the spec notes (-4.3 dB)


@pytest.mark.slow
def test_a1e_and_a2e_attenuate_the_disturbance_line_on_a_short_run(tmp_path):
    r1 = run_experiment("A1e", seed=0, seconds=3.0)
    r2 = run_experiment("A2e", seed=0, seconds=3.0)
    assert r1.attenuation_db[0] > 10.0
    assert r2.attenuation_db[0] > 10.0
    d = r2.to_dict()
    json.dumps(d)
    assert set(d["attenuation_db"]) == {"1", "2", "3", "4"}


def test_inverse_preisach_strategy_on_the_rig():
    from piezoavc.control.inverse import InversePreisachFxLMS

    r = run_experiment("INV", seed=0, seconds=2.0)
    assert r.controller == "INV"
    assert r.attenuation_db[0] > 10.0
    assert "h_hat_fit_percent" in r.info  # identified through the inverse
    h = np.r_[0.0, 2.7, np.zeros(98)]
    assert type(make_rig_controller("INV", h_hat=h)) is InversePreisachFxLMS
