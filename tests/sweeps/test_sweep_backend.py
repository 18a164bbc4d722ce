"""The automatic backend: serial for small sweeps unless a backend or workers are asked for."""

import json

import pytest

from piezoavc.errors import ParameterError
from piezoavc.sweeps import runner
from piezoavc.sweeps.cli_support import sweep_command
from piezoavc.sweeps.runner import AUTO_SERIAL_BELOW, _choose_backend, run_sweep

SMALL = """
[sweep]
name = "small"
seed = 11
[run]
seconds = 0.4
f0 = 95.0
[grid]
run.controller = ["A1", "A2"]
"""


@pytest.mark.parametrize(("backend", "n_todo", "workers", "scheduler", "want"), [
    ("auto", AUTO_SERIAL_BELOW - 1, None, None, "serial"),
    ("auto", AUTO_SERIAL_BELOW, None, None, "dask"),
    ("auto", 1, 2, None, "dask"),  # --workers asks for the cluster, however small
    ("auto", 1, None, "tcp://127.0.0.1:8786", "dask"),
    ("dask", 1, None, None, "dask"),
    ("serial", 10 * AUTO_SERIAL_BELOW, None, None, "serial"),
])
def test_choice_follows_the_request_then_the_size(backend, n_todo, workers, scheduler, want):
    got, why = _choose_backend(backend, n_todo, workers, scheduler)
    assert got == want
    assert why.startswith("auto") == (backend == "auto" and workers is None
                                       and scheduler is None)


def test_one_cpu_is_serial_whatever_the_size(monkeypatch):
    monkeypatch.setattr(runner.os, "cpu_count", lambda: 1)
    assert _choose_backend("auto", 100 * AUTO_SERIAL_BELOW, None, None) == \
        ("serial", "auto: one CPU")


def test_small_sweep_runs_serially_and_says_so(write_spec, tmp_path):
    spec = write_spec(SMALL)
    res = run_sweep(spec, tmp_path / "auto", progress=False, figures=False)
    assert (res.backend, res.n_computed) == ("serial", 2)
    assert "2 runs to do, fewer than" in res.backend_reason
    session = json.loads((tmp_path / "auto" / "sessions.jsonl").read_text().splitlines()[-1])
    assert (session["backend"], session["backend_reason"]) == ("serial", res.backend_reason)
    asked = run_sweep(spec, tmp_path / "serial", backend="serial", progress=False,
                      figures=False)
    assert asked.backend_reason == "asked for (serial)"
    cols = [c for c in res.table.columns if c != "wall_s"]
    assert res.table[cols].equals(asked.table[cols])


def test_command_summary_names_the_backend(write_spec, tmp_path):
    spec = write_spec(SMALL)
    text, failed = sweep_command(spec, tmp_path / "run", progress=False)
    assert failed == []
    assert "backend serial: auto: 2 runs to do" in text


def test_unknown_backend_is_refused(write_spec, tmp_path):
    with pytest.raises(ParameterError, match="backend='threads' is invalid: allowed 'auto'"):
        run_sweep(write_spec(SMALL), tmp_path / "x", backend="threads", progress=False)
