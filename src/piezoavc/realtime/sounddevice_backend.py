"""A sound card (PortAudio through ``sounddevice``) as a real-time backend.

JACK, ALSA, CoreAudio and WASAPI devices alike: one full-duplex stream at the controllers'
rate ``fs``.  The PortAudio callback only moves samples between the device and two
preallocated ring buffers indexed by the absolute sample number (no buffer is allocated
there and nothing in it can block); the runner's thread does the control:

* input: the callback copies every input frame to ``in_ring[n % N]`` and advances ``n_in``;
  :meth:`SoundDeviceBackend.read` waits until the next block is complete and returns the
  reference and error channels in volts (``reference_v_per_fs``, ``error_v_per_fs``);
* output: :meth:`SoundDeviceBackend.write` puts the block's commands (DAC V, divided by
  ``command_v_per_fs``, clipped to full scale) at ``out_ring[(n + latency) % N]``; the
  callback plays output sample ``m`` from ``out_ring[m % N]`` if it has been written, else
  zero (a *late* sample, counted), so the latency never drifts: the command computed for
  input sample ``n`` always leaves the card at output sample ``n + latency``.

The card's own round trip (converters, driver buffers; on JACK one period per feedback loop)
comes on top of ``latency``; ``piezoavc calibrate`` measures the total and a path identified
through this backend (:class:`~piezoavc.realtime.backend.BackendPlant`) contains it.

Counters per block (the runner logs them): ``missed`` (blocks with at least one late sample),
``xruns`` (PortAudio status flags: input overflow, output underflow ... reported to the
callback).
"""

from __future__ import annotations

import math
import sys
import threading
import time

import numpy as np

from piezoavc.errors import ParameterError, require
from piezoavc.realtime.backend import BackendSettings, register_backend

__all__ = ["SoundDeviceBackend", "dc_blocker", "list_devices"]

RING = 1 << 16


def dc_blocker(f_c: float, fs: float) -> tuple[np.ndarray, np.ndarray]:
    """First-order DC blocker ``g (1 - z^-1) / (1 - p z^-1)``, ``p = exp(-2 pi f_c / fs)``.

    The matched-pole high-pass of an RC coupling with corner ``f_c`` (Hz), scaled by
    ``g = (1 + p) / 2`` to unit gain at fs/2: zero gain at DC and ``|H| = 1 / sqrt(1 +
    (f_c / f)^2)`` to ``O((f_c / fs)^2)`` in the band.  Returns ``(b, a)`` for
    :func:`scipy.signal.lfilter`.
    """
    p = math.exp(-2.0 * math.pi * f_c / fs)
    g = 0.5 * (1.0 + p)
    return np.array([g, -g]), np.array([1.0, -p])
"""Ring-buffer length, card samples (26 s at 2.5 kHz, 1.4 s at 48 kHz)."""

RESAMPLE_TAPS_PER_R = 12
"""FIR length of the resampling filters per unit of ``card_rate / fs``."""


def _sd():
    try:
        import sounddevice
    except (ImportError, OSError) as exc:  # OSError: PortAudio library not found
        raise ParameterError(f"backend='sounddevice' is invalid here: {exc}; allowed after "
                             "'pip install sounddevice' and the PortAudio library "
                             "(Debian: apt-get install libportaudio2)") from None
    return sounddevice


def move_samples(cnt, in_ring, out_ring, written, indata, out, frames: int, status) -> None:
    """A PortAudio callback's work: the input frames into ``in_ring``, the output from
    ``out_ring`` (module docstring; the multichannel card's too).

    ``cnt = [n_in, n_out played, late samples, xruns]`` (advanced here); ``written[i]``: the
    sample index ``out_ring[i]`` holds; ``out``: the device's output columns the ring feeds
    (one column and a 1-D ring, or all columns and a 2-D ring).  A sample not written in time
    plays zero and is counted (the latency never shifts).  Nothing here allocates or blocks.
    """
    if status:
        cnt[3] += 1
    n_in = int(cnt[0])
    i0 = n_in % RING
    k = min(frames, RING - i0)
    in_ring[i0:i0 + k] = indata[:k]
    if k < frames:
        in_ring[:frames - k] = indata[k:]
    cnt[0] = n_in + frames
    m0 = int(cnt[1])
    j0 = m0 % RING
    k = min(frames, RING - j0)
    if written[j0] == m0 and written[(j0 + frames - 1) % RING] == m0 + frames - 1:
        out[:k] = out_ring[j0:j0 + k]
        if k < frames:
            out[k:] = out_ring[:frames - k]
    else:  # some samples not written in time: play zeros there, never shift
        for i in range(frames):
            j = (j0 + i) % RING
            if written[j] == m0 + i:
                out[i] = out_ring[j]
            else:
                out[i] = 0.0
                cnt[2] += 1
    cnt[1] = m0 + frames


def open_duplex(device: str, rate: float, n_in: int, n_out: int, callback, *, allowed: str):
    """A started full-duplex float32 PortAudio stream on ``device`` (``[hardware] device``)
    at ``rate`` Hz with ``n_in`` / ``n_out`` channels; returns ``(stream, switch interval
    before)``.  The interpreter's switch interval is set to 0.1 ms, so the audio thread never
    waits 5 ms for the GIL (the caller restores it on stop).  A stream PortAudio refuses is a
    one-line error naming ``hardware.device`` and ``allowed``."""
    sd = _sd()
    dev = _find_device(device)
    try:
        stream = sd.Stream(samplerate=rate, blocksize=0, device=(dev, dev),
                           channels=(n_in, n_out), dtype="float32", callback=callback,
                           latency="low", prime_output_buffers_using_stream_callback=False)
    except sd.PortAudioError as exc:
        raise ParameterError(f"hardware.device={device!r} at {rate:g} Hz with {n_in} in / "
                             f"{n_out} out is invalid: {exc}; allowed {allowed}") from None
    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-4)
    stream.start()
    return stream, old


def list_devices() -> list[dict]:
    """The PortAudio devices: index, name, host API, input/output channels, default rate."""
    sd = _sd()
    apis = sd.query_hostapis()
    return [{"index": i, "name": d["name"], "hostapi": apis[d["hostapi"]]["name"],
             "inputs": int(d["max_input_channels"]), "outputs": int(d["max_output_channels"]),
             "default_samplerate": float(d["default_samplerate"])}
            for i, d in enumerate(sd.query_devices())]


def _find_device(name: str) -> int | None:
    """The device index for ``name`` (index or part of the name); None: the default."""
    if name == "":
        return None
    devs = list_devices()
    if name.isdigit() and int(name) < len(devs):
        return int(name)
    hits = [d for d in devs if name.lower() in d["name"].lower()]
    if not hits:
        raise ParameterError(f"hardware.device={name!r} is invalid: allowed one of "
                             f"{', '.join(repr(d['name']) for d in devs) or '(no devices)'}")
    return int(hits[0]["index"])


@register_backend("sounddevice")
class SoundDeviceBackend:
    """A full-duplex sound-card stream (see the module docstring).

    Parameters
    ----------
    hardware
        The ``[hardware]`` section: device, channel map, volts per full scale.
    fs
        Sampling rate, Hz (the card must support it; the controllers run at it).
    block
        Samples per block ``B`` of the runner.
    latency
        Command latency added by the output ring, samples (default ``3 B``).
    hardware.card_rate
        The card's rate, Hz: 0 for ``fs`` or an integer multiple ``R fs`` (a 48 kHz card
        under controllers at 2.4 kHz, R = 20).  The backend then low-passes and decimates
        the inputs and interpolates the commands with linear-phase FIR filters of
        :data:`RESAMPLE_TAPS_PER_R` ``R + 1`` taps (docs §15.4); their delay (about
        ``RESAMPLE_TAPS_PER_R / 2`` control samples each way) is part of the path identified
        through the backend.
    timeout
        :meth:`read` gives up after this many seconds without a complete block (a stopped
        device), s.
    """

    n_actuators = 1  # channel counts (piezoavc.interfaces): the 1 x 1 loop
    n_sensors = 1

    paced = True

    def __init__(self, hardware, *, fs: float, block: int = 10, latency: int | None = None,
                 timeout: float = 2.0) -> None:
        require(isinstance(block, int) and block >= 1, "block", block, "an integer >= 1")
        lat = 3 * block if latency is None else latency
        require(isinstance(lat, int) and lat >= block - 1, "latency", lat,
                f"an integer >= block - 1 = {block - 1}")
        rate = float(hardware.card_rate) or float(fs)
        R = int(round(rate / float(fs)))
        require(R >= 1 and abs(R * float(fs) - rate) <= 1e-9 * rate, "hardware.card_rate",
                rate, f"fs = {float(fs):g} Hz times an integer")
        require((lat + 2 * block) * R < RING // 2, "latency", lat,
                f"< {RING // 2 // R - 2 * block} at card_rate / fs = {R}")
        self.hw = hardware
        self.fs = float(fs)
        self.card_rate = rate
        self.R = R
        self.block = block
        self.latency = lat
        self._Bc, self._Lc = block * R, lat * R  # block and latency at the card's rate
        dc = float(getattr(hardware, "dc_block_hz", 0.0))
        require(dc == 0.0 or 0.0 < dc < fs / 100.0, "hardware.dc_block_hz", dc,
                f"0 (off) or 0 < f_c < fs/100 = {fs / 100.0:g} Hz")
        self._dc = dc_blocker(dc, float(fs)) if dc > 0 else None
        if R > 1:
            from scipy.signal import firwin

            self._fir = firwin(RESAMPLE_TAPS_PER_R * R + 1, 0.45 * fs, fs=rate)
        self.timeout = float(timeout)
        self.n_in_ch = max(hardware.reference_channel, hardware.error_channel)
        self.n_out_ch = hardware.command_channel
        self._ri, self._ei = hardware.reference_channel - 1, hardware.error_channel - 1
        self._ci = hardware.command_channel - 1
        # preallocated for the callback: rings and the counters it writes
        self._in = np.zeros((RING, self.n_in_ch), dtype=np.float32)
        self._out = np.zeros(RING, dtype=np.float32)
        self._written = np.full(RING, -1, dtype=np.int64)  # sample index held by _out[i]
        self._ix = np.arange(RING, dtype=np.int64)
        self._cnt = np.zeros(4, dtype=np.int64)  # n_in, n_out played, late samples, xruns
        self._ready = threading.Event()
        self._stream = None
        self.missed = 0
        self.xruns = 0
        self.last_lateness = math.nan
        self.device_latency_s: tuple[float, float] | None = None

    @classmethod
    def from_settings(cls, s: BackendSettings) -> SoundDeviceBackend:
        """The card of ``s.hardware`` (the ``[hardware]`` section) at ``s.fs``."""
        require(s.hardware is not None, "hardware", None, "the [hardware] section")
        return cls(s.hardware, fs=s.fs, block=s.block, latency=s.latency)

    # ---- the callback: moves samples only ----------------------------------------------------
    def _callback(self, indata, outdata, frames, time_info, status) -> None:
        move_samples(self._cnt, self._in, self._out, self._written, indata,
                     outdata[:, self._ci], frames, status)
        self._ready.set()

    # ---- Backend ------------------------------------------------------------------------------
    def start(self) -> None:
        """Open the full-duplex stream; zeros for the first ``latency`` output samples."""
        self._cnt[:] = 0
        self._written[:] = -1
        self._out[:self._Lc] = 0.0
        self._written[:self._Lc] = self._ix[:self._Lc]
        if self.R > 1:
            nz = self._fir.size - 1
            self._zi_in = np.zeros((nz, 2))
            self._zi_out = np.zeros(nz)
        self._zi_dc = np.zeros((1, 2))  # DC blocker state of the two inputs
        self._j = 0
        self._shift = 0  # samples the output was moved earlier by (realign)
        self._late_seen = 0
        self.missed = 0
        self.xruns = 0
        self.last_lateness = math.nan
        self._ready.clear()
        self._stream, self._old_switch = open_duplex(
            self.hw.device, self.card_rate, self.n_in_ch, self.n_out_ch, self._callback,
            allowed="a device and rate it supports (piezoavc devices)")
        self.device_latency_s = tuple(float(v) for v in self._stream.latency)
        self._t0 = time.perf_counter()

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        """Reference and error of the next block, V (waits for the callback)."""
        Bc = self._Bc
        need = (self._j + 1) * Bc
        t_end = time.perf_counter() + self.timeout
        while self._cnt[0] < need:
            self._ready.wait(0.01)
            self._ready.clear()
            if time.perf_counter() > t_end:
                raise OSError(f"sound card: no input for {self.timeout:g} s (device stopped "
                              "or disconnected)")
        n0 = self._j * Bc
        if self._cnt[0] - n0 > RING - Bc:
            self.xruns += 1  # the runner fell a whole ring behind: input overwritten
        i0 = n0 % RING
        idx = self._ix[i0:i0 + Bc] if i0 + Bc <= RING else np.arange(n0, n0 + Bc) % RING
        blk = self._in[idx][:, [self._ri, self._ei]].astype(float)
        if self.R > 1:  # anti-alias low-pass, then every R-th sample
            from scipy.signal import lfilter

            blk, self._zi_in = lfilter(self._fir, 1.0, blk, axis=0, zi=self._zi_in)
            blk = blk[self.R - 1::self.R]
        if self._dc is not None:  # at the controllers' rate, state kept across blocks
            from scipy.signal import lfilter

            blk, self._zi_dc = lfilter(*self._dc, blk, axis=0, zi=self._zi_dc)
        return blk[:, 0] * self.hw.reference_v_per_fs, blk[:, 1] * self.hw.error_v_per_fs

    def write(self, u: np.ndarray) -> None:
        """Queue the block's commands (DAC V) for output samples ``jB + latency ...``."""
        u = np.asarray(u, dtype=float).ravel()
        B, Bc = self.block, self._Bc
        require(u.size == B, "u", f"{u.size} samples", f"one block of {B}")
        m0 = self._j * Bc + self._Lc - self._shift * self.R
        played = int(self._cnt[1])
        # deadline: the callback plays card sample m0 once `played` passes it
        self.last_lateness = (played - m0) / self.card_rate
        v = u / self.hw.command_v_per_fs
        if self.R > 1:  # zero-stuff and interpolate (gain R keeps the level)
            from scipy.signal import lfilter

            up = np.zeros(Bc)
            up[::self.R] = self.R * v
            v, self._zi_out = lfilter(self._fir, 1.0, up, zi=self._zi_out)
        idx = np.arange(m0, m0 + Bc)
        self._out[idx % RING] = np.clip(v, -1.0, 1.0)
        self._written[idx % RING] = idx
        late = int(self._cnt[2])
        if late > self._late_seen or played > m0:
            self.missed += 1
            self._late_seen = late
        self.xruns = int(self._cnt[3])
        self._j += 1

    def realign(self, k: int) -> bool:
        """The loop delay grew by ``k`` samples (< 0: shrank; a JACK client shifted by a
        period): the commands go ``k`` samples earlier into the output ring from the next
        block on (later, the gap written as zeros).  False if the latency left would be
        below a block (``latency - k < block - 1``)."""
        k = int(k)
        lat = self.latency - self._shift - k
        if k == 0 or lat < self.block - 1 or lat > RING // 4 // self.R:
            return k == 0
        if k < 0:  # the samples between the last block written and the next: zeros
            m = self._j * self._Bc + self._Lc - self._shift * self.R
            idx = np.arange(m, m - k * self.R) % RING
            self._out[idx] = 0.0
            self._written[idx] = np.arange(m, m - k * self.R)
        self._shift += k
        return True

    def stop(self) -> None:
        """Zeros out, close the stream (the card's output is then silent)."""
        if self._stream is not None:
            self._out[:] = 0.0
            self._written[:] = -2
            try:
                time.sleep(min(0.1, 4 * self._Lc / self.card_rate))
                self._stream.stop()
                self._stream.close()
            finally:
                self._stream = None
                sys.setswitchinterval(self._old_switch)

    def __repr__(self) -> str:
        rate = f", card_rate={self.card_rate:g}" if self.R > 1 else ""
        return (f"SoundDeviceBackend(device={self.hw.device!r}, fs={self.fs:g}{rate}, "
                f"block={self.block}, latency={self.latency})")
