"""Import timings (not a test): 10^6-row records loaded and validated, per layout.

Target (issue 12): 10^6 CSV rows loaded and validated in <= 1.5 s; the figure is compared
with the hand-written reader the project had before (copied below as ``legacy_read_csv``,
from ``identification/measurements.py`` at commit 20ab59a).  Also MAT v7.3 (h5py) and TDMS
(npTDMS), when the ``lab`` extra is installed.

Run: ``PYTHONPATH=src python bench/bench_import.py [n_rows]``.
"""

from __future__ import annotations

import math
import sys
import tempfile
from pathlib import Path

import numpy as np
from _timing import best_of

from piezoavc.identification.layouts import write_layout
from piezoavc.identification.measurements import Measurement, load_measurement


def legacy_read_csv(path: Path) -> dict:
    """The pre-issue-12 reader (line by line, float() per field), for the ratio."""
    text = path.read_text(encoding="utf-8").splitlines()
    meta: dict = {}
    body: list[str] = []
    for line in text:
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            kv = s.lstrip("#").split("=", 1)
            if len(kv) == 2 and kv[0].strip() and " " not in kv[0].strip():
                try:
                    meta[kv[0].strip()] = float(kv[1].split()[0])
                except (ValueError, IndexError):
                    pass
            continue
        body.append(s)
    delim = "," if "," in body[0] else None
    header = [h.strip().strip('"') for h in body[0].split(delim)]
    rows = []
    for line in body[1:]:
        parts = [p.strip() for p in line.split(delim)]
        rows.append([float(p) if p not in ("", "nan", "NaN") else math.nan for p in parts])
    data = np.array(rows, dtype=float).reshape(-1, len(header))
    out = {h: data[:, i] for i, h in enumerate(header)}
    out.update(meta)
    return out


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 1_000_000
    rng = np.random.default_rng(0)
    t = np.arange(n) / 50_000.0
    u = 100 * np.sin(2 * np.pi * 150 * t) + 0.5 * rng.standard_normal(n)
    cols = {"time": t, "voltage": u,
            "polarization": 3e-3 * np.sin(2 * np.pi * 150 * t - 0.2)
            + 3e-5 * rng.standard_normal(n),
            "displacement": 1.5e-6 * np.sin(2 * np.pi * 150 * t - 0.1)
            + 1.5e-8 * rng.standard_normal(n)}
    with tempfile.TemporaryDirectory() as d:
        base = Path(d)
        csv, _ = write_layout(base / "big.csv", cols, "csv")
        size = csv.stat().st_size / 1e6
        t_new, m = best_of(lambda: load_measurement(csv, require=["polarization"]))
        print(f"CSV {n} rows x 4 columns ({size:.0f} MB), pandas reader + validation: "
              f"{t_new:.3f} s (target <= 1.5 s)")
        t_old, _ = best_of(lambda: Measurement.from_columns(legacy_read_csv(csv),
                                                            require=["polarization"],
                                                            source=str(csv)), k=1)
        print(f"CSV, the previous hand-written reader + validation: {t_old:.3f} s "
              f"(new is {t_old / t_new:.1f}x faster)")
        for layout, name in (("mat73", "big.mat"), ("tdms", "big.tdms"), ("npz", "big.npz")):
            try:
                p, desc = write_layout(base / name, cols, layout)
            except Exception as exc:  # the lab extra may be missing
                print(f"{layout}: skipped ({exc})")
                continue
            tl, m2 = best_of(lambda p=p, desc=desc: load_measurement(
                p, description=desc, require=["polarization"]))
            same = np.array_equal(m2.polarization, m.polarization)
            print(f"{layout} {n} rows + validation: {tl:.3f} s (same values as CSV: {same})")


if __name__ == "__main__":
    main()
