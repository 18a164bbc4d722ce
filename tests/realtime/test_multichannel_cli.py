"""The multichannel hardware path through the command line (issue 22): `calibrate`,
`identify path` and `run` with `--backend jack-multi` and the `[hardware]` channel lists.

Against a real JACK server (the dummy driver, as CI starts it): the default platform served by
`piezoavc rig serve --jack --platform` (its peer's ports from the same configuration's lists),
the commands invoked through typer's runner.  Oracles, computed here without a server: the
in-process platform with the card's scales (amplifier, accelerometer, conditioner) and the
transport delay (the backend's latency plus one JACK period) applied, identified by the same
functions as in `tests/realtime/test_served_platform.py`.  Without a server: the refusals (bad
channel lists, A2, a path of other channel counts), each one line and no output folder.
"""

import json
import signal
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from piezoavc.actuator.platform import Platform
from piezoavc.analysis.harmonics import harmonic_amplitudes
from piezoavc.cli import app
from piezoavc.config.schema import HardwareSection
from piezoavc.control import multichannel as MC
from piezoavc.control.path import identify_path
from piezoavc.errors import ParameterError
from piezoavc.realtime import units as U
from piezoavc.realtime.calibrate import _delay
from piezoavc.report import render_report
from piezoavc.results import load
from piezoavc.studies.hardware_multi import _multipath_dict, load_multipath

from ._served import serve, switch

FS, F0 = 2500.0, 150.0
HW = HardwareSection()
AMP = U.gain(HW.amplifier_gain)  # stack V per DAC V
CARD_V = U.gain(HW.error_conditioner_gain) / U.sensitivity(HW.error_sensitivity)[0]
CONFIG = """[scenario]
n_harmonics = 3

[hardware]
reference_channel = 1
error_channels = [2, 3, 4]
command_channels = [1, 2, 3]
"""
"""Three harmonics (the 60 s H test's) keep the sine responses of `identify path` short."""


def _cli(*args):
    r = CliRunner().invoke(app, [str(a) for a in args])
    return r.exit_code, r.output


@pytest.fixture(scope="module")
def rig(jack_server, tmp_path_factory):
    """The served default platform (base motion off) and the configuration; yields (process,
    folder, config file)."""
    fs, _ = jack_server
    if fs != FS:
        pytest.skip(f"the JACK server runs at {fs:g} Hz; these tests need {FS:g} "
                    "(jackd -d dummy -r 2500 -p 10)")
    d = tmp_path_factory.mktemp("multichannel_cli")
    cfg = d / "hw.toml"
    cfg.write_text(CONFIG)
    status = d / "status.json"
    with serve(["--jack", "--platform", "--no-shaker", "--seed", "1", "--config", str(cfg)],
               status, what="the served platform") as proc:
        yield proc, d, cfg


def _base(proc, d, on: bool):
    """Switch the served platform's base motion to ``on`` (SIGUSR1 toggles it)."""
    switch(proc, d / "status.json", "base", on, signal.SIGUSR1, what="the served platform")


class _Pair:
    """Stack ``i`` -> sensor ``j`` of the in-process platform in the card's units (DAC V in,
    card V out): the oracle of one channel's calibration through the server."""

    def __init__(self, platform, i, j, std):
        self.p, self.i, self.j = platform, i, j
        self.fs = platform.fs
        self.u_max = platform.u_max / AMP
        self.identification_std = std  # DAC V: the CLI's --excitation
        self.identification_clip = min(3 * self.identification_std, self.u_max)

    def quiet(self, *, seed=0):
        return _Pair(self.p.quiet(seed=seed), self.i, self.j, self.identification_std)

    def run(self, u):
        U_ = np.zeros((np.size(u), self.p.n_actuators))
        U_[:, self.i] = AMP * np.asarray(u, dtype=float).ravel()
        return CARD_V * self.p.run(U_)[:, self.j]


def test_calibrate_identify_path_and_run_a1_and_h_through_the_cli(rig):
    proc, d, cfg = rig
    period = json.loads((d / "status.json").read_text())["period"]
    transport = 30 + period  # the backend's default latency (3 blocks of 10) + one period
    plat = Platform(fs=FS, f0=F0)
    f = F0 * np.arange(1, 4)
    _base(proc, d, False)

    # 1. per-channel calibration
    code, out = _cli("calibrate", "--backend", "jack-multi", "--config", cfg, "--out",
                     d / "cal")
    assert code == 0, out
    cal = json.loads((d / "cal" / "calibration.json").read_text())
    assert {p.name for p in (d / "cal").iterdir()} >= {"calibration.json", "channels.csv",
                                                       "calibration.png", "summary.md"}
    chans = cal["channels"]
    assert [(c["command_channel"], c["error_channel"]) for c in chans] == [(1, 2), (2, 3),
                                                                           (3, 4)]
    lat = [c["latency_samples"] for c in chans]
    print("\nper-channel latency", lat, "peak taps", [c["peak_tap"] for c in chans])
    assert len(set(lat)) == 1, lat  # the same delay on every channel
    for c in chans:
        i = c["actuator"]
        assert c["late_blocks"] == 0
        ref = identify_path(_Pair(plat, i, i, cal["excitation_std_v"]), n_taps=c["n_taps"],
                            n_samples=10_000 // 3, f0=F0, n_harmonics=3, seed=0)
        assert c["latency_samples"] == _delay(ref, F0, 3) + transport
        H_in = ref.response(f) * np.exp(-2j * np.pi * f * transport / FS)
        H_be = np.asarray(c["magnitude"]) * np.exp(1j * np.radians(c["phase_deg"]))
        ratio, dphi = np.abs(H_be) / np.abs(H_in), np.degrees(np.angle(H_be / H_in))
        print("channel", i, "gain ratio", np.round(ratio, 4), "phase difference deg",
              np.round(dphi, 2))
        # the gains at the harmonics within 5 % and 3 deg of the in-process path's
        assert np.all(np.abs(ratio - 1) < 0.05) and np.all(np.abs(dphi) < 3.0), (ratio, dphi)

    # 2. the 3 x 3 path (noise FIR corrected to 2 V sine responses at 1..3 f0)
    code, out = _cli("identify", "path", "--backend", "jack-multi", "--config", cfg,
                     "--out", d / "path", "--seed", "3")
    assert code == 0, out
    path, info = load_multipath(d / "path" / "path.json")
    assert path.shape == (3, 3) and sorted(path.measured) == f.tolist()
    assert (info["error_channels"], info["command_channels"]) == ([2, 3, 4], [1, 2, 3])
    assert info["late_blocks"] == 0
    print("quality per pair, dB\n", np.round(path.quality_db, 1))
    assert np.all(path.quality_db < -20.0), path.quality_db
    # oracle: the in-process sine responses, in card units and delayed by the transport
    here = MC.refine_at_harmonics(MC.identify_multipath(plat, n_taps=64, n_samples=20_000,
                                                        seed=3),
                                  plat, F0, harmonics=(1, 2, 3), amplitude=2.0 * AMP)
    for k in (1, 2, 3):
        want = AMP * CARD_V * here.measured[k * F0] * np.exp(-2j * np.pi * k * F0 *
                                                             transport / FS)
        got = path.measured[k * F0]
        err = np.abs(got - want) / np.abs(np.diagonal(want))[None, :]
        print(f"{k}f0: error re each stack's own response\n", np.round(err, 4))
        assert np.all(err < 0.05), err
    assert (d / "path" / "path.png").is_file() and (d / "path" / "summary.md").is_file()
    # both folders load back as their own kinds (piezoavc.results) and report their figures
    lc, lp = load(d / "cal"), load(d / "path")
    assert type(lc).__name__ == "MultiCalibrationResult" and len(lc.channels) == 3
    assert lc.latency_samples == tuple(c["latency_samples"] for c in cal["channels"])
    assert type(lp).__name__ == "MultiPathResult" and np.array_equal(lp.path.h, path.h)
    for f in (d / "cal", d / "path"):
        assert "data:image/png;base64" in render_report(f)

    # 3. A1 and H with the base motion on: the baseline measured first, then control
    _base(proc, d, True)
    try:
        code, out = _cli("run", "--backend", "jack-multi", "--config", cfg, "--path",
                         d / "path" / "path.json", "--controller", "A1", "--seconds", "5",
                         "--out", d / "a1")
        assert code == 0, out
        code_h, out_h = _cli("run", "--backend", "jack-multi", "--config", cfg, "--path",
                             d / "path" / "path.json", "--controller", "H", "--seconds", "6",
                             "--out", d / "h")
    finally:
        _base(proc, d, False)
    assert code_h == 0, out_h
    r = json.loads((d / "a1" / "result.json").read_text())
    att = np.array([r["attenuation_db"][str(j)] for j in range(3)])
    print("A1 through the CLI: attenuation at f0 per sensor, dB", np.round(att, 1),
          "late blocks", r["late_blocks"], "xruns", r["xruns"])
    assert np.all(att >= 20.0), att
    assert r["late_blocks"]["run"] <= 0.01 * 5 * FS / 10
    # the measured baseline is the in-process platform's control-off line at f0 (1 %)
    n = int(FS)
    e_off = Platform(fs=FS, f0=F0, seed=1).run(np.zeros((2 * n, 3)))[n:]
    want = 20 * np.log10([harmonic_amplitudes(e_off[:, j], FS, F0, 1)[0] for j in range(3)])
    got = np.array([r["level_off_db"][str(j)]["1"] for j in range(3)])
    assert np.all(np.abs(got - want) < 0.09), (got, want)
    res = load(d / "a1")  # the platform run's kind, as simulate --plant platform writes it
    assert res.controller == "A1" and set(res.level_db[0]) == {1, 2, 3}
    assert {p.name for p in (d / "a1").iterdir()} >= {"result.json", "levels.csv",
                                                      "spectra.png", "summary.md"}
    h = json.loads((d / "h" / "result.json").read_text())
    h_att = np.array([h["attenuation_db"][str(j)] for j in range(3)])
    print("H through the CLI, 6 s: attenuation at f0 per sensor, dB", np.round(h_att, 1))
    assert not h["diverged"] and np.all(h_att >= 30.0), h_att


# -- refusals (no server needed: the backend is built, never started) -------------------------
@pytest.fixture
def config(tmp_path):
    cfg = tmp_path / "hw.toml"
    cfg.write_text(CONFIG)
    return cfg


def _fake_path(file: Path, n_sensors: int, n_actuators: int, **info):
    p = MC.MultiPath(np.zeros((n_sensors, n_actuators, 8)), FS,
                     np.zeros((n_sensors, n_actuators)), np.zeros(n_sensors))
    lists = {"error_channels": list(range(2, n_sensors + 2)),
             "command_channels": list(range(1, n_actuators + 1)), "block": 10,
             "backend_latency": 30, "f0": F0, "n_harmonics": 3, **info}
    file.write_text(json.dumps(_multipath_dict(p, lists)))
    return file


@pytest.mark.parametrize(("text", "field"), [
    ("error_channels = [2, 2]\ncommand_channels = [1, 2]", "hardware.error_channels=[2, 2]"),
    ("error_channels = [1, 2]\ncommand_channels = [1, 2]", "hardware.error_channels=[1, 2]"),
    ("error_channels = [2, 3]\ncommand_channels = [0, 1]", "hardware.command_channels=[0, 1]"),
    ("error_channels = [2, 3]", "hardware.command_channels=[]")])
def test_bad_channel_lists_name_the_field_and_the_range(tmp_path, text, field):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(f"[hardware]\n{text}\n")
    code, out = _cli("config", "validate", cfg)
    assert code == 2 and field in out and "allowed" in out and ">= 1" in out, out
    assert "Traceback" not in out and len(out.strip().splitlines()) == 1


def test_jack_multi_needs_the_lists(tmp_path):
    code, out = _cli("calibrate", "--backend", "jack-multi", "--out", tmp_path / "cal")
    assert code == 2 and "hardware.error_channels=[] is invalid" in out, out
    assert not (tmp_path / "cal").exists()


@pytest.mark.parametrize("controller", ["A2", "INV"])
def test_a2_and_inv_are_refused(config, tmp_path, controller):
    path = _fake_path(tmp_path / "path.json", 3, 3)
    code, out = _cli("run", "--backend", "jack-multi", "--config", config, "--path", path,
                     "--controller", controller, "--out", tmp_path / "run")
    assert code == 2 and f"--controller={controller!r} is invalid" in out, out
    assert "allowed A1 or H" in out and "Traceback" not in out
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(("shape", "counts"), [((3, 2), "3 x 2"), ((2, 3), "2 x 3")])
def test_a_path_of_other_channel_counts_is_refused(config, tmp_path, shape, counts):
    path = _fake_path(tmp_path / "path.json", *shape)
    code, out = _cli("run", "--backend", "jack-multi", "--config", config, "--path", path,
                     "--controller", "A1", "--out", tmp_path / "run")
    assert code == 2 and str(path) in out and f"its path is {counts}" in out, out
    assert "give 3 x 3" in out and "Traceback" not in out
    assert len(out.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()


def test_a_path_of_other_channels_or_not_a_multipath_is_refused(config, tmp_path):
    path = _fake_path(tmp_path / "path.json", 3, 3, error_channels=[2, 3, 5])
    code, out = _cli("run", "--backend", "jack-multi", "--config", config, "--path", path,
                     "--controller", "H", "--out", tmp_path / "run")
    assert code == 2 and "error_channels [2, 3, 5]" in out, out
    single = tmp_path / "single.json"
    single.write_text(json.dumps({"kind": "path", "h": [0.0], "fs": FS}))
    code, out = _cli("run", "--backend", "jack-multi", "--config", config, "--path", single,
                     "--controller", "A1", "--out", tmp_path / "run")
    assert code == 2 and "not 'multipath'" in out and str(single) in out, out
    assert not (tmp_path / "run").exists()


def test_a_multipath_folder_loads_back_without_a_server(tmp_path):
    """MultiPath.to_dict / from_dict and results.load of its folder (kind "multipath"),
    measured responses included; a malformed one is one line naming the folder."""
    rng = np.random.default_rng(4)
    h = rng.normal(size=(3, 3, 8))
    path = MC.MultiPath(h, FS, rng.normal(size=(3, 3)), rng.normal(size=3),
                        {150.0: rng.normal(size=(3, 3)) + 1j * rng.normal(size=(3, 3))})
    (tmp_path / "p").mkdir()
    (tmp_path / "p" / "path.json").write_text(json.dumps(_multipath_dict(path, {"f0": 150.0})))
    got = load(tmp_path / "p")
    assert np.array_equal(got.path.h, h) and got.info == {"f0": 150.0}
    assert np.array_equal(got.path.measured[150.0], path.measured[150.0])
    assert np.array_equal(got.path.quality_db, path.quality_db)
    (tmp_path / "q").mkdir()
    (tmp_path / "q" / "path.json").write_text(json.dumps({**path.to_dict(), "h": [[1.0]],
                                                          "info": {}}))
    with pytest.raises(ParameterError, match="q"):
        load(tmp_path / "q")
