"""Time exohinf's H∞ Riccati solver against SciPy, SLICOT (slycot.sb02md) and python-control.

All four solve the same problems in one run: the exoskeleton Jacobians along a gait-like
trajectory (θ1 = 0.4 sin 2πt, θ2 = 0.6 (1 − cos 2πt)), Q = diag(100, 1, 100, 1), r = 0.01,
ρ = 5, L = I. The H∞ equation is posed to SciPy and python-control as a standard CARE with
B̃ = [B, L] and R̃ = block_diag((r/2) I, −ρ² I) (B̃R̃⁻¹B̃ᵀ = S), and to slycot with G = S directly.
BLAS is pinned to one thread, as exohinf is single-threaded (a multi-threaded OpenBLAS on a
small shared box spends most of a 4×4 solve spinning).

    python benches/riccati_vs_scipy.py [--out benches/results/riccati_vs_scipy.json] [--repeat 21]

Each round times every solver back to back on all problems (repeated to fill ≈ 20 ms); a ratio
is the median over rounds of that round's ratio, so a change of the shared box's load between solvers moves one round, not
the result. Prints the median time per solve of each solver, the ratios with their range over
the rounds, and the largest relative difference of each reference from exohinf's solution, and
writes them as JSON.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import math
import platform
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import scipy
import scipy.linalg as sl

import exohinf


def single_thread_blas() -> list[str]:
    """Pin every loaded OpenBLAS to one thread (the env variables are read only at load)."""
    pinned = []
    with open("/proc/self/maps") as maps:
        paths = {line.split()[-1] for line in maps if "openblas" in line.lower() and line.split()[-1].startswith("/")}
    for path in sorted(paths):
        lib = ctypes.CDLL(path)
        for name in ("scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads", "openblas_set_num_threads64_", "openblas_set_num_threads"):
            fn = getattr(lib, name, None)
            if fn is not None:
                fn(ctypes.c_int(1))
                pinned.append(Path(path).name)
                break
    return pinned


def problems(count: int):
    ex = exohinf.Exoskeleton(exohinf.ExoParams.default())
    out = []
    for t in np.linspace(0.0, 1.0, count, endpoint=False):
        w = 2 * math.pi
        x = np.array([0.4 * math.sin(w * t), 0.4 * w * math.cos(w * t), 0.6 * (1 - math.cos(w * t)), 0.6 * w * math.sin(w * t)])
        u = ex.gravity(np.array([x[0], x[2]]))
        A, B = ex.jacobians(x, u)
        out.append((A, B))
    return out


def round_times(solvers, repeat: int, span: float = 0.02) -> dict[str, list[float]]:
    """Per solver, the mean time per call over all its problems [s] in each of `repeat` rounds;
    every round runs every solver back to back, each over its problems as many times as fill
    about `span` seconds (a pass of 50 fast solves alone, well under a millisecond, would be at
    the mercy of one interruption)."""
    passes = {}
    for name, (fn, args_list) in solvers.items():
        t0 = time.perf_counter()
        for args in args_list:
            fn(*args)
        passes[name] = max(1, math.ceil(span / (time.perf_counter() - t0)))
    rounds: dict[str, list[float]] = {name: [] for name in solvers}
    for _ in range(repeat):
        for name, (fn, args_list) in solvers.items():
            t0 = time.perf_counter()
            for _ in range(passes[name]):
                for args in args_list:
                    fn(*args)
            rounds[name].append((time.perf_counter() - t0) / (passes[name] * len(args_list)))
    return rounds


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="benches/results/riccati_vs_scipy.json")
    parser.add_argument("--problems", type=int, default=50)
    parser.add_argument("--repeat", type=int, default=21)
    args = parser.parse_args(argv)
    import control
    import slycot

    pinned = single_thread_blas()  # after every import that loads a BLAS

    Q = np.diag([100.0, 1.0, 100.0, 1.0])
    r, rho = 0.01, 5.0
    L = np.eye(4)
    cases = problems(args.problems)
    Rt = sl.block_diag((r / 2) * np.eye(2), -(rho**2) * np.eye(4))
    ext = [(A, np.hstack([B, L]), Q, Rt) for A, B in cases]
    weights = [(2.0 / r) * B @ B.T - (1.0 / rho**2) * L @ L.T for _, B in cases]
    sly = [(4, A.copy(), S.copy(), Q.copy(), "C") for (A, _), S in zip(cases, weights)]

    def slycot_solve(n, A, G, Qm, dico):
        return slycot.sb02md(n, A.copy(), G.copy(), Qm.copy(), dico)[0]

    def control_solve(A, Bt, Qm, R):
        return control.care(A, Bt, Qm, R)[0]

    solvers = {
        "exohinf.hinf_care": (lambda A, B: exohinf.hinf_care(A, B, Q, r, rho), cases),
        "scipy.linalg.solve_continuous_are": (sl.solve_continuous_are, ext),
        "slycot.sb02md": (slycot_solve, sly),
        "control.care": (control_solve, ext),
    }
    # Warm path: each sample from the previous sample's P (the controller's use).
    prev = [exohinf.hinf_care(A, B, Q, r, rho) for A, B in cases]
    warm_args = [(A, B, prev[i - 1]) for i, (A, B) in enumerate(cases)]
    solvers["exohinf.hinf_care(warm_start=P_prev)"] = (lambda A, B, P0: exohinf.hinf_care(A, B, Q, r, rho, warm_start=P0), warm_args)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reference = [exohinf.hinf_care(A, B, Q, r, rho) for A, B in cases]
        agreement = {}
        for name, (fn, arglist) in solvers.items():
            worst = 0.0
            for P_ref, a in zip(reference, arglist):
                P = fn(*a)
                worst = max(worst, float(np.linalg.norm(P - P_ref) / np.linalg.norm(P_ref)))
            agreement[name] = worst
        rounds = round_times(solvers, args.repeat)
    times = {name: statistics.median(r) for name, r in rounds.items()}
    ours = rounds["exohinf.hinf_care"]
    paired = {name: [t / o for t, o in zip(r, ours)] for name, r in rounds.items()}

    print(f"{len(cases)} exoskeleton H∞ problems (n = 4, rho = {rho}), {args.repeat} rounds, BLAS pinned: {pinned}")
    print(f"{'solver':40s} {'median/solve':>14s} {'vs exohinf (range)':>24s} {'max rel diff':>13s}")
    for name, t in times.items():
        p = paired[name]
        spread = f"{statistics.median(p):8.1f}x ({min(p):.1f}–{max(p):.1f})"
        print(f"{name:40s} {t * 1e6:11.2f} µs {spread:>24s} {agreement[name]:13.1e}")
    ratios = {
        "scipy_over_exohinf": statistics.median(paired["scipy.linalg.solve_continuous_are"]),
        "slycot_over_exohinf": statistics.median(paired["slycot.sb02md"]),
        "control_over_exohinf": statistics.median(paired["control.care"]),
    }
    print(
        f"exohinf is {ratios['scipy_over_exohinf']:.0f}x faster than SciPy (target >= 200x), "
        f"{ratios['slycot_over_exohinf']:.1f}x faster than slycot (target >= 10x), "
        f"{ratios['control_over_exohinf']:.0f}x faster than python-control"
    )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(
        json.dumps(
            {
                "problems": len(cases),
                "repeat": args.repeat,
                "median_seconds_per_solve": times,
                "ratios": ratios,
                "ratios_per_round": paired,
                "seconds_per_solve_per_round": rounds,
                "max_relative_difference_from_exohinf": agreement,
                "blas_pinned_to_one_thread": pinned,
                "versions": {
                    "python": sys.version.split()[0],
                    "numpy": np.__version__,
                    "scipy": scipy.__version__,
                    "slycot": slycot.__version__,
                    "control": control.__version__,
                    "exohinf": getattr(exohinf, "__version__", "0.1.0"),
                },
                "machine": platform.platform(),
            },
            indent=2,
        )
        + "\n"
    )
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
