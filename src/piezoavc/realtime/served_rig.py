"""The virtual rig served as a JACK client: a simulated isolator behind a real audio server.

``piezoavc rig serve --jack`` runs :class:`~piezoavc.simulation.rig.Rig` in its own process as
a JACK client with one input port ``command`` and two output ports ``reference`` and
``error``.  The JACK server paces it: every period (``frames`` samples) the process callback
reads the command block (full scale -> DAC V through ``hardware.command_v_per_fs``), runs the
rig over it and writes the ADC samples (V -> full scale through ``hardware.error_v_per_fs``)
and the shaker drive (``hardware.reference_v_per_fs``).  So ``calibrate``, ``identify path``
and ``run --backend sounddevice`` work against a simulated isolator through a real server,
exactly as against a card whose converters are wired to a rig.

Wiring: the server connects itself to the ports of the clients whose names match ``peer``
(PortAudio's JACK client is ``PortAudio``): its ``error``/``reference`` to the peer's input
``hardware.error_channel``/``reference_channel`` and the peer's output ``command_channel``
to its ``command``, and takes those peer ports off the system ports (a real card's
converters are not in the loop).  It checks every 20 ms, so a stream that is reopened is
wired again at once.

Optional monitor ports (docs/hardware.md §15.3): with ``[hardware] displacement_channel``
set, a port ``displacement`` carries the stack's stroke (platform minus holder, m; the
rig's ``x_p - x_h``) as a displacement sensor of ``displacement_sensitivity`` would give it
(V, then full scale through ``monitor_v_per_fs``); with ``charge_channel`` set, a port
``charge`` carries the stack's charge ``Q = field_sign n A D`` (C; ``D`` the Preisach
polarization of the stack's field, eq. 13, so that ``D = field_sign Q / (n A)`` is what a
Sawyer-Tower record gives, ``piezoavc.identification.measurements``) through
``charge_sensitivity``.  They are wired to the peer's inputs of those numbers.  A monitor
on the error's (displacement) or the reference's channel (charge) has no port of its own:
as on a two-input card whose error sensor is swapped for the displacement sensor for a
``measure backend``, the error (reference) port carries it while :meth:`set_swapped` is on
(``SIGUSR2`` in ``piezoavc rig serve``; ``swapped`` in the status).  JACK's dummy driver
has two capture ports, so PortAudio opens at most two inputs there: the served rig's
test wiring is the swap.  The rig then
runs sample by sample (its state read after each), and both are delayed by the anti-alias
filter's group delay at DC (``round(tau_aa fs)`` samples), the conditioning of the error
input, so the latency ``calibrate`` measures on the error input aligns them too.

Frame ``k`` of the ``error`` port is the ADC sample at ``k T``: the rig returns the sample at
``(k + 1) T`` for the command of frame ``k``, so it goes out one frame later (``ADC(0) = 0``),
as in the in-process :class:`~piezoavc.realtime.backend.VirtualRigBackend`.

Reported latency (``status`` file and stdout): ``rig_delay_samples`` is the rig's own
whole-sample delay ``D`` at the harmonics (the A2-d model of a path identified on the
in-process rig, :meth:`~piezoavc.control.path.PathModel.gain_delay`, the function
``calibrate`` uses), and ``latency_samples = D + period``: a loop through two JACK clients has
one cycle break, so the peer gets the error one period after the command it wrote.  A peer's
round trip is then its own output latency plus ``latency_samples``.
"""

from __future__ import annotations

import json
import math
import re
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from piezoavc.actuator import PAPER_GEOMETRY as geo  # the rig's stack (Rig)
from piezoavc.actuator import _kernels as AK
from piezoavc.control.path import identify_path
from piezoavc.errors import ParameterError
from piezoavc.realtime import _os
from piezoavc.simulation import _rig_kernels as RK
from piezoavc.simulation.rig import Rig, _dc_group_delay

__all__ = ["RigServer", "open_client", "rig_delay_samples"]


def _quiet_jack():
    """The ``jack`` module with libjack's own messages off (the errors we raise say it)."""
    import jack

    jack.set_error_function(lambda msg: None)
    jack.set_info_function(lambda msg: None)
    return jack


def open_client(name: str, *, what: str = "--jack", fs: float | None = None,
                field: str = "fs"):
    """A JACK client ``name`` on the running server (never one it starts), libjack quiet.

    Each refusal is one line naming ``what`` (the option or backend): no JACK library, no
    server; with ``fs`` (Hz), a server at another rate (``field`` names the setting).  The
    served rig, the served platform and the multichannel backend open their clients here.
    """
    try:
        jack = _quiet_jack()
    except (ImportError, OSError) as exc:
        raise ParameterError(f"{what} is invalid here: {exc}; allowed after 'pip install "
                             "JACK-Client' and the JACK library (Debian: jackd2)") from None
    try:
        client = jack.Client(name, no_start_server=True)
    except jack.JackError:
        raise ParameterError(f"{what} is invalid here: no JACK server is running; allowed "
                             "with a server started (e.g. jackd -d dummy -r 2500 -p 10)"
                             ) from None
    if fs is not None:
        rate = float(client.samplerate)
        if abs(rate - fs) > 1e-9 * fs:
            client.close()
            raise ParameterError(f"{field}={fs:g} is invalid: the JACK server runs at "
                                 f"{rate:g} Hz; allowed {rate:g}")
    return client


def rig_delay_samples(params, *, f0: float, n_harmonics: int = 4, seed: int = 0) -> int:
    """The rig's whole-sample delay ``D`` at the harmonics of ``f0`` (module docstring)."""
    path = identify_path(Rig(params, seed=seed), n_taps=128, n_samples=5000, f0=f0,
                         n_harmonics=n_harmonics, seed=seed)
    return int(path.gain_delay(f0, n_harmonics)[1])


class RigServer:
    """The rig as a JACK client (module docstring).

    Parameters
    ----------
    params
        :class:`~piezoavc.simulation.rig.RigParams` (its ``fs`` must be the server's rate).
    hardware
        The ``[hardware]`` section: channel map and volts per full scale of the peer card.
    seed, shaker
        Noise seed; shaker on/off (off for a path identification, like the in-process
        rig's quiet copy).
    peer
        Regular expression of the JACK client names to wire to.
    name
        This client's name.
    """

    def __init__(self, params, hardware, *, seed: int = 0, shaker: bool = True,
                 peer: str = "PortAudio", name: str = "piezoavc-rig") -> None:
        self.client = open_client(name, fs=params.fs, field="rig.fs")
        self.params = params
        self.hw = hardware
        self.peer = re.compile(peer)
        self.rig = Rig(params, seed=seed, shaker=shaker)
        self.shaker = bool(shaker)
        self.rig.copy().run(np.zeros(64))  # compile before the server calls us
        self.period = int(self.client.blocksize)
        self._u = np.zeros(max(self.period, 1) * 8)
        self._carry = 0.0  # the ADC sample of the next frame (ADC(0) = 0, as in-process)
        self.xruns = 0
        self.periods = 0
        self.max_process_s = 0.0
        self._cmd = self.client.inports.register("command")
        self._ref = self.client.outports.register("reference")
        self._err = self.client.outports.register("error")
        self.swapped = False
        self._monitors = self._monitor_ports(hardware, params)
        if any(m[0] == "charge" for m in self._monitors):
            self._charge()  # compile the stack kernel's signature before the server calls us
        self.client.set_process_callback(self._process)
        self.client.set_xrun_callback(self._xrun)
        self._stop = threading.Event()

    def _monitor_ports(self, hw, params) -> list[tuple[str, Any, float, str | None]]:
        """``(quantity, port, card full scale per SI unit, swap)`` of the configured monitors
        (module docstring): ``port`` is their own output port (None when the channel is the
        error's or the reference's: ``swap`` names that port, which carries the monitor
        while :attr:`swapped`); sets their history ring."""
        mons = []
        scales = hw.monitors() if (hw.displacement_channel or hw.charge_channel) else {}
        for q, ch_name, key, same in (
                ("displacement", "displacement_channel", "displacement_m_per_v", "error"),
                ("charge", "charge_channel", "charge_c_per_v", "reference")):
            ch = int(getattr(hw, ch_name))
            if not ch:
                continue
            swap = same if ch == getattr(hw, f"{same}_channel") else None
            port = None if swap else self.client.outports.register(q)
            mons.append((q, port, 1.0 / (scales[key] * hw.monitor_v_per_fs), swap, ch))
        if mons:
            self._ak = AK
            self.monitor_delay = int(round(_dc_group_delay(*params.anti_alias_filter())
                                           * params.fs))
            self._q_per_d = geo.field_sign * geo.n_layers * geo.electrode_area  # C per C/m^2
            # the last monitor_delay + 1 samples (oldest first) and this block, per quantity
            self._hist = np.zeros((len(mons), self.monitor_delay + 1 + 8 * max(self.period, 1)))
            self._mon = np.zeros((len(mons), max(self.period, 1) * 8))
        return mons

    def set_swapped(self, on: bool) -> None:
        """Put the monitors on the error / reference ports whose channel they share (a
        sensor swapped onto the error input for ``measure backend``; ``SIGUSR2`` in the
        CLI), or back to the accelerometer and the shaker drive."""
        on = bool(on) and any(m[3] for m in self._monitors)
        if on and not self.swapped:
            # the delay line restarts at the present value (it is filled only while a
            # monitor is on the graph, so it may hold an earlier measurement's samples)
            for i, (q, *_) in enumerate(self._monitors):
                self._hist[i, :] = self._monitor_value(q)
        self.swapped = on

    def _monitor_value(self, quantity: str) -> float:
        """The monitored quantity now: the stack's stroke (platform minus holder, m) or its
        charge (C)."""
        r = self.rig
        return float(r.y[4] - r.y[2]) if quantity == "displacement" else self._charge()

    def _charge(self) -> float:
        """The stack's charge now, C (module docstring): the Preisach polarization at the
        field of the stack voltage, evaluated on a copy of the memory (the state is the
        rig's)."""
        r, AK = self.rig, self._ak
        spf, snodes, stable, sN = r._sargs
        E = spf[AK.PF_FIELD] * r.stack_voltage
        _, _, P = AK.stack_sample(spf, snodes, stable, r.px.copy(), r.pS.copy(),
                                  r.pmeta.copy(), sN, E)
        return self._q_per_d * (P + spf[AK.PF_BETA] * E)

    def _run_monitored(self, u: np.ndarray) -> np.ndarray:
        """The rig over ``u`` sample by sample; the monitor ports' samples into ``_mon``."""
        n = u.size
        e = np.empty(n)
        r = self.rig
        d = self.monitor_delay
        h = self._hist
        for k in range(n):
            e[k] = r.step(float(u[k]))
            for i, (q, *_) in enumerate(self._monitors):
                h[i, d + 1 + k] = self._monitor_value(q)
        # h[:, d + 1 + k] holds the instant (k + 1) T; frame j goes out as the error's does
        # (the instant j T), d samples later: the instant (j - d) T, h[:, j]
        self._mon[:, :n] = h[:, :n]
        h[:, :d + 1] = h[:, n:n + d + 1]
        return e

    # ---- JACK callbacks ---------------------------------------------------------------------
    def _process(self, frames: int) -> None:
        t0 = time.perf_counter()
        u = self._u[:frames]
        u[:] = self._cmd.get_array()
        u *= self.hw.command_v_per_fs
        np.clip(u, -self.rig.u_max, self.rig.u_max, out=u)
        ref = self.rig.reference(frames) if self.shaker else None  # flag read once per period
        # e[k]: the ADC sample at (k + 1) T, so frame k + 1
        # the monitors cost a per-sample rig step: only while one is on the graph (its own
        # port, or swapped onto a shared one); the first delay-line samples after a swap are
        # those of the last monitored block
        monitored = self._monitors and (self.swapped or any(m[1] is not None
                                                            for m in self._monitors))
        e = self._run_monitored(u) if monitored else self.rig.run(u)
        err = self._err.get_array()
        err[0] = self._carry
        err[1:] = e[:-1] / self.hw.error_v_per_fs
        self._carry = e[-1] / self.hw.error_v_per_fs
        out = self._ref.get_array()
        if ref is None:
            out[:] = 0.0
        else:
            out[:] = ref / self.hw.reference_v_per_fs
        for i, (_, port, per_fs, swap, _) in enumerate(self._monitors):
            if port is not None:
                port.get_array()[:] = self._mon[i, :frames] * per_fs
            elif self.swapped:
                (err if swap == "error" else out)[:] = self._mon[i, :frames] * per_fs
        self.periods += 1
        self.max_process_s = max(self.max_process_s, time.perf_counter() - t0)

    def set_shaker(self, on: bool) -> None:
        """Switch the shaker (the disturbance) on or off while serving (``SIGUSR1`` in the CLI).

        The shaker force follows the rig's clock, so switching it back on resumes the same
        disturbance phase; the reference port is zero while it is off.
        """
        self.rig.pf[RK.P_FSH] = self.params.f_shaker if on else 0.0
        self.shaker = bool(on)

    def _xrun(self, delay_usecs: float) -> None:
        self.xruns += 1

    # ---- wiring -----------------------------------------------------------------------------
    def _wire(self) -> None:
        hw = self.hw
        outputs = [(self._err, hw.error_channel), (self._ref, hw.reference_channel)]
        outputs += [(port, ch) for _, port, _, _, ch in self._monitors if port is not None]
        wire_peers(self.client, self.peer, outputs=outputs,
                   inputs=[(self._cmd, hw.command_channel)])

    def status(self) -> dict[str, Any]:
        """What the server reports: rates, period, delays, counters."""
        return {"fs": float(self.client.samplerate), "period": self.period,
                "rig_delay_samples": self.rig_delay, "latency_samples":
                self.rig_delay + self.period, "shaker": self.shaker, "f0": self.params.f0,
                "xruns": self.xruns, "periods": self.periods,
                "max_process_s": self.max_process_s,
                "period_s": self.period / float(self.client.samplerate),
                "ports": [self._cmd.name, self._ref.name, self._err.name]
                + [m[1].name for m in self._monitors if m[1] is not None],
                "swapped": self.swapped,
                "monitor_delay_samples": getattr(self, "monitor_delay", None)}

    def serve(self, seconds: float = 0.0, *, status_path: str | Path | None = None,
              on_ready=None) -> dict[str, Any]:
        """Activate, wire peers every 20 ms, until ``seconds`` (0: until :meth:`stop`)."""
        self.rig_delay = rig_delay_samples(self.params, f0=self.params.f0)
        return serve_client(self, seconds, status_path=status_path, on_ready=on_ready)

    def stop(self) -> None:
        """End :meth:`serve` (thread- and signal-safe)."""
        self._stop.set()




def wire_peers(client: Any, peer: re.Pattern, *, outputs, inputs) -> None:
    """Wire this client to every JACK client whose name ``peer`` matches, by channel number.

    ``outputs``: ``(our output port, channel)``, each to the peer's input of that channel
    (1-based, in port order); ``inputs``: ``(our input port, channel)``, each from the peer's
    output of that channel.  The peer's end is first unwired from the ``system:`` ports (a
    card's own wiring), and a connection that exists is left alone.  A peer with fewer ports
    than a channel gets no connection there; a port that goes away meanwhile is skipped.
    """
    peers = {p.name.split(":", 1)[0] for p in client.get_ports(is_audio=True)
             if peer.match(p.name.split(":", 1)[0])}
    for name in peers:
        ins = sorted(client.get_ports(f"^{re.escape(name)}:", is_input=True, is_audio=True),
                     key=_port_order)
        outs = sorted(client.get_ports(f"^{re.escape(name)}:", is_output=True, is_audio=True),
                      key=_port_order)
        want = [(port, ins[ch - 1], ins[ch - 1]) for port, ch in outputs if len(ins) >= ch]
        want += [(outs[ch - 1], port, outs[ch - 1]) for port, ch in inputs if len(outs) >= ch]
        for src, dst, theirs in want:  # (source, destination, the peer's end)
            for other in client.get_all_connections(theirs):
                if other.name.startswith("system:"):
                    a, b = (other, theirs) if theirs is dst else (theirs, other)
                    try:
                        client.disconnect(a, b)
                    except Exception:  # noqa: BLE001 - gone meanwhile
                        pass
            if dst.name not in {q.name for q in client.get_all_connections(src)}:
                try:
                    client.connect(src, dst)
                except Exception:  # noqa: BLE001 - the peer closed meanwhile
                    pass

def serve_client(server: Any, seconds: float, *, status_path: str | Path | None = None,
                 on_ready=None) -> dict[str, Any]:
    """Serve ``server`` (a served rig or platform: its ``client``, ``_wire``, ``status`` and
    ``_stop`` event) until ``seconds`` (0: until its ``stop``); returns its last status.

    Activates the JACK client with the process thread's protections (a short GIL switch
    interval, FIFO scheduling where allowed, locked memory), wires peers every 20 ms, writes
    the status to ``status_path`` every second and once at the end, and restores every
    setting however it ends.
    """
    jack = _quiet_jack()
    old_switch = sys.getswitchinterval()
    sys.setswitchinterval(1e-4)  # the JACK thread never waits 5 ms for the GIL
    # nor for this thread preempted by another process while it holds the GIL
    old_sched = _os.set_fifo(40)
    locked = _os.lock_memory()  # no page fault stalls the process callback
    server.client.activate()
    t_end = math.inf if seconds <= 0 else time.monotonic() + seconds
    last = 0.0
    try:
        if on_ready is not None:
            on_ready(server.status())
        while not server._stop.is_set() and time.monotonic() < t_end:
            try:
                server._wire()
            except jack.JackError:  # a peer's port went away while listed: next round
                pass
            now = time.monotonic()
            if status_path is not None and now - last > 1.0:
                _write_json(Path(status_path), server.status())
                last = now
            server._stop.wait(0.02)
    finally:
        st = server.status()
        server.client.deactivate()
        server.client.close()
        sys.setswitchinterval(old_switch)
        _os.restore_scheduler(old_sched)
        if locked:
            _os.unlock_memory()
        if status_path is not None:
            _write_json(Path(status_path), st)
    return st

def _port_order(port) -> tuple:
    """Natural order of port names (``in_2`` < ``in_10``).

    PortAudio numbers the ports of each new stream on (``in_2``, ``in_3`` ... ``in_10``), so
    channel ``k`` is the ``k``-th in this order.
    """
    return tuple(int(t) if t.isdigit() else t for t in re.split(r"(\d+)", port.name))


def _write_json(path: Path, data: dict) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    tmp.replace(path)
