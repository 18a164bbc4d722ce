"""Independent groups of figures drawn on two cores (issue 24: the figures of a command).

A command's figures are most of its warm wall time (``reproduce table1``: 2.9 s of 4.9 s,
docs/measured.md), and drawing is single-threaded Python.  :func:`draw_groups` runs groups of
figure-writing callables, each returning the file names it wrote, with the second half of
the groups in one forked child process and the first half in the caller, so that both cores
draw.  The child inherits the data and matplotlib already imported (``os.fork``: nothing is
pickled); it sends back its names, or the one-line error of its first failure, which the
caller then raises as its own (an exception names the file: a full disk is an error, never a
missing figure).  The files are the same as drawn in order: each group writes its own files.

Serial instead: on one CPU, without ``os.fork`` (not POSIX), for fewer than two groups, or
with ``PIEZOAVC_FIGURE_WORKERS=1``.
"""

from __future__ import annotations

import json
import os
import sys
import traceback
from collections.abc import Callable, Sequence

__all__ = ["draw_groups"]

Group = Callable[[], list[str]]


def _parallel_ok(n_groups: int) -> bool:
    if n_groups < 2 or not hasattr(os, "fork") or os.environ.get(
            "PIEZOAVC_FIGURE_WORKERS", "2") == "1":
        return False
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:
        cpus = os.cpu_count() or 1
    return cpus >= 2


def draw_groups(groups: Sequence[Group]) -> list[str]:
    """Run the figure groups (each returns the names it wrote); the names in group order."""
    groups = list(groups)
    if not _parallel_ok(len(groups)):
        return [name for g in groups for name in g()]
    half = (len(groups) + 1) // 2
    mine, theirs = groups[:half], groups[half:]
    r, w = os.pipe()
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid == 0:  # the child: draw its groups, report, leave without any exit handler
        os.close(r)
        code = 0
        try:
            msg = {"names": [name for g in theirs for name in g()]}
        except BaseException as exc:  # noqa: BLE001 - every failure goes to the parent
            msg = {"error": f"{type(exc).__name__}: {exc}",
                   "trace": traceback.format_exc(limit=4)}
            code = 1
        try:
            with os.fdopen(w, "w") as f:
                json.dump(msg, f)
        finally:
            os._exit(code)
    os.close(w)
    try:
        names = [name for g in mine for name in g()]
    finally:
        with os.fdopen(r) as f:
            text = f.read()
        _, status = os.waitpid(pid, 0)
    try:
        msg = json.loads(text)
    except ValueError:
        msg = {"error": f"the figure process ended without a report (status {status})"}
    if "error" in msg:
        raise OSError(f"figures: {msg['error']}")
    return names + list(msg["names"])
