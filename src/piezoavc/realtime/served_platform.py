"""The platform served as a JACK client: N stacks and M accelerometers behind a real server.

:class:`PlatformServer` runs :class:`~piezoavc.actuator.platform.Platform` (docs/platform.md)
as a JACK client with ``N`` input ports ``command_1 .. command_N``, ``M`` output ports
``sensor_1 .. sensor_M`` and an output port ``reference``: the multichannel counterpart of
:class:`~piezoavc.realtime.served_rig.RigServer`, with its conventions (its module
docstring) and its helpers.  The JACK server paces it: every period (``frames`` samples) the
process callback reads the command blocks, runs the platform over them sample by sample
(:meth:`Platform.run <piezoavc.actuator.platform.Platform.run>`, the compiled per-sample
kernel) and writes the sensor and reference blocks.

Units (the ``[hardware]`` section, volts per full scale as for the served rig):

* command port (full scale) -> DAC V (``command_v_per_fs``) -> stack V
  (``amplifier_gain``), clipped to the stacks' voltage range;
* sensor (m/s^2) -> sensor V (``error_sensitivity``) -> card V (``error_conditioner_gain``)
  -> full scale (``error_v_per_fs``);
* reference: the base motion's drive ``sin(w0 n T)`` as 1 V amplitude -> full scale
  (``reference_v_per_fs``); zero while the base motion is off.

Frame ``k`` of a sensor port is the ADC sample at ``k T``: the platform returns the sample at
``(k + 1) T`` for the command of frame ``k``, so it goes out one frame later (``ADC(0) = 0``),
as the served rig's error does.

Wiring: every 20 ms the server connects itself to the ports of the clients whose names match
``peer`` (the multichannel backend's client,
:class:`~piezoavc.realtime.multichannel_backend.JackMultiBackend`, by default): its
``reference`` and ``sensor_j`` to the peer's inputs ``reference_channel`` and
``sensor_channels[j]``, the peer's outputs ``command_channels[i]`` to its ``command_i``
(1-based, in the ports' natural order), taking those peer ports off the system ports.

Reported latency (``status`` file): ``platform_delay_samples[i]`` is the whole-sample delay
``D_i`` of stack ``i`` on its nearest sensor (the path identified on the in-process quiet
platform, :func:`~piezoavc.control.multichannel.identify_multipath`, and the delay
``calibrate`` reports: the gain-delay fit at the harmonics, the candidate nearest the FIR's
peak tap), and
``latency_samples[i] = D_i + period`` (one cycle break in a loop of two JACK clients).
"""

from __future__ import annotations

import re
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from piezoavc.actuator.platform import Platform, PlatformParams
from piezoavc.control.multichannel import decentralised_pairs, identify_multipath
from piezoavc.control.path import PathModel
from piezoavc.errors import ParameterError, require
from piezoavc.paper import PAPER_F0
from piezoavc.realtime import units as U
from piezoavc.realtime.calibrate import _delay
from piezoavc.realtime.served_rig import open_client, serve_client, wire_peers

__all__ = ["PlatformServer", "platform_delay_samples"]


def platform_delay_samples(platform: Platform, *, n_harmonics: int = 3, n_taps: int = 64,
                           n_samples: int = 20000, seed: int = 0) -> list[int]:
    """Whole-sample delay of each stack on its nearest sensor, in process (module docstring)."""
    path = identify_multipath(platform, n_taps=n_taps, n_samples=n_samples, seed=seed)
    pairs = decentralised_pairs(platform.stacks_xy, platform.sensors_xy)
    return [_delay(PathModel.from_fir(path.h[int(j), i], platform.fs), platform.f0,
                          n_harmonics) for i, j in enumerate(pairs)]


class PlatformServer:
    """The platform as a JACK client (module docstring).

    Parameters
    ----------
    hardware
        The ``[hardware]`` section: volts per full scale, amplifier gain, accelerometer
        sensitivity and conditioner gain.
    params
        :class:`~piezoavc.actuator.platform.PlatformParams` (default: the default platform).
    f0
        Fundamental of the base motion, Hz.
    seed
        Sensor-noise seed.
    base
        Base motion on at the start (off for calibration and path identification).
    reference_channel, sensor_channels, command_channels
        The peer's ports (1-based): its input for the reference, its inputs for the sensors
        (default ``2 .. M + 1``) and its outputs for the commands (default ``1 .. N``).
    peer
        Regular expression of the JACK client names to wire to.
    name
        This client's name.
    """

    def __init__(self, hardware, params: PlatformParams | None = None, *, f0: float = PAPER_F0,
                 seed: int = 0, base: bool = True, reference_channel: int = 1,
                 sensor_channels: list[int] | None = None,
                 command_channels: list[int] | None = None,
                 peer: str = "piezoavc-multichannel", name: str = "piezoavc-platform") -> None:
        try:
            per_v, unit = U.sensitivity(hardware.error_sensitivity)
        except ValueError as exc:
            raise ParameterError(f"hardware.error_sensitivity={hardware.error_sensitivity!r} "
                                 f"is invalid: {exc}; allowed V per m/s^2") from None
        require(unit == "m/s^2", "hardware.error_sensitivity", hardware.error_sensitivity,
                "an accelerometer's sensitivity (V per m/s^2, e.g. '1000 mV/g')")
        self.client = open_client(name)
        fs = float(self.client.samplerate)
        self.platform = Platform(params, fs=fs, f0=f0, seed=seed, base=True)
        n, m = self.platform.n_actuators, self.platform.n_sensors
        sensor_channels = list(range(2, m + 2)) if sensor_channels is None else \
            list(sensor_channels)
        command_channels = list(range(1, n + 1)) if command_channels is None else \
            list(command_channels)
        for what, chans, k in (("sensor_channels", sensor_channels, m),
                               ("command_channels", command_channels, n)):
            if len(chans) != k or not all(isinstance(c, int) and c >= 1 for c in chans):
                self.client.close()
                one = "sensor" if what[0] == "s" else "stack"
                raise ParameterError(f"{what}={chans!r} is invalid: allowed {k} port numbers "
                                     f">= 1 (one per {one})")
        if reference_channel in sensor_channels or len(set(sensor_channels)) != m:
            self.client.close()
            raise ParameterError(f"sensor_channels={sensor_channels!r} is invalid: allowed "
                                 f"distinct inputs other than reference_channel = "
                                 f"{reference_channel}")
        self.hw = hardware
        self.f0 = float(f0)
        self.peer = re.compile(peer)
        self.reference_channel = int(reference_channel)
        self.sensor_channels = sensor_channels
        self.command_channels = command_channels
        # full scale -> stack V; m/s^2 -> full scale; reference V -> full scale
        self.stack_v_per_fs = float(hardware.command_v_per_fs * U.gain(hardware.amplifier_gain))
        self.fs_per_m_s2 = float(U.gain(hardware.error_conditioner_gain) / per_v
                                 / hardware.error_v_per_fs)
        self.fs_per_ref = 1.0 / float(hardware.reference_v_per_fs)
        p = self.platform
        self._arrays_on = p.arrays
        zero = np.zeros_like(p.arrays.base_sin)
        self._arrays_off = p.arrays._replace(base_sin=zero, base_cos=zero.copy())
        self.set_base(base)
        p.copy().run(np.zeros((64, n)))  # compile before the server calls us
        self.period = int(self.client.blocksize)
        self._u = np.zeros((max(self.period, 1) * 8, n))
        self._carry = np.zeros(m)  # the ADC samples of the next frame (ADC(0) = 0)
        self.xruns = 0
        self.periods = 0
        self.max_process_s = 0.0
        self.platform_delay: list[int] = []
        self._cmd = [self.client.inports.register(f"command_{i + 1}") for i in range(n)]
        self._sen = [self.client.outports.register(f"sensor_{j + 1}") for j in range(m)]
        self._ref = self.client.outports.register("reference")
        self.client.set_process_callback(self._process)
        self.client.set_xrun_callback(self._xrun)
        self._stop = threading.Event()

    def set_base(self, on: bool) -> None:
        """Switch the base motion (the disturbance) on or off while serving.

        It follows the platform's clock, so switching it back on resumes the same phase; the
        reference port is zero while it is off.
        """
        self.platform.arrays = self._arrays_on if on else self._arrays_off
        self.platform.base = bool(on)
        self.base = bool(on)

    # ---- JACK callbacks ---------------------------------------------------------------------
    def _process(self, frames: int) -> None:
        t0 = time.perf_counter()
        p = self.platform
        u = self._u[:frames]
        for i, port in enumerate(self._cmd):
            u[:, i] = port.get_array()
        u *= self.stack_v_per_fs
        np.nan_to_num(u, copy=False)
        np.clip(u, -p.u_max, p.u_max, out=u)
        base = self.base  # read once per period
        ref = p.reference(frames) if base else None
        a = p.run(u)  # a[k]: the sensors at (k + 1) T, so frame k + 1
        a *= self.fs_per_m_s2
        for j, port in enumerate(self._sen):
            out = port.get_array()
            out[0] = self._carry[j]
            out[1:] = a[:-1, j]
            self._carry[j] = a[-1, j]
        out = self._ref.get_array()
        if ref is None:
            out[:] = 0.0
        else:
            out[:] = ref * self.fs_per_ref
        self.periods += 1
        self.max_process_s = max(self.max_process_s, time.perf_counter() - t0)

    def _xrun(self, delay_usecs: float) -> None:
        self.xruns += 1

    # ---- wiring -----------------------------------------------------------------------------
    def _wire(self) -> None:
        outputs = [(self._ref, self.reference_channel), *zip(self._sen, self.sensor_channels)]
        wire_peers(self.client, self.peer, outputs=outputs,
                   inputs=list(zip(self._cmd, self.command_channels)))

    def status(self) -> dict[str, Any]:
        """What the server reports: rates, period, channel counts, delays, counters."""
        return {"fs": float(self.client.samplerate), "period": self.period,
                "n_actuators": self.platform.n_actuators, "n_sensors": self.platform.n_sensors,
                "platform_delay_samples": list(self.platform_delay),
                "latency_samples": [d + self.period for d in self.platform_delay],
                "base": self.base, "f0": self.f0, "xruns": self.xruns,
                "periods": self.periods, "max_process_s": self.max_process_s,
                "period_s": self.period / float(self.client.samplerate),
                "ports": [p.name for p in self._cmd + self._sen + [self._ref]]}

    def serve(self, seconds: float = 0.0, *, status_path: str | Path | None = None,
              on_ready=None) -> dict[str, Any]:
        """Activate, wire peers every 20 ms, until ``seconds`` (0: until :meth:`stop`)."""
        self.platform_delay = platform_delay_samples(self.platform.quiet(seed=0))
        return serve_client(self, seconds, status_path=status_path, on_ready=on_ready)

    def stop(self) -> None:
        """End :meth:`serve` (thread- and signal-safe)."""
        self._stop.set()
