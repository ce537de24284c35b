"""One control tick — H∞ filter step + linearization + H∞ Riccati + gain + torque — through the
Python API (Rust underneath) against the same tick of the NumPy/SciPy reference, timed in the
same run on the same gait samples. Prints medians and their ratio and writes a JSON file.

    python benches/tick_vs_reference.py [--ticks 2000] [--out benches/results/tick_vs_reference.json]

Each Python-API tick is two FFI calls (`HinfKalmanFilter.step`, `HinfController.update`), so
the figure includes the binding overhead; the Rust tick alone is in `cargo bench --bench tick`.
The same tick through the lifecycle (`ExoController.update`: one call, the reference sampled in
Rust, the measurement a mapping of the state interfaces) is timed too, with the gait's multisine
and with the same gait recorded as a 10 000-knot spline (one binary search more per tick).
BLAS runs single-threaded (set before NumPy is imported), the fair setting for 4×4 problems.
"""

from __future__ import annotations

import os

# Small (4×4) problems: a multi-threaded BLAS only adds thread hand-offs (≈ 10× slower on this
# shared 2-core box), which would flatter the ratio. One thread is the fair setting for SciPy.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

import numpy as np

import exohinf
from exohinf import reference as ref
from exohinf import scenarios
from exohinf.experiments import Design


def time_ticks(controller, estimator, samples, qd, dqd, ddqd) -> list[float]:
    """Per-tick wall times [s] of filter step + controller update over the samples."""
    times = []
    u = np.zeros(2)
    for y, q, dq, ddq in zip(samples, qd, dqd, ddqd):
        start = time.perf_counter()
        x_hat = estimator.step(y, u)
        u = controller.update(x_hat, q, dq, ddq)
        times.append(time.perf_counter() - start)
    return times


def time_lifecycle(leg, design, reference, samples, t) -> list[float]:
    """Per-tick wall times [s] of `ExoController.update` over the samples, tracking `reference`."""
    lifecycle = exohinf.ExoController(leg, reference)
    lifecycle.configure(design.controller(leg), design.filter(leg), update_rate_hz=1.0 / design.dt)
    q0, dq0, _ = reference.evaluate(0.0)
    lifecycle.activate(exohinf.Exoskeleton.state(q0, dq0))
    dt = design.dt
    times = []
    for y, tk in zip(samples, t):
        measurement = {"hip/position": float(y[0]), "knee/position": float(y[1])}
        start = time.perf_counter()
        lifecycle.update(float(tk), dt, measurement)
        times.append(time.perf_counter() - start)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=2000)
    parser.add_argument("--out", default="benches/results/tick_vs_reference.json")
    args = parser.parse_args()

    design = Design()
    gait = scenarios.get("gait_free")
    t = np.arange(args.ticks) * design.dt
    qd, dqd, ddqd = gait.reference.evaluate(t)
    samples = qd.copy()  # the leg on its reference: angles measured exactly

    leg = exohinf.Exoskeleton(exohinf.ExoParams.default())
    rust = time_ticks(design.controller(leg), design.filter(leg), samples, qd, dqd, ddqd)
    hosted = time_lifecycle(leg, design, gait.reference, samples, t)
    t_recorded = np.arange(10_000) * design.dt
    recorded = exohinf.Reference.from_samples(t_recorded, gait.reference.evaluate(t_recorded)[0])
    hosted_spline = time_lifecycle(leg, design, recorded, samples, t)

    ref_leg = ref.Exoskeleton(ref.ExoParams.default())
    ref_controller = ref.HinfController(ref_leg, np.diag(design.q), design.r, design.rho, dt=design.dt)
    ref_filter = ref.HinfKalmanFilter(
        ref_leg, design.dt, np.diag(design.filter_q), design.noise_std**2 * np.eye(2), theta=design.theta
    )
    n_ref = max(args.ticks // 10, 50)
    numpy = time_ticks(ref_controller, ref_filter, samples[:n_ref], qd, dqd, ddqd)

    rust_median = statistics.median(rust)
    numpy_median = statistics.median(numpy)
    result = {
        "ticks_python_api": len(rust),
        "ticks_numpy_reference": len(numpy),
        "python_api_median_us": rust_median * 1e6,
        "python_api_p99_us": float(np.percentile(rust, 99)) * 1e6,
        "lifecycle_median_us": statistics.median(hosted) * 1e6,
        "lifecycle_spline_10k_median_us": statistics.median(hosted_spline) * 1e6,
        "numpy_reference_median_us": numpy_median * 1e6,
        "speedup_median": numpy_median / rust_median,
        "python": platform.python_version(),
        "machine": platform.machine(),
    }
    print(f"python API tick (Rust):  median {result['python_api_median_us']:9.2f} µs  (p99 {result['python_api_p99_us']:.2f} µs, {len(rust)} ticks)")
    print(f"lifecycle update (Rust): median {result['lifecycle_median_us']:9.2f} µs  ({len(hosted)} ticks)")
    print(f"  10 000-knot spline:    median {result['lifecycle_spline_10k_median_us']:9.2f} µs  ({len(hosted_spline)} ticks)")
    print(f"NumPy/SciPy reference:   median {result['numpy_reference_median_us']:9.2f} µs  ({len(numpy)} ticks)")
    print(f"ratio (reference / Rust): {result['speedup_median']:.0f}x")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2), encoding="utf-8")


if __name__ == "__main__":
    main()
