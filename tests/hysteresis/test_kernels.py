"""The public per-sample kernel and the fast ``PreisachModel.step``: equal to ``run``.

Oracle: :meth:`PreisachModel.run` (itself tested against the brute-force relay grid and an
independent memory-curve sum in ``test_preisach.py``); equality is bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit
from oracles import E_MAX, PAPER

from piezoavc.hysteresis import PreisachModel, kernels

STATES = ["demagnetized", "negative", "positive"]


@njit(cache=True)
def user_loop(params, table, state, E, out):
    """A user's loop, compiled with plain ``njit`` (no package-private numba options)."""
    for k in range(E.shape[0]):
        out[k] = kernels.preisach_step(params, table, state, E[k])


def walk(rng, n):
    return np.clip(np.cumsum(rng.normal(0, 3e4, n)), -E_MAX, E_MAX)


def nested(n):
    """Reversals of decreasing amplitude: every sample stores a new extremum."""
    amp = np.geomspace(E_MAX, 1.0, n // 2)
    return np.ravel(np.column_stack([amp, -amp * 0.999]))


@pytest.mark.parametrize("state", STATES)
def test_plain_njit_user_loop_equals_run_bit_for_bit(paper_model, rng, state):
    e = walk(rng, 4000)
    paper_model.reset(state)
    paper_model.run(e[:7])  # start from an arbitrary memory
    params, table = kernels.params_of(paper_model)
    st = kernels.state_of(paper_model, capacity=64)
    out = np.empty(e.size - 7)
    user_loop(params, table, st, e[7:], out)
    assert np.array_equal(out, paper_model.run(e[7:]))
    # and the model continues from the loop's final state
    after = paper_model.run(e[:500])
    kernels.restore(paper_model, st)
    assert np.array_equal(paper_model.run(e[:500]), after)


def test_out_of_range_is_clipped_like_run_with_clip(paper_model, rng):
    e = 1.6 * walk(rng, 1000)
    params, table = kernels.params_of(paper_model)
    paper_model.reset()
    st = kernels.state_of(paper_model, capacity=64)
    out = np.empty(e.size)
    user_loop(params, table, st, e, out)
    with pytest.warns(UserWarning):
        ref = paper_model.run(e, clip=True)
    assert np.any(np.abs(e) > E_MAX) and np.array_equal(out, ref)


def test_nan_input_and_a_full_memory_return_nan_and_leave_the_state(paper_model):
    params, table = kernels.params_of(paper_model)
    paper_model.reset("negative")
    st = kernels.state_of(paper_model, capacity=8)
    before = st.copy()
    assert np.isnan(kernels.preisach_step(params, table, st, np.nan))
    assert np.array_equal(st, before)
    seq = nested(40)
    got = np.array([kernels.preisach_step(params, table, st, v) for v in seq])
    full = int(np.argmax(np.isnan(got)))
    assert 0 < full < seq.size and np.all(np.isnan(got[full:]))  # stopped, never overwritten
    st = kernels.grow(st, 64)
    rest = np.empty(seq.size - full)
    user_loop(params, table, st, seq[full:], rest)
    assert np.array_equal(np.concatenate([got[:full], rest]), paper_model.run(seq))


@pytest.mark.parametrize("kind", [float, np.float64, int])
def test_fast_step_equals_run_for_python_and_numpy_scalars(paper_model, rng, kind):
    e = walk(rng, 600)
    e = np.round(e) if kind is int else e
    paper_model.reset()
    steps = np.array([paper_model.step(kind(v)) for v in e])
    paper_model.reset()
    assert np.array_equal(steps, paper_model.run(e))


def test_fast_step_grows_a_full_memory(rng):
    m = PreisachModel.from_parameters(**PAPER, n=11, kappa=2.0)
    seq = nested(3000)  # more extrema than the pre-allocated memory holds
    m.reset("negative")
    steps = np.array([m.step(float(v)) for v in seq])
    m.reset("negative")
    assert np.array_equal(steps, m.run(seq))


def test_fast_step_still_checks_its_input(paper_model):
    with pytest.raises(ValueError, match="allowed"):
        paper_model.step(2 * E_MAX)
    with pytest.raises(ValueError, match=r"e\[0\]"):
        paper_model.step(float("nan"))
    paper_model.reset()
    with pytest.warns(UserWarning):
        p = paper_model.step(2 * E_MAX, clip=True)
    paper_model.reset()
    assert p == paper_model.step(E_MAX)


def test_copy_and_growth_keep_the_single_state_array_consistent(paper_model, rng):
    e = walk(rng, 800)
    paper_model.reset()
    paper_model.run(e[:100])
    twin = paper_model.copy()
    grown = paper_model.copy()
    grown._ensure_capacity(10 * grown._cap)  # new storage, views re-made, state kept
    a = [paper_model.step(float(v)) for v in e[100:]]
    assert np.array_equal([twin.step(float(v)) for v in e[100:]], a)  # independent copy
    assert np.array_equal([grown.step(float(v)) for v in e[100:]], a)


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_deepcopy_and_pickle_keep_step_and_run_on_one_state(paper_model, rng, how):
    import copy
    import pickle

    e = walk(rng, 600)
    paper_model.reset()
    paper_model.run(e[:50])
    twin = copy.deepcopy(paper_model) if how == "deepcopy" else pickle.loads(
        pickle.dumps(paper_model))
    # alternate the fast step (whole state array) and run (its views): one memory
    a = [paper_model.step(float(v)) if k % 2 else paper_model.run(np.array([v]))[0]
         for k, v in enumerate(e[50:])]
    b = [twin.step(float(v)) if k % 2 else twin.run(np.array([v]))[0]
         for k, v in enumerate(e[50:])]
    assert np.array_equal(a, b)
    paper_model.reset()
    assert np.array_equal(a, paper_model.run(e)[50:])
