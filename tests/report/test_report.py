"""The report without a browser: Markdown through markdown-it-py, folder kinds, drawn figures."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

from piezoavc.report import detect_kind, markdown_to_html, render_report
from piezoavc.report.figures import report_figures

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _png(data: bytes) -> np.ndarray:
    import matplotlib.image as mpimg

    assert data.startswith(PNG_MAGIC)
    return mpimg.imread(io.BytesIO(data), format="png")


def test_markdown_renders_what_the_subset_did_not():
    out = markdown_to_html("1. one\n2. two\n\n*em* [l](https://e.org) ~~x~~\n\n> q\n\n"
                           "```\nc <b>\n```\n\n| a | b |\n|---|:-:|\n| 1 | <x> |\n")
    assert "<ol>\n<li>one</li>\n<li>two</li>\n</ol>" in out
    assert "<em>em</em>" in out and '<a href="https://e.org">l</a>' in out
    assert "<s>x</s>" in out and "<blockquote>" in out
    assert "<pre><code>c &lt;b&gt;\n</code></pre>" in out
    assert "<table>" in out and "&lt;x&gt;" in out and "<x>" not in out


def test_markdown_embeds_local_figures_only(tmp_path):
    (tmp_path / "f.png").write_bytes(PNG_MAGIC + b"rest")
    (tmp_path.parent / "outside.png").write_bytes(PNG_MAGIC)
    out = markdown_to_html("![a](f.png) ![b](http://h.invalid/x.png) ![c](../outside.png)",
                           folder=tmp_path)
    assert out.count("<img") == 1 and "data:image/png;base64," in out
    assert "image not embedded: b" in out and "image not embedded: c" in out
    assert "http://h.invalid" not in out


def _realtime(folder):
    folder.mkdir()
    (folder / "run.json").write_text(json.dumps({"stop_reason": "duration",
                                                 "info": {"fs": 2500.0, "controller": "A2e"}}))
    (folder / "blocks.csv").write_text("block,wall_s,controller_s,phase\n"
                                       + "".join(f"{i},{i * 4e-3},{3e-5},run\n" for i in range(9)))
    t = np.arange(900) / 2500
    np.savez(folder / "signals.npz", x=np.sin(2 * np.pi * 150 * t), e=0.1 * np.sin(t), u=t)


def _experiment(folder):
    folder.mkdir()
    (folder / "experiment.json").write_text("{}")
    rows = ["controller,quantity,150Hz,300Hz,450Hz,600Hz"]
    for c in ("A1e", "A2e"):
        for q, v in (("attenuation_db", 30), ("min", 28), ("max", 33), ("paper", 31)):
            rows.append(f"{c},{q},{v},{v / 10},{v / 5},{v / 3}")
    (folder / "attenuation.csv").write_text("\n".join(rows) + "\n")


def _simulate(folder):
    folder.mkdir()
    (folder / "result.json").write_text("{}")
    (folder / "levels.csv").write_text("harmonic,frequency_hz,off_db,level_db,band_level_db\n"
                                       "1,150,0,-40,-30\n2,300,-18,-50,-45\n")


def _reproduce(folder):
    folder.mkdir()
    (folder / "table1.json").write_text("{}")
    lines = ["plant,algorithm,measurement,h1_db,h2_db,h3_db"]
    for plant in ("continuous", "staircase"):
        for alg in ("off", "A1", "A2"):
            lines += [f"{plant},{alg},primary,-30,-40,-10", f"{plant},{alg},secondary,-1,-2,-3"]
    (folder / "table1.csv").write_text("\n".join(lines) + "\n")


def _sweep(folder):
    folder.mkdir()
    (folder / "sweep.json").write_text(json.dumps({"name": "s", "n_runs": 4,
                                                   "swept": ["run.controller", "run.mu"]}))
    lines = ["run_id,run.controller,run.mu,status,atten_h1_db,atten_h2_db,atten_h3_db,"
             "convergence_time_s"]
    for i, (c, mu) in enumerate([("A1", 0.01), ("A1", 0.1), ("A2", 0.01), ("A2", 0.1)]):
        lines.append(f"{i:05d},{c},{mu},{'ok' if i != 3 else 'diverged'},{30 - i},20,10,0.5")
    (folder / "results.csv").write_text("\n".join(lines) + "\n")


def _identify(folder):
    folder.mkdir()
    (folder / "fit_report.json").write_text(json.dumps({
        "kind": "preisach", "parameters": {"chi": 1.5e-8, "e0": 2.9e4, "c": 0.6},
        "standard_errors": {"chi": 1.5e-10, "e0": 2.9e3, "c": 0.0}}))


def _generic(folder):
    folder.mkdir()
    (folder / "data.csv").write_text("t,a,b\n0,1,2\n1,2,3\n2,3,5\n")


@pytest.mark.parametrize("kind, make", [("realtime", _realtime), ("experiment", _experiment),
                                        ("simulate", _simulate), ("reproduce", _reproduce),
                                        ("sweep", _sweep), ("identify", _identify),
                                        ("run", _generic)])
def test_every_folder_kind_gets_a_drawn_figure(tmp_path, kind, make):
    folder = tmp_path / kind
    make(folder)
    assert detect_kind(folder) == kind
    figs = report_figures(folder, kind)
    assert figs, kind
    for title, data in figs:
        img = _png(data)
        assert img.shape[0] > 200 and img.shape[1] > 400 and img[..., :3].std() > 0.02, title
    html = render_report(folder)
    assert html.count("(drawn by the report)") == len(figs)


def test_unreadable_data_gives_no_figure_not_an_error(tmp_path, caplog):
    caplog.set_level("WARNING", logger="piezoavc")  # whatever an earlier CLI test set
    folder = tmp_path / "bad"
    _realtime(folder)
    (folder / "signals.npz").write_bytes(b"not a zip")
    (folder / "blocks.csv").write_text("")
    assert report_figures(folder, "realtime") == []
    assert "skipped" in caplog.text
    assert "<h1>" in render_report(folder)
