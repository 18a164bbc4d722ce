"""Real-time control loop: an I/O backend interface, virtual-rig backends and a block runner.

* :mod:`piezoavc.realtime.backend` -- the :class:`Backend` protocol (read a block of reference
  and error samples, write a block of commands, a known latency) and the virtual-rig backend,
  paced in wall-clock time or as fast as possible.  A DAQ backend is one small class with the
  same five members.
* :mod:`piezoavc.realtime.runner` -- :class:`RealtimeRunner`: drives any streaming controller
  through a backend with start/stop, a log of every block, SIGINT/SIGTERM handling and a clean
  shutdown that ramps the command to zero.
"""

from piezoavc.realtime.backend import (
    Backend,
    BackendPlant,
    BackendSettings,
    VirtualRigBackend,
    backend_names,
    make_backend,
    register_backend,
)
from piezoavc.realtime.runner import RealtimeRunner, RunLog

__all__ = ["Backend", "BackendPlant", "BackendSettings", "RealtimeRunner", "RunLog",
           "VirtualRigBackend", "backend_names", "make_backend", "register_backend"]
