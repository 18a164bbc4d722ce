"""Issue 4 "Must show" lines on the continuous plant (primary = frozen measurement)."""

import json

import pytest
from typer.testing import CliRunner

from piezoavc.cli import app


@pytest.mark.slow
def test_reproduce_table1_musts(tmp_path):
    js = tmp_path / "t1.json"
    r = CliRunner().invoke(app, ["reproduce", "table1", "--out", str(tmp_path / "o"), "--json",
                                 str(js)])
    assert r.exit_code == 0, r.output
    assert "| continuous | A1 |" in r.output
    d = json.loads(js.read_text())
    assert set(d) >= {"reference", "off", "A1", "A2", "H", "staircase"}
    for name in ("A1", "A2", "H"):
        assert set(d[name]) == {"attenuation_db", "level_db", "band_level_db"}
        assert set(d[name]["level_db"]) == {"1", "2", "3"}
        assert set(d["staircase"][name]) == {"attenuation_db", "level_db", "band_level_db"}
    a1, a2, h = d["A1"], d["A2"], d["H"]
    assert a1["attenuation_db"] >= 20
    assert a2["attenuation_db"] >= 35
    assert a1["level_db"]["2"] - a2["level_db"]["2"] >= 14
    assert a1["level_db"]["3"] - a2["level_db"]["3"] >= 30
    assert max(h["level_db"].values()) <= -50
