"""Tests of piezoavc.config: preset, provenance, round trip, overrides, one-line errors.

Oracles: the spec's numbers (§§5-8) typed in independently here, PZT5H of
piezoavc.materials, and the identity load(dump(cfg)) == cfg.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import piezoavc
from piezoavc.config import (
    SECTIONS,
    SPEC_TAGS,
    PiezoavcConfig,
    available_presets,
    field_paths,
    load_config,
    preset_text,
    validate_config,
)
from piezoavc.errors import ConfigError, ParameterError

SRC = Path(piezoavc.__file__).resolve().parents[1]  # where the imported piezoavc lives


@pytest.fixture(scope="module")
def paper() -> PiezoavcConfig:
    return load_config()


def write(tmp_path: Path, text: str, name: str = "user.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


# --------------------------------------------------------------------------------------------
# The preset holds the spec's values
# --------------------------------------------------------------------------------------------
SPEC_VALUES = {
    # docs §5.1 (paper eqs. 17-19)
    "material.name": "PZT-5H",
    "material.s11_E": 16.5e-12,
    "material.s12_E": -4.78e-12,
    "material.s13_E": -8.45e-12,
    "material.s33_E": 20.7e-12,
    "material.s44_E": 43.5e-12,
    "material.s66_E": 42.6e-12,
    "material.d31": -274e-12,
    "material.d33": 593e-12,
    "material.d15": 741e-12,
    "material.eps11_T": 3130 * 8.854e-12,
    "material.eps33_T": 3400 * 8.854e-12,
    # docs §6, §12.3
    "stack.n_layers": 50,
    "stack.layer_thickness": 0.4e-3,
    "stack.electrode_area": 1e-4,
    "stack.field_sign": -1,
    # docs §8.1-8.4
    "preisach.p_max": 0.063,
    "preisach.chi": 1.558e-8,
    "preisach.e0": 2.877e4,
    "preisach.c": 0.645,
    "preisach.e_min": -2.5e5,
    "preisach.e_max": 2.5e5,
    "preisach.n": 51,
    "preisach.normalisation": "infinite",
    "preisach.kappa": "match",
    "preisach.interpolation": "linear",
    "preisach.table": "auto",
    # docs §10.5: the operating point
    "scenario.f0": 150.0,
    "scenario.fs": 2500.0,
    "scenario.x0": 1e-6,
    "scenario.n_harmonics": None,
    "scenario.seconds": None,  # omitted: from the controller's convergence (docs §10.11)
    "scenario.settle": 0.2,
    "scenario.measure": 1.0,
    "scenario.average": 0.1,
    # docs §10.8: the paper's stationary scenario (no drift, fixed path, ideal sensor)
    "scenario.drift": "none",
    "scenario.drift_amplitude": 0.0,
    "scenario.drift_rate": 1.0,
    "scenario.drift_start": 0.0,
    "scenario.am_depth": 0.0,
    "scenario.am_frequency": 0.5,
    "scenario.path_gain": 1.0,
    "scenario.path_delay": 0.0,
    "scenario.path_time": 0.0,
    "scenario.path_ramp": 0.0,
    "scenario.snr": None,
    "scenario.quant_bits": 0,
    "scenario.quant_range": 4.0,
    "scenario.reference": "sine",
    "scenario.tracking": "auto",
    "scenario.window": 1.0,
    "scenario.disturbance_seed": 0,
    "scenario.online": False,
    "scenario.supervise": True,
    # the [hardware] defaults documented in docs/hardware.md (the served rig's scales)
    "hardware.device": "",
    "hardware.card_rate": 0.0,
    "hardware.dc_block_hz": 0.0,
    "hardware.reference_channel": 1,
    "hardware.error_channel": 2,
    "hardware.command_channel": 1,
    "hardware.error_channels": [],
    "hardware.command_channels": [],
    "hardware.reference_v_per_fs": 2.0,
    "hardware.error_v_per_fs": 10.0,
    "hardware.command_v_per_fs": 10.0,
    "hardware.error_sensitivity": "1000 mV/g",
    "hardware.error_conditioner_gain": "100 V/V",
    "hardware.amplifier_gain": "10 V/V",
    "hardware.displacement_channel": 0,
    "hardware.displacement_sensitivity": "10 mV/um",
    "hardware.charge_channel": 0,
    "hardware.charge_sensitivity": "100 mV/uC",
    "hardware.monitor_v_per_fs": 10.0,
    "hardware.command_limit": 10.0,
    "hardware.slew_limit": 2.0e4,
    "hardware.runaway_db": 20.0,
    "hardware.max_xruns": 50,
    "hardware.xrun_window_s": 10.0,
    "hardware.dead_input_s": 0.5,
    "hardware.dead_input_v": 1.0e-6,
    "hardware.ramp": 0.1,
    # docs §7
    "coefficients.d311": -4.96e12,
    "coefficients.d312": -3.82e12,
    "coefficients.d313": -3.82e12,
    "coefficients.d333": -1.99e12,
    "coefficients.g331": 1.45,
    "coefficients.g333": 1.13,
    "coefficients.beta": 2.94e-8,
    "coefficients.a333": 0.0,
    "coefficients.alpha31": None,
    "coefficients.alpha33": None,
}

SPEC_TAG_OF = {
    "preisach.chi": "DECODED",
    "preisach.e0": "DECODED",
    "preisach.p_max": "PAPER",
    "preisach.c": "PAPER",
    "coefficients.beta": "DECODED",
    "coefficients.d313": "DECODED",
    "coefficients.a333": "ASSUMED",
    "stack.layer_thickness": "ASSUMED",
    "preisach.normalisation": "ASSUMED",
    "preisach.kappa": "ASSUMED",
    "material.s11_E": "PAPER",
}


def test_paper_is_the_only_preset_and_loads(paper: PiezoavcConfig) -> None:
    assert "paper" in available_presets()
    assert isinstance(paper, PiezoavcConfig)
    assert paper == load_config(preset="paper")


def test_preset_values_are_the_spec_values(paper: PiezoavcConfig) -> None:
    values = paper.values()
    assert set(values) == set(SPEC_VALUES) == set(field_paths())
    for key, expected in SPEC_VALUES.items():
        got = values[key]
        if isinstance(expected, float):
            assert got == pytest.approx(expected, rel=1e-12), key
        else:
            assert got == expected, key


def test_every_field_has_a_source_and_a_spec_tag(paper: PiezoavcConfig) -> None:
    assert set(paper.sources) == set(field_paths())
    for key in field_paths():
        src = paper.sources[key]
        assert src.tag in SPEC_TAGS, key  # the preset has no USER values
        assert len(src.source) > 10, key
    for key, tag in SPEC_TAG_OF.items():
        assert paper.sources[key].tag == tag, key


def test_preset_comments_agree_with_sources_table() -> None:
    """The human comments '# [TAG]' beside each value match the machine-readable table."""
    text = preset_text("paper")
    table = tomllib.loads(text)["sources"]
    section = None
    seen = set()
    for line in text.splitlines():
        if m := re.match(r"^\[(\w+)\]", line):
            section = m.group(1)
            continue
        m = re.match(r"^(?:# )?(\w+) (?:=|omitted).*# \[([A-Z]+)\]", line)
        if m and section in SECTIONS:
            key = f"{section}.{m.group(1)}"
            assert table[key]["tag"] == m.group(2), key
            seen.add(key)
    assert seen == set(field_paths())


def test_schema_default_sources_agree_with_preset(paper: PiezoavcConfig) -> None:
    for section, cls in SECTIONS.items():
        for name, info in cls.model_fields.items():
            extra = info.json_schema_extra
            assert isinstance(extra, dict)
            assert extra["unit"], f"{section}.{name} has no unit"
            if "default_source" in extra:
                assert extra["default_source"] == paper.sources[f"{section}.{name}"].model_dump()
                assert getattr(getattr(paper, section), name) == info.default


def test_material_builder_reproduces_pzt5h(paper: PiezoavcConfig) -> None:
    from piezoavc.materials import PZT5H

    m = paper.material()
    assert m.name == "PZT-5H"
    np.testing.assert_allclose(m.compliance_E, PZT5H.compliance_E, rtol=1e-14, atol=0)
    np.testing.assert_allclose(m.strain_constants_d, PZT5H.strain_constants_d, rtol=1e-14, atol=0)
    np.testing.assert_allclose(m.permittivity_T, PZT5H.permittivity_T, rtol=1e-14, atol=0)
    # docs §5.3: eps^S_33 = 1.26928e-8 F/m
    assert m.eps33_S == pytest.approx(1.26928e-8, rel=1e-5)


# --------------------------------------------------------------------------------------------
# Round trip and overrides
# --------------------------------------------------------------------------------------------
def test_round_trip_to_toml_and_load(paper: PiezoavcConfig, tmp_path: Path) -> None:
    p = write(tmp_path, paper.to_toml())
    assert load_config(p) == paper
    assert load_config(p, preset=None) == paper


def test_round_trip_without_sources_keeps_values(paper: PiezoavcConfig, tmp_path: Path) -> None:
    p = write(tmp_path, paper.to_toml(sources=False))
    again = load_config(p, preset=None)
    assert again.values() == paper.values()
    assert again.sources["preisach.chi"].tag == "USER"  # the bare file claims no provenance


def test_user_file_overrides_preset_and_marks_user(paper: PiezoavcConfig, tmp_path: Path) -> None:
    p = write(tmp_path, "[preisach]\nn = 101\nkappa = 1.0\n[stack]\nfield_sign = 1\n")
    cfg = load_config(p)
    assert (cfg.preisach.n, cfg.preisach.kappa, cfg.stack.field_sign) == (101, 1.0, 1)
    assert cfg.sources["preisach.n"].tag == "USER"
    assert str(p) in cfg.sources["preisach.n"].source
    # deep merge: the rest of [preisach] still comes from the preset
    assert cfg.preisach.chi == paper.preisach.chi
    assert cfg.sources["preisach.chi"] == paper.sources["preisach.chi"]


def test_user_sources_table_is_kept(tmp_path: Path) -> None:
    p = write(
        tmp_path,
        '[coefficients]\nd313 = -3.82e11\n'
        '[sources]\n"coefficients.d313" = { tag = "DECODED", source = "alt exponent §9.4" }\n',
    )
    cfg = load_config(p)
    assert cfg.coefficients.d313 == -3.82e11
    assert cfg.sources["coefficients.d313"].tag == "DECODED"


def test_with_overrides(paper: PiezoavcConfig) -> None:
    cfg = paper.with_overrides({"preisach.n": 101, "coefficients.alpha31": -2.25e8})
    assert cfg.preisach.n == 101 and paper.preisach.n == 51  # the original is unchanged
    assert cfg.coefficients.alpha31 == -2.25e8
    assert cfg.sources["preisach.n"].tag == "USER"
    assert cfg.sources["preisach.chi"] == paper.sources["preisach.chi"]
    back = cfg.with_overrides({"preisach.n": 51, "coefficients.alpha31": None})
    assert back.values() == paper.values()


def test_frozen(paper: PiezoavcConfig) -> None:
    with pytest.raises(Exception, match="frozen"):
        paper.preisach.n = 3  # type: ignore[misc]


@settings(max_examples=30, deadline=None)
@given(
    p_max=st.floats(1e-6, 10.0),
    chi=st.floats(1e-12, 1e-3),
    c=st.floats(0.0, 1.0),
    e_lo=st.floats(-1e7, 1e7),
    width=st.floats(1.0, 1e7),
    n=st.integers(2, 2001),
    kappa=st.one_of(st.just("match"), st.floats(1e-6, 1e3)),
    interpolation=st.sampled_from(["none", "linear"]),
    normalisation=st.sampled_from(["finite", "infinite", "infinite2"]),
)
def test_round_trip_property(
    p_max: float, chi: float, c: float, e_lo: float, width: float, n: int,
    kappa: float | str, interpolation: str, normalisation: str,
) -> None:
    paper = load_config()
    cfg = paper.with_overrides({
        "preisach.p_max": p_max, "preisach.chi": chi, "preisach.c": c,
        "preisach.e_min": e_lo, "preisach.e_max": e_lo + width, "preisach.n": n,
        "preisach.kappa": kappa, "preisach.interpolation": interpolation,
        "preisach.normalisation": normalisation,
    })
    if cfg.preisach.e_min >= cfg.preisach.e_max:  # e_lo + width rounded back to e_lo
        return
    assert validate_config(tomllib.loads(cfg.to_toml())) == cfg


# --------------------------------------------------------------------------------------------
# One-line errors naming the field
# --------------------------------------------------------------------------------------------
BAD = [
    ("[preisach]\nn = 1\n", "preisach.n=1", "integer >= 2"),
    ("[preisach]\nn = 51.5\n", "preisach.n=51.5", "integer"),
    ('[preisach]\nn = "51"\n', "preisach.n='51'", "integer"),
    ("[preisach]\ne_min = 2.5e5\n", "preisach.e_min=2.5e5", "< e_max"),
    ("[preisach]\ne_min = 3e5\n", "preisach.e_min=3e5", "< e_max"),
    ("[preisach]\nc = 1.5\n", "preisach.c=1.5", "[0, 1]"),
    ("[stack]\nlayer_thickness = 0\n", "stack.layer_thickness=0", "> 0"),
    ("[stack]\nlayer_thickness = -4e-4\n", "stack.layer_thickness=-4e-4", "> 0"),
    ("[stack]\nfield_sign = 0\n", "stack.field_sign=0", "-1 or +1"),
    ("[stack]\nfield_sign = true\n", "stack.field_sign=True", "-1 or +1"),
    ("[stack]\nn_layers = 0\n", "stack.n_layers=0", ">= 1"),
    ("[preisach]\nfoo = 1\n", "preisach.foo is not a known field", "p_max"),
    ("[bogus]\nx = 1\n", "bogus is not a known section", "[preisach]"),
    ('[preisach]\nkappa = "matched"\n', "preisach.kappa='matched'", "'match'"),
    ("[preisach]\nkappa = 0.0\n", "preisach.kappa=0.0", "> 0"),
    ('[preisach]\nnormalisation = "Finite"\n', "preisach.normalisation='Finite'", "'infinite2'"),
    ("[preisach]\nchi = inf\n", "preisach.chi=inf", "finite"),
    ("[coefficients]\nbeta = -1.0\n", "coefficients.beta=-1.0", "> 0"),
    ('[coefficients]\nd311 = "big"\n', "coefficients.d311='big'", "finite number"),
    ("[material]\ns13_E = -1e-10\n", "material.s13_E=-1e-10", "positive definite"),
    ("preisach = 3\n", "preisach=3", "a table [preisach]"),
    ('[sources]\n"preisach.x" = { tag = "PAPER", source = "s" }\n', 'sources."preisach.x"',
     "dotted value field"),
    ('[sources]\n"preisach.n" = { tag = "MAYBE", source = "s" }\n',
     'sources."preisach.n".tag=\'MAYBE\'', "PAPER"),
]


@pytest.mark.parametrize(("text", "named", "allowed"), BAD)
def test_invalid_value_is_one_line_config_error(
    tmp_path: Path, text: str, named: str, allowed: str
) -> None:
    p = write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_config(p)
    msg = str(info.value)
    assert "\n" not in msg
    assert named in msg
    assert allowed in msg
    assert msg.startswith(f"{p}: ")
    assert isinstance(info.value, ValueError) and isinstance(info.value, ParameterError)


def test_several_errors_are_joined_on_one_line(tmp_path: Path) -> None:
    p = write(tmp_path, "[preisach]\nn = 1\nc = 2.0\n")
    msg = str(pytest.raises(ConfigError, load_config, p).value)
    assert "preisach.n=1" in msg and "preisach.c=2.0" in msg and "\n" not in msg


def test_with_overrides_errors(paper: PiezoavcConfig) -> None:
    with pytest.raises(ConfigError, match=r"^preisach\.n=1 is invalid: allowed an integer >= 2$"):
        paper.with_overrides({"preisach.n": 1})
    with pytest.raises(ConfigError, match=r"preisach\.bogus is not a known field"):
        paper.with_overrides({"preisach.bogus": 1})
    with pytest.raises(ConfigError, match=r"nope is not a known section"):
        paper.with_overrides({"nope.n": 1})


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "absent.toml")


def test_toml_syntax_error_names_the_line(tmp_path: Path) -> None:
    p = write(tmp_path, "[preisach]\nn = 51\nc = = 0.5\n")
    with pytest.raises(ConfigError, match=r"invalid TOML.*line 3") as info:
        load_config(p)
    assert "\n" not in str(info.value)


def test_unknown_preset_lists_known_ones() -> None:
    with pytest.raises(ConfigError, match=r"preset='nope'.*'paper'"):
        load_config(preset="nope")


def test_no_preset_requires_complete_file(tmp_path: Path) -> None:
    p = write(tmp_path, "[preisach]\nn = 51\n")
    with pytest.raises(ConfigError, match=r"\[material\] is missing.*preisach\.chi is missing"):
        load_config(p, preset=None)
    with pytest.raises(ConfigError):
        load_config(None, preset=None)


# --------------------------------------------------------------------------------------------
# Builders (only when the numerical layers have landed) and import weight
# --------------------------------------------------------------------------------------------
def test_match_kappa_needs_beta(paper: PiezoavcConfig) -> None:
    with pytest.raises(ParameterError, match="kappa='match'"):
        paper.preisach.resolved_kappa()
    assert paper.with_overrides({"preisach.kappa": 1.5}).resolved_kappa() == 1.5


def test_kappa_match_meets_its_definition(paper: PiezoavcConfig) -> None:
    """kappa='match' means P_pres at positive saturation equals beta * e_max (docs §8.4)."""
    pytest.importorskip("piezoavc.hysteresis")
    model = paper.build_hysteresis()
    beta, e_max = paper.coefficients.beta, paper.preisach.e_max
    assert model.saturation_polarization == pytest.approx(beta * e_max, rel=1e-12)
    assert 1.5 < paper.resolved_kappa() < 2.5  # docs §8.4: about 2.08 on the 51-grid


def test_build_actuator_equals_paper_actuator(paper: PiezoavcConfig) -> None:
    stack = pytest.importorskip("piezoavc.actuator.stack")
    pytest.importorskip("piezoavc.hysteresis")
    act = paper.build_actuator()
    ref = stack.StackActuator.paper()
    t = np.arange(300) / 9000.0
    u = 100.0 * np.sin(2 * np.pi * 150.0 * t)  # V
    a = act.simulate(u).displacement
    b = ref.simulate(u).displacement
    # Same model up to the last bits of the material constants (16.5e-12 vs 16.5 * 1e-12).
    np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9 * np.max(np.abs(b)))
    # docs §4.4: about n d33 U = 2.965 um peak at 100 V
    assert np.max(np.abs(a)) == pytest.approx(2.965e-6, rel=0.05)


def test_builders_match_actuator_paper_constants(paper: PiezoavcConfig) -> None:
    stack = pytest.importorskip("piezoavc.actuator.stack")
    assert paper.stack() == stack.PAPER_GEOMETRY
    assert paper.coefficients() == stack.PAPER_COEFFICIENTS
    for key, value in stack.PAPER_PREISACH.items():
        assert getattr(paper.preisach, key) == value, key


def test_import_config_leaves_plotting_and_the_cli_framework_out() -> None:
    # the builders' numerical layers (numpy, numba) are module-level imports (issue 21)
    code = (
        "import sys, piezoavc.config; "
        "bad = [m for m in ('matplotlib', 'typer', 'dask') if m in sys.modules]; "
        "print(','.join(bad))"
    )
    path = os.pathsep.join(p for p in (str(SRC), os.environ.get("PYTHONPATH", "")) if p)
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True,
        env={**os.environ, "PYTHONPATH": path},
    )
    assert out.stdout.strip() == ""


def test_one_file_holds_scenario_controller_options_and_rig(tmp_path):
    # [scenario], [control.NAME] and [rig] in the one schema: loaded, printed with their
    # sources, round-tripped, and checked against the factories / RigParams when built
    from piezoavc.config import load_config
    from piezoavc.errors import ConfigError

    f = tmp_path / "mine.toml"
    f.write_text('[scenario]\nf0 = 97.0\nfs = 5000.0\n\n[control.A1]\ntime_constant = 0.1\n\n'
                 '[rig]\nm_b = 0.7\n')
    cfg = load_config(f)
    sc = cfg.build_scenario()
    assert (sc.f0, sc.fs, sc.n_harmonics) == (97.0, 5000.0, 5)
    assert cfg.sources["scenario.f0"].tag == "USER"
    assert cfg.sources["scenario.x0"].tag == "PAPER"
    assert cfg.control_options("A1") == {"time_constant": 0.1}
    from piezoavc.config import build_rig

    assert build_rig(config=cfg).m_b == 0.7
    text = cfg.to_toml()
    assert "[control.A1]" in text and "[rig]" in text and "[scenario]" in text
    again = tmp_path / "again.toml"
    again.write_text(text)
    back = load_config(again)
    assert back.control == cfg.control and back.rig == cfg.rig
    assert back.scenario == cfg.scenario
    bad = tmp_path / "bad.toml"
    bad.write_text("[control.A1]\nn_tapz = 7\n")
    with pytest.raises(ConfigError, match="control.A1.n_tapz is not an option of A1"):
        load_config(bad).control_options("A1")
    bad.write_text("[rig]\nf_0 = 7\n")
    with pytest.raises(ConfigError, match="rig.f_0 is unknown"):
        build_rig(config=load_config(bad))
    bad.write_text("[scenario]\nf0 = -1.0\n")
    with pytest.raises(ConfigError, match="scenario.f0"):
        load_config(bad)


def test_hardware_section_is_validated_and_shown_with_sources(tmp_path) -> None:
    from piezoavc.config import load_config

    bad = tmp_path / "bad.toml"
    bad.write_text("[hardware]\ncommand_limit = -1.0\n")
    with pytest.raises(ConfigError, match=r"hardware\.command_limit=-1.*> 0"):
        load_config(bad)
    bad.write_text("[hardware]\nerror_channel = 1\n")  # the reference's input too
    with pytest.raises(ConfigError, match=r"hardware\.error_channel=1.*reference_channel"):
        load_config(bad)
    bad.write_text("[hardware]\ncommand_v_per_fs = 5.0\n")  # the card clips below 10 V
    with pytest.raises(ConfigError, match=r"hardware\.command_limit=10.*command_v_per_fs"):
        load_config(bad)
    good = tmp_path / "lab.toml"
    good.write_text('[hardware]\ndevice = "USB"\ncard_rate = 48000.0\n')
    cfg = load_config(good)
    assert cfg.hardware.card_rate == 48000.0 and cfg.sources["hardware.device"].tag == "USER"
    text = cfg.to_toml()
    assert 'device = "USB"' in text and "[ASSUMED] V | the virtual rig's DAC range" in text
    assert load_config(_write(tmp_path / "rt.toml", text), preset=None).hardware == cfg.hardware


def _write(path, text):
    path.write_text(text)
    return path
