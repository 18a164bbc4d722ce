"""Real-time control loop: backends, a block runner, calibration and a served rig.

* :mod:`piezoavc.realtime.backend` -- the :class:`Backend` protocol (read a block of reference
  and error samples, write a block of commands, a known latency, timing counters), the
  backend registry (``run --backend NAME``), the in-process virtual-rig backend and
  :class:`BackendPlant` (a backend as a loop plant).
* :mod:`piezoavc.realtime.sounddevice_backend` -- a sound card through PortAudio.
* :mod:`piezoavc.realtime.runner` -- :class:`RealtimeRunner`: drives any streaming controller
  through a backend with the one closed loop's stepping and monitor, a watchdog, a log
  streamed to disk, SIGINT/SIGTERM handling and a ramp of the command to zero.
* :mod:`piezoavc.realtime.calibrate` -- latency, gains, noise floor and the secondary path
  through any backend.
* :mod:`piezoavc.realtime.served_rig` -- the virtual rig as a JACK client.
* :mod:`piezoavc.realtime.served_platform` -- the N x M platform as a JACK client.
* :mod:`piezoavc.realtime.multichannel_backend` -- N outputs and M inputs through a JACK
  client, per-channel calibration and the M x N path through it.
* :mod:`piezoavc.realtime.limits` -- the watchdog's limits.

The package imports the backend modules, which fill the registry
(:func:`~piezoavc.realtime.backend.register_backend`); the names below are imported on first
use.
"""

from importlib import import_module

from piezoavc.realtime import (  # noqa: F401  (fill the backend registry)
    multichannel_backend,
    sounddevice_backend,
)

_NAMES = {
    "Backend": "backend", "BackendPlant": "backend", "BackendSettings": "backend",
    "VirtualRigBackend": "backend", "backend_names": "backend", "make_backend": "backend",
    "register_backend": "backend", "RealtimeRunner": "runner", "RunLog": "runner",
    "Limits": "limits",
}

__all__ = sorted(_NAMES)


def __getattr__(name: str):
    if name in _NAMES:
        return getattr(import_module(f"piezoavc.realtime.{_NAMES[name]}"), name)
    raise AttributeError(f"module 'piezoavc.realtime' has no attribute {name!r}")
