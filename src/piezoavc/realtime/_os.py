"""Operating-system measures for a paced real-time loop (Linux; best effort, private).

A loop that must meet 4 ms deadlines from Python is at the mercy of page faults and of other
threads.  Two standard measures help and need privileges (root or ``CAP_IPC_LOCK`` /
``CAP_SYS_NICE``); without them the loop runs as before and the run log says so:

* ``mlockall(MCL_CURRENT | MCL_FUTURE)``: every page of the process is resident and future
  allocations are faulted in at once, so no page fault stalls the loop;
* ``SCHED_FIFO``: the loop thread preempts ordinary processes.  The loop sleeps between
  blocks, so it cannot starve the machine (and Linux's RT throttling caps it at 95 %).

A third needs no privilege: the interpreter's GIL switch interval is lowered from 5 ms to
0.1 ms during the run (:func:`sys.setswitchinterval`), so the log-writer thread can never keep
the loop waiting for the GIL for longer than that.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

_MCL_CURRENT, _MCL_FUTURE = 1, 2


def _libc():
    name = ctypes.util.find_library("c")
    return ctypes.CDLL(name, use_errno=True) if name else None


def lock_memory() -> bool:
    """``mlockall(MCL_CURRENT | MCL_FUTURE)``; True on success."""
    if not sys.platform.startswith("linux"):
        return False
    libc = _libc()
    return bool(libc is not None and libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) == 0)


def unlock_memory() -> None:
    """``munlockall()`` (best effort)."""
    libc = _libc() if sys.platform.startswith("linux") else None
    if libc is not None:
        libc.munlockall()


def set_fifo(priority: int) -> tuple[int, int] | None:
    """Switch the calling thread to ``SCHED_FIFO`` at ``priority``.

    Returns the old ``(policy, priority)`` for :func:`restore_scheduler`, or None if not
    permitted or not available.
    """
    if not hasattr(os, "sched_setscheduler"):
        return None
    try:
        old = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
    except (OSError, ValueError):
        return None
    return old


def restore_scheduler(old: tuple[int, int] | None) -> None:
    """Undo :func:`set_fifo` (best effort)."""
    if old is not None:
        try:
            os.sched_setscheduler(0, old[0], os.sched_param(old[1]))
        except OSError:
            pass
