"""Controlled platform runs (issue 22's Must-show for A1, A2, H, INV and the coupling check).

The levels are checked against a DFT written here on the result's own measured windows; the
attenuations are what the runs measure, with the thresholds of the issue (A1 >= 20 dB at f0
on every sensor; A2 and H >= 40 dB at f0 and >= 20 dB at 2f0 and 3f0; at the strongly
coupled end the decentralised baseline diverges or is >= 10 dB worse on the worst sensor; at
the decoupled end the two agree within 3 dB).
"""

from __future__ import annotations

import numpy as np
import pytest

from piezoavc.actuator.platform import PlatformParams
from piezoavc.errors import ParameterError
from piezoavc.simulation.platform import simulate_platform


def _dft_db(e, fs, f, k):
    n = np.arange(e.shape[0])
    a = 2 * np.abs(e.T @ np.exp(-2j * np.pi * k * f * n / fs)) / e.shape[0]
    return 20 * np.log10(a)


def _report(r):
    for j, row in r.attenuation_db.items():
        print(f"  {r.controller} f0={r.f0:g} fs={r.fs:g} sensor {j}: attenuation "
              + ", ".join(f"{k}f0 {v:+.1f} dB" for k, v in row.items())
              + " | off " + ", ".join(f"{v:.1f}" for v in r.level_off_db[j].values())
              + " | on " + ", ".join(f"{v:.1f}" for v in r.level_on_db[j].values()))


def test_default_platform_a1_attenuates_f0_on_every_sensor():
    # 3 stacks, 3 sensors, heave + roll + pitch at 150 Hz, fs 2.5 kHz
    r = simulate_platform("A1", PlatformParams(), f0=150.0, fs=2500.0, seconds=4.0, seed=1)
    _report(r)
    assert not r.diverged
    for j in range(3):
        for k in (1, 2, 3):
            assert r.level_off_db[j][k] == pytest.approx(_dft_db(r.e_off, 2500.0, 150.0, k)[j],
                                                         abs=1e-9)
            assert r.level_on_db[j][k] == pytest.approx(_dft_db(r.e_on, 2500.0, 150.0, k)[j],
                                                        abs=1e-9)
    assert min(r.attenuation_db[j][1] for j in range(3)) >= 20.0
    d = r.to_dict()
    assert set(d["level_db"]) == {"0", "1", "2"} and set(d["level_db"]["0"]) == {"1", "2", "3"}


@pytest.mark.parametrize("controller", ["H", "A2"])
def test_default_platform_attenuates_f0_2f0_3f0_on_every_sensor(controller):
    # the Must-show for H and A2: >= 40 dB at f0, >= 20 dB at 2 f0 and 3 f0, every
    # sensor
    r = simulate_platform(controller, PlatformParams(), f0=150.0, fs=2500.0, seconds=4.0,
                          seed=1)
    _report(r)
    assert not r.diverged
    assert min(r.attenuation_db[j][1] for j in range(3)) >= 40.0
    assert min(r.attenuation_db[j][k] for j in range(3) for k in (2, 3)) >= 20.0


def test_default_platform_inv_attenuates_f0_and_adds_no_harmonics():
    # INV's reference is the single f0 line: f0 as A1 (>= 20 dB on every sensor); the
    # inverses linearise the stacks, so 2f0 and 3f0 are not raised (A1 raises 3f0: the
    # stacks' own harmonics of its command)
    r = simulate_platform("INV", PlatformParams(), f0=150.0, fs=2500.0, seconds=4.0, seed=1)
    _report(r)
    assert not r.diverged
    assert min(r.attenuation_db[j][1] for j in range(3)) >= 20.0
    assert min(r.attenuation_db[j][k] for j in range(3) for k in (2, 3)) >= -1.0


@pytest.mark.parametrize("controller", ["A2", "INV", "H"])
def test_every_controller_off_paper(controller):
    r = simulate_platform(controller, PlatformParams(), f0=100.0, fs=4000.0, seconds=4.0,
                          seed=2)
    _report(r)
    assert not r.diverged
    assert min(r.attenuation_db[j][1] for j in range(3)) >= 20.0


def test_off_paper_operating_point():
    r = simulate_platform("A1", PlatformParams(), f0=97.0, fs=4000.0, seconds=4.0, seed=2)
    _report(r)
    assert not r.diverged
    assert min(r.attenuation_db[j][1] for j in range(3)) >= 20.0


@pytest.mark.parametrize("rho", [1.0, 100.0])
def test_coupling_decentralised_against_multichannel(rho):
    # rho = I / (m r^2 / 2): 1 decouples the stacks (docs/platform.md), 100 puts the rocking
    # modes at 84 Hz, below f0, so a stack moves the other stacks' points more than its own
    inertia = rho * 2.0 * 0.05**2 / 2
    p = PlatformParams(inertia_xx_kg_m2=inertia, inertia_yy_kg_m2=inertia)
    a1 = simulate_platform("A1", p, seconds=5.0, seed=3)
    dec = simulate_platform("decentralised", p, seconds=5.0, seed=3)
    print(f"rho={rho:g}: A1 worst {a1.worst(1):.1f} dB (diverged {a1.diverged}), "
          f"decentralised worst {dec.worst(1):.1f} dB (diverged {dec.diverged} at "
          f"{dec.sample}: {dec.cause})")
    assert not a1.diverged and a1.worst(1) >= 20.0
    if rho == 1.0:
        assert not dec.diverged
        assert abs(a1.worst(1) - dec.worst(1)) <= 3.0
    else:
        assert dec.diverged or dec.worst(1) <= a1.worst(1) - 10.0
        if dec.diverged:  # reported, not NaN
            assert np.all(np.isfinite(dec.e_on))


def test_bad_options_are_refused():
    with pytest.raises(ParameterError, match="controller"):
        simulate_platform("A3")
    with pytest.raises(ParameterError, match="seconds"):
        simulate_platform("A1", seconds=0.5, measure_s=1.0)
    with pytest.raises(ParameterError, match="reference_harmonics"):
        simulate_platform("A1", reference_harmonics=(9,))
