"""The compiled per-sample plant equals the actuator model driven by PreisachModel.run."""

import numpy as np
import pytest

from piezoavc.simulation.plant import Plant, base_motion


def _drive(rng, n=4000):
    ramp = 40 * np.sin(2 * np.pi * 150 * np.arange(1500) / 2500) * np.linspace(0, 1, 1500)
    return np.concatenate([ramp, np.clip(rng.normal(0, 30, n - 1500), -100, 100)])


@pytest.mark.parametrize("interpolation", ["linear", "none"])
def test_plant_equals_stack_actuator(rng, interpolation):
    plant = Plant.paper(interpolation=interpolation)
    u = _drive(rng)
    a = plant.run(u)
    d = plant.actuator.copy().simulate(u).displacement  # PreisachModel.run inside
    z = np.concatenate([[0.0, 0.0], d])
    a_ref = (z[2:] - 2 * z[1:-1] + z[:-2]) * plant.fs**2
    np.testing.assert_allclose(a, a_ref, rtol=0, atol=1e-12 * np.max(np.abs(a_ref)))


def test_plant_chunked_and_step_equal_one_shot(rng):
    plant = Plant.paper()
    u = _drive(rng, 2000)
    xb, _ = base_motion(u.size)
    one = plant.run(u, xb)
    plant.reset()
    chunks = np.concatenate([plant.run(u[:777], xb[:777]), plant.run(u[777:], xb[777:])])
    plant.reset()
    steps = np.array([plant.step(v, x) for v, x in zip(u, xb, strict=True)])
    assert np.array_equal(one, chunks)
    assert np.array_equal(one, steps)


def test_linear_plant_is_n_d33_second_difference():
    plant = Plant.paper(linear=True)
    u = np.zeros(10)
    u[3] = 1.0
    a = plant.run(u)
    h = plant.linear_fir(10)
    np.testing.assert_allclose(a[3:6], h[:3], rtol=1e-12)
    # n d33 = 50 * 593e-12 m/V, E3 = -U/h contracts the stack
    assert plant.linear_gain() == pytest.approx(-50 * 593e-12, rel=1e-9)


def test_memory_growth_is_transparent(rng):
    plant = Plant.paper()
    u = 60 * np.sin(np.linspace(0, 40 * np.pi, 3000)) * np.exp(-np.linspace(0, 3, 3000))
    u += rng.normal(0, 0.5, u.size)
    one = plant.run(u)
    plant.reset()
    first = plant.run(u[:1500])
    plant.grow()
    assert np.array_equal(one, np.concatenate([first, plant.run(u[1500:])]))
