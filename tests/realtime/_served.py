"""A ``piezoavc rig serve`` process for the JACK tests, and its signal-driven switches.

One home for what the served rig's, the served platform's and the multichannel CLI's tests
each did: start the command with this checkout's sources first on the path, wait for its
status file (a cold numba cache compiles the served model first), stop it at the end; and
flip a status key with its signal until the status file says so.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[2] / "src"


@contextlib.contextmanager
def serve(args: list[str], status: Path, *, what: str) -> Iterator[subprocess.Popen]:
    """``python -m piezoavc rig serve ARGS --status STATUS`` until the block ends."""
    env = dict(os.environ, PYTHONPATH=f"{SRC}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    proc = subprocess.Popen([sys.executable, "-m", "piezoavc", "rig", "serve", *args,
                             "--status", str(status)], env=env, stderr=subprocess.PIPE,
                            text=True)
    t_end = time.monotonic() + 600  # a cold numba cache compiles the served model first
    while not status.exists():
        if proc.poll() is not None or time.monotonic() > t_end:
            proc.kill()
            pytest.fail(f"{what} did not come up: {proc.stderr.read()}")
        time.sleep(0.2)
    try:
        yield proc
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()


def switch(proc: subprocess.Popen, status: Path, key: str, on: bool, sig: int, *,
           what: str, settle_s: float = 0.0) -> None:
    """Send ``sig`` (which toggles ``key``) unless the status says ``on`` already; wait until
    it does (the status file is rewritten every second), then ``settle_s`` more."""
    if json.loads(status.read_text())[key] != on:
        proc.send_signal(sig)
    t_end = time.monotonic() + 10
    while json.loads(status.read_text())[key] != on:
        assert time.monotonic() < t_end, f"{what} did not switch its {key}"
        time.sleep(0.1)
    time.sleep(settle_s)
