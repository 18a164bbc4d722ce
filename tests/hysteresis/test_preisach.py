"""Preisach engine: equivalence with independent oracles and the Preisach properties."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit
from oracles import (
    E_MAX,
    PAPER,
    demag_histories,
    history_points,
    linear_everett,
    memory_curve,
    relay_everett,
)

from piezoavc.hysteresis import PreisachModel, PreisachState
from piezoavc.hysteresis._kernels import preisach_step
from piezoavc.hysteresis.reference import RelayGridReference

STATES = ["demagnetized", "negative", "positive"]


def _inputs(nodes: np.ndarray, size: int):
    """Field sequences mixing exact grid nodes, repeats and values between nodes."""
    lo, hi = float(nodes[0]), float(nodes[-1])
    value = st.one_of(
        st.sampled_from([float(v) for v in nodes]),
        st.floats(lo, hi, allow_nan=False, allow_infinity=False),
    )
    return st.lists(value, min_size=1, max_size=size)


# ---------------------------------------------------------------- relay grid == brute force
@settings(max_examples=150)
@given(data=st.data(), state=st.sampled_from(STATES))
def test_fast_relay_equals_brute_force_reference(data, state, paper_nodes, paper_weights):
    seq = np.array(data.draw(_inputs(paper_nodes, 40)))
    model = PreisachModel.from_weights(paper_weights, -E_MAX, E_MAX, interpolation="none")
    model.reset(state)
    ref = RelayGridReference(paper_nodes, paper_weights, state)
    expected = ref.run(seq)
    np.testing.assert_allclose(model.run(seq), expected, rtol=1e-12,
                               atol=1e-12 * np.abs(paper_weights).sum())


@pytest.mark.parametrize("state", STATES)
def test_fast_relay_equals_reference_long_random_walk(state, rng, paper_nodes, paper_weights):
    """5000 samples: random walk, jumps to nodes, sine sweeps -- all from each state."""
    walk = np.clip(np.cumsum(rng.normal(0, 2e4, 2000)), -E_MAX, E_MAX)
    nodes = rng.choice(paper_nodes, 1500)
    t = np.arange(1500) / 2500
    sine = E_MAX * np.sin(2 * np.pi * 150 * t) * np.linspace(0.2, 1.0, t.size)
    seq = np.concatenate([walk, nodes, sine])
    model = PreisachModel.from_weights(paper_weights, -E_MAX, E_MAX, interpolation="none")
    model.reset(state)
    ref = RelayGridReference(paper_nodes, paper_weights, state)
    np.testing.assert_allclose(model.run(seq), ref.run(seq), rtol=1e-12, atol=1e-15)


@settings(max_examples=100)
@given(data=st.data(), n=st.integers(2, 9), state=st.sampled_from(STATES),
       lo=st.floats(-5.0, -0.5), hi=st.floats(0.5, 5.0))
def test_fast_relay_equals_reference_arbitrary_signed_weights(data, n, state, lo, hi):
    """Arbitrary (also negative) weights on small, possibly asymmetric grids."""
    w = np.array(data.draw(st.lists(st.floats(-1, 1), min_size=n * n, max_size=n * n)))
    w = w.reshape(n, n)
    model = PreisachModel.from_weights(w, lo, hi, interpolation="none")
    model.reset(state)
    ref = RelayGridReference(model.nodes, w, state)
    seq = np.array(data.draw(_inputs(model.nodes, 30)))
    np.testing.assert_allclose(model.run(seq), ref.run(seq), rtol=1e-12, atol=1e-12)


# ---------------------------------------------------------------- linear mode == python oracle
@settings(max_examples=60)
@given(data=st.data(), state=st.sampled_from(STATES))
def test_linear_mode_equals_scipy_interpolated_memory_curve(data, state):
    model = PreisachModel.from_parameters(**PAPER, n=11, kappa=2.0, interpolation="linear")
    model.reset(state)
    f = linear_everett(model.everett_table, model.nodes)
    e_min = model.e_min
    if state == "demagnetized":
        starts = [history_points(e_min, h) for h in demag_histories(model.nodes)]
    elif state == "negative":
        starts = [[e_min]]
    else:
        starts = [history_points(e_min, [model.e_max])]
    seq = np.array(data.draw(_inputs(model.nodes, 30)))
    expected = memory_curve(f, model.saturation_polarization, starts, seq)
    np.testing.assert_allclose(model.run(seq), expected, rtol=1e-10, atol=1e-14)


def test_relay_mode_equals_python_memory_curve(rng, paper_nodes, paper_weights):
    """Second, independent route for the relay mode: explicit relay sums in F."""
    model = PreisachModel.from_weights(paper_weights, -E_MAX, E_MAX, interpolation="none")
    f = relay_everett(paper_weights, paper_nodes)
    starts = [history_points(-E_MAX, h) for h in demag_histories(paper_nodes)]
    seq = rng.uniform(-E_MAX, E_MAX, 200)
    np.testing.assert_allclose(model.run(seq),
                               memory_curve(f, model.saturation_polarization, starts, seq),
                               rtol=1e-12, atol=1e-15)


def test_linear_equals_relay_on_first_order_curves_at_nodes(paper_nodes, paper_weights):
    """Both modes share the Everett table: equal at nodes after a single reversal."""
    relay = PreisachModel.from_weights(paper_weights, -E_MAX, E_MAX, interpolation="none")
    lin = PreisachModel.from_weights(paper_weights, -E_MAX, E_MAX, interpolation="linear")
    for top in paper_nodes[10::7]:
        below = paper_nodes[paper_nodes < top][::-3]
        seq = np.concatenate([[top], below])
        relay.reset("negative")
        lin.reset("negative")
        np.testing.assert_allclose(lin.run(seq), relay.run(seq), rtol=1e-12, atol=1e-15)


def test_exact_table_converges_to_continuous_surface():
    """Linear interpolation of the exact Everett table -> the continuous model, O(delta^2)."""
    from piezoavc.hysteresis.weights import everett_exact

    def f_exact(a, b):
        return float(everett_exact(a, b, **PAPER, kappa=2.0))

    seq = np.array([2.1e5, -1.3e5, 1.7e5, -0.4e5, 0.9e5, -1.9e5, 0.33e5])
    pts0 = [-E_MAX]
    f_tot = f_exact(E_MAX, -E_MAX)
    expected = memory_curve(f_exact, f_tot, [pts0], seq)
    errors = []
    for n in (26, 51, 101):
        m = PreisachModel.from_parameters(**PAPER, n=n, kappa=2.0, table="exact",
                                          initial_state="negative")
        errors.append(np.max(np.abs(m.run(seq) - expected)))
    assert errors[2] < errors[1] < errors[0]
    assert errors[2] < 1e-3 * np.max(np.abs(expected))
    # second-order convergence (ratio ~4 per halving of delta)
    assert errors[1] / errors[2] > 2.5


# ---------------------------------------------------------------- Preisach properties
def _monotone_between(a: float, b: float, k: int) -> np.ndarray:
    return np.linspace(a, b, k + 1)[1:]


@settings(max_examples=40)
@given(
    hist=st.lists(st.floats(-0.9 * E_MAX, 0.9 * E_MAX), min_size=0, max_size=12),
    hist2=st.lists(st.floats(-0.9 * E_MAX, 0.9 * E_MAX), min_size=0, max_size=12),
    state=st.sampled_from(STATES),
    cont=st.lists(st.floats(-0.95 * E_MAX, 0.95 * E_MAX), min_size=1, max_size=10),
)
def test_wiping_out(paper_model, hist, hist2, state, cont):
    """After M > all past maxima and m < all past minima the past is forgotten."""
    big_max, big_min = 0.95 * E_MAX, -0.95 * E_MAX
    outs = []
    for h in (hist, hist2):
        paper_model.reset(state)
        paper_model.run(np.array([*h, big_max, big_min], dtype=float))
        outs.append(paper_model.run(np.array(cont)))
    np.testing.assert_allclose(outs[0], outs[1], rtol=1e-13, atol=1e-16)


@settings(max_examples=40)
@given(
    hist=st.lists(st.floats(-E_MAX, E_MAX), min_size=1, max_size=10),
    hist2=st.lists(st.floats(-E_MAX, E_MAX), min_size=1, max_size=10),
    e1=st.floats(-0.6 * E_MAX, 0.0),
    e2=st.floats(0.05 * E_MAX, 0.6 * E_MAX),
)
def test_congruency_of_minor_loops(paper_model, hist, hist2, e1, e2):
    """Minor loops between the same extrema are congruent whatever the past (Mayergoyz)."""
    cycle = np.concatenate([_monotone_between(e1, e2, 13), _monotone_between(e2, e1, 13)])
    loops = []
    for h in (hist, hist2):
        paper_model.reset("demagnetized")
        paper_model.run(np.array(h))
        paper_model.run(np.array([e1]))
        paper_model.run(np.tile(cycle, 2))  # settle onto the minor loop
        p0 = paper_model.run(np.array([e1]))[0]
        loops.append(paper_model.run(cycle) - p0)
    np.testing.assert_allclose(loops[0], loops[1], rtol=1e-9, atol=1e-12)


@settings(max_examples=40)
@given(
    ext=st.lists(st.floats(-E_MAX, E_MAX), min_size=2, max_size=12),
    k1=st.integers(1, 5),
    k2=st.integers(1, 9),
    state=st.sampled_from(STATES),
)
def test_rate_independence(paper_model, ext, k1, k2, state):
    """Resampling the same extrema sequence gives the same values at the extrema."""

    def resample(k: int) -> tuple[np.ndarray, np.ndarray]:
        pieces, idx = [], []
        prev = paper_model.state.current_input
        for v in ext:
            seg = _monotone_between(prev, v, k)
            pieces.append(seg)
            idx.append(sum(p.size for p in pieces) - 1)
            prev = v
        return np.concatenate(pieces), np.array(idx)

    values = []
    for k in (k1, k2):
        paper_model.reset(state)
        seq, idx = resample(k)
        values.append(paper_model.run(seq)[idx])
    np.testing.assert_allclose(values[0], values[1], rtol=1e-12, atol=1e-15)


@settings(max_examples=40)
@given(seq=st.lists(st.floats(-E_MAX, E_MAX), min_size=1, max_size=60),
       state=st.sampled_from(STATES))
def test_bounded_by_saturation(paper_model, seq, state):
    paper_model.reset(state)
    p = paper_model.run(np.array(seq))
    sat = paper_model.saturation_polarization
    assert np.all(np.abs(p) <= sat * (1 + 1e-12))


@settings(max_examples=40)
@given(start=st.lists(st.floats(-E_MAX, E_MAX), min_size=0, max_size=8),
       a=st.floats(-E_MAX, E_MAX), b=st.floats(-E_MAX, E_MAX), state=st.sampled_from(STATES))
def test_monotone_input_gives_monotone_output(paper_model, start, a, b, state):
    paper_model.reset(state)
    if start:
        paper_model.run(np.array(start))
    p = paper_model.run(np.linspace(a, b, 50))
    d = np.diff(p) * np.sign(b - a)
    assert np.all(d >= -1e-15)


def test_linear_mode_is_continuous_relay_mode_is_a_staircase():
    lin = PreisachModel.from_parameters(**PAPER, kappa=2.05, interpolation="linear")
    relay = PreisachModel.from_parameters(**PAPER, kappa=2.05, interpolation="none")
    e = np.linspace(-E_MAX, E_MAX, 20001)
    jumps = []
    for m in (lin, relay):
        m.reset("negative")
        jumps.append(np.max(np.abs(np.diff(m.run(e)))))
    # a step of 25 V/m moves the linear output by at most slope * 25 (no jumps) ...
    assert jumps[0] < 1e-2 * jumps[1]
    # ... while the relay output jumps at the nodes
    assert jumps[1] > 1e-5


# ---------------------------------------------------------------- streaming, state, batch
@pytest.mark.parametrize("state", STATES)
def test_streaming_equals_one_shot_bit_for_bit(paper_model, rng, state):
    e = np.clip(np.cumsum(rng.normal(0, 3e4, 3000)), -E_MAX, E_MAX)
    paper_model.reset(state)
    one = paper_model.run(e)
    paper_model.reset(state)
    cuts = np.sort(rng.choice(np.arange(1, e.size), 40, replace=False))
    chunks = np.concatenate([paper_model.run(c) for c in np.split(e, cuts)])
    paper_model.reset(state)
    steps = np.array([paper_model.step(v) for v in e[:500]])
    assert np.array_equal(one, chunks)
    assert np.array_equal(one[:500], steps)


def test_saved_and_restored_state_continues_identically(paper_model, rng, tmp_path):
    e = np.clip(np.cumsum(rng.normal(0, 3e4, 2000)), -E_MAX, E_MAX)
    paper_model.run(e[:1000])
    snap = paper_model.state
    snap.save(tmp_path / "state.npz")
    rest = paper_model.run(e[1000:])
    other = paper_model.copy()
    other.reset("positive")
    other.restore(PreisachState.load(tmp_path / "state.npz"))
    assert np.array_equal(other.run(e[1000:]), rest)
    paper_model.reset(snap)
    assert np.array_equal(paper_model.run(e[1000:]), rest)


def test_copy_is_independent(paper_model):
    paper_model.run(np.array([1e5, -5e4]))
    c = paper_model.copy()
    a = paper_model.run(np.array([2e5]))
    assert np.array_equal(c.run(np.array([2e5])), a)
    paper_model.run(np.array([-2e5]))
    assert c.state.current_input == 2e5


def test_batch_equals_independent_serial_runs(paper_model, rng):
    e = np.clip(np.cumsum(rng.normal(0, 3e4, (6, 700)), axis=1), -E_MAX, E_MAX)
    paper_model.run(np.array([1.2e5, -0.7e5]))
    before = paper_model.state
    batch = paper_model.run_batch(e)
    for r in range(e.shape[0]):
        m = paper_model.copy()
        m.restore(before)
        assert np.array_equal(batch[r], m.run(e[r]))
    assert paper_model.state.current_input == before.current_input


def test_memory_grows_beyond_initial_capacity(rng):
    """Nested reversals of decreasing amplitude need more memory than pre-allocated."""
    m = PreisachModel.from_parameters(**PAPER, n=11, kappa=2.0)
    amp = np.geomspace(E_MAX, 1.0, 400)
    seq = np.ravel(np.column_stack([amp, -amp * 0.999]))
    m.reset("negative")
    p = m.run(seq)
    f = linear_everett(m.everett_table, m.nodes)
    expected = memory_curve(f, m.saturation_polarization, [[m.e_min]], seq[:120])
    np.testing.assert_allclose(p[:120], expected, rtol=1e-10, atol=1e-14)
    batch = m.copy()
    batch.reset("negative")
    assert np.array_equal(batch.run_batch(seq[None, :])[0], p)


def test_demagnetized_state_is_neutral_and_symmetric(paper_model):
    paper_model.reset()
    assert paper_model.run(np.array([0.0]))[0] == pytest.approx(0.0, abs=1e-15)
    up = paper_model.run(np.array([1e5]))[0]
    paper_model.reset()
    down = paper_model.run(np.array([-1e5]))[0]
    assert up == pytest.approx(-down, rel=1e-12)


def test_kappa_scales_linearly():
    a = PreisachModel.from_parameters(**PAPER, kappa=1.0)
    b = PreisachModel.from_parameters(**PAPER, kappa=2.5)
    e = np.array([1e5, -2e5, 0.5e5])
    np.testing.assert_allclose(b.run(e), 2.5 * a.run(e), rtol=1e-13)


@settings(max_examples=60)
@given(data=st.data(), n=st.integers(2, 12), interp=st.sampled_from(["none", "linear"]))
def test_demagnetized_state_on_symmetric_grids_odd_and_even(data, n, interp):
    """Neutral anti-diagonal cells (and the (0, 0) relay on odd grids) against the oracles."""
    w = np.array(data.draw(st.lists(st.floats(0, 1), min_size=n * n, max_size=n * n)))
    w = w.reshape(n, n)
    model = PreisachModel.from_weights(w, -2.0, 2.0, interpolation=interp)
    seq = np.array(data.draw(_inputs(model.nodes, 25)))
    if interp == "none":
        expected = RelayGridReference(model.nodes, w, "demagnetized").run(seq)
    else:
        f = linear_everett(model.everett_table, model.nodes)
        starts = [history_points(-2.0, h) for h in demag_histories(model.nodes)]
        expected = memory_curve(f, model.saturation_polarization, starts, seq)
    np.testing.assert_allclose(model.run(seq), expected, rtol=1e-12, atol=1e-12)


@njit(cache=True)
def _step_loop(args, x, s, meta, e):
    """A caller's numba loop around the per-sample kernel (compiled once per session)."""
    mode, e_min, inv_delta, n, nodes, table, f_tot, npos, nneg, nmass, center = args
    out = np.empty(e.size)
    for k in range(e.size):
        out[k] = preisach_step(mode, e_min, inv_delta, n, nodes, table, f_tot, npos, nneg,
                               nmass, center, x, s, meta, e[k])
    return out


def test_per_sample_kernel_in_a_numba_loop_equals_run(paper_model, rng):
    """``preisach_step`` (for plants and controllers) == ``run``, bit for bit."""
    e = np.clip(np.cumsum(rng.normal(0, 3e4, 3000)), -E_MAX, E_MAX)
    paper_model.reset()
    paper_model.run(e[:10])
    x, s, meta = paper_model.kernel_state()
    got = _step_loop(paper_model.kernel_args(), x, s, meta, e[10:])
    assert np.array_equal(got, paper_model.run(e[10:]))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_input_is_rejected_naming_E(paper_model, bad):
    with pytest.raises(ValueError, match=r"E\[1\]"):
        paper_model.run(np.array([0.0, bad]))


@pytest.mark.parametrize("arr", [np.array([]), np.zeros((2, 3)), np.float64(1.0)])
def test_wrong_shape_is_rejected_naming_E(paper_model, arr):
    with pytest.raises(ValueError, match="E"):
        paper_model.run(arr)


def test_out_of_range_raises_or_clips_with_warning(paper_model):
    from piezoavc.hysteresis import PreisachRangeWarning

    with pytest.raises(ValueError, match="allowed"):
        paper_model.run(np.array([3e5]))
    paper_model.reset()
    with pytest.warns(PreisachRangeWarning):
        p = paper_model.run(np.array([3e5]), clip=True)
    paper_model.reset()
    assert p[0] == paper_model.run(np.array([E_MAX]))[0]


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        (dict(n=1), "n"),
        (dict(e_min=1.0, e_max=1.0), "e_min"),
        (dict(e_min=np.nan), "e_min"),
        (dict(c=1.5), "c"),
        (dict(p_max=-1.0), "p_max"),
        (dict(chi=0.0), "chi"),
        (dict(kappa=np.inf), "kappa"),
        (dict(normalisation="bogus"), "normalisation"),
        (dict(interpolation="cubic"), "interpolation"),
    ],
)
def test_bad_model_parameters_name_the_parameter(kwargs, name):
    args = dict(PAPER, e_min=-E_MAX, e_max=E_MAX, n=51)
    args.update(kwargs)
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        PreisachModel.from_parameters(**args)


def test_non_finite_weights_are_rejected():
    w = np.ones((3, 3))
    w[2, 1] = np.nan
    with pytest.raises(ValueError, match="mu"):
        PreisachModel.from_weights(w, -1.0, 1.0)


def test_reset_with_history_sets_an_arbitrary_memory(paper_model, rng):
    hist = rng.uniform(-E_MAX, E_MAX, 30)
    e = rng.uniform(-E_MAX, E_MAX, 50)
    paper_model.reset("positive", history=hist)
    a = paper_model.run(e)
    paper_model.reset("positive")
    paper_model.run(hist)
    assert np.array_equal(paper_model.run(e), a)
    with pytest.raises(ValueError, match="history"):
        paper_model.reset(history=np.array([np.nan]))


def test_everett_method_matches_relay_sum_and_interpolation(paper_nodes, paper_weights, rng):
    relay = PreisachModel.from_weights(paper_weights, -E_MAX, E_MAX, interpolation="none")
    lin = PreisachModel.from_weights(paper_weights, -E_MAX, E_MAX, interpolation="linear")
    a = rng.uniform(-E_MAX, E_MAX, 40)
    b = rng.uniform(-E_MAX, E_MAX, 40)
    f_relay = relay_everett(paper_weights, paper_nodes)
    f_lin = linear_everett(lin.everett_table, paper_nodes)
    pairs = list(zip(a, b, strict=True))
    np.testing.assert_allclose(relay.everett(a, b), [f_relay(x, y) for x, y in pairs],
                               rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(lin.everett(a, b), [f_lin(x, y) for x, y in pairs],
                               rtol=1e-10, atol=1e-18)
    assert relay.everett(a[:, None], b[None, :]).shape == (40, 40)
