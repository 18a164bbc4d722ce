"""The child of :func:`piezoavc._warm.start`: compile the H loop into numba's cache.

In the order that keeps the two processes off each other's work: first H's per-sample step
(its streaming form: no plant), then, once the main process has cached the plant step it
compiles for its own path identification (or when the main process waits for this one, or
after :data:`PLANT_WAIT_S`), the loop itself, which then links the cached plant step instead
of compiling it again.
"""

from __future__ import annotations

import os
import time

import numpy as np

from piezoavc._warm import cached
from piezoavc.actuator import StackActuator
from piezoavc.actuator import _kernels as AK
from piezoavc.actuator.plant import Plant
from piezoavc.actuator.stack import PAPER_COEFFICIENTS, PAPER_GEOMETRY
from piezoavc.control.base import get_controller
from piezoavc.control.path import PathModel
from piezoavc.hysteresis import PreisachModel
from piezoavc.materials import PZT5H
from piezoavc.simulation.plant import DisturbedPlant, make_design
from piezoavc.simulation.runner import ClosedLoop
from piezoavc.simulation.scenario import Scenario

PLANT_WAIT_S = 30.0
"""Longest wait for the main process's plant step in the cache, s."""


def compile_h_loop() -> None:
    """Run a few compiled samples of H on the paper plant's stack law (piezoavc._warm)."""
    hyst = PreisachModel(np.full((5, 5), 1e-3), -2.5e5, 2.5e5, initial_state="negative")
    plant = Plant(StackActuator(PAPER_GEOMETRY, PZT5H, PAPER_COEFFICIENTS, hyst))
    loop_plant = DisturbedPlant(plant)
    sc = Scenario()
    path = PathModel.from_fir(plant.linear_fir(32), sc.fs)
    ctrl = get_controller("H")(make_design(loop_plant, sc, path=path))
    for _ in range(4):
        ctrl.step(0.0, 0.0)  # h_step and its helpers, no plant
    ctrl.reset()
    go = os.environ.get("PIEZOAVC_WARM_GO", "")
    t_end = time.monotonic() + PLANT_WAIT_S
    while not (cached(AK.plant_step, unreadable=False) or (go and os.path.exists(go))
               or time.monotonic() > t_end):
        time.sleep(0.05)
    ClosedLoop(loop_plant, ctrl).run(64, compiled=True)


if __name__ == "__main__":
    compile_h_loop()
