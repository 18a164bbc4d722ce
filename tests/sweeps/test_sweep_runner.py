"""Run folders: tidy table, failures recorded, resume computes only missing runs, refusal."""

import json
import math

import numpy as np
import pandas as pd
import pytest

from piezoavc.analysis import convergence_time
from piezoavc.errors import ParameterError
from piezoavc.sweeps.runner import run_sweep

TINY = """
[sweep]
name = "tiny"
seed = 3
[run]
seconds = 1.0
supervise = false  # mu = 5 then diverges (the last resort is what is tested)
[grid]
run.controller = ["A1", "A2"]
run.mu = [0.05, 5.0]
"""


def test_serial_sweep_table_failures_and_resume(write_spec, tmp_path, monkeypatch):
    spec = write_spec(TINY)
    out = tmp_path / "run"
    res = run_sweep(spec, out, backend="serial", progress=False)
    t = res.table
    assert len(t) == 4 and res.n_computed == 4
    assert list(t["index"]) == [0, 1, 2, 3]
    for c in ["run.controller", "run.mu", "status", "error", "atten_h1_db", "atten_h3_db",
              "band_atten_h1_db", "convergence_time_s", "seed"]:
        assert c in t.columns
    # mu = 5 diverges: recorded with its sample and cause, not fatal
    bad = t[t["run.mu"] == 5.0]
    assert set(bad["status"]) == {"diverged"}
    assert all("sample" in e and "cause" in e for e in bad["error"])
    assert bad["atten_h1_db"].isna().all()
    good = t[t["run.mu"] == 0.05]
    assert set(good["status"]) == {"ok"} and (good["atten_h1_db"] > 10).all()
    # parquet and csv hold the same table
    pq = pd.read_parquet(out / "results.parquet")
    csv = pd.read_csv(out / "results.csv", keep_default_na=False, na_values=[""])
    assert pq.drop(columns="error").equals(t.drop(columns="error"))
    np.testing.assert_array_equal(csv["atten_h1_db"].to_numpy(), pq["atten_h1_db"].to_numpy())
    # without a parquet engine (pyarrow is the `parquet` extra) the CSV is the table, and it
    # loads back with the same values and column types
    from piezoavc.sweeps import runner as R

    monkeypatch.setattr(R, "has_parquet", lambda: False)
    (out / "results.parquet").unlink()
    R.write_tables(out)
    assert not (out / "results.parquet").exists()
    back = R.load_table(out)
    pd.testing.assert_frame_equal(back.drop(columns="error"), t.drop(columns="error"),
                                  check_dtype=False)
    assert list(back["error"]) == list(t["error"]) and back["run_id"].tolist() == \
        t["run_id"].tolist()
    monkeypatch.undo()
    # complete folder: a rerun computes nothing
    again = run_sweep(spec, out, backend="serial", progress=False)
    assert again.n_computed == 0 and again.n_done_before == 4
    # lose two runs: only those are computed, with identical rows
    before = {p.name: p.read_text() for p in (out / "runs").glob("*.json")}
    (out / "runs" / "00001.json").unlink()
    (out / "runs" / "00002.json").unlink()
    third = run_sweep(spec, out, backend="serial", progress=False)
    assert third.n_computed == 2
    sessions = [json.loads(line) for line in (out / "sessions.jsonl").read_text().splitlines()]
    assert sessions[-1]["todo"] == [1, 2]
    after = {p.name: p.read_text() for p in (out / "runs").glob("*.json")}
    strip = lambda s: {k: v for k, v in json.loads(s).items() if k != "wall_s"}  # noqa: E731
    assert {k: strip(v) for k, v in after.items()} == {k: strip(v) for k, v in before.items()}


def test_changed_sweep_into_same_folder_is_refused(write_spec, tmp_path):
    spec = write_spec(TINY.replace("5.0]", "0.1]").replace('"A2"', '"H"'))
    out = tmp_path / "run"
    run_sweep(spec, out, backend="serial", progress=False, figures=False)
    changed = write_spec(TINY.replace("5.0]", "0.2]").replace('"A2"', '"H"'), "SWEEP2.toml")
    n_files = len(list((out / "runs").glob("*.json")))
    with pytest.raises(ParameterError, match=r"different SWEEP.toml.*changed: \[grid\]"):
        run_sweep(changed, out, backend="serial", progress=False)
    assert len(list((out / "runs").glob("*.json"))) == n_files
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "result.json").write_text("{}")
    with pytest.raises(ParameterError, match="not a sweep run folder"):
        run_sweep(spec, foreign, backend="serial", progress=False)


def test_convergence_time_of_a_level_step():
    fs, f0 = 2500.0, 150.0
    n = np.arange(int(2 * fs))
    off = np.sin(2 * np.pi * f0 * n / fs)
    on = off * np.where(n < 1250, 1.0, 0.01)  # -40 dB from 0.5 s on
    assert convergence_time(on, off, fs=fs, f0=f0) == pytest.approx(0.5)
    assert convergence_time(off, off, fs=fs, f0=f0) != convergence_time(off, off, fs=fs, f0=f0)
    deep = off * np.where(n < 500, 1.0, 1e-9)  # below the -60 dB floor: settled at 0.2 s
    assert convergence_time(deep, off, fs=fs, f0=f0) == pytest.approx(0.2)


def test_offset_reference_zero_equals_plain_simulation():
    from piezoavc.simulation.plant import DisturbedPlant, Plant, base_motion
    from piezoavc.simulation.runner import simulate

    plant = Plant.paper()
    ref = simulate("A2", plant.copy(), seconds=2.0, taper=0.5)
    same = DisturbedPlant(plant.copy(), f0=150.0, x0=1e-6, f_ref=150.0)
    got = simulate("A2", same, seconds=2.0, taper=0.5, compiled=False)
    np.testing.assert_array_equal(got.e, ref.e)
    # the reference of an offset plant is base_motion at f_ref, from the current sample on
    off = DisturbedPlant(plant.copy(), f0=150.0, x0=1e-6, f_ref=151.5)
    _, a = base_motion(5000, f0=151.5, fs=2500.0, x0=1e-6)
    np.testing.assert_array_equal(off.reference(5000), a)
    off.run(np.zeros(4096))
    np.testing.assert_array_equal(off.reference(10), a[4096:4106])
    assert not math.isnan(got.attenuation_db)


@pytest.mark.slow
def test_local_cluster_rows_bit_identical_to_serial(write_spec, tmp_path):
    spec = write_spec(TINY)
    s = run_sweep(spec, tmp_path / "serial", backend="serial", progress=False, figures=False)
    d = run_sweep(spec, tmp_path / "dask", workers=2, progress=False, figures=False)
    a, b = s.table.drop(columns="wall_s"), d.table.drop(columns="wall_s")
    assert a.equals(b)
    for name in ("00000.json", "00003.json"):
        ja = json.loads((tmp_path / "serial" / "runs" / name).read_text())
        jb = json.loads((tmp_path / "dask" / "runs" / name).read_text())
        ja.pop("wall_s"), jb.pop("wall_s")
        assert ja == jb
