"""The rig kernel compiled without reference counting gives the same output bit for bit.

Oracle: the same kernel body compiled the ordinary way (``numba.njit`` with reference
counting, as the rig kernel was before issue 10), run on identical copies of a rig's arrays.
Only the compilation differs, so any difference would be a miscompilation or a kernel that
relies on reference counting (an allocation or a rebinding the no-refcount build gets wrong).
"""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from piezoavc.simulation import _rig_kernels as RK
from piezoavc.simulation.rig import Rig, RigParams


@pytest.fixture(scope="module")
def refcounted_core():
    return njit(RK._rig_core.py_func)  # default options: reference counting on


def _kernel_inputs(rig, u):
    noise = rig._noise_block(u.size)
    arrays = (rig.pf, rig.ip, rig._dr, rig._aa, *rig._sargs, rig.px, rig.pS, rig.pmeta,
              rig.y, rig.z, rig.s)
    return [a.copy() if isinstance(a, np.ndarray) else a for a in arrays], noise


def _run(core, rig, u):
    args, noise = _kernel_inputs(rig, u)
    ny, nd = rig.y.size, rig.z.size
    e, v = np.empty(u.size), np.empty(u.size)
    scratch = [np.empty(ny) for _ in range(5)] + [np.empty(nd)]
    status, k = core(*args, u, e, v, noise, 0, *scratch)
    state = args[-6:]  # px, pS, pmeta, y, z, s after the run
    return status, k, e, v, state


@pytest.mark.parametrize("linear", [False, True])
def test_no_refcount_build_equals_refcounted_build(refcounted_core, rng, linear):
    rig = Rig(RigParams(oversampling=16, linear_stack=linear), seed=3)
    n = 1500
    u = 0.2 * np.sin(2 * np.pi * 150 * np.arange(n) / 2500 + 0.4) + 0.02 * rng.standard_normal(n)
    got = _run(RK._rig_core, rig.copy(), u)
    ref = _run(refcounted_core, rig.copy(), u)
    assert got[0] == ref[0] == RK.ST_DONE and got[1] == ref[1] == n
    assert np.any(got[2] != 0.0)
    assert np.array_equal(got[2], ref[2]) and np.array_equal(got[3], ref[3])
    for a, b in zip(got[4], ref[4], strict=True):
        assert np.array_equal(a, b)


def test_rig_run_is_the_no_refcount_core(rng):
    # the public entry (used by Rig.run and Rig.step) gives what the core gives
    rig = Rig(RigParams(oversampling=16), seed=5)
    u = 0.1 * rng.standard_normal(400)
    core = _run(RK._rig_core, rig.copy(), u)
    assert np.array_equal(rig.run(u), core[2])
