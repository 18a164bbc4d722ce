"""Figure jobs on two cores (piezoavc.plotting.parallel.FigureWorker): the same files, the
names in job order, the figure format carried over, and a failure in the forked child raised
in the caller with its message; a worker given no jobs ends cleanly."""

from __future__ import annotations

import os

import numpy as np
import pytest

from piezoavc.plotting.parallel import FigureWorker
from piezoavc.plotting.style import figure_format, new_figure, save


def _job(folder, name, n):
    fig, ax = new_figure()
    ax.plot(np.arange(n), np.arange(n) ** 2)
    ax.set_title(f"{n} points, pid-independent")
    return [save(fig, folder / f"{name}.png")]


def _failing(message):
    raise ValueError(message)


def _two_cores():
    return hasattr(os, "fork") and len(os.sched_getaffinity(0)) >= 2


@pytest.mark.parametrize("workers", ["2", "1"])
def test_jobs_write_their_files_and_names_in_order(tmp_path, monkeypatch, workers):
    monkeypatch.setenv("PIEZOAVC_FIGURE_WORKERS", workers)
    with FigureWorker() as w:
        assert (w.pid is not None) == (workers == "2" and _two_cores())
        names = w.draw([(_job, (tmp_path, f"g{i}", 3 + i)) for i in range(7)])
    assert names == [f"g{i}.png" for i in range(7)]
    assert all((tmp_path / n).stat().st_size > 1000 for n in names)


def test_parallel_and_serial_files_are_identical(tmp_path, monkeypatch):
    for sub in ("p", "s"):
        (tmp_path / sub).mkdir()
    with FigureWorker() as w:
        w.draw([(_job, (tmp_path / "p", k, 3 + i)) for i, k in enumerate("abcd")])
    monkeypatch.setenv("PIEZOAVC_FIGURE_WORKERS", "1")
    with FigureWorker() as w:
        w.draw([(_job, (tmp_path / "s", k, 3 + i)) for i, k in enumerate("abcd")])
    for k in "abcd":
        assert (tmp_path / "p" / f"{k}.png").read_bytes() == (tmp_path / "s" / f"{k}.png"
                                                              ).read_bytes()


def test_the_figure_format_reaches_the_child(tmp_path):
    with figure_format("svg"), FigureWorker() as w:
        names = w.draw([(_job, (tmp_path, f"f{i}", 4)) for i in range(4)])
    assert names == [f"f{i}.svg" for i in range(4)]
    assert all((tmp_path / n).read_text().lstrip().startswith("<?xml") for n in names)


def test_a_failure_in_the_child_is_raised_here(tmp_path):
    if not _two_cores():
        pytest.skip("no second core or no fork: the jobs run serially")
    jobs = [(_failing, ("no such harmonic: 7",))] * 6
    with pytest.raises((OSError, ValueError), match="no such harmonic: 7"), FigureWorker() as w:
        w.draw(jobs)
    assert not list(tmp_path.iterdir())
    assert w.pid is None  # the child was waited for


def test_a_worker_without_jobs_ends_cleanly():
    with FigureWorker() as w:
        pid = w.pid
    assert w.pid is None
    if pid is not None:
        with pytest.raises(ChildProcessError):
            os.waitpid(pid, 0)  # already reaped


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
