"""I/O backends of the real-time loop.

A backend moves blocks of samples between the controller and the plant.  Timing contract
(sample ``n`` at ``t = n T``):

* :meth:`Backend.read` returns the next block ``n = jB .. jB+B-1`` of the reference ``x(n)``
  and the error ``e(n)`` (ADC volts).  ``e(n)`` is the sample the controller's
  ``step(x(n), e(n))`` adapts with.
* :meth:`Backend.write` takes the commands ``u(n)`` computed for that block; the DAC plays
  ``u(n)`` as the command of sample ``n + latency`` (switching at ``(n + latency) T + tau_c``).
  ``latency >= block - 1`` (a block is processed after its last sample arrived); the commands
  of samples ``0 .. latency-1`` are zeros.
* ``latency = 0`` with ``block = 1`` is a per-sample loop (dSPACE style, as in the paper);
  the default of the virtual backends, ``latency = 2 block`` (acquisition and output double
  buffered), leaves a full block of computing time.

The latency is known, so the controllers compensate it (their ``latency`` option, e.g.
:func:`~piezoavc.simulation.rig.rig_controller`: the secondary-path model gets
``z^-latency``), or a path identified *through* the backend (:class:`BackendPlant`) holds it.
For the deterministic disturbance causality is no constraint (paper §4): the control filter
can have any phase.

Timing and fault counters, read by the runner after every :meth:`Backend.write`:

``paced``
    True if the backend runs in wall-clock time (a device, or the paced virtual rig).
``missed``
    Blocks whose commands arrived after the device needed them (so far).
``xruns``
    Device over/underruns reported by the driver (so far; 0 for the virtual rig).
``last_lateness``
    Write time of the last block minus its deadline, s (NaN when not paced).

A new DAQ backend is one class with these members plus ``from_settings`` and one
:func:`register_backend` line (docs/hardware.md describes an nidaqmx one).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from piezoavc.errors import ParameterError, require
from piezoavc.simulation.rig import Rig, RigParams, shaker_reference

__all__ = ["BACKENDS", "Backend", "BackendPlant", "BackendSettings", "VirtualRigBackend",
           "backend_names", "make_backend", "play_blocks", "register_backend"]


@runtime_checkable
class Backend(Protocol):
    """Block I/O between a controller and a plant (see the module docstring)."""

    fs: float
    block: int
    latency: int
    paced: bool
    missed: int
    xruns: int
    last_lateness: float

    def start(self) -> None:
        """Open the device / reset the plant; the output starts at 0 V."""

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        """The next block ``(x, e)``: reference (ADC V or -) and error (ADC V), shape (block,)."""

    def write(self, u: np.ndarray) -> None:
        """Queue the commands (DAC V, shape (block,)) computed for the block just read."""

    def stop(self) -> None:
        """Close; the output is left at 0 V."""


@dataclass(frozen=True)
class BackendSettings:
    """What every backend is built from (the ``run``/``calibrate``/``identify`` options).

    Attributes
    ----------
    fs
        Sampling rate, Hz (the card runs at it; the controllers run at it).
    block
        Samples per block.
    latency
        Command latency, samples (None: the backend's default).
    paced
        Wall-clock pacing (virtual rig; a device is always paced).
    hardware
        The ``[hardware]`` section (:class:`~piezoavc.config.schema.HardwareSection`).
    rig
        Rig parameters of the virtual backend (:class:`~piezoavc.simulation.rig.RigParams`).
    seed
        Noise seed of the virtual rig.
    """

    fs: float
    block: int = 10
    latency: int | None = None
    paced: bool = False
    hardware: Any = None
    rig: Any = None
    seed: int = 0
    extra: dict = field(default_factory=dict)


BACKENDS: dict[str, Any] = {}
"""Registry: backend name -> class with ``from_settings(settings) -> Backend``."""


def register_backend(name: str):
    """Class decorator: register a backend class under ``name`` (``run --backend name``)."""

    def deco(cls):
        BACKENDS[name] = cls
        cls.backend_name = name  # the name a message gives it (--backend NAME)
        return cls

    return deco


def backend_names() -> list[str]:
    """Registered backend names."""
    return sorted(BACKENDS)


def make_backend(name: str, settings: BackendSettings) -> Backend:
    """The backend ``name`` built from ``settings`` (ParameterError naming the allowed ones)."""
    if name not in BACKENDS:
        raise ParameterError(f"backend={name!r} is invalid: allowed "
                             f"{', '.join(sorted(BACKENDS))}")
    return BACKENDS[name].from_settings(settings)


@register_backend("virtual")
class VirtualRigBackend:
    """The virtual rig (:class:`~piezoavc.simulation.rig.Rig`) behind the :class:`Backend` API.

    Parameters
    ----------
    rig
        The rig (reset on :meth:`start`).
    block
        Samples per block ``B``.
    latency
        Command latency in samples (default ``3 B``; ``>= B - 1``).  A block's commands are
        due ``(latency - B + 1) T + tau_c`` after its last sample was acquired: 8.5 ms at the
        defaults, which covers the scheduling stalls of up to 7 ms measured on a 2-core VM
        with the runner's OS measures (4.5 ms with ``2 B`` missed a few blocks per minute).
    paced
        ``True``: :meth:`read` returns a block no earlier than the wall-clock instant its last
        sample would have been acquired (real-time pacing; the rig is simulated while
        waiting).  ``False``: as fast as possible.

    Attributes
    ----------
    missed
        Number of blocks whose commands arrived after their deadline (paced mode only): the
        DAC must play the first command of a block at ``(jB + latency) T + tau_c`` after the
        start; a late block is still played (the virtual DAC waits), and counted here.
    xruns
        Always 0 (no device).
    """

    n_actuators = 1  # channel counts (piezoavc.interfaces): the 1 x 1 loop
    n_sensors = 1

    xruns = 0

    def __init__(self, rig, *, block: int = 10, latency: int | None = None,
                 paced: bool = False) -> None:
        require(isinstance(block, int) and block >= 1, "block", block, "an integer >= 1")
        lat = 3 * block if latency is None else latency
        require(isinstance(lat, int) and lat >= block - 1, "latency", lat,
                f"an integer >= block - 1 = {block - 1}")
        self.rig = rig
        self.fs = float(rig.fs)
        self.block = block
        self.latency = lat
        self.paced = bool(paced)
        self.tau_c = rig.params.tau_c_fraction / self.fs
        self._started = False
        self.missed = 0
        self.last_lateness = math.nan

    @classmethod
    def from_settings(cls, s: BackendSettings) -> VirtualRigBackend:
        """An in-process :class:`~piezoavc.simulation.rig.Rig` (``s.rig``, ``s.seed``)."""
        params = s.rig if s.rig is not None else RigParams()
        require(abs(params.fs - s.fs) <= 1e-9 * s.fs, "fs", s.fs,
                f"the rig's rate {params.fs:g} Hz")
        return cls(Rig(params, seed=s.seed), block=s.block, latency=s.latency, paced=s.paced)

    def start(self) -> None:
        """Reset the rig; zeros queued for the first ``latency`` samples."""
        self.rig.copy().run(np.zeros(self.block))  # compile before the clock starts
        self.rig.reset()
        self._cmd = np.zeros(self.latency)  # commands of samples c0 .. c0 + len - 1
        self._c0 = 0  # commands applied so far (the rig is at sample c0)
        self._adc = np.zeros(1)  # ADC samples not yet read, from sample n_read on (ADC(0) = 0)
        self._j = 0
        self._shift = 0  # samples the output queue was shortened by (realign)
        self.missed = 0
        self.last_lateness = math.nan
        self._t0 = None  # the clock starts with the first read (sample 0 acquired then)
        self._started = True

    def _advance(self, c_stop: int) -> None:
        """Apply the queued commands of samples ``c0 .. c_stop - 1``."""
        k = c_stop - self._c0
        if k <= 0:
            return
        require(k <= self._cmd.size, "latency", self.latency,
                "enough queued commands (write every block that was read)")
        e = self.rig.run(self._cmd[:k])
        self._cmd = self._cmd[k:]
        self._c0 = c_stop
        self._adc = np.concatenate([self._adc, e])

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        """Reference and ADC samples of the next block (simulating the rig up to it)."""
        require(self._started, "backend", "not started", "start() before read()")
        B = self.block
        n0 = self._j * B
        if self._t0 is None:
            self._t0 = time.perf_counter()
        self._advance(n0 + B - 1)  # ADC(n0 + B - 1) needs the commands up to n0 + B - 2
        e, self._adc = self._adc[:B].copy(), self._adc[B:]
        x = _shaker(self.rig, n0, B) if self.rig.shaker else np.zeros(B)  # no drive: no ref
        if self.paced:
            t_ready = self._t0 + (n0 + B - 1) / self.fs
            while True:
                now = time.perf_counter()
                if now >= t_ready:
                    break
                time.sleep(min(t_ready - now, 0.002))
        return x, e

    def write(self, u: np.ndarray) -> None:
        """Queue ``u`` as the commands of samples ``jB + latency ...``."""
        u = np.asarray(u, dtype=float).ravel()
        require(u.size == self.block, "u", f"{u.size} samples", f"one block of {self.block}")
        if self.paced:
            deadline = self._t0 + (self._j * self.block + self.latency - self._shift) / self.fs \
                + self.tau_c
            late = time.perf_counter() - deadline
            self.last_lateness = late
            if late > 0:
                self.missed += 1
        self._cmd = np.concatenate([self._cmd, u])
        self._j += 1

    def realign(self, k: int) -> bool:
        """The loop delay grew by ``k`` samples (< 0: shrank): the queued commands ``k`` samples
        shorter (longer, by zeros), so the next block's commands play ``k`` samples earlier.
        False if the queue cannot give them (``k`` beyond the latency less a block)."""
        k = int(k)
        if k > 0:
            if k > self._cmd.size - 1 or self.latency - self._shift - k < self.block - 1:
                return False
            self._cmd = self._cmd[:-k]
        elif k < 0:
            self._cmd = np.concatenate([self._cmd, np.zeros(-k)])
        self._shift += k
        return True

    def quiet(self, *, seed: int = 0) -> VirtualRigBackend:
        """The same backend on the rig's quiet copy (shaker off; path identification)."""
        return VirtualRigBackend(self.rig.quiet(seed=seed), block=self.block,
                                 latency=self.latency, paced=self.paced)

    def stop(self) -> None:
        """Play out the queued commands, then leave the DAC at 0 V."""
        if self._started and self._cmd.size:
            self._advance(self._c0 + self._cmd.size)
        self._started = False

    def __repr__(self) -> str:
        return (f"VirtualRigBackend(block={self.block}, latency={self.latency}, "
                f"paced={self.paced})")


class BackendPlant:
    """A backend as a loop plant, for the identification and the calibration.

    What :func:`~piezoavc.control.path.identify_path` and
    :func:`~piezoavc.realtime.calibrate.calibrate` drive: ``fs``, ``u_max``, ``run``,
    ``quiet``, the excitation level.

    :meth:`run` opens the backend, plays the commands block by block (zeros after them until
    the last response is in) and returns the error each command produced in the closed loop's
    convention (``e[n]`` is the error the controller adapts with at ``n + 1``): the latency of
    the backend is part of the path.  On hardware the disturbance must be off (shaker
    stopped) while it identifies: :meth:`quiet` cannot switch it off, it returns this plant.

    ``counters`` holds the late blocks and xruns of the last play, ``totals`` their sums
    over every play so far.

    Parameters
    ----------
    backend
        A :class:`Backend`.
    u_max
        Command limit, DAC V.
    identification_std
        Excitation std of an identification, DAC V (the safe level; docs/hardware.md).
    """

    n_actuators = 1  # channel counts (piezoavc.interfaces): the 1 x 1 loop
    n_sensors = 1

    def __init__(self, backend: Backend, *, u_max: float, identification_std: float = 0.2,
                 settle: float = 0.2) -> None:
        self.backend = backend
        self.fs = float(backend.fs)
        self.u_max = float(u_max)
        self.identification_std = float(identification_std)
        self.settle = float(settle)
        self.counters: dict[str, int] = {"missed": 0, "xruns": 0}
        self.totals: dict[str, int] = {"missed": 0, "xruns": 0}

    @property
    def identification_clip(self) -> float:
        """Excitation clip, DAC V (3 sigma, within the command limit)."""
        return min(3 * self.identification_std, self.u_max)

    def reset(self) -> None:
        """Nothing to reset (the next :meth:`run` opens the backend afresh)."""

    def quiet(self, *, seed: int = 0) -> BackendPlant:
        """The plant with the disturbance off.

        Through the backend's own ``quiet(seed=)`` (the virtual rig's shaker off) if it has
        one, else this plant (a real rig's shaker is switched off by hand).
        """
        q = getattr(self.backend, "quiet", None)
        if q is None:
            return self
        new = BackendPlant(q(seed=seed), u_max=self.u_max,
                           identification_std=self.identification_std, settle=self.settle)
        new.parent = self
        return new

    def run(self, u: np.ndarray, *, return_reference: bool = False):
        """Play ``u`` (DAC V) after ``settle`` s of zeros; the errors it produced (ADC V)."""
        e, x, n_lead = self.record(u)
        y = e[n_lead: n_lead + u.size]
        return (y, x[n_lead: n_lead + u.size]) if return_reference else y

    def record(self, u: np.ndarray, *, lead_s: float | None = None,
               tail_s: float = 0.05) -> tuple[np.ndarray, np.ndarray, int]:
        """The whole record of one play of ``u``: ``(e, x, n_lead)``, V.

        ``lead_s`` (default ``settle``) of zeros before ``u`` and at least ``tail_s`` after it
        (plus the latency and 4 blocks).  ``e[n_lead + n]`` is the error the command
        ``u[n]`` first changes in the closed loop's convention (the sample after), and
        ``x[n_lead + n]`` the reference at ``n``; so ``e[n_lead:n_lead + u.size]`` is what
        :meth:`run` returns.
        """
        u = np.asarray(u, dtype=float).ravel()
        require(bool(np.all(np.isfinite(u))) and float(np.max(np.abs(u), initial=0.0))
                <= self.u_max, "u", "the excitation", f"finite and within +-{self.u_max:g} V")
        be = self.backend
        B = be.block
        lead = self.settle if lead_s is None else float(lead_s)
        n_lead = int(math.ceil(lead * self.fs / B)) * B
        drive = np.concatenate([np.zeros(n_lead), u])
        n_tail = be.latency + 4 * B + int(self.fs * tail_s)
        n_blocks = int(math.ceil((drive.size + 1 + n_tail) / B))
        drive = np.concatenate([drive, np.zeros(n_blocks * B - drive.size)])
        xs, es = play_blocks(be, drive)
        self.counters = {"missed": int(be.missed), "xruns": int(be.xruns)}
        plants = [self] + ([self.parent] if getattr(self, "parent", None) is not None else [])
        for p in plants:
            p.counters = self.counters
            p.totals = {k: p.totals[k] + v for k, v in self.counters.items()}
        # e shifted one sample (the closed loop's convention), x as recorded
        return es[1:], xs[:-1], n_lead

    def __repr__(self) -> str:
        return f"BackendPlant({self.backend!r})"


def play_blocks(backend, drive: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Stream ``drive`` (a whole number of blocks, (n,) or (n, N) command V) through
    ``backend``: start it, read then write block by block, stop it however that ends.

    Returns the reference (n,) and the errors ((n,) or (n, M)) read, V, sample for sample
    with the blocks written.
    """
    B = backend.block
    n = drive.shape[0] - drive.shape[0] % B
    xs = np.empty(n)
    es = None
    backend.start()
    try:
        for j in range(n // B):
            x, e = backend.read()
            if es is None:
                es = np.empty((n, *np.shape(e)[1:]))
            xs[j * B:(j + 1) * B] = x
            es[j * B:(j + 1) * B] = e
            backend.write(drive[j * B:(j + 1) * B])
    finally:
        backend.stop()
    return xs, es


def _shaker(rig, n0: int, n: int) -> np.ndarray:
    return shaker_reference(n, f0=rig.params.f0, fs=rig.params.fs, start=n0)
