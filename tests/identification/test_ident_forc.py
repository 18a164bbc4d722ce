"""FORC identification: the Everett table of the generating model from its reversal curves."""

from __future__ import annotations

import numpy as np
import pytest

from piezoavc.actuator import paper_hysteresis
from piezoavc.errors import ParameterError
from piezoavc.identification.forc import fit_forc, forc_excitation, synthesize_forc
from piezoavc.identification.result import nrmse
from piezoavc.identification.synthetic import excitation


def _unseen(truth, model):
    _, e = excitation(amplitude=0.7 * 2.5e5, n_cycles=4, n_transient=1, harmonic=(3, 0.4))
    a, b = truth.copy(), model.copy()
    a.reset()
    b.reset()
    return nrmse(b.run(e), a.run(e))


def test_forc_noise_free_reproduces_the_generating_model():
    truth = paper_hysteresis()
    fr = fit_forc(synthesize_forc(truth, noise=0.0).measurement(), smoothing=0.0)
    assert fr.success
    # oracle: F = (f_a - f_ab)/2 is exact on the nodes, so the tables agree
    np.testing.assert_allclose(np.tril(fr.model.everett_table, -1),
                               np.tril(truth.everett_table, -1), atol=1e-15)
    assert _unseen(truth, fr.model) <= 0.01


@pytest.mark.slow
def test_forc_one_percent_noise_with_gcv_smoothing():
    truth = paper_hysteresis()
    fr = fit_forc(synthesize_forc(truth, noise=0.01, seed=2).measurement())
    assert fr.success and fr.metrics["smoothing_lambda"] > 0
    assert _unseen(truth, fr.model) <= 0.03


def test_forc_programme_shape_and_record_without_reversal_curves():
    E, ai, bj = forc_excitation(-1.0, 1.0, 5)
    assert E.min() == -1.0 and E.max() == 1.0
    # another grid than the programme's: the record path fits it (issue 12)
    truth = paper_hysteresis()
    fr = fit_forc(synthesize_forc(truth, n=11).measurement(), n=12)
    assert fr.success and fr.fixed["method"] == "least squares on the record"
    # a sine record has a single reversal curve: rejected, naming the column
    from piezoavc.identification import synthesize

    m = synthesize(truth, polarization_sensor="direct").measurement()
    with pytest.raises(ParameterError, match="column 'field' has 1 first-order reversal"):
        fit_forc(m)
