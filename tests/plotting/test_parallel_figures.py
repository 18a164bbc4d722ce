"""Figure jobs on two cores (piezoavc.plotting.parallel.FigureWorker): the same files, the
names in job order, the figure format carried over, a failure in the forked child raised in
the caller with its message, a worker given no jobs ends cleanly, and no fork beside foreign
threads.

The forking path runs in a fresh interpreter (``_PROBE``): a pytest-xdist worker has threads
of its own, beside which the worker draws serially by design (the last test)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from piezoavc.plotting.parallel import FigureWorker
from piezoavc.plotting.style import new_figure, save

_PROBE = r"""
import json, os, sys
from pathlib import Path
import numpy as np
from piezoavc.plotting.parallel import FigureWorker
from piezoavc.plotting.style import figure_format, new_figure, save

def job(folder, name, n):
    fig, ax = new_figure()
    ax.plot(np.arange(n), np.arange(n) ** 2)
    ax.set_title(f"{n} points")
    return [save(fig, Path(folder) / f"{name}.png")]

def failing(message):
    raise ValueError(message)

base = Path(sys.argv[1])
out = {}
for sub in ("p", "s", "f", "e"):
    (base / sub).mkdir()
with FigureWorker() as w:
    out["forked"] = w.pid is not None
    w.submit([(job, (base / "p", f"g{i}", 3 + i)) for i in range(3)])
    w.submit([(job, (base / "p", f"g{i}", 3 + i)) for i in range(3, 7)])
    out["names"] = w.finish()
    out["reaped"] = w.pid is None
os.environ["PIEZOAVC_FIGURE_WORKERS"] = "1"
with FigureWorker() as w:
    out["serial_pid"] = w.pid
    w.draw([(job, (base / "s", f"g{i}", 3 + i)) for i in range(7)])
del os.environ["PIEZOAVC_FIGURE_WORKERS"]
out["same_bytes"] = all((base / "p" / f"g{i}.png").read_bytes()
                        == (base / "s" / f"g{i}.png").read_bytes() for i in range(7))
with figure_format("svg"), FigureWorker() as w:
    out["svg"] = w.draw([(job, (base / "f", f"f{i}", 4)) for i in range(4)])
try:
    with FigureWorker() as w:
        w.draw([(failing, ("no such harmonic: 7",))] * 6)
    out["error"] = None
except (OSError, ValueError) as exc:
    out["error"] = str(exc)
with FigureWorker() as w:
    pid = w.pid
try:
    os.waitpid(pid, 0)
    out["idle_reaped"] = False
except ChildProcessError:
    out["idle_reaped"] = True
print(json.dumps(out))
"""


def _two_cores():
    return hasattr(os, "fork") and len(os.sched_getaffinity(0)) >= 2


@pytest.fixture(scope="module")
def probe(tmp_path_factory):
    if not _two_cores():
        pytest.skip("no second core or no fork: the jobs run serially by design")
    d = tmp_path_factory.mktemp("figures")
    r = subprocess.run([sys.executable, "-c", _PROBE, str(d)], capture_output=True, text=True,
                       timeout=300, env={k: v for k, v in os.environ.items()
                                         if k != "PIEZOAVC_FIGURE_WORKERS"})
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1]), d


def test_forked_jobs_write_their_files_and_names_in_order(probe):
    got, d = probe
    assert got["forked"] and got["reaped"]
    assert got["names"] == [f"g{i}.png" for i in range(7)]
    assert all((d / "p" / n).stat().st_size > 1000 for n in got["names"])


def test_parallel_and_serial_files_are_identical(probe):
    got, _ = probe
    assert got["serial_pid"] is None and got["same_bytes"]


def test_the_figure_format_reaches_the_child(probe):
    got, d = probe
    assert got["svg"] == [f"f{i}.svg" for i in range(4)]
    assert all((d / "f" / n).read_text().lstrip().startswith("<?xml") for n in got["svg"])


def test_a_failure_in_the_child_is_raised_in_the_caller(probe):
    got, _ = probe
    assert got["error"] is not None and "no such harmonic: 7" in got["error"]


def test_a_worker_without_jobs_ends_cleanly(probe):
    got, _ = probe
    assert got["idle_reaped"]


def _job(folder, name, n):
    fig, ax = new_figure()
    ax.plot(np.arange(n), np.arange(n) ** 2)
    return [save(fig, folder / f"{name}.png")]


def test_no_fork_beside_other_threads(tmp_path):
    """A process with other threads (a notebook kernel) draws serially: no child."""
    import threading

    stop = threading.Event()
    t = threading.Thread(target=stop.wait)
    t.start()
    try:
        with FigureWorker() as w:
            assert w.pid is None
            assert w.draw([(_job, (tmp_path, "t", 3))]) == ["t.png"]
    finally:
        stop.set()
        t.join()
