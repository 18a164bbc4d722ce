"""Kernels compiled without NRT reference counting never leave an allocation behind (issue 24).

A kernel compiled with :data:`piezoavc._numba.NO_REFCOUNT` must not allocate: nothing would
release what it allocates, and a freed array it still referenced would be a use-after-free
(once, a process printed ``double free or corruption`` at exit).  Oracle: numba's own NRT
allocation counters (``rtsys.get_allocation_stats()``, ``NUMBA_NRT_STATS=1``), which count
every NRT allocation and release.

The kernels are found, not listed: every numba dispatcher of a ``piezoavc`` module that
mentions ``NO_REFCOUNT`` whose target options say ``_nrt=False``.  A stress drive (Preisach
runs with thousands of reversals that grow the memory, the per-sample step, the exact
Everett table, the closed loops of A1, A2, H and INV on the loop plant and of A1, H on the
virtual rig) runs once to compile, then again with every such kernel that Python calls
recorded (arguments copied); each recorded call is replayed alone between two readings of
the counters.  A kernel only ever called from other compiled code is covered through its
callers (the names their code refers to); a kernel that the drive reaches neither way fails
the coverage test (extend :func:`_drive`).

The debug run is a subprocess (``NUMBA_DEBUG_NRT`` is read at numba's import); the stress
runs in the test process when numba can switch its counters on there (else in a subprocess
with ``NUMBA_NRT_STATS=1``), so it costs no second compile of the kernels.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest


def _package_root() -> Path:
    """The directory holding the ``piezoavc`` package this test imports (src/ or an install)."""
    import piezoavc

    return Path(piezoavc.__file__).resolve().parents[1]


_BUILT: list = []


def _loops() -> list:
    """``(plant, controller)`` pairs of the drive, built once (path identification is slow)."""
    if _BUILT:
        return _BUILT
    from piezoavc.actuator import StackActuator
    from piezoavc.actuator.plant import Plant as StackPlant
    from piezoavc.control.base import get_controller
    from piezoavc.control.fxlms import FxLMSParams
    from piezoavc.control.inverse import InversePreisach, InversePreisachFxLMS
    from piezoavc.control.tunings import rig_tunings
    from piezoavc.simulation.plant import DisturbedPlant, Plant, make_design
    from piezoavc.simulation.rig import Rig, RigParams, rig_controller, rig_scenario
    from piezoavc.simulation.scenario import Scenario

    plant = DisturbedPlant(Plant.paper(), f0=130.0, x0=8e-7)
    design = make_design(plant, Scenario(f0=130.0), seed=0)
    for name in ("A1", "A2", "H"):  # INV runs compiled on the rig only (below)
        _BUILT.append((plant, get_controller(name)(design)))
    params = RigParams(f0=190.0, fs=6000.0, oversampling=8)
    rig = Rig(params, seed=2)
    a1 = rig_controller("A1", Rig(params, seed=1), seed=1)
    inv = InversePreisach(StackPlant(StackActuator.paper(kappa=params.kappa), fs=params.fs),
                          amp_gain=params.g_amp, u_limit=params.u_max_stack)
    inv_fx = InversePreisachFxLMS(a1.h, FxLMSParams(n_taps=a1.params.n_taps, mu=a1.params.mu,
                                                    u_max=inv.u_limit / inv.amp_gain),
                                  inverse=inv, fs=params.fs)
    rig_h = get_controller("H")(make_design(rig, rig_scenario(params),
                                            path=a1.info["secondary_path"]),
                                **rig_tunings("H", params))
    _BUILT.extend([(rig, a1), (rig, rig_h), (rig, inv_fx)])
    _BUILT.append((StackPlant(StackActuator.paper(), fs=4000.0), None))
    return _BUILT


def _drive() -> None:
    """The stress drive (see the module notes); short runs at off-paper operating points."""
    import numpy as np

    from piezoavc.hysteresis import PreisachModel
    from piezoavc.hysteresis._exact_table import exact_table
    from piezoavc.hysteresis.weights import grid_nodes
    from piezoavc.simulation.runner import ClosedLoop

    rng = np.random.default_rng(24)
    k = np.arange(6000)
    # a contracting oscillation (about 3000 nested extrema: the memory grows past a block)
    # followed by a random walk (reversals and wipe-outs everywhere)
    E = 1.9e5 * np.cos(np.pi * k) * (1.0 - k / 6000.0) ** 2
    E = np.concatenate([E, np.clip(np.cumsum(rng.normal(0.0, 2e4, 4000)), -1.9e5, 1.9e5)])
    for interp in ("linear", "none"):
        m = PreisachModel.from_parameters(0.04, 3e-8, 2.7e4, 0.6, -2e5, 2e5, 31,
                                          interpolation=interp)
        m.run(E)
        for v in E[:300]:
            m.step(float(v))
    exact_table(grid_nodes(-2e5, 2e5, 41), p_max=0.04, chi=3e-8, e0=2.7e4, c=0.6, kernel=True)
    _drive_families(np.clip(E / 1.9e5 * 110.0, -110.0, 110.0))
    _drive_platform()
    for plant, ctrl in _loops():
        if ctrl is None:  # the open-loop stack plant: its whole-run kernel
            plant.run(60.0 * np.sin(2 * np.pi * 170.0 * np.arange(3000) / 4000.0))
        else:
            ClosedLoop(plant.copy(), ctrl.copy()).run(1200, compiled=True)


def _drive_platform() -> None:
    """The platform on three stacks (docs/platform.md), where this tree has it: its plant
    alone and the multichannel closed loops (A1, the decentralised baseline, A2's generators
    and INV's inverses), short and off the paper's point."""
    try:
        from piezoavc.simulation.platform import simulate_platform
    except ImportError:
        return
    for name in ("A1", "decentralised", "A2", "INV"):
        simulate_platform(name, f0=130.0, fs=4000.0, seconds=0.3, path_samples=4000,
                          measure_s=0.1, refine=False, seed=3)
    try:  # the multichannel H's loop: an identification and Gauss-Newton steps
        import numpy as np

        from piezoavc.actuator.platform import Platform
        from piezoavc.control.harmonic import make_multi_h
        from piezoavc.control.multichannel import run_closed_loop
    except ImportError:
        return
    plant = Platform(fs=4000.0, f0=130.0, seed=3)
    h = make_multi_h(3, 3, f0=130.0, fs=4000.0, n_harmonics=1, u_max=plant.u_max,
                     reidentify_every=2)
    run_closed_loop(plant, h, np.zeros(8000))
    assert h.n_updates >= 2


def _drive_families(u) -> None:
    """The other hysteresis families (docs §16), where this tree has them: each model's
    ``run`` and ``step``, and its per-sample kernel called as a user's loop would."""
    try:
        from piezoavc.hysteresis import bouc_wen, duhem
        from piezoavc.hysteresis import prandtl_ishlinskii as pi
    except ImportError:
        return
    r = [0.0, 5.0, 13.0, 22.0, 36.0]  # V
    w = [1.5e-7, 0.8e-7, 0.5e-7, -0.1e-7, 0.3e-7]  # m/V
    models = [
        (pi.PIModel(r, w), pi.pi_step),
        (pi.ModifiedPIModel(r, w, [-2.5e-6, 0.0, 1.8e-6], [0.2, 1.0, 0.3]), pi.mpi_step),
        (bouc_wen.BoucWenModel(d=1.2e-7, alpha=0.37, beta=0.012, gamma=0.004),
         bouc_wen.bouc_wen_step),
        (duhem.ColemanHodgdonModel(alpha=0.021, a=1.4e-7, b=0.7e-7), duhem.coleman_hodgdon_step),
    ]
    try:  # rate dependence and creep (docs §16.10, §16.11), where this tree has them
        from piezoavc.hysteresis import creep, rate
    except ImportError:
        pass
    else:
        models += [
            (rate.RateDependentPIModel(r, w, *rate.second_order_filter(700.0, 0.15, 5000.0)),
             rate.rate_pi_step),
            (creep.CreepOperator([0.02, 0.7, 9.0], [2e-9, 1e-9, 3e-9], fs=5000.0),
             creep.creep_step),
        ]
        both = creep.HysteresisWithCreep(pi.PIModel(r, w),  # pi_creep_run
                                         creep.CreepOperator([0.3], [2e-9], fs=5000.0))
        both.run(u)
    for m, step in models:
        m.run(u)
        for v in u[:200]:
            m.step(float(v))
        for v in u[:50]:
            step(m.params, m.kernel_state(), float(v))


def _no_refcount_kernels() -> dict[str, object]:
    """``{qualified name: dispatcher}`` of every kernel compiled with ``_nrt=False``."""
    import importlib

    from numba.core.dispatcher import Dispatcher

    entries: dict[int, list[tuple[str, str, object]]] = {}
    root = _package_root()
    for path in sorted((root / "piezoavc").rglob("*.py")):
        if "NO_REFCOUNT" not in path.read_text():
            continue
        name = ".".join(path.relative_to(root).with_suffix("").parts)
        for attr, obj in vars(importlib.import_module(name)).items():
            if isinstance(obj, Dispatcher) and obj.targetoptions.get("_nrt") is False:
                entries.setdefault(id(obj), []).append((name, attr, obj))
    found: dict[str, object] = {}
    for seen in entries.values():  # one name per kernel: where it is defined, if found there
        name, attr, obj = next((e for e in seen if e[0] == e[2].py_func.__module__), seen[0])
        found[f"{name}.{attr}"] = obj
    return found


def _callees(disp, kernels: dict[str, object]) -> set[str]:
    """Names of the kernels ``disp``'s code refers to (globals, and attributes of modules)."""
    import types

    code = disp.py_func.__code__
    names = set(code.co_names)
    for const in code.co_consts:  # nested code (comprehensions) is rare in kernels
        if isinstance(const, types.CodeType):
            names |= set(const.co_names)
    g = disp.py_func.__globals__
    targets = {id(g[nm]) for nm in names if nm in g}
    for nm in names:
        if isinstance(g.get(nm), types.ModuleType):
            targets |= {id(getattr(g[nm], a)) for a in names if hasattr(g[nm], a)}
    return {q for q, d in kernels.items() if id(d) in targets}


def _stress() -> dict:
    """Discover, drive twice (compile, then record), replay each recorded call alone."""
    import copy
    import gc
    import sys as _sys
    import time

    import numpy as np
    from numba.core.runtime import rtsys

    t0 = time.perf_counter()
    kernels = _no_refcount_kernels()
    _drive()  # compile / load everything first: the callers never see a recorder
    t1 = time.perf_counter()
    calls: dict[str, list] = {q: [] for q in kernels}

    class Recorder:
        """Stands in for a kernel at its module attribute: records, then calls it."""

        def __init__(self, q, disp):
            self._q, self._d = q, disp

        def __call__(self, *args):
            if len(calls[self._q]) < 3:
                calls[self._q].append([a.copy() if isinstance(a, np.ndarray)
                                       else copy.copy(a) for a in args])
            return self._d(*args)

        def __getattr__(self, attr):  # py_func, signatures ...
            return getattr(self._d, attr)

    patched = []
    try:
        for q, disp in kernels.items():
            for mod in list(_sys.modules.values()):
                if getattr(mod, "__name__", "").startswith("piezoavc"):
                    for attr, obj in list(vars(mod).items()):
                        if obj is disp:
                            setattr(mod, attr, Recorder(q, disp))
                            patched.append((mod, attr, disp))
        _drive()
    finally:
        for mod, attr, disp in patched:
            setattr(mod, attr, disp)

    def stats():
        st = rtsys.get_allocation_stats()
        return np.array([st.alloc, st.free, st.mi_alloc, st.mi_free], dtype=np.int64)

    t2 = time.perf_counter()
    gc.collect()
    gc.disable()  # the replays create no cycles; a collection per call costs 0.1 s here
    replay: dict[str, dict] = {}
    try:
        for q, recorded in calls.items():
            for args in recorded:
                s0 = stats()
                result = kernels[q](*args)
                del result  # scalars or a tuple of them: a no-refcount kernel returns no array
                d = stats() - s0
                r = replay.setdefault(q, dict.fromkeys(("calls", "alloc", "free", "mi_alloc",
                                                        "mi_free"), 0))
                r["calls"] += 1
                for key, v in zip(("alloc", "free", "mi_alloc", "mi_free"), d.tolist(),
                                  strict=True):
                    r[key] += v
    finally:
        gc.enable()
    covered = set(replay)
    frontier = list(covered)
    while frontier:
        for c in _callees(kernels[frontier.pop()], kernels):
            if c not in covered:
                covered.add(c)
                frontier.append(c)
    return {"kernels": sorted(kernels), "replay": replay, "covered": sorted(covered),
            "seconds": [t1 - t0, t2 - t1, time.perf_counter() - t2]}


def _child_stress(out: str) -> None:
    Path(out).write_text(json.dumps(_stress()))


def _child_debug(out: str) -> None:
    """A representative closed loop (H on the loop plant: its Gauss-Newton step allocates
    and frees inside the no-refcount loop) under the NRT debug checks."""
    import gc

    from numba.core import config
    from numba.core.runtime import rtsys

    from piezoavc.control.base import get_controller
    from piezoavc.simulation.plant import DisturbedPlant, Plant, make_design
    from piezoavc.simulation.runner import ClosedLoop
    from piezoavc.simulation.scenario import Scenario

    plant = DisturbedPlant(Plant.paper(), f0=170.0, x0=6e-7)
    ctrl = get_controller("H")(make_design(plant, Scenario(f0=170.0), seed=1))
    loop = ClosedLoop(plant, ctrl)
    loop.run(200, compiled=True)
    gc.collect()
    s0 = rtsys.get_allocation_stats()
    u, e = loop.run(4000, compiled=True)
    del u, e
    gc.collect()
    s1 = rtsys.get_allocation_stats()
    Path(out).write_text(json.dumps({
        "debug": int(config.DEBUG_NRT), "stats": int(config.NRT_STATS),
        "alloc": s1.alloc - s0.alloc, "free": s1.free - s0.free,
        "mi_alloc": s1.mi_alloc - s0.mi_alloc, "mi_free": s1.mi_free - s0.mi_free}))


def _run_child(mode: str, tmp_path: Path, **env: str) -> dict:
    from piezoavc._numba import NO_REFCOUNT

    if not NO_REFCOUNT:
        pytest.skip("this numba has no _nrt target option: every kernel counts references")
    out = tmp_path / f"{mode}.json"
    # the child imports the package this process imports (its compiled-kernel cache too)
    path = os.pathsep.join(p for p in (str(_package_root()), os.environ.get("PYTHONPATH"))
                           if p)
    full_env = {**os.environ, "PYTHONPATH": path, "NUMBA_NRT_STATS": "1", **env}
    proc = subprocess.run([sys.executable, __file__, mode, str(out)], env=full_env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads(out.read_text())
    # NUMBA_DEBUG_NRT prints every reference-count operation of the runtime (stdout)
    result["debug_lines"] = proc.stdout.count("*** NRT_")
    return result


@pytest.fixture(scope="module")
def stress(tmp_path_factory):
    """In this process if numba can switch its counters on here (no second compile of the
    kernels this worker has), else in a subprocess with ``NUMBA_NRT_STATS=1``."""
    from piezoavc._numba import NO_REFCOUNT

    if not NO_REFCOUNT:
        pytest.skip("this numba has no _nrt target option: every kernel counts references")
    try:
        from numba.core.runtime import _nrt_python as nrt

        was_on = nrt.memsys_stats_enabled()
        nrt.memsys_enable_stats()
    except (ImportError, AttributeError):
        return _run_child("stress", tmp_path_factory.mktemp("nrt"))
    try:
        return _stress()
    finally:
        if not was_on:
            nrt.memsys_disable_stats()


def test_every_no_refcount_kernel_is_driven(stress):
    assert len(stress["kernels"]) >= 10  # the discovery works (the package has ~25)
    missing = sorted(set(stress["kernels"]) - set(stress["covered"]))
    assert not missing, f"no-refcount kernels the stress drive does not reach: {missing}"


def test_no_refcount_kernels_leave_no_allocation(stress):
    assert stress["replay"], "no kernel call recorded"
    leaks = {q: r for q, r in stress["replay"].items()
             if r["alloc"] != r["free"] or r["mi_alloc"] != r["mi_free"]}
    assert not leaks, f"net NRT allocations in no-refcount kernels: {leaks}"


def test_the_counters_see_a_leaking_no_refcount_kernel():
    # the oracle can fail: an array made by a refcounted callee is never released by a
    # caller compiled without reference counting
    import numpy as np
    from numba import njit

    from piezoavc._numba import NO_REFCOUNT

    try:
        from numba.core.runtime import _nrt_python as nrt
        from numba.core.runtime import rtsys
    except ImportError:
        pytest.skip("numba's counters cannot be switched on in this process")
    if not NO_REFCOUNT or not hasattr(nrt, "memsys_enable_stats"):
        pytest.skip("numba's counters cannot be switched on in this process")

    @njit(_nrt=True)  # as H's Gauss-Newton step is compiled
    def make(n):
        return np.zeros(n)

    @njit(**NO_REFCOUNT)
    def leaky(x):
        return make(x.shape[0])[0] + x[0]

    x = np.ones(3)
    leaky(x)
    was_on = nrt.memsys_stats_enabled()
    nrt.memsys_enable_stats()
    try:
        s0 = rtsys.get_allocation_stats()
        leaky(x)
        s1 = rtsys.get_allocation_stats()
    finally:
        if not was_on:
            nrt.memsys_disable_stats()
    assert s1.alloc - s0.alloc == 1 and s1.free - s0.free == 0


def test_closed_loop_balances_under_the_nrt_debug_checks(stress, tmp_path):
    # after the stress drive (``stress``): its kernels are in numba's cache, so the child
    # loads them instead of compiling them again (the debug checks live in the runtime)
    r = _run_child("debug", tmp_path, NUMBA_DEBUG_NRT="1")
    assert r["debug"] == 1 and r["stats"] == 1
    assert r["debug_lines"] > 0  # the debug runtime was live
    assert r["alloc"] > 0  # the loop does allocate (H's Gauss-Newton step) ...
    assert r["alloc"] == r["free"] and r["mi_alloc"] == r["mi_free"], r


if __name__ == "__main__":
    {"stress": _child_stress, "debug": _child_debug}[sys.argv[1]](sys.argv[2])
