"""The H loop compiled in the background on a cold numba cache (issue 24; docs/measured.md).

On an empty cache the first ``piezoavc reproduce table1`` spends about a third of its compile
time on :func:`piezoavc.control._kernels.h_loop` (with ``h_step`` and its helpers), which it
needs only after the plant, the path identification and the FIR loops have compiled.
:func:`start` compiles that loop in a child interpreter meanwhile, on the machine's other
core, into numba's on-disk cache; :func:`wait`, called before the first compiled H loop of
the process, lets the child finish, so that numba loads the loop from the cache instead of
compiling it a second time.  The child compiles the exact signature the loop is called with:
it runs a few samples of the same closed loop (:class:`~piezoavc.simulation.runner.ClosedLoop`
over :meth:`~piezoavc.actuator.plant.Plant.paper`'s stack law with a 5-node Preisach model in
negative saturation, so that building it runs no Preisach kernel; the kernels' types do not
depend on the grid or the state).

Nothing is started when the loop is cached already, on one CPU, or with
``PIEZOAVC_WARM=0``; a child that fails is ignored (the main process compiles as before), and
one still running when the process exits is stopped.  The results do not depend on it: the
cache holds the same machine code either way.
"""

from __future__ import annotations

import atexit
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from piezoavc.control import _kernels as CK

__all__ = ["cached", "h_loop_cached", "start", "wait"]

_child: subprocess.Popen | None = None
_go: Path | None = None  # the file wait() creates: the child stops waiting for the plant step
WAIT_S = 300.0
"""Longest wait for the child, s (then the main process compiles the loop itself)."""


def cached(dispatcher, *, unreadable: bool) -> bool:
    """True if numba's cache holds ``dispatcher`` compiled for its current source (any
    signature); ``unreadable`` when that cannot be read (numba's cache internals changed)."""
    try:
        return bool(dispatcher._cache._cache_file._load_index())
    except Exception:  # do not second-guess numba
        return unreadable


def h_loop_cached() -> bool:
    """True if numba's cache holds a compiled :func:`~piezoavc.control._kernels.h_loop`.

    True as well when that cannot be read (then no child is started).
    """
    return cached(CK.h_loop, unreadable=True)


def _cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def start() -> bool:
    """Compile the H loop in a background child if the cache lacks it; True if started."""
    global _child, _go
    if _child is not None or os.environ.get("PIEZOAVC_WARM", "1") == "0":
        return False
    if _cpus() < 2 or h_loop_cached():
        return False
    _go = Path(tempfile.mkdtemp(prefix="piezoavc-warm-")) / "go"
    env = dict(os.environ, PIEZOAVC_WARM="0", PIEZOAVC_WARM_GO=str(_go),
               OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    _child = subprocess.Popen([sys.executable, "-m", "piezoavc._warm_child"], env=env,
                              stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    atexit.register(_stop)
    return True


def wait() -> None:
    """Before the first compiled H loop: let a running child finish (no-op without one).

    The child, if it is still waiting for this process's plant step, compiles it itself
    now: this process compiles nothing until the child is done.
    """
    global _child
    child, _child = _child, None
    if child is None:
        return
    if _go is not None:
        _go.touch()
    try:
        child.wait(timeout=WAIT_S)
    except subprocess.TimeoutExpired:
        child.kill()
        child.wait()
    _clean()


def _clean() -> None:
    global _go
    if _go is not None:
        shutil.rmtree(_go.parent, ignore_errors=True)
        _go = None


def _stop() -> None:
    global _child
    child, _child = _child, None
    if child is not None and child.poll() is None:
        child.kill()
        child.wait()
    _clean()
