"""The sweep layer imports dask only inside the dask backend."""

import subprocess
import sys


def test_sweep_modules_do_not_import_dask_or_matplotlib():
    code = ("import sys, piezoavc.sweeps, piezoavc.sweeps.runner, piezoavc.sweeps.scenario, "
            "piezoavc.sweeps.studies, piezoavc.report, piezoavc.hysteresis; "
            "print(','.join(m for m in ('dask', 'distributed', 'matplotlib') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
