"""Measurement import and validation: every bad-data case names the problem and the column."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.io import savemat

from piezoavc.actuator import StackActuator, paper_hysteresis
from piezoavc.errors import ParameterError
from piezoavc.identification import average_cycles, load_measurement, synthesize
from piezoavc.identification.measurements import (
    Measurement,
    detect_period,
    write_measurement,
)


@pytest.fixture(scope="module")
def synth():
    return synthesize(paper_hysteresis(), noise=0.0, n_cycles=4, n_transient=1,
                      polarization_sensor="direct", seed=3)


def _cols(s):
    return {k: np.array(v) for k, v in s.columns.items()}


@pytest.mark.parametrize("suffix", [".csv", ".npz", ".mat"])
def test_formats_round_trip(tmp_path, synth, suffix):
    p = write_measurement(tmp_path / f"d{suffix}", synth.columns, metadata=synth.metadata)
    m = load_measurement(p, require=["polarization"])
    np.testing.assert_allclose(m.polarization, synth.columns["polarization"], rtol=0, atol=1e-15)
    np.testing.assert_allclose(m.field, synth.truth["field"], rtol=1e-12)


def test_sawyer_tower_conversion_recovers_polarization():
    # oracle: the synthetic capacitor voltage is built from the clean P (docs §6)
    s = synthesize(paper_hysteresis(), noise=0.0, n_cycles=3, seed=0)
    m = s.measurement()
    np.testing.assert_allclose(m.field, s.truth["field"], rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(m.polarization, s.truth["polarization"], rtol=0, atol=1e-12)


def test_velocity_integration_removes_offset_and_drift():
    act = StackActuator.paper()
    s = synthesize(act, noise=0.0, offset=0.05, n_cycles=6, seed=0)  # 5 % DC offset
    cyc = average_cycles(s.measurement())
    ref = s.truth["displacement"][-60:]
    ref = ref - ref.mean()
    err = np.sqrt(np.mean((cyc.displacement - ref) ** 2)) / np.std(ref)
    assert err < 2e-3
    assert cyc.stable_cycles[0] == 2  # the two soft-start cycles are dropped


def test_period_detection(rng):
    t = np.arange(2000) / 9000.0
    x = np.sin(2 * np.pi * 137.0 * t) + 0.01 * rng.standard_normal(t.size)
    assert detect_period(t, x) == pytest.approx(1 / 137.0, rel=1e-4)


def _expect(cols, match, **kw):
    with pytest.raises(ParameterError, match=match):
        Measurement.from_columns(cols, require=["polarization"], **kw)


def test_missing_column(synth):
    c = _cols(synth)
    del c["polarization"]
    _expect(c, "missing column 'polarization' or 'sawyer_tower_voltage'")
    c = _cols(synth)
    del c["time"]
    _expect(c, "missing column 'time'")


def test_misspelt_column(synth):
    c = _cols(synth)
    c["voltge"] = c.pop("voltage")
    _expect(c, "column 'voltge' is not recognised: did you mean 'voltage'")


def test_non_monotone_and_duplicated_time(synth):
    c = _cols(synth)
    c["time"][10] = c["time"][9]
    _expect(c, "column 'time' has duplicated values")
    c = _cols(synth)
    c["time"][10], c["time"][11] = c["time"][11], c["time"][10]
    _expect(c, "column 'time' is not monotone")


def test_nan_rows(synth):
    c = _cols(synth)
    c["polarization"][[5, 7]] = np.nan
    _expect(c, r"column 'polarization' has 2 NaN/inf sample\(s\) at row\(s\) 5, 7")


def test_too_few_samples_per_cycle():
    s = synthesize(paper_hysteresis(), samples_per_cycle=12, n_cycles=8,
                   polarization_sensor="direct")
    m = s.measurement()
    with pytest.raises(ParameterError,
                       match="column 'time' gives 12 samples per cycle.*at least 20"):
        average_cycles(m)


def test_clipped_signal(synth):
    c = _cols(synth)
    lim = 0.8 * c["polarization"].max()
    c["polarization"] = np.minimum(c["polarization"], lim)
    _expect(c, "column 'polarization' is clipped")


def test_less_than_one_cycle(synth):
    c = {k: v[:45] for k, v in _cols(synth).items()}
    m = Measurement.from_columns(c, require=["polarization"])
    with pytest.raises(ParameterError, match="column 'time' spans 0.75 cycles.*at least one full"):
        average_cycles(m, frequency=150.0)


def test_sawyer_tower_needs_capacitance():
    s = synthesize(paper_hysteresis(), n_cycles=2, n_transient=1)
    with pytest.raises(ParameterError, match="'sawyer_tower_voltage' needs series_capacitance"):
        Measurement.from_columns(s.columns, require=["polarization"])


def test_mat_variables(tmp_path, synth):
    p = tmp_path / "rig.mat"
    savemat(p, {"time": synth.columns["time"], "field": synth.truth["field"],
                "polarization": synth.columns["polarization"]})
    m = load_measurement(p, require=["polarization"])
    np.testing.assert_allclose(m.field, synth.truth["field"])
