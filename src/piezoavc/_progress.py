"""What a long command says while it works: progress bars and the first-compile notice.

* :func:`progress_bar` is a :mod:`tqdm` bar on stderr, silent when stderr is not a terminal
  (pipes, log files, tests), so redirected output stays clean; :func:`activity` is an
  elapsed-time ticker for a step whose length is unknown.
* :func:`compile_notice` prints one line on stderr when the numba kernels are not cached yet
  (a fresh install or edited sources): the first run then spends 20-30 s compiling,
  with nothing else on screen.  The check is cheap (no numba import): the
  modules of the large kernels count as cached when their ``__pycache__`` (or
  ``NUMBA_CACHE_DIR``) holds a numba index file (``<module>.<function>-<line>.pyXY.nbi``)
  newer than the source.  It is a heuristic: a kernel first used later (another
  controller) still compiles without a notice, but that costs seconds, not minutes.
"""

from __future__ import annotations

import os
import re
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

__all__ = ["activity", "compile_notice", "kernels_cached", "progress_bar", "stages"]

_ROOT = Path(__file__).resolve().parent


def _interactive() -> bool:
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):
        return False


def progress_bar(total: float | None, desc: str, unit: str = "it", **kw: Any):
    """A tqdm bar on stderr (disabled when stderr is not a terminal)."""
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, disable=not _interactive(),
                dynamic_ncols=True, leave=False, file=sys.stderr, **kw)


@contextmanager
def stages(names: list[str], desc: str) -> Iterator[Any]:
    """A bar over the named stages of a command; call the yielded ``next_stage()``."""
    bar = progress_bar(len(names), desc, unit="step")
    state = {"i": 0}

    def next_stage() -> None:
        if state["i"] > 0:
            bar.update(1)
        if state["i"] < len(names):
            bar.set_postfix_str(names[state["i"]])
        state["i"] += 1

    next_stage()
    try:
        yield next_stage
    finally:
        bar.close()


@contextmanager
def activity(desc: str, interval: float = 0.5) -> Iterator[None]:
    """A one-line ticker ``desc: <elapsed>`` on stderr for a step without a known length.

    Silent when stderr is not a terminal.  A daemon thread refreshes the elapsed time.
    """
    if not _interactive():
        yield
        return
    import threading

    bar = progress_bar(None, desc, bar_format="{desc}: {elapsed}")
    stop = threading.Event()

    def tick() -> None:
        while not stop.wait(interval):
            bar.refresh()

    th = threading.Thread(target=tick, daemon=True, name="piezoavc-ticker")
    th.start()
    try:
        yield
    finally:
        stop.set()
        th.join(timeout=2 * interval)
        bar.close()


_CORE = ("control/_kernels.py", "hysteresis/_kernels.py", "simulation/_rig_kernels.py")
"""The modules of the large kernels (closed loops, plant, Preisach) every study compiles."""

_DECORATOR = re.compile(r"^\s*@(?:numba\.)?n?jit\([^)]*cache=True", re.MULTILINE)


def _kernel_modules() -> list[Path]:
    """The core kernel modules; if they moved, every module with a cached numba kernel."""
    core = [_ROOT / m for m in _CORE]
    if all(p.is_file() for p in core):
        return core
    mods = []
    for src in _ROOT.rglob("*.py"):
        try:
            if _DECORATOR.search(src.read_text("utf-8", errors="replace")):
                mods.append(src)
        except OSError:
            continue
    return mods


def _user_cache_dir(src: Path, root: Path) -> Path | None:
    """Where numba's user-wide cache (``root``) keeps the index of ``src``'s kernels.

    numba uses it where the package's ``__pycache__`` is read-only: one folder per source
    folder, named by numba's own locator.
    """
    try:
        from numba.core.caching import _CacheLocator
    except ImportError:  # pragma: no cover - a numba without the locator: not found
        return None
    return root / _CacheLocator.get_suitable_cache_subpath(str(src))


def kernels_cached(modules: list[Path] | None = None, *,
                   user_cache: Path | None = None) -> bool:
    """Whether every kernel module has a numba cache index newer than its source.

    The index is looked for where numba writes it: the module's ``__pycache__``,
    ``NUMBA_CACHE_DIR``, or numba's user-wide cache (``user_cache``; default numba's, e.g.
    ``~/.cache/numba``) for a read-only installation.
    """
    extra = os.environ.get("NUMBA_CACHE_DIR")
    if user_cache is None:
        from numba.misc.appdirs import AppDirs

        user_cache = Path(AppDirs(appname="numba", appauthor=False).user_cache_dir)
    for src in modules if modules is not None else _kernel_modules():
        dirs = [src.parent / "__pycache__"]
        user = _user_cache_dir(src, user_cache)
        if user is not None:
            dirs.append(user)
        if extra:
            dirs += [p.parent for p in Path(extra).rglob(f"{src.stem}.*.nbi")]
        try:
            newest = max((p.stat().st_mtime for d in dirs
                          for p in d.glob(f"{src.stem}.*.nbi")), default=None)
            if newest is None or newest < src.stat().st_mtime:
                return False
        except OSError:
            return False
    return True


def compile_notice(stream: Any = None) -> bool:
    """Print one line on stderr if the kernels will be compiled now; returns whether.

    Like the progress bars, only on a terminal: a script or a pipe reading stderr gets the
    command's own lines and nothing else (an error stays one line on a cold cache).
    """
    stream = sys.stderr if stream is None else stream
    if (os.environ.get("NUMBA_DISABLE_JIT") == "1" or not stream.isatty()
            or kernels_cached()):
        return False
    stream.write("piezoavc: compiling the numba kernels for their first run (about 20-30 "
                 "s on 2 cores, cached afterwards; later runs start in seconds) ...\n")
    stream.flush()
    return True
