"""The platform studies (``piezoavc study platform NAME``) and the stack failure they need.

Oracles: linearity in the free strokes for :meth:`Platform.scale_stack` (the payload and
filters are linear in the strokes and the gain multiplies one stack's stroke, so with the base
off and no noise a failure to ``f`` at sample ``k`` gives ``y_f = y_1 + (1 - f)(y_0 - y_1)``
from the healthy run ``y_1`` and the run failed to zero ``y_0``); the study files checked
against each other and against the per-sensor levels they are made of.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from piezoavc.actuator.platform import Platform, PlatformParams
from piezoavc.cli import app
from piezoavc.errors import ParameterError
from piezoavc.simulation.platform import simulate_platform
from piezoavc.studies.platform import STUDIES, run_platform_study


def _quiet() -> PlatformParams:
    return PlatformParams(sensor_noise_m_s2=0.0)


def _drive(n: int) -> np.ndarray:
    t = np.arange(n) / 2500.0
    u = np.zeros((n, 3))
    u[:, 0] = 40 * np.sin(2 * math.pi * 150 * t) + 10 * np.sin(2 * math.pi * 410 * t)
    u[:, 1] = 25 * np.sin(2 * math.pi * 150 * t + 1.0)
    return u


def test_scale_stack_mid_run_is_linear_in_the_failed_stroke():
    u, k = _drive(3000), 1234
    runs = {}
    for f in (1.0, 0.0, 0.1):
        p = Platform(_quiet(), base=False)
        a = p.run(u[:k])
        if f != 1.0:
            p.scale_stack(0, f)
        runs[f] = np.concatenate([a, p.run(u[k:])])
        assert p.n_samples == 3000  # the state continued, nothing was reset
    y1, y0, y = runs[1.0], runs[0.0], runs[0.1]
    scale = np.max(np.abs(y1))
    assert np.array_equal(y[:k], y1[:k])
    assert np.max(np.abs(y[k:] - y1[k:])) > 1e-3 * scale  # the failure shows
    oracle = y1 + 0.9 * (y0 - y1)
    assert np.max(np.abs(y - oracle)) <= 1e-12 * scale


def test_scale_stack_from_the_start_scales_that_stacks_contribution():
    u = _drive(2000)
    u[:, 1] = 0.0  # stack 0 alone
    a = Platform(_quiet(), base=False).run(u)
    p = Platform(_quiet(), base=False)
    p.scale_stack(0, 0.1)
    b = p.run(u)
    assert np.max(np.abs(b - 0.1 * a)) <= 1e-12 * np.max(np.abs(a))


def test_scale_stack_checks_and_copies():
    p = Platform(_quiet(), base=False)
    with pytest.raises(ParameterError, match=r"stack=3 is invalid: allowed an integer in \[0, 2\]"):
        p.scale_stack(3, 0.1)
    with pytest.raises(ParameterError, match="factor=1.5 is invalid: allowed 0 <= factor <= 1"):
        p.scale_stack(0, 1.5)
    q = p.copy()
    q.scale_stack(1, 0.5)
    assert p.arrays.gain[1] == pytest.approx(q.arrays.gain[1] / 0.5)
    q.scale_stack(1, 0.5)  # factors compound (the hardware stays broken)
    assert q.arrays.gain[1] == pytest.approx(0.25 * p.arrays.gain[1])


@pytest.fixture(scope="module")
def failure_runs():
    """Healthy and failed (stack 0 at 10 % from 1 s) 3 s runs of every controller."""
    out = {}
    for name in ("A1", "decentralised", "A2", "INV", "H"):
        out[name] = (simulate_platform(name, seconds=3.0),
                     simulate_platform(name, seconds=3.0, fail_stack=0, fail_factor=0.1,
                                       fail_at_s=1.0))
    return out


@pytest.mark.parametrize("name", ["A1", "decentralised", "A2", "INV", "H"])
def test_a_stack_failure_mid_run_does_not_diverge_and_is_reported(failure_runs, name):
    """Issue 22: "Stack failure: no divergence; the remaining attenuation per sensor".

    The weakened stack would need about ten times its voltage: the FIR controllers hold the
    range by projection (docs §10.9) and H by scaled gains, so every run reaches its end;
    the failed stack's own sensor keeps little, the others keep a reduction.
    """
    healthy, failed = failure_runs[name]
    att = [failed.attenuation_db[j][1] for j in range(3)]
    print(name, [round(a, 1) for a in att], failed.saturated_fraction, failed.u_peak)
    assert not failed.diverged and failed.cause is None
    assert np.all(np.isfinite(failed.e_on))
    assert failed.u_peak <= 100.0  # the stacks' range, never beyond
    assert all(a > 0 for a in att)  # still a reduction on every sensor ...
    assert failed.worst(1) < healthy.worst(1) - 20.0  # ... far less than healthy
    assert sorted(att)[1] > 20.0  # the sensors away from the failed stack keep 20 dB
    if name != "H":  # the FIR controllers ran at the range after the failure
        assert failed.saturated_fraction[0] > 0 and healthy.saturated_fraction[0] == 0
    d = failed.to_dict()
    assert d["saturated_fraction"] == list(failed.saturated_fraction)


def test_stack_failure_options_are_checked():
    with pytest.raises(ParameterError, match="fail_at_s"):
        simulate_platform("A1", seconds=3.0, fail_stack=0, fail_at_s=2.5)
    with pytest.raises(ParameterError, match="factor"):
        simulate_platform("A1", seconds=3.0, fail_stack=0, fail_factor=2.0)


def test_unknown_study_names_the_allowed_ones(tmp_path):
    with pytest.raises(ParameterError, match="'coupling', 'spread', 'sensors', 'stack-failure'"):
        run_platform_study("mass", out=tmp_path / "x")
    assert set(STUDIES) == {"coupling", "spread", "sensors", "stack-failure"}


def test_sensors_study_writes_its_files(tmp_path):
    out = tmp_path / "sensors"
    r = CliRunner().invoke(app, ["study", "platform", "sensors", "--seconds", "4",
                                 "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in out.iterdir()) == [
        ".piezoavc.json", "results.csv", "results.json", "sensors.png", "summary.md"]
    d = json.loads((out / "results.json").read_text())
    pts = d["points"]
    assert [(p["x"], p["controller"]) for p in pts] == [(3, "A1"), (3, "H"), (6, "A1"),
                                                        (6, "H")]
    n_h = d["scenario"]["n_harmonics"]
    rows = (out / "results.csv").read_text().splitlines()[1:]
    assert len(rows) == (3 + 3 + 6 + 6) * n_h
    for p in pts:
        m = p["x"]
        assert sorted(p["attenuation_db"]) == [str(j) for j in range(m)]
        assert p["worst_f0_db"] == pytest.approx(min(p["attenuation_db"].values()))
        for j in range(m):  # per-sensor f0 attenuation = off - on, as the CSV says
            a = p["level_off_db"][str(j)]["1"] - p["level_db"][str(j)]["1"]
            assert p["attenuation_db"][str(j)] == pytest.approx(a)
            row = next(x for x in rows if x.startswith(f"{m},{p['controller']},{j},1,"))
            assert float(row.split(",")[6]) == pytest.approx(a, rel=1e-5)
    summary = (out / "summary.md").read_text()
    for p in pts:
        assert f"| {p['x']} | {p['controller']} | {p['worst_f0_db']:.1f} |" in summary
    print("\n".join(ln for ln in summary.splitlines() if ln.startswith("| 3 |")
                    or ln.startswith("| 6 |")))


def test_a_run_too_short_for_h_is_refused_with_the_time_it_needs(tmp_path):
    """H's identification of 2 K N gains takes 8 K N blocks: a run whose adapting part is
    shorter than it and ten steps is refused in one line with the length it needs, instead
    of a run in which H did nothing (0 dB, not diverged)."""
    with pytest.raises(ParameterError, match=r"seconds=4 is invalid: allowed >= 4\.8 s for H"):
        simulate_platform("H", f0=97.0, fs=4000.0, seed=2)
    out = tmp_path / "h"
    r = CliRunner().invoke(app, ["simulate", "--plant", "platform", "--controller", "H",
                                 "--seconds", "2", "--out", str(out)])
    assert r.exit_code == 2 and "seconds=2 is invalid" in r.output, r.output
    assert "Traceback" not in r.output and not out.exists()
