"""Benchmark: one closed-loop run from Python, Rust (``exohinf.simulate``) vs the NumPy oracle.

The run: ``gait_free`` (periodic spline reference), 10 s at 1 kHz (10 000 samples), the H∞
controller of the default ``Design`` (feedforward mode, a Riccati solve every sample), the H∞
Kalman filter on noisy angles (σ = 0.05°; one RK4 step per sample), the plant by RK4 with 4
substeps, a 5° initial offset — the loop of ``exohinf reproduce``. The Rust run is timed ``--repeat`` times (default 9, at least 7) after one
warm-up, and the median reported (target: ≤ 50 ms). The NumPy reference (``exohinf.reference``)
runs the same loop on the first ``--numpy-seconds`` (default 1 s) with the Rust run's own angle
noise (recovered as y − x), timed ``--numpy-repeat`` times (default 1); its time is scaled
linearly to 10 s for the ratio (the per-sample cost is constant: each sample does the same
work). The JSON file (``--out``) holds every timing and the agreement of the overlapping part.

    python benches/closed_loop.py [--out benches/results/closed_loop.json] [--numpy-seconds 10]
"""

from __future__ import annotations

import os

# One BLAS thread for the NumPy oracle (its 4×4 LAPACK calls gain nothing from more, and the
# spinning workers double its CPU time); the Rust core uses no BLAS.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

import exohinf  # noqa: E402
from exohinf import reference as ref  # noqa: E402
from exohinf import scenarios  # noqa: E402
from exohinf.experiments import Design  # noqa: E402

DURATION = 10.0
TARGET_MS = 50.0


def cpu_times() -> list[int] | None:
    """The aggregate CPU counters of /proc/stat (user nice system idle iowait irq softirq
    steal …, in clock ticks), or None off Linux."""
    try:
        with open("/proc/stat", encoding="ascii") as f:
            return [int(v) for v in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None


def contention(before: list[int] | None, after: list[int] | None) -> dict[str, float] | None:
    """Shares of the machine's CPU time during the timing: idle and stolen by the hypervisor
    (a shared VM's steal makes every timing slower, whatever the code)."""
    if before is None or after is None:
        return None
    delta = [b - a for a, b in zip(before, after)]
    total = max(sum(delta[:8]), 1)
    return {"idle_share": (delta[3] + delta[4]) / total, "steal_share": delta[7] / total}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "closed_loop.json")
    parser.add_argument("--repeat", type=int, default=9, help="Rust repetitions (>= 7)")
    parser.add_argument("--numpy-seconds", type=float, default=1.0, help="simulated seconds of the NumPy run (10: the full run)")
    parser.add_argument("--numpy-repeat", type=int, default=1)
    args = parser.parse_args()
    if args.repeat < 7:
        parser.error("--repeat must be >= 7")

    design = Design()
    scenario = scenarios.gait_free()
    leg = exohinf.Exoskeleton(exohinf.ExoParams.default())
    controller = design.controller(leg)
    estimator = design.filter(leg)
    x0 = scenario.x0 + np.asarray(design.x0_offset)
    common = dict(estimator=estimator, x0=x0, x_hat0=scenario.x0, noise_std=design.noise_std, seed=1, substeps=4)

    def rust_run() -> exohinf.SimResult:
        return exohinf.simulate(leg, controller, scenario.reference, DURATION, **common)

    result = rust_run()  # warm-up (and the record the NumPy run replays the noise of)
    assert result.outcome == "completed" and len(result) == round(DURATION / design.dt)
    rust_s = []
    counters = cpu_times()
    for _ in range(args.repeat):
        start = time.perf_counter()
        rust_run()
        rust_s.append(time.perf_counter() - start)
    rust_contention = contention(counters, cpu_times())
    rust_median = statistics.median(rust_s)

    # The NumPy oracle on the same loop: its own model, SciPy's ARE, SciPy's periodic spline.
    np_leg = ref.Exoskeleton(ref.ExoParams.default())
    phase, q = scenarios.gait_cycle("Free")
    stride = 120.0 / scenarios.CADENCE_STEPS_PER_MIN["Free"]
    np_reference = ref.spline_reference(phase * stride, q, periodic=True)
    noise = result.y - result.x[:, [0, 2]]
    n_np = round(args.numpy_seconds / design.dt)
    numpy_s = []
    for _ in range(args.numpy_repeat):
        np_ctrl = ref.HinfController(np_leg, np.diag(design.q), design.r, design.rho, dt=design.dt)
        np_filter = ref.HinfKalmanFilter(
            np_leg, design.dt, np.diag(design.filter_q), max(design.noise_std, 1e-6 * np.pi / 180) ** 2 * np.eye(2), theta=design.theta
        )
        start = time.perf_counter()
        np_result = ref.simulate(
            np_leg, np_ctrl, np_reference, args.numpy_seconds, estimator=np_filter, x0=x0, x_hat0=scenario.x0, noise=noise[:n_np], substeps=4
        )
        numpy_s.append(time.perf_counter() - start)
    numpy_run = statistics.median(numpy_s)
    numpy_scaled = numpy_run * DURATION / args.numpy_seconds
    peak_u = np.max(np.abs(result.u[:n_np]), axis=0)
    agreement = {
        "samples": n_np,
        "max_abs_angle_rad": float(np.max(np.abs(result.x[:n_np, [0, 2]] - np_result.x[:, [0, 2]]))),
        "max_abs_velocity_rad_s": float(np.max(np.abs(result.x[:n_np, [1, 3]] - np_result.x[:, [1, 3]]))),
        "max_torque_rel_to_peak": float(np.max(np.abs(result.u[:n_np] - np_result.u) / peak_u)),
    }

    report = {
        "run": {
            "scenario": "gait_free",
            "duration_s": DURATION,
            "dt_s": design.dt,
            "samples": len(result),
            "substeps": 4,
            "estimator": "HinfKalmanFilter",
            "theta": design.theta,
            "noise_std_rad": design.noise_std,
            "mode": "feedforward",
        },
        "rust": {
            "repeat": args.repeat,
            "median_s": rust_median,
            "min_s": min(rust_s),
            "max_s": max(rust_s),
            "all_s": rust_s,
            "per_sample_us": rust_median / len(result) * 1e6,
            "target_s": TARGET_MS / 1e3,
            "meets_target": rust_median <= TARGET_MS / 1e3,
        },
        "numpy": {
            "simulated_s": args.numpy_seconds,
            "repeat": args.numpy_repeat,
            "median_s": numpy_run,
            "all_s": numpy_s,
            "scaled_to_full_run_s": numpy_scaled,
            "scaled": args.numpy_seconds != DURATION,
            "per_sample_us": numpy_run / n_np * 1e6,
        },
        "ratio_numpy_over_rust": numpy_scaled / rust_median,
        "agreement_overlap": agreement,
        "machine": {
            "python": platform.python_version(),
            "platform": platform.platform(),
            "processor": platform.processor(),
            "cpus": os.cpu_count(),
            "load_average_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
            "during_rust_timing": rust_contention,
            "numpy": np.__version__,
        },
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")

    print(f"gait_free, {DURATION:g} s at 1 kHz, H∞ controller + H∞ filter, plant RK4 with 4 substeps")
    print(
        f"Rust   (exohinf.simulate): median {rust_median * 1e3:.1f} ms over {args.repeat} runs "
        f"(min {min(rust_s) * 1e3:.1f}, max {max(rust_s) * 1e3:.1f}; {report['rust']['per_sample_us']:.2f} µs/sample) "
        f"— target ≤ {TARGET_MS:g} ms: {'met' if report['rust']['meets_target'] else 'NOT met'}"
    )
    how = "the full run" if args.numpy_seconds == DURATION else f"{args.numpy_seconds:g} s simulated, scaled ×{DURATION / args.numpy_seconds:g}"
    print(f"NumPy  (exohinf.reference): {numpy_run:.2f} s for {how} → {numpy_scaled:.1f} s ({report['numpy']['per_sample_us']:.0f} µs/sample)")
    print(f"ratio NumPy / Rust: {report['ratio_numpy_over_rust']:.0f}×")
    if rust_contention is not None:
        print(
            f"machine during the Rust timing: {rust_contention['idle_share']:.0%} idle, "
            f"{rust_contention['steal_share']:.0%} stolen by the hypervisor, load {report['machine']['load_average_1min']:.2f} "
            f"on {os.cpu_count()} CPUs"
        )
    print(
        f"agreement over the first {n_np} samples: angles {agreement['max_abs_angle_rad']:.1e} rad, "
        f"velocities {agreement['max_abs_velocity_rad_s']:.1e} rad/s, torques {agreement['max_torque_rel_to_peak']:.1e} of peak"
    )
    print(f"written: {args.out}")


if __name__ == "__main__":
    main()
