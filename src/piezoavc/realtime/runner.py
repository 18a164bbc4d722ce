"""Block runner: any streaming controller through any :class:`~piezoavc.realtime.backend.Backend`.

Loop per block: ``x, e = backend.read()``; for every sample ``u[i] = controller.step(x[i],
e[i])``; ``backend.write(u)``; log the block.  The per-block controller time (wall clock) and
the backend's deadline misses are recorded.

Stopping (:meth:`RealtimeRunner.stop`, SIGINT or SIGTERM while :meth:`RealtimeRunner.run` is
active, or the end of the requested duration): the controller is frozen, the command is ramped
linearly to zero over ``ramp`` seconds, zeros are written until the latency queue holds only
zeros, the backend is stopped, and the log is flushed.  The result folder then holds

``signals.bin``
    float64 records ``(x, e, u)`` per sample, appended and flushed as the blocks come
    (readable after a crash: ``np.fromfile(path).reshape(-1, 3)``);
``blocks.csv``
    one line per block: index, wall time (s), controller time (s), phase;
``run.json``
    settings, controller name, stop reason, timing statistics (written last);
``signals.npz``
    the same signals as arrays (written on a clean stop).

The loop itself never touches the disk: blocks go through a queue to a writer thread that
appends and flushes them (a write or flush that blocks on the file system for tens of ms would
otherwise miss deadlines), and the cyclic garbage collector is paused during the run (the loop
creates no reference cycles; a collection pass over a long run's objects is a stall).
"""

from __future__ import annotations

import gc
import json
import math
import queue
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from piezoavc.realtime import _os

__all__ = ["RealtimeRunner", "RunLog"]


@dataclass(eq=False)
class RunLog:
    """Everything a run logged.

    Attributes
    ----------
    x, e, u
        Reference (-), error (ADC V) and command (DAC V) per sample.
    controller_time
        Wall-clock controller time per block, s.
    lateness
        Per block: write time minus its deadline, s (paced backends; empty otherwise).
    missed
        Blocks written after their deadline.
    stop_reason
        ``"duration"``, ``"stop()"``, ``"SIGINT"``, ``"SIGTERM"`` or ``"error: ..."``.
    info
        Settings (block, latency, fs, controller, ramp ...).
    """

    x: np.ndarray
    e: np.ndarray
    u: np.ndarray
    controller_time: np.ndarray
    lateness: np.ndarray
    missed: int
    stop_reason: str
    info: dict[str, Any] = field(default_factory=dict)

    def timing(self) -> dict[str, float]:
        """Controller time per block and per sample: mean, p99, max (s)."""
        ct = self.controller_time
        B = int(self.info.get("block", 1))
        if ct.size == 0:
            return {}
        return {"block_mean_s": float(ct.mean()), "block_p99_s": float(np.percentile(ct, 99)),
                "block_max_s": float(ct.max()), "sample_mean_s": float(ct.mean() / B),
                "sample_p99_s": float(np.percentile(ct, 99) / B),
                "sample_period_s": 1.0 / float(self.info.get("fs", 1.0))}

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (no signals)."""
        d = {"n_samples": int(self.u.size), "missed_deadlines": int(self.missed),
             "stop_reason": self.stop_reason, "timing": self.timing(), "info": self.info}
        if self.lateness.size:
            d["lateness_max_s"] = float(self.lateness.max())
            d["late_episodes"] = self.late_episodes()
        return d

    def to_dataframe(self) -> Any:
        """The logged samples as a DataFrame indexed by ``time`` (s).

        Columns ``x`` (1), ``e`` (ADC V), ``u`` (DAC V); settings, stop reason and timing in
        ``df.attrs`` (:func:`piezoavc.export.run_log_to_dataframe`).
        """
        from piezoavc.export import run_log_to_dataframe

        return run_log_to_dataframe(self)

    def to_xarray(self) -> Any:
        """The log as an xarray Dataset over ``time`` (s) and ``block``, units attached.

        See :func:`piezoavc.export.run_log_to_xarray`.
        """
        from piezoavc.export import run_log_to_xarray

        return run_log_to_xarray(self)

    def late_episodes(self) -> list[dict[str, float]]:
        """Runs of consecutive late blocks: first block, length and worst lateness (s).

        One stall of the process makes the blocks after it late until the loop catches up,
        so the episodes (not the count of late blocks) say how often the loop was held up and
        for how long (``max_late_s`` + the block's slack ~ the stall).
        """
        late = np.flatnonzero(self.lateness > 0)
        if late.size == 0:
            return []
        runs = np.split(late, np.flatnonzero(np.diff(late) > 1) + 1)
        return [{"first_block": int(r[0]), "blocks": int(r.size),
                 "max_late_s": float(self.lateness[r].max())} for r in runs]


class RealtimeRunner:
    """Drive ``controller`` through ``backend`` block by block (see the module docstring).

    Parameters
    ----------
    backend
        A :class:`~piezoavc.realtime.backend.Backend`.
    controller
        Any streaming controller (``step(x, e_prev) -> u``, ``freeze()``).
    out
        Result folder (created); None: log in memory only.
    ramp
        Ramp-down duration, s.
    handle_signals
        Install SIGINT/SIGTERM handlers during :meth:`run` (main thread only).
    u_limit
        Commands are clipped to +-u_limit (DAC V) before they are written.
    rt_priority
        Paced backends only: run the loop under ``SCHED_FIFO`` at this priority and with
        all memory locked (:mod:`piezoavc.realtime._os`), if the OS permits; None: neither.
        What was applied is logged (``run.json``: ``info.os``).
    """

    def __init__(self, backend, controller, *, out: str | Path | None = None,
                 ramp: float = 0.1, handle_signals: bool = True,
                 u_limit: float = 10.0, rt_priority: int | None = 50) -> None:
        self.backend = backend
        self.controller = controller
        self.out = Path(out) if out is not None else None
        self.ramp = float(ramp)
        self.handle_signals = bool(handle_signals)
        self.u_limit = float(u_limit)
        self.rt_priority = rt_priority
        self._stop = threading.Event()
        self._reason = ""
        self.freeze_at: int | None = None

    def stop(self, reason: str = "stop()") -> None:
        """Request a clean stop (thread- and signal-safe); :meth:`run` ramps down and returns."""
        if not self._stop.is_set():
            self._reason = reason
        self._stop.set()

    # ---------------------------------------------------------------------------------------
    def run(self, seconds: float, *, freeze_after: float | None = None,
            progress=None) -> RunLog:
        """Run for ``seconds`` (or until stopped); returns the :class:`RunLog`.

        ``freeze_after`` (s) freezes the controller's adaptation from then on (measurement with
        frozen weights).  ``progress(block_index, n_blocks)`` is called after every block.
        """
        be, ctrl = self.backend, self.controller
        B, fs = be.block, be.fs
        n_blocks = int(math.ceil(seconds * fs / B))
        freeze_block = None if freeze_after is None else int(freeze_after * fs // B)
        old = {}
        if self.handle_signals and threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                old[sig] = signal.signal(sig, self._on_signal)
        files = self._open_files()
        xs, es, us, cts = [], [], [], []
        ramp_n = max(1, int(round(self.ramp * fs)))
        ramp_left = None  # samples left in the ramp once stopping
        flush_left = None  # blocks of zeros still to write
        frozen = False
        self._warm_up(ctrl, B)
        os_info: dict[str, Any] = {"mlockall": False, "sched_fifo": None}
        old_sched = None
        if self.rt_priority is not None and getattr(be, "paced", False):
            os_info["mlockall"] = _os.lock_memory()
            old_sched = _os.set_fifo(self.rt_priority)
            os_info["sched_fifo"] = self.rt_priority if old_sched is not None else None
        old_switch = sys.getswitchinterval()
        if getattr(be, "paced", False):
            sys.setswitchinterval(1e-4)
            os_info["gil_switch_interval_s"] = 1e-4
        gc_was_enabled = gc.isenabled()
        gc.disable()
        t_start = time.perf_counter()
        be.start()
        j = 0
        try:
            while True:
                if ramp_left is None and (self._stop.is_set() or j >= n_blocks):
                    if not self._stop.is_set():
                        self._reason = "duration"
                    ramp_left = ramp_n
                    if not frozen:
                        ctrl.freeze()
                        frozen = True
                if freeze_block is not None and j == freeze_block and not frozen:
                    ctrl.freeze()
                    frozen = True
                x, e = be.read()
                t0 = time.perf_counter()
                u = np.empty(B)
                if flush_left is not None:
                    u[:] = 0.0
                else:
                    for i in range(B):
                        u[i] = ctrl.step(float(x[i]), float(e[i]))
                ct = time.perf_counter() - t0
                phase = "run"
                if ramp_left is not None and flush_left is None:
                    phase = "ramp"
                    k = np.arange(B)
                    g = np.clip((ramp_left - k) / ramp_n, 0.0, 1.0)
                    u *= g
                    ramp_left -= B
                    if ramp_left <= 0:
                        flush_left = int(math.ceil(be.latency / B)) + 1
                elif flush_left is not None:
                    phase = "flush"
                    flush_left -= 1
                np.clip(u, -self.u_limit, self.u_limit, out=u)
                if not np.all(np.isfinite(u)):
                    u[:] = 0.0
                    self._reason = self._reason or "error: non-finite command"
                    self._stop.set()
                be.write(u)
                xs.append(x)
                es.append(e)
                us.append(u)
                cts.append(ct)
                self._log_block(files, j, time.perf_counter() - t_start, ct, x, e, u, phase)
                if progress is not None:
                    progress(j, n_blocks)
                j += 1
                if flush_left is not None and flush_left <= 0:
                    break
        except BaseException as exc:  # still leave a readable folder, DAC at zero
            self._reason = f"error: {type(exc).__name__}: {exc}"
            raise
        finally:
            try:
                be.stop()
            finally:
                if gc_was_enabled:
                    gc.enable()
                sys.setswitchinterval(old_switch)
                _os.restore_scheduler(old_sched)
                if os_info["mlockall"]:
                    _os.unlock_memory()
                for sig, h in old.items():
                    signal.signal(sig, h)
                log = RunLog(
                    x=np.concatenate(xs) if xs else np.zeros(0),
                    e=np.concatenate(es) if es else np.zeros(0),
                    u=np.concatenate(us) if us else np.zeros(0),
                    controller_time=np.asarray(cts, dtype=float),
                    lateness=np.asarray(getattr(be, "lateness", []), dtype=float),
                    missed=int(getattr(be, "missed", 0)), stop_reason=self._reason or "?",
                    info={"block": B, "latency": be.latency, "fs": fs,
                          "paced": bool(getattr(be, "paced", False)),
                          "controller": getattr(ctrl, "name", type(ctrl).__name__),
                          "seconds_requested": seconds, "ramp_s": self.ramp,
                          "freeze_after_s": freeze_after, "n_blocks": j, "os": os_info,
                          "wall_s": time.perf_counter() - t_start})
                self._close_files(files, log)
        self.log = log
        return log

    @staticmethod
    def _warm_up(ctrl, n: int) -> None:
        """Run a throw-away copy for one block so JIT compilation happens before the clock."""
        import copy

        try:
            w = ctrl.copy() if hasattr(ctrl, "copy") else copy.deepcopy(ctrl)
        except Exception:  # noqa: BLE001 - an uncopyable controller is just not warmed up
            return
        for _ in range(n):
            w.step(0.0, 0.0)

    def _on_signal(self, signum, frame) -> None:
        self.stop(signal.Signals(signum).name)

    # ---- logging ----------------------------------------------------------------------------
    def _open_files(self) -> _LogWriter | None:
        if self.out is None:
            return None
        self.out.mkdir(parents=True, exist_ok=True)
        return _LogWriter(self.out)

    @staticmethod
    def _log_block(files, j, t, ct, x, e, u, phase) -> None:
        if files is not None:
            files.put((j, t, ct, x, e, u, phase))

    def _close_files(self, files, log: RunLog) -> None:
        if files is None:
            return
        files.close()
        np.savez(self.out / "signals.npz", x=log.x, e=log.e, u=log.u,
                 controller_time=log.controller_time, lateness=log.lateness)
        (self.out / "run.json").write_text(json.dumps(log.to_dict(), indent=2) + "\n")


class _LogWriter:
    """Appends the logged blocks to ``signals.bin`` / ``blocks.csv`` from a writer thread."""

    def __init__(self, out: Path) -> None:
        self._sig = open(out / "signals.bin", "wb")  # noqa: SIM115
        self._blk = open(out / "blocks.csv", "w")  # noqa: SIM115
        self._blk.write("block,wall_s,controller_s,phase\n")
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._work, name="piezoavc-log", daemon=True)
        self._thread.start()

    def put(self, item) -> None:
        self._q.put(item)

    def _work(self) -> None:
        try:
            while True:
                item = self._q.get()
                if item is None:
                    break
                j, t, ct, x, e, u, phase = item
                np.column_stack([x, e, u]).astype(np.float64).tofile(self._sig)
                self._blk.write(f"{j},{t:.6f},{ct:.9f},{phase}\n")
                if self._q.empty():
                    self._sig.flush()
                    self._blk.flush()
        except (OSError, ValueError) as exc:  # disk full, file closed: reported by close()
            self.error: Exception | None = exc

    error: Exception | None = None

    def close(self) -> None:
        """Write everything queued, flush and close; raise the writer's I/O error if any."""
        self._q.put(None)
        self._thread.join()
        self._sig.close()
        self._blk.close()
        if self.error is not None:
            raise OSError(f"run log: writing failed: {self.error}") from self.error
