"""Multichannel hardware in the loop: calibrate, identify path and run through an N x M backend.

The orchestration and writers of ``piezoavc calibrate``, ``piezoavc identify path`` and
``piezoavc run`` with a multichannel backend (``--backend jack-multi``, the ``[hardware]``
lists ``error_channels`` and ``command_channels``; docs/platform.md, "Through JACK"):

1. :func:`calibrate_multi_study` -> ``calibration.json``, ``channels.csv``,
   ``calibration.png``: per channel (command ``i`` on error ``i``, the other commands at
   zero) the latency (samples), the gains at the harmonics and the noise floor
   (:func:`~piezoavc.realtime.multichannel_backend.calibrate_channels`);
2. :func:`identify_multipath_study` -> ``path.json``, ``quality.csv``, ``path.png``: the
   M x N path through the backend (:func:`~piezoavc.control.multichannel.identify_multipath`
   on :class:`~piezoavc.realtime.multichannel_backend.MultiBackendPlant`), corrected to sine
   responses measured through it at the harmonics
   (:func:`~piezoavc.control.multichannel.refine_at_harmonics`), with its quality per pair;
   :func:`load_multipath` reads it back into a :class:`~piezoavc.control.multichannel.MultiPath`;
3. :func:`run_multi` -> the platform run's folder (``result.json`` with
   ``level_db[sensor][harmonic]`` and per-sensor ``attenuation_db``, ``levels.csv``,
   ``spectra.png``, ``summary.md``: the writer of ``simulate --plant platform``,
   :func:`~piezoavc.studies.platform.write_platform_result`) plus ``signals.npz``: the
   control-off baseline measured first, then A1 (multiple-error FxLMS on the path) or H
   (block sensitivity from the measured harmonic responses) through the backend
   (:func:`~piezoavc.realtime.multichannel_backend.run_loop`).

Units: commands in DAC volts (``[hardware]`` ``amplifier_gain`` gives the stack's), errors in
card volts; levels and figures at the sensor (``error_sensitivity`` and
``error_conditioner_gain``: m/s^2 for an accelerometer).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from piezoavc.analysis.harmonics import harmonic_amplitudes, period_samples
from piezoavc.control import multichannel as MC
from piezoavc.control.harmonic import make_multi_h
from piezoavc.errors import ParameterError, require
from piezoavc.plotting.style import new_figure, save
from piezoavc.realtime.backend import BackendPlant
from piezoavc.realtime.calibrate import noise_floor
from piezoavc.realtime.multichannel_backend import (
    ChannelPair,
    MultiBackendPlant,
    calibrate_channels,
    run_loop,
)
from piezoavc.simulation.platform import PlatformRun
from piezoavc.studies._output import write_json
from piezoavc.studies.platform import run_data, write_platform_result

__all__ = ["CONTROLLERS", "SINE_AMPLITUDE_V", "calibrate_multi_study", "check_multipath",
           "identify_multipath_study", "load_multipath", "run_multi"]

CONTROLLERS = ("A1", "H")
"""The controllers of a multichannel run through a backend (A2 and INV need per-stack
hysteresis models, which a backend does not have)."""

SINE_AMPLITUDE_V = 2.0
"""Amplitude of the sine responses measured at the harmonics by ``identify path``, DAC V (at
most ``command_limit / 3``): near the commands the controllers converge to on the served
platform (20 V at the stack), so the stacks' gain there is the one measured."""

IDENT_TAPS_BEYOND_LATENCY = 128
"""FIR taps of the path beyond the backend's latency + 4 blocks (as the single-axis path)."""

A1_TAPS = 128
"""A1's control filter length, taps."""

A1_TIME_CONSTANT = 0.1
"""A1's normalised step: the single-axis rule for this time constant, s (docs §10.3)."""

"""H's block (whole periods of f0), s."""


def _taps(be) -> int:
    return int(be.latency + 4 * be.block + IDENT_TAPS_BEYOND_LATENCY)


def _excitation(cfg, excitation: float) -> float:
    lim = cfg.hardware.command_limit
    require(0 < excitation <= lim / 3, "--excitation", excitation,
            f"0 < std <= command_limit / 3 = {lim / 3:g} V (3 sigma clip within the limit)")
    return float(excitation)


def _layout(be) -> dict[str, Any]:
    return {"error_channels": list(be.errors), "command_channels": list(be.commands),
            "reference_channel": int(be.reference), "block": int(be.block),
            "backend_latency": int(be.latency), "fs": float(be.fs)}


def _summary(out: Path, title: str, lines: list[str], files: list[str]) -> None:
    listed = ", ".join(f"`{f}`" for f in files if f)
    (out / "summary.md").write_text("\n".join([f"# piezoavc {title}", "", *lines, "",
                                               f"Files: {listed}.", ""]), encoding="utf-8")


# -- 1. calibration per channel ---------------------------------------------------------------
def calibrate_multi_study(be, cfg, out: Path, *, f0: float, n_harmonics: int,
                          excitation: float, n_samples: int, seed: int = 0,
                          average: bool = False, **checks: Any) -> dict[str, Any]:
    """Latency, gains and noise floor of every channel through ``be``; writes
    ``calibration.json``, ``channels.csv``, ``calibration.png`` and ``summary.md``.

    Command ``i`` is calibrated on error ``i`` (the lists' order), the other commands at
    zero, by :func:`~piezoavc.realtime.calibrate.calibrate` (``checks``: ``repeats``,
    ``max_disturbed``, ``min_fit``).  ``excitation``: std of the white-noise command, DAC
    V; ``n_samples`` per channel.
    """
    require(not average, "--average", average, "off with a multichannel backend (the "
            "disturbance off: the shaker switched off by hand)")
    std = _excitation(cfg, excitation)
    hw = cfg.hardware
    cals = calibrate_channels(be, list(range(be.n_actuators)), f0=f0,
                              u_max=hw.command_limit, identification_std=std,
                              n_harmonics=n_harmonics, n_taps=_taps(be), n_samples=n_samples,
                              seed=seed, xrun_rate=float(hw.max_xruns) / hw.xrun_window_s,
                              **checks)
    firs = [np.asarray(c.pop("_h"), float) for c in cals]
    u = hw.units()
    for c, h in zip(cals, firs, strict=True):
        c["n_taps"] = int(h.size)
        c["command_channel"] = int(be.commands[c["actuator"]])
        c["error_channel"] = int(be.errors[c["sensor"]])
        c["magnitude_per_stack_v"] = [m * u["error_per_v"] / u["stack_v_per_v"]
                                      for m in c["magnitude"]]
    data = {"kind": "calibrate-multi", **_layout(be), "f0": f0, "n_harmonics": n_harmonics,
            "excitation_std_v": std, "n_samples": n_samples, "seed": seed,
            "backend": repr(be), "units": u, "channels": cals,
            "hardware": hw.model_dump()}
    write_json(out / "calibration.json", data)
    ks = range(1, len(cals[0]["magnitude"]) + 1)
    rows = ["command_channel,error_channel,latency_samples,peak_tap,round_trip_s,gain_v_per_v,"
            + ",".join(f"magnitude_{k}f0_v_per_v,phase_{k}f0_deg" for k in ks)
            + ",fit_percent,noise_error_rms_v,noise_reference_rms_v,late_blocks,xruns"]
    for c in cals:
        nf = c["noise_floor"]
        rows.append(f"{c['command_channel']},{c['error_channel']},{c['latency_samples']},"
                    f"{c['peak_tap']},{c['round_trip_s']:.6g},{c['gain']:.6g},"
                    + ",".join(f"{m:.6g},{p:.4f}" for m, p in zip(c["magnitude"],
                                                                  c["phase_deg"], strict=True))
                    + f",{c['fit_percent']:.4f},{nf['error_rms_v']:.6g},"
                    f"{nf['reference_rms_v']:.6g},{c['late_blocks']},{c['xruns']}")
    (out / "channels.csv").write_text("\n".join(rows) + "\n")
    fig = _plot_calibration(cals, firs, be.fs, out)
    lat = [c["latency_samples"] for c in cals]
    same = ("the same on every channel" if len(set(lat)) == 1
            else f"{max(lat) - min(lat)} samples apart between channels")
    line = (f"calibrate ({be.n_actuators} channels through {be!r}): latency "
            + "/".join(str(v) for v in lat) + f" samples ({same}), gain at f0 "
            + "/".join(f"{c['magnitude'][0]:.4g}" for c in cals) + " V/V, fit "
            + "/".join(f"{c['fit_percent']:.1f}" for c in cals) + " %; late blocks "
            f"{sum(c['late_blocks'] for c in cals)}, xruns {sum(c['xruns'] for c in cals)}")
    head = ["| command | error | latency (samples) | peak tap | "
            + " | ".join(f"\\|H\\| at {k}f0 (V/V), phase (deg)" for k in ks)
            + " | fit (%) | error noise (V rms) |", "|---" * (6 + len(ks)) + "|"]
    for c in cals:
        head.append(f"| {c['command_channel']} | {c['error_channel']} | "
                    f"{c['latency_samples']} | {c['peak_tap']} | "
                    + " | ".join(f"{m:.4g}, {p:.1f}" for m, p in zip(
                        c["magnitude"], c["phase_deg"], strict=True))
                    + f" | {c['fit_percent']:.2f} | {c['noise_floor']['error_rms_v']:.3g} |")
    text = [line + ".", "",
            f"Command i is calibrated on error i (the [hardware] lists' order), the other "
            f"commands at zero; white noise of {std:g} V rms (clip {3 * std:g} V), "
            f"{n_samples} samples per channel; the backend's own latency is "
            f"{be.latency} samples (blocks of {be.block}). Gains in card volts per DAC volt "
            f"(times {u['error_per_v'] / u['stack_v_per_v']:.4g} for {u['error_unit']} per "
            "volt at the stack).", "", *head]
    _summary(out, f"calibrate --backend {_name(be)}", text,
             ["calibration.json", "channels.csv", fig])
    return {"line": line, "channels": cals}


def _plot_calibration(cals, firs, fs: float, out: Path) -> str:
    fig, (a1, a2) = new_figure(1, 2, figsize=(9, 3.4))
    for c, h in zip(cals, firs, strict=True):
        lab = f"out {c['command_channel']} -> in {c['error_channel']}"
        line, = a1.plot(np.arange(h.size), h, lw=0.8, label=lab)
        a1.axvline(c["latency_samples"], color=line.get_color(), lw=0.6, ls="--")
        f = np.linspace(0, fs / 2, 512)[1:]
        z = np.exp(-2j * np.pi * np.outer(f, np.arange(h.size)) / fs)
        a2.semilogy(f, np.maximum(np.abs(z @ h), 1e-12), lw=0.8, color=line.get_color())
        a2.plot(c["harmonics_hz"], c["magnitude"], "o", ms=4, color=line.get_color())
    a1.set_xlim(0, min(len(firs[0]), max(c["latency_samples"] for c in cals) + 80))
    a1.set_xlabel("tap (samples); dashed: the latency")
    a1.set_ylabel("error V per command V")
    a1.legend(fontsize=7)
    a2.set_xlabel("frequency (Hz); dots: the gains at the harmonics")
    a2.set_ylabel("|H| (V/V)")
    for ax in (a1, a2):
        ax.grid(alpha=0.3)
    fig.suptitle("per-channel calibration: command i -> error i through the backend "
                 "(identified FIR)", fontsize=9)
    return save(fig, out / "calibration.png")


# -- 2. the M x N path ------------------------------------------------------------------------
def _quiet(be, cfg, f0: float, what: str) -> list[dict[str, Any]]:
    """The noise floor of every error input and the reference (the command at zero),
    refused when a line runs on either (the disturbance on), as
    :func:`~piezoavc.realtime.calibrate.check_quiet` does for one channel."""
    floors = []
    for j in range(be.n_sensors):
        plant = BackendPlant(ChannelPair(be, 0, j), u_max=cfg.hardware.command_limit)
        floor = noise_floor(plant)
        found = [(name, floor[f"{name}_lines"][0]) for name in ("error", "reference")
                 if floor.get(f"{name}_lines")]
        if found:
            txt = "; ".join(f"the {name} input {be.errors[j] if name == 'error' else be.reference}"
                            f" has a line at {ln['freq_hz']:.0f} Hz, {ln['amplitude']:.3g} V "
                            f"peak, {ln['above_floor_db']:.0f} dB above its noise floor"
                            for name, ln in found)
            raise ParameterError(f"{what} is invalid with a running disturbance ({txt}): "
                                 "allowed the shaker off")
        floors.append(floor)
    return floors


def identify_multipath_study(be, cfg, out: Path, *, f0: float, n_harmonics: int,
                             excitation: float, n_samples: int, seed: int = 0,
                             average: bool = False, max_disturbed: int = 2,
                             **_checks: Any) -> dict[str, Any]:
    """The M x N path through ``be``; writes ``path.json``, ``quality.csv``, ``path.png``
    and ``summary.md``.

    The inputs are checked quiet first (a line on the reference or an error refuses: the
    shaker must be off); then white noise of ``excitation`` V rms on every command at once
    for ``n_samples``, the least-squares FIR matrix, and for each command alone a sine of
    :data:`SINE_AMPLITUDE_V` at each harmonic ``1..n_harmonics`` (the FIR corrected to those
    responses, which ``run`` uses: H's block sensitivity).  More than ``max_disturbed`` late
    blocks and xruns during the noise refuse (measure again).
    """
    require(not average, "--average", average, "off with a multichannel backend (the "
            "disturbance off: the shaker switched off by hand)")
    std = _excitation(cfg, excitation)
    lim = float(cfg.hardware.command_limit)
    floors = _quiet(be, cfg, f0, "identify path")
    mp = MultiBackendPlant(be, u_max=lim, identification_std=std)
    raw = MC.identify_multipath(mp, n_taps=_taps(be), n_samples=n_samples, seed=seed)
    counters = dict(mp.counters)
    bad = counters["missed"] + counters["xruns"]
    if bad > max_disturbed:
        raise ParameterError(f"identify path: {counters['missed']} late blocks and "
                             f"{counters['xruns']} xruns during the excitation is invalid: "
                             f"allowed at most --max-disturbed={max_disturbed} (measure "
                             "again on a quieter machine)")
    ks = tuple(range(1, n_harmonics + 1))
    amp = min(SINE_AMPLITUDE_V, lim / 3)
    path = MC.refine_at_harmonics(raw, mp, f0, harmonics=ks, amplitude=amp, seed=seed)
    # how far the noise FIR was from the sine responses at the harmonics, per pair
    fir = raw.response([k * f0 for k in ks])
    meas = np.array([path.measured[k * f0] for k in ks])
    own = np.max(np.abs(meas), axis=1, keepdims=True)  # each command's largest response
    corr = np.abs(fir - meas) / np.maximum(own, 1e-300)
    info = {**_layout(be), "f0": f0, "n_harmonics": n_harmonics, "std": std,
            "clip": mp.identification_clip, "n_samples": n_samples, "seed": seed,
            "sine_amplitude_v": amp, "late_blocks": counters["missed"],
            "xruns": counters["xruns"], "backend": repr(be),
            "correction_at_harmonics": corr.tolist(),
            "noise_floor": [{"error_channel": int(c), "error_rms_v": f["error_rms_v"],
                             "reference_rms_v": f["reference_rms_v"]}
                            for c, f in zip(be.errors, floors, strict=True)]}
    data = _multipath_dict(path, info)
    write_json(out / "path.json", data)
    rows = ["error_channel,command_channel,quality_db,"
            + ",".join(f"magnitude_{k}f0_v_per_v,phase_{k}f0_deg,correction_{k}f0"
                       for k in ks)]
    for j in range(be.n_sensors):
        for i in range(be.n_actuators):
            rows.append(f"{be.errors[j]},{be.commands[i]},{path.quality_db[j, i]:.4f},"
                        + ",".join(f"{abs(meas[m, j, i]):.6g},"
                                   f"{math.degrees(np.angle(meas[m, j, i])):.4f},"
                                   f"{corr[m, j, i]:.4g}" for m in range(len(ks))))
    (out / "quality.csv").write_text("\n".join(rows) + "\n")
    fig = _plot_multipath(raw, path, be, f0, ks, out)
    q = path.quality_db
    line = (f"identify path: {be.n_sensors} x {be.n_actuators} (errors x commands), "
            f"{path.h.shape[2]} taps at {path.fs:g} Hz through {be!r}, excitation {std:g} V "
            f"rms on every command; quality per pair {q.min():.1f} to {q.max():.1f} dB, "
            f"residual per error " + "/".join(f"{r:.1f}" for r in path.residual_db)
            + f" dB; sine responses at {len(ks)} harmonics ({amp:g} V), the noise FIR within "
            f"{100 * corr[0].max():.1f} % of them at f0; late blocks {counters['missed']}, "
            f"xruns {counters['xruns']}")
    tab = ["| error \\ command | " + " | ".join(str(c) for c in be.commands) + " |",
           "|---" * (be.n_actuators + 1) + "|"]
    for j in range(be.n_sensors):
        tab.append(f"| {be.errors[j]} | " + " | ".join(
            f"{q[j, i]:.1f} dB, \\|H(f0)\\| {abs(meas[0, j, i]):.3g} V/V" for i in
            range(be.n_actuators)) + " |")
    text = [line + ".", "",
            "Quality per pair: the residual of the error re the part of it the pair explains, "
            "dB (lower is better; docs/platform.md, Multichannel identification). The path "
            "in `path.json` is the FIR corrected to the sine responses at the harmonics "
            f"(`measured`), which `piezoavc run --backend {_name(be)} --path` reads.", "", *tab]
    _summary(out, f"identify path --backend {_name(be)}", text,
             ["path.json", "quality.csv", fig])
    return {"path": path, "line": line}


def _multipath_dict(path, info: dict[str, Any]) -> dict[str, Any]:
    return {**path.to_dict(), "info": info}


def load_multipath(file: str | Path):
    """The :class:`~piezoavc.control.multichannel.MultiPath` of a ``path.json`` of
    ``identify path --backend jack-multi`` and its ``info`` (one-line error otherwise)."""
    file = Path(file)
    try:
        d = json.loads(file.read_text("utf-8"))
        return MC.MultiPath.from_dict(d), dict(d["info"])
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise ParameterError(f"--path={str(file)!r} is invalid ({exc}): allowed a path.json "
                             "written by piezoavc identify path --backend jack-multi") from None


def check_multipath(file: str | Path, path, info: dict[str, Any], be, *,
                    f0: float | None = None) -> None:
    """Refuse (one line naming ``file``) a path whose channels, rate, block or latency are not
    ``be``'s, or whose sine responses were measured at another ``f0`` (Hz)."""
    n_s, n_a = path.shape
    if (n_s, n_a) != (be.n_sensors, be.n_actuators) or \
            list(info.get("error_channels", be.errors)) != list(be.errors) or \
            list(info.get("command_channels", be.commands)) != list(be.commands):
        raise ParameterError(
            f"--path={str(file)!r} is invalid: its path is {n_s} x {n_a} (errors x commands, "
            f"error_channels {info.get('error_channels')}, command_channels "
            f"{info.get('command_channels')}), the configuration's [hardware] lists give "
            f"{be.n_sensors} x {be.n_actuators} (error_channels {list(be.errors)}, "
            f"command_channels {list(be.commands)}); allowed a path identified with those")
    if abs(path.fs - be.fs) > 1e-9 * be.fs:
        raise ParameterError(f"--path={str(file)!r} is invalid: identified at {path.fs:g} Hz, "
                             f"the backend runs at {be.fs:g} Hz; allowed a path at {be.fs:g} Hz")
    if int(info.get("backend_latency", be.latency)) != be.latency or \
            int(info.get("block", be.block)) != be.block:
        raise ParameterError(f"--latency={be.latency} / --block={be.block} is invalid: the path "
                             f"{str(file)!r} was identified with latency "
                             f"{info.get('backend_latency')} and block {info.get('block')}; "
                             "allowed those (the latency is part of the path)")
    if f0 is not None and abs(float(info.get("f0", f0)) - f0) > 1e-9 * f0:
        raise ParameterError(f"f0={f0:g} is invalid with --path={str(file)!r}: its sine "
                             f"responses were measured at the harmonics of {info['f0']:g} Hz; "
                             f"allowed [scenario] f0 = {info['f0']:g} (or identify it again)")


def _plot_multipath(raw, path, be, f0: float, ks, out: Path) -> str:
    n_s, n_a = path.shape
    fig, axes = new_figure(n_s, n_a, figsize=(2.6 * n_a + 0.8, 2.0 * n_s + 0.8),
                           squeeze=False, sharex=True, sharey=True)
    f = np.linspace(0, path.fs / 2, 400)[1:]
    h_raw, h_ref = np.abs(raw.response(f)), np.abs(path.response(f))
    fk = [k * f0 for k in ks]
    for j in range(n_s):
        for i in range(n_a):
            ax = axes[j, i]
            ax.semilogy(f, np.maximum(h_raw[:, j, i], 1e-12), lw=0.7, color="0.6",
                        label="FIR from noise")
            ax.semilogy(f, np.maximum(h_ref[:, j, i], 1e-12), lw=0.8, color="C0",
                        label="corrected at the harmonics")
            ax.plot(fk, [abs(path.measured[x][j, i]) for x in fk], "o", ms=3, color="C3",
                    label="sine response")
            ax.set_title(f"out {be.commands[i]} -> in {be.errors[j]}: "
                         f"{path.quality_db[j, i]:.1f} dB", fontsize=8)
            ax.grid(alpha=0.3)
            if j == n_s - 1:
                ax.set_xlabel("frequency (Hz)", fontsize=8)
            if i == 0:
                ax.set_ylabel("|H| (V/V)", fontsize=8)
    axes[0, 0].legend(fontsize=6)
    fig.suptitle(f"{n_s} x {n_a} path through the backend: |H| per pair (error V per command "
                 "V), quality per pair in dB", fontsize=9)
    return save(fig, out / "path.png")


# -- 3. the run -------------------------------------------------------------------------------
def _name(be) -> str:
    """The backend's registered name (``--backend NAME``)."""
    return getattr(be, "backend_name", "jack-multi")


def _controller(name: str, path, info: dict[str, Any], x_off: np.ndarray, *, f0: float,
                fs: float, u_max: float):
    if name == "A1":
        return MC.make_multichannel(path, x_off, n_taps=A1_TAPS, mu_bar=MC.stable_mu_bar(
            path, f0, time_constant=A1_TIME_CONSTANT), v_max=u_max)
    # H identifies its own block Jacobian in the loop (perturbations of u_max / 200, the
    # simulated platform's 0.5 V of 100 V); the path gives the channel counts
    n_s, n_a = path.shape
    return make_multi_h(n_a, n_s, f0=f0, fs=fs, n_harmonics=int(info.get("n_harmonics", 1)),
                        u_max=u_max, min_step=u_max / 200)


def _describe_controller(ctrl) -> str:
    if isinstance(ctrl, MC.MultiFxLMS):
        return (f"A1 (multiple-error FxLMS, {ctrl.n_taps} taps, normalised step for a "
                f"{A1_TIME_CONSTANT:g} s time constant)")
    return repr(ctrl)


def _levels(e: np.ndarray, fs: float, f0: float, n_h: int) -> dict[int, dict[int, float]]:
    """``level[sensor][harmonic]``, dB re 1 (the unit of ``e``, peak)."""
    return {j: {k + 1: float(20 * np.log10(max(a, 1e-300))) for k, a in
                enumerate(harmonic_amplitudes(e[:, j], fs, f0, n_h))}
            for j in range(e.shape[1])}


def run_multi(be, cfg, out: Path, *, path, info: dict[str, Any], controller: str,
              seconds: float, baseline_seconds: float, f0: float, n_harmonics: int,
              measure: float = 1.0, path_file: str = "") -> dict[str, Any]:
    """A1 or H through ``be`` on the identified ``path``, against the control-off baseline
    measured first; writes the platform run's folder into ``out`` (module docstring).

    ``seconds`` of control, ``baseline_seconds`` of control off (both s); the levels are
    read over the last ``measure`` s of each (whole periods of ``f0``), at the sensor.
    """
    require(controller in CONTROLLERS, "--controller", controller,
            f"{' or '.join(CONTROLLERS)} with a multichannel backend (A2 and INV need "
            "per-stack hysteresis models)")
    fs = float(be.fs)
    lim = float(cfg.hardware.command_limit)
    per = period_samples(f0, fs)
    n_meas = per * max(1, int(round(measure * fs / per)))
    require(n_meas <= int(baseline_seconds * fs) and n_meas <= int(seconds * fs) // 2,
            "[scenario] measure", measure, f"at most the baseline ({baseline_seconds:g} s) "
            f"and half the run ({seconds:g} s)")
    base = run_loop(be, None, seconds=baseline_seconds)
    x_amp = float(harmonic_amplitudes(base["x"][-n_meas:], fs, f0, 1)[0])
    require(x_amp > 1e-6 and math.isfinite(x_amp), "reference", x_amp,
            f"a reference at {f0:g} Hz on input {be.reference} (the shaker on)")
    ctrl = _controller(controller, path, info, base["x"][-n_meas:], f0=f0, fs=fs, u_max=lim)
    on = run_loop(be, ctrl, seconds=seconds)
    u = cfg.hardware.units()
    k = float(u["error_per_v"])
    e_off = k * base["e"][-n_meas:]
    e_on = k * on["e"][-n_meas:]
    lv_off, lv_on = _levels(e_off, fs, f0, n_harmonics), _levels(e_on, fs, f0, n_harmonics)
    att = {j: {h: lv_off[j][h] - lv_on[j][h] for h in lv_off[j]} for j in lv_off}
    diverged = bool(on["diverged"])
    u_peak = float(np.max(np.abs(on["u"]), initial=0.0))
    # per stack, the share of the samples whose command reached command_limit (docs §10.9)
    sat = tuple(float(np.mean(np.abs(on["u"][:, i]) >= lim)) for i in range(be.n_actuators))
    r = PlatformRun(saturated_fraction=sat, controller=controller, level_off_db=lv_off,
                    level_on_db=lv_on,
                    attenuation_db=att, diverged=diverged,
                    sample=on["sample"], cause=on["cause"],
                    quality_db=path.quality_db, u_peak=u_peak * float(u["stack_v_per_v"]),
                    e_off=e_off, e_on=e_on, f0=f0, fs=fs, seed=0, seconds=seconds)
    data = {"kind": "platform", "plant": "backend", **run_data(r),
            "scenario": {"f0": f0, "fs": fs, "n_harmonics": n_harmonics, "seconds": seconds,
                         "measure": n_meas / fs, "baseline_seconds": baseline_seconds},
            "quality_db": path.quality_db.tolist(), "backend": repr(be), **_layout(be),
            "path": str(path_file), "reference_amplitude_v": x_amp,
            "command_peak_v": u_peak, "units": u,
            "late_blocks": {"baseline": base["missed"], "run": on["missed"]},
            "xruns": {"baseline": base["xruns"], "run": on["xruns"]},
            "saturated_fraction": dict(enumerate(sat)),
            "controller_state": _describe_controller(ctrl), "hardware": cfg.hardware.model_dump()}
    np.savez(out / "signals.npz", fs=fs, baseline_x=base["x"], baseline_e=base["e"],
             x=on["x"], e=on["e"], u=on["u"])
    eu = u["error_unit"]
    describe = [
        f"Through {be!r}: {be.n_actuators} commands (outputs {list(be.commands)}), "
        f"{be.n_sensors} errors (inputs {list(be.errors)}), reference on input "
        f"{be.reference} ({x_amp:.3g} V at f0); path `{path_file}` ({path.h.shape[2]} taps, "
        f"quality {path.quality_db.min():.1f} to {path.quality_db.max():.1f} dB per pair).",
        "",
        f"f0 = {f0:g} Hz, fs = {fs:g} Hz; {baseline_seconds:g} s control off (the baseline, "
        f"measured first), then {seconds:g} s of {_describe_controller(ctrl)}; the last "
        f"{n_meas / fs:g} s of each measured (whole periods); levels dB re 1 {eu} (peak) at "
        "the sensor, attenuation = off - on (positive: a reduction). Largest command "
        f"{u_peak:.3g} V at the card ({r.u_peak:.3g} V at the stack; the card's full scale "
        f"{cfg.hardware.command_v_per_fs:g} V). Late blocks {on['missed']}, xruns "
        f"{on['xruns']} (baseline: {base['missed']}, {base['xruns']})."]
    if controller == "H":
        describe += ["", f"H adapts through the whole run, the measured windows included: "
                     f"every {ctrl.params.reidentify_every} steps it identifies its Jacobian "
                     f"again, perturbing one gain at a time by at least "
                     f"{ctrl.params.min_step:.3g} V for two {ctrl.B}-sample blocks; the steps "
                     "between blocks raise the broadband floor of the error (see the total "
                     "rms), not its lines."]
    if u_peak > lim:
        describe += ["", f"**The command left the range:** {u_peak:.3g} V beyond command_limit "
                     f"= {lim:g} V (clipped by the card at {cfg.hardware.command_v_per_fs:g} V); "
                     "the loop did not converge (late blocks play zeros: see their count)."]
    figs = write_platform_result(out, r, data, heading=f"# piezoavc run --backend {_name(be)} "
                                 f"--controller {controller}", describe=describe,
                                 n_harmonics=n_harmonics,
                                 title=f"{controller} through the backend: every sensor, "
                                 "control off (baseline) and on")
    line = (f"{controller} through {be.n_actuators} x {be.n_sensors} channels, {seconds:g} s: "
            "attenuation at f0 per sensor " + ", ".join(
                f"{j}: {a:.1f} dB" for j, a in data["attenuation_db"].items())
            + f" against the measured baseline; late blocks {on['missed']}, xruns "
            f"{on['xruns']}")
    return {**data, "line": line, "figures": figs}
