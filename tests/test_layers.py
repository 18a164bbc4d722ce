"""Layering: a lower layer never imports a higher one; the core never pulls in the edges.

Oracle: the import statements themselves.  Every module under ``src/piezoavc`` is parsed with
:mod:`ast` and every ``import`` / ``from ... import`` anywhere in it (module level, inside
functions, under ``if TYPE_CHECKING``) and every ``importlib.import_module("piezoavc...")``
with a literal name is resolved to the module it names.  An import from a package of a
*higher* layer than the importer's is a violation.

Layers, lowest first (the house style; issue 10):

0. ``materials``, ``errors``, ``_numba``, ``_log``, ``_limits`` (range checks), ``_progress``
   (progress bars, compile notice), ``interfaces`` (the typed Protocols where objects meet)
   and the root ``piezoavc/__init__`` (version only)
1. ``hysteresis``, ``actuator`` (pure numerics)
2. ``identification``, ``control``
3. ``simulation``
4. ``analysis``, ``realtime``.  ``realtime`` is placed here from the code: it wraps the
   simulated rig as a backend (imports ``simulation``) and is driven by ``cli`` / ``studies``;
   it needs none of the edges, and keeping it below them stops a real-time loop from pulling
   in plotting, the config loader or the CLI framework.
5. ``plotting``, ``config``, ``sweeps``, ``studies``, ``report``, ``export``, ``runs`` (the one
   run builder) and ``results`` (reads every command's folder back into its typed object):
   the edges
6. ``cli``, ``__main__``: nothing but the entry point imports the CLI.

Imports within one layer are allowed.  The only upward imports are :data:`FORWARDING`: the
house style's result objects forwarding ``.plot()`` / ``to_dataframe()`` to the edges through
function-local imports (listed pairs only; a listed pair that no longer occurs fails too).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = "piezoavc"

LAYERS: tuple[frozenset[str], ...] = (
    frozenset({"", "materials", "errors", "_numba", "_log", "_limits", "_progress",
               "interfaces", "paper"}),  # root
    frozenset({"hysteresis", "actuator", "lti", "analysis"}),  # pure numerics
    frozenset({"identification", "control", "_warm"}),
    frozenset({"simulation", "_warm_child"}),
    frozenset({"realtime"}),
    frozenset({"plotting", "config", "sweeps", "studies", "report", "export", "runs",
               "results"}),
    frozenset({"cli", "__main__"}),
)

FORWARDING: frozenset[tuple[str, str]] = frozenset({
    # The house style's "system objects -> result objects -> plot functions" pattern: a
    # result object's .plot(ax=None) forwards to plotting and its to_dataframe()/to_xarray()
    # to the export module, through a function-local import (so importing the core never
    # loads matplotlib or pandas; tested below).  Allowed for these result modules only.
    ("piezoavc.simulation.result", "piezoavc.plotting.control"),
    ("piezoavc.identification.result", "piezoavc.plotting.identification"),
    ("piezoavc.identification.measurements", "piezoavc.export"),
    ("piezoavc.identification.result", "piezoavc.export"),
    ("piezoavc.simulation.result", "piezoavc.export"),
    ("piezoavc.realtime.runner", "piezoavc.export"),
})

HEAVY = ("matplotlib", "dask", "typer", "click")


def _rank(module: str) -> int:
    """Layer index of a ``piezoavc...`` module (by its first sub-package)."""
    parts = module.split(".")
    top = parts[1] if len(parts) > 1 else ""
    for i, layer in enumerate(LAYERS):
        if top in layer:
            return i
    raise AssertionError(f"{module}: package {top!r} has no layer in LAYERS; place it")


def _modules() -> dict[str, Path]:
    """Module name -> file for every module of the package."""
    out = {}
    for f in sorted((SRC / PACKAGE).rglob("*.py")):
        parts = list(f.relative_to(SRC).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = f
    return out


MODULES = _modules()


def _resolve(name: str) -> str:
    """The longest known module that ``name`` names (``pkg.mod.attr`` -> ``pkg.mod``)."""
    parts = name.split(".")
    while parts and ".".join(parts) not in MODULES:
        parts.pop()
    return ".".join(parts) or name


def _imports(module: str, path: Path) -> set[str]:
    """Every ``piezoavc`` module ``module`` imports, anywhere in its source."""
    is_pkg = path.name == "__init__.py"
    here = module.split(".") if is_pkg else module.split(".")[:-1]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[: len(here) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            # "from pkg import sub" imports pkg.sub when it is a module, else names in pkg
            names = [f"{mod}.{a.name}" for a in node.names] or [mod]
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
              and node.func.attr == "import_module" and node.args
              and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)):
            names = [node.args[0].value]
        for n in names:
            if n == PACKAGE or n.startswith(PACKAGE + "."):
                found.add(_resolve(n))
    return found


def _violations() -> set[tuple[str, str]]:
    bad = set()
    for module, path in MODULES.items():
        for target in _imports(module, path):
            if _rank(target) > _rank(module):
                bad.add((module, target))
    return bad


def test_the_parser_sees_local_relative_and_from_imports(tmp_path):
    # the oracle's oracle: a module with every import form the package could use
    src = tmp_path / "m.py"
    src.write_text(
        "import piezoavc.control.fxlms\n"
        "from piezoavc.simulation import plant\n"
        "from piezoavc import __version__\n"
        "def f():\n"
        "    from ..plotting.control import plot_error_spectrum\n"
        "    import importlib; importlib.import_module('piezoavc.config.loader')\n")
    got = _imports("piezoavc.hysteresis.m", src)
    assert got == {"piezoavc.control.fxlms", "piezoavc.simulation.plant", "piezoavc",
                   "piezoavc.plotting.control", "piezoavc.config.loader"}


def test_every_package_has_a_layer():
    for module in MODULES:
        _rank(module)


def test_no_lower_layer_imports_a_higher_one():
    new = sorted(_violations() - FORWARDING)
    assert not new, "layer violations (importer, imported): " + ", ".join(map(str, new))


def test_forwarding_exceptions_exist_and_are_function_local():
    found = _violations()
    gone = sorted(FORWARDING - found)
    assert not gone, f"remove these entries from FORWARDING: {gone}"
    for module, target in FORWARDING:
        tree = ast.parse(MODULES[module].read_text("utf-8"))
        top = set()
        for node in tree.body:  # module-level statements only
            if isinstance(node, ast.ImportFrom) and node.module:
                top.add(node.module)
            elif isinstance(node, ast.Import):
                top.update(a.name for a in node.names)
        assert target not in top, f"{module} imports {target} at module level"


def _heavy_after_import(modules: list[str]) -> dict[str, list[str]]:
    """In a fresh interpreter, import ``modules`` in turn: heavy modules each one pulled in."""
    code = (
        "import sys, importlib, json\n"
        f"heavy = {HEAVY!r}\n"
        "out = {}\n"
        f"for m in {modules!r}:\n"
        "    before = {h for h in heavy if h in sys.modules}\n"
        "    importlib.import_module(m)\n"
        "    new = sorted(h for h in heavy if h in sys.modules and h not in before)\n"
        "    if new:\n"
        "        out[m] = new\n"
        "print(json.dumps(out))\n")
    import json

    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    return json.loads(res.stdout)


@pytest.mark.parametrize("module", ["piezoavc.hysteresis", "piezoavc.actuator",
                                    "piezoavc.materials", "piezoavc.analysis"])
def test_core_modules_do_not_import_edges(module):
    assert _heavy_after_import([module]) == {}


def test_no_module_below_the_edges_imports_plotting_dask_or_the_cli_framework():
    edge = _rank("piezoavc.plotting")
    core = [m for m in MODULES if _rank(m) < edge]
    assert _heavy_after_import(core) == {}


# -- import cycles and function-local imports -----------------------------------------------
LOCAL_IMPORTS: dict[tuple[str, str], str] = {
    # (importer, imported) -> why this own-module import stays inside a function.  A reason is
    # "FORWARDING" (the pair is in FORWARDING above: the edge a result forwards to) or
    # "heavy optional dependency: NAME" (importing the module loads NAME at module level).
    ("piezoavc.simulation.result", "piezoavc.plotting.control"): "FORWARDING",
    ("piezoavc.identification.result", "piezoavc.plotting.identification"): "FORWARDING",
    ("piezoavc.identification.measurements", "piezoavc.export"): "FORWARDING",
    ("piezoavc.identification.result", "piezoavc.export"): "FORWARDING",
    ("piezoavc.simulation.result", "piezoavc.export"): "FORWARDING",
    ("piezoavc.realtime.runner", "piezoavc.export"): "FORWARDING",
}
"""Every function-local import of the package's own modules (distinct importer -> module
pairs; issue 21).  Own modules are imported at module level (the layer order has no cycle,
:func:`test_no_module_level_import_cycle`); only the pairs listed here stay function-local,
each with its reason.

Counted 2026-12-22: before, 387 statements / 224 pairs (231 pairs at one point; 374
statements / 224 pairs when this change started) hiding 7 cycles, held by a ratchet; after,
6 pairs outside the command line, all of them FORWARDING, and the command line's 26 (each
command imports its own modules: :data:`CLI`).  The cycles were
broken by moving the shared definition to the lower module (``PreisachState`` to
``hysteresis.kernels``, ``COLUMNS``/``SCALARS`` to ``identification.readers``,
``_second_difference_operator`` to ``identification.record_fit``, ``make_design`` to
``simulation.plant``, the TOML writer into ``config.schema``) and by registries that no longer
import what they register (``control``'s and ``realtime``'s package ``__init__`` import the
controller / backend modules)."""

HEAVY_OPTIONAL = ("matplotlib", "dask", "typer", "click", "pandas", "h5py", "nptdms",
                  "sounddevice", "jack")
"""Optional dependencies heavy enough to justify a function-local import of a module that
loads one of them at module level."""


def _top_level_nodes(nodes):
    """Import statements that run on import: module level, under ``if``/``try`` (not under
    ``if TYPE_CHECKING``)."""
    for n in nodes:
        if isinstance(n, (ast.Import, ast.ImportFrom)):
            yield n
        elif isinstance(n, ast.If):
            if not (isinstance(n.test, ast.Name) and n.test.id == "TYPE_CHECKING"):
                yield from _top_level_nodes(n.body)
                yield from _top_level_nodes(n.orelse)
        elif isinstance(n, ast.Try):
            yield from _top_level_nodes(n.body)
            yield from _top_level_nodes(n.orelse)
            yield from _top_level_nodes(n.finalbody)


def _split_imports(module: str, path: Path) -> tuple[set[str], set[str]]:
    """``(module-level, function-local)`` own modules ``module`` imports."""
    is_pkg = path.name == "__init__.py"
    here = module.split(".") if is_pkg else module.split(".")[:-1]
    tree = ast.parse(path.read_text("utf-8"), filename=str(path))
    top = {id(n) for n in _top_level_nodes(tree.body)}
    out: tuple[set[str], set[str]] = (set(), set())
    for node in ast.walk(tree):
        if not isinstance(node, (ast.Import, ast.ImportFrom)):
            continue
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            base = here[: len(here) - node.level + 1] if node.level else []
            mod = ".".join(base + ([node.module] if node.module else [])) if node.level \
                else (node.module or "")
            names = [f"{mod}.{a.name}" for a in node.names]
        for n in names:
            if n == PACKAGE or n.startswith(PACKAGE + "."):
                target = _resolve(n)
                if target != module:
                    out[0 if id(node) in top else 1].add(target)
    return out


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_cycle_finder_finds_a_planted_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_module_level_import_cycle():
    graph = {m: _split_imports(m, p)[0] for m, p in MODULES.items()}
    assert _cycles(graph) == []


def _local_pairs() -> set[tuple[str, str]]:
    return {(m, t) for m, p in MODULES.items() for t in _split_imports(m, p)[1]}


def test_split_imports_tells_module_level_from_function_local(tmp_path):
    # the oracle's oracle: one import of each kind the package uses
    src = tmp_path / "m.py"
    src.write_text(
        "from typing import TYPE_CHECKING\n"
        "from piezoavc.errors import require\n"
        "try:\n"
        "    from piezoavc.materials import PZT5H\n"
        "except ImportError:\n"
        "    pass\n"
        "if TYPE_CHECKING:\n"
        "    from piezoavc.control.base import Design\n"
        "def f():\n"
        "    from piezoavc.export import dataframe\n")
    top, local = _split_imports("piezoavc.simulation.m", src)
    assert top == {"piezoavc.errors", "piezoavc.materials"}
    assert local == {"piezoavc.control.base", "piezoavc.export"}


CLI = "piezoavc.cli"
"""The command line imports each command's modules inside the command (its start-up), as
:func:`test_the_cli_starts_without_the_numerics` holds it to; every other module imports
the package's own modules at module level."""

CLI_LIGHT = ("numba", "scipy", "pydantic", "matplotlib", "pandas", "dask")
"""What ``import piezoavc.cli`` must not load: ``piezoavc --help`` and a mistyped option
answer in a fraction of a second (with its commands' imports hoisted, ``--help`` took
2.2-2.9 s against 0.4-0.7 s, 2026-12-22, load 3)."""


def test_the_cli_starts_without_the_numerics():
    code = f"import sys, {CLI}; print([m for m in {CLI_LIGHT!r} if m in sys.modules])"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]", f"import {CLI} loads {out}: import them inside the command"


def test_function_local_own_imports_are_listed_with_their_reason():
    found = {pair for pair in _local_pairs() if pair[0] != CLI}
    unlisted = sorted(found - set(LOCAL_IMPORTS))
    assert not unlisted, (
        "function-local imports of the package's own modules (import them at module level; "
        "the layer order has no cycle), or list the pair in LOCAL_IMPORTS with its reason: "
        + ", ".join(map(str, unlisted)))
    stale = sorted(set(LOCAL_IMPORTS) - found)
    assert not stale, f"remove these entries from LOCAL_IMPORTS: {stale}"
    heavy = {}
    for pair, reason in LOCAL_IMPORTS.items():
        if reason == "FORWARDING":
            assert pair in FORWARDING, f"{pair}: reason FORWARDING but not in FORWARDING"
            continue
        prefix = "heavy optional dependency: "
        assert reason.startswith(prefix) and reason[len(prefix):] in HEAVY_OPTIONAL, (
            f"{pair}: reason {reason!r} is neither 'FORWARDING' nor "
            f"'{prefix}NAME' with NAME in {HEAVY_OPTIONAL}")
        heavy[pair[1]] = reason[len(prefix):]
    for target, name in heavy.items():  # the named dependency is what the module pulls in
        code = f"import sys, {target}; print({name!r} in sys.modules)"
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             check=True).stdout.strip()
        assert out == "True", f"importing {target} does not load {name}"
