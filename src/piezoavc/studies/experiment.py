"""The paper's §5 experiment on the virtual rig: A1e, A2e and H (spec §13.6-13.8, Fig 17).

The controllers are the classes of :mod:`piezoavc.control` used unchanged, in rig units (DAC
volts out, ADC volts in, reference = the shaker drive ``sin(w0 n T)``):

``A1e``
    :class:`~piezoavc.control.fxlms.FxLMS` with the 100-tap FIR ``H_hat`` identified on the
    rig itself (:func:`identify_rig_path`, spec §13.6).
``A2e``
    :class:`~piezoavc.control.fxlms.FxLMS` with the harmonic generator (an independent
    continuous-Preisach free stack, :class:`~piezoavc.simulation.plant.Plant`, driven at
    ``U_g`` = 40 V, its acceleration normalised to unit amplitude at f0) and the real gain in
    rig units ``G z^-1``, ``G = w0^2 n d33 G_amp S_a G_c`` = 2.686 V/V (spec §13.3, A2-d).
``H``
    :class:`~piezoavc.control.harmonic.HarmonicController` (K = 4 harmonics, Gauss-Newton on
    the Jacobian identified on the running rig).

Measurement (spec §13.8, issue 4): adapt ``seconds`` (12 s), band levels over the last second
while adapting (secondary), freeze, settle 0.2 s, exact-bin levels over 1 s (primary).  The
control-off reference is a separate run of the same rig (same noise seed) with ``u = 0``.
Attenuation = off level - on level, dB (positive = reduction), at 150/300/450/600 Hz.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from piezoavc.errors import require
from piezoavc.simulation.harmonics import band_amplitudes, harmonic_amplitudes
from piezoavc.simulation.rig import Rig, RigParams, shaker_reference

__all__ = ["ExperimentRun", "PAPER_ATTENUATION_DB", "identify_rig_path", "make_rig_controller",
           "run_experiment", "run_experiment_study", "run_on_rig", "target_checks"]

PAPER_ATTENUATION_DB = {"A1e": [33.7, -0.2, 1.3, -4.3], "A2e": [31.3, 9.4, 15.6, 6.7]}
"""Paper §5 / spec §11.2: attenuation at 150/300/450/600 Hz, dB (negative = increase)."""

CONTROL_OFF_READ_DB = {"2": -18.0, "3": -15.0, "4": -16.0}
"""Control-off levels re 150 Hz used as the Fig 16 comparison (dB).  The paper's text gives
only 450 Hz "about 15 dB below" the disturbance; the figure itself is not legible in the
source, so 300 and 600 Hz are the spec §13.7.1 ballparks (-18.2, -16.0), rounded."""

N_HARM = 4
_RIG_H_BLOCK = 250


def identify_rig_path(params: RigParams | None = None, *, n_taps: int = 100,
                      n_samples: int = 20_000, std: float = 0.2, seed: int = 0,
                      linearise=None):
    """Fit the secondary-path FIR ``H_hat`` (ADC V per DAC V) on the rig (spec §13.6).

    Shaker off, accelerometer noise on, DAC white Gaussian noise of ``std`` V rms clipped at
    3 sigma, ``n_samples`` samples, least squares for ``n_taps`` taps.  The FIR follows the
    controllers' convention: output ``k`` is the error the command ``u(k)`` produced.
    With ``linearise`` (an :class:`~piezoavc.control.inverse.InversePreisach`) the noise is
    the *linearised* command ``v`` and the rig gets ``u = linearise.step(v)``: the FIR is
    then the path ``v -> e`` the inverse-Preisach controller sees.

    Returns
    -------
    piezoavc.control.secondary_path.SecondaryPathEstimate
        ``h`` (V/V), the fit report and, in ``info``, ``|H|`` and phase at 150-600 Hz.
    """
    from piezoavc.control.secondary_path import SecondaryPathEstimate, _regressor

    params = params if params is not None else RigParams()
    rig = Rig(params, seed=seed + 10_000, noise=True, shaker=False)
    rng = np.random.default_rng(seed)
    u = np.clip(rng.normal(0.0, std, int(n_samples)), -3 * std, 3 * std)
    if linearise is not None:
        linearise.reset()
        y = rig.run(linearise.run(u))
        linearise.reset()
    else:
        y = rig.run(u)
    R = _regressor(u, int(n_taps))
    h = np.linalg.lstsq(R, y, rcond=None)[0]
    res = y - R @ h
    fit = 100.0 * (1.0 - np.linalg.norm(res) / np.linalg.norm(y - y.mean()))
    f = params.f0 * np.arange(1, N_HARM + 1)
    Hf = np.array([np.sum(h * np.exp(-2j * math.pi * fk / params.fs * np.arange(h.size)))
                   for fk in f])
    lin = np.zeros(int(n_taps))
    lin[params.chain_delay_samples] = params.rig_gain
    return SecondaryPathEstimate(
        h=h, method="ls", fit_percent=float(fit), residual_rms=float(np.sqrt(np.mean(res**2))),
        linear_fir=lin,
        info={"std": std, "clip": 3 * std, "n_samples": int(n_samples), "seed": seed,
              "residual_db": float(20 * math.log10(np.linalg.norm(res) / np.linalg.norm(y))),
              "magnitude": np.abs(Hf).tolist(),
              "phase_deg": np.degrees(np.angle(Hf)).tolist()})


def _generator(params: RigParams, u_g: float):
    """The A2 harmonic generator (continuous free stack) and its unit-amplitude scale."""
    from piezoavc.simulation.plant import Plant

    gen = Plant.paper(interpolation="linear", fs=params.fs)
    probe = gen.copy()
    n = int(round(params.fs))
    a = probe.run(u_g * shaker_reference(2 * n, f0=params.f0, fs=params.fs))
    amp = harmonic_amplitudes(a[-n:], params.fs, params.f0, 1)[0]
    gen.reset()
    return gen, 1.0 / amp


def make_rig_controller(name: str, params: RigParams | None = None, *, h_hat=None,
                        latency: int = 0, mu: float | None = None, u_g: float = 40.0,
                        n_taps: int = 128, n_harmonics: int = N_HARM, seed: int = 0,
                        delay: int | None = None, block: int | None = None):
    """A controller of the experiment in rig units (the control classes, unchanged).

    Parameters
    ----------
    name
        ``"A1"``/``"A1e"``, ``"A2"``/``"A2e"``, ``"H"`` or ``"INV"`` (inverse-Preisach
        linearisation + A1's linear FxLMS, :mod:`piezoavc.control.inverse`; its ``H_hat``
        is identified on the rig through the inverse).
    params
        The rig (default :class:`RigParams`).
    h_hat
        A1's secondary-path FIR (V/V); identified on the rig when None.
    latency
        The backend's command latency, samples: compensated by ``z^-latency`` in the
        secondary-path model (FxLMS); H's Jacobian identification absorbs it.
    mu
        Normalised step (FxLMS, default ``0.05 / (1 + latency / 10)``: a delayed LMS needs a
        smaller step, 0.05 diverges at a 50-sample latency) or H's Gauss-Newton factor
        (default 0.5, see ``block``).
    u_g
        A2's generator drive, V (spec §13.7: 40 V).
    n_taps
        FxLMS filter length ``n_W``.
    n_harmonics
        H's number of controlled harmonics ``K`` (= observed ``N``).
    seed
        Seed of the identification on the rig (A1).
    delay
        A2-d's model delay ``D`` in ``G z^-D`` (default: :attr:`RigParams.chain_delay_samples`,
        from the converter/filter chain).
    block
        H's block length, samples (default 250 = 0.1 s, 15 periods).  On the rig every
        Gauss-Newton step uses the error harmonics of one block, whose sensor-noise error is
        ``sigma_e sqrt(2 / B)``: about 3.3 mV rms at the ADC gives -57 dB re the off 150 Hz
        line for the shortest block (50 samples), the level at which H stopped with
        ``alpha`` = 1.  ``B`` = 250 and ``alpha`` = 0.5 (which averages the noise over about
        three steps) lower that by 11.8 dB.
    """
    from piezoavc.control.fxlms import FxLMS, FxLMSParams
    from piezoavc.control.harmonic import HarmonicController, HarmonicParams
    from piezoavc.realtime.runner import compensate_latency

    params = params if params is not None else RigParams()
    key = name.upper().rstrip("E")
    if mu is None and key in ("A1", "A2", "INV"):
        mu = 0.05 / (1.0 + latency / 10.0)
    if key == "A1":
        info: dict[str, Any] = {}
        if h_hat is None:
            est = identify_rig_path(params, seed=seed)
            h_hat = est.h
            info["secondary_path"] = est
        h = compensate_latency(h_hat, latency)
        return FxLMS(h, FxLMSParams(n_taps=n_taps, mu=0.05 if mu is None else mu),
                     name="A1e", info=info)
    if key == "A2":
        gen, scale = _generator(params, u_g)
        d = params.chain_delay_samples if delay is None else int(delay)
        h = compensate_latency(np.r_[np.zeros(d), params.rig_gain], latency)
        return FxLMS(h, FxLMSParams(n_taps=n_taps, mu=0.05 if mu is None else mu),
                     generator=gen, generator_gain=u_g, generator_scale=scale, name="A2e",
                     info={"G": params.rig_gain, "u_g": u_g, "variant": "delayed",
                           "delay_samples": d})
    if key == "H":
        return HarmonicController(HarmonicParams(
            n_harmonics=n_harmonics, n_error=n_harmonics, alpha=0.5 if mu is None else mu,
            rel_step=0.02, min_step=0.005, reidentify_every=10, f0=params.f0, fs=params.fs,
            block=_RIG_H_BLOCK if block is None else block),
            name="H")
    if key == "INV":
        from piezoavc.control.inverse import InversePreisach, InversePreisachFxLMS
        from piezoavc.simulation.plant import Plant

        inv = InversePreisach(Plant.paper(interpolation="linear", kappa=params.kappa,
                                          fs=params.fs),
                              amp_gain=params.g_amp, u_limit=params.u_max_stack)
        info = {}
        if h_hat is None:
            est = identify_rig_path(params, seed=seed, linearise=inv)
            h_hat = est.h
            info["secondary_path"] = est
        h = compensate_latency(h_hat, latency)
        return InversePreisachFxLMS(h, FxLMSParams(n_taps=n_taps, mu=0.05 if mu is None
                                                   else mu), inverse=inv, name="INV",
                                    info=info)
    raise ValueError(f"controller={name!r} is invalid: allowed 'A1', 'A2', 'H', 'INV'")


def run_on_rig(rig: Rig, controller, n_samples: int, *, e0: float = 0.0,
               record_v: bool = False) -> tuple[np.ndarray, np.ndarray, float, np.ndarray | None]:
    """Per-sample closed loop ``u = ctrl.step(x(n), e); e = rig.step(u)`` (latency 0).

    Equal to :class:`~piezoavc.realtime.runner.RealtimeRunner` with a
    :class:`~piezoavc.realtime.backend.VirtualRigBackend` of ``block=1, latency=0`` (tested),
    without the per-block bookkeeping.  Returns ``(u, e, e_last, v_stack)``: ``e[n]`` is the
    error the controller adapted with at sample ``n`` (ADC V).
    """
    x = rig.reference(n_samples)
    u = np.empty(n_samples)
    e = np.empty(n_samples)
    v = np.empty(n_samples) if record_v else None
    ek = e0
    step = controller.step
    rstep = rig.step
    for k in range(n_samples):
        e[k] = ek
        uk = step(x[k], ek)
        u[k] = uk
        ek = rstep(uk)
        if v is not None:
            v[k] = rig.stack_voltage
    return u, e, ek, v


@dataclass(eq=False)
class ExperimentRun:
    """One controller on the rig: levels, attenuations and the signals that gave them.

    Attributes
    ----------
    controller
        ``"A1e"``, ``"A2e"`` or ``"H"``.
    seed
        Noise / identification seed.
    off, on, band
        Harmonic amplitudes at 150..600 Hz (ADC V): control off, frozen, band while adapting.
    e_off, e_on
        The last second of the error, control off and frozen on (ADC V).
    stack_v_rms
        Stack voltage rms over the frozen measurement, V.
    """

    controller: str
    seed: int
    off: np.ndarray
    on: np.ndarray
    band: np.ndarray
    e_off: np.ndarray
    e_on: np.ndarray
    stack_v_rms: float
    wall_s: float
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def attenuation_db(self) -> np.ndarray:
        """Frozen: ``20 log10(off / on)`` at harmonics 1..4, dB (positive = reduction)."""
        return 20 * np.log10(self.off / self.on)

    @property
    def band_attenuation_db(self) -> np.ndarray:
        """While adapting (band +-25 Hz): ``20 log10(off / band)``, dB."""
        return 20 * np.log10(self.off / self.band)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready numbers."""
        keys = [str(k) for k in range(1, self.off.size + 1)]
        return {"controller": self.controller, "seed": self.seed,
                "attenuation_db": dict(zip(keys, self.attenuation_db.tolist(), strict=True)),
                "band_attenuation_db": dict(zip(keys, self.band_attenuation_db.tolist(),
                                                strict=True)),
                "off_level_dB_re_150": dict(zip(keys, (20 * np.log10(
                    self.off / self.off[0])).tolist(), strict=True)),
                "stack_v_rms": self.stack_v_rms, "wall_s": self.wall_s,
                "info": {k: v for k, v in self.info.items()
                         if isinstance(v, (int, float, str, bool, list))}}


def _off_run(params: RigParams, seed: int, n: int) -> np.ndarray:
    return Rig(params, seed=seed).run(np.zeros(n))


def run_experiment(name: str, params: RigParams | None = None, *, seed: int = 0,
                   seconds: float = 12.0, settle: float = 0.2, measure: float = 1.0,
                   h_hat=None, e_off: np.ndarray | None = None, **options: Any
                   ) -> ExperimentRun:
    """Adapt, measure while adapting, freeze, settle, measure; one controller, one seed."""
    params = params if params is not None else RigParams()
    fs, f0 = params.fs, params.f0
    n_ad = int(round(seconds * fs))
    n_set = int(round(settle * fs))
    n_me = int(round(measure * fs))
    require(n_ad >= n_me, "seconds", seconds, f">= measure = {measure}")
    t0 = time.perf_counter()
    ctrl = make_rig_controller(name, params, h_hat=h_hat, seed=seed, **options)
    rig = Rig(params, seed=seed)
    u1, e1, ek, _ = run_on_rig(rig, ctrl, n_ad)
    ctrl.freeze()
    u2, e2, _, v2 = run_on_rig(rig, ctrl, n_set + n_me, e0=ek, record_v=True)
    wall = time.perf_counter() - t0
    if e_off is None:
        e_off = _off_run(params, seed, n_ad + n_set + n_me)
    off_last = e_off[-n_me:]
    on_last = e2[-n_me:]
    info: dict[str, Any] = {"seconds": seconds, "settle": settle, "measure": measure,
                            "oversampling": params.oversampling}
    if hasattr(ctrl, "params") and hasattr(ctrl.params, "mu"):
        info["mu"] = ctrl.params.mu
    if "secondary_path" in getattr(ctrl, "info", {}):
        sp = ctrl.info["secondary_path"]
        info["h_hat_fit_percent"] = sp.fit_percent
        info["h_hat_residual_db"] = sp.info["residual_db"]
    if hasattr(ctrl, "n_updates"):
        info["n_updates"] = ctrl.n_updates
        info["n_identifications"] = ctrl.n_identifications
    info["u_rms_frozen_V"] = float(np.sqrt(np.mean(u2[-n_me:] ** 2)))
    return ExperimentRun(
        controller=ctrl.name, seed=seed,
        off=harmonic_amplitudes(off_last, fs, f0, N_HARM),
        on=harmonic_amplitudes(on_last, fs, f0, N_HARM),
        band=band_amplitudes(e1[-n_me:], fs, f0, N_HARM, half_width=24.0),
        e_off=off_last, e_on=on_last,
        stack_v_rms=float(np.sqrt(np.mean(v2[-n_me:] ** 2))), wall_s=wall, info=info)


def run_experiment_study(*, out: str | Path, json_path: str | Path | None = None,
                         seeds: tuple[int, ...] = (0, 1, 2), seconds: float = 12.0,
                         controllers: tuple[str, ...] = ("A1e", "A2e", "H", "INV"),
                         params: RigParams | None = None, figures: bool = True,
                         progress=None) -> dict[str, Any]:
    """``piezoavc reproduce experiment``: every controller and seed; JSON, CSV, figure.

    Returns the summary dict; ``summary["A1e"]["attenuation_db"]["1"]`` is the mean over
    seeds at 150 Hz (``"per_seed"`` holds every seed, ``"min"``/``"max"`` the spread).
    """
    from piezoavc import __version__
    from piezoavc.studies._output import staged_output, write_json

    params = params if params is not None else RigParams()
    runs: dict[str, list[ExperimentRun]] = {c: [] for c in controllers}
    paths = {}
    n_tot = int(round((seconds + 1.2) * params.fs))
    for seed in seeds:
        est = identify_rig_path(params, seed=seed)
        paths[seed] = est
        e_off = _off_run(params, seed, n_tot)
        for c in controllers:
            r = run_experiment(c, params, seed=seed, seconds=seconds, e_off=e_off,
                               h_hat=est.h if c.upper().startswith("A1") else None)
            if c.upper().startswith("A1"):
                r.info["h_hat_fit_percent"] = est.fit_percent
            runs[c].append(r)
            if progress is not None:
                progress(c, seed, r)
    summary: dict[str, Any] = {}
    for c, rs in runs.items():
        att = np.array([r.attenuation_db for r in rs])
        band = np.array([r.band_attenuation_db for r in rs])
        keys = [str(k) for k in range(1, N_HARM + 1)]
        summary[c] = {
            "attenuation_db": dict(zip(keys, att.mean(0).tolist(), strict=True)),
            "min": dict(zip(keys, att.min(0).tolist(), strict=True)),
            "max": dict(zip(keys, att.max(0).tolist(), strict=True)),
            "band_attenuation_db": dict(zip(keys, band.mean(0).tolist(), strict=True)),
            "per_seed": [r.to_dict() for r in rs],
            "paper_attenuation_db": dict(zip(keys, PAPER_ATTENUATION_DB[c], strict=True))
            if c in PAPER_ATTENUATION_DB else None,
        }
    off = np.array([20 * np.log10(rs[0].off / rs[0].off[0])
                    for rs in [[r] for rr in runs.values() for r in rr]])
    summary["control_off_db_re_150"] = {
        "rig": dict(zip([str(k) for k in range(1, N_HARM + 1)], off.mean(0).tolist(),
                        strict=True)),
        "read_from_paper": CONTROL_OFF_READ_DB}
    summary["secondary_path"] = {str(s): {"fit_percent": e.fit_percent,
                                          "residual_db": e.info["residual_db"],
                                          "magnitude": e.info["magnitude"],
                                          "phase_deg": e.info["phase_deg"]}
                                 for s, e in paths.items()}
    summary["settings"] = {"seeds": list(seeds), "seconds": seconds,
                           "rig": params.to_dict(), "version": __version__}
    with staged_output(out) as tmp:
        write_json(tmp / "experiment.json", summary)
        _write_table(tmp / "attenuation.csv", summary, controllers)
        (tmp / "summary.md").write_text(_markdown(summary, controllers, params))
        np.savez(tmp / "spectra.npz", **{f"{c}_seed{r.seed}_{k}": getattr(r, k)
                                        for c, rs in runs.items() for r in rs
                                        for k in ("e_off", "e_on")})
        if figures:
            from piezoavc.plotting.rig import plot_experiment

            fig = plot_experiment({c: rs[0] for c, rs in runs.items()}, fs=params.fs,
                                  f0=params.f0)
            fig.savefig(tmp / "fig17_error_spectra.png", dpi=120)
            import matplotlib.pyplot as plt

            plt.close(fig)
    if json_path is not None:
        Path(json_path).parent.mkdir(parents=True, exist_ok=True)
        write_json(Path(json_path), {c: {"attenuation_db": summary[c]["attenuation_db"]}
                                     for c in controllers})
    return summary


def _write_table(path: Path, summary: dict[str, Any], controllers) -> None:
    lines = ["controller,quantity,150Hz,300Hz,450Hz,600Hz"]
    for c in controllers:
        s = summary[c]
        for q in ("attenuation_db", "min", "max", "band_attenuation_db"):
            lines.append(f"{c},{q}," + ",".join(f"{s[q][k]:.2f}" for k in "1234"))
        if s["paper_attenuation_db"]:
            lines.append(f"{c},paper," + ",".join(f"{s['paper_attenuation_db'][k]:.1f}"
                                                   for k in "1234"))
    path.write_text("\n".join(lines) + "\n")


def target_checks(summary: dict[str, Any]) -> dict[str, bool]:
    """Issue 5's targets, evaluated on the mean frozen attenuations of ``summary`` (dB)."""
    def att(c):
        return np.array([summary[c]["attenuation_db"][k] for k in "1234"])

    out: dict[str, bool] = {}
    if "A1e" in summary:
        a1 = att("A1e")
        out["A1e >= 25 dB at 150 Hz"] = bool(a1[0] >= 25.0)
        out["A1e changes 300-600 Hz by -6...+4 dB"] = bool(np.all((-a1[1:] >= -6.0)
                                                              & (-a1[1:] <= 4.0)))
    if "A1e" in summary and "A2e" in summary:
        a1, a2 = att("A1e"), att("A2e")
        out["A2e >= 25 dB at 150 Hz"] = bool(a2[0] >= 25.0)
        out["A2e - A1e >= 3 dB at 300 Hz"] = bool(a2[1] - a1[1] >= 3.0)
        out["A2e - A1e >= 6 dB at 450 and 600 Hz"] = bool(np.all(a2[2:] - a1[2:] >= 6.0))
    if "A2e" in summary and "H" in summary:
        out["H beats A2e at every harmonic"] = bool(np.all(att("H") > att("A2e")))
    return out


def _order(n: int) -> str:
    if n == 0:
        return "no"
    return f"{n}{ {1: 'st', 2: 'nd', 3: 'rd'}.get(n, 'th') }-order"


def _markdown(summary: dict[str, Any], controllers, params: RigParams) -> str:
    seeds = summary["settings"]["seeds"]
    lines = ["# The §5 experiment on the virtual rig", "",
             f"Frozen weights after {summary['settings']['seconds']:g} s of adaptation; "
             f"attenuation in dB (positive = reduction), mean of seeds {seeds} "
             "(min ... max in brackets).", "",
             "| controller | 150 Hz | 300 Hz | 450 Hz | 600 Hz | paper |",
             "|---|---|---|---|---|---|"]
    for c in controllers:
        s = summary[c]
        cells = [f"{s['attenuation_db'][k]:.1f} ({s['min'][k]:.1f} ... {s['max'][k]:.1f})"
                 for k in "1234"]
        paper = (" / ".join(f"{v:.1f}" for v in s["paper_attenuation_db"].values())
                 if s["paper_attenuation_db"] else "-")
        lines.append(f"| {c} | " + " | ".join(cells) + f" | {paper} |")
    lines += ["", "Targets (issue 5):", ""]
    lines += [f"- {'PASS' if ok else 'FAIL'}: {name}"
              for name, ok in target_checks(summary).items()]
    off = summary["control_off_db_re_150"]
    lines += ["", "Control off, dB re 150 Hz (rig / read from the paper): " + ", ".join(
        f"{params.f0 * int(k):g} Hz {off['rig'][k]:.1f} / {v:.1f}"
        for k, v in off["read_from_paper"].items()), "",
        f"Rig chain: {_order(params.recon_order)} {params.recon_type} reconstruction at "
        f"{params.f_recon:g} Hz, {_order(params.aa_order)} {params.aa_type} anti-alias at "
        f"{params.f_aa:g} Hz, chain delay {params.chain_delay * params.fs:.2f} samples "
        f"(A2-d: G z^-{params.chain_delay_samples}), {params.oversampling} RK4 substeps.",
        "", "Files: `experiment.json` (everything, per seed), `attenuation.csv`, "
        "`spectra.npz` (error signals), `fig17_error_spectra.png`.", ""]
    return "\n".join(lines)
