"""Streaming (Python loop of ``step``) == compiled loop; chunked == one-shot; seeded runs repeat."""

import numpy as np
import pytest

from piezoavc.control.base import get_controller
from piezoavc.simulation.plant import Plant
from piezoavc.simulation.runner import ClosedLoop, simulate


@pytest.fixture(scope="module")
def plant():
    return Plant.paper()


@pytest.mark.parametrize("name", ["A1", "A2", "H"])
def test_streaming_equals_compiled(plant, name):
    ctrl = get_controller(name)(plant, n_h=40) if name == "A1" else get_controller(name)(plant)
    n = 1800
    loop = ClosedLoop(plant.copy(), ctrl.copy())
    u_c, e_c = loop.run(n, compiled=True)
    loop2 = ClosedLoop(plant.copy(), ctrl.copy())
    u_s, e_s = loop2.run(n, compiled=False)
    scale = np.max(np.abs(e_c))
    np.testing.assert_allclose(e_s, e_c, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(u_s, u_c, rtol=0, atol=1e-12 * np.max(np.abs(u_c)))


@pytest.mark.parametrize("name", ["A2", "H"])
def test_chunked_equals_one_shot(plant, name):
    ctrl = get_controller(name)(plant)
    loop = ClosedLoop(plant.copy(), ctrl.copy())
    u1, e1 = loop.run(1500)
    loop = ClosedLoop(plant.copy(), ctrl.copy())
    parts = [loop.run(k) for k in (1, 499, 321, 679)]
    assert np.array_equal(e1, np.concatenate([p[1] for p in parts]))
    assert np.array_equal(u1, np.concatenate([p[0] for p in parts]))


def test_reproducible_from_seed(plant):
    a = simulate("A1", plant, seconds=1.0, seed=3, n_h=30)
    b = simulate("A1", plant, seconds=1.0, seed=3, n_h=30)
    c = simulate("A1", plant, seconds=1.0, seed=4, n_h=30)
    assert np.array_equal(a.e, b.e)
    assert not np.array_equal(a.e, c.e)
