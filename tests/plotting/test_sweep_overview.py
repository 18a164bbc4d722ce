"""The sweep overview figure takes the numeric swept columns, whatever dtype pandas gives text."""

import pandas as pd

from piezoavc.plotting.sweeps import save_sweep_overview


def test_overview_skips_text_columns_of_any_dtype(tmp_path):
    df = pd.DataFrame({
        "run.controller": ["H", "H", "H"],
        "run.plant": pd.array(["rig", "rig", "rig"], dtype="string"),  # pandas' StringDtype
        "run.f0": [40.0, 60.0, 90.0], "status": ["ok", "ok", "warning"],
        "atten_h1_db": [40.0, 42.0, 38.0]})
    files = save_sweep_overview(df, tmp_path, swept=["run.controller", "run.plant", "run.f0"])
    assert [p.rsplit("/", 1)[-1] for p in map(str, files)] == ["overview.png"]
    assert (tmp_path / "overview.png").stat().st_size > 0
    assert save_sweep_overview(df, tmp_path, swept=["run.plant"]) == []
