"""Identify my stack: from a bench measurement to a Preisach + stack model file.

Replace ``bench.csv`` by your own measurement (columns in SI units, see
``piezoavc.identification.measurements``: time, voltage, Sawyer-Tower capacitor voltage,
vibrometer velocity).  Without one, the script first writes a synthetic measurement of the
paper's stack (1 % noise) so that it runs as it is.

    python examples/identify_my_stack.py --out out/identify [--data my_bench.csv]

Writes ``bench.csv`` (if synthetic), ``model.json`` (the identified model, loadable with
``piezoavc.identification.load_model``) and ``pe_loop.png`` into ``--out``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from piezoavc.actuator import StackActuator
from piezoavc.identification import (
    average_cycles,
    fit_preisach,
    fit_stack,
    load_measurement,
    save_model,
    synthesize,
)


def main(argv: list[str] | None = None) -> None:
    """Run the example (``argv``: command-line arguments; default ``sys.argv[1:]``)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out/identify"))
    ap.add_argument("--data", type=Path, default=None, help="your measurement (CSV/NPZ/MAT)")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    data = args.data
    if data is None:  # a stand-in bench run of the paper's stack at 100 V, 150 Hz
        data = synthesize(StackActuator.paper(), noise=0.01, seed=1).write(
            str(args.out / "bench.csv"))
    meas = load_measurement(data)
    period = average_cycles(meas)  # one averaged period (SI units)

    # 1. the Preisach surface of eqs. (15)-(16) from the P-E loop (docs §8.2)
    pfit = fit_preisach(period)
    print(pfit.to_markdown())
    # 2. the ferro-electro-elastic coefficients of eq. (10) from the displacement (docs §7)
    sfit = fit_stack(period, pfit.model)
    print(sfit.to_markdown())

    save_model(args.out / "model.json", pfit.model, kind="preisach", fit=pfit)
    ax = pfit.plot()  # drawn in your matplotlib backend (inline in Jupyter)
    ax.figure.savefig(args.out / "pe_loop.png")
    print(f"Preisach NRMSE {pfit.nrmse:.2%}, stack NRMSE {sfit.nrmse:.2%}; "
          f"wrote {args.out / 'model.json'}")


if __name__ == "__main__":
    main()
