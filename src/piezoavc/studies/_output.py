"""Output folders that are complete or absent: results are staged, then moved in."""

from __future__ import annotations

import json
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from piezoavc.errors import ParameterError


@contextmanager
def staged_output(out: str | Path) -> Iterator[Path]:
    """Yield a temporary folder next to ``out``; on success move its files into ``out``.

    On any exception the temporary folder is removed and ``out`` is left as it was,
    so a failed study never leaves a half-written result.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ParameterError(f"out={str(out)!r} is invalid: allowed a directory path "
                             "(a file of that name exists)")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    out.mkdir(exist_ok=True)
    for item in tmp.iterdir():
        target = out / item.name
        if target.is_dir() and not target.is_symlink():
            shutil.rmtree(target)
        item.replace(target)
    tmp.rmdir()


def write_json(path: Path, data: Any) -> None:
    """Write ``data`` as indented JSON (numpy scalars converted)."""

    def default(o: Any) -> Any:
        if hasattr(o, "tolist"):
            return o.tolist()
        raise TypeError(f"not JSON serialisable: {type(o).__name__}")

    path.write_text(json.dumps(data, indent=2, default=default) + "\n")
