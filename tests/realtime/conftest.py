"""A real JACK server (Debian's ``jackd2``, dummy driver) and PortAudio (``libportaudio2``).

Tests that need them skip when no server is running, except in CI (``PIEZOAVC_CI=1``, set by
``.ci/run``, which installs the packages and starts ``jackd -d dummy``): there they fail.
"""

from __future__ import annotations

import os
import threading
import time

import pytest


def _unavailable(reason: str):
    if os.environ.get("PIEZOAVC_CI") == "1":
        pytest.fail(f"JACK test cannot run in CI: {reason}")
    pytest.skip(reason)


@pytest.fixture(scope="session")
def jack_server():
    """``(fs, period)`` of the running JACK server."""
    try:
        import jack
        import sounddevice  # noqa: F401
    except (ImportError, OSError) as exc:
        _unavailable(f"sounddevice / JACK-Client / PortAudio missing: {exc}")
    try:
        c = jack.Client("piezoavc-test-probe", no_start_server=True)
    except jack.JackError:
        _unavailable("no JACK server running (jackd -d dummy -r 2500 -p 10)")
    fs, period = float(c.samplerate), int(c.blocksize)
    c.close()
    return fs, period


class Wiring:
    """Keeps PortAudio's output ``out`` wired to its input ``inp`` (0-based channel indices of
    the stream that is open now: PortAudio numbers each new stream's ports on), from a thread.
    """

    def __init__(self, out: int, inp: int):
        import jack

        from piezoavc.realtime.served_rig import _port_order

        self.client = jack.Client("piezoavc-test-wiring", no_start_server=True)
        self.out, self.inp, self.order = out, inp, _port_order
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self):
        c = self.client
        while not self._stop.is_set():
            try:
                outs = sorted(c.get_ports("^PortAudio:", is_output=True), key=self.order)
                ins = sorted(c.get_ports("^PortAudio:", is_input=True), key=self.order)
                if len(outs) > self.out and len(ins) > self.inp:
                    a, b = outs[self.out], ins[self.inp]
                    for other in c.get_all_connections(b):
                        if other.name.startswith("system:"):
                            c.disconnect(other, b)
                    if b.name not in {p.name for p in c.get_all_connections(a)}:
                        c.connect(a, b)
            except Exception:  # noqa: BLE001 - a port went away meanwhile: next round
                pass
            time.sleep(0.005)

    def close(self):
        self._stop.set()
        self._t.join()
        self.client.close()


@pytest.fixture
def wired_card(jack_server):
    """``(hardware, backend, period)``: a sound-card backend whose command output 1 is wired
    to its error input 2 in the JACK graph (2.5 V out, 4 V in full scale, so a calibration
    that is not applied, or applied twice, shows); the wire is removed afterwards."""
    from piezoavc.config.schema import HardwareSection
    from piezoavc.realtime.sounddevice_backend import SoundDeviceBackend

    fs, period = jack_server
    hw = HardwareSection(reference_channel=1, error_channel=2, command_channel=1,
                         command_v_per_fs=2.5, error_v_per_fs=4.0, command_limit=2.5)
    be = SoundDeviceBackend(hw, fs=fs, block=8, latency=21)
    wire = Wiring(out=hw.command_channel - 1, inp=hw.error_channel - 1)
    try:
        yield hw, be, period
    finally:
        wire.close()
