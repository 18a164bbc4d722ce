"""Voltage-displacement identification: other hysteresis laws predicted, own class recovered."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from piezoavc.actuator import StackActuator
from piezoavc.actuator.stack import PAPER_GEOMETRY, FerroCoefficients
from piezoavc.cli import app
from piezoavc.hysteresis import PreisachModel
from piezoavc.identification import average_cycles, load_model
from piezoavc.identification.layouts import write_layout
from piezoavc.identification.measurements import Measurement
from piezoavc.identification.result import nrmse
from piezoavc.identification.synthetic import excitation
from piezoavc.identification.vx import fit_preisach_vx, fit_stack_vx
from piezoavc.materials import PZT5H

G = PAPER_GEOMETRY
E_MAX = 2.5e5
BETA = 2.7e-8  # held polarization rate, F/m (away from the paper's 2.94e-8)


def bouc_wen(E, *, a=0.3, b=8e-6, c=2e-6, sub=40):
    """Textbook Bouc-Wen stack (n = 1): strain = d33 E - z, dz = a d33 dE - b|dE| z - c dE|z|.

    Written here from the model's equations (RK4 on sub-steps of the field increment),
    independent of any piezoavc hysteresis code.  b, c in m/V (per V/m of field).
    """
    d = PZT5H.d33
    z, prev = 0.0, E[0]
    out = np.empty(E.size)
    for k, e in enumerate(E):
        de = (e - prev) / sub

        def f(zz, de=de):
            return a * d * de - b * abs(de) * zz - c * de * abs(zz)

        for _ in range(sub):
            k1 = f(z)
            k2 = f(z + k1 / 2)
            k3 = f(z + k2 / 2)
            k4 = f(z + k3)
            z += (k1 + 2 * k2 + 2 * k3 + k4) / 6
        prev = e
        out[k] = G.height * (d * e - z)
    return out


def gaussian_preisach(n=101):
    """A Preisach model with a Gaussian x Gaussian density in (E_i, E_c), not eqs. (15)-(16)."""
    nodes = np.linspace(-E_MAX, E_MAX, n)
    a, b = nodes[:, None], nodes[None, :]
    ei, ec = (a + b) / 2, (a - b) / 2
    mu = np.exp(-0.5 * (ei / 1.2e5) ** 2) * np.exp(-0.5 * ((ec - 3e4) / 2.5e4) ** 2)
    mu = np.tril(mu, -1) + np.diag(0.6 * np.exp(-0.5 * (nodes / 2e5) ** 2))  # reversible part
    mu *= 7e-3 / np.sum(np.tril(mu))
    return PreisachModel.from_weights(mu, -E_MAX, E_MAX, interpolation="linear")


def _record(displacement_of_field, rng, *, amplitude=90.0, noise=0.01):
    """150 Hz, 60 samples per cycle, 6 cycles (2 soft start), 1 % noise on both channels."""
    t, u = excitation(amplitude=amplitude, frequency=150.0, samples_per_cycle=60, n_cycles=6,
                      n_transient=2)
    x = displacement_of_field(G.field(u))
    um = u + noise * np.std(u) * rng.standard_normal(u.size)
    xm = x + noise * np.std(x) * rng.standard_normal(x.size)
    return {"time": t, "voltage": um, "displacement": xm}


def _unseen():
    """Inputs the fit never saw: a half-amplitude sine and two two-tones (V)."""
    kw = {"frequency": 150.0, "samples_per_cycle": 60, "n_cycles": 6, "n_transient": 2}
    return {"half-amplitude sine": excitation(amplitude=45.0, **kw)[1],
            "two-tone 150+300 Hz": excitation(amplitude=85.0, harmonic=(2, 0.5), **kw)[1],
            "two-tone 150+450 Hz": excitation(amplitude=85.0, harmonic=(3, 0.4), **kw)[1]}


# Bouc-Wen's minor loops are not congruent (it is not a Preisach operator): the inner loops
# of the 150+450 Hz two-tone are predicted to ~3.9 % by any Preisach model fitted to a sine
# (measured; a model fitted to that two-tone misses the sine by 9 %).  The other inputs, and
# every input of the Preisach generator, are held to the 3 %.
LIMITS = {"bouc-wen": {"two-tone 150+450 Hz": 0.05}, "gaussian-preisach": {}}


def _prediction_errors(act, truth_of_field):
    out = {}
    for name, u in _unseen().items():
        x_true = truth_of_field(G.field(u))
        x_pred = np.asarray(act.copy().simulate(u).displacement)
        out[name] = nrmse(x_pred - x_pred.mean(), x_true - x_true.mean())
    return out


def _stack(hyst, beta=BETA):
    return StackActuator(G, PZT5H, FerroCoefficients(0, 0, 0, 0, 0, 0, beta), hyst)


def test_scaling_invariance_that_v_x_cannot_resolve(rng):
    # (V-x 2): (P_pres, beta, d, g) -> (s P_pres, s beta, d/s, g/s) leaves delta unchanged
    from piezoavc.actuator.stack import PAPER_COEFFICIENTS as K

    hyst = gaussian_preisach(41)
    s = 1.7
    act = StackActuator(G, PZT5H, K, hyst)
    scaled = StackActuator(G, PZT5H, FerroCoefficients(
        K.d311 / s, K.d312 / s, K.d313 / s, K.d333 / s, K.g331 / s, K.g333 / s, K.beta * s),
        PreisachModel.from_everett(s * hyst.everett_table, -E_MAX, E_MAX))
    u = 90 * np.sin(np.linspace(0, 8 * np.pi, 480)) * np.linspace(0.2, 1, 480)
    d1, d2 = act.simulate(u), scaled.simulate(u)
    np.testing.assert_allclose(d2.displacement, d1.displacement, rtol=1e-9, atol=1e-18)
    # while the charge channel sees the scale
    assert nrmse(d2.polarization, d1.polarization) > 0.05


@pytest.mark.parametrize("generator", ["bouc-wen", "gaussian-preisach"])
def test_other_hysteresis_laws_predicted_within_3_percent(rng, generator):
    if generator == "bouc-wen":
        truth = bouc_wen
    else:
        act_true = _stack(gaussian_preisach(), beta=PZT5H.eps33_T)

        def truth(E):
            return np.asarray(act_true.copy().simulate(G.voltage(E)).displacement)

    m = Measurement.from_columns(_record(truth, rng), geometry=G, source=generator)
    fit = fit_stack_vx(m, material=PZT5H, beta=BETA, n=26, e_min=-E_MAX, e_max=E_MAX)
    assert fit.success, fit.message
    assert fit.metrics["nrmse_displacement"] < fit.metrics["nrmse_linear_fitted_gain"] / 3
    errors = _prediction_errors(fit.model, truth)
    assert all(v <= LIMITS[generator].get(k, 0.03) for k, v in errors.items()), errors


def _own_class_truth():
    # the class fit_preisach fits by default: the exact-integral table (table="auto")
    hyst = PreisachModel.from_parameters(0.05, 2.2e-8, 3.6e4, 0.55, -E_MAX, E_MAX, 41,
                                         normalisation="infinite", kappa=1.8, table="exact")
    return hyst, _stack(hyst)


def test_own_model_class_parameters_within_3_standard_errors_over_12_seeds():
    hyst, act = _own_class_truth()
    truth = hyst.parameters
    claimed: set[str] = set()
    worst = 0.0
    for seed in range(12):
        rng = np.random.default_rng(1000 + seed)
        cols = _record(lambda E: np.asarray(act.copy().simulate(G.voltage(E)).displacement),
                       rng)
        cyc = average_cycles(Measurement.from_columns(cols, geometry=G))
        fit = fit_preisach_vx(cyc, geometry=G, material=PZT5H, beta=BETA, kappa=1.8,
                              normalisation="infinite", e_min=-E_MAX, e_max=E_MAX, n=41)
        assert fit.success, fit.message
        for k, ok in fit.identifiable.items():
            if not ok:
                continue
            claimed.add(k)
            z = abs(fit.parameters[k] - truth[k]) / fit.standard_errors[k]
            worst = max(worst, z)
            assert z <= 3.0, (seed, k, fit.parameters[k], truth[k], fit.standard_errors[k])
    # the surface's shape and its amplitude are claimed (p_max is the weak one under
    # N-infinite, docs §8.4)
    assert {"chi", "e0", "c"} <= claimed, claimed


def test_cli_v_x_record_gives_a_stack_model_for_control(tmp_path, rng):
    cols = _record(bouc_wen, rng)
    data, _ = write_layout(tmp_path / "bench.csv", cols, "csv-units")
    r = CliRunner()
    res = r.invoke(app, ["identify", "stack", str(data), "--out", str(tmp_path / "S")])
    assert res.exit_code == 0, res.output
    act = load_model(tmp_path / "S" / "model.json")
    assert isinstance(act, StackActuator)
    errors = _prediction_errors(act, bouc_wen)
    assert all(v <= LIMITS["bouc-wen"].get(k, 0.03) for k, v in errors.items()), errors
    rep = json.loads((tmp_path / "S" / "fit_report.json").read_text())
    assert rep["identifiable"] == {"beta": False}
    assert any("charge channel" in n for n in rep["notes"])
    # the parametric fit of the same record, and FORC's refusal of a sine record
    res = r.invoke(app, ["identify", "preisach", str(data), "--out", str(tmp_path / "P")])
    assert res.exit_code == 0, res.output
    # the parametric model as the hysteresis of the V-x stack (rescaled to the record)
    res = r.invoke(app, ["identify", "stack", str(data), "--preisach",
                         str(tmp_path / "P" / "model.json"), "--out", str(tmp_path / "S2")])
    assert res.exit_code == 0, res.output
    assert isinstance(load_model(tmp_path / "S2" / "model.json"), StackActuator)
    res = r.invoke(app, ["identify", "forc", str(data), "--out", str(tmp_path / "F")])
    assert res.exit_code == 2 and "first-order reversal curve" in res.output
    assert not (tmp_path / "F").exists()


def test_vibrometer_velocity_record(rng):
    # a laser vibrometer instead of a displacement sensor: integrated, drift removed
    hyst, act = _own_class_truth()
    from piezoavc.identification import synthesize

    s = synthesize(act, noise=0.01, offset=0.02, n_cycles=6, motion_sensor="velocity",
                   polarization_sensor="direct", seed=int(rng.integers(1 << 30)))
    cols = {k: v for k, v in s.columns.items() if k != "polarization"}
    m = Measurement.from_columns(cols, geometry=G)
    fit = fit_stack_vx(m, material=PZT5H, beta=BETA, n=26, e_min=-E_MAX, e_max=E_MAX)
    assert fit.success, fit.message
    x = s.truth["displacement"]
    pred = np.asarray(fit.model.copy().simulate(G.voltage(s.truth["field"])).displacement)
    assert nrmse(pred - pred.mean(), x - x.mean()) <= 0.03
    # the parametric fit through the cycle average (spectral integration)
    pf = fit_preisach_vx(average_cycles(m), geometry=G, material=PZT5H, beta=BETA, kappa=1.8,
                         e_min=-E_MAX, e_max=E_MAX, n=41)
    assert pf.success
    assert abs(pf.parameters["e0"] - hyst.parameters["e0"]) <= 3 * pf.standard_errors["e0"]
