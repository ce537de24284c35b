"""``exohinf compare``: our controller side by side with the ones users would pick instead, on
the same plant, scenarios and conditions, with a reproducible Markdown report.

Controllers (all but the NMPC run per tick in Rust, in ``simulate_batch``):

- ``pd_gravity``: PD + gravity compensation;
- ``computed_torque``: feedback linearization + PD (the common exoskeleton choice; the
  "global linearization" approach);
- ``sliding_mode``: sliding mode with a boundary layer (on the computed-torque structure);
- ``lqr_once``: LQR designed once at rest (the "linearize once" approach), feedback only;
- ``lqr_once_ff``: the same gain plus our flatness feedforward — against ours, it isolates the
  effect of re-linearizing every sample;
- ``hinf_paper``: the paper's law u = −K(x̂ − x_d) (re-linearized H∞ gain, no feedforward);
- ``hinf_ff``: ours, the flatness feedforward + the re-linearized H∞ feedback;
- ``nmpc``: nonlinear MPC with CasADi (:mod:`exohinf.nmpc`), run from Python at 100 Hz.

Conditions (:data:`CONDITIONS`): nominal; parameter mismatch ±10/20/30 % (Monte Carlo);
step, sinusoid and impulse interaction torques; angle noise with the H∞ filter; torque limits;
and all at once (Monte Carlo). Scenarios: the six setpoints and five gait speeds of
:mod:`exohinf.scenarios`. Every baseline is tuned by :func:`tune` under the same torque budget
(the result is cached in ``exohinf/data/tunings.json``). :func:`compare` runs everything and
writes the report; the tables, the plots and the conclusions are computed from the runs.
"""

from __future__ import annotations

import json
import math
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass, field, replace
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from exohinf import scenarios as scenario_lib
from exohinf._errors import ExohinfError
from exohinf._exohinf import (
    ComputedTorqueController,
    Disturbance,
    ExoParams,
    Exoskeleton,
    HinfController,
    LqrController,
    PdGravityController,
    SlidingModeController,
)
from exohinf.batch import BatchResult, Job, simulate_batch
from exohinf.experiments import Design

__all__ = [
    "LIMITS",
    "FAIL_ERROR_DEG",
    "BUDGET_FACTOR",
    "CONTROLLERS",
    "CONDITIONS",
    "Condition",
    "Settings",
    "build_job",
    "make_controller",
    "perturbed_plants",
    "load_tunings",
    "tune",
    "run_all",
    "summarize",
    "compare",
]

DEG = math.pi / 180.0
#: Actuator torque limits [N·m] (hip, knee): the torque budget of the tuning and the saturation
#: of the torque-limited conditions.
LIMITS = (100.0, 60.0)
#: A run fails when the plant diverges or the angle error exceeds this anywhere [deg].
FAIL_ERROR_DEG = 15.0
#: The energy budget of the tuning: ∫uᵀu dt at most this times that of our controller at the
#: design weights (``experiments.Design``) on the tuning case.
BUDGET_FACTOR = 1.10
#: The design the budget is measured on (the weights of ``exohinf reproduce``).
DESIGN = Design()
#: The tuning case starts this far from the reference [rad] (hip, knee), so that the gains
#: matter (on the exact nominal model every model-based law tracks perfectly at any gain).
TUNING_OFFSET = (2 * DEG, 0.0, -2 * DEG, 0.0)
OURS = "hinf_ff"
#: Tuning grid points per axis, by the number of tuned parameters; compass starts.
GRID_POINTS = {2: 11, 3: 7}
STARTS = 6


@dataclass(frozen=True)
class ControllerInfo:
    label: str
    description: str
    #: Tuned parameters: (name, low, high, start), all in log10 space.
    space: tuple[tuple[str, float, float, float], ...] = ()
    rust: bool = True


CONTROLLERS: dict[str, ControllerInfo] = {
    "pd_gravity": ControllerInfo(
        "PD + gravity",
        "τ = G(q) − Kp e − Kd ė; Kd,j = 2ζ√(Kp,j M_jj(0)); tuned: Kp hip, Kp knee [N·m/rad], ζ",
        (("kp_hip", 1.0, 5.0, 2.6), ("kp_knee", 1.0, 5.0, 2.3), ("zeta", -1.0, 0.5, -0.15)),
    ),
    "computed_torque": ControllerInfo(
        "computed torque",
        "τ = M(q)(q̈_d − Kd ė − Kp e) + C + G; Kp = ω², Kd = 2ζω; tuned: ω hip, ω knee [rad/s], ζ",
        (("omega_hip", 0.0, 2.5, 1.3), ("omega_knee", 0.0, 2.5, 1.3), ("zeta", -0.7, 0.5, 0.0)),
    ),
    "sliding_mode": ControllerInfo(
        "sliding mode",
        "s = ė + Λe, τ = M(q)(q̈_d − Λė − K sat(s/φ)) + C + G; tuned: Λ [1/s], K [rad/s²], φ [rad/s] (same per joint)",
        (("lam", 0.0, 2.5, 1.3), ("gain", -1.0, 4.0, 1.0), ("boundary", -3.0, 1.0, -1.0)),
    ),
    "lqr_once": ControllerInfo(
        "LQR once (no ff)",
        "u = −K(x̂ − x_d), K the LQR gain at rest (x = 0), r = 0.01; tuned: Q = diag(qa, qv, qa, qv)",
        (("qa", 0.0, 7.0, 4.0), ("qv", -4.0, 4.0, 1.0)),
    ),
    "lqr_once_ff": ControllerInfo(
        "LQR once + ff",
        "u = τ_d − K(x̂ − x_d), K the LQR gain at rest, r = 0.01; tuned: Q = diag(qa, qv, qa, qv)",
        (("qa", 0.0, 7.0, 4.0), ("qv", -4.0, 4.0, 1.0)),
    ),
    "hinf_paper": ControllerInfo(
        "H∞ paper (fb only)",
        "the paper's eq. 50: u = −K(x̂ − x_d), K re-linearized each sample, r = 0.01; tuned: Q = diag(qa, qv, qa, qv), ρ",
        (("qa", 0.0, 7.0, 4.0), ("qv", -4.0, 4.0, 1.0), ("rho", 0.5, 2.0, 0.9)),
    ),
    "hinf_ff": ControllerInfo(
        "ours (ff + H∞)",
        "u = τ_d − K(x̂ − x_d), K re-linearized each sample, r = 0.01; tuned: Q = diag(qa, qv, qa, qv), ρ",
        (("qa", 0.0, 7.0, 4.0), ("qv", -4.0, 4.0, 1.0), ("rho", 0.5, 2.0, 0.9)),
    ),
    "nmpc": ControllerInfo(
        "NMPC (CasADi)",
        "multiple shooting, RK4, 15 × 10 ms horizon, re-solved at 100 Hz, sqpmethod + qrqp, warm-started; "
        "weights of the design (not tuned)",
        (),
        rust=False,
    ),
}
RUST_CONTROLLERS = [k for k, v in CONTROLLERS.items() if v.rust]


@dataclass(frozen=True)
class Condition:
    """A test condition: plant perturbation (Monte Carlo when ``monte_carlo``), disturbance,
    sensing and actuator limits."""

    name: str
    description: str
    mismatch: float = 0.0
    com: float = 0.0
    monte_carlo: bool = False
    disturbance: str | None = None
    noise: bool = False
    limits: bool = False
    offset: bool = False


CONDITIONS: tuple[Condition, ...] = (
    Condition("nominal", "nominal plant, exact full state, no disturbance, no torque limits"),
    Condition("mismatch_10", "masses and inertias ×U(0.9, 1.1), COM distances ×U(0.9, 1.1)", 0.10, 0.10, True),
    Condition("mismatch_20", "masses and inertias ×U(0.8, 1.2), COM distances ×U(0.9, 1.1)", 0.20, 0.10, True),
    Condition("mismatch_30", "masses and inertias ×U(0.7, 1.3), COM distances ×U(0.9, 1.1)", 0.30, 0.10, True),
    Condition("step", "interaction torque step of 10 N·m on both joints from t = 1 s", disturbance="step"),
    Condition("sinusoid", "interaction torque 10 N·m · sin(2π·2 Hz·t) on both joints", disturbance="sinusoid"),
    Condition("impulse", "interaction impulse 1 N·m·s on both joints (50 N·m for 20 ms) at t = 1 s", disturbance="impulse"),
    Condition("noise", "angle noise σ = 0.05° on both joints; every controller fed by the H∞ filter", noise=True),
    Condition("torque_limits", "actuator saturation at 100 N·m (hip) and 60 N·m (knee)", limits=True),
    Condition(
        "combined",
        "±20 % masses/inertias, ±10 % COM, angle noise + H∞ filter, the 2 Hz sinusoid, torque limits",
        0.20,
        0.10,
        True,
        "sinusoid",
        True,
        True,
    ),
)
#: The case every controller is tuned on (not a report condition).
TUNING = Condition(
    "tuning",
    "free-speed gait, nominal plant, angle noise + H∞ filter, start 2° off (hip +2°, knee −2°), saturation installed",
    noise=True,
    limits=True,
    offset=True,
)
_BY_NAME = {c.name: c for c in (*CONDITIONS, TUNING)}


def disturbance(name: str | None) -> Disturbance | None:
    """The interaction torque of a condition (see :data:`CONDITIONS`)."""
    if name is None:
        return None
    if name == "step":
        return Disturbance.step([10.0, 10.0], 1.0)
    if name == "sinusoid":
        return Disturbance.sinusoid([10.0, 10.0], 2.0)
    if name == "impulse":
        return Disturbance.impulse([1.0, 1.0], 1.0, width=0.02)
    raise KeyError(name)


@lru_cache(maxsize=None)
def scenario(key: str) -> scenario_lib.Scenario:
    """A scenario by name; ``"gait_free:1"`` is ``gait_free`` with 1 stride."""
    name, _, strides = key.partition(":")
    if strides:
        return getattr(scenario_lib, name)(int(strides))
    return scenario_lib.get(name)


@lru_cache(maxsize=None)
def nominal_model() -> Exoskeleton:
    return Exoskeleton(ExoParams.default())


@lru_cache(maxsize=None)
def reference_energy(key: str, dt: float = 1e-3) -> float:
    """∫τ_dᵀτ_d dt of the scenario's reference on the nominal model over the simulated samples:
    the energy a perfect tracker needs (the unit of the energy ratios)."""
    sc = scenario(key)
    t = np.arange(int(round(sc.duration / dt))) * dt
    q, dq, ddq = sc.reference.evaluate(t)
    from exohinf.nmpc import _inverse_dynamics

    tau = _inverse_dynamics(ExoParams.default(), q, dq, ddq)
    return float(np.sum(tau**2) * dt)


def make_controller(name: str, params: dict[str, Any], model: Exoskeleton, limits: Sequence[float] | None) -> Any:
    """The exohinf controller ``name`` with the tuning ``params`` (see ``tunings.json``)."""
    dt = DESIGN.dt
    lim = None if limits is None else list(limits)
    if name == "pd_gravity":
        return PdGravityController(model, params["kp"], params["kd"], dt, torque_limit=lim)
    if name == "computed_torque":
        return ComputedTorqueController(model, params["kp"], params["kd"], dt, torque_limit=lim)
    if name == "sliding_mode":
        return SlidingModeController(model, params["lam"], params["gain"], params["boundary"], dt, torque_limit=lim)
    if name in ("lqr_once", "lqr_once_ff"):
        return LqrController(model, np.diag(params["q"]), params["r"], dt=dt, feedforward=name == "lqr_once_ff", torque_limit=lim)
    if name in ("hinf_paper", "hinf_ff"):
        mode = "paper" if name == "hinf_paper" else "feedforward"
        return HinfController(model, np.diag(params["q"]), params["r"], params["rho"], dt=dt, mode=mode, torque_limit=lim)
    raise KeyError(f"no Rust controller {name!r}")


def params_from_x(name: str, x: Iterable[float]) -> dict[str, Any]:
    """The controller parameters of a point ``x`` of its tuning space (log10 values)."""
    v = [10.0 ** float(xi) for xi in x]
    if name == "pd_gravity":
        m = nominal_model().mass_matrix([0.0, 0.0])
        kp = [v[0], v[1]]
        kd = [2 * v[2] * math.sqrt(kp[j] * m[j, j]) for j in range(2)]
        return {"kp": kp, "kd": kd}
    if name == "computed_torque":
        w = [v[0], v[1]]
        return {"kp": [wi**2 for wi in w], "kd": [2 * v[2] * wi for wi in w]}
    if name == "sliding_mode":
        return {"lam": [v[0]] * 2, "gain": [v[1]] * 2, "boundary": [v[2]] * 2}
    if name in ("lqr_once", "lqr_once_ff"):
        return {"q": [v[0], v[1], v[0], v[1]], "r": DESIGN.r}
    if name in ("hinf_paper", "hinf_ff"):
        return {"q": [v[0], v[1], v[0], v[1]], "r": DESIGN.r, "rho": v[2]}
    raise KeyError(name)


def design_params(name: str) -> dict[str, Any]:
    """The untuned design of the H∞ controllers (and the NMPC's weights)."""
    base = {"q": list(DESIGN.q), "r": DESIGN.r}
    if name in ("hinf_paper", "hinf_ff"):
        return {**base, "rho": DESIGN.rho}
    if name == "nmpc":
        return {**base, "horizon": 15, "step": 0.01, "solver": "sqp"}
    raise KeyError(name)


@lru_cache(maxsize=4096)
def _controller(name: str, params_json: str, limits: bool) -> Any:
    return make_controller(name, json.loads(params_json), nominal_model(), LIMITS if limits else None)


@lru_cache(maxsize=None)
def _filter() -> Any:
    return DESIGN.filter(nominal_model())


@lru_cache(maxsize=None)
def _disturbance(name: str | None) -> Disturbance | None:
    return disturbance(name)


def run_spec(
    controller: str,
    params: dict[str, Any],
    scenario_key: str,
    condition: str,
    plant: ExoParams | dict[str, float],
    plant_index: int = -1,
    seed: int = 0,
) -> dict[str, Any]:
    """A plain-data (picklable, JSON-able) description of one run; :func:`build_job` makes it a
    :class:`~exohinf.batch.Job` (on a Dask worker too)."""
    plant_dict = plant.as_dict() if isinstance(plant, ExoParams) else dict(plant)
    return {
        "controller": controller,
        "params": params,
        "scenario": scenario_key,
        "condition": condition,
        "plant": plant_dict,
        "plant_index": plant_index,
        "seed": seed,
    }


def build_job(spec: dict[str, Any]) -> Job:
    """The job of a :func:`run_spec` description (controllers, references and the filter are
    built once per process and shared)."""
    cond = _BY_NAME[spec["condition"]]
    sc = scenario(spec["scenario"])
    controller = _controller(spec["controller"], json.dumps(spec["params"], sort_keys=True), cond.limits)
    x0 = sc.x0 + (np.asarray(TUNING_OFFSET) if cond.offset else 0.0)
    return Job(
        plant=ExoParams(**spec["plant"]),
        controller=controller,
        reference=sc.reference,
        duration=sc.duration,
        estimator=_filter() if cond.noise else None,
        x0=x0,
        x_hat0=sc.x0,
        noise_std=DESIGN.noise_std if cond.noise else 0.0,
        disturbance=_disturbance(cond.disturbance),
        seed=int(spec["seed"]),
        tags={
            "controller": spec["controller"],
            "condition": spec["condition"],
            "scenario": spec["scenario"],
            "plant_index": int(spec["plant_index"]),
            "seed": int(spec["seed"]),
        },
    )


def perturbed_plants(n: int, mismatch: float, com: float, seed: int) -> list[ExoParams]:
    """``n`` plants around the default: m1, m2, I1, I2 each multiplied by an independent
    U(1 − mismatch, 1 + mismatch), d1, d2 by U(1 − com, 1 + com); lengths and g unchanged.
    Drawn from ``numpy.random.default_rng(seed)`` (PCG64) in that order, plant by plant."""
    rng = np.random.default_rng(seed)
    base = ExoParams.default().as_dict()
    plants = []
    for _ in range(n):
        f = rng.uniform(1 - mismatch, 1 + mismatch, size=4)
        c = rng.uniform(1 - com, 1 + com, size=2)
        p = dict(base)
        p.update(m1=base["m1"] * f[0], m2=base["m2"] * f[1], I1=base["I1"] * f[2], I2=base["I2"] * f[3])
        p.update(d1=base["d1"] * c[0], d2=base["d2"] * c[1])
        plants.append(ExoParams(**p))
    return plants


# --- tunings -----------------------------------------------------------------------------------


def tunings_path() -> Path:
    """The packaged cache of the tunings (``exohinf/data/tunings.json``)."""
    return Path(str(resources.files("exohinf") / "data" / "tunings.json"))


def load_tunings(path: str | Path | None = None) -> dict[str, Any]:
    """The tunings written by :func:`tune` (default: the packaged cache)."""
    path = Path(path) if path is not None else tunings_path()
    return json.loads(path.read_text(encoding="utf-8"))


def controller_params(tunings: dict[str, Any], name: str) -> dict[str, Any]:
    if name == "nmpc":
        return tunings.get("nmpc", design_params("nmpc"))
    return tunings["controllers"][name]["params"]


def _score(row: dict[str, Any], budget: float) -> tuple[float, float, bool]:
    """(objective [deg], constraint violation, feasible) of a tuning run."""
    if row is None or row["outcome"] != "completed" or not math.isfinite(row["rms_error_hip"]):
        return math.inf, math.inf, False
    j = 0.5 * (row["rms_error_hip"] + row["rms_error_knee"]) / DEG
    v = max(0.0, row["peak_torque_hip"] / LIMITS[0] - 0.999) + max(0.0, row["peak_torque_knee"] / LIMITS[1] - 0.999)
    v += max(0.0, row["control_energy"] / budget - 1.0)
    return j, v, v == 0.0


def _key(s: tuple[float, float, bool]) -> tuple[int, float]:
    j, v, ok = s
    return (0, j) if ok else (1, v if math.isfinite(v) else math.inf)


def _evaluate(name: str, points: list[np.ndarray], threads: int | None) -> list[dict[str, Any] | None]:
    """Runs the tuning case for each point; None where the controller cannot be built."""
    nominal = ExoParams.default()
    jobs, slots = [], []
    for i, x in enumerate(points):
        try:
            jobs.append(build_job(run_spec(name, params_from_x(name, x), "gait_free", "tuning", nominal)))
            slots.append(i)
        except (ExohinfError, ValueError, np.linalg.LinAlgError):
            pass
    out: list[dict[str, Any] | None] = [None] * len(points)
    if jobs:
        res = simulate_batch(jobs, progress=False, threads=threads, timing=False)
        for i, row in zip(slots, res.rows()):
            out[i] = row
    return out


def _compass(name: str, start: tuple, lo: np.ndarray, hi: np.ndarray, step: np.ndarray, budget: float, threads: int | None) -> tuple[tuple, int]:
    """Compass search from ``start`` = (score, x, row): ± ``step`` along each axis (one batch),
    move to the best improvement, else halve the step; until the step is below 0.005 decades."""
    best, evaluations, d = start, 0, len(lo)
    while np.max(step) > 0.005 and evaluations < 1000:
        trial = []
        for i in range(d):
            for sign in (-1.0, 1.0):
                x = best[1].copy()
                x[i] = np.clip(x[i] + sign * step[i], lo[i], hi[i])
                trial.append(x)
        rows = _evaluate(name, trial, threads)
        evaluations += len(trial)
        cand = min(((_score(r, budget) if r else (math.inf, math.inf, False), x, r) for x, r in zip(trial, rows)), key=lambda s: _key(s[0]))
        if _key(cand[0]) < _key(best[0]):
            best = cand
        else:
            step = step / 2
    return best, evaluations


def _search(name: str, budget: float, threads: int | None, log: Callable[[str], None]) -> dict[str, Any]:
    """A full grid, then a compass search from each of the best :data:`STARTS` grid points, in
    the controller's log10 space (see :func:`tune`)."""
    space = CONTROLLERS[name].space
    lo = np.array([s[1] for s in space])
    hi = np.array([s[2] for s in space])
    d = len(space)
    per_axis = GRID_POINTS[d]
    axes = [np.linspace(lo[i], hi[i], per_axis) for i in range(d)]
    grid = [np.array(p) for p in np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, d)]
    grid.append(np.array([s[3] for s in space]))
    rows = _evaluate(name, grid, threads)
    scored = sorted(((_score(r, budget) if r else (math.inf, math.inf, False), x, r) for x, r in zip(grid, rows)), key=lambda s: _key(s[0]))
    evaluations = len(grid)
    best = scored[0]
    for start in scored[:STARTS]:
        found, n = _compass(name, start, lo, hi, (hi - lo) / (per_axis - 1) / 2, budget, threads)
        evaluations += n
        if _key(found[0]) < _key(best[0]):
            best = found
    (j, v, ok), x, row = best
    log(f"  {name}: objective {j:.4f}° {'feasible' if ok else f'INFEASIBLE (violation {v:.3g})'} after {evaluations} runs")
    return {
        "params": params_from_x(name, x),
        "x_log10": [float(xi) for xi in x],
        "space": [{"name": s[0], "log10_low": s[1], "log10_high": s[2]} for s in space],
        "objective_deg": float(j),
        "feasible": bool(ok),
        "violation": float(v),
        "peak_torque": [float(row["peak_torque_hip"]), float(row["peak_torque_knee"])] if row else None,
        "control_energy": float(row["control_energy"]) if row else None,
        "evaluations": evaluations,
    }


def tune(threads: int | None = None, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Tunes every Rust controller on the tuning case (:data:`TUNING`, the free-speed gait)
    under the same torque budget and returns the tunings (the content of ``tunings.json``).

    Objective: the RMS angle error over the run, mean of hip and knee [deg]. Constraints: the
    torque never reaches the limits (peak < 0.999 × 100 / 60 N·m), ∫uᵀu dt ≤ 1.10 × that of ours
    at the design weights on the same case, the run completes. Search, in log10 of the
    parameters (:data:`CONTROLLERS` spaces): a full grid (11 points per axis for 2 parameters,
    7 for 3), then a compass search from each of the 6 best grid points (± half the grid step
    per axis, halved when nothing improves, down to 0.005 decades); the best point found.
    Ours is tuned the same way.
    """
    nominal = ExoParams.default()
    design_job = build_job(run_spec(OURS, design_params(OURS), "gait_free", "tuning", nominal))
    design = next(simulate_batch([design_job], progress=False, threads=threads, timing=False).rows())
    budget = BUDGET_FACTOR * design["control_energy"]
    log(f"energy budget: {BUDGET_FACTOR} × {design['control_energy']:.1f} = {budget:.1f} N²m²s")
    out: dict[str, Any] = {
        "version": 1,
        "protocol": {
            "case": TUNING.description,
            "scenario": "gait_free",
            "objective": "RMS angle error over the run, mean of hip and knee [deg]",
            "constraints": f"peak torque < 0.999 × {LIMITS} N·m; ∫uᵀu dt ≤ {BUDGET_FACTOR} × ours at the design weights; run completes",
            "search": "log10 grid (11 per axis for 2 parameters, 7 for 3), then a compass search from each of the 6 best grid points, to 0.005 decades",
            "limits": list(LIMITS),
            "budget_energy": budget,
            "design_energy": design["control_energy"],
            "design_objective_deg": 0.5 * (design["rms_error_hip"] + design["rms_error_knee"]) / DEG,
            "design_peak_torque": [design["peak_torque_hip"], design["peak_torque_knee"]],
        },
        "controllers": {},
        "nmpc": design_params("nmpc"),
    }
    for name in RUST_CONTROLLERS:
        out["controllers"][name] = _search(name, budget, threads, log)
    return out


# --- running -----------------------------------------------------------------------------------


@dataclass
class Settings:
    """What :func:`compare` runs. ``quick``: two scenarios, a handful of plants, NMPC on one
    stride of the free gait (the CI check)."""

    quick: bool = False
    seed: int = 2026
    plants: int | None = None
    scenarios: tuple[str, ...] | None = None
    nmpc: bool = True
    nmpc_plants: int | None = None
    nmpc_workers: int | None = None
    threads: int | None = None
    progress: bool = True
    conditions: tuple[str, ...] = field(default_factory=lambda: tuple(c.name for c in CONDITIONS))

    def resolved(self) -> Settings:
        s = replace(self)
        if s.plants is None:
            s.plants = 6 if s.quick else 500
        if s.scenarios is None:
            s.scenarios = ("setpoint1", "gait_free") if s.quick else tuple(scenario_lib.names())
        if s.nmpc_plants is None:
            s.nmpc_plants = 0 if s.quick else 10
        if s.nmpc_workers is None:
            s.nmpc_workers = 1 if s.quick else max(1, min(2, os.cpu_count() or 1))
        return s

    @property
    def nmpc_scenarios(self) -> tuple[str, ...]:
        """Where the NMPC runs: one stride of the free gait in quick mode, every scenario
        otherwise (its Monte Carlo subset: :attr:`nmpc_mc_scenarios`)."""
        return ("gait_free:1",) if self.quick else tuple(self.scenarios or ())

    @property
    def nmpc_mc_scenarios(self) -> tuple[str, ...]:
        return ("setpoint2", "gait_free")


def condition_seed(seed: int, condition: str) -> int:
    """The seed of a condition's plants: base seed + 1000 × its index in :data:`CONDITIONS`."""
    return seed + 1000 * [c.name for c in CONDITIONS].index(condition)


def plants_of(cond: Condition, settings: Settings) -> list[tuple[int, ExoParams]]:
    """(plant index, parameters): index −1 is the nominal plant."""
    if not cond.monte_carlo:
        return [(-1, ExoParams.default())]
    assert settings.plants is not None
    return list(enumerate(perturbed_plants(settings.plants, cond.mismatch, cond.com, condition_seed(settings.seed, cond.name))))


def noise_seed(settings: Settings, cond: Condition, plant_index: int) -> int:
    """The seed of the measurement noise of a run (only used where there is noise)."""
    return condition_seed(settings.seed, cond.name) + 1 + max(plant_index, 0) if cond.noise else 0


def specs(settings: Settings, tunings: dict[str, Any], controllers: Sequence[str]) -> Iterator[dict[str, Any]]:
    """Every run of the report for ``controllers``: conditions × plants × scenarios."""
    for cname in settings.conditions:
        cond = _BY_NAME[cname]
        for index, plant in plants_of(cond, settings):
            for key in settings.scenarios or ():
                for name in controllers:
                    yield run_spec(name, controller_params(tunings, name), key, cname, plant, index, noise_seed(settings, cond, index))


def nmpc_specs(settings: Settings, tunings: dict[str, Any], controllers: Sequence[str]) -> list[dict[str, Any]]:
    """The runs of the NMPC comparison (for the NMPC and, on identical jobs, ``controllers``):
    the single-plant conditions on :attr:`Settings.nmpc_scenarios` and, for the Monte Carlo
    conditions, the first ``nmpc_plants`` plants on :attr:`Settings.nmpc_mc_scenarios`."""
    out = []
    for cname in settings.conditions:
        cond = _BY_NAME[cname]
        if cond.monte_carlo:
            if not settings.nmpc_plants:
                continue
            plants = plants_of(cond, settings)[: settings.nmpc_plants]
            keys = settings.nmpc_mc_scenarios
        else:
            if settings.quick and cname != "nominal":
                continue
            plants = plants_of(cond, settings)
            keys = settings.nmpc_scenarios
        for index, plant in plants:
            for key in keys:
                for name in controllers:
                    out.append(run_spec(name, controller_params(tunings, name), key, cname, plant, index, noise_seed(settings, cond, index)))
    return out


@lru_cache(maxsize=8)
def _nmpc_controller(params_json: str, limits: bool, key: str) -> Any:
    from exohinf.nmpc import NmpcController

    p = json.loads(params_json)
    return NmpcController(
        nominal_model(),
        scenario(key).reference,
        Q=np.diag(p["q"]),
        r=p["r"],
        horizon=p["horizon"],
        step=p["step"],
        dt=DESIGN.dt,
        torque_limit=LIMITS if limits else None,
        solver=p["solver"],
    )


def run_nmpc(spec: dict[str, Any]) -> dict[str, Any]:
    """One NMPC run of a :func:`run_spec` (with ``controller`` "nmpc"), in this process,
    through ``simulate`` with the same plant, reference, noise, filter and disturbance as the
    batch jobs; returns its row (the batch columns; ``tick_*_us`` are the solve times)."""
    from exohinf.sim import simulate

    job = build_job({**spec, "controller": "hinf_ff", "params": design_params("hinf_ff")})
    cond = _BY_NAME[spec["condition"]]
    nmpc = _nmpc_controller(json.dumps(spec["params"], sort_keys=True), cond.limits, spec["scenario"])
    nmpc.clear_timing()
    start = time.perf_counter()
    r = simulate(
        Exoskeleton(job.plant),
        nmpc.controller(),
        job.reference,
        job.duration,
        estimator=job.estimator,
        x0=job.x0,
        x_hat0=job.x_hat0,
        noise_std=job.noise_std,
        disturbance=job.disturbance,
        seed=job.seed,
    )
    wall = time.perf_counter() - start
    m = r.metrics()
    solve = np.asarray(nmpc.solve_times) * 1e6
    row: dict[str, Any] = {**job.tags, "controller": "nmpc"}
    row.update(outcome=r.outcome, failure=r.failure, ticks=len(r), wall_s=wall)
    for j, joint in enumerate(("hip", "knee")):
        for k in ("rms_error", "max_error", "settling_band", "settling_time", "peak_torque", "work"):
            row[f"{k}_{joint}"] = float(m[k][j])
    for k in ("control_energy", "error_energy", "disturbance_energy", "hinf_ratio"):
        row[k] = float(m[k])
    for k in ("control_not_ok", "estimator_fallbacks", "estimator_failures"):
        row[k] = int(m[k])
    row.update(
        tick_median_us=float(np.median(solve)),
        tick_p99_us=float(np.quantile(solve, 0.99, method="inverted_cdf")),
        tick_max_us=float(solve.max()),
        tick_mean_us=float(solve.mean()),
        solver_failures=int(nmpc.failures),
        solves=int(solve.size),
    )
    return row


def _rows_to_result(rows: list[dict[str, Any]]) -> BatchResult:
    from exohinf.batch import _column

    names: list[str] = []
    for r in rows:
        names.extend(k for k in r if k not in names)
    return BatchResult({n: _column([r.get(n) for r in rows]) for n in names})


def run_nmpc_all(specs_: list[dict[str, Any]], workers: int, progress: bool) -> BatchResult:
    """The NMPC runs, in ``workers`` processes (spawned: each builds its CasADi problems)."""
    from tqdm import tqdm

    rows: list[dict[str, Any]] = []
    bar = tqdm(total=len(specs_), desc="NMPC (CasADi)", unit="run", disable=not progress)
    try:
        if workers <= 1:
            for s in specs_:
                rows.append(run_nmpc(s))
                bar.update(1)
        else:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
                for row in pool.map(run_nmpc, specs_, chunksize=1):
                    rows.append(row)
                    bar.update(1)
    finally:
        bar.close()
    return _rows_to_result(rows)


def timing_pass(settings: Settings, tunings: dict[str, Any]) -> dict[str, dict[str, float]]:
    """The controllers' compute time per tick, measured on one thread (no other run in
    parallel) over the nominal runs of every scenario: median over runs of the per-run median,
    of the p99, and the largest tick [µs]."""
    nominal = ExoParams.default()
    jobs = [
        build_job(run_spec(name, controller_params(tunings, name), key, "nominal", nominal))
        for key in settings.scenarios or ()
        for name in RUST_CONTROLLERS
    ]
    res = simulate_batch(jobs, progress=False, threads=1)
    out = {}
    for name in RUST_CONTROLLERS:
        sel = res["controller"] == name
        out[name] = {
            "median_us": float(np.median(res["tick_median_us"][sel])),
            "p99_us": float(np.median(res["tick_p99_us"][sel])),
            "max_us": float(np.max(res["tick_max_us"][sel])),
            "runs": int(np.count_nonzero(sel)),
        }
    return out


def run_all(settings: Settings, tunings: dict[str, Any], log: Callable[[str], None] = print) -> dict[str, Any]:
    """Every run of the report: the batch (Rust controllers), the NMPC comparison and the
    timing pass. Returns ``runs`` (BatchResult), ``nmpc_runs`` (BatchResult or None),
    ``timing`` and ``nmpc_timing`` dicts."""
    settings = settings.resolved()
    total = sum(
        len(plants_of(_BY_NAME[c], settings)) * len(settings.scenarios or ()) * len(RUST_CONTROLLERS)
        for c in settings.conditions
    )
    log(f"{total} runs of the Rust controllers ({len(settings.scenarios or ())} scenarios, {len(settings.conditions)} conditions)")
    start = time.perf_counter()
    runs = simulate_batch(
        (build_job(s) for s in specs(settings, tunings, RUST_CONTROLLERS)),
        progress=settings.progress,
        threads=settings.threads,
        total=total,
    )
    log(f"  {time.perf_counter() - start:.1f} s")
    out: dict[str, Any] = {"runs": runs, "nmpc_runs": None, "timing": timing_pass(settings, tunings), "nmpc_timing": None}
    from exohinf import nmpc as nmpc_module

    if settings.nmpc and nmpc_module.available():
        all_specs = nmpc_specs(settings, tunings, RUST_CONTROLLERS + ["nmpc"])
        mine = [s for s in all_specs if s["controller"] == "nmpc"]
        others = [s for s in all_specs if s["controller"] != "nmpc"]
        log(f"{len(mine)} NMPC runs ({settings.nmpc_workers} processes)")
        start = time.perf_counter()
        nm = run_nmpc_all(mine, settings.nmpc_workers or 1, settings.progress)
        log(f"  {time.perf_counter() - start:.1f} s")
        same = simulate_batch((build_job(s) for s in others), progress=False, threads=settings.threads, total=len(others))
        out["nmpc_runs"] = BatchResult.concat([same, nm])
        if not settings.quick:
            out["nmpc_timing"] = nmpc_rate_study()
    elif settings.nmpc:
        log("casadi is not installed: the NMPC is left out (pip install exohinf[compare])")
    return out


def nmpc_rate_study() -> dict[str, Any]:
    """The NMPC on the nominal free gait re-solved at 100 Hz and at 1 kHz (same 15 × 10 ms
    horizon; at 1 kHz the warm start is the previous plan, unshifted), with IPOPT and with
    sqpmethod: accuracy and solve time of each."""
    from exohinf.nmpc import NmpcController
    from exohinf.sim import simulate

    sc = scenario("gait_free")
    out = {}
    for solver, every in (("sqp", 10), ("ipopt", 10), ("sqp", 1)):
        n = NmpcController(nominal_model(), sc.reference, Q=np.diag(DESIGN.q), r=DESIGN.r, solver=solver, every=every)
        start = time.perf_counter()
        r = simulate(nominal_model(), n.controller(), sc.reference, sc.duration)
        m = r.metrics()
        out[f"{solver}@{1000 // every}Hz"] = {
            **n.timing(),
            "rate_hz": 1000.0 / every,
            "rms_deg": float(np.mean(m["rms_error"]) / DEG),
            "wall_s": time.perf_counter() - start,
        }
    return out


# --- statistics --------------------------------------------------------------------------------


def derived(res: BatchResult) -> dict[str, np.ndarray]:
    """Per-run figures of the report: ``rms`` (mean of the hip and knee RMS angle errors),
    ``rms_hip``, ``rms_knee``, ``max`` (largest angle error) [deg], ``energy`` (∫uᵀu dt over the
    scenario's reference energy), ``diverged`` and ``failed`` (diverged, or max > 15°)."""
    rms_hip = res["rms_error_hip"] / DEG
    rms_knee = res["rms_error_knee"] / DEG
    mx = np.maximum(res["max_error_hip"], res["max_error_knee"]) / DEG
    e_ref = np.array([reference_energy(k) for k in res["scenario"]])
    diverged = (res["outcome"] != "completed") | ~np.isfinite(rms_hip) | ~np.isfinite(rms_knee)
    return {
        "rms": 0.5 * (rms_hip + rms_knee),
        "rms_hip": rms_hip,
        "rms_knee": rms_knee,
        "max": mx,
        "energy": res["control_energy"] / e_ref,
        "peak_hip": res["peak_torque_hip"],
        "peak_knee": res["peak_torque_knee"],
        "diverged": diverged,
        "failed": diverged | ~(mx <= FAIL_ERROR_DEG),
    }


def bootstrap_ci(values: np.ndarray, rng: np.random.Generator, n: int = 2000) -> tuple[float, float]:
    """95 % percentile-bootstrap interval of the mean (NaN for fewer than 2 values)."""
    values = np.asarray(values, float)
    if values.size < 2:
        return math.nan, math.nan
    idx = rng.integers(0, values.size, size=(n, values.size))
    means = values[idx].mean(axis=1)
    lo, hi = np.quantile(means, [0.025, 0.975])
    return float(lo), float(hi)


def wilson(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """95 % Wilson score interval of a proportion k/n."""
    if n == 0:
        return math.nan, math.nan
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, centre - half), min(1.0, centre + half)


def per_plant(res: BatchResult, d: dict[str, np.ndarray], key: str, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(plant indices, mean over scenarios of ``d[key]``) over the non-diverged runs in
    ``mask``, one value per plant."""
    plants = res["plant_index"][mask]
    values = d[key][mask]
    keep = ~d["diverged"][mask]
    ids = np.unique(plants)
    means = np.array([values[(plants == i) & keep].mean() if np.any((plants == i) & keep) else np.nan for i in ids])
    return ids, means


SUMMARY_FIELDS = (
    "condition",
    "controller",
    "runs",
    "failures",
    "failure_rate_lo",
    "failure_rate_hi",
    "rms_deg",
    "rms_lo",
    "rms_hi",
    "rms_hip_deg",
    "rms_knee_deg",
    "max_deg",
    "energy_ratio",
    "energy_lo",
    "energy_hi",
    "peak_hip",
    "peak_knee",
    "peak_mean",
    "peak_lo",
    "peak_hi",
)


def summarize(res: BatchResult, seed: int = 0, by_scenario: bool = False) -> list[dict[str, Any]]:
    """One row per (condition, controller[, scenario]) — the numbers of the report's tables.

    ``rms_deg``, ``rms_hip_deg``, ``rms_knee_deg``, ``energy_ratio``: per plant the mean over
    scenarios (non-diverged runs), then the mean over plants; ``rms_lo``/``rms_hi``,
    ``energy_lo``/``energy_hi``: 95 % bootstrap interval over plants (Monte Carlo conditions);
    ``max_deg``, ``peak_hip``, ``peak_knee``: the largest over the runs; ``peak_mean`` (with
    its interval): the mean over plants of the plant's largest peak torque, max of hip/knee
    relative to their limits × 100 [% of limit]; ``failures`` with a 95 % Wilson interval of
    the rate. The bootstrap is seeded by ``seed`` (the same numbers every time)."""
    d = derived(res)
    rows = []
    keys = ["condition", "controller"] + (["scenario"] if by_scenario else [])
    combos = sorted({tuple(res[k][i] for k in keys) for i in range(len(res))}, key=lambda c: tuple(map(str, c)))
    rng_seed = seed
    for combo in combos:
        mask = np.ones(len(res), bool)
        for k, v in zip(keys, combo):
            mask &= res[k] == v
        rng = np.random.default_rng(rng_seed)
        _, rms = per_plant(res, d, "rms", mask)
        _, rms_hip = per_plant(res, d, "rms_hip", mask)
        _, rms_knee = per_plant(res, d, "rms_knee", mask)
        _, energy = per_plant(res, d, "energy", mask)
        plants = res["plant_index"][mask]
        peak_rel = np.maximum(d["peak_hip"][mask] / LIMITS[0], d["peak_knee"][mask] / LIMITS[1]) * 100
        peak_plant = np.array([np.nanmax(peak_rel[plants == i]) for i in np.unique(plants)])
        ok = ~d["diverged"][mask]
        runs, failures = int(mask.sum()), int(d["failed"][mask].sum())
        monte_carlo = np.unique(plants).size > 1
        rms_ci = bootstrap_ci(rms[np.isfinite(rms)], rng) if monte_carlo else (math.nan, math.nan)
        energy_ci = bootstrap_ci(energy[np.isfinite(energy)], rng) if monte_carlo else (math.nan, math.nan)
        peak_ci = bootstrap_ci(peak_plant[np.isfinite(peak_plant)], rng) if monte_carlo else (math.nan, math.nan)
        fr = wilson(failures, runs)
        row = dict(zip(keys, combo))
        row.update(
            runs=runs,
            failures=failures,
            failure_rate_lo=fr[0],
            failure_rate_hi=fr[1],
            rms_deg=float(np.nanmean(rms)) if np.any(np.isfinite(rms)) else math.nan,
            rms_lo=rms_ci[0],
            rms_hi=rms_ci[1],
            rms_hip_deg=float(np.nanmean(rms_hip)) if np.any(np.isfinite(rms_hip)) else math.nan,
            rms_knee_deg=float(np.nanmean(rms_knee)) if np.any(np.isfinite(rms_knee)) else math.nan,
            max_deg=float(np.max(d["max"][mask][ok])) if np.any(ok) else math.nan,
            energy_ratio=float(np.nanmean(energy)) if np.any(np.isfinite(energy)) else math.nan,
            energy_lo=energy_ci[0],
            energy_hi=energy_ci[1],
            peak_hip=float(np.max(d["peak_hip"][mask][ok])) if np.any(ok) else math.nan,
            peak_knee=float(np.max(d["peak_knee"][mask][ok])) if np.any(ok) else math.nan,
            peak_mean=float(np.nanmean(peak_plant)),
            peak_lo=peak_ci[0],
            peak_hi=peak_ci[1],
        )
        rows.append(row)
    return rows


def paired_difference(res: BatchResult, condition: str, a: str, b: str, seed: int = 0) -> dict[str, float]:
    """Paired comparison of controllers ``a`` and ``b`` over the plants of a condition: the
    mean of the per-plant differences of the scenario-mean RMS error (a − b) [deg] with its
    95 % bootstrap interval, the relative difference of the means, and the fraction of plants
    where a is lower."""
    d = derived(res)
    cond = res["condition"] == condition
    ia, va = per_plant(res, d, "rms", cond & (res["controller"] == a))
    ib, vb = per_plant(res, d, "rms", cond & (res["controller"] == b))
    common = np.intersect1d(ia, ib)
    da = va[np.searchsorted(ia, common)]
    db = vb[np.searchsorted(ib, common)]
    keep = np.isfinite(da) & np.isfinite(db)
    diff = da[keep] - db[keep]
    lo, hi = bootstrap_ci(diff, np.random.default_rng(seed))
    return {
        "mean_diff": float(diff.mean()) if diff.size else math.nan,
        "lo": lo,
        "hi": hi,
        "relative": float(da[keep].mean() / db[keep].mean() - 1) if diff.size else math.nan,
        "a_lower": float(np.mean(diff < 0)) if diff.size else math.nan,
        "plants": int(diff.size),
    }


# --- the report --------------------------------------------------------------------------------


def _fmt(v: float, digits: int = 3) -> str:
    """``digits`` significant figures (integers from 10^digits on), "—" for NaN or None."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    if v == 0:
        return "0"
    if abs(v) >= 10**digits - 0.5:
        return f"{v:.0f}"
    return f"{v:.{digits}g}"


def _cell(row: dict[str, Any] | None, key: str, lo: str | None = None, hi: str | None = None) -> str:
    if row is None:
        return "—"
    text = _fmt(row[key])
    if lo and hi and math.isfinite(row[lo]):
        text += f" [{_fmt(row[lo])}, {_fmt(row[hi])}]"
    return text


def _table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def _write_csv(rows: list[dict[str, Any]], path: Path) -> None:
    if rows:
        _rows_to_result(rows).to_csv(path)
    else:
        path.write_text("", encoding="utf-8")


def _versions() -> dict[str, str]:
    import importlib.metadata as md

    out = {"python": sys.version.split()[0], "platform": platform.platform(), "cpus": str(os.cpu_count())}
    for pkg in ("exohinf", "numpy", "casadi", "matplotlib", "pandas"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = "not installed"
    for root in (Path(__file__).resolve().parents[2], Path.cwd()):
        try:
            commit = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5, check=False)
            dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain"], capture_output=True, text=True, timeout=5, check=False)
        except (OSError, subprocess.SubprocessError):
            continue
        if commit.returncode == 0:
            out["git commit"] = commit.stdout.strip() + (" (with uncommitted changes)" if dirty.stdout.strip() else "")
            break
    return out


def _plots(out: Path, summary: list[dict[str, Any]], res: BatchResult, order: list[str], mc_conditions: list[str]) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colors = {name: plt.get_cmap("tab10")(i) for i, name in enumerate(CONTROLLERS)}
    files = []
    # Pareto: tracking error vs energy, one panel per condition.
    panels = [c for c in ("nominal", "noise", "mismatch_20", "torque_limits", "sinusoid", "combined") if any(r["condition"] == c for r in summary)]
    fig, axes = plt.subplots(2, 3, figsize=(13, 7.5), constrained_layout=True)
    for ax, cname in zip(axes.flat, panels):
        pts = [(r["energy_ratio"], r["rms_deg"], r["controller"]) for r in summary if r["condition"] == cname and math.isfinite(r["rms_deg"])]
        for e, rms, name in pts:
            ax.scatter(e, rms, color=colors[name], s=45, zorder=3, label=CONTROLLERS[name].label)
        front = sorted((p for p in pts if not any(q[0] <= p[0] and q[1] <= p[1] and q != p for q in pts)), key=lambda p: p[0])
        if len(front) > 1:
            ax.plot([p[0] for p in front], [p[1] for p in front], "k--", lw=0.8, zorder=2)
        energies = [p[0] for p in pts]
        if energies and max(energies) > 3 * min(energies):
            ax.set_xscale("log")
        else:  # a narrow range: linear, without an offset
            ax.ticklabel_format(axis="x", style="plain", useOffset=False)
        ax.set_yscale("log")
        ax.set_title(cname, fontsize=10)
        ax.set_xlabel("energy ∫uᵀu dt / reference energy")
        ax.set_ylabel("RMS angle error [deg]")
        ax.grid(True, which="both", alpha=0.3)
    for ax in list(axes.flat)[len(panels) :]:
        ax.axis("off")
    handles = {name: plt.Line2D([], [], marker="o", ls="", color=colors[name]) for name in order}
    fig.legend(handles.values(), [CONTROLLERS[n].label for n in handles], loc="outside lower center", ncol=len(handles), fontsize=8)
    fig.suptitle("Tracking error vs energy (means over scenarios; dashed: the Pareto front)", fontsize=10)
    fig.savefig(out / "pareto.png", dpi=110)
    plt.close(fig)
    files.append("pareto.png")
    # Monte Carlo box plots: per plant, the mean RMS error over the scenarios.
    if mc_conditions:
        d = derived(res)
        fig, axes = plt.subplots(1, len(mc_conditions), figsize=(4.2 * len(mc_conditions), 4.8), constrained_layout=True, squeeze=False)
        for ax, cname in zip(axes[0], mc_conditions):
            data, labels = [], []
            for name in order:
                mask = (res["condition"] == cname) & (res["controller"] == name)
                if not np.any(mask):
                    continue
                _, v = per_plant(res, d, "rms", mask)
                data.append(v[np.isfinite(v)])
                labels.append(CONTROLLERS[name].label)
            bp = ax.boxplot(data, patch_artist=True, widths=0.6)
            for patch, name in zip(bp["boxes"], [n for n in order if np.any((res["condition"] == cname) & (res["controller"] == n))]):
                patch.set_facecolor(colors[name])
                patch.set_alpha(0.6)
            ax.set_xticks(range(1, len(labels) + 1), labels, rotation=60, ha="right", fontsize=8)
            ax.set_yscale("log")
            ax.set_title(f"{cname} ({len(data[0]) if data else 0} plants)", fontsize=10)
            ax.set_ylabel("RMS angle error, mean over scenarios [deg]")
            ax.grid(True, axis="y", which="both", alpha=0.3)
        fig.savefig(out / "montecarlo_boxplots.png", dpi=110)
        plt.close(fig)
        files.append("montecarlo_boxplots.png")
    return files


def _conclusions(summary: list[dict[str, Any]], res: BatchResult, timing: dict[str, dict[str, float]], order: list[str], settings: Settings, nmpc_rows: list[dict[str, Any]] | None, nmpc_timing: dict[str, Any] | None, tunings: dict[str, Any] | None = None) -> list[str]:
    """The conclusions, each sentence computed from the numbers."""
    lines: list[str] = []
    by = {(r["condition"], r["controller"]): r for r in summary}
    conds = [c for c in settings.conditions if (c, OURS) in by]
    others = [n for n in order if n != OURS and n != "nmpc"]
    label = lambda n: CONTROLLERS[n].label
    wins, losses = [], []
    for c in conds:
        ours = by[(c, OURS)]
        ranked = sorted((by[(c, n)] for n in order if (c, n) in by and math.isfinite(by[(c, n)]["rms_deg"]) and n != "nmpc"), key=lambda r: r["rms_deg"])
        best = ranked[0]
        rank = [r["controller"] for r in ranked].index(OURS) + 1
        if best["controller"] == OURS:
            second = ranked[1]
            ratio = second["rms_deg"] / ours["rms_deg"]
            tie = " (a tie: within 5 %)" if ratio < 1.05 else ""
            wins.append(f"**{c}**: ours has the lowest RMS error ({_fmt(ours['rms_deg'])}°), the next is {label(second['controller'])} ({_fmt(second['rms_deg'])}°, {_fmt(ratio)}× ours){tie}")
        else:
            ratio = ours["rms_deg"] / best["rms_deg"]
            tie = " — a tie (within 5 %)" if ratio < 1.05 else ""
            losses.append(f"**{c}**: ours ranks {rank} of {len(ranked)} ({_fmt(ours['rms_deg'])}°); best is {label(best['controller'])} ({_fmt(best['rms_deg'])}°; ours is {_fmt(ratio)}× it){tie}")
    lines.append("**Tracking (RMS angle error, mean over scenarios; Rust controllers, all runs).**")
    lines += [f"- {w}." for w in wins] + [f"- {w}." for w in losses]
    # Monte Carlo: paired comparisons with every other controller.
    mc = [c for c in conds if _BY_NAME[c].monte_carlo]
    if mc:
        lines.append("")
        lines.append("**Monte Carlo, paired over the same plants (ours − other, mean of per-plant differences, 95 % bootstrap interval).**")
        for c in mc:
            parts = []
            for n in others:
                if (c, n) not in by:
                    continue
                p = paired_difference(res, c, OURS, n, settings.seed)
                if not math.isfinite(p["mean_diff"]):
                    continue
                verdict = "lower" if p["hi"] < 0 else "higher" if p["lo"] > 0 else "not significantly different"
                parts.append(f"{label(n)}: {_fmt(p['mean_diff'])}° [{_fmt(p['lo'])}, {_fmt(p['hi'])}] ({verdict}; ours lower on {100 * p['a_lower']:.0f} % of {p['plants']} plants)")
            lines.append(f"- **{c}**: " + "; ".join(parts) + ".")
    # Energy, peak torque, failures, compute time: where ours loses.
    lines.append("")
    lines.append("**Where ours loses or ties.**")
    loss_lines = []
    for c in conds:
        ours = by[(c, OURS)]
        cheaper = [n for n in others if (c, n) in by and by[(c, n)]["energy_ratio"] < ours["energy_ratio"] * 0.99 and by[(c, n)]["rms_deg"] <= ours["rms_deg"] * 1.5]
        if cheaper:
            loss_lines.append(f"{c}: less energy than ours with an error at most 1.5× ours: " + ", ".join(f"{label(n)} ({_fmt(by[(c, n)]['energy_ratio'])} vs {_fmt(ours['energy_ratio'])})" for n in cheaper))
        fewer = [n for n in others if (c, n) in by and by[(c, n)]["failures"] < ours["failures"]]
        if fewer:
            loss_lines.append(f"{c}: fewer failures than ours ({ours['failures']}/{ours['runs']}): " + ", ".join(f"{label(n)} ({by[(c, n)]['failures']})" for n in fewer))
    lines += [f"- {s}." for s in loss_lines] or ["- On energy and failures, no condition has another controller both cheaper and within 1.5× our error, or with fewer failures."]
    if OURS in timing:
        t_ours = timing[OURS]["median_us"]
        faster = sorted(((timing[n]["median_us"], n) for n in others if n in timing))
        lines.append(
            f"- Compute: ours needs {_fmt(t_ours)} µs per tick (median; p99 {_fmt(timing[OURS]['p99_us'])} µs), that is "
            + ", ".join(f"{_fmt(t_ours / t)}× the time of {label(n)} ({_fmt(t)} µs)" for t, n in faster)
            + ": every baseline but the paper's law (same Riccati solve) is cheaper; all fit a 1 ms period."
        )
    # Notes computed from the tunings and the model.
    smc = (tunings or {}).get("controllers", {}).get("sliding_mode")
    if smc and any((c, "sliding_mode") in by and _BY_NAME[c].disturbance for c in conds):
        m0 = nominal_model().mass_matrix([0.0, 0.0])
        accel = np.abs(np.linalg.solve(m0, [10.0, 10.0]))
        k = min(smc["params"]["gain"])
        if k < accel.max():
            lines.append(
                f"- Sliding mode: its switching gain K = {_fmt(k)} rad/s² (tuned on the undisturbed gait) "
                f"is below the {_fmt(accel[1])} rad/s² that a 10 N·m interaction torque on both joints causes at the knee at rest "
                f"(M(0)⁻¹·[10, 10] N·m = [{_fmt(accel[0])}, {_fmt(accel[1])}]): outside its boundary layer it cannot reject the disturbance conditions' torques, which is where its failures are."
            )
    # Isolating the two ingredients.
    lines.append("")
    lines.append("**What each ingredient buys: the mean RMS error without it over ours (> 1: the ingredient helps; < 1: it hurts).**")
    for c in conds:
        o = by[(c, OURS)]
        parts = []
        if (c, "lqr_once_ff") in by:
            parts.append(f"re-linearization (LQR once + ff / ours) {_fmt(by[(c, 'lqr_once_ff')]['rms_deg'] / o['rms_deg'])}×")
        if (c, "hinf_paper") in by:
            parts.append(f"feedforward (paper's law / ours) {_fmt(by[(c, 'hinf_paper')]['rms_deg'] / o['rms_deg'])}×")
        lines.append(f"- {c}: " + "; ".join(parts) + ".")
    # NMPC.
    if nmpc_rows:
        lines.append("")
        lines.append("**NMPC (on its own subset of runs, the same jobs for every controller).**")
        nby = {(r["condition"], r["controller"]): r for r in nmpc_rows}
        for c in sorted({r["condition"] for r in nmpc_rows}, key=lambda x: settings.conditions.index(x)):
            if (c, "nmpc") in nby and (c, OURS) in nby:
                theirs, o = nby[(c, "nmpc")], nby[(c, OURS)]
                word = "lower" if theirs["rms_deg"] < o["rms_deg"] else "higher"
                lines.append(f"- {c}: NMPC RMS {_fmt(theirs['rms_deg'])}° vs ours {_fmt(o['rms_deg'])}° ({word}, ratio {_fmt(theirs['rms_deg'] / o['rms_deg'])}); failures {theirs['failures']}/{theirs['runs']} vs {o['failures']}/{o['runs']}.")
        if nmpc_timing:
            for k, v in nmpc_timing.items():
                if "median_ms" in v:
                    budget = 1000.0 / v["rate_hz"]
                    lines.append(
                        f"- NMPC {k}: solve median {_fmt(v['median_ms'])} ms, max {_fmt(v['max_ms'])} ms against a {_fmt(budget)} ms period "
                        f"({'fits' if v['max_ms'] < budget else 'misses it'} at the max), RMS {_fmt(v['rms_deg'])}° on the nominal free gait."
                    )
    return lines


def write_report(out: Path, settings: Settings, tunings: dict[str, Any], data: dict[str, Any], elapsed: float, argv: Sequence[str]) -> Path:
    """Writes ``report.md``, ``runs.csv``, ``summary.csv``, ``summary_by_scenario.csv``,
    ``nmpc_runs.csv`` / ``nmpc_summary.csv``, ``config.json``, ``tunings.json`` and the plots."""
    settings = settings.resolved()
    out.mkdir(parents=True, exist_ok=True)
    res: BatchResult = data["runs"]
    res.to_csv(out / "runs.csv")
    summary = summarize(res, settings.seed)
    by_scenario = summarize(res, settings.seed, by_scenario=True)
    _write_csv(summary, out / "summary.csv")
    _write_csv(by_scenario, out / "summary_by_scenario.csv")
    nmpc_summary = None
    if data.get("nmpc_runs") is not None:
        data["nmpc_runs"].to_csv(out / "nmpc_runs.csv")
        nmpc_summary = summarize(data["nmpc_runs"], settings.seed)
        _write_csv(nmpc_summary, out / "nmpc_summary.csv")
    (out / "tunings.json").write_text(json.dumps(tunings, indent=2), encoding="utf-8")
    order = [n for n in CONTROLLERS if np.any(res["controller"] == n)]
    mc_conditions = [c for c in settings.conditions if _BY_NAME[c].monte_carlo]
    plots = _plots(out, summary, res, order, mc_conditions)
    by = {(r["condition"], r["controller"]): r for r in summary}
    timing = data["timing"]
    conds = list(settings.conditions)
    L = []
    L.append("# exohinf compare: ours against the controllers users would pick instead")
    L.append("")
    L.append(
        f"{'**Quick run (CI check): two scenarios, ' + str(settings.plants) + ' plants per Monte Carlo condition — not the full report.** ' if settings.quick else ''}"
        f"{len(res)} closed-loop runs of {len(order)} Rust controllers on {len(settings.scenarios or ())} scenarios × {len(conds)} conditions "
        f"({settings.plants} perturbed plants per Monte Carlo condition), plus the NMPC on its subset; {elapsed:.0f} s in all. "
        "Every number below is computed from `runs.csv` / `nmpc_runs.csv` by `exohinf.compare.summarize`."
    )
    L.append("")
    L.append(f"Command: `{' '.join(argv)}`")
    L.append("")
    L.append("## Headline: RMS angle error [deg]")
    L.append("")
    L.append(
        "Mean of the hip and knee RMS errors, averaged over the scenarios (Monte Carlo: per plant, then the mean over plants, "
        "with its 95 % bootstrap interval). Lower is better; the best of each column is in bold."
    )
    L.append("")
    best = {c: min((by[(c, n)]["rms_deg"] for n in order if (c, n) in by and math.isfinite(by[(c, n)]["rms_deg"])), default=math.nan) for c in conds}
    rows = []
    for n in order:
        cells = [CONTROLLERS[n].label]
        for c in conds:
            r = by.get((c, n))
            text = _cell(r, "rms_deg", "rms_lo", "rms_hi")
            cells.append(f"**{text}**" if r is not None and r["rms_deg"] == best[c] else text)
        rows.append(cells)
    L.append(_table(["controller", *conds], rows))
    L.append("")
    L.append(f"## Failures (plant diverged or an angle error above {FAIL_ERROR_DEG:g}°) and compute time")
    L.append("")
    rows = []
    for n in order:
        fails = [by[(c, n)]["failures"] for c in conds if (c, n) in by]
        runs_n = [by[(c, n)]["runs"] for c in conds if (c, n) in by]
        t = timing.get(n, {})
        per = ", ".join(f"{c} {by[(c, n)]['failures']}" for c in conds if (c, n) in by and by[(c, n)]["failures"])
        rows.append([CONTROLLERS[n].label, f"{sum(fails)} / {sum(runs_n)}", per or "none", _fmt(t.get("median_us", math.nan)), _fmt(t.get("p99_us", math.nan)), _fmt(t.get("max_us", math.nan))])
    L.append(_table(["controller", "failed runs", "by condition", "tick median [µs]", "tick p99 [µs]", "tick max [µs]"], rows))
    L.append("")
    L.append(
        "Compute time: the controller's `update` alone, timed in Rust around each call (`Instant::now`, ≈ 20–40 ns of the figure is the timer), "
        f"on one thread over the nominal runs of every scenario ({timing.get(OURS, {}).get('runs', 0)} runs per controller, ~{sum(scenario(k).duration for k in settings.scenarios or ()) * 1000:.0f} ticks each controller): "
        "median over runs of the per-run median and p99, and the largest single tick. The machine is shared, so the max includes preemption by other processes."
    )
    L.append("")
    L.append("## Per condition")
    L.append("")
    L.append(
        "RMS hip/knee [deg] (per plant mean over scenarios, then mean over plants); max error: the largest over all runs [deg]; "
        "energy: ∫uᵀu dt over the reference's inverse-dynamics energy ∫τ_dᵀτ_d dt (1 = what a perfect tracker of the nominal model needs), mean; "
        "peak torque: the largest over all runs [N·m]; failures with a 95 % Wilson interval of the rate (Monte Carlo)."
    )
    for c in conds:
        cond = _BY_NAME[c]
        L.append("")
        L.append(f"### {c}: {cond.description}")
        L.append("")
        rows = []
        for n in order:
            r = by.get((c, n))
            if r is None:
                continue
            fr = f"{r['failures']} / {r['runs']}"
            if cond.monte_carlo:
                fr += f" [{100 * r['failure_rate_lo']:.1f} %, {100 * r['failure_rate_hi']:.1f} %]"
            rows.append([CONTROLLERS[n].label, _cell(r, "rms_deg", "rms_lo", "rms_hi"), _fmt(r["rms_hip_deg"]), _fmt(r["rms_knee_deg"]), _fmt(r["max_deg"]), _cell(r, "energy_ratio", "energy_lo", "energy_hi"), _fmt(r["peak_hip"]), _fmt(r["peak_knee"]), fr])
        L.append(_table(["controller", "RMS [deg]", "RMS hip", "RMS knee", "max err [deg]", "energy ratio", "peak τ hip", "peak τ knee", "failures"], rows))
    L.append("")
    L.append("## By scenario")
    L.append("")
    L.append("RMS angle error [deg] per scenario (Monte Carlo: mean over plants); every cell is in `summary_by_scenario.csv`.")
    sby = {(r["condition"], r["controller"], r["scenario"]): r for r in by_scenario}
    keys = list(settings.scenarios or ())
    for c in [c for c in ("nominal", "torque_limits", "mismatch_20", "combined") if c in conds]:
        L.append("")
        L.append(f"**{c}**")
        L.append("")
        rows = []
        for n in order:
            vals = [sby.get((c, n, k)) for k in keys]
            best_k = [min((sby[(c, m, k)]["rms_deg"] for m in order if (c, m, k) in sby), default=math.nan) for k in keys]
            cells = []
            for v, b in zip(vals, best_k):
                text = _fmt(v["rms_deg"]) if v else "—"
                cells.append(f"**{text}**" if v and v["rms_deg"] == b else text)
            rows.append([CONTROLLERS[n].label, *cells])
        L.append(_table(["controller", *keys], rows))
    L.append("")
    L.append("## Pareto: tracking error vs energy")
    L.append("")
    L.append("![Pareto](pareto.png)")
    if "montecarlo_boxplots.png" in plots:
        L.append("")
        L.append("## Monte Carlo distributions")
        L.append("")
        L.append("Per plant, the RMS error averaged over the scenarios; one box per controller (quartiles, whiskers at 1.5 IQR).")
        L.append("")
        L.append("![Monte Carlo](montecarlo_boxplots.png)")
    nmpc_rows = None
    if nmpc_summary:
        nmpc_rows = nmpc_summary
        L.append("")
        L.append("## NMPC (CasADi) on its subset")
        L.append("")
        nm_res = data["nmpc_runs"]
        subset = sorted(set(nm_res["scenario"].tolist()))
        L.append(
            "The NMPC runs in a Python loop (one callback per 1 ms sample from the Rust simulator, `exohinf.PythonController`; a solve every 10 ms, "
            "the torque held in between), so it gets a subset of the runs: "
            + ("one stride of the free gait, nominal." if settings.quick else f"the single-plant conditions on every scenario and the first {settings.nmpc_plants} plants of each Monte Carlo condition on {', '.join(settings.nmpc_mc_scenarios)}.")
            + f" Every controller is evaluated on exactly these jobs (scenarios: {', '.join(subset)})."
        )
        L.append("")
        nby = {(r["condition"], r["controller"]): r for r in nmpc_summary}
        ncond = [c for c in conds if any(r["condition"] == c for r in nmpc_summary)]
        norder = [n for n in CONTROLLERS if any(r["controller"] == n for r in nmpc_summary)]
        rows = [[CONTROLLERS[n].label] + [_cell(nby.get((c, n)), "rms_deg", "rms_lo", "rms_hi") for c in ncond] for n in norder]
        L.append(_table(["RMS [deg]", *ncond], rows))
        L.append("")
        sel = nm_res["controller"] == "nmpc"
        solve = nm_res["tick_median_us"][sel] / 1e3
        smax = nm_res["tick_max_us"][sel] / 1e3
        solver_fails = int(np.nansum(nm_res["solver_failures"][sel])) if "solver_failures" in nm_res else 0
        solves = int(np.nansum(nm_res["solves"][sel])) if "solves" in nm_res else 0
        L.append(
            f"NMPC solve time (perf_counter around the solver call, sqpmethod + qrqp): median over runs of the per-run median {_fmt(float(np.median(solve)))} ms, "
            f"largest {_fmt(float(np.max(smax)))} ms, against its 10 ms period; {solves} solves, {solver_fails} not converged "
            "(their last iterate applied). For comparison ours takes "
            f"{_fmt(timing.get(OURS, {}).get('median_us', math.nan))} µs per 1 ms tick. The simulation assumes, for every controller alike, no computation delay."
        )
        if data.get("nmpc_timing"):
            L.append("")
            rows = [
                [k, _fmt(v["rate_hz"]), _fmt(v.get("median_ms", math.nan)), _fmt(v.get("p99_ms", math.nan)), _fmt(v.get("max_ms", math.nan)), str(v.get("failures", 0)), _fmt(v["rms_deg"]), _fmt(v["wall_s"])]
                for k, v in data["nmpc_timing"].items()
            ]
            L.append("Rate and solver study, nominal free gait, full state:")
            L.append("")
            L.append(_table(["NMPC", "rate [Hz]", "solve median [ms]", "p99 [ms]", "max [ms]", "not converged", "RMS [deg]", "wall [s]"], rows))
    L.append("")
    L.append("## Conclusions (generated from the numbers above)")
    L.append("")
    L += _conclusions(summary, res, timing, order, settings, nmpc_rows, data.get("nmpc_timing"), tunings)
    L.append("")
    L.append("## Exact configuration")
    L.append("")
    L.append("### Plant and design")
    L.append("")
    p = ExoParams.default().as_dict()
    L.append("Nominal plant (and every controller's model): " + ", ".join(f"{k} = {v:.6g}" for k, v in p.items()) + " (SI).")
    L.append("")
    L.append(
        f"Simulation: dt = {DESIGN.dt} s, RK4 with 4 substeps per sample, zero-order hold; runs start on the reference state (tuning case: {TUNING_OFFSET[0] / DEG:g}° hip, "
        f"{TUNING_OFFSET[2] / DEG:g}° knee off). H∞ filter (noise conditions, every controller): Q = diag{DESIGN.filter_q}, R = σ² I, σ = {DESIGN.noise_std / DEG:g}°, θ = {DESIGN.theta}. "
        f"Design weights (budget reference, NMPC weights): Q = diag{DESIGN.q}, r = {DESIGN.r}, ρ = {DESIGN.rho}."
    )
    L.append("")
    L.append("### Conditions")
    L.append("")
    L.append(_table(["condition", "what", "plants", "noise seed"], [
        [c, _BY_NAME[c].description, str(settings.plants) + f" (seed {condition_seed(settings.seed, c)})" if _BY_NAME[c].monte_carlo else "nominal", "base + 1 + plant" if _BY_NAME[c].noise else "—"]
        for c in conds
    ]))
    L.append("")
    L.append(
        "Monte Carlo plants (`exohinf.compare.perturbed_plants`): m1, m2, I1, I2 each × an independent uniform factor U(1 − p, 1 + p), d1, d2 × U(0.9, 1.1); "
        "lengths and g unchanged; NumPy PCG64 seeded per condition (base seed + 1000 × the condition's index); the same plants for every controller (paired). "
        f"Scenarios: {', '.join(settings.scenarios or ())}."
    )
    L.append("")
    L.append("### Tunings (`tunings.json`)")
    L.append("")
    proto = tunings["protocol"]
    L.append(
        f"Tuning case: {proto['case']}. Objective: {proto['objective']}. Constraints: {proto['constraints']} "
        f"(budget {_fmt(proto['budget_energy'])} N²m²s = {BUDGET_FACTOR} × {_fmt(proto['design_energy'])}). Search: {proto['search']}."
    )
    L.append("")
    rows = []
    for n in RUST_CONTROLLERS:
        t = tunings["controllers"][n]
        gains = "; ".join(f"{k} = " + (", ".join(_fmt(x, 4) for x in v) if isinstance(v, list) else _fmt(v, 4)) for k, v in t["params"].items())
        rows.append([CONTROLLERS[n].label, CONTROLLERS[n].description, gains, _fmt(t["objective_deg"], 4), "yes" if t["feasible"] else f"no ({_fmt(t['violation'])})", ", ".join(_fmt(x) for x in (t["peak_torque"] or [])), _fmt(t["control_energy"]), str(t["evaluations"])])
    L.append(_table(["controller", "law", "tuned parameters", "objective [deg]", "within budget", "peak τ [N·m]", "∫uᵀu", "runs"], rows))
    L.append("")
    L.append(f"NMPC (not tuned: one run of the tuning case costs seconds): {json.dumps(controller_params(tunings, 'nmpc'))}.")
    L.append("")
    L.append("### Versions")
    L.append("")
    L += [f"- {k}: {v}" for k, v in _versions().items()]
    L.append(f"- seed: {settings.seed}; threads: {settings.threads or 'rayon default'}")
    L.append("")
    L.append("Files: `runs.csv` (one row per run), `summary.csv`, `summary_by_scenario.csv`, `nmpc_runs.csv`, `nmpc_summary.csv`, `tunings.json`, `config.json`, " + ", ".join(f"`{f}`" for f in plots) + ".")
    L.append("")
    config = {"settings": asdict(settings), "conditions": [asdict(_BY_NAME[c]) for c in conds], "limits": LIMITS, "fail_error_deg": FAIL_ERROR_DEG, "timing": timing, "nmpc_timing": data.get("nmpc_timing"), "versions": _versions(), "argv": list(argv)}
    (out / "config.json").write_text(json.dumps(config, indent=2, default=str), encoding="utf-8")
    path = out / "report.md"
    path.write_text("\n".join(L), encoding="utf-8")
    return path


def compare(out: str | Path, settings: Settings | None = None, retune: bool = False, log: Callable[[str], None] = print, argv: Sequence[str] | None = None) -> Path:
    """Runs the comparison and writes the report to ``out`` (see :func:`write_report`).
    ``retune``: run :func:`tune` first and save the tunings (in ``out`` and, when writable,
    the packaged cache) instead of reading the cache."""
    settings = (settings or Settings()).resolved()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    if retune:
        log("tuning every controller on the free-speed gait (see the report's tuning section)")
        tunings = tune(settings.threads, log)
        text = json.dumps(tunings, indent=2)
        try:
            tunings_path().write_text(text, encoding="utf-8")
            log(f"tunings saved to {tunings_path()}")
        except OSError as e:
            log(f"could not update the packaged tunings ({e}); they are in {out / 'tunings.json'}")
    else:
        tunings = load_tunings()
    data = run_all(settings, tunings, log)
    return write_report(out, settings, tunings, data, time.perf_counter() - start, argv or ["exohinf", "compare", "--out", str(out)])
