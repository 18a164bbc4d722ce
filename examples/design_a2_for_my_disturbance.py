"""Design A2 for my disturbance: the harmonic-generator FxLMS against the nonlinear stack.

Set the disturbance (frequency and base amplitude) and the generator drive, adapt, and read
the frozen-weight levels of the harmonics, in dB re the control-off fundamental (docs §10.4,
§11.1).  A1 is run alongside for comparison.

    python examples/design_a2_for_my_disturbance.py --f0 150 --x0 1e-6 --seconds 6
"""

from __future__ import annotations

import argparse
from pathlib import Path

from piezoavc.simulation.plant import Plant
from piezoavc.simulation.runner import simulate


def main(argv: list[str] | None = None) -> None:
    """Run the example (``argv``: command-line arguments; default ``sys.argv[1:]``)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--f0", type=float, default=150.0, help="disturbance frequency, Hz")
    ap.add_argument("--x0", type=float, default=1e-6, help="base displacement amplitude, m")
    ap.add_argument("--u-g", type=float, default=36.0, help="generator drive, V (docs §10.4)")
    ap.add_argument("--mu", type=float, default=0.05, help="normalised step (docs §10.3)")
    ap.add_argument("--seconds", type=float, default=6.0, help="adaptation time, s")
    ap.add_argument("--out", type=Path, default=Path("out/design_a2"))
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    plant = Plant.paper()  # the paper's stack, continuous Preisach plant at 2.5 kHz
    runs = {
        "A1": simulate("A1", plant, seconds=args.seconds, f0=args.f0, x0=args.x0, mu=args.mu),
        "A2": simulate("A2", plant, seconds=args.seconds, f0=args.f0, x0=args.x0, mu=args.mu,
                       u_g=args.u_g),
    }
    print(f"f0 = {args.f0:g} Hz, X0 = {args.x0:g} m; levels re control-off f0 (frozen):")
    print("harmonic " + "".join(f"{k:>10}" for k in runs))
    for h in sorted(runs["A2"].level_db, key=int)[:4]:
        print(f"{int(h) * args.f0:6.0f} Hz" + "".join(f"{r.level_db[h]:10.1f}"
                                                      for r in runs.values()))
    ax = runs["A2"].plot()  # error spectrum, control off and on
    ax.figure.savefig(args.out / "a2_error_spectrum.png")
    print(f"wrote {args.out / 'a2_error_spectrum.png'}")


if __name__ == "__main__":
    main()
