"""N-output, M-input backends, a JACK client and a PortAudio card, with per-channel calibration.

Two devices behind one set of rings (:class:`_MultiRings`): :class:`JackMultiBackend`, a JACK
client (the ``jack`` package) with as many ports as it registers, on any server, wired to
a card's ``system:`` ports or to a served peer
(:class:`~piezoavc.realtime.served_platform.PlatformServer` wires itself); and
:class:`SoundDeviceMultiBackend`, one full-duplex PortAudio stream (``sounddevice``) of
``max(reference, errors)`` inputs and ``max(commands)`` outputs, for any card PortAudio
reaches (ALSA, CoreAudio, WASAPI, JACK).  On JACK, PortAudio's device has the server's
*physical* ports (two in, two out on the dummy driver's default), so a 3 x 3 platform needs a
server with four of each (CI's: ``jackd -d dummy -C 4 -P 4``).

Both are :class:`~piezoavc.realtime.sounddevice_backend.SoundDeviceBackend` with channel
maps as lists: inputs ``1 .. K`` (the JACK client's ports ``in_1 .. in_K``), outputs ``1 ..
L``; ``reference_channel`` and ``error_channels`` (M of them) pick inputs,
``command_channels`` (N) outputs.  The device's callback only moves samples between it and
preallocated rings indexed by the absolute sample number; :meth:`~_MultiRings.read` returns
``(reference (B,), errors (B, M))`` in volts, :meth:`~_MultiRings.write` takes the
commands ``U (B, N)`` in DAC volts for output samples ``jB + latency ...`` (a sample not
written in time plays zero and is counted: the latency never drifts), as the sound-card
backend's module docstring says.  No resampling and no DC blocker here (the controllers'
rate is the device's).

Calibration through the backend (docs/hardware.md, as :mod:`piezoavc.realtime.calibrate`):

* :class:`ChannelPair` is one actuator and one sensor of the backend as a 1 x 1 backend (the
  other commands at zero), so :func:`calibrate_channels` runs
  :func:`~piezoavc.realtime.calibrate.calibrate` on each actuator and its nearest sensor:
  latency (samples) and gain at the harmonics per channel;
* :class:`MultiBackendPlant` is the backend as an M x N loop plant (``run(U (n, N)) -> E (n,
  M)`` in the closed loop's convention, as :class:`~piezoavc.realtime.backend.BackendPlant`),
  so :func:`~piezoavc.control.multichannel.identify_multipath` identifies the M x N path
  through it (uncorrelated noise on all N outputs, least squares FIR matrix) with the
  backend's latency and the server's cycle break inside it.
"""

from __future__ import annotations

import copy
import math
import sys
import threading
import time
from typing import Any

import numpy as np

from piezoavc.errors import ParameterError, require
from piezoavc.realtime.backend import BackendPlant, BackendSettings, play_blocks, register_backend
from piezoavc.realtime.calibrate import calibrate
from piezoavc.realtime.served_rig import open_client
from piezoavc.realtime.sounddevice_backend import RING as _CARD_RING
from piezoavc.realtime.sounddevice_backend import move_samples, open_duplex

__all__ = ["ChannelPair", "JackMultiBackend", "MultiBackendPlant", "SoundDeviceMultiBackend",
           "calibrate_channels", "run_loop"]

RING = _CARD_RING
"""Ring-buffer length, samples (26 s at 2.5 kHz; the sound-card backend's, whose
:func:`~piezoavc.realtime.sounddevice_backend.move_samples` fills the PortAudio rings)."""


def _channels(name: str, value, n_min: int = 1) -> list[int]:
    try:
        chans = [int(c) for c in value]
    except (TypeError, ValueError):
        raise ParameterError(f"{name}={value!r} is invalid: allowed a list of channel "
                             "numbers >= 1") from None
    require(len(chans) >= n_min and all(c >= 1 for c in chans)
            and len(set(chans)) == len(chans), name, value,
            f"a list of at least {n_min} distinct channel numbers >= 1")
    return chans


class _MultiRings:
    """The rings, counters, :meth:`read` and :meth:`write` of an N x M backend (module
    docstring); :class:`JackMultiBackend` and :class:`SoundDeviceMultiBackend` add the
    device: a callback that moves samples between it and the rings, ``start`` and ``stop``.

    Parameters
    ----------
    hardware
        The ``[hardware]`` section: volts per full scale (``reference_v_per_fs``,
        ``error_v_per_fs``, ``command_v_per_fs``).
    fs
        Sampling rate, Hz (the server's).
    error_channels, command_channels
        Input ports of the M errors and output ports of the N commands (1-based).
    reference_channel
        Input port of the reference.
    block
        Samples per block ``B``.
    latency
        Command latency added by the output ring, samples (default ``3 B``, ``>= B - 1``).
    timeout
        :meth:`read` gives up after this many seconds without a complete block, and
        :meth:`start` after this many without its ports wired, s.
    """

    paced = True
    multichannel = True
    """The commands take the multichannel path (N x M calibration, path and run)."""

    def __init__(self, hardware, *, fs: float, error_channels, command_channels,
                 reference_channel: int = 1, block: int = 10, latency: int | None = None,
                 timeout: float = 2.0) -> None:
        require(isinstance(block, int) and block >= 1, "block", block, "an integer >= 1")
        lat = 3 * block if latency is None else latency
        require(isinstance(lat, int) and lat >= block - 1, "latency", lat,
                f"an integer >= block - 1 = {block - 1}")
        require(lat + 2 * block < RING // 8, "latency", lat, f"< {RING // 8 - 2 * block}")
        require(0 < timeout and timeout * fs < RING // 8, "timeout", timeout,
                f"0 < timeout < {RING // 8 / fs:g} s (the ring's zeros cover the wiring)")
        self.errors = _channels("error_channels", error_channels)
        self.commands = _channels("command_channels", command_channels)
        require(isinstance(reference_channel, int) and reference_channel >= 1
                and reference_channel not in self.errors, "reference_channel",
                reference_channel, f"an input >= 1 other than the error channels {self.errors}")
        self.hw = hardware
        self.fs = float(fs)
        self.block = block
        self.latency = lat
        self.timeout = float(timeout)
        self.reference = int(reference_channel)
        self.n_actuators = len(self.commands)
        self.n_sensors = len(self.errors)
        self.n_in_ch = max([self.reference] + self.errors)
        self.n_out_ch = max(self.commands)
        self._ri = self.reference - 1
        self._ei = [c - 1 for c in self.errors]
        self._ci = [c - 1 for c in self.commands]
        # preallocated for the callback: rings and the counters it writes
        self._in = np.zeros((RING, self.n_in_ch), dtype=np.float32)
        self._out = np.zeros((RING, self.n_out_ch), dtype=np.float32)
        self._written = np.full(RING, -1, dtype=np.int64)  # sample index held by _out[i]
        self._ix = np.arange(RING, dtype=np.int64)
        self._cnt = np.zeros(4, dtype=np.int64)  # n_in, n_out played, late samples, xruns
        self._ready = threading.Event()
        self.missed = 0
        self.xruns = 0
        self.last_lateness = math.nan

    @classmethod
    def from_settings(cls, s: BackendSettings):
        """The layout of ``s.hardware``'s channel lists at ``s.fs`` (``[hardware]``
        ``error_channels`` and ``command_channels``, refused when empty)."""
        hw = s.hardware
        require(hw is not None, "hardware", None, "the [hardware] section")
        for name in ("error_channels", "command_channels"):
            require(bool(getattr(hw, name)), f"hardware.{name}", getattr(hw, name),
                    f"a list of channels >= 1 for --backend {cls.backend_name} (e.g. "
                    "error_channels = "
                    "[2, 3, 4], command_channels = [1, 2, 3]; docs/platform.md)")
        require(len(hw.error_channels) >= len(hw.command_channels), "hardware.error_channels",
                list(hw.error_channels), f"at least as many sensors as the "
                f"{len(hw.command_channels)} command_channels (command i is calibrated on "
                "error i)")
        return cls(hw, fs=s.fs, error_channels=list(hw.error_channels),
                   command_channels=list(hw.command_channels),
                   reference_channel=int(hw.reference_channel), block=s.block,
                   latency=s.latency)

    # ---- shared by the devices' start -----------------------------------------------------
    def _arm(self) -> None:
        """Counters zero, zeros for every sample played until the record starts."""
        self._cnt[:] = 0
        self._out[:] = 0.0
        self._written[:RING // 4] = self._ix[:RING // 4]
        self._written[RING // 4:] = -1
        self._j = 0
        self.missed = 0
        self.xruns = 0
        self.last_lateness = math.nan
        self._ready.clear()

    def _silenced(self, close) -> None:
        """Zeros out for a few blocks, then ``close()`` the device (the switch interval
        restored whatever happens)."""
        self._out[:] = 0.0
        self._written[:] = -2
        try:
            time.sleep(min(0.1, 4 * (self.latency + self.block) / self.fs))
            close()
        finally:
            sys.setswitchinterval(self._old_switch)

    def _rebase(self) -> None:
        """The record starts now: input sample n0 and output sample m0 are the first of
        block 0; zeros stay marked written up to m0 + latency, not beyond."""
        self._n0 = int(self._cnt[0])
        self._m0 = int(self._cnt[1])
        self._written[self._m0 + self.latency:RING // 4] = -1
        self._late_seen = int(self._cnt[2])

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        """Reference (B,) and errors (B, M) of the next block, V (waits for the callback)."""
        B = self.block
        n0 = self._n0 + self._j * B
        t_end = time.perf_counter() + self.timeout
        while self._cnt[0] < n0 + B:
            self._ready.wait(0.01)
            self._ready.clear()
            if time.perf_counter() > t_end:
                raise OSError(f"JACK: no input for {self.timeout:g} s (server stopped?)")
        if self._cnt[0] - n0 > RING - B:
            self.xruns += 1  # the caller fell a whole ring behind: input overwritten
        i0 = n0 % RING
        idx = self._ix[i0:i0 + B] if i0 + B <= RING else np.arange(n0, n0 + B) % RING
        blk = self._in[idx].astype(float)
        return (blk[:, self._ri] * self.hw.reference_v_per_fs,
                blk[:, self._ei] * self.hw.error_v_per_fs)

    def write(self, u: np.ndarray) -> None:
        """Queue the block's commands ``U (B, N)`` (DAC V) for output samples ``jB +
        latency ...``."""
        u = np.asarray(u, dtype=float)
        B = self.block
        require(u.shape == (B, self.n_actuators), "u", f"<shape {u.shape}>",
                f"one block (B, N) = ({B}, {self.n_actuators})")
        m0 = self._m0 + self._j * B + self.latency
        played = int(self._cnt[1])
        self.last_lateness = (played - m0) / self.fs
        idx = np.arange(m0, m0 + B) % RING
        blk = np.zeros((B, self.n_out_ch))
        blk[:, self._ci] = np.clip(u / self.hw.command_v_per_fs, -1.0, 1.0)
        self._out[idx] = blk
        self._written[idx] = np.arange(m0, m0 + B)
        late = int(self._cnt[2])
        if late > self._late_seen or played > m0:
            self.missed += 1
            self._late_seen = late
        self.xruns = max(self.xruns, int(self._cnt[3]))
        self._j += 1

@register_backend("jack-multi")
class JackMultiBackend(_MultiRings):
    """N commands out, M errors and a reference in, through a JACK client (module docstring).

    Registered as ``jack-multi`` (``piezoavc calibrate / identify path / run --backend
    jack-multi``): built from ``[hardware]`` ``error_channels``, ``command_channels`` and
    ``reference_channel`` (:meth:`from_settings`).  Parameters as :class:`_MultiRings`, and
    ``name``: the JACK client's name.
    """

    def __init__(self, hardware, *, name: str = "piezoavc-multichannel", **kw: Any) -> None:
        super().__init__(hardware, **kw)
        self.name = name
        self._client = None
        self.period: int | None = None

    # ---- the callback: moves samples only ----------------------------------------------------
    def _process(self, frames: int) -> None:
        c = self._cnt
        n_in = int(c[0])
        i0 = n_in % RING
        k = min(frames, RING - i0)
        for ch, port in enumerate(self._inports):
            a = port.get_array()
            self._in[i0:i0 + k, ch] = a[:k]
            if k < frames:
                self._in[:frames - k, ch] = a[k:]
        c[0] = n_in + frames
        m0 = int(c[1])
        j0 = m0 % RING
        k = min(frames, RING - j0)
        w = self._written
        whole = w[j0] == m0 and w[(j0 + frames - 1) % RING] == m0 + frames - 1
        for ch, port in enumerate(self._outports):
            out = port.get_array()
            if whole:
                out[:k] = self._out[j0:j0 + k, ch]
                if k < frames:
                    out[k:] = self._out[:frames - k, ch]
            else:  # some samples not written in time: play zeros there, never shift
                for i in range(frames):
                    j = (j0 + i) % RING
                    out[i] = self._out[j, ch] if w[j] == m0 + i else 0.0
        if not whole:
            for i in range(frames):
                if w[(j0 + i) % RING] != m0 + i:
                    c[2] += 1
        c[1] = m0 + frames
        self._ready.set()

    def _xrun(self, delay_usecs: float) -> None:
        self._cnt[3] += 1

    # ---- Backend ------------------------------------------------------------------------------
    def start(self) -> None:
        """Open the client and its ports, wait until they are wired; zeros for the first
        ``latency`` output samples."""
        client = open_client(self.name, what="the multichannel JACK backend", fs=self.fs)
        self._arm()  # zeros for every sample played until the wiring is up
        self._inports = [client.inports.register(f"in_{k + 1}") for k in range(self.n_in_ch)]
        self._outports = [client.outports.register(f"out_{k + 1}")
                          for k in range(self.n_out_ch)]
        client.set_process_callback(self._process)
        client.set_xrun_callback(self._xrun)
        self.period = int(client.blocksize)
        self._client = client
        self._old_switch = sys.getswitchinterval()
        sys.setswitchinterval(1e-4)  # the JACK thread never waits 5 ms for the GIL
        client.activate()
        used = [self._inports[i] for i in [self._ri] + self._ei] + \
            [self._outports[i] for i in self._ci]
        t_end = time.monotonic() + self.timeout
        while True:
            loose = [p.name for p in used if not client.get_all_connections(p)]
            if not loose:
                break
            if time.monotonic() > t_end:
                self.stop()
                raise OSError(f"JACK ports not wired after {self.timeout:g} s: "
                              f"{', '.join(loose)} (start the served platform, or connect "
                              "them to the card's system ports)")
            time.sleep(0.005)
        self._rebase()  # the record starts with the wiring

    def stop(self) -> None:
        """Zeros out, close the client (its outputs are then silent)."""
        if self._client is not None:
            def close():
                try:
                    self._client.deactivate()
                    self._client.close()
                finally:
                    self._client = None

            self._silenced(close)

    def __repr__(self) -> str:
        return (f"JackMultiBackend(fs={self.fs:g}, reference={self.reference}, errors="
                f"{self.errors}, commands={self.commands}, block={self.block}, "
                f"latency={self.latency})")


@register_backend("sounddevice-multi")
class SoundDeviceMultiBackend(_MultiRings):
    """N commands out, M errors and a reference in, through a PortAudio sound card.

    Registered as ``sounddevice-multi`` (``piezoavc calibrate / identify path / run
    --backend sounddevice-multi``), built from ``[hardware]`` as :class:`JackMultiBackend`
    and its ``device`` (:func:`~piezoavc.realtime.sounddevice_backend.list_devices`): one
    full-duplex stream of ``max(reference, errors)`` inputs and ``max(commands)`` outputs at
    ``fs``, the rings, :meth:`read` and :meth:`write` of :class:`JackMultiBackend`.  The
    record starts ``settle_s`` after the stream (a JACK peer of PortAudio wires itself
    meanwhile, a card's converters settle).  No resampling (the card runs at ``fs``) and no
    DC blocker.  On JACK the device has the server's physical ports: ``jackd -d dummy -C 4
    -P 3`` (CI's server) gives the 4 inputs and 3 outputs of a 3 x 3 platform.
    """

    def __init__(self, hardware, *, settle_s: float = 0.1, **kw: Any) -> None:
        super().__init__(hardware, **kw)
        require(0 <= settle_s < self.timeout, "settle_s", settle_s,
                f"0 <= settle_s < timeout = {self.timeout:g} s")
        self.settle_s = float(settle_s)
        self._stream = None
        self.device_latency_s: tuple[float, float] | None = None

    def _callback(self, indata, outdata, frames, time_info, status) -> None:
        """PortAudio's callback: moves samples only (the single-axis card's
        :func:`~piezoavc.realtime.sounddevice_backend.move_samples`, every column)."""
        move_samples(self._cnt, self._in, self._out, self._written, indata, outdata, frames,
                     status)
        self._ready.set()

    def start(self) -> None:
        """Open the stream; the record starts ``settle_s`` later (zeros played until then and
        for the first ``latency`` samples after)."""
        self._arm()
        self._stream, self._old_switch = open_duplex(
            self.hw.device, self.fs, self.n_in_ch, self.n_out_ch, self._callback,
            allowed="a device with that many channels at that rate (piezoavc devices; on "
            "JACK its physical ports)")
        self.device_latency_s = tuple(float(v) for v in self._stream.latency)
        t_end = time.monotonic() + self.timeout
        while self._cnt[0] < self.settle_s * self.fs:
            if time.monotonic() > t_end:
                self.stop()
                raise OSError(f"sound card: no input for {self.timeout:g} s after the stream "
                              "started (device stopped or disconnected)")
            time.sleep(0.005)
        self._rebase()

    def stop(self) -> None:
        """Zeros out, close the stream (the card's output is then silent)."""
        if self._stream is not None:
            def close():
                try:
                    self._stream.stop()
                    self._stream.close()
                finally:
                    self._stream = None

            self._silenced(close)

    def __repr__(self) -> str:
        return (f"SoundDeviceMultiBackend(device={self.hw.device!r}, fs={self.fs:g}, "
                f"reference={self.reference}, errors={self.errors}, commands={self.commands}, "
                f"block={self.block}, latency={self.latency})")


class ChannelPair:
    """Actuator ``actuator`` and sensor ``sensor`` (0-based) of a multichannel backend as a
    1 x 1 backend: the other commands at zero, the other errors unread."""

    n_actuators = 1
    n_sensors = 1
    paced = True

    def __init__(self, backend: JackMultiBackend, actuator: int, sensor: int) -> None:
        require(0 <= actuator < backend.n_actuators, "actuator", actuator,
                f"0 <= actuator < {backend.n_actuators}")
        require(0 <= sensor < backend.n_sensors, "sensor", sensor,
                f"0 <= sensor < {backend.n_sensors}")
        self.backend = backend
        self.actuator, self.sensor = int(actuator), int(sensor)
        self.fs, self.block, self.latency = backend.fs, backend.block, backend.latency
        self._u = np.zeros((backend.block, backend.n_actuators))

    missed = property(lambda self: self.backend.missed)
    xruns = property(lambda self: self.backend.xruns)
    last_lateness = property(lambda self: self.backend.last_lateness)

    def start(self) -> None:
        self.backend.start()

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        x, e = self.backend.read()
        return x, e[:, self.sensor]

    def write(self, u: np.ndarray) -> None:
        self._u[:, self.actuator] = np.asarray(u, dtype=float).ravel()
        self.backend.write(self._u)

    def stop(self) -> None:
        self.backend.stop()

    def __repr__(self) -> str:
        return (f"ChannelPair({self.backend!r}, actuator={self.actuator}, "
                f"sensor={self.sensor})")


def calibrate_channels(backend: JackMultiBackend, pairs, *, f0: float, u_max: float,
                       identification_std: float, **options: Any) -> list[dict[str, Any]]:
    """Per-channel calibration: actuator ``i`` on its sensor ``pairs[i]`` through the
    backend, by :func:`~piezoavc.realtime.calibrate.calibrate` (latency, gains at the
    harmonics, noise floor), the other actuators at zero.

    ``u_max`` and ``identification_std`` in DAC V; ``options`` go to ``calibrate``.  Each
    result carries ``actuator`` and ``sensor`` (0-based).
    """
    pairs = [int(j) for j in pairs]
    require(len(pairs) == backend.n_actuators, "pairs", pairs,
            f"one sensor per actuator ({backend.n_actuators})")
    out = []
    for i, j in enumerate(pairs):
        plant = BackendPlant(ChannelPair(backend, i, j), u_max=u_max,
                             identification_std=identification_std)
        cal = calibrate(plant, f0=f0, **options)
        cal.update({"actuator": i, "sensor": j})
        out.append(cal)
    return out


class MultiBackendPlant:
    """A multichannel backend as an M x N loop plant (module docstring).

    What :func:`~piezoavc.control.multichannel.identify_multipath` drives: ``n_actuators``,
    ``n_sensors``, ``fs``, ``identification_std`` / ``identification_clip`` (DAC V),
    ``quiet`` (this plant: a real disturbance is switched off by hand, or on the served
    platform) and ``run``.

    Parameters
    ----------
    backend
        A :class:`JackMultiBackend`.
    u_max
        Command limit, DAC V.
    identification_std
        Excitation std per actuator, DAC V.
    settle
        Zeros before each play, s.
    """

    def __init__(self, backend: JackMultiBackend, *, u_max: float,
                 identification_std: float = 0.2, settle: float = 0.2) -> None:
        self.backend = backend
        self.fs = float(backend.fs)
        self.n_actuators, self.n_sensors = backend.n_actuators, backend.n_sensors
        self.u_max = float(u_max)
        self.identification_std = float(identification_std)
        self.settle = float(settle)
        self.counters: dict[str, int] = {"missed": 0, "xruns": 0}

    @property
    def identification_clip(self) -> float:
        """Excitation clip, DAC V (3 sigma, within the command limit)."""
        return min(3 * self.identification_std, self.u_max)

    def quiet(self, *, seed: int = 0) -> MultiBackendPlant:
        """This plant (the disturbance is the rig's to switch off)."""
        return self

    def run(self, u: np.ndarray) -> np.ndarray:
        """Play ``u`` (n, N) DAC V after ``settle`` s of zeros; the errors (n, M) ADC V it
        produced, ``e[n]`` the error the command ``u[n]`` first changes (the sample after)."""
        e, _, n_lead = self.record(u)
        return e[n_lead:n_lead + u.shape[0]]

    def record(self, u: np.ndarray, *, tail_s: float = 0.05
               ) -> tuple[np.ndarray, np.ndarray, int]:
        """The whole record of one play: ``(e (n, M), x (n,), n_lead)``, V, as
        :meth:`BackendPlant.record <piezoavc.realtime.backend.BackendPlant.record>`."""
        u = np.asarray(u, dtype=float)
        require(u.ndim == 2 and u.shape[1] == self.n_actuators, "u", f"<shape {u.shape}>",
                f"shape (n, {self.n_actuators})")
        require(bool(np.all(np.isfinite(u))) and float(np.max(np.abs(u), initial=0.0))
                <= self.u_max, "u", "the excitation", f"finite and within +-{self.u_max:g} V")
        be = self.backend
        B = be.block
        n_lead = int(math.ceil(self.settle * self.fs / B)) * B
        n_tail = be.latency + 4 * B + int(self.fs * tail_s)
        n_blocks = int(math.ceil((n_lead + u.shape[0] + 1 + n_tail) / B))
        drive = np.zeros((n_blocks * B, self.n_actuators))
        drive[n_lead:n_lead + u.shape[0]] = u
        xs, es = play_blocks(be, drive)
        self.counters = {"missed": int(be.missed), "xruns": int(be.xruns)}
        return es[1:], xs[:-1], n_lead

    def __repr__(self) -> str:
        return f"MultiBackendPlant({self.backend!r})"


def run_loop(backend: JackMultiBackend, controller=None, *, seconds: float,
             divergence_db: float = 20.0, window_s: float = 0.1) -> dict[str, Any]:
    """A multichannel loop through ``backend`` for ``seconds``: every sample ``n`` of a block
    ``u(n) = controller.step(x(n), e(n))`` (the errors of the commands before, the closed
    loop's convention of :mod:`piezoavc.control.multichannel`), or zeros without a controller
    (the baseline).

    ``controller``: a streaming N x M controller (``step(x, e_prev) -> u (N,)``, V), e.g.
    :class:`~piezoavc.control.multichannel.MultiFxLMS` on a path identified through the
    backend (:class:`MultiBackendPlant`).  Returns the records ``x`` (n,), ``e`` (n, M),
    ``u`` (n, N) in V and the backend's ``missed`` and ``xruns``.  A command beyond the
    backend's full scale is clipped by it (``command_v_per_fs``).

    The controller's compiled step is loaded (or, on a cold cache, compiled) on a copy
    before the backend starts: a stall of seconds inside the loop plays zeros for every late
    block, and the controller adapts on them (the A1 run that once gave 0 dB, docs/platform.md).

    Divergence is detected as in the simulated loop (:func:`~piezoavc.control.multichannel.
    run_closed_loop`): the error energy of every sensor over a window of ``window_s`` (whole
    blocks) above ``divergence_db`` over the first window's, or a non-finite command, stops
    the controller (zero commands from the next block on) and is reported: ``diverged``,
    ``sample`` (the first sample of the block after the window) and ``cause``.
    """
    require(seconds > 0, "seconds", seconds, "> 0")
    if controller is not None:
        copy.deepcopy(controller).step(0.0, np.zeros(backend.n_sensors))
    B = backend.block
    n_blocks = int(math.ceil(seconds * backend.fs / B))
    n = n_blocks * B
    xs, es = np.empty(n), np.empty((n, backend.n_sensors))
    us = np.zeros((n, backend.n_actuators))
    per_window = max(1, int(round(window_s * backend.fs / B)))  # blocks
    growth = 10.0 ** (divergence_db / 10.0)
    acc, ref, stop = 0.0, 0.0, None
    backend.start()
    try:
        for j in range(n_blocks):
            x, e = backend.read()
            s = slice(j * B, (j + 1) * B)
            xs[s], es[s] = x, e
            if controller is not None and stop is None:
                u = us[s]
                for k in range(B):
                    u[k] = controller.step(float(x[k]), e[k])
                acc += float(np.sum(np.square(e)))
                if not np.all(np.isfinite(u)):
                    stop = ((j + 1) * B, "a non-finite command")
                elif (j + 1) % per_window == 0:
                    if ref == 0.0:
                        ref = max(acc, 1e-300)
                    elif acc > growth * ref:
                        stop = ((j + 1) * B, "error energy grew beyond the divergence "
                                f"threshold ({divergence_db:g} dB over the first "
                                f"{per_window * B / backend.fs:g} s)")
                    acc = 0.0
                if stop is not None and not np.all(np.isfinite(u)):
                    u[:] = 0.0  # never a non-finite sample to the card
            backend.write(us[s])
    finally:
        backend.stop()
    return {"x": xs, "e": es, "u": us, "missed": int(backend.missed),
            "xruns": int(backend.xruns), "diverged": stop is not None,
            "sample": None if stop is None else stop[0],
            "cause": None if stop is None else stop[1]}
