"""Model files (exact reproduction, schema errors) and the identify CLI (no output on failure)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from piezoavc.actuator import StackActuator, paper_hysteresis
from piezoavc.cli import app
from piezoavc.errors import ParameterError
from piezoavc.hysteresis import PreisachModel
from piezoavc.identification import load_model
from piezoavc.identification.modelfile import SCHEMA_VERSION, save_model


def _field():
    return 2.4e5 * np.sin(2 * np.pi * np.arange(300) / 60) * np.linspace(0.3, 1, 300)


def test_preisach_file_reproduces_exactly(tmp_path):
    m = paper_hysteresis()
    save_model(tmp_path / "m.json", m)
    doc = json.loads((tmp_path / "m.json").read_text())
    assert set(doc["parameters"]) == {"p_max", "chi", "e0", "c"}
    m2 = load_model(tmp_path / "m.json")
    assert isinstance(m2, PreisachModel)
    assert np.array_equal(m2.everett_table, m.everett_table)
    assert np.array_equal(m2.run(_field()), m.copy().run(_field()))


def test_everett_and_stack_files_reproduce_exactly(tmp_path):
    f = PreisachModel.from_everett(paper_hysteresis().everett_table * 1.1, -2.5e5, 2.5e5)
    save_model(tmp_path / "f.json", f)
    assert np.array_equal(load_model(tmp_path / "f.json").run(_field()), f.run(_field()))
    act = StackActuator.paper()
    save_model(tmp_path / "s.json", act)
    act2 = load_model(tmp_path / "s.json")
    assert isinstance(act2, StackActuator)
    u = 100 * np.sin(2 * np.pi * np.arange(180) / 60)
    assert np.array_equal(act2.simulate(u).displacement, act.simulate(u).displacement)


def test_newer_schema_and_missing_fields(tmp_path):
    save_model(tmp_path / "m.json", paper_hysteresis())
    doc = json.loads((tmp_path / "m.json").read_text())
    doc["schema_version"] = SCHEMA_VERSION + 1
    (tmp_path / "new.json").write_text(json.dumps(doc))
    with pytest.raises(ParameterError, match="schema_version=2 is newer.*upgrade piezoavc"):
        load_model(tmp_path / "new.json")
    doc["schema_version"] = SCHEMA_VERSION
    del doc["preisach"]["parameters"]["chi"]
    (tmp_path / "miss.json").write_text(json.dumps(doc))
    with pytest.raises(ParameterError, match="missing field 'preisach.parameters.chi'"):
        load_model(tmp_path / "miss.json")


@pytest.mark.slow
def test_cli_measure_identify_preisach_and_stack(tmp_path):
    r = CliRunner()
    data = tmp_path / "data.csv"
    res = r.invoke(app, ["measure", "synth", "--noise", "0.01", "--out", str(data)])
    assert res.exit_code == 0, res.output
    res = r.invoke(app, ["identify", "preisach", str(data), "--out", str(tmp_path / "P")])
    assert res.exit_code == 0, res.output
    for name in ("model.json", "fit_report.json", "summary.md", "pe_loop.png",
                 "residuals.png"):
        assert (tmp_path / "P" / name).is_file()
    res = r.invoke(app, ["identify", "stack", str(data), "--preisach",
                         str(tmp_path / "P" / "model.json"), "--out", str(tmp_path / "S")])
    assert res.exit_code == 0, res.output
    assert isinstance(load_model(tmp_path / "S" / "model.json"), StackActuator)
    assert (tmp_path / "S" / "displacement_time.png").is_file()
    rep = json.loads((tmp_path / "S" / "fit_report.json").read_text())
    assert rep["metrics"]["linear_over_nonlinear"] >= 3


def test_cli_bad_data_writes_nothing(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("time,voltge,polarization\n" + "\n".join(
        f"{k / 9000},{np.sin(k / 9.5)},{np.sin(k / 9.5)}" for k in range(200)) + "\n")
    res = CliRunner().invoke(app, ["identify", "preisach", str(bad), "--out",
                                   str(tmp_path / "out")])
    assert res.exit_code == 2
    assert "column 'voltge' is not recognised: did you mean 'voltage'" in res.output
    assert not (tmp_path / "out").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["bad.csv"]
