"""Synthetic bench measurements from any model, through seeded sensor models.

Validate the identification pipeline end to end: simulate a
:class:`~piezoavc.hysteresis.PreisachModel` (``E -> P``) or a
:class:`~piezoavc.actuator.StackActuator` (``U -> P3, delta``) under a sine excitation
with a soft-start ramp (the initial transient cycles), then pass every channel through
a sensor: Sawyer-Tower capacitor (docs §6) or a direct polarization channel, a vibrometer
velocity or a displacement sensor, each with Gaussian noise, a DC offset and ADC
quantisation.

Noise and offsets are relative to the RMS of the clean channel (``noise=0.01`` is 1 % RMS
noise), so one number means the same on every channel.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from piezoavc.actuator.stack import PAPER_GEOMETRY, StackActuator, StackGeometry
from piezoavc.errors import ParameterError, require, require_positive
from piezoavc.hysteresis import PreisachModel
from piezoavc.identification.measurements import Measurement, write_measurement
from piezoavc.materials import EPSILON_0
from piezoavc.paper import PAPER_F0

__all__ = ["SensorModel", "SyntheticMeasurement", "excitation", "synthesize"]


@dataclass(frozen=True)
class SensorModel:
    """Seeded model of one measurement channel.

    Parameters
    ----------
    noise
        Gaussian noise standard deviation relative to the clean channel's RMS (-), >= 0.
    offset
        DC offset relative to the clean channel's RMS (-).
    adc_bits
        ADC resolution in bits (None: no quantisation); the full scale is
        ``full_scale`` times the channel's peak.
    full_scale
        ADC range over the channel's peak absolute value (-), > 1 avoids clipping.
    """

    noise: float = 0.0
    offset: float = 0.0
    adc_bits: int | None = None
    full_scale: float = 1.25

    def __post_init__(self) -> None:
        require(self.noise >= 0, "noise", self.noise, ">= 0 (relative RMS)")
        require(self.adc_bits is None or 2 <= int(self.adc_bits) <= 32, "adc_bits",
                self.adc_bits, "None or an integer 2..32")
        require_positive("full_scale", self.full_scale)

    def apply(self, x: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The measured channel for the clean signal ``x`` (same unit)."""
        x = np.asarray(x, float)
        rms = float(np.sqrt(np.mean(x**2))) or 1.0
        y = x + self.offset * rms + self.noise * rms * rng.standard_normal(x.size)
        if self.adc_bits is not None:
            fs = self.full_scale * float(np.max(np.abs(x))) + abs(self.offset) * rms
            lsb = 2 * fs / 2 ** int(self.adc_bits)
            y = np.clip(np.round(y / lsb) * lsb, -fs, fs)
        return y


def excitation(
    *,
    amplitude: float,
    frequency: float = PAPER_F0,
    samples_per_cycle: int = 60,
    n_cycles: int = 6,
    n_transient: int = 2,
    harmonic: tuple[float, float] | None = None,
    oversample: int = 1,
) -> tuple[np.ndarray, np.ndarray]:
    """Sine (optionally two-tone) excitation with a soft-start ramp over the first cycles.

    Parameters
    ----------
    amplitude
        Peak value of the steady excitation (unit of the caller: V or V/m).
    frequency
        Fundamental, Hz.
    samples_per_cycle
        Samples per fundamental period (``fs = frequency * samples_per_cycle``).
    n_cycles, n_transient
        Total cycles and how many of the first ones ramp the amplitude up linearly.
    harmonic
        ``(order, relative_amplitude)`` of a second tone; the sum is rescaled to
        ``amplitude`` peak.
    oversample
        Return the signal on a grid ``oversample`` times finer.

    Returns
    -------
    time, x : numpy.ndarray
        Times in s and the excitation.
    """
    require(n_cycles >= 1 and 0 <= n_transient < n_cycles, "n_transient", n_transient,
            f"0 <= n_transient < n_cycles={n_cycles}")
    m = int(samples_per_cycle) * int(oversample)
    n = int(n_cycles) * m
    phase = np.arange(n) / m  # in cycles
    x = np.sin(2 * np.pi * phase)
    if harmonic is not None:
        order, rel = harmonic
        x = x + rel * np.sin(2 * np.pi * order * phase + 0.3)
        one = np.linspace(0, 1, 20001)
        x = x / float(np.max(np.abs(np.sin(2 * np.pi * one) + rel * np.sin(2 * np.pi * order * one
                                                                              + 0.3))))
    ramp = np.minimum(phase / n_transient, 1.0) if n_transient > 0 else np.ones(n)
    return phase / frequency, amplitude * ramp * x


@dataclass(frozen=True, eq=False)
class SyntheticMeasurement:
    """Measured columns of a synthetic run and the clean signals behind them.

    Attributes
    ----------
    columns
        Measured signals as a file would hold them (``time``, ``voltage``, and
        ``polarization`` or ``sawyer_tower_voltage``, ``displacement`` or ``velocity``).
    metadata
        Scalars of the file (``series_capacitance``, ``electrode_area``).
    truth
        Clean signals: ``field`` (V/m), ``polarization`` (C/m^2), ``displacement`` (m).
    geometry
        Stack geometry used.
    seed
        Seed of the sensor noise.
    """

    columns: dict[str, np.ndarray]
    metadata: dict[str, float]
    truth: dict[str, np.ndarray]
    geometry: StackGeometry
    seed: int | None
    settings: dict[str, Any]

    def measurement(self) -> Measurement:
        """The columns validated and converted, as :func:`load_measurement` would return."""
        return Measurement.from_columns(self.columns, geometry=self.geometry, **self.metadata,
                                        source="<synthetic>")

    def write(self, path: str) -> Any:
        """Write the measured columns to a ``.csv``/``.npz``/``.mat`` file."""
        head = "synthetic piezoavc measurement: " + ", ".join(
            f"{k}={v}" for k, v in self.settings.items())
        return write_measurement(path, self.columns, metadata=self.metadata, header=head)


def synthesize(
    model: Any,
    *,
    amplitude: float | None = None,
    frequency: float = PAPER_F0,
    samples_per_cycle: int = 60,
    n_cycles: int = 6,
    n_transient: int = 2,
    harmonic: tuple[float, float] | None = None,
    geometry: StackGeometry | None = None,
    noise: float = 0.0,
    offset: float = 0.0,
    adc_bits: int | None = None,
    polarization_sensor: Literal["sawyer_tower", "direct"] = "sawyer_tower",
    motion_sensor: Literal["velocity", "displacement", "none"] = "velocity",
    series_capacitance: float = 10e-6,
    seed: int | None = 0,
    gain: float = 1.0,
) -> SyntheticMeasurement:
    """Simulate a bench run of ``model`` and measure it through sensor models.

    Parameters
    ----------
    model
        A :class:`~piezoavc.hysteresis.PreisachModel` (driven in field; no motion channel)
        or a :class:`~piezoavc.actuator.StackActuator` (driven in voltage).  A copy is run
        from the demagnetised state; ``model`` is not changed.
    amplitude
        Steady voltage amplitude in V (default: the field range's end, 100 V for the paper).
    frequency, samples_per_cycle, n_cycles, n_transient, harmonic
        Excitation, see :func:`excitation`.
    geometry
        Stack geometry (default: the actuator's, else the paper's).
    noise, offset, adc_bits
        Sensor model applied to every measured channel (:class:`SensorModel`); the
        source voltage gets the noise and quantisation but no offset.
    polarization_sensor
        ``"sawyer_tower"`` (column ``sawyer_tower_voltage``, docs §6) or ``"direct"``.
    motion_sensor
        ``"velocity"`` (vibrometer), ``"displacement"`` or ``"none"``.
    series_capacitance
        Sawyer-Tower capacitor ``c0`` in F.
    seed
        Seed of the sensor noise (``numpy.random.default_rng``).
    gain
        Stroke gain (-): the displacement (and velocity) is ``gain`` times the actuator's, as
        a platform's stack with a spread in its stroke moves
        (:meth:`~piezoavc.actuator.platform.Platform.stack_actuator`); the charge is the
        actuator's.
    """
    gain = require_positive("gain", gain)
    rng = np.random.default_rng(seed)
    is_stack = isinstance(model, StackActuator)
    if not is_stack and not isinstance(model, PreisachModel):
        raise ParameterError(f"model={type(model).__name__} is invalid: allowed a "
                             "PreisachModel or a StackActuator")
    g = geometry if geometry is not None else (model.geometry if is_stack else PAPER_GEOMETRY)
    hyst = model.hysteresis if is_stack else model
    if hyst is None:
        raise ParameterError("model.hysteresis=None is invalid: allowed a StackActuator with a "
                             "hysteresis model")
    e_lim = min(-hyst.e_min, hyst.e_max)
    if amplitude is None:
        amplitude = e_lim * g.layer_thickness
    require_positive("amplitude", amplitude)
    require(amplitude / g.layer_thickness <= e_lim * (1 + 1e-9), "amplitude", amplitude,
            f"<= {e_lim * g.layer_thickness:.6g} V (the model's field range)")
    over = 16 if (is_stack and motion_sensor == "velocity") else 1
    t_f, u_f = excitation(amplitude=amplitude, frequency=frequency,
                          samples_per_cycle=samples_per_cycle, n_cycles=n_cycles,
                          n_transient=n_transient, harmonic=harmonic, oversample=over)
    E_f = np.clip(g.field(u_f), hyst.e_min, hyst.e_max)
    if is_stack:
        act = StackActuator(g, model.material, model.coefficients, hyst)
        res = act.simulate(g.voltage(E_f))
        P_f, d_f = np.asarray(res.polarization), gain * np.asarray(res.displacement)
    else:
        h = model.copy()
        h.reset()
        P_f, d_f = h.run(E_f), None
    sl = slice(None, None, over)
    t, E, P = t_f[sl], E_f[sl], P_f[sl]
    sensor = SensorModel(noise=noise, offset=offset, adc_bits=adc_bits)
    cols: dict[str, np.ndarray] = {"time": t}
    meta: dict[str, float] = {}
    truth = {"field": E, "polarization": P}
    u_stack = g.voltage(E)
    if polarization_sensor == "sawyer_tower":
        # charge into the +U terminal = s n S D3; the capacitor carries it (docs §6)
        D = P + EPSILON_0 * E
        u0 = g.field_sign * g.n_layers * g.electrode_area * D / series_capacitance
        u_src = u_stack + u0
        cols["voltage"] = SensorModel(noise=noise, adc_bits=adc_bits).apply(u_src, rng)
        cols["sawyer_tower_voltage"] = sensor.apply(u0, rng)
        meta["series_capacitance"] = float(series_capacitance)
        meta["electrode_area"] = float(g.electrode_area)
    elif polarization_sensor == "direct":
        cols["voltage"] = SensorModel(noise=noise, adc_bits=adc_bits).apply(u_stack, rng)
        cols["polarization"] = sensor.apply(P, rng)
    else:
        raise ParameterError(f"polarization_sensor={polarization_sensor!r} is invalid: allowed "
                             "'sawyer_tower' or 'direct'")
    if d_f is not None and motion_sensor != "none":
        truth["displacement"] = d_f[sl]
        if motion_sensor == "velocity":
            v = np.gradient(d_f, t_f)[sl]
            truth["velocity"] = v
            cols["velocity"] = sensor.apply(v, rng)
        elif motion_sensor == "displacement":
            cols["displacement"] = sensor.apply(d_f[sl], rng)
        else:
            raise ParameterError(f"motion_sensor={motion_sensor!r} is invalid: allowed "
                                 "'velocity', 'displacement' or 'none'")
    settings = {"model": type(model).__name__, "amplitude_V": amplitude,
                "frequency_Hz": frequency, "samples_per_cycle": samples_per_cycle,
                "n_cycles": n_cycles, "n_transient": n_transient, "noise": noise,
                "offset": offset, "adc_bits": adc_bits, "seed": seed, "gain": gain}
    return SyntheticMeasurement(columns=cols, metadata=meta, truth=truth, geometry=g, seed=seed,
                                settings=settings)
