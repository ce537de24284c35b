"""The ``exohinf`` command line: ``reproduce``, ``simulate``, ``loop``, ``compare``."""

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


def _loop(args: argparse.Namespace) -> int:
    import json

    from exohinf._exohinf import run_loop

    report = json.loads(run_loop(args.rate, args.seconds, args.cpu, args.fifo, args.spin_us, args.prewarm))
    timing = report["timing"]
    print(f"{timing['ticks']} ticks at {timing['rate_hz']} Hz; {timing['setup']['scheduler']}; {timing['setup']['cpu_pinning']}")
    if timing["setup"]["warning"]:
        print(f"warning: {timing['setup']['warning']}", file=sys.stderr)
    print(f"{'[µs]':<28} {'p50':>9} {'p99':>9} {'p99.9':>9} {'max':>9}")
    for label, s in [
        ("period jitter", timing["period_jitter_us"]),
        ("wake-up latency", timing["wake_latency_us"]),
        ("tick compute (ctrl+plant)", timing["compute_us"]),
        ("controller update", report["controller_compute_us"]),
    ]:
        print(f"{label:<28} {s['p50']:>9.2f} {s['p99']:>9.2f} {s['p999']:>9.2f} {s['max']:>9.2f}")
    print(f"deadline misses: {timing['deadline_misses']}; degraded updates: {report['degraded_updates']}")
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2), encoding="utf-8")
    return 0


def _compare(args: argparse.Namespace) -> int:
    from exohinf.compare import Settings, compare

    settings = Settings(
        quick=args.quick,
        seed=args.seed,
        plants=args.plants,
        nmpc=not args.no_nmpc,
        threads=args.threads,
        progress=not args.quiet,
    )
    argv = ["exohinf", *sys.argv[1:]] if sys.argv[1:2] == ["compare"] else ["exohinf", "compare", "--out", args.out]
    path = compare(Path(args.out), settings, retune=args.retune, argv=argv)
    print(f"report written to {path} (with runs.csv, summary.csv and the plots in {path.parent})")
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

    loop = sub.add_parser("loop", help="run the controller and filter in a fixed-rate loop and print jitter statistics")
    loop.add_argument("--rate", type=float, default=1000.0, help="loop rate [Hz] (default 1000)")
    loop.add_argument("--seconds", type=float, default=10.0, help="duration [s] (default 10)")
    loop.add_argument("--cpu", type=int, default=None, help="pin the loop thread to this CPU")
    loop.add_argument("--fifo", type=int, default=None, help="SCHED_FIFO priority (1-99), when permitted")
    loop.add_argument("--spin-us", type=int, default=50, help="busy-wait before each deadline [µs]")
    loop.add_argument("--prewarm", action="store_true", help="before each busy-wait, run the update on a copy of the controller (warm caches)")
    loop.add_argument("--json", help="write the JSON report to this file")
    loop.set_defaults(func=_loop)

    cmp = sub.add_parser("compare", help="compare ours with the baselines (PD, computed torque, SMC, LQR, NMPC) and write a report")
    cmp.add_argument("--out", default="out/compare", help="output directory (default: out/compare)")
    cmp.add_argument("--quick", action="store_true", help="two scenarios and a handful of plants (the CI check)")
    cmp.add_argument("--retune", action="store_true", help="tune every controller first and save tunings.json")
    cmp.add_argument("--seed", type=int, default=2026, help="base seed of the plants and the noise (default 2026)")
    cmp.add_argument("--plants", type=int, default=None, help="plants per Monte Carlo condition (default 500, quick 6)")
    cmp.add_argument("--threads", type=int, default=None, help="worker threads (default: one per CPU)")
    cmp.add_argument("--no-nmpc", action="store_true", help="leave out the CasADi NMPC")
    cmp.add_argument("--quiet", action="store_true", help="no progress bars")
    cmp.set_defaults(func=_compare)

    args = parser.parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
