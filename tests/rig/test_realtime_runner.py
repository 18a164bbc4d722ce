"""Real-time runner and virtual backends: equivalence, latency, clean stop, signals."""

import json
import os
import signal

import numpy as np
import pytest

from piezoavc.realtime import RealtimeRunner, VirtualRigBackend
from piezoavc.simulation.rig import Rig


class Const:
    """A stub controller: a fixed command; counts steps and freezes."""

    name = "const"

    def __init__(self, value=0.05):
        self.value = value
        self.frozen = False
        self.seen = []

    def step(self, x, e_prev):
        self.seen.append(e_prev)
        return self.value

    def freeze(self):
        self.frozen = True


def test_block1_latency0_runner_equals_direct_loop():
    from piezoavc.simulation.rig import rig_controller
    from piezoavc.simulation.runner import ClosedLoop

    ctrl_a = rig_controller("A2", Rig(seed=0), seed=0)
    ctrl_b = rig_controller("A2", Rig(seed=0), seed=0)
    n = 600
    u_ref, e_ref = ClosedLoop(Rig(seed=4), ctrl_a).run(n)
    # the runner logs the error the controller adapted with: e[k] is the one u[k-1] made
    e_ref = np.r_[0.0, e_ref[:-1]]
    be = VirtualRigBackend(Rig(seed=4), block=1, latency=0)
    log = RealtimeRunner(be, ctrl_b, handle_signals=False, ramp=0.0004).run(n / 2500)
    assert np.array_equal(log.u[:n], u_ref)
    assert np.array_equal(log.e[:n], e_ref)


@pytest.mark.parametrize("block,latency", [(10, 20), (7, 6), (25, 50)])
def test_commands_reach_the_rig_latency_samples_later(block, latency, rng):
    u = 0.05 * rng.standard_normal(400)

    class Replay(Const):
        def step(self, x, e_prev):
            k = len(self.seen)
            self.seen.append(e_prev)
            return float(u[k]) if k < u.size else 0.0

    be = VirtualRigBackend(Rig(seed=2), block=block, latency=latency)
    log = RealtimeRunner(be, Replay(), handle_signals=False, ramp=0.0).run(400 / 2500)
    # oracle: the rig driven directly with the commands delayed by `latency`
    e_direct = Rig(seed=2).run(np.concatenate([np.zeros(latency), u]))
    e_direct = np.concatenate([[0.0], e_direct])
    m = min(log.e.size, 400)
    assert np.array_equal(log.e[:m], e_direct[:m])


def test_latency_compensation_prepends_the_delay():
    with pytest.raises(ValueError, match="latency"):
        VirtualRigBackend(Rig(), block=10, latency=5)


def test_stop_ramps_to_zero_flushes_and_leaves_a_readable_folder(tmp_path):
    be = VirtualRigBackend(Rig(seed=1), block=10, latency=20)
    ctrl = Const(0.2)
    runner = RealtimeRunner(be, ctrl, out=tmp_path / "run", ramp=0.02, handle_signals=False)

    def progress(j, n):
        if j == 30:
            runner.stop()

    log = runner.run(10.0, progress=progress)
    assert log.stop_reason == "stop()" and ctrl.frozen
    u = log.u
    assert u[0] == 0.2 and u[-1] == 0.0
    ramp = u[310:]
    assert np.all(np.diff(ramp) <= 1e-15) and ramp.min() == 0.0  # monotone ramp down
    assert np.all(u[-30:] == 0.0)  # zeros until the latency queue is flushed
    run = tmp_path / "run"
    meta = json.loads((run / "run.json").read_text())
    assert meta["stop_reason"] == "stop()" and meta["n_samples"] == u.size
    sig = np.fromfile(run / "signals.bin").reshape(-1, 3)
    assert np.array_equal(sig[:, 2], u)
    with np.load(run / "signals.npz") as z:
        assert np.array_equal(z["e"], log.e)
    assert len((run / "blocks.csv").read_text().splitlines()) == u.size // 10 + 1


def test_sigterm_stops_cleanly(tmp_path):
    be = VirtualRigBackend(Rig(seed=1), block=10, latency=20)
    runner = RealtimeRunner(be, Const(0.1), out=tmp_path / "sig", ramp=0.01)
    before = signal.getsignal(signal.SIGTERM)

    def progress(j, n):
        if j == 5:
            os.kill(os.getpid(), signal.SIGTERM)

    log = runner.run(10.0, progress=progress)
    assert log.stop_reason == "SIGTERM"
    assert log.u[-1] == 0.0 and log.u.size < 25_000
    assert signal.getsignal(signal.SIGTERM) is before
    assert (tmp_path / "sig" / "run.json").exists()


def test_paced_backend_keeps_wall_clock_time():
    import time

    be = VirtualRigBackend(Rig(seed=0), block=10, latency=20, paced=True)
    t = time.perf_counter()
    log = RealtimeRunner(be, Const(0.0), handle_signals=False, ramp=0.0).run(0.4)
    wall = time.perf_counter() - t
    assert wall >= 0.4 * 0.95
    assert log.lateness.size == log.info["n_blocks"]
    assert log.missed == int(np.sum(log.lateness > 0))
    # Zero misses over 60 s is the CLI/README figure.  A VM can stall the process for
    # 50-150 ms now and then (the blocks after it are late until the loop catches up), so
    # here: most blocks on time, with the slack a loop that keeps up has (4.4 ms budget)
    assert np.median(log.lateness) < -1e-3, np.median(log.lateness)
    assert np.mean(log.lateness <= 0) >= 0.6, log.missed


@pytest.mark.parametrize("name", ["A1", "A2", "H"])
def test_a_copy_of_a_controller_has_the_originals_kernel_signature(name):
    # The runner warms up a deep copy before the clock starts; it only warms the original's
    # machine code if every kernel argument has the same numba type (read-only arrays are a
    # different type, and a fresh specialisation in block 0 missed its deadline).
    import copy

    from numba import typeof

    from piezoavc.control.base import Design, get_controller
    from piezoavc.control.path import PathModel

    path = PathModel.from_fir(np.r_[0.0, 2.7, np.zeros(8)], 2500.0)
    ctrl = get_controller(name)(Design(f0=150.0, fs=2500.0, n_harmonics=4, path=path),
                                **({} if name == "H" else {"mu": 0.05}))
    twin = copy.deepcopy(ctrl)
    assert [typeof(a) for a in ctrl.kernel_args] == [typeof(a) for a in twin.kernel_args]


def test_paced_run_restores_the_process_and_logs_the_os_measures(tmp_path):
    import gc
    import sys

    sched = os.sched_getscheduler(0) if hasattr(os, "sched_getscheduler") else None
    switch = sys.getswitchinterval()
    be = VirtualRigBackend(Rig(seed=0), block=10, paced=True)
    log = RealtimeRunner(be, Const(0.0), out=tmp_path / "p", handle_signals=False,
                         ramp=0.0).run(0.1)
    info = json.loads((tmp_path / "p" / "run.json").read_text())["info"]["os"]
    assert info == log.info["os"] and set(info) >= {"mlockall", "sched_fifo"}
    assert info["gil_switch_interval_s"] == 1e-4
    assert gc.isenabled() and sys.getswitchinterval() == switch
    if sched is not None:
        assert os.sched_getscheduler(0) == sched
    fast = RealtimeRunner(VirtualRigBackend(Rig(seed=0), block=10), Const(0.0),
                          handle_signals=False, ramp=0.0).run(0.05)
    assert fast.info["os"] == {"mlockall": False, "sched_fifo": None}  # fast mode: untouched


def test_log_writer_keeps_its_failure_for_the_watchdog(tmp_path):
    from piezoavc.realtime.runner import _LogWriter

    w = _LogWriter(tmp_path)
    w._sig.close()  # the next write fails inside the writer thread
    w.put((0, 0.0, 0.0, 0.0, 0, 0, np.zeros(2), np.zeros(2), np.zeros(2), "run"))
    w.close()  # no exception here: the loop trips on w.error (tests/realtime/test_logs.py)
    assert isinstance(w.error, ValueError) and "closed file" in str(w.error)


def test_late_episodes_group_consecutive_late_blocks():
    from piezoavc.realtime.runner import RunLog

    lat = np.array([-1, 2, 1, -1, -1, 3, -1, 0.5]) * 1e-3
    log = RunLog(x=np.zeros(0), e=np.zeros(0), u=np.zeros(0), controller_time=np.zeros(8),
                 lateness=lat, missed=4, stop_reason="duration")
    assert log.late_episodes() == [
        {"first_block": 1, "blocks": 2, "max_late_s": 2e-3},
        {"first_block": 5, "blocks": 1, "max_late_s": 3e-3},
        {"first_block": 7, "blocks": 1, "max_late_s": 0.5e-3}]
    assert log.to_dict()["late_episodes"] == log.late_episodes()


def test_cli_run_fast_writes_the_log_and_reads_out_the_harmonics(tmp_path):
    from typer.testing import CliRunner

    from piezoavc.cli import app

    out = tmp_path / "r"
    r = CliRunner().invoke(app, ["run", "--backend", "virtual", "--controller", "A2",
                                 "--seconds", "2.5", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "attenuation against the control-off baseline" in r.output
    assert "at 150/300/450/600 Hz" in r.output and "m/s^2 at the harmonics" in r.output
    meta = json.loads((out / "run.json").read_text())
    assert meta["stop_reason"] == "duration" and meta["info"]["latency"] == 30
    assert meta["info"]["os"] == {"mlockall": False, "sched_fifo": None}  # fast: untouched
    # like every command: a figure and a summary that carries the printed line
    assert (out / "run_log.png").stat().st_size > 10_000
    md = (out / "summary.md").read_text()
    assert "missed deadlines: 0" in md and "attenuation against" in md
    # the settings that ran are in the log: the rig's A2 (its step for the latency)
    ran = meta["info"]["controller_settings"]
    assert ran["n_taps"] == 128 and 0 < ran["mu"] < 0.05
    # [control.NAME] of --config is honoured on the virtual rig, as by `simulate --plant rig`
    cfg = tmp_path / "c.toml"
    cfg.write_text("[control.A2]\nmu = 0.0123\nn_taps = 96\n")
    r = CliRunner().invoke(app, ["run", "--backend", "virtual", "--controller", "A2",
                                 "--seconds", "1", "--baseline-seconds", "0.5", "--config",
                                 str(cfg), "--out", str(tmp_path / "c")])
    assert r.exit_code == 0, r.output
    ran = json.loads((tmp_path / "c" / "run.json").read_text())["info"]["controller_settings"]
    assert (ran["mu"], ran["n_taps"]) == (0.0123, 96)
    for args, word in ((["--backend", "nidaq"], "backend"), (["--controller", "B7"],
                                                             "controller")):
        r = CliRunner().invoke(app, ["run", *args, "--seconds", "1", "--out",
                                     str(tmp_path / "x")])
        assert r.exit_code == 2 and word in r.output
