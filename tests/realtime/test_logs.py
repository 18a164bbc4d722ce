"""Nothing logged is ever lost; every ``--out`` is locked; modes follow the umask (issue 20).

Each case is produced for real: ``kill -9`` of a running ``piezoavc run`` process, a disk
that fills up (a small tmpfs: needs root and ``mount``; in CI, ``PIEZOAVC_CI=1``, it must
run), a second command started while the first one holds the folder, an exception at the
summary step, and the modes of what the commands write under a given umask.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from piezoavc.cli import app
from piezoavc.realtime import RealtimeRunner, RunLog, VirtualRigBackend
from piezoavc.realtime.limits import Limits
from piezoavc.realtime.runner import RESERVE_BYTES, read_blocks, read_signals
from piezoavc.simulation.rig import Rig

FS = 2500.0  # the virtual rig's rate, Hz
ROW = 24  # bytes of one (x, e, u) record in signals.bin


def _cli(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


def _one_error(r, code: int) -> str:
    assert r.exit_code == code, r.output
    assert "Traceback" not in r.output
    errors = [ln for ln in r.output.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1, r.output
    return errors[0]


def _marker(folder: Path) -> dict:
    return json.loads((folder / ".piezoavc.json").read_text())


def _snapshot(root: Path) -> dict[str, tuple[int, int]]:
    return {str(p.relative_to(root)): (p.lstat().st_size, p.lstat().st_mtime_ns)
            for p in sorted(root.rglob("*"))}


def _spawn(*args) -> subprocess.Popen:
    """``python -m piezoavc ARGS`` in its own process (this interpreter, this PYTHONPATH)."""
    return subprocess.Popen([sys.executable, "-m", "piezoavc", *map(str, args)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for(cond, timeout: float, what: str, proc: subprocess.Popen | None = None):
    t0 = time.monotonic()
    while not cond():
        if proc is not None and proc.poll() is not None:
            pytest.fail(f"{what}: the process ended first ({proc.returncode}): "
                        f"{proc.stderr.read()}")
        if time.monotonic() - t0 > timeout:
            pytest.fail(f"{what}: not within {timeout} s")
        time.sleep(0.1)


# -- kill -9 ------------------------------------------------------------------------------------
def test_kill_9_leaves_a_visible_log_that_report_reads_and_no_run_deletes(tmp_path):
    """``kill -9`` of ``run --backend virtual`` 15 s after its start.

    ``--seconds 1200``, not 120: in the default fast mode (~10 us per sample) a 120 s run can
    be over within 15 s on a quiet machine, and there is then nothing to kill; paced, a loaded
    machine's late blocks may stop it first.  The kill also waits for one second of log on
    disk (the start, numba's cache and the controller's path identification take several
    seconds on a loaded machine).
    """
    out = tmp_path / "bench"
    t0 = time.monotonic()
    proc = _spawn("run", "--backend", "virtual", "--seconds", 1200, "--out", out)
    try:
        sig = out / "signals.bin"
        _wait_for(lambda: sig.is_file() and sig.stat().st_size >= ROW * FS
                  and time.monotonic() - t0 >= 15.0, 120, "one second of log", proc)
        # while it runs: the folder is visible, marked running with its pid, and locked
        m = _marker(out)
        assert m["status"] == "running" and m["pid"] == proc.pid
        assert [p.name for p in tmp_path.iterdir() if ".staging-" in p.name] == []
        line = _one_error(_cli("simulate", "--controller", "A1", "--seconds", 1, "--out",
                               out), 2)
        assert "in use" in line and f"pid {proc.pid}" in line and "piezoavc run" in line
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait()
    n_disk = sig.stat().st_size // ROW
    assert n_disk >= FS
    # the log is in the visible folder and loads back
    log = RunLog.load(out)
    assert log.stop_reason.startswith("incomplete") and log.fault
    assert 0 <= n_disk - log.u.size < 3 * 10  # the blocks written whole to both files
    raw = np.fromfile(sig, dtype=np.float64)[:3 * log.u.size].reshape(-1, 3)
    assert np.array_equal(raw[:, 2], log.u) and np.array_equal(raw[:, 1], log.e)
    assert log.controller_time.size * 10 == log.u.size and log.lateness.size == 0  # fast
    # report accepts it and says it is incomplete
    r = _cli("report", out)
    assert r.exit_code == 0, r.output
    html = (out / "report.html").read_text()
    assert "Incomplete run" in html and f"process {proc.pid}" in html
    assert "error and command" in html  # the figure of the log, from signals.bin
    # the next run into the folder (the very same command) leaves it: refused, unchanged
    assert (tmp_path / ".bench.lock").exists()  # the killed holder's: the OS dropped its lock
    before = _snapshot(tmp_path)
    line = _one_error(_cli("run", "--backend", "virtual", "--seconds", 1200, "--out", out),
                      2)
    assert "incomplete" in line and "--force" in line and str(out) in line
    assert _snapshot(tmp_path) == before
    # --force replaces it (the stale lock file locks nothing)
    r = _cli("run", "--backend", "virtual", "--seconds", 0.5, "--out", out, "--force")
    assert r.exit_code == 0, r.output
    assert _marker(out)["status"] == "complete" and not (tmp_path / ".bench.lock").exists()


# -- disk full ----------------------------------------------------------------------------------
@contextlib.contextmanager
def _small_disk(where: Path, free: int):
    """A tmpfs at ``where`` with about ``free`` bytes left (a filler file takes the rest)."""
    where.mkdir()
    size = free + 2 * 1024 * 1024
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        reason = f"cannot mount a tmpfs (root and mount(8) needed): {r.stderr.strip()}"
        if os.environ.get("PIEZOAVC_CI") == "1":
            pytest.fail(f"disk-full test cannot run in CI: {reason}")
        pytest.skip(reason)
    try:
        fill = where / "filler"
        with open(fill, "wb") as fh:
            os.posix_fallocate(fh.fileno(), 0, 2 * 1024 * 1024)
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], check=False)


class Recording(VirtualRigBackend):
    """The virtual rig, keeping every command it was given (what drove the plant)."""

    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.sent: list[np.ndarray] = []

    def write(self, u):
        self.sent.append(np.array(u))
        super().write(u)


class Sine:
    name = "sine"

    def __init__(self, amp=0.5, f=37.0):
        self.k, self.amp, self.f = 0, amp, f

    def step(self, x, e_prev):
        self.k += 1
        return self.amp * np.sin(2 * np.pi * self.f * self.k / FS)

    def freeze(self):
        pass


def test_a_full_disk_trips_the_watchdog_the_plant_ramps_down_and_the_log_stays(tmp_path):
    """Library level: the commands the plant got after the writer failed."""
    free = RESERVE_BYTES + 150 * 1024  # about 2 s of log beyond the reserve
    with _small_disk(tmp_path / "disk", free) as disk:
        be = Recording(Rig(seed=1), block=10, latency=20)
        lim = Limits(ramp=0.2)
        log = RealtimeRunner(be, Sine(), out=disk / "r", limits=lim, handle_signals=False,
                             rt_priority=None).run(30.0)
        meta = json.loads((disk / "r" / "run.json").read_text())
        blocks = np.array(read_blocks(disk / "r"))
        n_disk = read_signals(disk / "r").shape[0]
    assert log.stop_reason.startswith("watchdog: log writer failed")
    assert "No space left on device" in log.stop_reason and log.fault
    assert meta["stop_reason"] == log.stop_reason  # run.json fits into the reserve
    err = meta["info"]["log_error"]
    sent = np.concatenate(be.sent)
    # the plant was stopped: ramp + latency flush after the failure was seen; < 1 s after
    # the last sample on disk
    after = sent[err["block"] * 10:]
    assert (sent.size - log.u.size) / FS < 1.0 and meta["info"]["n_blocks"] * 10 == sent.size
    ramp_n = int(round(lim.ramp * FS))
    assert 0 < abs(after[0]) <= 0.5 and np.all(np.diff(np.abs(after[:ramp_n])) <= 1e-12)
    assert np.all(after[ramp_n:] == 0.0) and after.size == ramp_n + 3 * 10  # + the flush
    # wall clock: from the last block on disk to the end of the loop
    assert meta["info"]["wall_s"] - blocks[-1, 1] < 1.0
    # what was written is kept and is the run's start, sample for sample
    assert log.u.size >= FS and log.u.size <= n_disk and log.u.size == 10 * blocks.shape[0]
    assert np.array_equal(log.u, sent[:log.u.size])
    assert log.u.size < sent.size  # (the disk did fill before the end)


def test_a_full_disk_run_exits_3_says_why_and_the_folder_is_marked(tmp_path):
    # room for the baseline.npz written first (3 s of e and x, float64) and 200 KiB of log
    free = RESERVE_BYTES + 200 * 1024 + 2 * 8 * int(3 * FS) + 4096
    with _small_disk(tmp_path / "disk", free) as disk:
        out = disk / "r"
        r = _cli("run", "--backend", "virtual", "--seconds", 30, "--out", out)
        line = _one_error(r, 3)
        assert "log writer failed" in line and "No space left on device" in line
        assert "kept" in line and str(out) in line
        m = _marker(out)
        log = RunLog.load(out)
        summary = (out / "summary.md").read_text()
    assert m["status"] == "incomplete" and "No space left on device" in m["cause"]
    assert log.stop_reason.startswith("watchdog: log writer failed") and log.u.size >= FS
    assert "log writer failed" in summary


# -- after the loop -----------------------------------------------------------------------------
def test_an_exception_at_the_summary_step_keeps_the_folder_marked_failed(tmp_path,
                                                                         monkeypatch):
    import piezoavc.cli as cli

    def broken(*a, **k):
        raise RuntimeError("figure backend exploded")

    monkeypatch.setattr(cli, "_write_run_summary", broken)
    out = tmp_path / "r"
    line = _one_error(_cli("run", "--backend", "virtual", "--seconds", 1, "--out", out), 3)
    assert "RuntimeError: figure backend exploded" in line and "kept" in line
    m = _marker(out)
    assert m["status"] == "failed" and m["cause"] == "RuntimeError: figure backend exploded"
    log = RunLog.load(out)  # the runner finished: run.json and the signals are whole
    assert log.stop_reason == "duration" and log.u.size == log.info["n_blocks"] * 10 > FS
    monkeypatch.undo()
    before = _snapshot(tmp_path)
    line = _one_error(_cli("run", "--backend", "virtual", "--seconds", 1, "--out", out), 2)
    assert "failed" in line and "figure backend exploded" in line and "--force" in line
    assert _snapshot(tmp_path) == before


def test_a_crash_in_the_baseline_leaves_a_visible_folder_marked_failed(tmp_path,
                                                                      monkeypatch):
    """The control-off baseline is measured inside the live folder (marked running), so an
    exception there is logged: the folder stays, marked failed with the cause."""
    import piezoavc.studies.hardware as hwst

    out = tmp_path / "r"
    seen = {}

    def crashing(be, cfg, *, seconds, f0, **k):
        seen["marker"] = _marker(out)  # the folder exists while the baseline is measured
        raise RuntimeError("ADC stalled in the baseline")

    monkeypatch.setattr(hwst, "measure_baseline", crashing)
    line = _one_error(_cli("run", "--backend", "virtual", "--seconds", 1, "--out", out), 3)
    assert "RuntimeError: ADC stalled in the baseline" in line and "kept" in line
    assert seen["marker"]["status"] == "running" and seen["marker"]["pid"] == os.getpid()
    m = _marker(out)
    assert m["status"] == "failed" and m["cause"] == "RuntimeError: ADC stalled in the baseline"
    # without the fault the baseline is in the folder before the loop starts
    monkeypatch.undo()
    r = _cli("run", "--backend", "virtual", "--seconds", 1, "--out", tmp_path / "ok")
    assert r.exit_code == 0, r.output
    with np.load(tmp_path / "ok" / "baseline.npz") as z:
        assert z["e"].size == int(1.0 * FS)  # --baseline-seconds defaults to the run's 1 s


# -- the lock -----------------------------------------------------------------------------------
def test_two_commands_into_one_out_one_succeeds_the_other_is_refused(tmp_path):
    out = tmp_path / "o"
    first = _spawn("run", "--backend", "virtual", "--seconds", 20, "--out", out)
    try:
        lock = tmp_path / ".o.lock"
        _wait_for(lambda: lock.is_file() and lock.stat().st_size > 0, 120, "the lock", first)
        for args in (["run", "--backend", "virtual", "--seconds", 60],
                     ["run", "--seconds", 1, "--force"],  # --force cannot take it either
                     ["simulate", "--controller", "A1", "--seconds", 1]):
            line = _one_error(_cli(*args, "--out", out), 2)
            assert "in use" in line and f"pid {first.pid}" in line, line
        _, err = first.communicate(timeout=180)
    finally:
        first.kill()
        first.wait()
    assert first.returncode == 0, err
    assert _marker(out)["status"] == "complete" and _marker(out)["pid"] == first.pid
    assert RunLog.load(out).stop_reason == "duration" and not lock.exists()


def test_the_lock_names_its_holder_and_dies_with_it(tmp_path):
    """A process holding ``--out`` (only the lock: fast) refuses every command; killed, not."""
    out = tmp_path / "o"
    holder = subprocess.Popen([sys.executable, "-c", (
        "import sys, time\n"
        "from piezoavc.studies._output import output_lock\n"
        f"with output_lock({str(out)!r}, 'holder'):\n"
        "    print('locked', flush=True)\n"
        "    time.sleep(120)\n")], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        before = _snapshot(tmp_path)
        for args in (["simulate", "--controller", "A1", "--seconds", 0.5],
                     ["actuator", "--force"], ["sweep", "--study", "amplitude", "--seconds", 0.5]):
            line = _one_error(_cli(*args, "--out", out), 2)
            assert f"pid {holder.pid}: piezoavc holder" in line and str(out) in line, line
        assert _snapshot(tmp_path) == before and not out.exists()
    finally:
        holder.kill()  # SIGKILL: no release code runs, the lock file stays
        holder.wait()
    assert (tmp_path / ".o.lock").exists()
    r = _cli("simulate", "--controller", "A1", "--seconds", 0.5, "--out", out)
    assert r.exit_code == 0, r.output
    assert not (tmp_path / ".o.lock").exists()  # released (and removed) at the end


# -- modes --------------------------------------------------------------------------------------
@pytest.mark.parametrize("umask,dmode,fmode,commands", [
    (0o022, 0o755, 0o644, ("run", "simulate")),  # the lab PC's default
    (0o027, 0o750, 0o640, ("simulate",))])  # not a fixed mode: the umask's
def test_modes_follow_the_umask(tmp_path, umask, dmode, fmode, commands):
    args = {"run": ["run", "--backend", "virtual", "--seconds", 0.5],  # written in place
            "simulate": ["simulate", "--controller", "A1", "--seconds", 0.5]}  # staged
    old = os.umask(umask)
    try:
        for name in commands:
            out = tmp_path / name
            r = _cli(*args[name], "--out", out)
            assert r.exit_code == 0, r.output
            assert _cli("report", out).exit_code == 0  # written through a temporary file
            assert stat.S_IMODE(out.stat().st_mode) == dmode, out
            files = list(out.iterdir())
            assert {"report.html", ".piezoavc.json"} <= {p.name for p in files}
            for p in files:
                assert stat.S_IMODE(p.stat().st_mode) == fmode, p
    finally:
        os.umask(old)


# -- loading back -------------------------------------------------------------------------------
@pytest.mark.parametrize("paced", [False, True])
def test_run_log_load_gives_back_the_log_the_run_returned(tmp_path, paced):
    be = VirtualRigBackend(Rig(seed=2), block=8, latency=16, paced=paced)
    log = RealtimeRunner(be, Sine(0.3, 61.0), out=tmp_path / "r", ramp=0.02,
                         handle_signals=False, rt_priority=None).run(0.3)
    back = RunLog.load(tmp_path / "r")
    for name in ("x", "e", "u", "controller_time", "lateness"):
        assert np.array_equal(getattr(back, name), getattr(log, name)), name
    assert back.to_dict() == json.loads(json.dumps(log.to_dict()))
    assert (back.missed, back.xruns, back.stop_reason) == (log.missed, log.xruns,
                                                           log.stop_reason)
    assert back.lateness.size == (log.controller_time.size if paced else 0)


def test_run_log_load_of_a_cut_log_keeps_the_whole_blocks(tmp_path):
    out = tmp_path / "r"
    be = VirtualRigBackend(Rig(seed=2), block=8, latency=16)
    log = RealtimeRunner(be, Sine(), out=out, ramp=0.02, handle_signals=False).run(0.2)
    # as a writer killed mid-record leaves it: run.json of the start, a record cut short
    meta = json.loads((out / "run.json").read_text())
    (out / "run.json").write_text(json.dumps({"stop_reason": None, "info": meta["info"]}))
    (out / "signals.npz").unlink()
    with open(out / "signals.bin", "r+b") as fh:
        fh.truncate(ROW * (log.u.size - 5) + 7)
    back = RunLog.load(out)
    n = (log.u.size - 8) // 8 * 8  # the last block is no longer whole
    assert back.u.size == n and np.array_equal(back.u, log.u[:n])
    assert back.controller_time.size == n // 8 and back.stop_reason.startswith("incomplete")
    assert back.info["n_blocks"] == n // 8


def test_run_log_load_refuses_other_folders_with_one_line(tmp_path):
    from piezoavc.errors import ParameterError

    with pytest.raises(ParameterError, match="not a run folder"):
        RunLog.load(tmp_path)
