"""``ControllerState`` round trip: a restored controller continues exactly where it was.

Oracle: the controller itself.  A controller runs ``N1`` samples in closed loop with the
continuous paper plant; its ``state`` is taken; it runs ``N2`` more samples, whose inputs
(reference ``x`` and previous error ``e_prev``) are recorded.  A freshly *constructed*
controller (nothing shared with the first) restored from the snapshot, and the first
controller rewound to it, must give the same ``N2`` commands bit for bit when replayed the
same inputs.  Taking the snapshot before the ``N2`` run also checks that it is a copy (a view
of the live arrays would restore the later state).  ``N1`` falls inside a block, after the
FxLMS window filled and during H's iterations, so half-finished accumulators are part of
the state.

Every controller is covered: A1, A2 (with its harmonic generator's plant state), H (block and
continuous oscillator) and INV; a frozen snapshot restores frozen, and the state of an A2
whose generator memory grew restores into a freshly built A2.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from piezoavc.control.base import ControllerState
from piezoavc.control.fxlms import FxLMS, FxLMSParams
from piezoavc.control.harmonic import HarmonicController, HarmonicParams
from piezoavc.control.inverse import InversePreisach, InversePreisachFxLMS
from piezoavc.simulation.plant import Plant, base_motion, initial_history

F0, FS, X0 = 150.0, 2500.0, 1e-6
N1, N2 = 1537, 2500


def build_a1():
    return FxLMS(Plant.paper().linear_fir(100), FxLMSParams(n_taps=128, mu=0.05, leak=0.0),
                 name="A1")


def build_a2():
    plant = Plant.paper()
    w0 = 2 * math.pi * F0
    slope = plant.linear_gain()
    return FxLMS(np.array([0.0, -w0**2 * slope]), FxLMSParams(n_taps=128, mu=0.05),
                 generator=Plant.paper(), generator_gain=36.0 / (w0**2 * X0),
                 generator_scale=-X0 / (slope * 36.0), name="A2")


def build_h():
    return HarmonicController(HarmonicParams(n_harmonics=3, n_error=3, alpha=1.0,
                                             reidentify_every=10, f0=F0, fs=FS))


def build_h_continuous():
    return HarmonicController(HarmonicParams(n_harmonics=2, n_error=3, f0=F0, fs=FS,
                                             oscillator="continuous", block=37,
                                             reidentify_every=3))


def build_inv():
    return InversePreisachFxLMS(Plant.paper().linear_fir(100),
                                FxLMSParams(n_taps=128, mu=0.05),
                                inverse=InversePreisach(Plant.paper(), amp_gain=1.0))


BUILDERS = {"A1": build_a1, "A2": build_a2, "H": build_h, "H-continuous": build_h_continuous,
            "INV": build_inv}


def closed_loop_inputs(ctrl, n1, n2, *, freeze_at_snapshot=False):
    """Run ``n1`` samples, snapshot, run ``n2``: ``(state, x, e_prev, u)`` of the ``n2``."""
    plant = Plant.paper()
    plant.reset()
    plant.set_history(*initial_history(f0=F0, fs=FS, x0=X0))
    xb, ab = base_motion(n1 + n2, f0=F0, fs=FS, x0=X0)
    e = 0.0
    xs, es, us = [], [], []
    state = None
    for k in range(n1 + n2):
        if k == n1:
            if freeze_at_snapshot:
                ctrl.freeze()
            state = ctrl.state
        if k >= n1:
            xs.append(ab[k])
            es.append(e)
        u = ctrl.step(ab[k], e)
        if k >= n1:
            us.append(u)
        e = plant.step(u, xb[k])
    return state, np.array(xs), np.array(es), np.array(us)


def replay(ctrl, x, e_prev):
    return np.array([ctrl.step(xk, ek) for xk, ek in zip(x, e_prev, strict=True)])


@pytest.mark.parametrize("build", BUILDERS.values(), ids=BUILDERS.keys())
def test_restore_continues_bit_for_bit(build):
    ctrl = build()
    state, x, e_prev, u = closed_loop_inputs(ctrl, N1, N2)
    assert isinstance(state, ControllerState)
    assert np.any(u != 0.0)

    fresh = build()
    fresh.restore(state)
    assert np.array_equal(replay(fresh, x, e_prev), u)

    ctrl.restore(state)  # rewind the controller that ran on
    assert np.array_equal(replay(ctrl, x, e_prev), u)


def test_restored_state_differs_from_a_fresh_start():
    # the round trip is not trivially true: without the restore the commands differ
    ctrl = build_a1()
    _, x, e_prev, u = closed_loop_inputs(ctrl, N1, N2)
    assert not np.array_equal(replay(build_a1(), x, e_prev), u)


def test_restore_refuses_another_controllers_state():
    a1 = build_a1()
    with pytest.raises(ValueError, match="state"):
        build_h().restore(a1.state)


@pytest.mark.parametrize("build", [build_a1, build_h], ids=["A1", "H"])
def test_a_frozen_snapshot_restores_frozen(build):
    ctrl = build()
    state, x, e_prev, u = closed_loop_inputs(ctrl, N1, N2, freeze_at_snapshot=True)
    fresh = build()
    fresh.restore(state)
    assert np.array_equal(replay(fresh, x, e_prev), u)


def test_a_state_with_a_grown_generator_memory_restores_into_a_fresh_a2():
    ctrl = build_a2()
    ctrl._grow_generator()  # what the loop does when the generator's memory runs full
    state, x, e_prev, u = closed_loop_inputs(ctrl, N1, N2)
    fresh = build_a2()
    fresh.restore(state)
    assert np.array_equal(replay(fresh, x, e_prev), u)
