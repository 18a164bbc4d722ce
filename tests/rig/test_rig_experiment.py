"""The experiment on the rig: H_hat identified on the rig, controllers unchanged, short runs."""

import json

import numpy as np
import pytest

from piezoavc.control.fxlms import FxLMS
from piezoavc.control.harmonic import HarmonicController
from piezoavc.simulation.rig import RigParams
from piezoavc.studies.experiment import (
    identify_rig_path,
    make_rig_controller,
    run_experiment,
    target_checks,
)


def test_controllers_are_the_simulation_classes():
    h = np.r_[0.0, 2.7, np.zeros(98)]
    assert type(make_rig_controller("A1e", h_hat=h)) is FxLMS
    a2 = make_rig_controller("A2e")
    assert type(a2) is FxLMS and a2.generator is not None
    assert a2.h[-1] == pytest.approx(RigParams().rig_gain)
    assert type(make_rig_controller("H")) is HarmonicController
    d = RigParams().chain_delay_samples
    assert make_rig_controller("A2", latency=20).h.size == 20 + d + 1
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


@pytest.mark.slow
def test_experiment_targets_on_frozen_weights_over_two_seeds():
    # Issue 5 "Must show", measured as the study does (12 s adaptation, frozen, 1 s
    # exact bins), mean of two seeds: A1e >= 25 dB at 150 Hz and -6...+4 dB at 300-600 Hz;
    # A2e >= 25 dB at 150 Hz, >= 3 dB better than A1e at 300 Hz and >= 6 dB at 450/600 Hz;
    # H better than A2e at every harmonic.
    seeds = (0, 1)
    p = RigParams()
    h_hat = identify_rig_path(p, seed=0).h
    att = {}
    for name in ("A1e", "A2e", "H"):
        kw = {"h_hat": h_hat} if name == "A1e" else {}
        att[name] = np.mean([run_experiment(name, p, seed=s, **kw).attenuation_db
                             for s in seeds], axis=0)
    checks = target_checks(_summary(att["A1e"], att["A2e"], att["H"]))
    assert len(checks) == 6 and all(checks.values()), (checks, att)


def _summary(a1, a2, h):
    return {c: {"attenuation_db": dict(zip("1234", v, strict=True))}
            for c, v in (("A1e", a1), ("A2e", a2), ("H", h))}


def test_target_checks_pass_and_fail_on_the_numbers():
    good = target_checks(_summary([30, 0, 1, -1], [40, 5, 10, 10], [50, 20, 20, 20]))
    assert all(good.values()) and len(good) == 6
    bad = target_checks(_summary([24, 7, 1, -5], [40, 5, 5, 10], [39, 20, 20, 20]))
    assert not bad["A1e >= 25 dB at 150 Hz"]
    assert not bad["A1e changes 300-600 Hz by -6...+4 dB"]  # 7 dB down, 5 dB up
    assert not bad["A2e - A1e >= 3 dB at 300 Hz"]
    assert not bad["A2e - A1e >= 6 dB at 450 and 600 Hz"]
    assert not bad["H beats A2e at every harmonic"]
    assert bad["A2e >= 25 dB at 150 Hz"]


@pytest.mark.slow
def test_reproduce_experiment_cli_writes_every_output(tmp_path):
    from typer.testing import CliRunner

    from piezoavc.cli import app

    out, js = tmp_path / "exp", tmp_path / "exp.json"
    r = CliRunner().invoke(app, ["reproduce", "experiment", "--out", str(out), "--json",
                                 str(js), "--seeds", "1", "--seconds", "2"])
    assert r.exit_code == 0, r.output
    for name in ("experiment.json", "attenuation.csv", "summary.md", "spectra.npz",
                 "fig17_error_spectra.png"):
        assert (out / name).stat().st_size > 0, name
    d = json.loads(js.read_text())
    assert set(d) == {"A1e", "A2e", "H", "INV"}
    assert all(set(v["attenuation_db"]) == {"1", "2", "3", "4"} for v in d.values())
    md = (out / "summary.md").read_text()
    assert "| A1e |" in md and ("PASS" in md or "FAIL" in md) and "4th-order" in md
