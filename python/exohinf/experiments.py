"""The experiments of ``exohinf reproduce``: the default design, one run per scenario, and the
report (PNG + CSV per run, a Markdown table of metrics, the closing comparison tables)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from exohinf import scenarios
from exohinf._exohinf import Exoskeleton, ExoParams, HinfController, HinfKalmanFilter
from exohinf.sim import SimResult, simulate

DEG = math.pi / 180.0


@dataclass(frozen=True)
class Design:
    """The controller and filter settings used by the reproduction (documented in the README).

    Q, r, ρ: the H∞ controller's weights (ρ above ρ_min ≈ 5.6 of this Q at r = 0.01 at rest and along all
    scenarios). Filter: process noise ``filter_q`` per sample, measurement noise from the
    encoder noise ``noise_std`` [rad], bound ``theta``.
    """

    q: tuple[float, float, float, float] = (1e4, 10.0, 1e4, 10.0)
    r: float = 0.01
    rho: float = 8.0
    dt: float = 1e-3
    noise_std: float = 0.05 * DEG
    filter_q: tuple[float, float, float, float] = (1e-10, 1e-5, 1e-10, 1e-5)
    theta: float = 1e-3
    #: The plant starts this far from the reference [rad, rad/s] (the paper's figures show the
    #: convergence); the filter and controller start from the reference state.
    x0_offset: tuple[float, float, float, float] = (5 * DEG, 0.0, -5 * DEG, 0.0)

    def controller(self, model: Exoskeleton, mode: str = "feedforward", **kwargs: Any) -> HinfController:
        return HinfController(model, np.diag(self.q), self.r, self.rho, dt=self.dt, mode=mode, **kwargs)

    def filter(self, model: Exoskeleton) -> HinfKalmanFilter:
        r = max(self.noise_std, 1e-6 * DEG) ** 2
        return HinfKalmanFilter(model, self.dt, np.diag(self.filter_q), r * np.eye(2), theta=self.theta)


def run(
    name: str,
    design: Design = Design(),
    mode: str = "feedforward",
    estimate: bool = True,
    plant: Exoskeleton | None = None,
    rho: float | None = None,
    offset: bool = True,
) -> SimResult:
    """One scenario in closed loop: the nominal plant (unless given), the H∞ controller in
    ``mode``, and the H∞ filter on noisy angles (``estimate``) or the exact state; the plant
    starts ``design.x0_offset`` off the reference when ``offset``."""
    model = Exoskeleton(ExoParams.default())
    plant = plant or model
    if rho is not None:
        design = Design(**{**design.__dict__, "rho": rho})
    scenario = scenarios.get(name)
    controller = design.controller(model, mode)
    estimator = design.filter(model) if estimate else None
    noise = design.noise_std if estimate else 0.0
    x0 = scenario.x0 + (np.asarray(design.x0_offset) if offset else 0.0)
    return simulate(
        plant,
        controller,
        scenario.reference,
        scenario.duration,
        estimator=estimator,
        x0=x0,
        x_hat0=scenario.x0,
        noise_std=noise,
    )


#: Start of the steady-state window of the tables [s] (after the initial transient).
STEADY_AFTER = 1.0


def _row(label: str, result: SimResult) -> str:
    m = result.metrics()
    error = np.degrees(result.x[:, [0, 2]] - result.x_ref[:, [0, 2]])
    steady = error[result.t >= STEADY_AFTER]
    rms = np.sqrt(np.mean(steady**2, axis=0))
    peak = np.max(np.abs(steady), axis=0)
    tau = m["peak_torque"]
    return (
        f"| {label} | {rms[0]:.4f} | {rms[1]:.4f} | {peak[0]:.4f} | {peak[1]:.4f} | "
        f"{tau[0]:.1f} | {tau[1]:.1f} | {m['control_energy']:.1f} | {m['control_not_ok']} | {m['estimator_fallbacks']} |"
    )


HEADER = (
    f"| run | RMS e1 [deg] | RMS e2 [deg] | max e1 [deg] | max e2 [deg] | peak τ1 [N·m] | peak τ2 [N·m] "
    "| ∫uᵀu dt [N²m²s] | controller faults | filter fallbacks |\n|---|---|---|---|---|---|---|---|---|---|"
)


def reproduce(out: Path, names: list[str] | None = None, progress: bool = True) -> Path:
    """Runs every scenario (default all), writes ``NAME.png``, ``NAME.csv`` and ``metrics.md``."""
    from tqdm import tqdm

    from exohinf.plotting import save_result_plot

    out.mkdir(parents=True, exist_ok=True)
    names = names or scenarios.names()
    design = Design()
    rows = []
    for name in tqdm(names, desc="scenarios", disable=not progress):
        scenario = scenarios.get(name)
        result = run(name, design)
        save_result_plot(result, out / f"{name}.png", f"{name}: {scenario.description.splitlines()[0]}")
        result.to_csv(out / f"{name}.csv")
        rows.append(_row(name, result))
    comparison = []
    for label, mode, estimate in [
        ("feedback only (paper, eq. 50), full state", "paper", False),
        ("feedback only (paper, eq. 50), H∞ filter", "paper", True),
        ("feedforward + H∞, full state", "feedforward", False),
        ("feedforward + H∞, H∞ filter", "feedforward", True),
    ]:
        comparison.append(_row(label, run("gait_free", design, mode=mode, estimate=estimate, offset=False)))
    text = "\n".join(
        [
            "# exohinf reproduce",
            "",
            f"Design: Q = diag{design.q}, r = {design.r}, ρ = {design.rho}, dt = {design.dt} s; "
            f"H∞ filter θ = {design.theta}, angle noise σ = {math.degrees(design.noise_std):.3f}°.",
            "",
            "## Every scenario (feedforward + H∞, H∞ filter on noisy angles, initial offset "
            f"{np.degrees(design.x0_offset[0]):.0f}° hip, {np.degrees(design.x0_offset[2]):.0f}° knee)",
            "",
            f"Errors are over t ≥ {STEADY_AFTER} s (after the initial transient); torques and energy over the whole run.",
            "",
            HEADER,
            *rows,
            "",
            "## Nominal free-speed gait from the reference state: the paper's law vs ours, full state vs filter",
            "",
            HEADER,
            *comparison,
            "",
        ]
    )
    path = out / "metrics.md"
    path.write_text(text, encoding="utf-8")
    return path
