"""Tests of the CLI: commands, the single error boundary (exit 2, one line), python -m."""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from typer.testing import CliRunner

import piezoavc
from piezoavc import __version__
from piezoavc.cli import app
from piezoavc.config import load_config

# The directory holding the piezoavc this test process imported (src/ or site-packages), so
# subprocesses run the same code.
SRC = Path(piezoavc.__file__).resolve().parents[1]


@pytest.fixture()
def runner() -> CliRunner:
    return CliRunner()


def _write(tmp_path: Path, text: str, name: str = "user.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_version(runner: CliRunner) -> None:
    res = runner.invoke(app, ["--version"])
    assert res.exit_code == 0
    assert res.stdout.strip() == f"piezoavc {__version__}"


def test_config_show_is_the_effective_config_as_toml(runner: CliRunner, tmp_path: Path) -> None:
    res = runner.invoke(app, ["config", "show"])
    assert res.exit_code == 0, res.output
    out = _write(tmp_path, res.stdout, "shown.toml")
    assert load_config(out) == load_config()  # the printed TOML carries values and sources
    assert "# [DECODED] F/m" in res.stdout  # chi's tag and unit as a comment
    assert "[sources]" in res.stdout


def test_config_show_no_sources(runner: CliRunner) -> None:
    res = runner.invoke(app, ["config", "show", "--no-sources"])
    assert res.exit_code == 0
    assert "[PAPER]" not in res.stdout and "[sources]" not in res.stdout
    data = tomllib.loads(res.stdout)
    assert data["preisach"]["n"] == 51


def test_config_show_with_user_file(runner: CliRunner, tmp_path: Path) -> None:
    p = _write(tmp_path, "[preisach]\nn = 101\n")
    res = runner.invoke(app, ["config", "show", "--file", str(p), "--preset", "paper"])
    assert res.exit_code == 0
    data = tomllib.loads(res.stdout)
    assert data["preisach"]["n"] == 101
    assert data["sources"]["preisach.n"]["tag"] == "USER"


def test_config_validate(runner: CliRunner, tmp_path: Path) -> None:
    good = _write(tmp_path, "[stack]\nfield_sign = 1\n", "good.toml")
    res = runner.invoke(app, ["config", "validate", str(good)])
    assert res.exit_code == 0 and res.stdout.startswith("ok:")


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("[preisach]\nn = 1\n", "preisach.n"),
        ("[preisach]\nc = 1.5\n", "preisach.c"),
        ("[stack]\nlayer_thickness = 0\n", "stack.layer_thickness"),
        ("[preisach]\nextra = 1\n", "preisach.extra"),
        ("[preisach]\nn = = 1\n", "line 2"),
    ],
)
@pytest.mark.parametrize("command", [["config", "show"], ["config", "validate"]])
def test_error_boundary_one_line_exit_2(
    runner: CliRunner, tmp_path: Path, text: str, field: str, command: list[str]
) -> None:
    p = _write(tmp_path, text, "bad.toml")
    args = [*command, "--file", str(p)] if command[-1] == "show" else [*command, str(p)]
    res = runner.invoke(app, args)
    assert res.exit_code == 2
    assert res.stdout == ""
    lines = res.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ")
    assert field in lines[0]
    assert not isinstance(res.exception, ValueError)  # handled, not propagated


def test_missing_file_and_unknown_preset(runner: CliRunner, tmp_path: Path) -> None:
    res = runner.invoke(app, ["config", "show", "--file", str(tmp_path / "nope.toml")])
    assert res.exit_code == 2 and "not found" in res.stderr
    res = runner.invoke(app, ["config", "show", "--preset", "nope"])
    assert res.exit_code == 2 and "'paper'" in res.stderr


def test_debug_env_lets_the_exception_through(runner: CliRunner, tmp_path: Path) -> None:
    p = _write(tmp_path, "[preisach]\nn = 1\n", "bad.toml")
    res = runner.invoke(app, ["config", "validate", str(p)], env={"PIEZOAVC_DEBUG": "1"})
    assert isinstance(res.exception, ValueError)


def test_actuator_command_is_registered(runner: CliRunner) -> None:
    res = runner.invoke(app, ["actuator", "--help"])
    assert res.exit_code == 0
    for option in ("--out", "--preset", "--amplitude", "--frequency"):
        assert option in res.stdout


def _env() -> dict[str, str]:
    path = os.pathsep.join(p for p in (str(SRC), os.environ.get("PYTHONPATH", "")) if p)
    return {**os.environ, "PYTHONPATH": path}


def _run_module(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = _env()
    env.pop("PIEZOAVC_DEBUG", None)
    return subprocess.run(
        [sys.executable, "-m", "piezoavc", *args],
        capture_output=True, text=True, cwd=cwd, env=env, timeout=120,
    )


def test_python_m_bad_file_exit_2_one_line_no_traceback(tmp_path: Path) -> None:
    _write(tmp_path, "[preisach]\nn = 1\n", "bad.toml")
    res = _run_module("config", "show", "--file", "bad.toml", cwd=tmp_path)
    assert res.returncode == 2
    assert res.stdout == ""
    assert "Traceback" not in res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1
    assert lines[0] == "error: bad.toml: preisach.n=1 is invalid: allowed an integer >= 2"


def test_python_m_version(tmp_path: Path) -> None:
    res = _run_module("--version", cwd=tmp_path)
    assert res.returncode == 0 and res.stdout.startswith("piezoavc ")


def test_import_cli_is_light() -> None:
    code = "import sys, piezoavc.cli; print('matplotlib' in sys.modules, 'numba' in sys.modules)"
    env = _env()
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env=env)
    assert out.stdout.split() == ["False", "False"]


def test_the_fast_exit_keeps_output_and_codes():
    """cli._leave ends the process with os._exit: piped output complete, codes kept (the
    same as Python's normal exit, PIEZOAVC_FAST_EXIT=0)."""
    import os
    import subprocess
    import sys

    def run(*args, fast):
        env = dict(os.environ, PIEZOAVC_FAST_EXIT="1" if fast else "0")
        return subprocess.run([sys.executable, "-m", "piezoavc", *args], env=env,
                              capture_output=True, text=True, timeout=120)

    for args in (("config", "show"), ("simulate", "--controller", "Q"),
                 ("simulate", "--controller", "Q", "--out", "/nonexistent/x")):
        fast, slow = run(*args, fast=True), run(*args, fast=False)
        assert fast.returncode == slow.returncode
        assert fast.stdout == slow.stdout
        assert fast.stderr == slow.stderr
    assert run("config", "show", fast=True).stdout.rstrip().endswith("}")
