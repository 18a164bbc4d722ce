"""Every kind of result folder loads back into its type (:func:`piezoavc.results.load`), and the
report is drawn from the loaded object (issue 21, "a result folder of every kind loads back and
report uses it").

Oracle: the values the command returned (or, for the commands that return nothing, the JSON
file it wrote, read with :mod:`json`), compared with the typed object's, exactly.  The folders
are made by the real commands with short runs (off-paper f0 / fs where the command takes them:
the ``made`` fixture of ``conftest.py``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from piezoavc.errors import ParameterError
from piezoavc.results import KINDS, kind_of, load

pytestmark = pytest.mark.slow

MADE_KINDS = tuple(k for k in KINDS if k not in ("calibrate-multi", "multipath"))
"""Every kind but the two of a multichannel backend (made against JACK in
tests/realtime/test_multichannel_cli.py, which loads and reports them)."""


def _json(folder: Path, name: str) -> dict:
    return json.loads((folder / name).read_text("utf-8"))


@pytest.mark.parametrize("kind", MADE_KINDS)
def test_every_kind_loads_into_its_type_with_a_one_line_repr(made, kind):
    folder, _ = made[kind]
    assert kind_of(folder) == kind
    res = load(folder)
    text = repr(res)
    assert "\n" not in text and len(text) < 300, text
    assert "array(" not in text and "[[" not in text, text
    expected = {"simulate": "SimulationResult", "table1": "Table1Result",
                "experiment": "ExperimentResult", "sweep": "SweepResult",
                "identify": "IdentifyResult", "actuator": "ActuatorStudy", "run": "RunLog",
                "calibrate": "CalibrationResult", "path": "PathResult",
                "platform": "PlatformResult", "platform-study": "PlatformStudyResult"}[kind]
    assert type(res).__name__ == expected and text.startswith(expected + "(")


def test_the_objects_inside_have_one_line_reprs_too(made):
    for obj in (load(made["path"][0]).path, load(made["identify"][0]).fit):
        text = repr(obj)
        assert "\n" not in text and "array(" not in text and len(text) < 200, text


def test_simulate_values_are_the_returned_ones(made):
    folder, data = made["simulate"]
    res = load(folder)
    assert res.level_db == {int(k): v for k, v in data["level_db"].items()}
    assert set(res.level_db) == set(range(1, res.amplitude.size + 1))  # int keys
    assert (res.f0, res.fs) == (130.0, 2000.0) == (data["f0"], data["fs"])
    assert res.attenuation_db == data["attenuation_db"]


def test_table1_values_are_the_returned_ones(made):
    folder, data = made["table1"]
    res = load(folder)
    for plant, block in (("continuous", data), ("staircase", data["staircase"])):
        assert res.plants[plant]["off"].level_db == block["off"]["level_db"]  # int keys both
        assert res.reference_m_s2[plant] == block["off"]["reference_m_s2"]
        for name in ("A1", "A2", "H"):
            lv = res.plants[plant][name]
            assert lv.level_db == block[name]["level_db"], (plant, name)
            assert lv.band_level_db == block[name]["band_level_db"]
            assert lv.attenuation_db == block[name]["attenuation_db"]
    assert set(res.plants["continuous"]["A1"].level_db) == {1, 2, 3}
    assert res.notes["A2_after_6s"].level_db == data["notes"]["A2_after_6s"]["level_db"]
    assert (res.f0, res.fs) == (data["settings"]["f0_hz"], data["settings"]["fs_hz"])


def test_experiment_values_are_the_returned_ones(made):
    folder, summary = made["experiment"]
    res = load(folder)
    assert list(res.controllers) == ["A1e", "H"]
    for c, line in res.controllers.items():
        s = summary[c]
        for q in ("attenuation_db", "min", "max", "band_attenuation_db"):
            assert getattr(line, q) == s[q], (c, q)  # the study's dicts are int-keyed too
        assert (line.error_rms_V, line.off_rms_V) == (s["error_rms_V"], s["off_rms_V"])
        assert line.per_seed[0]["attenuation_db"] == s["per_seed"][0]["attenuation_db"]
        assert line.paper_attenuation_db is None  # off the paper's operating point
    assert res.control_off_db_re_f0["rig"] == summary["control_off_db_re_f0"]["rig"]
    assert (res.f0, res.fs) == (120.0, 2000.0)


def test_sweep_loads_its_table_and_spec(made):
    folder, ran = made["sweep"]
    res = load(folder)
    assert res.spec.hash == ran.spec.hash and res.n_runs == ran.n_runs == 2
    assert res.complete and res.status_counts == ran.status_counts
    cols = [c for c in ran.table.columns if c != "wall_s"]
    a, b = ran.table[cols], res.table[cols]
    for c in cols:
        x, y = a[c].to_numpy(), b[c].to_numpy()
        if x.dtype.kind == "f":
            assert np.array_equal(x, y, equal_nan=True), c
        else:
            assert [str(v) for v in x] == [str(v) for v in y], c


def test_identify_loads_the_fit_and_the_model(made):
    folder, _ = made["identify"]
    res = load(folder)
    rep = _json(folder, "fit_report.json")
    assert res.kind == rep["kind"] == "preisach"
    assert res.fit.parameters == {k: float(v) for k, v in rep["parameters"].items()}
    assert res.fit.standard_errors == {k: float(v) for k, v in rep["standard_errors"].items()}
    assert res.fit.nrmse == rep["nrmse"] and res.fit.success is rep["success"]
    assert res.fit.model is res.model and type(res.model).__name__ == "PreisachModel"
    assert json.loads(json.dumps(res.fit.to_dict())) == {k: v for k, v in rep.items()
                                                        if k in res.fit.REPORT_KEYS}


def test_actuator_run_calibrate_path_values_are_the_written_ones(made):
    act = load(made["actuator"][0])
    s = _json(made["actuator"][0], "summary.json")
    assert (act.amplitude_V, act.frequency_Hz) == (80.0, 90.0)
    rel = act.summary["displacement_harmonics"]["nonlinear"]["relative_db"]
    assert rel == {int(k): v for k, v in
                   s["displacement_harmonics"]["nonlinear"]["relative_db"].items()}
    log = load(made["run"][0])
    meta = _json(made["run"][0], "run.json")
    assert log.u.size == meta["n_samples"] and log.stop_reason == meta["stop_reason"]
    assert log.info == meta["info"]
    att = meta["attenuation_db"]  # against the control-off baseline, lines named f0, 2f0 ...
    assert log.attenuation_db == {1 if k == "f0" else int(k[:-2]): v for k, v in att.items()
                                  if k != "total"}
    assert log.total_attenuation_db == att["total"] and len(log.attenuation_db) >= 2
    cal = load(made["calibrate"][0])
    c = _json(made["calibrate"][0], "calibration.json")
    assert cal.latency_samples == c["latency_samples"] and cal.gain == c["gain"]
    assert list(cal.magnitude) == c["magnitude"]
    p = load(made["path"][0])
    d = _json(made["path"][0], "path.json")
    assert np.array_equal(p.path.h, d["h"]) and p.path.fs == d["fs"]
    assert p.delay_samples == d["info"]["delay_samples"] and p.f0 == d["info"]["f0"]


def test_an_old_folder_without_the_kind_field_still_loads(made, tmp_path):
    import shutil

    src, _ = made["simulate"]
    old = tmp_path / "old"
    shutil.copytree(src, old)
    d = _json(old, "result.json")
    d.pop("kind")
    (old / "result.json").write_text(json.dumps(d))
    assert kind_of(old) == "simulate" and load(old).level_db == load(src).level_db


def test_a_folder_of_no_kind_is_one_line(tmp_path):
    (tmp_path / "data.csv").write_text("a\n1\n")
    with pytest.raises(ParameterError, match="not a result folder") as exc:
        load(tmp_path)
    assert "\n" not in str(exc.value)
    (tmp_path / "table1.json").write_text("{}")
    with pytest.raises(ParameterError, match="not a reproduce table1 folder"):
        load(tmp_path)


@pytest.mark.parametrize("kind", MADE_KINDS)
def test_report_draws_from_the_loaded_result(made, kind, monkeypatch):
    from piezoavc import results
    from piezoavc.report import detect_kind, render_report
    from piezoavc.report.figures import report_figures

    folder, _ = made[kind]
    seen = []
    real = results.load

    def spy(f):
        seen.append(Path(f))
        return real(f)

    monkeypatch.setattr(results, "load", spy)
    html = render_report(folder)
    assert seen and seen[0] == folder, "the report reads the folder through results.load"
    figs = report_figures(folder, detect_kind(folder))
    if kind in ("simulate", "table1", "experiment", "sweep", "identify", "run"):
        assert figs, kind
    assert html.count("(drawn by the report)") == len(figs)


def test_platform_values_are_the_written_ones(made):
    res = load(made["platform"][0])
    d = _json(made["platform"][0], "result.json")
    assert res.level_db[2][1] == d["level_db"]["2"]["1"]
    assert res.attenuation_db == {int(j): v for j, v in d["attenuation_db"].items()}
    study = load(made["platform-study"][0])
    s = _json(made["platform-study"][0], "results.json")
    assert len(study.points) == len(s["points"]) and study.study == "sensors"
    assert study.points[-1]["level_db"][0][1] == s["points"][-1]["level_db"]["0"]["1"]
