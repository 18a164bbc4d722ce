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
``z^-latency``).  For the deterministic
disturbance causality is no constraint (paper §4): the control filter can have any phase.

A DAQ backend is one small class with ``fs``, ``block``, ``latency``, ``start``, ``read``,
``write``, ``stop`` (``stop`` must leave the output at 0 V).
"""

from __future__ import annotations

import time
from typing import Protocol, runtime_checkable

import numpy as np

from piezoavc.errors import require

__all__ = ["Backend", "VirtualRigBackend"]


@runtime_checkable
class Backend(Protocol):
    """Block I/O between a controller and a plant (see the module docstring)."""

    fs: float
    block: int
    latency: int

    def start(self) -> None:
        """Open the device / reset the plant; the output starts at 0 V."""

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        """The next block ``(x, e)``: reference (-) and error (ADC V), each shape (block,)."""

    def write(self, u: np.ndarray) -> None:
        """Queue the commands (DAC V, shape (block,)) computed for the block just read."""

    def stop(self) -> None:
        """Close; the output is left at 0 V."""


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
    """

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

    def start(self) -> None:
        """Reset the rig; zeros queued for the first ``latency`` samples."""
        self.rig.copy().run(np.zeros(self.block))  # compile before the clock starts
        self.rig.reset()
        self._cmd = np.zeros(self.latency)  # commands of samples c0 .. c0 + len - 1
        self._c0 = 0  # commands applied so far (the rig is at sample c0)
        self._adc = np.zeros(1)  # ADC samples not yet read, from sample n_read on (ADC(0) = 0)
        self._j = 0
        self.missed = 0
        self.lateness: list[float] = []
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
        x = _shaker(self.rig, n0, B)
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
            deadline = self._t0 + (self._j * self.block + self.latency) / self.fs + self.tau_c
            late = time.perf_counter() - deadline
            self.lateness.append(late)
            if late > 0:
                self.missed += 1
        self._cmd = np.concatenate([self._cmd, u])
        self._j += 1

    def stop(self) -> None:
        """Play out the queued commands, then leave the DAC at 0 V."""
        if self._started and self._cmd.size:
            self._advance(self._c0 + self._cmd.size)
        self._started = False

    def __repr__(self) -> str:
        return (f"VirtualRigBackend(block={self.block}, latency={self.latency}, "
                f"paced={self.paced})")


def _shaker(rig, n0: int, n: int) -> np.ndarray:
    from piezoavc.simulation.rig import shaker_reference

    return shaker_reference(n, f0=rig.params.f0, fs=rig.params.fs, start=n0)
