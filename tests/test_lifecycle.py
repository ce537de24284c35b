"""The ros2_control-style lifecycle from Python (``exohinf.ExoController``).

The lifecycle hosts the H∞ filter and controller behind named interfaces; these tests check it
against the same two objects composed by hand (``HinfKalmanFilter.step`` then
``HinfController.update`` on the reference's own evaluation), tick by tick in closed loop with
the plant, and check the lifecycle's states, statuses and the safety layer's watchdog.
"""

from __future__ import annotations

import math

import exohinf as ex
import numpy as np
import pytest

DT = 1e-3
Q = np.diag([1e4, 10.0, 1e4, 10.0])
GAIT = ex.Reference.multisine([0.2, 0.5], hip=[[0.35, 0.9, 0.0], [0.05, 1.8, 0.5]], knee=[[0.45, 0.9, -1.2], [0.15, 1.8, 0.3]])
LEG = ex.Exoskeleton()
# The same gait recorded at 1 kHz over 2 s: a spline reference of 2001 knots.
T_RECORDED = np.arange(2001) * DT
RECORDED = ex.Reference.from_samples(T_RECORDED, GAIT.evaluate(T_RECORDED)[0])


def controller() -> ex.HinfController:
    return ex.HinfController(LEG, Q, 0.01, 8.0, dt=DT)


def estimator() -> ex.HinfKalmanFilter:
    return ex.HinfKalmanFilter(
        LEG, DT, np.diag([1e-10, 1e-5, 1e-10, 1e-5]), np.eye(2) * 1e-6, theta=1e-3, P0=np.eye(4) * 1e-4, substeps=2
    )


def start(reference: ex.Reference = GAIT) -> tuple[ex.ExoController, np.ndarray]:
    """A configured and activated lifecycle at the reference's initial state, and that state."""
    lifecycle = ex.ExoController(LEG, reference)
    lifecycle.configure(controller(), estimator(), update_rate_hz=1.0 / DT)
    q, dq, _ = reference.evaluate(0.0)
    x0 = ex.Exoskeleton.state(q, dq)
    lifecycle.activate(x0)
    return lifecycle, x0


def angles(x: np.ndarray) -> dict[str, float]:
    return {"hip/position": float(x[0]), "knee/position": float(x[2])}


def test_interfaces_are_the_ros2_control_names() -> None:
    assert ex.ExoController.STATE_INTERFACES == ("hip/position", "knee/position")
    assert ex.ExoController.COMMAND_INTERFACES == ("hip/effort", "knee/effort")
    assert ex.ExoController.ESTIMATED_INTERFACES == ("hip/position", "hip/velocity", "knee/position", "knee/velocity")


@pytest.mark.parametrize("reference", [GAIT, RECORDED], ids=["multisine", "spline"])
def test_update_is_the_filter_then_the_controller_in_closed_loop(reference: ex.Reference) -> None:
    lifecycle, x = start(reference)
    ctl, filt = controller(), estimator()
    ctl.reset(x)
    filt.reset(x)
    u = np.zeros(2)
    worst_effort, worst_estimate, errors = 0.0, 0.0, []
    for k in range(1000):
        t = k * DT
        assert lifecycle.update(t, DT, angles(x)) == "ok"
        effort = np.array([lifecycle.command[name] for name in ex.ExoController.COMMAND_INTERFACES])
        estimate = np.array([lifecycle.estimate[name] for name in ex.ExoController.ESTIMATED_INTERFACES])
        x_hat = filt.step(x[[0, 2]], u)
        q_d, dq_d, ddq_d = reference.evaluate(t)
        u = ctl.update(x_hat, q_d, dq_d, ddq_d)
        worst_effort = max(worst_effort, float(np.max(np.abs(effort - u))))
        worst_estimate = max(worst_estimate, float(np.max(np.abs(estimate - x_hat))))
        errors.append(x[[0, 2]] - q_d)
        x = ex.plant_step(LEG, x, effort, dt=DT)
    # The same Rust code in the same order (the safety layer adds its zero corrections): equal
    # to rounding, on efforts of ~10 N·m.
    assert worst_estimate == 0.0 and worst_effort <= 1e-14, (worst_estimate, worst_effort)
    rms = np.sqrt(np.mean(np.square(errors), axis=0))
    # Nominal plant, feedforward + feedback: 0.0014° (hip) and 0.0009° (knee) RMS over 1 s.
    assert np.all(np.degrees(rms) < 0.005), np.degrees(rms)


def test_states_and_statuses() -> None:
    lifecycle = ex.ExoController(LEG, GAIT)
    assert lifecycle.state == "unconfigured" and lifecycle.update_rate_hz == 0.0
    assert lifecycle.update(0.0, DT, {"hip/position": 0.2, "knee/position": 0.5}) == "inactive"
    assert lifecycle.command == {"hip/effort": 0.0, "knee/effort": 0.0}
    lifecycle.configure(controller(), estimator(), update_rate_hz=500.0)
    assert lifecycle.state == "inactive" and lifecycle.update_rate_hz == 500.0
    # Reconfiguring while inactive is allowed.
    lifecycle.configure(controller(), estimator(), update_rate_hz=1000.0)
    assert lifecycle.update_rate_hz == 1000.0
    x0 = ex.Exoskeleton.state(*GAIT.evaluate(0.0)[:2])
    lifecycle.activate(x0)
    assert lifecycle.state == "active"
    assert lifecycle.update(0.0, DT, angles(x0)) == "ok"
    assert lifecycle.controller_status == "ok" and lifecycle.estimator_status == "ok"
    assert math.isfinite(lifecycle.command["hip/effort"]) and lifecycle.command["hip/effort"] != 0.0
    # dt 2 ms at a 1 kHz configuration: flagged, run with the configured period.
    assert lifecycle.update(DT, 2 * DT, angles(x0)) == "period_mismatch"
    # A missing sample is predicted through.
    assert lifecycle.update(2 * DT, DT, None) == "degraded"
    assert lifecycle.estimator_status == "measurement_rejected" and lifecycle.controller_status == "ok"
    assert lifecycle.update(3 * DT, DT, {"hip/position": None, "knee/position": 0.5}) == "degraded"
    assert lifecycle.update(3 * DT, DT, {"hip/position": 0.2, "knee/position": math.inf}) == "degraded"
    assert lifecycle.estimator_status == "measurement_rejected"
    assert all(math.isfinite(v) for v in lifecycle.command.values())
    with pytest.raises(ex.LifecycleError) as refused:
        lifecycle.activate(x0)
    assert (refused.value.expected, refused.value.found) == ("inactive", "active")
    lifecycle.deactivate()
    assert lifecycle.state == "inactive"
    assert lifecycle.update(4 * DT, DT, angles(x0)) == "inactive"
    assert lifecycle.command == {"hip/effort": 0.0, "knee/effort": 0.0}
    lifecycle.activate(x0)
    assert lifecycle.update(0.0, DT, angles(x0)) == "ok"


def test_watchdog_faults_after_the_allowed_missing_samples_and_clears() -> None:
    lifecycle = ex.ExoController(LEG, GAIT)
    lifecycle.set_safety(ex.SafetySettings(watchdog_samples=3))
    lifecycle.configure(controller(), estimator())
    x0 = ex.Exoskeleton.state(*GAIT.evaluate(0.0)[:2])
    lifecycle.activate(x0)
    assert lifecycle.update(0.0, DT, angles(x0)) == "ok"
    for k in range(1, 4):
        assert lifecycle.update(k * DT, DT, None) == "degraded"
        assert lifecycle.controller_status == "ok", k
        assert "measurement_missing" in lifecycle.flags and "fault_watchdog" not in lifecycle.flags
    assert lifecycle.update(4 * DT, DT, None) == "degraded"
    assert lifecycle.controller_status == "faulted" and "fault_watchdog" in lifecycle.flags
    # The default safe torque is zero; the fault stays latched when samples come back.
    assert lifecycle.command == {"hip/effort": 0.0, "knee/effort": 0.0}
    assert lifecycle.update(5 * DT, DT, angles(x0)) == "degraded" and lifecycle.controller_status == "faulted"
    lifecycle.clear_faults()
    assert lifecycle.update(6 * DT, DT, angles(x0)) == "ok"
    assert "fault_watchdog" not in lifecycle.flags
