"""Figure groups on two cores (piezoavc.plotting.parallel): same files, names in order, and
a failure in the forked child raised in the caller with its message."""

from __future__ import annotations

import os

import numpy as np
import pytest

from piezoavc.plotting.parallel import draw_groups
from piezoavc.plotting.style import new_figure, save


def _group(folder, name, n=3):
    def draw():
        fig, ax = new_figure()
        ax.plot(np.arange(n), np.arange(n) ** 2)
        return [save(fig, folder / f"{name}.png")]
    return draw


def _failing():
    raise ValueError("no such harmonic: 7")


@pytest.mark.parametrize("workers", ["2", "1"])
def test_groups_write_their_files_and_names_in_order(tmp_path, monkeypatch, workers):
    monkeypatch.setenv("PIEZOAVC_FIGURE_WORKERS", workers)
    names = draw_groups([_group(tmp_path, f"g{i}", 3 + i) for i in range(3)])
    assert names == ["g0.png", "g1.png", "g2.png"]
    assert all((tmp_path / n).stat().st_size > 1000 for n in names)


def test_parallel_and_serial_files_are_identical(tmp_path, monkeypatch):
    (tmp_path / "p").mkdir()
    (tmp_path / "s").mkdir()
    draw_groups([_group(tmp_path / "p", "a"), _group(tmp_path / "p", "b", 7)])
    monkeypatch.setenv("PIEZOAVC_FIGURE_WORKERS", "1")
    draw_groups([_group(tmp_path / "s", "a"), _group(tmp_path / "s", "b", 7)])
    for n in ("a.png", "b.png"):
        assert (tmp_path / "p" / n).read_bytes() == (tmp_path / "s" / n).read_bytes()


def test_a_failure_in_the_child_is_raised_here(tmp_path):
    if not hasattr(os, "fork") or len(os.sched_getaffinity(0)) < 2:
        pytest.skip("no second core or no fork: the groups run serially")
    with pytest.raises(OSError, match="ValueError: no such harmonic: 7"):
        draw_groups([_group(tmp_path, "ok"), _failing])  # the second group is the child's
    assert (tmp_path / "ok.png").exists()  # the caller's own group still ran


def test_a_failure_in_the_caller_is_raised_after_the_child_ended(tmp_path):
    with pytest.raises(ValueError, match="harmonic"):
        draw_groups([_failing, _group(tmp_path, "child")])
