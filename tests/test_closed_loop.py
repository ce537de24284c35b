"""The closed loop in Rust (``exohinf.simulate``) against the NumPy/SciPy oracle
(``exohinf.reference.simulate``), and the H∞ controller and filter step by step.

The two sides share nothing but the equations: the NumPy side has its own model
(``reference.Exoskeleton``), its own Riccati solver (SciPy's ``solve_continuous_are`` with the
indefinite R̃ = diag((r/2) I2, −ρ² I4), no warm start), SciPy's ``expm`` instead of the Rust
[6/6] Padé, its own RK4 loop, references written as analytic NumPy formulas (SciPy's
``CubicSpline`` for the gait curves) and disturbances as closed-form interval means. The Rust
noise streams cannot be mirrored, so the runs are noise-free, except where the Rust run's own
angle noise is recovered from its record (``y − x[:, [0, 2]]``) and fed to the NumPy loop.

Tolerances (every run is 1 s = 1000 samples at 1 kHz, 4 RK4 substeps):

* angles and velocities: absolute, ≤ 1e-8 rad and rad/s (the target); measured ≤ 3e-12 rad and
  ≤ 4e-10 rad/s;
* torques: relative to the run's peak torque per joint (a pointwise relative error is
  meaningless where τ crosses zero), ≤ 1e-8; measured ≤ 5e-10;
* V = ½eᵀPe: relative to the run's peak, ≤ 1e-8.

Where the differences come from (so why 1e-8 is tight, not loose): rounding in the model and
RK4 (≈1e-16 per step) and, dominating, the Riccati solutions. The Rust warm-started Newton
accepts a relative residual up to ``warm_tol`` = 1e-12, which, through the conditioning of the
H∞ Riccati equation here (cond P ≈ 5·10⁴), leaves up to ≈5e-10 relative error in P and K; at
a 5° initial offset that is up to ≈5e-8 N·m of torque in the first samples (≈5e-10 of the peak).
A wrong semantic (linearizing at u = 0 instead of u_prev, a missing substep, an off-by-one in
the held torque) moves the trajectories by ≥ 1e-6: ``test_a_semantic_change_is_detected``
shows one.
"""

from __future__ import annotations

import os

# One BLAS thread: between the oracle's thousands of 4×4 LAPACK calls OpenBLAS's worker threads
# only spin (measured: twice the CPU time for the same wall time, and far slower runs when the
# 2-core machine is loaded). Effective only if NumPy is not loaded yet (this module is collected
# first); a conftest.py would be the place to set it for the whole session.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import math  # noqa: E402
from typing import Any, Callable  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import exohinf  # noqa: E402
from exohinf import reference as ref  # noqa: E402
from exohinf import scenarios  # noqa: E402
from exohinf.experiments import Design  # noqa: E402

DEG = math.pi / 180.0
DT = 1e-3
DESIGN = Design()
Q = np.diag(DESIGN.q)
R_WEIGHT, RHO = DESIGN.r, DESIGN.rho
OFFSET = np.array(DESIGN.x0_offset)
DURATION = 1.0

ANGLE_TOL = 1e-8  # rad, absolute
VELOCITY_TOL = 1e-8  # rad/s, absolute
TORQUE_RTOL = 1e-8  # of the run's peak torque per joint
V_RTOL = 1e-8  # of the run's peak V

PARAMS = ref.ExoParams.default().as_dict()
MISMATCH = {**PARAMS, "m1": PARAMS["m1"] * 0.9, "m2": PARAMS["m2"] * 1.2, "d1": PARAMS["d1"] * 0.95, "I2": PARAMS["I2"] * 1.1}


def legs(params: dict[str, float] = PARAMS) -> tuple[exohinf.Exoskeleton, ref.Exoskeleton]:
    return exohinf.Exoskeleton(exohinf.ExoParams(**params)), ref.Exoskeleton(ref.ExoParams(**params))


def state(reference: Callable, t: float) -> np.ndarray:
    q, dq, _ = reference(t)
    return np.array([q[0], dq[0], q[1], dq[1]])


# --- the references, twice: the Rust Reference and the same formula in NumPy ----------------

SINE: dict[str, Any] = dict(amplitude=np.array([15.0, 20.0]) * DEG, frequency_hz=1.5, phase=np.array([0.0, -math.pi / 2]), offset=np.array([15.0, 30.0]) * DEG)
MULTI_HIP = np.array([[10.0 * DEG, 0.3, 0.0], [6.0 * DEG, 0.9, 1.0], [3.0 * DEG, 2.1, 2.0]])
MULTI_KNEE = np.array([[12.0 * DEG, 0.4, 0.5], [7.0 * DEG, 1.1, 1.5], [3.0 * DEG, 2.7, 0.3]])
MULTI_OFFSET = np.array([20.0, 35.0]) * DEG
MOVE: dict[str, Any] = dict(q0=np.zeros(2), t_start=[0.2], duration=[0.6], q_target=np.array([[30.0, 45.0]]) * DEG)


def sine() -> tuple[exohinf.Reference, Callable]:
    s = SINE
    rust = exohinf.Reference.sinusoid(s["amplitude"], s["frequency_hz"], phase=s["phase"], offset=s["offset"])
    return rust, ref.sinusoid_reference(s["amplitude"], s["frequency_hz"], s["phase"], s["offset"])


def multisine() -> tuple[exohinf.Reference, Callable]:
    rust = exohinf.Reference.multisine(MULTI_OFFSET, hip=MULTI_HIP, knee=MULTI_KNEE)
    return rust, ref.multisine_reference(MULTI_OFFSET, MULTI_HIP, MULTI_KNEE)


def move() -> tuple[exohinf.Reference, Callable]:
    m = MOVE
    rust = exohinf.Reference.min_jerk_steps(m["q0"], m["t_start"], m["duration"], m["q_target"])
    return rust, ref.min_jerk_reference(m["q0"], m["t_start"], m["duration"], m["q_target"])


def gait() -> tuple[exohinf.Reference, Callable]:
    rust = scenarios.gait_free().reference
    phase, q = scenarios.gait_cycle("Free")
    stride = 120.0 / scenarios.CADENCE_STEPS_PER_MIN["Free"]
    return rust, ref.spline_reference(phase * stride, q, periodic=True)


# --- the runs ---------------------------------------------------------------------------------


def controllers(rust_leg, np_leg, mode: str = "feedforward", torque_limit=None):
    rust = exohinf.HinfController(rust_leg, Q, R_WEIGHT, RHO, dt=DT, mode=mode, torque_limit=torque_limit)
    return rust, ref.HinfController(np_leg, Q, R_WEIGHT, RHO, dt=DT, mode=mode, torque_limit=torque_limit)


def filters(rust_leg, np_leg, theta: float = DESIGN.theta, P0=None):
    fq = np.diag(DESIGN.filter_q)
    fr = DESIGN.noise_std**2 * np.eye(2)
    rust = exohinf.HinfKalmanFilter(rust_leg, DT, fq, fr, theta=theta, P0=P0)
    return rust, ref.HinfKalmanFilter(np_leg, DT, fq, fr, theta=theta, P0=P0)


def run_pair(
    reference_pair,
    mode: str = "feedforward",
    plant_params: dict[str, float] = PARAMS,
    estimate: dict | None = None,
    torque_limit=None,
    disturbance=None,
    noise_std: float = 0.0,
    delay: int = 0,
    seed: int = 0,
):
    """One Rust run and its NumPy twin, from the reference state plus the design's offset."""
    rust_ref, np_ref = reference_pair
    rust_leg, np_leg = legs()
    rust_plant, np_plant = legs(plant_params)
    rust_ctrl, np_ctrl = controllers(rust_leg, np_leg, mode, torque_limit)
    x_ref0 = state(np_ref, 0.0)
    x0 = x_ref0 + OFFSET
    kwargs: dict = {}
    np_kwargs: dict = {}
    if estimate is not None:
        rust_f, np_f = filters(rust_leg, np_leg, **estimate)
        kwargs.update(estimator=rust_f, x_hat0=x_ref0)
        np_kwargs.update(estimator=np_f, x_hat0=x_ref0)
    rust_d, np_d = disturbance or (None, None)
    rust = exohinf.simulate(
        rust_plant, rust_ctrl, rust_ref, DURATION, x0=x0, disturbance=rust_d, noise_std=noise_std, delay=delay, seed=seed, **kwargs
    )
    noise = None
    if noise_std > 0.0:
        # y[k] = angles of x[k − delay] + n[k − delay]: recover n from the record.
        noise = np.zeros((len(rust), 2))
        noise[: len(rust) - delay] = rust.y[delay:] - rust.x[: len(rust) - delay][:, [0, 2]]
    numpy = ref.simulate(np_plant, np_ctrl, np_ref, DURATION, x0=x0, disturbance_fn=np_d, noise=noise, delay=delay, **np_kwargs)
    return rust, numpy


def disturbance_pair():
    """A step on [0.3, 0.7) s, a 4 Hz sinusoid from 0.1 s and a 0.4 ms pulse (shorter than dt)."""
    rust = (
        exohinf.Disturbance.step([6.0, -3.0], 0.3, t_end=0.7)
        + exohinf.Disturbance.sinusoid([3.0, 2.0], 4.0, phase=0.3, t0=0.1)
        + exohinf.Disturbance.impulse([0.2, -0.1], 0.5505, width=0.0004)
    )
    numpy = ref.sum_disturbances(
        ref.step_disturbance([6.0, -3.0], 0.3, DT, t_end=0.7),
        ref.sinusoid_disturbance([3.0, 2.0], 4.0, DT, phase=0.3, t0=0.1),
        ref.impulse_disturbance([0.2, -0.1], 0.5505, 0.0004, DT),
    )
    return rust, numpy


CASES: dict[str, Callable[[], tuple]] = {
    "feedforward_sinusoid": lambda: run_pair(sine()),
    "paper_multisine": lambda: run_pair(multisine(), mode="paper"),
    "filter_theta0_sinusoid": lambda: run_pair(sine(), estimate={"theta": 0.0}),
    # P0 = 2 I with θ = 0.6: the existence condition fails at the first update (fallback), then holds.
    "filter_theta_multisine": lambda: run_pair(multisine(), estimate={"theta": 0.6, "P0": 2.0 * np.eye(4)}),
    "disturbance_move": lambda: run_pair(move(), disturbance=disturbance_pair()),
    "saturation_sinusoid": lambda: run_pair(sine(), torque_limit=[60.0, 30.0]),
    "mismatch_multisine": lambda: run_pair(multisine(), plant_params=MISMATCH),
    # The Rust run's own angle noise (σ = 0.05°) through the filter, on the gait spline.
    "noisy_filter_gait": lambda: run_pair(gait(), estimate={"theta": DESIGN.theta}, noise_std=DESIGN.noise_std, seed=3),
    "noisy_delay_full_state_move": lambda: run_pair(move(), noise_std=DESIGN.noise_std, delay=3, seed=5),
}

_cache: dict[str, tuple] = {}


def case(name: str) -> tuple:
    if name not in _cache:
        _cache[name] = CASES[name]()
    return _cache[name]


def differences(rust: exohinf.SimResult, numpy: ref.ReferenceSimResult) -> dict[str, float]:
    assert rust.outcome == numpy.outcome == "completed"
    assert len(rust) == len(numpy) == round(DURATION / DT)
    np.testing.assert_array_equal(rust.t, numpy.t)
    dx = np.abs(rust.x - numpy.x)
    dxh = np.abs(rust.x_hat - numpy.x_hat)
    peak_u = np.maximum(np.max(np.abs(rust.u), axis=0), 1e-300)
    return {
        "angle": float(np.max(dx[:, [0, 2]])),
        "velocity": float(np.max(dx[:, [1, 3]])),
        "estimate_angle": float(np.max(dxh[:, [0, 2]])),
        "estimate_velocity": float(np.max(dxh[:, [1, 3]])),
        "torque_rel": float(np.max(np.abs(rust.u - numpy.u) / peak_u)),
        "torque_abs": float(np.max(np.abs(rust.u - numpy.u))),
        "V_rel": float(np.max(np.abs(rust.V - numpy.V)) / np.max(rust.V)),
        "x_ref": float(np.max(np.abs(rust.x_ref - numpy.x_ref))),
        "d": float(np.max(np.abs(rust.d - numpy.d))),
        "d_tilde": float(np.max(np.abs(rust.d_tilde - numpy.d_tilde))),
        "y": float(np.max(np.abs(rust.y - numpy.y))),
    }


@pytest.mark.parametrize("name", list(CASES))
def test_rust_and_numpy_closed_loops_agree(name: str) -> None:
    rust, numpy = case(name)
    diff = differences(rust, numpy)
    summary = ", ".join(f"{k} {v:.2e}" for k, v in diff.items())
    print(f"\n{name}: {summary}")
    assert diff["angle"] <= ANGLE_TOL, summary
    assert diff["velocity"] <= VELOCITY_TOL, summary
    assert diff["estimate_angle"] <= ANGLE_TOL and diff["estimate_velocity"] <= VELOCITY_TOL, summary
    assert diff["torque_rel"] <= TORQUE_RTOL, summary
    assert diff["V_rel"] <= V_RTOL, summary
    # Inputs of the loop: the same reference (SciPy's spline vs the Rust one: 1e-12), the same
    # interval-mean disturbance (closed forms differ in rounding only), the same measurements.
    assert diff["x_ref"] <= 1e-11 and diff["d"] <= 1e-12 and diff["d_tilde"] <= 1e-10, summary
    assert diff["y"] <= ANGLE_TOL, summary
    names = exohinf.sim.CONTROL_STATUS_NAMES
    assert [names[c] for c in rust.diagnostics["control_status"]] == list(numpy.control_status)
    names = exohinf.sim.ESTIMATOR_STATUS_NAMES
    assert [names[c] for c in rust.diagnostics["estimator_status"]] == list(numpy.estimator_status)


def test_the_cases_exercise_what_they_claim() -> None:
    """Saturation active, fallbacks happen, disturbances and noise present, the loop tracks."""
    rust, numpy = case("saturation_sinusoid")
    at_limit = np.isclose(np.abs(rust.u), [60.0, 30.0], rtol=0, atol=1e-12)
    assert at_limit.any(axis=1).mean() > 0.02, at_limit.mean(axis=0)
    rust, numpy = case("filter_theta_multisine")
    fallback = np.asarray(rust.diagnostics["estimator_status"]) == exohinf.sim.ESTIMATOR_STATUS_NAMES.index("bound_fallback")
    assert numpy.fallbacks == int(fallback.sum()) >= 1 and fallback[0]
    rust, _ = case("disturbance_move")
    pulse = rust.d[550] - 0.5 * (rust.d[549] + rust.d[551])  # the sinusoid is nearly linear over 2 ms
    np.testing.assert_allclose(pulse * DT, [0.2, -0.1], rtol=1e-4)  # the 0.4 ms pulse's full area
    assert np.max(np.abs(rust.d[:, 0])) > 6.0
    rust, _ = case("noisy_filter_gait")
    noise = rust.y - rust.x[:, [0, 2]]
    assert 0.5 * DESIGN.noise_std < np.std(noise) < 2.0 * DESIGN.noise_std
    rust, _ = case("mismatch_multisine")
    e = rust.x[500:, [0, 2]] - rust.x_ref[500:, [0, 2]]
    assert np.max(np.abs(e)) < 1.0 * DEG


def test_filter_replay_of_a_noisy_rust_run() -> None:
    """The recorded noisy measurements y and held torques of a Rust run through the Rust filter
    (stepped from Python) and the NumPy filter: x̂ and P after every step."""
    rust, _ = case("noisy_filter_gait")
    rust_leg, np_leg = legs()
    x_hat0 = state(gait()[1], 0.0)
    rust_f, np_f = filters(rust_leg, np_leg, theta=DESIGN.theta)
    rust_f.reset(x_hat0)
    np_f.reset(x_hat0)
    u_prev = np.zeros(2)
    worst_x = worst_p = 0.0
    stepped = np.empty_like(rust.x_hat)
    for k in range(len(rust)):
        stepped[k] = xr = rust_f.step(rust.y[k], u_prev)
        xn = np_f.step(rust.y[k], u_prev)
        worst_x = max(worst_x, float(np.max(np.abs(xr - xn))))
        worst_p = max(worst_p, float(np.max(np.abs(rust_f.P - np_f.P)) / np.max(np.abs(np_f.P))))
        u_prev = rust.u[k]
    np.testing.assert_array_equal(stepped, rust.x_hat)  # the simulator's filter, bit for bit
    print(f"\nfilter replay: max |Δx̂| {worst_x:.2e}, max |ΔP|/|P| {worst_p:.2e}")
    assert worst_x <= 1e-11, worst_x
    assert worst_p <= 1e-11, worst_p
    assert rust_f.fallbacks == np_f.fallbacks == 0


def test_a_semantic_change_is_detected() -> None:
    """Linearizing at (x̂, 0) instead of (x̂, u_prev) moves the loop far beyond the tolerances."""

    class AtZeroTorque(ref.HinfController):
        def gain_at(self, x, u):
            return super().gain_at(x, np.zeros(2))

    rust_ref, np_ref = sine()
    rust_leg, np_leg = legs()
    rust_ctrl, _ = controllers(rust_leg, np_leg)
    wrong = AtZeroTorque(np_leg, Q, R_WEIGHT, RHO, dt=DT)
    x0 = state(np_ref, 0.0) + OFFSET
    rust = exohinf.simulate(rust_leg, rust_ctrl, rust_ref, 0.2, x0=x0)
    numpy = ref.simulate(np_leg, wrong, np_ref, 0.2, x0=x0)
    gap = float(np.max(np.abs(rust.x[:, [0, 2]] - numpy.x[:, [0, 2]])))
    print(f"\nlinearized at u = 0: max angle gap {gap:.2e} rad")
    assert gap > 1e3 * ANGLE_TOL


# --- the controller step by step ------------------------------------------------------------


def test_controller_step_by_step() -> None:
    """``HinfController.update`` from Python against the NumPy controller (SciPy balanced), on
    (a) the estimates of a Rust closed-loop run with a 5° offset and a step disturbance and
    (b) random jumps around the reference; u, K and P after every step, and after ``reset``.

    The agreement is limited by the Rust warm start: Newton stops once the relative residual is
    ≤ 1e-12 (``RiccatiSettings::warm_tol``); the conditioning of the H∞ Riccati equation here
    turns that into up to ≈5e-10 relative error in P and K. So the tolerances scale with the
    residual the Rust solve reports: relative error of P and K ≤ 1e-11 + 2000·residual, and
    |Δu| ≤ 1e-10·max(1 N·m, |Ke|) + 2000·residual·|Ke| (only the feedback part depends on P;
    the feedforward τ_d is the same formula on both sides). At rounding-level residuals
    (≤ 1e-14, most steps) that is the brief's 1e-10, relative to the feedback torque.
    """
    rust_ref, np_ref = sine()
    rust_leg, np_leg = legs()
    x_ref0 = state(np_ref, 0.0)
    run = exohinf.simulate(
        rust_leg, controllers(rust_leg, np_leg)[0], rust_ref, 0.4, x0=x_ref0 + OFFSET, disturbance=exohinf.Disturbance.step([5.0, -3.0], 0.2)
    )
    rng = np.random.default_rng(5)
    jumps = run.x_ref + rng.normal(size=run.x_ref.shape) * [0.02, 0.1, 0.02, 0.1]
    stats = []
    for label, estimates in (("closed-loop replay", run.x_hat), ("random jumps", jumps)):
        rust_c = exohinf.HinfController(rust_leg, Q, R_WEIGHT, RHO, dt=DT)
        np_c = ref.HinfController(np_leg, Q, R_WEIGHT, RHO, dt=DT, balanced=True)
        rel = lambda a, b: float(np.max(np.abs(a - b)) / np.max(np.abs(b)))  # noqa: E731
        assert rel(rust_c.P, np_c.P) <= 1e-12 and rel(rust_c.K, np_c.K) <= 1e-12
        rust_c.reset(estimates[0])
        np_c.reset(estimates[0])
        assert rel(rust_c.P, np_c.P) <= 1e-12 and rel(rust_c.K, np_c.K) <= 1e-12
        worst = {"u_abs": 0.0, "u_rel_fb": 0.0, "P": 0.0, "K": 0.0, "u_rel_fb_rounding": 0.0, "residual": 0.0, "rounding_steps": 0}
        for k in range(len(run)):
            q, dq, ddq = rust_ref.evaluate(run.t[k])
            ur = rust_c.update(estimates[k], q, dq, ddq)
            un = np_c.update(estimates[k], q, dq, ddq)
            if label == "closed-loop replay":
                assert np.array_equal(ur, run.u[k]), (k, ur, run.u[k])
            residual = rust_c.report["residual"]
            feedback = float(np.max(np.abs(np_c.K @ (estimates[k] - run.x_ref[k]))))
            du = float(np.max(np.abs(ur - un)))
            dp, dk = rel(rust_c.P, np_c.P), rel(rust_c.K, np_c.K)
            assert dp <= 1e-11 + 2000 * residual, (label, k, dp, residual)
            assert dk <= 1e-11 + 2000 * residual, (label, k, dk, residual)
            assert du <= 1e-10 * max(1.0, feedback) + 2000 * residual * feedback, (label, k, du, feedback, residual)
            worst["u_abs"] = max(worst["u_abs"], du)
            worst["u_rel_fb"] = max(worst["u_rel_fb"], du / max(1.0, feedback))
            worst["P"], worst["K"] = max(worst["P"], dp), max(worst["K"], dk)
            worst["residual"] = max(worst["residual"], residual)
            if residual <= 1e-14:
                worst["rounding_steps"] += 1
                worst["u_rel_fb_rounding"] = max(worst["u_rel_fb_rounding"], du / max(1.0, feedback))
        stats.append((label, worst))
    for label, worst in stats:
        print(f"\n{label} ({len(run)} steps): " + ", ".join(f"{k} {v:.2e}" for k, v in worst.items()))
    assert all(w["u_rel_fb_rounding"] <= 1e-10 for _, w in stats), stats


def test_hinf_care_solves_the_hinf_riccati_equation() -> None:
    """The oracle itself: residual at rounding level, stabilizing, and its refusals."""
    _, np_leg = legs()
    A, B = np_leg.jacobians([0.4, 1.0, 0.8, -2.0], [20.0, -5.0])
    P = ref.hinf_care(A, B, Q, R_WEIGHT, RHO)
    S = (2.0 / R_WEIGHT) * B @ B.T - np.eye(4) / RHO**2
    # Rounding level, ≈ 50 ε: SciPy's P (not refined) lands at 1.08e-14 with OpenBLAS's AMD Zen
    # kernels, below 1e-14 with others.
    assert ref._relative_residual(A, S, Q, P) < 1e-13
    assert np.max(np.linalg.eigvals(A - S @ P).real) < 0.0 and np.min(np.linalg.eigvalsh(P)) > 0.0
    with pytest.raises(exohinf.RiccatiError) as err:
        ref.hinf_care(A, B, Q, R_WEIGHT, 1.0)  # below ρ_min ≈ 4.9 for this Q
    assert err.value.reason in ("NoStabilizingSolution", "NotPositiveDefinite")
    rust_leg, _ = legs()
    with pytest.raises(exohinf.RiccatiError) as rust_err:
        exohinf.HinfController(rust_leg, Q, R_WEIGHT, 1.0)
    assert rust_err.value.reason in ("NoStabilizingSolution", "NotPositiveDefinite")
    with pytest.raises(exohinf.RiccatiError) as err:
        ref.hinf_care(A * np.nan, B, Q, R_WEIGHT, RHO)
    assert err.value.reason == "NonFiniteInput"
