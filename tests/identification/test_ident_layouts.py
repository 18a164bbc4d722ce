"""Lab file layouts: every layout loads to the canonical CSV's measurement; units; bad files."""

from __future__ import annotations

import re
import sys

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from typer.testing import CliRunner

from piezoavc.actuator import StackActuator
from piezoavc.cli import app
from piezoavc.errors import ParameterError
from piezoavc.identification import load_measurement, synthesize
from piezoavc.identification.layouts import LAYOUTS, write_layout
from piezoavc.identification.readers import ImportOptions
from piezoavc.identification.units import parse_unit


@pytest.fixture(scope="module")
def record():
    # Sawyer-Tower + displacement channels, 1 % noise: every column kind a bench has
    return synthesize(StackActuator.paper(), noise=0.01, n_cycles=3, n_transient=1,
                      motion_sensor="displacement", seed=11)


@pytest.fixture(scope="module")
def canonical(record, tmp_path_factory):
    p, _ = write_layout(tmp_path_factory.mktemp("c") / "ref.csv", record.columns, "csv",
                        metadata=record.metadata)
    return load_measurement(p)


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_layout_loads_to_the_canonical_measurement(tmp_path, record, canonical, layout):
    p, desc = write_layout(tmp_path / f"d{LAYOUTS[layout]}", record.columns, layout,
                           metadata=record.metadata)
    m = load_measurement(p, description=desc)
    # WAV stores 32-bit integers of full scale: 2^-31 of the range; text/binary: exact
    # up to the unit conversion's rounding
    rtol = 1e-8 if layout == "wav" else 1e-13
    for name in ("time", "field", "polarization", "displacement", "voltage"):
        a, b = getattr(m, name), getattr(canonical, name)
        assert a.shape == b.shape
        assert np.max(np.abs(a - b)) <= rtol * np.ptp(b), name
    assert m.metadata["series_capacitance"] == canonical.metadata["series_capacitance"]
    if layout in ("rigol", "tektronix", "tdms", "wav", "mat73"):
        assert m.metadata["layout"] == layout


@pytest.mark.parametrize(("expr", "factor"), [
    ("ms", 1e-3), ("us", 1e-6), ("µs", 1e-6), ("mV", 1e-3), ("kV", 1e3), ("µm", 1e-6),
    ("nm", 1e-9), ("mm/s", 1e-3), ("kV/mm", 1e6), ("uC/cm^2", 1e-2), ("uC/cm²", 1e-2),
    ("Volt", 1.0), ("10 um/V", 1e-5), ("uF", 1e-6)])
def test_unit_factors(expr, factor):
    assert parse_unit(expr)[0] == pytest.approx(factor, rel=1e-12)


@given(st.sampled_from(["s", "V", "m", "C", "F"]), st.sampled_from(["k", "m", "u", "n", ""]))
def test_prefix_property(base, prefix):
    # a prefixed unit is the base unit times the prefix, same dimension
    f, d = parse_unit(prefix + base)
    f0, d0 = parse_unit(base)
    assert d == d0
    assert f == pytest.approx(f0 * {"k": 1e3, "m": 1e-3, "u": 1e-6, "n": 1e-9, "": 1.0}[prefix])


def test_column_mapping_and_calibration_option(tmp_path, record, canonical):
    c = {k: [repr(float(v)) for v in a] for k, a in record.columns.items()}
    laser = [repr(float(v) / 2e-6) for v in record.columns["displacement"]]
    lines = ["Time (s),Drive (V),Cap (V),Laser (V)"] + [
        f"{c['time'][i]},{c['voltage'][i]},{c['sawyer_tower_voltage'][i]},{laser[i]}"
        for i in range(len(laser))]
    p = tmp_path / "lab.csv"
    p.write_text("\n".join(lines) + "\n")
    opts = ImportOptions(columns={"voltage": "Drive (V)", "sawyer_tower_voltage": "Cap",
                                  "displacement": "Laser"}, units={"displacement": "2 um/V"})
    m = load_measurement(p, options=opts, **record.metadata)
    np.testing.assert_allclose(m.displacement, canonical.displacement, rtol=1e-12)
    np.testing.assert_allclose(m.polarization, canonical.polarization, rtol=1e-12)


def test_scalar_rule_conflict_names_both(tmp_path, record):
    p, _ = write_layout(tmp_path / "d.csv", record.columns, "csv", metadata=record.metadata)
    with pytest.raises(ParameterError, match=r"series_capacitance is given twice.*file.*option"):
        load_measurement(p, series_capacitance=1.0)
    m = load_measurement(p, series_capacitance=record.metadata["series_capacitance"])
    assert m.polarization is not None


def test_wrong_unit_dimension(tmp_path, record):
    p, _ = write_layout(tmp_path / "d.csv", record.columns, "csv", metadata=record.metadata)
    with pytest.raises(ParameterError, match=r"d.csv: column 'displacement' unit 'mV' is "
                                             "invalid"):
        load_measurement(p, options=ImportOptions(units={"displacement": "mV"}))


@pytest.mark.parametrize(("layout", "module"), [("mat73", "h5py"), ("tdms", "nptdms")])
def test_missing_extra_names_it(tmp_path, record, monkeypatch, layout, module):
    p, _ = write_layout(tmp_path / f"d{LAYOUTS[layout]}", record.columns, layout,
                        metadata=record.metadata)
    monkeypatch.setitem(sys.modules, module, None)  # importing it now raises ImportError
    with pytest.raises(ParameterError, match=rf"{p.name}: .*{module}.*'lab' extra.*"
                                             r"piezoavc\[lab\]"):
        load_measurement(p)


def _bad_files(tmp_path):
    rng = np.random.default_rng(5)
    out = {}
    (tmp_path / "header_only.csv").write_text("time,voltage,polarization\n")
    out["header_only.csv"] = "a header but no data rows"
    (tmp_path / "garbage.csv").write_bytes(b"\x89\x00\x13" + rng.bytes(2000))
    out["garbage.csv"] = "not a text \\(CSV\\) file"
    np.save(tmp_path / "fake.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    (tmp_path / "fake.npy").rename(tmp_path / "fake.npz")
    out["fake.npz"] = "not an .npz archive"
    (tmp_path / "ragged.csv").write_text("time,voltage,polarization\n0,1,2\n1,2,3,4\n")
    out["ragged.csv"] = "has 4 fields: allowed 3"
    (tmp_path / "word.csv").write_text("time,voltage,polarization\n0,1,2\n1,abc,3\n")
    out["word.csv"] = "column 'voltage' row 1 = 'abc' is not a number"
    return out


def test_bad_inputs_one_line_exit_2_nothing_written(tmp_path):
    r = CliRunner()
    for name, match in _bad_files(tmp_path).items():
        before = sorted(p.name for p in tmp_path.iterdir())
        res = r.invoke(app, ["identify", "preisach", str(tmp_path / name), "--out",
                             str(tmp_path / "out")])
        assert res.exit_code == 2, (name, res.output)
        lines = res.output.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"error: {tmp_path / name}:"), res.output
        assert re.search(match, lines[0]), (name, lines[0])
        assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_cli_series_capacitance_conflict_and_implausible(tmp_path, record):
    p, _ = write_layout(tmp_path / "d.csv", record.columns, "csv", metadata=record.metadata)
    r = CliRunner()
    res = r.invoke(app, ["identify", "preisach", str(p), "--series-capacitance", "1",
                         "--out", str(tmp_path / "o")])
    assert res.exit_code == 2
    assert "series_capacitance is given twice" in res.output
    # without the file's value, an absurd capacitor fails the plausibility check
    cols = dict(record.columns)
    p2, _ = write_layout(tmp_path / "noc.csv", cols, "csv",
                         metadata={"electrode_area": record.metadata["electrode_area"]})
    res = r.invoke(app, ["identify", "preisach", str(p2), "--series-capacitance", "1",
                         "--out", str(tmp_path / "o")])
    assert res.exit_code == 2, res.output
    assert "series_capacitance=1" in res.output and "stack capacitance" in res.output
    assert not (tmp_path / "o").exists()


def test_cli_measure_synth_writes_every_layout_and_each_loads_the_same(tmp_path):
    r = CliRunner()
    res = r.invoke(app, ["measure", "synth", "--kind", "vx", "--noise", "0.01", "--cycles", "3",
                         "--layout", "all", "--out", str(tmp_path / "L")])
    assert res.exit_code == 0, res.output
    ref = load_measurement(tmp_path / "L" / "record.csv.csv", require=["displacement"])
    assert ref.polarization is None and ref.displacement is not None
    for layout, suffix in LAYOUTS.items():
        p = tmp_path / "L" / f"record.{layout}{suffix}"
        desc = p.with_name(p.name + ".toml")
        m = load_measurement(p, description=desc if desc.exists() else None)
        tol = 1e-8 if layout == "wav" else 1e-13
        for name in ("time", "field", "displacement"):
            a, b = getattr(m, name), getattr(ref, name)
            assert np.max(np.abs(a - b)) <= tol * np.ptp(b), (layout, name)


def test_description_errors_name_the_file_and_key(tmp_path, record):
    p, _ = write_layout(tmp_path / "d.csv", record.columns, "csv", metadata=record.metadata)
    bad = {"unknown.toml": ("[colums]\ntime = 'x'\n", r"unknown.toml: section 'colums' is not"),
           "key.toml": ("[units]\nvoltge = 'mV'\n", r"key.toml: units.voltge is not recognised"),
           "type.toml": ("[scalars]\nfrequency = 'fast'\n", r"type.toml: scalars.frequency="),
           "nottoml.toml": ("[columns\n", r"nottoml.toml: not a TOML description")}
    for name, (text, match) in bad.items():
        (tmp_path / name).write_text(text)
        with pytest.raises(ParameterError, match=match):
            load_measurement(p, description=tmp_path / name)


def test_header_unit_of_the_wrong_kind_is_named(tmp_path):
    t = np.arange(100) / 9000
    lines = ["time (s),voltage [m],polarization"] + [
        f"{a!r},{b!r},{c!r}" for a, b, c in zip(t.tolist(), np.sin(t * 900).tolist(),
                                                 np.cos(t * 900).tolist(), strict=True)]
    (tmp_path / "u.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(ParameterError, match=r"u.csv: column 'voltage' is in 'm' \(from the "
                                             r"file\): allowed a unit of V"):
        load_measurement(tmp_path / "u.csv")
