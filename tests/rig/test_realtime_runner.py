"""Real-time runner and virtual backends: equivalence, latency, clean stop, signals."""

import json
import os
import signal

import numpy as np
import pytest

from piezoavc.realtime import RealtimeRunner, VirtualRigBackend, compensate_latency
from piezoavc.simulation.rig import Rig
from piezoavc.studies.experiment import make_rig_controller, run_on_rig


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
    ctrl_a = make_rig_controller("A2", seed=0)
    ctrl_b = make_rig_controller("A2", seed=0)
    n = 600
    u_ref, e_ref, _, _ = run_on_rig(Rig(seed=4), ctrl_a, n)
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
    assert np.array_equal(compensate_latency(np.array([1.0, 2.0]), 3), [0, 0, 0, 1, 2])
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
    # zero misses is the bench/CLI figure; on a loaded CI core allow a few
    assert log.missed <= log.info["n_blocks"] // 10
