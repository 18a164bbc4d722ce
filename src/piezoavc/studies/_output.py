"""Output folders that are complete or absent, and never a mix of two runs.

Every command that writes ``--out`` goes through :func:`staged_output`:

* results are written into a staging folder next to ``out``
  (``.<name>.staging-<pid>-<random>``) and swapped in as a whole when they are complete:
  ``out`` then holds exactly the files of this run (no stale files of an earlier one);
* a marker file :data:`MARKER` (``.piezoavc.json``) records the command and its options;
* a non-empty ``out`` is replaced only when its marker names the same command with the same
  options (a re-run), or with ``force`` (``--force``); otherwise it is refused with one line,
  before anything is computed or written (:func:`check_output`);
* an unwritable destination is one line (:class:`~piezoavc.errors.ParameterError`);
* staging folders never survive an error, and stale ones of a killed run (their pid is
  dead) are removed on the next start.

The CLI describes the running command through :data:`run_identity` (a callable returning
``{"command", "options", "force"}``), so the studies need not know about options they do
not use; library callers get the ``command`` they pass and ``force`` as a keyword.
"""

from __future__ import annotations

import contextlib
import contextvars
import json
import os
import re
import shutil
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from piezoavc.errors import ParameterError

__all__ = ["MARKER", "check_file_output", "check_output", "check_owned_file",
           "check_run_folder", "json_text", "remove_stale", "run_identity", "staged_file",
           "staged_output", "write_json", "write_owned_file", "write_text_atomic"]

MARKER = ".piezoavc.json"
"""Name of the marker file a command writes into its output folder."""

run_identity: contextvars.ContextVar[Callable[[], dict[str, Any]] | None] = \
    contextvars.ContextVar("piezoavc_run_identity", default=None)
"""Set by the CLI: returns the running command's ``command``, ``options`` and ``force``."""

_STAGING = re.compile(r"^\.(?P<name>.+)\.(?:staging|old)-(?P<pid>\d+)-[^/]*$")


def _identity(command: str, force: bool | None) -> dict[str, Any]:
    provider = run_identity.get()
    ident = provider() if provider is not None else None
    if not ident:
        ident = {"command": command, "options": None, "force": False}
    ident = dict(ident)
    ident.setdefault("inputs", [])
    if force is not None:
        ident["force"] = bool(force)
    # JSON round trip: the comparison with a marker read back must see the same values
    ident["options"] = json.loads(json.dumps(ident.get("options"), default=str))
    return ident


def _describe(marker: dict[str, Any]) -> str:
    opts = marker.get("options") or {}
    words = [f"piezoavc {marker.get('command', '?')}"]
    for k, v in opts.items():
        if v is None or v is False or v == []:
            continue
        flag = "--" + k.replace("_", "-")
        words.append(flag if v is True else f"{flag} {v}")
    return " ".join(words)


def _read_marker(out: Path) -> dict[str, Any] | None:
    try:
        data = json.loads((out / MARKER).read_text("utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def check_output(out: str | Path, command: str = "piezoavc", *,
                 force: bool | None = None) -> None:
    """Refuse ``out`` (one-line :class:`ParameterError`) unless this run may replace it.

    Allowed: a new or empty folder, a folder whose marker names this command with the same
    options, or anything (but a file) with ``force``.  The destination must be writable.
    Nothing is created or changed.
    """
    out = Path(out)
    ident = _identity(command, force)
    if out.exists() and not out.is_dir():
        raise ParameterError(f"out={str(out)!r} is invalid: allowed a directory path "
                             "(a file of that name exists)")
    if out.is_dir():
        try:
            entries = [p.name for p in out.iterdir()]
        except OSError as exc:
            raise ParameterError(f"out={str(out)!r} is not readable ({exc.strerror}): "
                                 "allowed a folder you can write") from None
        _check_replaceable(out, ident)  # even empty: the swap renames the folder itself
        if entries and not ident["force"]:
            marker = _read_marker(out)
            if marker is None:
                raise ParameterError(
                    f"out={str(out)!r} is a non-empty folder not written by piezoavc: allowed "
                    "a new or empty folder, or --force to replace it as a whole")
            if (marker.get("command"), marker.get("options")) != (ident["command"],
                                                                 ident["options"]):
                raise ParameterError(
                    f"out={str(out)!r} holds the output of another run ({_describe(marker)}): "
                    "allowed a new or empty folder, the same command again, or --force to "
                    "replace it as a whole")
        if not os.access(out, os.W_OK | os.X_OK):
            raise ParameterError(f"out={str(out)!r} is not writable: allowed a folder you "
                                 "can write")
    _check_parent_writable(out, "out")


def _check_replaceable(out: Path, ident: dict[str, Any]) -> None:
    """A folder replaced as a whole must not be a home or working folder, nor hold inputs."""
    r = out.resolve()
    cwd = Path.cwd().resolve()
    if r == r.parent or r == Path.home().resolve() or r == cwd or r in cwd.parents:
        raise ParameterError(f"out={str(out)!r} is the root, home or working folder (or "
                             "holds it): allowed a folder of its own for the results")
    for inp in ident.get("inputs") or []:
        q = Path(inp).resolve()
        if q == r or r in q.parents:
            raise ParameterError(f"out={str(out)!r} holds the input {inp!r} of this command, "
                                 "which replacing the folder would delete: allowed an output "
                                 "folder that holds no input")


def _existing_parent(out: Path) -> Path:
    p = out.absolute().parent
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _check_parent_writable(path: Path, option: str) -> None:
    """ParameterError naming ``option`` unless the nearest existing parent is writable."""
    parent = _existing_parent(path)
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ParameterError(f"{option}={str(path)!r} is not writable (no write permission in "
                             f"{str(parent)!r}): allowed a folder you can write")


def _owner_alive(pid: int, created: float) -> bool:
    """Whether the process that made a staging folder (``created``: its mtime) still runs.

    A dead pid is gone; a live pid whose process started after the folder was made is a
    reused pid (Linux: the start time of ``/proc/<pid>``), so the folder is stale too.
    """
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    try:
        started = os.stat(f"/proc/{pid}").st_ctime
    except OSError:
        return True
    return started <= created + 1.0


def remove_stale(parent: Path, name: str | None = None) -> list[Path]:
    """Remove staging folders of dead processes in ``parent`` (for ``name`` or all)."""
    removed = []
    try:
        entries = list(parent.iterdir())
    except OSError:
        return removed
    for p in entries:
        m = _STAGING.match(p.name)
        if m is None or (name is not None and m["name"] != name) or not p.is_dir():
            continue
        try:
            created = p.stat().st_mtime
        except OSError:
            continue
        if not _owner_alive(int(m["pid"]), created):
            shutil.rmtree(p, ignore_errors=True)
            removed.append(p)
    return removed


def _mkdir_parent(out: Path) -> None:
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ParameterError(f"out={str(out)!r}: cannot create its parent folder "
                             f"({exc.strerror}): allowed a folder you can write") from None


def _stage(out: Path, kind: str = "staging") -> Path:
    try:
        return Path(tempfile.mkdtemp(prefix=f".{out.name}.{kind}-{os.getpid()}-",
                                     dir=out.parent))
    except OSError as exc:
        raise ParameterError(f"out={str(out)!r} is not writable ({exc.strerror}): allowed a "
                             "folder you can write") from None


def _swap(tmp: Path, out: Path) -> None:
    """Put the folder ``tmp`` at ``out``; an existing ``out`` is replaced as a whole."""
    if not out.exists():
        os.rename(tmp, out)
        return
    old = _stage(out, "old")
    os.rmdir(old)
    os.rename(out, old)
    try:
        os.rename(tmp, out)
    except BaseException:
        os.rename(old, out)
        raise
    shutil.rmtree(old, ignore_errors=True)


@contextmanager
def staged_output(out: str | Path, command: str = "piezoavc", *,
                  force: bool | None = None) -> Iterator[Path]:
    """Yield a staging folder next to ``out``; on success it replaces ``out`` as a whole.

    ``out`` is checked first (:func:`check_output`).  On any exception the staging folder
    is removed and ``out`` is left as it was, so a failed study never leaves a
    half-written result, and a successful one never leaves files of an earlier run.
    """
    out = Path(out)
    check_output(out, command, force=force)
    ident = _identity(command, force)
    _mkdir_parent(out)
    remove_stale(out.parent, out.name)
    tmp = _stage(out)
    try:
        yield tmp
        from piezoavc import __version__

        write_json(tmp / MARKER, {"command": ident["command"], "options": ident["options"],
                                  "version": __version__})
        try:
            _swap(tmp, out)
        except OSError as exc:
            raise ParameterError(f"out={str(out)!r} could not be replaced ({exc.strerror}): "
                                 "allowed a folder you can write") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def check_file_output(path: str | Path, *, force: bool | None = None) -> None:
    """Refuse an existing file ``path`` (one line) unless ``force``; check writability."""
    path = Path(path)
    ident = _identity("piezoavc", force)
    if path.is_dir():
        raise ParameterError(f"out={str(path)!r} is a folder: allowed a file path (or "
                             "--layout all for a folder)")
    if path.exists() and not ident["force"]:
        raise ParameterError(f"out={str(path)!r} exists: allowed a new file, or --force to "
                             "replace it")
    _check_parent_writable(path, "out")


@contextmanager
def staged_file(path: str | Path, *, force: bool | None = None) -> Iterator[Path]:
    """Yield a staging path for the file ``path`` (plus companions written beside it).

    On success every file written into the staging folder is moved next to ``path``; an
    existing file is replaced only with ``force``.  On error nothing is written.
    """
    path = Path(path)
    check_file_output(path, force=force)
    ident = _identity("piezoavc", force)
    _mkdir_parent(path)
    remove_stale(path.parent, path.name)
    tmp = _stage(path)
    try:
        yield tmp / path.name
        files = [p for p in tmp.iterdir()]
        clash = [path.parent / p.name for p in files if (path.parent / p.name).exists()]
        if clash and not ident["force"]:
            raise ParameterError(f"out={str(clash[0])!r} exists: allowed a new file, or "
                                 "--force to replace it")
        for p in files:
            os.replace(p, path.parent / p.name)
        os.rmdir(tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _sha256(path: Path) -> str | None:
    import hashlib

    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        return None


def check_owned_file(path: str | Path, out: str | Path, command: str, *,
                     option: str = "json", force: bool | None = None) -> None:
    """Refuse (one line) an existing single file ``path`` this command did not write.

    For a file a folder-writing command writes beside its ``--out`` folder ``out`` (such as
    ``--json``): an existing file may be replaced only with ``force``, or when the marker of
    ``out`` names this command with the same options and records the file unchanged (its
    SHA-256) - a re-run.  The destination must be writable.  Nothing is created or changed.
    """
    path = Path(path)
    ident = _identity(command, force)
    if path.is_dir():
        raise ParameterError(f"{option}={str(path)!r} is a folder: allowed a file path")
    if path.exists() and not ident["force"]:
        marker = _read_marker(Path(out)) or {}
        same_run = (marker.get("command"), marker.get("options")) == (ident["command"],
                                                                     ident["options"])
        recorded = (marker.get("files") or {}).get(str(path.resolve()))
        if not (same_run and recorded is not None and recorded == _sha256(path)):
            raise ParameterError(f"{option}={str(path)!r} exists and was not written by this "
                                 "command: allowed a new file, the same command again, or "
                                 "--force to replace it")
    _check_parent_writable(path, option)


def write_owned_file(path: str | Path, text: str, out: str | Path) -> None:
    """Write ``text`` to ``path`` atomically and record it in the marker of ``out``.

    The record (resolved path -> SHA-256) lets a re-run of the same command replace the file
    (:func:`check_owned_file`); call it after the ``staged_output(out)`` block.
    """
    import hashlib

    path, out = Path(path), Path(out)
    _mkdir_parent(path)
    write_text_atomic(path, text)
    marker = _read_marker(out)
    if marker is not None:
        marker.setdefault("files", {})[str(path.resolve())] = hashlib.sha256(
            text.encode("utf-8")).hexdigest()
        write_json(out / MARKER, marker)


def write_text_atomic(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file beside it: complete or absent."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def json_text(data: Any) -> str:
    """``data`` as the indented JSON text :func:`write_json` writes (numpy values converted)."""

    def default(o: Any) -> Any:
        if hasattr(o, "tolist"):
            return o.tolist()
        raise TypeError(f"not JSON serialisable: {type(o).__name__}")

    return json.dumps(data, indent=2, default=default) + "\n"


_RUN_FILES = frozenset({"sweep.json", "experiment.json", "table1.json", "result.json",
                        "model.json", "fit_report.json", "summary.json", "run.json"})


def check_run_folder(folder: str | Path) -> Path:
    """Refuse (one line) anything but a folder a piezoavc command wrote (for ``report``)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ParameterError(f"folder={str(folder)!r} is invalid: allowed an existing run "
                             "folder")
    try:
        names = {p.name for p in folder.iterdir()}
    except OSError as exc:
        raise ParameterError(f"folder={str(folder)!r} is not readable ({exc.strerror})") \
            from None
    if not names:
        raise ParameterError(f"folder={str(folder)!r} is empty: allowed a run folder written "
                             "by a piezoavc command")
    if MARKER not in names and not (names & _RUN_FILES):
        raise ParameterError(f"folder={str(folder)!r} is not a piezoavc run folder (no "
                             f"{MARKER}, sweep.json or result file): allowed a folder written "
                             "by a piezoavc command")
    return folder


def write_json(path: Path, data: Any) -> None:
    """Write ``data`` as indented JSON (numpy scalars converted)."""
    path.write_text(json_text(data))
