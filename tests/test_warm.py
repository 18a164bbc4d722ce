"""The background compile of the H loop on a cold numba cache (piezoavc._warm, issue 24).

In a fresh interpreter with an empty ``NUMBA_CACHE_DIR``: :func:`start` launches the child,
:func:`wait` lets it finish, and the same closed loop run in the parent then *loads* ``h_loop``
from the cache the child wrote (numba's own hit/miss counters), for the signature the parent
calls it with.  With the loop cached, or ``PIEZOAVC_WARM=0``, nothing is started.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

_PROBE = r"""
import json, os
from piezoavc import _warm, _warm_child
from piezoavc.control import _kernels as CK
out = {"cached_before": _warm.h_loop_cached(), "started": _warm.start()}
_warm.wait()
out["cached_after"] = _warm.h_loop_cached()
if os.environ.get("PROBE_RUN", "1") == "1":
    _warm_child.PLANT_WAIT_S = 0.0
    _warm_child.compile_h_loop()  # the parent's own H loop, same signature
    st = CK.h_loop.stats
    out["hits"] = sum(st.cache_hits.values())
    out["misses"] = sum(st.cache_misses.values())
    out["started_again"] = _warm.start()
print(json.dumps(out))
"""


def _probe(tmp_path, **env):
    e = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"), **env)
    r = subprocess.run([sys.executable, "-c", _PROBE], env=e, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_the_child_compiles_h_loop_and_the_parent_loads_it(tmp_path):
    if len(os.sched_getaffinity(0)) < 2:
        import pytest
        pytest.skip("one CPU: start() runs no child by design")
    got = _probe(tmp_path)
    print(got)
    assert got["cached_before"] is False and got["started"] is True
    assert got["cached_after"] is True
    assert got["hits"] >= 1 and got["misses"] == 0  # loaded, not compiled again
    assert got["started_again"] is False  # cached now: no second child


def test_no_child_when_switched_off(tmp_path):
    got = _probe(tmp_path, PIEZOAVC_WARM="0", PROBE_RUN="0")
    assert got["started"] is False and got["cached_after"] is False
