"""H restarted from outside inside a block pair (``unfreeze``: a restore, a changed plant).

On a linear FIR plant whose memory (3 samples) is far below a block, a Jacobian identified
from whole, settled block pairs is the plant's own one whatever the gains before were.  The
restart is made where the old schedule went wrong: in the middle of a measurement block
(half of it would hold the error of the gains before) and at the last sample of a settling
block (one sample of settling for a 3-sample memory).  Off the paper's point: 125 Hz, 3 kHz.
"""

import numpy as np
import pytest

from piezoavc.control import _kernels as K
from piezoavc.control.harmonic import HarmonicController, HarmonicParams

F0, FS = 125.0, 3000.0
PATH = np.array([0.0, 0.0, 0.8, 0.3])  # e(n) = d(n) + sum_i PATH[i] u(n - i), m/s^2 per V


class LinearLoop:
    """``ctrl`` on ``e = d + PATH * u`` with ``d`` two lines of f0 (m/s^2)."""

    def __init__(self, ctrl):
        self.ctrl, self.n, self.e = ctrl, 0, 0.0
        self.u = np.zeros(PATH.size)

    def run(self, n):
        w = 2 * np.pi * F0 / FS
        for _ in range(n):
            u = self.ctrl.step(0.0, self.e)
            self.u = np.roll(self.u, 1)
            self.u[0] = u
            d = 1.3 * np.cos(w * self.n + 0.4) + 0.5 * np.sin(2 * w * self.n)
            self.e = d + float(PATH @ self.u)
            self.n += 1

    def run_until(self, cond, limit):
        for _ in range(limit):
            if cond():
                return
            self.run(1)
        raise AssertionError("condition not reached")


def _identified(where):
    ctrl = HarmonicController(HarmonicParams(f0=F0, fs=FS, n_harmonics=2, n_error=2,
                                             alpha=0.5, reidentify_every=0))
    loop = LinearLoop(ctrl)
    B = ctrl.B
    loop.run_until(lambda: ctrl.n_identifications == 1, 100 * B)
    j_ref = ctrl.jacobian
    ctrl.freeze()
    ctrl.theta[:] = [40.0, -25.0, 12.0, 9.0]  # other gains, applied frozen
    ctrl.freeze()
    pair = 2 * B
    start = (ctrl.ip[K.HI_COUNT] // pair + 2) * pair
    offset = {"measure-middle": B + B // 2, "settle-last": B - 1, "pair-start": 0}[where]
    loop.run(start + offset - ctrl.ip[K.HI_COUNT])
    ctrl.theta[:] = 0.0
    c0 = int(ctrl.ip[K.HI_COUNT])
    ctrl.unfreeze()
    loop.run_until(lambda: ctrl.n_identifications == 2, 100 * B)
    return ctrl, j_ref, int(ctrl.ip[K.HI_COUNT]) - c0


@pytest.mark.parametrize("where", ["measure-middle", "settle-last"])
def test_restart_inside_a_pair_identifies_the_plant_not_the_gains_before(where):
    ctrl, j_ref, _ = _identified(where)
    scale = np.max(np.abs(j_ref))
    assert scale > 0.1
    np.testing.assert_allclose(ctrl.jacobian, j_ref, rtol=0, atol=1e-9 * scale)


def test_restart_on_a_pair_boundary_loses_no_block():
    ctrl, j_ref, took = _identified("pair-start")
    np.testing.assert_allclose(ctrl.jacobian, j_ref, rtol=0, atol=1e-9 * np.max(np.abs(j_ref)))
    # 2 K parameters x 2 signs x (settle + measure) blocks, the last one ends at the count
    assert took == 8 * ctrl.params.n_harmonics * ctrl.B + 1
    _, _, took_inside = _identified("settle-last")
    # from its settling block's last sample, the rest of the pair in progress (B + 1) dropped
    assert took_inside == took + ctrl.B + 1
