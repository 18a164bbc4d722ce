"""Layering: the core numerics never pull in plotting, the CLI framework or dask."""

import subprocess
import sys

import pytest


@pytest.mark.parametrize("module", ["piezoavc.hysteresis", "piezoavc.actuator",
                                    "piezoavc.materials", "piezoavc.analysis"])
def test_core_modules_do_not_import_edges(module):
    code = (f"import sys, {module}; "
            "bad = [m for m in ('matplotlib', 'dask', 'typer', 'click') if m in sys.modules]; "
            "print(','.join(bad))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
