"""A hardware command's harmonics: the virtual rig's own, a sound card's from [scenario]."""

from piezoavc.cli import _hardware_harmonics
from piezoavc.config import load_config
from piezoavc.simulation.rig import RigParams, rig_scenario


def test_a_card_takes_its_harmonics_from_the_scenario_and_the_virtual_rig_its_own(tmp_path):
    cfg_file = tmp_path / "c.toml"
    cfg_file.write_text("[scenario]\nf0 = 97.0\nfs = 3000.0\nn_harmonics = 3\n")
    cfg = load_config(cfg_file)
    params = RigParams(f0=150.0, fs=2500.0)
    for backend in ("sounddevice", "jack"):
        assert _hardware_harmonics(backend, params, cfg, f0=97.0, fs=3000.0) == 3
    assert _hardware_harmonics("virtual", params, cfg, f0=150.0, fs=2500.0) == \
        rig_scenario(params).n_harmonics == 4
