"""The robustness study's spec, rows, figures and table on a few short runs."""

import json

import numpy as np
import pandas as pd

from piezoavc.sweeps.scenario import execute_run
from piezoavc.sweeps.spec import parse_text
from piezoavc.sweeps.studies import study_outputs, study_text


def test_study_spec_parses_and_takes_seconds():
    text = study_text("robustness", seconds=7.0)
    assert "seconds = 7.0" in text
    parse_text(text)


def test_study_outputs_from_short_runs(tmp_path):
    ctx = {"preset": "paper", "config_file": None, "config": {},
           "run": {"seconds": 3.0, "n_harmonics": 2, "f0": 110.0, "fs": 2000.0}}
    params = [
        {"run.controller": "A1", "run.drift": "sine", "run.drift_amplitude": 0.02,
         "run.drift_rate": 1.0},
        {"run.controller": "A1", "run.path_gain": 0.6, "run.path_delay": 1e-3,
         "run.path_time": 1.5, "run.online": True},
        {"run.controller": "A1", "run.snr": 40.0, "run.plant": "paper"},
    ]
    (tmp_path / "runs").mkdir()
    rows = []
    for i, p in enumerate(params):
        r = execute_run(ctx, i, 1, p)
        assert r["status"] == "ok", r["error"]
        r["run_id"] = f"{i:05d}"
        (tmp_path / "runs" / f"{i:05d}.json").write_text(json.dumps(r))
        rows.append({k: v for k, v in r.items() if k != "windows_json"})
    w = json.loads(json.loads((tmp_path / "runs" / "00000.json").read_text())["windows_json"])
    assert len(w["t_s"]) == 4 and np.all(np.isfinite(w["atten_db"]["1"]))
    table = pd.DataFrame(rows)
    figs = study_outputs("robustness", table, tmp_path)
    assert sorted(figs) == ["figures/robustness_drift_rate.png", "figures/robustness_snr.png",
                            "figures/robustness_time.png"]
    md = (tmp_path / "robustness.md").read_text()
    assert "| A1 online | - | ok |" in md
    # the drift row's verdict follows its number (3 s runs: no window after 5 s -> n/a)
    assert "| A1 | 1 | ok | n/a |" in md
    assert "## Sensor SNR" in md and "| paper | A1 |" in md
