"""An identification programme through a real JACK server, recorded as a lab measurement.

Oracle: a digital wire from the command output to the error input (as in the loopback
test): the recorded "displacement" must be the programme's command scaled by the wire's
calibrated gain and the sensor scale, sample for sample once the latency measured by the
calibration is compensated, and the record must load as a measurement ``identify`` reads.
"""

import numpy as np
import pytest

from piezoavc.identification.measurements import Measurement
from piezoavc.realtime.backend import BackendPlant
from piezoavc.realtime.calibrate import calibrate
from piezoavc.realtime.measure import measure_through, programme


def test_programme_through_a_wire_is_recorded_aligned_and_calibrated(wired_card):
    hw, be, _ = wired_card
    fs = be.fs
    plant = BackendPlant(be, u_max=2.5, identification_std=0.3)
    lat = calibrate(plant, f0=fs / 20, n_harmonics=2, n_samples=int(fs), max_disturbed=50,
                    min_fit=50.0)["latency_samples"]  # loose: a loaded machine's late blocks
    gain, scale = 40.0, 2e-6  # amplifier V/V, sensor m/V
    v, f_real = programme("vx", amplitude=60.0, fs=fs, frequency=25.0, n_cycles=5)
    assert f_real == pytest.approx(fs / round(fs / 25.0))
    cols = measure_through(plant, v, amplifier_gain=gain, latency_samples=lat,
                           displacement_scale=scale)
    g_wire = hw.error_v_per_fs / hw.command_v_per_fs
    expected = scale * g_wire * v / gain
    ok = np.abs(cols["displacement"] - expected) <= 1e-6 * 4.0 * scale
    assert ok.mean() > 0.98, ok.mean()  # a late block plays as zero on a loaded machine
    assert np.all(cols["displacement"][~ok] == 0.0)
    # one sample of latency left uncompensated would show as a misfit everywhere
    mis = np.abs(np.roll(cols["displacement"], 1) - expected) <= 1e-6 * 4.0 * scale
    assert mis.mean() < 0.5
    m = Measurement.from_columns({**cols, "frequency": f_real}, source="jack")
    assert m.displacement is not None and m.time.size == v.size


def test_measure_refuses_the_virtual_rig_a_missing_channel_and_a_missing_latency(tmp_path):
    from typer.testing import CliRunner

    from piezoavc.cli import app

    def run(*args):
        return CliRunner().invoke(app, ["measure", "backend", *args, "--out",
                                        str(tmp_path / "m"), "--amplitude", "50",
                                        "--amplifier-gain", "20"])

    r = run("vx", "--backend", "virtual", "--latency-samples", "3")
    assert r.exit_code == 2 and "no displacement or charge sensor" in r.output
    # a sound card without a displacement (charge) input: refused naming the channel,
    # never the accelerometer recorded as displacement (the backend is not opened)
    for kind, field in (("vx", "displacement_channel"), ("forc", "displacement_channel"),
                        ("pe", "charge_channel")):
        r = run(kind, "--backend", "sounddevice", "--latency-samples", "3")
        assert r.exit_code == 2 and f"hardware.{field}=0 is invalid" in r.output, r.output
        assert len(r.output.strip().splitlines()) == 1
    r = run("pe", "--backend", "sounddevice")
    assert r.exit_code == 2 and "--calibration/--latency-samples" in r.output
    assert not (tmp_path / "m").exists()


def test_monitor_channels_take_datasheet_units_and_distinct_inputs():
    from piezoavc.config.schema import HardwareSection
    from piezoavc.errors import ConfigError

    m = HardwareSection(displacement_channel=2, displacement_sensitivity="20 mV/um",
                        charge_channel=3, charge_sensitivity="10 uF").monitors()
    assert m["displacement_m_per_v"] == pytest.approx(5e-5)
    assert m["charge_c_per_v"] == pytest.approx(1e-5)
    for bad in ({"displacement_channel": 1}, {"charge_channel": 2},
                {"displacement_channel": 3, "charge_channel": 3},
                {"displacement_channel": 3, "displacement_sensitivity": "1 V/g"}):
        with pytest.raises((ValueError, ConfigError), match=next(iter(bad))):
            HardwareSection(**bad)


def test_programmes_are_the_identification_excitations():
    v, f = programme("forc", amplitude=10.0, fs=2500.0, forc_nodes=5, hold=3)
    assert np.isnan(f) and v.size % 3 == 0 and np.max(np.abs(v)) == pytest.approx(10.0)
    v, f = programme("pe", amplitude=10.0, fs=1000.0, frequency=30.0, n_cycles=4)
    assert f == pytest.approx(1000.0 / 33) and v.size == 4 * 33
