"""Sweep a step size: attenuation and convergence time of A1 and A2 against mu.

Writes a SWEEP.toml, runs it (serially here; ``--workers N`` for a dask LocalCluster,
resumable: run the same command again after an interruption) and prints the table; the run
folder gets ``results.csv``/``results.parquet``, figures and, with ``piezoavc report DIR``,
an HTML report.

    python examples/sweep_step_size.py --out out/step_size --mu 0.01 0.05 0.2
"""

from __future__ import annotations

import argparse
from pathlib import Path

from piezoavc.sweeps.runner import load_table, run_sweep

SPEC = """\
[sweep]
name = "step-size example"
seed = 7

[run]
seconds = {seconds}

[grid]
run.controller = ["A1", "A2"]
run.mu = [{mus}]
"""


def main(argv: list[str] | None = None) -> None:
    """Run the example (``argv``: command-line arguments; default ``sys.argv[1:]``)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out/step_size"))
    ap.add_argument("--mu", type=float, nargs="+", default=[0.01, 0.02, 0.05, 0.1, 0.2])
    ap.add_argument("--seconds", type=float, default=4.0, help="adaptation per run, s")
    ap.add_argument("--workers", type=int, default=0, help="dask workers (0: serial)")
    args = ap.parse_args(argv)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    spec = args.out.parent / f"{args.out.name}.SWEEP.toml"
    spec.write_text(SPEC.format(seconds=args.seconds, mus=", ".join(f"{m:g}" for m in args.mu)))

    if args.workers:
        run_sweep(spec, args.out, backend="dask", workers=args.workers, progress=False)
    else:
        run_sweep(spec, args.out, backend="serial", progress=False)
    table = load_table(args.out)
    cols = ["run.controller", "run.mu", "status", "atten_h1_db", "atten_h3_db",
            "convergence_time_s"]
    print(table[cols].sort_values(["run.controller", "run.mu"]).to_string(index=False))


if __name__ == "__main__":
    main()
