"""A real ``dask scheduler`` + ``dask worker`` on localhost; kill the sweep, resume it."""

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

import piezoavc

SPEC = """
[sweep]
name = "killme"
seed = 5
[run]
controller = "A2"
seconds = 10.0
compiled = false
[grid]
run.mu = [0.01, 0.03, 0.05, 0.07]
run.x0 = [0.8e-6, 1.2e-6]
"""
N_RUNS = 8


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env() -> dict:
    env = dict(os.environ)
    src = str(Path(piezoavc.__file__).resolve().parents[1])
    env["PYTHONPATH"] = src + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


def _wait_for(cond, timeout: float, what: str) -> None:
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(0.02)


@pytest.mark.slow
def test_scheduler_sweep_killed_and_resumed_computes_only_missing(tmp_path):
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = _env()
    logs = tmp_path / "logs"
    logs.mkdir()
    procs = []
    try:
        sched = subprocess.Popen(
            [sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1",
             "--port", str(port), "--no-dashboard"], env=env, cwd=tmp_path,
            stdout=open(logs / "scheduler.out", "w"), stderr=subprocess.STDOUT)
        procs.append(sched)
        worker = subprocess.Popen(
            [sys.executable, "-m", "dask", "worker", addr, "--nworkers", "1",
             "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1"], env=env,
            cwd=tmp_path, stdout=open(logs / "worker.out", "w"), stderr=subprocess.STDOUT)
        procs.append(worker)
        _wait_for(lambda: "Registered to" in (logs / "worker.out").read_text(), 60,
                  "the worker to register with the scheduler")

        spec = tmp_path / "SWEEP.toml"
        spec.write_text(SPEC)
        out = tmp_path / "run"
        cmd = [sys.executable, "-m", "piezoavc", "sweep", str(spec), "--out", str(out),
               "--scheduler", addr, "--no-progress"]
        first = subprocess.Popen(cmd, env=env, cwd=tmp_path, stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True)
        procs.append(first)
        runs = out / "runs"
        _wait_for(lambda: runs.is_dir() and len(list(runs.glob("0*.json"))) >= 3, 120,
                  "three finished runs")
        first.kill()  # hard kill mid-way
        first.wait(timeout=10)
        done = {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in runs.glob("0*.json")}
        assert 3 <= len(done) < N_RUNS, f"{len(done)} runs done before the kill"
        assert not (out / "results.parquet").exists()

        second = subprocess.run(cmd, env=env, cwd=tmp_path, capture_output=True, text=True,
                                timeout=240)
        assert second.returncode == 0, second.stderr[-2000:]
        assert f"{len(done)} already done, {N_RUNS - len(done)} computed now" in second.stdout
        sessions = [json.loads(x) for x in (out / "sessions.jsonl").read_text().splitlines()]
        missing = sorted(set(range(N_RUNS)) - {int(n[:5]) for n in done})
        assert sessions[-1]["todo"] == missing
        for name, (data, mtime) in done.items():  # finished runs were not recomputed
            assert (runs / name).read_bytes() == data
            assert (runs / name).stat().st_mtime_ns == mtime
        table = pd.read_parquet(out / "results.parquet")
        assert list(table["index"]) == list(range(N_RUNS))
        assert set(table["status"]) == {"ok"}
    finally:
        for p in reversed(procs):
            _stop(p)
