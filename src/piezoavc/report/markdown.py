"""Markdown of the run folders' summaries to HTML, through markdown-it-py (CommonMark + tables).

Raw HTML in the Markdown is escaped, never passed through (a summary is data, not markup).
Headings move down one level (the report page has its own ``<h1>``).  Images are embedded
when they are figure files inside the folder (``data:`` URIs) and otherwise replaced by their
alternative text, so a report never loads anything from the network.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path
from typing import Any

__all__ = ["FIGURE_TYPES", "markdown_to_html"]

FIGURE_TYPES = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg",
                ".svg": "image/svg+xml"}
"""Figure files a report embeds, by suffix, with their MIME types."""


def _parser() -> Any:
    from markdown_it import MarkdownIt

    md = MarkdownIt("commonmark", {"html": False, "linkify": False, "typographer": False})
    md.enable(["table", "strikethrough"])
    return md


def _data_uri(path: Path) -> str:
    mime = FIGURE_TYPES[path.suffix.lower()]
    return f"data:{mime};base64,{base64.b64encode(path.read_bytes()).decode('ascii')}"


def _local_figure(src: str, folder: Path | None) -> Path | None:
    if folder is None or not src or ":" in src or src.startswith(("/", "\\")):
        return None
    path = (folder / src).resolve()
    try:
        path.relative_to(folder.resolve())
    except ValueError:
        return None
    return path if path.is_file() and path.suffix.lower() in FIGURE_TYPES else None


def markdown_to_html(md: str, *, folder: str | Path | None = None) -> str:
    r"""HTML of the Markdown text ``md`` (CommonMark with pipe tables and strikethrough).

    Parameters
    ----------
    md
        Markdown source.
    folder
        The run folder the text belongs to: images that name a figure file inside it are
        embedded; every other image becomes its alternative text.

    Returns
    -------
    str
        An HTML fragment (headings shifted one level down: ``#`` becomes ``<h2>``).

    Examples
    --------
    >>> markdown_to_html("# T\n\n1. a\n2. *b* <i>")
    '<h2>T</h2>\n<ol>\n<li>a</li>\n<li><em>b</em> &lt;i&gt;</li>\n</ol>\n'
    """
    base = Path(folder) if folder is not None else None
    parser = _parser()
    tokens = parser.parse(md)
    for tok in tokens:
        if tok.type in ("heading_open", "heading_close"):
            tok.tag = f"h{min(6, int(tok.tag[1]) + 1)}"
        for child in tok.children or ():
            if child.type != "image":
                continue
            src = str(child.attrGet("src") or "")
            local = _local_figure(src, base)
            if local is not None:
                child.attrSet("src", _data_uri(local))
            else:  # not ours: never fetched, shown as text
                alt = "".join(c.content for c in child.children or ()) or src
                child.type = "html_inline"
                child.content = (f"<span class='missing'>[image not embedded: "
                                 f"{html.escape(alt)}]</span>")
                child.children = None
    return parser.renderer.render(tokens, parser.options, {})
