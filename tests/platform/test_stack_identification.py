"""Per-stack hysteresis identification through the single-stack programmes (issue 22).

Each of the platform's stacks (its own Preisach surface and stroke gain: the seeded 10 %
manufacturing spread) is measured on a bench by ``piezoavc measure synth --platform-stack I``
(the single stack's sine programme, a voltage-displacement record with 1 % sensor noise) and
fitted by ``piezoavc identify stack`` (the single stack's V-x fit: an Everett table, a
different model from the parametric surface that made the data).  The identified models must
predict a held-out record of their own stack (another frequency, amplitude and a third
harmonic in the drive) better than the nominal stack does, and drive the platform's A2 and
INV (their generators and inverses) to the issue's targets.
"""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from piezoavc.actuator.platform import Platform, PlatformParams
from piezoavc.cli import app
from piezoavc.control import multichannel as MC
from piezoavc.errors import ParameterError
from piezoavc.identification.modelfile import load_model
from piezoavc.identification.synthetic import excitation
from piezoavc.simulation.platform import simulate_platform


@pytest.fixture(scope="module")
def identified(tmp_path_factory):
    """Every stack of the default platform measured and identified through the CLI."""
    d = tmp_path_factory.mktemp("stacks")
    runner = CliRunner()
    models = []
    for i in range(3):
        rec = d / f"stack{i}.csv"
        r = runner.invoke(app, ["measure", "synth", "--platform-stack", str(i), "--kind", "vx",
                                "--noise", "0.01", "--seed", str(10 + i), "--out", str(rec)])
        assert r.exit_code == 0, r.output
        r = runner.invoke(app, ["identify", "stack", str(rec), "--out", str(d / f"m{i}")])
        assert r.exit_code == 0, r.output
        models.append(load_model(d / f"m{i}" / "model.json"))
    return models


def _nrmse(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)) / (np.max(b) - np.min(b)))


def test_identified_stacks_predict_a_held_out_record_of_their_own_stack(identified):
    plat = Platform()
    nominal, _ = Platform(PlatformParams(gain_spread=0.0, surface_spread=0.0)).stack_actuator(0)
    _, u = excitation(amplitude=70.0, frequency=37.0, samples_per_cycle=80, n_cycles=6,
                      harmonic=(3, 0.3))
    d_nom = np.asarray(nominal.copy().simulate(u).displacement)
    for i, model in enumerate(identified):
        act, gain = plat.stack_actuator(i)
        truth = gain * np.asarray(act.copy().simulate(u).displacement)  # the stack's stroke
        got = _nrmse(np.asarray(model.copy().simulate(u).displacement), truth)
        nom = _nrmse(d_nom, truth)
        print(f"stack {i}: gain {gain:.4f}, held-out NRMSE identified {got:.2e}, "
              f"nominal stack {nom:.2e}")
        assert got < 0.01 and got < 0.5 * nom


def test_the_bench_stack_is_the_platform_stack():
    """``Platform.stack_actuator`` gives the stack the platform drives: a bank of those
    actuators has the platform's own kernel parameters and memories, bit for bit."""
    plat = Platform(PlatformParams(spread_seed=3), fs=4000.0, f0=100.0)
    par = np.zeros((3, MC._PAR))
    own = MC.StackBank(plat, MC.BANK_INVERSE, par)
    bench = MC.StackBank.of_actuators([plat.stack_actuator(i)[0] for i in range(3)],
                                      MC.BANK_INVERSE, par, fs=plat.fs)
    for a, b in zip(own.consts, bench.consts, strict=True):
        assert np.array_equal(a, b)
    for a, b in zip(own.state, bench.state, strict=True):
        assert np.array_equal(a, b)
    assert len({plat.stack_actuator(i)[1] for i in range(3)}) == 3  # the spread is there


@pytest.mark.parametrize("name", ["A2", "INV"])
def test_a2_and_inv_on_the_identified_stacks_meet_the_targets(identified, name):
    run = simulate_platform(name, stack_models=identified)
    att = np.array([[run.attenuation_db[j][k] for k in (1, 2, 3)] for j in range(3)])
    print(name, "on the identified stacks, per sensor at f0, 2f0, 3f0:", np.round(att, 1))
    assert not run.diverged
    assert np.all(att[:, 0] >= 40.0)
    if name == "A2":  # the generators carry the harmonics (INV's reference is f0 only)
        assert np.all(att[:, 1:] >= 20.0)


def test_bad_stack_models_and_stacks_are_refused_in_one_line(identified, tmp_path):
    with pytest.raises(ParameterError, match="stack_models.*'A2' or 'INV'"):
        simulate_platform("A1", stack_models=identified)
    with pytest.raises(ParameterError, match="one model per stack: 3"):
        simulate_platform("A2", stack_models=identified[:2])
    with pytest.raises(ParameterError, match="stack"):
        Platform().stack_actuator(3)
    r = CliRunner().invoke(app, ["measure", "synth", "--platform-stack", "5", "--kind", "vx",
                                 "--out", str(tmp_path / "x.csv")])
    assert r.exit_code == 2 and "--platform-stack=5 is invalid" in r.output, r.output
    r = CliRunner().invoke(app, ["measure", "synth", "--platform-stack", "0", "--kind", "step",
                                 "--out", str(tmp_path / "y.csv")])
    assert r.exit_code == 2 and "--platform-stack is invalid with --kind step" in r.output
    assert not (tmp_path / "x.csv").exists() and not (tmp_path / "y.csv").exists()


def test_simulate_takes_one_identified_stack_per_stack(identified, tmp_path):
    """``simulate --plant platform --controller A2 --stack F0 --stack F1 --stack F2``: the
    generators from the identified files, recorded in ``result.json``."""
    files = []
    for i, m in enumerate(identified):
        from piezoavc.identification.modelfile import save_model

        f = tmp_path / f"m{i}.json"
        save_model(f, m, kind="stack")
        files += ["--stack", str(f)]
    out = tmp_path / "run"
    r = CliRunner().invoke(app, ["simulate", "--plant", "platform", "--controller", "A2",
                                 "--scenario", "n_harmonics=3", *files, "--out", str(out)])
    assert r.exit_code == 0, r.output
    import json

    d = json.loads((out / "result.json").read_text())
    assert d["stack_models"] == files[1::2]
    assert min(d["attenuation_db"].values()) >= 40.0, d["attenuation_db"]
    r = CliRunner().invoke(app, ["simulate", "--plant", "platform", "--controller", "H",
                                 *files, "--out", str(tmp_path / "h")])
    assert r.exit_code == 2 and "with --controller A2 or INV" in r.output, r.output
    assert not (tmp_path / "h").exists()
