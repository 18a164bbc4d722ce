"""Throughput of the platform's multichannel loops (issue 22), side by side in one run.

3 stacks x 3 sensors, 128 control taps, a 64-tap path model, fs = 2.5 kHz, f0 = 150 Hz:

* compiled closed loops (controller + platform, :func:`run_closed_loop`) of A1, A2, INV and
  the decentralised baseline and H (MultiHarmonic: identification and Gauss-Newton steps), in
  samples/s and times real time;
* a plain-numpy multiple-error FxLMS (per sample: the update, the filtered references and the
  commands vectorised over all pairs with ``einsum``) and the compiled A1 step, each on the
  controller *alone* fed the compiled closed loop's errors, and their ratio (issue target
  >= 20x; every controller >= 50x real time); also the compiled closed loop (with the
  platform) over the numpy controller alone.

Run as ``python bench/bench_platform.py`` (about 30 s; warm: the kernels compile once first).
"""

import copy
import math
import os

import numpy as np
from _timing import best_of
from numba import njit

from piezoavc.actuator.platform import Platform, PlatformParams
from piezoavc.control import multichannel as MC
from piezoavc.control.harmonic import make_multi_h

FS, F0, N_TAPS = 2500.0, 150.0, 128


def numpy_mfx(h, mu, n_w, x, e):
    """The multiple-error FxLMS with numpy, vectorised over the pairs per sample."""
    n_s, n_a, n_h = h.shape
    n_x = max(n_w, n_h)
    w = np.zeros((n_a, n_w))
    xh = np.zeros(n_x)
    r = np.zeros((n_s, n_a, n_w))
    u = np.zeros((x.size, n_a))
    e_prev = np.zeros(n_s)
    for k in range(x.size):
        if k >= n_h + n_w - 1:  # the windows full
            w -= mu[:, None] * np.einsum("j,jil->il", e_prev, r)
        xh[1:] = xh[:-1]
        xh[0] = x[k]
        r[:, :, 1:] = r[:, :, :-1]
        r[:, :, 0] = h @ xh[:n_h]
        u[k] = w @ xh[:n_w]
        e_prev = e[k]
    return u


@njit(cache=True)
def compiled_replay(c, s, x, e, u):
    """The compiled A1 step alone over the samples, fed the recorded errors ``e``."""
    xr = np.empty(u.shape[1])
    e_prev = np.zeros(e.shape[1])
    for k in range(x.size):
        xr[:] = x[k]
        MC.mfx_step(c, s, xr, e_prev, u[k])
        e_prev[:] = e[k]


def main():
    plat = Platform(PlatformParams(), fs=FS, f0=F0, seed=1)
    path = MC.identify_multipath(plat, n_taps=64, n_samples=20000, seed=1)
    n = int(4 * FS)
    x = plat.reference(n)
    mu_bar = MC.stable_mu_bar(path, F0)
    bank = MC.inverse_bank(plat)
    inv_path = MC.identify_multipath(MC.Linearised(plat, bank), n_taps=64, n_samples=20000,
                                     seed=1)
    pairs = MC.decentralised_pairs(plat.stacks_xy, plat.sensors_xy)
    builders = {
        "A1": lambda: MC.make_multichannel(path, x[:2500], n_taps=N_TAPS, mu_bar=mu_bar),
        "A2": lambda: MC.make_a2(path, plat, F0, x[:2500], n_taps=N_TAPS, mu_bar=mu_bar),
        "INV": lambda: MC.make_inv(inv_path, bank, x[:2500], n_taps=N_TAPS, mu_bar=mu_bar),
        "decentralised": lambda: MC.make_decentralised(path, x[:2500], pairs, n_taps=N_TAPS,
                                                       mu_bar=mu_bar),
    }
    print(f"3 x 3 platform, {N_TAPS} taps, 64-tap path, fs {FS:g} Hz, {n} samples; "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    rates = {}
    last = None
    for name, make in builders.items():
        ctrl = make()
        MC.run_closed_loop(plat.copy(), ctrl.copy(), x[:100])  # compile / load
        t, res = best_of(lambda: MC.run_closed_loop(plat.copy(), ctrl.copy(), x))
        assert not res.diverged, name
        rates[name] = n / t
        if name == "A1":
            last = res
    # H: the multichannel H (MultiHarmonic) in its compiled platform loop, identification
    # and Gauss-Newton steps included (its default 50-sample blocks at this point)
    h0 = make_multi_h(3, 3, f0=F0, fs=FS, u_max=plat.u_max)
    MC.run_closed_loop(plat.copy(), copy.deepcopy(h0), x[:100])  # compile / load
    t, res = best_of(lambda: MC.run_closed_loop(plat.copy(), copy.deepcopy(h0), x))
    assert not res.diverged, "H"
    rates["H"] = n / t
    ctrl = builders["A1"]()
    n_np = 2000
    t_np, _ = best_of(lambda: numpy_mfx(ctrl.consts.h, ctrl.consts.mu, N_TAPS, x[:n_np],
                                        last.e[:n_np]), k=2)
    np_rate = n_np / t_np

    def replay():
        twin = ctrl.copy()
        u = np.zeros((n, 3))
        compiled_replay(twin.consts, twin.state, x, last.e, u)
        return u

    u_c = replay()
    t_c, _ = best_of(replay)
    c_rate = n / t_c
    # the numpy twin computes the same commands (same order of the update's sums per pair)
    u_np = numpy_mfx(ctrl.consts.h, ctrl.consts.mu, N_TAPS, x[:n_np], last.e[:n_np])
    agree = float(np.max(np.abs(u_np - last.u[:n_np])) / np.max(np.abs(last.u[:n_np])))
    assert np.array_equal(u_c, last.u)  # the replay is the closed loop's controller
    for name, rate in rates.items():
        print(f"  {name:14s} {rate:12.4g} samples/s  {rate / FS:8.1f}x real time")
    print(f"  numpy A1 (controller alone) {np_rate:10.4g} samples/s  "
          f"{np_rate / FS:6.2f}x real time  (commands agree to {agree:.1e} relative)")
    print(f"  compiled A1 (controller alone) {c_rate:8.4g} samples/s  {c_rate / FS:6.1f}x real "
          "time")
    ratio = c_rate / np_rate
    print(f"  A1 compiled / numpy, controller alone: {ratio:.0f}x; compiled closed loop "
          f"(with the platform) / numpy controller alone: {rates['A1'] / np_rate:.0f}x")
    worst = min(rates.values()) / FS
    print(f"  slowest controller: {worst:.0f}x real time (target >= 50x); ratio target >= 20x"
          f" -> {'met' if worst >= 50 and ratio >= 20 else 'NOT met'}")
    assert math.isfinite(worst)


if __name__ == "__main__":
    main()
