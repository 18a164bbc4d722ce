"""End to end through a real JACK server: the virtual rig served in its own process.

``piezoavc rig serve --jack`` runs the rig as a JACK client; ``calibrate``, ``identify path``
and ``run --backend sounddevice`` reach it through PortAudio, the JACK graph and the server's
dummy driver, as they would reach a real isolator through a sound card.  Oracles: the
latency the server reports (its rig delay, found on the in-process rig, plus the JACK cycle
break), the path identified on the in-process rig (same function, no server), and the
control-off level of the rig model run in this process.  Short runs (a few seconds each);
the 60 s figures of the issue are measured by hand (docs/hardware.md, §15.9).
"""

import json
import signal
import subprocess
import sys

import numpy as np
import pytest
from typer.testing import CliRunner

from piezoavc.analysis.harmonics import harmonic_amplitudes
from piezoavc.cli import app

from ._served import serve, switch


@pytest.fixture(scope="module")
def served(jack_server, tmp_path_factory):
    """A served rig (shaker off at first); yields (process, status dict, folder)."""
    d = tmp_path_factory.mktemp("served")
    status = d / "status.json"
    # a looser xrun limit than the default: a loaded 2-core machine misses JACK periods
    # now and then; the counts are reported and checked to be there, not to be zero.  The
    # displacement monitor shares the error input (the dummy driver has two capture ports):
    # SIGUSR2 swaps it onto the error port for a measure backend
    cfg = d / "hw.toml"
    cfg.write_text("[hardware]\nmax_xruns = 1000\ndisplacement_channel = 2\n")
    with serve(["--jack", "--no-shaker", "--config", str(cfg)], status,
               what="rig serve") as proc:
        yield proc, json.loads(status.read_text()), d, cfg


def _cli(*args, code=0):
    r = CliRunner().invoke(app, [str(a) for a in args])
    assert r.exit_code == code, r.output
    return r.output


def _shaker(proc, d, on: bool):
    """Switch the served rig's shaker to ``on`` (SIGUSR1 toggles it; its status file says)."""
    switch(proc, d / "status.json", "shaker", on, signal.SIGUSR1, what="the served rig",
           settle_s=0.3)


def _swap(proc, d, on: bool):
    """The served rig's displacement monitor onto its error port (SIGUSR2 toggles it)."""
    switch(proc, d / "status.json", "swapped", on, signal.SIGUSR2, what="the served rig",
           settle_s=0.1)


def _rig_off_level():
    """The control-off line at 150 Hz of the rig model in this process, steady, in m/s^2."""
    from piezoavc.simulation.rig import Rig

    rig = Rig(seed=1)
    e_off = rig.run(np.zeros(2 * 2500))[2500:] / (rig.params.s_a * rig.params.g_cond)
    return harmonic_amplitudes(e_off, 2500.0, 150.0, 1)[0]


def test_calibrate_identify_and_control_through_jack(served):
    from piezoavc.control.path import identify_path
    from piezoavc.simulation.rig import Rig

    proc, st, d, cfg = served
    assert st["fs"] == 2500.0 and st["rig_delay_samples"] >= 0
    _shaker(proc, d, False)
    # 1. calibrate: latency = the backend's (3 blocks) + what the served rig reports
    _cli("calibrate", "--backend", "sounddevice", "--config", cfg, "--seconds", 2,
         "--out", d / "cal")
    cal = json.loads((d / "cal" / "calibration.json").read_text())
    assert abs(cal["latency_samples"] - (cal["backend_latency"] + st["latency_samples"])) <= 1
    assert cal["noise_floor"]["error_rms_v"] > 0 and "xruns" in cal
    assert cal["noise_floor"]["error_lines"] == [] and len(cal["repeats"]["fit_percent"]) == 3
    # 2. identify path: the in-process rig's path delayed by the transport (backend latency
    # + one JACK period), within 10 deg at each harmonic
    _cli("identify", "path", "--backend", "sounddevice", "--config", cfg, "--seconds", 3,
         "--out", d / "path")
    info = json.loads((d / "path" / "path.json").read_text())["info"]
    # a card's harmonics are its [scenario]'s (the config sets none: the preset's 5), not the
    # virtual rig's 4
    from piezoavc.config import load_config

    n_h = load_config(cfg).build_scenario().n_harmonics
    assert len(info["phase_deg"]) == n_h == 5
    ref = identify_path(Rig(seed=0), n_taps=128, n_samples=7500, f0=150.0, n_harmonics=n_h)
    f = 150.0 * np.arange(1, n_h + 1)
    delay = cal["backend_latency"] + st["period"]
    want = np.radians(ref.info["phase_deg"]) - 2 * np.pi * f * delay / 2500.0
    diff = np.degrees(np.angle(np.exp(1j * (np.radians(info["phase_deg"]) - want))))
    assert np.all(np.abs(diff) < 10.0), diff
    # 3. the shaker on: calibrate refuses with one line; --average gives the shaker-off
    # latency and gain within 5 % (measured: 11 served calibrations, seeds 0..10, against one
    # shaker-off calibration: -0.15 +- 1.24 % (sd), worst -2.70 %; the 6 repeats' f0 gains
    # scatter 1.2-3.0 % each, the disturbance's residue at f0, docs §15.9)
    _shaker(proc, d, True)
    out = _cli("calibrate", "--backend", "sounddevice", "--config", cfg, "--seconds", 2,
               "--out", d / "cal_on", code=2)
    assert "running disturbance" in out and "150 Hz" in out and len(out.strip().splitlines()) == 1
    assert not (d / "cal_on").exists()
    _cli("calibrate", "--backend", "sounddevice", "--config", cfg, "--seconds", 2, "--average",
         "--out", d / "cal_avg")
    avg = json.loads((d / "cal_avg" / "calibration.json").read_text())
    assert avg["latency_samples"] == cal["latency_samples"]
    assert abs(avg["gain"] / cal["gain"] - 1) < 0.05, (avg["gain"], cal["gain"])
    assert len(avg["repeats"]["fit_percent"]) == 6  # --average: 6 repeats by default
    # 4. A1 from path.json: >= 25 dB at 150 Hz against the baseline measured first
    out = _cli("run", "--backend", "sounddevice", "--controller", "A1", "--path",
               d / "path" / "path.json", "--config", cfg, "--seconds", 5,
               "--baseline-seconds", 2, "--out", d / "run")
    meta = json.loads((d / "run" / "run.json").read_text())
    assert meta["stop_reason"] == "duration", out
    assert isinstance(meta["xruns"], int) and isinstance(meta["missed_deadlines"], int)
    assert meta["attenuation_db"]["f0"] >= 25.0, meta["attenuation_db"]
    # the baseline is the rig's control-off level (the rig model in this process), at the
    # sensor in m/s^2
    base = meta["attenuation"]["baseline"]["amplitudes"][0]
    assert abs(base / _rig_off_level() - 1) < 0.05, base


def test_measure_vx_identify_stack_and_run_inv_through_jack(served):
    """measure backend vx (the displacement monitor) -> identify stack -> run INV with it.

    Oracle: the stroke of the rig's stack (platform minus holder) for the same programme in
    this process, and the stack fit's own NRMSE; then INV from that model runs its whole
    time through JACK and lowers f0 against the baseline it measured first.
    """
    from piezoavc.realtime.measure import programme
    from piezoavc.simulation.rig import Rig

    proc, st, d, cfg = served
    assert st["monitor_delay_samples"] >= 0
    _shaker(proc, d, False)
    if not (d / "cal" / "calibration.json").exists():
        _cli("calibrate", "--backend", "sounddevice", "--config", cfg, "--seconds", 2,
             "--out", d / "cal")
    _swap(proc, d, True)
    try:
        _cli("measure", "backend", "vx", "--backend", "sounddevice", "--config", cfg,
             "--calibration", d / "cal" / "calibration.json", "--amplitude", 70,
             "--amplifier-gain", 10, "--frequency", 12.5, "--cycles", 5, "--out", d / "vx")
    finally:
        _swap(proc, d, False)
    lines = [ln for ln in (d / "vx" / "measurement.csv").read_text().splitlines()
             if not ln.startswith("#")]
    rec = dict(zip(lines[0].split(","), np.loadtxt(lines[1:], delimiter=",").T, strict=True))
    v, _ = programme("vx", amplitude=70.0, fs=2500.0, frequency=12.5, n_cycles=5)
    rig = Rig(seed=0, shaker=False)
    x = np.empty(v.size)
    for k in range(v.size):
        rig.step(v[k] / rig.params.g_amp)
        x[k] = rig.y[4] - rig.y[2]
    assert abs(np.ptp(rec["displacement"]) / np.ptp(x) - 1) < 0.03, np.ptp(rec["displacement"])
    fit = _cli("identify", "stack", d / "vx" / "measurement.csv", "--out", d / "stack")
    nrmse = float(fit.split("NRMSE ")[1].split("%")[0])
    assert nrmse < 2.0, fit  # the uncompensated-latency case reads as > 5 % hysteresis
    if not (d / "path" / "path.json").exists():
        _cli("identify", "path", "--backend", "sounddevice", "--config", cfg, "--seconds", 3,
             "--out", d / "path")
    _shaker(proc, d, True)
    out = _cli("run", "--backend", "sounddevice", "--controller", "INV", "--path",
               d / "path" / "path.json", "--stack", d / "stack" / "model.json", "--config",
               cfg, "--seconds", 3, "--baseline-seconds", 1, "--out", d / "run_inv")
    meta = json.loads((d / "run_inv" / "run.json").read_text())
    assert meta["stop_reason"] == "duration", out
    assert meta["attenuation_db"]["f0"] >= 20.0, meta["attenuation_db"]


@pytest.mark.slow
def test_sixty_seconds_through_jack_beside_a_cpu_hog_without_a_trip(served, tmp_path):
    """A1 for 60 s with two busy processes beside it, the watchdog at its default limits."""
    proc, st, d, _ = served
    _shaker(proc, d, False)
    _cli("identify", "path", "--backend", "sounddevice", "--seconds", 3, "--out",
         tmp_path / "path")
    _shaker(proc, d, True)
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        out = _cli("run", "--backend", "sounddevice", "--controller", "A1", "--path",
                   tmp_path / "path" / "path.json", "--seconds", 60, "--baseline-seconds", 2,
                   "--out", tmp_path / "run")
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    assert meta["stop_reason"] == "duration", out
    assert meta["info"]["limits"]["max_xruns"] == 50  # the default budget
    assert meta["attenuation_db"]["f0"] >= 25.0, meta["attenuation_db"]


def test_the_monitors_are_the_stacks_stroke_and_charge(jack_server):
    """The served rig's monitor samples, block by block as its process callback makes them
    (not activated: no peer needed), against the rig stepped in this process (the stroke,
    exactly) and the Preisach model run on the stack's field at the sampling instants
    (the charge ``field_sign n A D``, to 1 % of its peak: the rig steps its Preisach memory
    at substep midpoints)."""
    from piezoavc.actuator import PAPER_GEOMETRY as geo
    from piezoavc.config.schema import HardwareSection
    from piezoavc.realtime.served_rig import RigServer
    from piezoavc.simulation.rig import Rig, RigParams

    hw = HardwareSection(displacement_channel=2, charge_channel=3)  # on the error: a swap
    srv = RigServer(RigParams(), hw, shaker=False, name="piezoavc-test-monitors")
    try:
        assert [m[0] for m in srv._monitors] == ["displacement", "charge"]
        assert srv._monitors[0][1] is None and srv._monitors[1][1].name.endswith(":charge")
        d = srv.monitor_delay
        n, B = 1500, 10
        u = 4.0 * np.sin(2 * np.pi * 17.0 * np.arange(n) / 2500.0)  # DAC V: 40 V at the stack
        mon = np.concatenate([(srv._run_monitored(u[i:i + B]), srv._mon[:, :B].copy())[1]
                              for i in range(0, n, B)], axis=1)
    finally:
        srv.client.close()
    rig = Rig(RigParams(), seed=0, shaker=False)
    x, v = np.empty(n), np.empty(n)
    for k in range(n):
        rig.step(u[k])
        x[k], v[k] = rig.y[4] - rig.y[2], rig.stack_voltage
    # frame j is the instant (j - d) T, as the error port's frame j is the instant j T
    assert np.array_equal(mon[0, d + 1:], x[:n - d - 1])
    h = Rig(RigParams()).hysteresis.copy()
    h.reset()
    D = np.asarray(h.run(geo.field_sign / geo.layer_thickness * v))
    q = geo.field_sign * geo.n_layers * geo.electrode_area * D
    err = np.abs(mon[1, d + 1:] - q[:n - d - 1])
    assert err.max() < 0.01 * np.abs(q).max(), (err.max(), np.abs(q).max())
