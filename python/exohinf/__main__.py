"""The ``exohinf`` command line: ``reproduce``, ``simulate``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _reproduce(args: argparse.Namespace) -> int:
    from exohinf.experiments import reproduce

    path = reproduce(Path(args.out), args.scenario or None, progress=not args.quiet)
    print(path.read_text(encoding="utf-8"))
    print(f"figures, CSVs and {path.name} written to {path.parent}")
    return 0


def _simulate(args: argparse.Namespace) -> int:
    import numpy as np

    from exohinf.experiments import run

    result = run(args.scenario, mode=args.mode, estimate=not args.full_state, rho=args.rho)
    metrics = result.metrics()
    for key, value in metrics.items():
        print(f"{key}: {np.array2string(np.asarray(value), precision=6)}")
    if args.plot:
        from exohinf.plotting import save_result_plot

        save_result_plot(result, args.plot, args.scenario)
    if args.csv:
        result.to_csv(args.csv)
    return 0


def main(argv: list[str] | None = None) -> int:
    from exohinf import scenarios

    parser = argparse.ArgumentParser(prog="exohinf", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    rep = sub.add_parser("reproduce", help="run the setpoint and gait experiments, write figures, CSVs and a metrics table")
    rep.add_argument("--out", default="out", help="output directory (default: out)")
    rep.add_argument("--scenario", action="append", choices=scenarios.names(), help="only this scenario (repeatable)")
    rep.add_argument("--quiet", action="store_true", help="no progress bar")
    rep.set_defaults(func=_reproduce)

    sim = sub.add_parser("simulate", help="run one scenario and print its metrics")
    sim.add_argument("--scenario", required=True, choices=scenarios.names())
    sim.add_argument("--mode", choices=["paper", "feedforward"], default="feedforward")
    sim.add_argument("--rho", type=float, default=None, help="attenuation level (default: the design's)")
    sim.add_argument("--full-state", action="store_true", help="measure the full state instead of filtering noisy angles")
    sim.add_argument("--plot", help="write the figure to this PNG")
    sim.add_argument("--csv", help="write the time series to this CSV")
    sim.set_defaults(func=_simulate)

    args = parser.parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
