"""Help text of every command, logging with -v/-q, shell completion."""

from __future__ import annotations

import logging
import re

import pytest
import typer.main
from typer.testing import CliRunner

from piezoavc.cli import app


def _commands(cmd, path: tuple[str, ...] = ()):
    # typer may vendor its own click, so groups are recognised by their commands, not by type
    yield path, cmd
    if hasattr(cmd, "commands"):
        for name, sub in cmd.commands.items():
            yield from _commands(sub, (*path, name))


ROOT = typer.main.get_command(app)
ALL = list(_commands(ROOT))


def test_the_walk_finds_every_command():
    names = {" ".join(p) for p, _ in ALL}
    assert {"", "run", "report", "sweep", "reproduce experiment", "reproduce table1",
            "identify stack", "config show", "rig", "measure synth"} <= names
    assert len(names) >= 16


def _norm(text: str) -> str:
    return " ".join(text.split())


@pytest.mark.parametrize("path, cmd", ALL, ids=[" ".join(p) or "piezoavc" for p, _ in ALL])
def test_help_text_reads_cleanly(path, cmd):
    res = CliRunner().invoke(app, [*path, "--help"], terminal_width=100)
    assert res.exit_code == 0, res.output
    out = res.output
    assert "<bool>" not in out
    assert out.startswith(f"Usage: piezoavc {' '.join(path)}".rstrip())
    flat = _norm(out)
    for param in cmd.params:
        if getattr(param, "hidden", False) or not getattr(param, "help", None):
            continue
        # every help string appears whole, brackets and all (no markup eaten)
        assert _norm(param.help) in flat, (param.name, param.help)
        assert param.opts[0] in out
    if cmd.help:
        first = _norm(cmd.help.split("\n\n")[0])
        assert first[:60] in flat


def test_bracketed_help_survives():
    out = CliRunner().invoke(app, ["run", "--help"], terminal_width=100).output
    assert "a [rig] table overriding" in _norm(out)


def test_root_lists_verbosity_format_and_completion():
    out = CliRunner().invoke(app, ["--help"], terminal_width=100).output
    for opt in ("-v, --verbose", "-q, --quiet", "--figure-format <png|svg|pdf>",
                "--install-completion", "--show-completion"):
        assert opt in out, opt


def test_show_completion_prints_a_bash_script():
    res = CliRunner().invoke(app, ["--show-completion", "bash"])
    assert res.exit_code == 0, res.output
    assert "_PIEZOAVC_COMPLETE" in res.output and "complete" in res.output


def _folder(tmp_path):
    (tmp_path / "notes.md").write_text("# n\n")
    (tmp_path / "data.csv").write_text("t,a\n0,1\n1,2\n")
    return tmp_path


@pytest.mark.parametrize("flags, info_shown, warning_shown", [
    ([], False, True), (["-v"], True, True), (["-vv"], True, True), (["-q"], False, False)])
def test_verbosity_flags_set_the_log_level(tmp_path, flags, info_shown, warning_shown):
    folder = _folder(tmp_path)
    (folder / "blocks.csv").write_text("")  # a realtime folder whose data cannot be drawn
    (folder / "signals.npz").write_bytes(b"not a zip")
    (folder / "run.json").write_text("{}")
    res = CliRunner().invoke(app, [*flags, "report", str(folder)])
    assert res.exit_code == 0, res.output
    assert ("INFO piezoavc.report" in res.stderr) is info_shown
    assert ("WARNING piezoavc.report.figures" in res.stderr) is warning_shown
    assert re.search(r"^report: .*report\.html$", res.stdout, re.M)
    logger = logging.getLogger("piezoavc")
    assert sum(getattr(h, "_piezoavc_cli_handler", False) for h in logger.handlers) == 1


def test_debug_level_with_vv(tmp_path):
    CliRunner().invoke(app, ["-vv", "report", str(_folder(tmp_path))])
    assert logging.getLogger("piezoavc").level == logging.DEBUG
