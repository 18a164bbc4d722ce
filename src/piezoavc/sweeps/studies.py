"""Built-in studies: ``piezoavc sweep --study NAME --out DIR``.

Each study is an ordinary SWEEP.toml (:data:`STUDY_SPECS`, written into the run folder, so a
study folder resumes and reports like any sweep) plus its figures (:func:`study_outputs`).

``step-size``
    mu vs convergence time and final attenuation for A1, A2 (normalised FxLMS step
    ``mu_bar``) and H (Gauss-Newton step factor ``alpha``): two grids, one per meaning of mu.
``frequency-mismatch``
    Reference frequency ``f_ref = f0 (1 + offset)`` with offsets up to +-1 % against the
    disturbance at ``f0`` = 150 Hz, A1 and A2 (H is not supported, see
    :mod:`piezoavc.sweeps.scenario`).  The secondary (band, adapting) attenuation is the
    meaningful one here: frozen weights driven at ``f_ref`` do not cancel a line at ``f0``.
``amplitude``
    Base displacement amplitude X0 = 0.25 ... 2 um, A1, A2, H.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["STUDY_SPECS", "study_outputs", "study_text"]

STUDY_SPECS: dict[str, str] = {
    "step-size": """\
[sweep]
name = "step-size"
study = "step-size"
description = "Step size vs convergence time and final attenuation (A1, A2: mu_bar; H: alpha)."
seed = 20261213

[run]
seconds = 6.0

[[grid]]
run.controller = ["A1", "A2"]
run.mu = [0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5]

[[grid]]
run.controller = ["H"]
run.mu = [0.1, 0.2, 0.35, 0.5, 0.7, 1.0, 1.3]
""",
    "frequency-mismatch": """\
[sweep]
name = "frequency-mismatch"
study = "frequency-mismatch"
description = "Reference frequency f0 (1 + offset) vs disturbance at f0 = 150 Hz (A1, A2, H)."
seed = 20261213

[run]
seconds = 6.0

[grid]
run.controller = ["A1", "A2", "H"]
run.f_ref_offset = [-0.01, -0.005, -0.002, -0.001, 0.0, 0.001, 0.002, 0.005, 0.01]
""",
    "amplitude": """\
[sweep]
name = "amplitude"
study = "amplitude"
description = "Base displacement amplitude 0.25-2 um (A1, A2, H)."
seed = 20261213

[run]
seconds = 6.0

[grid]
run.controller = ["A1", "A2", "H"]
run.x0 = [0.25e-6, 0.5e-6, 0.75e-6, 1.0e-6, 1.25e-6, 1.5e-6, 1.75e-6, 2.0e-6]
""",
}


def study_text(name: str, *, seconds: float | None = None) -> str:
    """The SWEEP.toml of a built-in study (``seconds`` replaces the adaptation time)."""
    from piezoavc.errors import ParameterError

    if name not in STUDY_SPECS:
        raise ParameterError(f"study={name!r} is invalid: allowed "
                             + ", ".join(repr(k) for k in STUDY_SPECS))
    text = STUDY_SPECS[name]
    if seconds is not None:
        text = text.replace("seconds = 6.0", f"seconds = {float(seconds)!r}")
    return text


def study_outputs(name: str, table: Any, out: str | Path) -> list[str]:
    """Draw the figures of study ``name`` from its results table into ``out/figures``.

    Returns the figure file names (relative to ``out``).
    """
    from piezoavc.plotting import sweeps as P

    fig_dir = Path(out) / "figures"
    fig_dir.mkdir(exist_ok=True)
    if name == "step-size":
        figs = P.save_step_size_figures(table, fig_dir)
    elif name == "frequency-mismatch":
        figs = P.save_mismatch_figures(table, fig_dir)
    elif name == "amplitude":
        figs = P.save_amplitude_figures(table, fig_dir)
    else:
        figs = []
    return [f"figures/{f}" for f in figs]
