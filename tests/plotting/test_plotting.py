"""Plotting leaves the backend to the user, uses one style, and writes PNG, SVG or PDF."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import piezoavc
from piezoavc.plotting import style

SRC = Path(piezoavc.__file__).resolve().parents[1]
PLOTTING = SRC / "piezoavc" / "plotting"
MODULES = ["piezoavc.plotting", "piezoavc.plotting.actuator", "piezoavc.plotting.control",
           "piezoavc.plotting.identification", "piezoavc.plotting.rig",
           "piezoavc.plotting.sweeps", "piezoavc.report", "piezoavc.report.figures"]


def _run(code: str, **env: str) -> str:
    full = {**os.environ, "PYTHONPATH": str(SRC), **env}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=full, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.strip()


@pytest.mark.parametrize("backend", ["svg", "pdf", "module://matplotlib_inline.backend_inline"])
def test_importing_plotting_keeps_the_users_backend(backend):
    pytest.importorskip("matplotlib_inline")
    code = ("import matplotlib; b0 = matplotlib.get_backend(); "
            + "; ".join(f"import {m}" for m in MODULES)
            + "; import matplotlib.pyplot as plt; print(b0, '|', matplotlib.get_backend())")
    before, after = (s.strip() for s in _run(code, MPLBACKEND=backend).split("|"))
    assert after == before
    assert backend.split("//")[-1] in after


def test_the_cli_selects_agg_for_itself():
    code = ("import os, sys; from unittest import mock; from piezoavc import cli; "
            "sys.argv = ['piezoavc', '--version']\n"
            "try:\n    cli.main()\nexcept SystemExit:\n    pass\n"
            "print(os.environ['MPLBACKEND'])")
    assert _run(code, MPLBACKEND="svg").splitlines()[-1] == "Agg"


def test_no_module_selects_a_backend_or_its_own_dpi():
    # every module that writes figures: they all go through style.save (one dpi, one format)
    for path in [*PLOTTING.glob("*.py"), *(SRC / "piezoavc" / "report").glob("*.py"),
                 *(SRC / "piezoavc" / "studies").glob("*.py"), SRC / "piezoavc" / "cli.py"]:
        text = path.read_text(encoding="utf-8")
        assert "matplotlib.use(" not in text, path.name
        if path.name != "style.py":
            assert not re.search(r"dpi\s*=\s*\d", text), f"{path.name} sets its own dpi"
            assert "savefig(" not in text or path.name == "figures.py", path.name


def test_one_unit_notation_in_axis_labels():
    # the notation of style.UNITS: Unicode units; never "m/s^2", "(um)" or mathtext units
    bad = re.compile(r"m/s\^2|\(um\)|\bum\)|\$\^\{?-?\d|C/m\$\^2")
    for path in PLOTTING.glob("*.py"):
        for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            if "set_xlabel" in line or "set_ylabel" in line or "label=" in line:
                assert not bad.search(line), f"{path.name}:{i}: {line.strip()}"
    assert style.label("displacement", "displacement_um") == "displacement (µm)"
    assert style.label("a", "acceleration") == "a (m/s²)"


@pytest.mark.parametrize("fmt, magic", [("png", b"\x89PNG"), ("svg", b"<?xml"),
                                        ("pdf", b"%PDF")])
def test_save_writes_the_format_with_its_suffix(tmp_path, fmt, magic):
    fig, ax = style.new_figure(figsize=(4.0, 3.0))
    ax.plot([0, 1], [1, 0])
    with style.figure_format(fmt):
        name = style.save(fig, tmp_path / "f.png")
    assert name == f"f.{fmt}"
    data = (tmp_path / name).read_bytes()
    assert data.startswith(magic)
    if fmt == "png":
        import matplotlib.image as mpimg

        h, w = mpimg.imread(tmp_path / name).shape[:2]
        assert (w, h) == (4 * style.DPI, 3 * style.DPI)
    assert style.current_format() == "png"  # the context restores the default


def test_bad_format_names_the_parameter():
    with pytest.raises(ValueError, match="figure_format='gif' is invalid"):
        with style.figure_format("gif"):
            pass


def test_file_figures_never_touch_pyplot(tmp_path):
    code = ("import sys; from piezoavc.plotting import style; "
            "fig, ax = style.new_figure(); ax.plot([1, 2]); "
            f"style.save(fig, {str(tmp_path / 'a.png')!r}); "
            "print('matplotlib.pyplot' in sys.modules)")
    assert _run(code) == "False"


def test_cli_figure_format_svg_writes_svg(tmp_path):
    from typer.testing import CliRunner

    from piezoavc.cli import app

    out = tmp_path / "act"
    r = CliRunner().invoke(app, ["--figure-format", "svg", "actuator", "--out", str(out)])
    assert r.exit_code == 0, r.output
    svgs = sorted(p.name for p in out.glob("*.svg"))
    assert svgs == ["displacement_loop.svg", "displacement_time.svg", "pe_loop.svg"]
    assert not list(out.glob("*.png"))
    assert (out / "pe_loop.svg").read_text().lstrip().startswith("<?xml")
    r = CliRunner().invoke(app, ["--figure-format", "gif", "actuator", "--out", str(out)])
    assert r.exit_code == 2
    # the report recognises the folder and embeds the SVG figures
    from piezoavc.report import detect_kind, render_report

    assert detect_kind(out) == "actuator"
    assert render_report(out).count("data:image/svg+xml;base64,") == 3


@pytest.mark.slow
def test_result_plot_in_a_jupyter_kernel_keeps_the_inline_backend():
    """FitResult.plot() and SimulationResult.plot() in a real ipykernel (nbclient)."""
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    cells = [
        "import matplotlib\nb0 = matplotlib.get_backend()\nprint('before', b0)",
        "from piezoavc.identification import average_cycles, fit_preisach, synthesize\n"
        "from piezoavc.actuator import StackActuator\n"
        "fit = fit_preisach(average_cycles(synthesize(StackActuator.paper(), noise=0.01,"
        " seed=1).measurement()))\n"
        "ax = fit.plot()\n"
        "print('figure', type(ax.figure).__name__)\n"
        "print('after', matplotlib.get_backend())",
        "from piezoavc.simulation.plant import Plant\n"
        "from piezoavc.simulation.runner import simulate\n"
        "ax2 = simulate('A1', Plant.paper(), seconds=1.0).plot()\n"
        "print('sim figure', type(ax2.figure).__name__)\n"
        "print('still', matplotlib.get_backend())",
    ]
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(c) for c in cells])
    env_pp = os.environ.get("PYTHONPATH", "")
    os.environ["PYTHONPATH"] = str(SRC) + (os.pathsep + env_pp if env_pp else "")
    try:
        nbclient.NotebookClient(nb, timeout=300, kernel_name="python3").execute()
    finally:
        os.environ["PYTHONPATH"] = env_pp
    text = "".join(o.get("text", "") for c in nb.cells for o in c.outputs)
    before = re.search(r"before (\S+)", text).group(1)
    assert "inline" in before
    assert f"after {before}" in text
    assert "figure Figure" in text
    kinds = [[sorted(o.get("data", {})) or o.get("output_type") for o in c.outputs]
             for c in nb.cells]
    # each cell's figure is displayed inline (a second plot in a later cell too: an rc
    # context around pyplot once detached the inline display after the first cell)
    assert any("image/png" in o.get("data", {}) for o in nb.cells[1].outputs), kinds
    assert "sim figure Figure" in text and f"still {before}" in text
    assert any("image/png" in o.get("data", {}) for o in nb.cells[2].outputs), kinds


def test_level_range_spans_the_useful_range_of_a_spectrum():
    import numpy as np

    rng = np.random.default_rng(3)
    floor = -290.0 + rng.normal(0, 3, 2000)  # a simulation's numerical floor
    lines = np.array([-3.0, -40.0, -75.0])
    lo, hi = style.level_range(np.concatenate([floor, lines]))
    assert hi >= lines.max() and hi - lo == style.LEVEL_SPAN_DB  # the floor is not drawn
    noisy = -80.0 + rng.normal(0, 5, 2000)  # a rig: sensor noise near -80 dB
    lo, hi = style.level_range(np.concatenate([noisy, lines]))
    assert lo <= np.percentile(noisy, 2) and hi - lo < style.LEVEL_SPAN_DB  # floor visible


def test_the_50_hz_lines_are_folded_harmonics_as_the_caption_says():
    """The caption's claim, on the real rig: lines off the harmonics of f0 lie on the
    gcd(f0, fs) grid, and vanish when f0 divides fs."""
    from dataclasses import replace

    import numpy as np

    from piezoavc.analysis.harmonics import db, spectrum_amplitude
    from piezoavc.simulation.rig import Rig, RigParams

    f0 = 140.0  # away from the paper's 150 Hz
    for fs, grid in ((2450.0, 70.0), (2520.0, None)):
        note = style.folded_harmonics_note(f0, fs)
        assert (f"every {grid:g} Hz" in note) if grid else note == ""
        rig = Rig(replace(RigParams(), f0=f0, fs=fs), seed=0, noise=False)
        e = rig.run(np.zeros(int(3 * fs)))[-int(fs):]
        f, x = spectrum_amplitude(e, fs)
        lines = f[db(x, x.max()) > -60.0]
        step = grid or f0
        assert np.allclose(lines / step, np.round(lines / step), atol=1e-6), lines
        if grid:  # some lines fall between the harmonics: the caption is needed
            assert np.any(np.abs(lines / f0 - np.round(lines / f0)) > 1e-6)


def test_sweep_marks_runs_without_a_level_on_the_bottom_edge_not_at_0_db():
    import numpy as np

    from piezoavc.plotting.sweeps import _no_level_marks, _plot_levels

    fig, ax = style.new_figure()
    x = np.array([0.01, 0.1, 1.0])
    status = np.array(["ok", "warning", "diverged"])
    _plot_levels(ax, x, np.array([40.0, 30.0, np.nan]), status, "o-", "C0", label="A1")
    _no_level_marks(ax, x, status, "k")
    marks = [ln for ln in ax.lines if ln.get_label().startswith("diverged")]
    assert len(marks) == 1 and list(marks[0].get_xdata()) == [1.0]
    # y in axes coordinates (the bottom edge), whatever the data range
    assert marks[0].get_transform() == ax.get_xaxis_transform()
    hollow = [ln for ln in ax.lines if ln.get_label().startswith("warning")]
    assert len(hollow) == 1 and list(hollow[0].get_ydata()) == [30.0]


def test_phi_map_has_integer_ticks_and_a_labelled_colour_bar():
    import types

    import numpy as np

    from piezoavc.plotting.control import plot_phi

    phi = np.abs(np.random.default_rng(1).normal(size=(3, 4))) * 1e-2
    phi[:, 0] = 1e-14  # the DC column: far below the useful range
    res = types.SimpleNamespace(phi=phi, info={"plant_description": "virtual rig"})
    fig, ax = style.new_figure()
    plot_phi(res, ax=ax)
    assert [t.get_text() for t in ax.get_xticklabels()] == ["0", "1", "2", "3"]
    assert [t.get_text() for t in ax.get_yticklabels()] == ["1", "2", "3"]
    cbar = fig.axes[-1]
    assert "|Φ|" in cbar.get_ylabel() and "V at the ADC" in cbar.get_ylabel()
    lo, hi = ax.images[0].get_clim()
    assert hi == np.max(20 * np.log10(phi)) and hi - lo == 80.0
