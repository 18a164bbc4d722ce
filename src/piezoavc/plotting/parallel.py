"""A command's figures drawn on two cores (issue 24: the figures of a command).

A command's figures are most of its warm wall time (``reproduce table1``: 2.9 s of 4.9 s
serially, docs/measured.md "Start-up"), and drawing is single-threaded Python.
:class:`FigureWorker` forks one child when the command *starts*: while the caller computes,
the child imports matplotlib (0.5 s).  :meth:`FigureWorker.draw` then hands it the figure jobs
(``(function, args)`` pairs, pickled once into a temporary file: shared data goes over once,
and the caller does not wait for the child to read it) and both processes take
jobs from one queue (a pipe of job numbers, one byte each, which each read takes whole), so
the child, ready first, draws more of them.  The child sends back the file names of its jobs,
or the one-line error of its first failure, which the caller raises as its own (an
``OSError`` naming the error: a full disk is an error, never a missing figure).  Each job
writes its own files, the same bytes as drawn in order (tested).

Serial instead (the same jobs, in order, in the caller): on one CPU, without ``os.fork`` (not
POSIX), with threads running other than the package's own progress ticker (a fork copies
only the calling one: a notebook's kernel, a GUI), or with ``PIEZOAVC_FIGURE_WORKERS=1``.
"""

from __future__ import annotations

import contextlib
import json
import os
import pickle
import sys
import tempfile
import threading
import traceback
from collections.abc import Callable, Sequence
from typing import Any

from piezoavc.plotting.style import current_format, figure_format

__all__ = ["FigureWorker"]

_Job = tuple[Callable[..., list[str]], tuple[Any, ...]]
"""A figure job: a module-level function and its arguments; it returns the names it wrote."""

MAX_JOBS = 255  # job numbers travel as single bytes


def _parallel_ok() -> bool:
    if not hasattr(os, "fork") or os.environ.get("PIEZOAVC_FIGURE_WORKERS", "2") == "1":
        return False
    others = [t for t in threading.enumerate() if t is not threading.current_thread()]
    if any(not t.name.startswith("piezoavc-") for t in others):
        return False  # a fork copies only this thread (a notebook's kernel, a GUI ...)
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:
        cpus = os.cpu_count() or 1
    return cpus >= 2


def _read_all(fd: int) -> bytes:
    chunks = []
    while True:
        b = os.read(fd, 1 << 16)
        if not b:
            return b"".join(chunks)
        chunks.append(b)


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def _take(tokens: int) -> int | None:
    b = os.read(tokens, 1)
    return b[0] if b else None


def _run(entry: tuple[str, _Job]) -> list[str]:
    fmt, (fn, args) = entry
    with figure_format(fmt):
        return fn(*args)


class FigureWorker:
    """One forked figure process for a command (module doc); a context manager.

    Create it where the command starts, call :meth:`draw` once with every job, and leave the
    ``with`` block (or call :meth:`close`): a worker that was never given jobs is stopped.
    """

    def __init__(self) -> None:
        self.pid: int | None = None
        self._jobs: list[_Job] = []
        self._paths: list[str] = []
        if not _parallel_ok():
            return
        self._jobs_r, self._jobs_w = os.pipe()
        self._tok_r, self._tok_w = os.pipe()
        self._res_r, self._res_w = os.pipe()
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:
            self._child()  # never returns
        self.pid = pid
        for fd in (self._jobs_r, self._res_w):
            os.close(fd)

    # ---------------------------------------------------------------- the child
    def _child(self) -> None:
        code = 0
        names: dict[int, list[str]] = {}
        try:
            os.close(self._jobs_w)
            os.close(self._tok_w)
            os.close(self._res_r)
            import matplotlib.figure  # noqa: F401 - the 0.5 s this process is for
            from matplotlib.backends import backend_agg  # noqa: F401

            batches = os.fdopen(self._jobs_r, "rb")
            jobs: list[tuple[str, _Job]] = []  # (figure format, job)
            while (i := _take(self._tok_r)) is not None:
                while i >= len(jobs):  # a job of a batch not read yet: its file comes first
                    path = batches.readline().decode().strip()
                    with open(path, "rb") as f:
                        fmt, batch = pickle.load(f)
                    os.unlink(path)
                    jobs.extend((fmt, job) for job in batch)
                names[i] = _run(jobs[i])
            msg: dict[str, Any] = {"names": {str(k): v for k, v in names.items()}}
        except BaseException as exc:  # noqa: BLE001 - every failure goes to the caller
            msg = {"error": f"{type(exc).__name__}: {exc}",
                   "trace": traceback.format_exc(limit=4)}
            code = 1
        try:
            _write_all(self._res_w, json.dumps(msg).encode())
        finally:
            os._exit(code)

    # ---------------------------------------------------------------- the caller
    def submit(self, jobs: Sequence[_Job]) -> None:
        """Hand the child ``jobs`` now: it starts on them while the caller computes on.

        :meth:`finish` draws what is left in both processes and returns every name.
        """
        jobs = list(jobs)
        first = len(self._jobs)
        fmt = current_format()
        self._jobs.extend((fmt, job) for job in jobs)
        if self.pid is None:
            return
        if len(self._jobs) > MAX_JOBS:
            raise ValueError(f"jobs={len(self._jobs)} is invalid: allowed at most {MAX_JOBS}")
        # a file, not the pipe: the caller must not wait for the child to read megabytes
        fd, path = tempfile.mkstemp(prefix="piezoavc-figures-", suffix=".pickle")
        self._paths.append(path)
        with os.fdopen(fd, "wb") as f:
            pickle.dump((fmt, jobs), f, protocol=pickle.HIGHEST_PROTOCOL)
        _write_all(self._jobs_w, path.encode() + b"\n")
        _write_all(self._tok_w, bytes(range(first, len(self._jobs))))

    def finish(self) -> list[str]:
        """Draw the submitted jobs not taken yet, here and in the child.

        Returns every name, in submission order.
        """
        jobs, self._jobs = self._jobs, []
        if self.pid is None:
            return [name for i in range(len(jobs)) for name in _run(jobs[i])]
        mine: dict[int, list[str]] = {}
        try:
            os.close(self._tok_w)  # no more jobs: both readers see the end of the queue
            self._tok_w = -1
            while (i := _take(self._tok_r)) is not None:
                mine[i] = _run(jobs[i])
        finally:
            theirs = self._finish()
        return [name for i in range(len(jobs))
                for name in (mine[i] if i in mine else theirs[i])]

    def draw(self, jobs: Sequence[_Job]) -> list[str]:
        """:meth:`submit` then :meth:`finish`: every job, here and in the child."""
        self.submit(jobs)
        return self.finish()

    def _finish(self) -> dict[int, list[str]]:
        """Wait for the child; its names by job number (raises its error)."""
        for fd in (self._jobs_w, self._tok_w):
            if fd >= 0:
                os.close(fd)
        self._jobs_w = self._tok_w = -1
        text = _read_all(self._res_r)
        os.close(self._res_r)
        os.close(self._tok_r)
        _, status = os.waitpid(self.pid, 0)
        self.pid = None
        for path in self._paths:  # the child's to delete; not if it failed first
            with contextlib.suppress(FileNotFoundError):
                os.unlink(path)
        self._paths = []
        try:
            msg = json.loads(text)
        except ValueError:
            msg = {"error": f"the figure process ended without a report (status {status})"}
        if "error" in msg:
            raise OSError(f"figures: {msg['error']}")
        return {int(k): v for k, v in msg["names"].items()}

    def close(self) -> None:
        """Stop a child that got no jobs (the command ended early); idempotent."""
        if self.pid is not None:
            try:
                self._finish()  # an empty job message: the child reports no names and ends
            except OSError:
                pass

    def __enter__(self) -> FigureWorker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
