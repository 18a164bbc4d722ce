"""FORC from records as labs take them: other sampling rates, irregular times, partial programmes.

Oracle: a Preisach model with a Gaussian x Gaussian density on a finer grid than the one
identified (so not the fitted class exactly) generates the records; the identified model
must predict an input it never saw (a two-tone from the demagnetised state).
"""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from piezoavc.cli import app
from piezoavc.errors import ParameterError
from piezoavc.hysteresis import PreisachModel
from piezoavc.identification.forc import fit_forc, forc_excitation
from piezoavc.identification.layouts import write_layout
from piezoavc.identification.measurements import Measurement
from piezoavc.identification.record_fit import design_matrix, detect_reversals
from piezoavc.identification.result import nrmse
from piezoavc.identification.synthetic import excitation

E_MAX = 2.5e5
N = 21  # identified grid


def truth_model():
    nodes = np.linspace(-E_MAX, E_MAX, 81)
    a, b = nodes[:, None], nodes[None, :]
    ei, ec = (a + b) / 2, (a - b) / 2
    mu = np.exp(-0.5 * (ei / 1.0e5) ** 2) * np.exp(-0.5 * ((ec - 4e4) / 3e4) ** 2)
    mu = np.tril(mu, -1) + np.diag(0.5 * np.exp(-0.5 * (nodes / 1.5e5) ** 2))
    mu *= 6e-3 / np.sum(np.tril(mu))
    return PreisachModel.from_weights(mu, -E_MAX, E_MAX, interpolation="linear")


def forc_record(truth, *, sampling, rng, noise=0.01, keep=1.0, fs=9000.0):
    """The FORC programme of N nodes, played at ``sampling`` and measured with noise.

    ``sampling``: samples per programme step (1, 4), or ``"irregular"`` (random times,
    2 samples per step on average).  ``keep`` < 1 stops the programme early (a partial
    programme: the curves with the largest reversal fields are missing).
    """
    Ep, _, _ = forc_excitation(-E_MAX, E_MAX, N)
    Ep = Ep[: int(keep * Ep.size)]
    k = np.arange(Ep.size, dtype=float)
    if sampling == "irregular":
        s = np.sort(rng.uniform(0, Ep.size - 1, 2 * Ep.size))
        s = np.unique(np.concatenate([[0.0], s, [Ep.size - 1.0]]))
    else:
        s = np.linspace(0, Ep.size - 1, (Ep.size - 1) * sampling + 1)
    E = np.interp(s, k, Ep)  # the rig's field between programme points: linear ramps
    m = truth.copy()
    m.reset()
    P = m.run(E)
    P = P + noise * np.std(P) * rng.standard_normal(P.size)
    u = -E * 4e-4  # voltage of the paper-like geometry (field_sign -1, h = 0.4 mm)
    u = u + noise * np.std(u) * rng.standard_normal(u.size)
    return {"time": s / fs, "voltage": u, "polarization": P}


def held_out_error(truth, model):
    _, e = excitation(amplitude=0.8 * E_MAX, n_cycles=4, n_transient=1, harmonic=(3, 0.4))
    a, b = truth.copy(), model.copy()
    a.reset()
    b.reset()
    pa, pb = a.run(e), b.run(e)
    return nrmse(pb - pb.mean(), pa - pa.mean())


def test_design_matrix_is_the_model_linear_in_its_table(rng):
    # oracle: superposition; A @ f equals running the model of table f (docs §8.3b)
    E = 2.4e5 * np.sin(np.linspace(0, 9 * np.pi, 300)) * np.linspace(0.1, 1, 300)
    A = design_matrix(E, -E_MAX, E_MAX, 9)
    ii, jj = np.tril_indices(9, -1)
    f = rng.uniform(0, 1e-3, ii.size)
    T = np.zeros((9, 9))
    T[ii, jj] = f
    m = PreisachModel.from_everett(T, -E_MAX, E_MAX)
    np.testing.assert_allclose(A @ f, m.run(E), rtol=1e-12, atol=1e-18)


def test_reversal_detection_counts_the_programme(rng):
    Ep, ai, _ = forc_excitation(-E_MAX, E_MAX, N)
    rev = detect_reversals(Ep + 1e-3 * E_MAX * rng.standard_normal(Ep.size))
    # one reversal curve per node above e_min: i = 1 .. N-1 (the smallest ones are within
    # the 1 % dead band of the noise only for i >= 1 at this grid)
    assert int(rev["forc"].sum()) == N - 1


@pytest.mark.parametrize("sampling", [1, 4, "irregular"])
def test_forc_records_identified_and_predict_held_out(rng, sampling):
    truth = truth_model()
    cols = forc_record(truth, sampling=sampling, rng=rng)
    m = Measurement.from_columns(cols, uniform=False, source=f"forc-{sampling}")
    fit = fit_forc(m, n=N)
    assert fit.success, fit.message
    err = held_out_error(truth, fit.model)
    print(f"sampling {sampling}: held-out NRMSE {err:.3%}, fit {fit.nrmse:.3%}")
    assert err <= 0.03
    if sampling != 1:
        assert fit.metrics["reversal_curves"] == N - 1


def test_partial_programme_and_too_few_curves(rng):
    truth = truth_model()
    m = Measurement.from_columns(forc_record(truth, sampling=2, rng=rng, keep=0.6),
                                 uniform=False)
    fit = fit_forc(m, n=N)
    assert fit.success and fit.metrics["alpha_node_coverage"] < 0.9
    # the unvisited part of the triangle is smoothed, the held-out loop stays inside 5 %
    assert held_out_error(truth, fit.model) <= 0.05
    few = Measurement.from_columns(forc_record(truth, sampling=2, rng=rng, keep=0.04),
                                   uniform=False, source="few.csv")
    with pytest.raises(ParameterError, match="few.csv: column 'field' has [0-2] first-order"):
        fit_forc(few, n=N)


def test_cli_irregular_forc_record_writes_model_and_forc_diagram(tmp_path, rng):
    cols = forc_record(truth_model(), sampling="irregular", rng=rng)
    data, _ = write_layout(tmp_path / "forc.csv", cols, "csv-eu")
    cfg = tmp_path / "grid.toml"
    cfg.write_text(f"[preisach]\nn = {N}\n")
    res = CliRunner().invoke(app, ["identify", "forc", str(data), "--file", str(cfg),
                                   "--out", str(tmp_path / "F")])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "F" / "forc_diagram.png").is_file()
    assert (tmp_path / "F" / "model.json").is_file()
