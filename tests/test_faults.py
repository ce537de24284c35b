"""Fault injection: each fault of ``exohinf.Fault`` in closed loop with the H∞ controller and
filter behind the safety layer, asserting the documented behaviour (README, "Bad inputs and
faults"): bounded state, no NaN, torques within the limits, the fault flags, and recovery where
it is promised. The safety layer's own guards (non-finite input, watchdog) are tested here too."""

from __future__ import annotations

import exohinf as ex
import numpy as np
import pytest

Q = np.diag([1e4, 10.0, 1e4, 10.0])
LIMIT = np.array([150.0, 100.0])
RATE_STEP = 10_000.0 * 1e-3  # default torque-rate limit × dt [N·m per sample]
# Hip 0.6 ± 0.3 rad, knee 0.8 ± 0.4 rad at 0.5 Hz: inside the default range and its margin.
GAIT = ex.Reference.sinusoid([0.3, 0.4], [0.5, 0.5], offset=[0.6, 0.8])


@pytest.fixture(scope="module")
def leg() -> ex.Exoskeleton:
    return ex.Exoskeleton(ex.ExoParams.default())


def hinf(leg: ex.Exoskeleton) -> ex.HinfController:
    return ex.HinfController(leg, Q, 0.01, 10.0, torque_limit=LIMIT)


def safe(leg: ex.Exoskeleton, **settings) -> ex.SafeController:
    return ex.SafeController(hinf(leg), ex.SafetySettings(**settings))


def hinf_filter(leg: ex.Exoskeleton) -> ex.HinfKalmanFilter:
    return ex.HinfKalmanFilter(
        leg, 1e-3, np.diag([1e-10, 1e-5, 1e-10, 1e-5]), np.eye(2) * 1e-6, theta=1e-3,
        P0=np.eye(4) * 1e-4, substeps=2,
    )


def run(leg, controller, faults, duration=2.0, **kw) -> ex.SimResult:
    return ex.simulate(
        leg, controller, GAIT, duration, estimator=hinf_filter(leg), faults=faults, noise_std=1e-4, seed=1, **kw
    )


def angle_error(r: ex.SimResult) -> np.ndarray:
    return np.abs(r.x[:, [0, 2]] - r.x_ref[:, [0, 2]])


def assert_sane(r: ex.SimResult, max_speed: float = 50.0) -> None:
    """Completed, nothing non-finite, torques within the limits, the state bounded."""
    assert r.outcome == "completed", r.failure
    for column in (r.x, r.x_hat, r.u, r.u_plant):
        assert np.isfinite(column).all()
    assert (np.abs(r.u) <= LIMIT + 1e-9).all()
    assert (np.abs(r.x[:, [0, 2]]) < 2 * np.pi).all() and (np.abs(r.x[:, [1, 3]]) < max_speed).all()


def window(r: ex.SimResult, t0: float, t1: float) -> np.ndarray:
    return (r.t >= t0 - 1e-12) & (r.t < t1 - 1e-12)


def no_latched_fault(r: ex.SimResult) -> bool:
    return not (r.flag("fault_watchdog").any() or r.flag("fault_non_finite").any())


def test_without_faults_the_safety_layer_only_smooths(leg):
    r = run(leg, safe(leg), [])
    assert_sane(r)
    assert no_latched_fault(r) and r.faults.max() == 0
    assert angle_error(r).max() < 1e-3
    assert (np.abs(np.diff(r.u, axis=0)) <= RATE_STEP + 1e-9).all()


def test_short_dropout_is_predicted_through_and_recovers(leg):
    r = run(leg, safe(leg, watchdog_samples=20), [ex.Fault.dropout(1.0, 1.015)])
    assert_sane(r)
    w = window(r, 1.0, 1.015)
    assert r.fault_active("dropout")[w].all() and not r.fault_active("dropout")[~w].any()
    assert r.flag("measurement_missing")[w].all() and no_latched_fault(r)
    assert np.isnan(r.y[w]).all() and np.isfinite(r.y[~w]).all()
    rejected = ex.sim.ESTIMATOR_STATUS_NAMES.index("measurement_rejected")
    assert (r.diagnostics["estimator_status"][w] == rejected).all()
    assert angle_error(r).max() < 1e-3


@pytest.mark.parametrize("safe_torque", ["zero", "gravity"])
def test_long_dropout_trips_the_watchdog_and_latches_the_safe_torque(leg, safe_torque):
    k = 20
    r = run(leg, safe(leg, watchdog_samples=k, safe_torque=safe_torque), [ex.Fault.dropout(1.0, 1.2)])
    assert_sane(r)
    start = int(np.argmax(window(r, 1.0, 1.2)))
    tripped = r.flag("fault_watchdog")
    # k missing samples are bridged, the (k+1)-th trips it; latched after the dropout ends.
    assert not tripped[: start + k].any() and tripped[start + k :].all()
    faulted = ex.sim.CONTROL_STATUS_NAMES.index("faulted")
    assert (r.diagnostics["control_status"][start + k :] == faulted).all()
    u = r.u[start + k :]
    if safe_torque == "zero":
        assert (u == 0).all()
    else:
        q_fault = r.x_hat[start + k - 1, [0, 2]]
        np.testing.assert_allclose(u, np.tile(leg.gravity(q_fault), (len(u), 1)), rtol=1e-12, atol=0)
        # Held against gravity: the leg oscillates about the pose it had, it does not fall.
        assert np.abs(r.x[start + k :, [0, 2]] - q_fault).max() < 0.3


def test_long_dropout_without_a_safety_layer_is_predicted_on(leg):
    r = run(leg, hinf(leg), [ex.Fault.dropout(1.0, 1.2)])
    assert_sane(r)
    assert (r.safety == 0).all()
    # The plant is the filter's model here, so the prediction stays accurate.
    assert angle_error(r).max() < 1e-2


@pytest.mark.parametrize("joint", ["hip", "knee"])
def test_stuck_sensor_is_bounded_by_the_limits_and_recovers(leg, joint):
    r = run(leg, safe(leg), [ex.Fault.stuck(joint, 1.0, 1.2)], duration=3.0)
    assert_sane(r)
    j = 0 if joint == "hip" else 1
    w = window(r, 1.0, 1.2)
    assert (r.y[w, j] == r.y[int(np.argmax(w)) - 1, j]).all()
    # Not detected (a constant reading is plausible data): no latched fault, so the controller
    # acts on the wrong angle until the sensor recovers; then tracking comes back.
    assert no_latched_fault(r)
    assert angle_error(r).max() > 0.1 and angle_error(r)[r.t > 2.3].max() < 1e-3


@pytest.mark.parametrize(("joint", "magnitude"), [("hip", 0.5), ("knee", -1.0)])
def test_spike_is_a_rate_limited_transient(leg, joint, magnitude):
    fault = [ex.Fault.spike(joint, 1.0, magnitude)]
    r = run(leg, safe(leg), fault)
    bare = run(leg, hinf(leg), fault)
    assert_sane(r)
    k = int(np.argmax(r.fault_active("spike")))
    assert r.fault_active("spike").sum() == 1 and r.t[k] == pytest.approx(1.0)
    assert no_latched_fault(r)
    assert (np.abs(np.diff(r.u, axis=0)) <= RATE_STEP + 1e-9).all()
    # The rate limit cuts the torque kick the outlier causes; the error stays small and goes.
    assert np.abs(r.u).max() < np.abs(bare.u).max()
    assert angle_error(r).max() < 0.05 and angle_error(r)[r.t > 1.5].max() < 1e-3


def test_actuator_saturation_clamps_the_plant_torque_and_recovers(leg):
    limit = np.array([10.0, 2.0])
    r = run(leg, safe(leg), [ex.Fault.actuator_saturation(limit, 0.5, 1.0)], duration=2.5)
    assert_sane(r)
    w = r.fault_active("actuator_saturation")
    assert (np.abs(r.u_plant[w]) <= limit).all() and (r.u_plant[~w] == r.u[~w]).all()
    assert (np.abs(r.u[w]) > limit).any(), "the fault must bite"
    assert angle_error(r)[w].max() > 0.05 and no_latched_fault(r)
    assert angle_error(r)[r.t > 2.0].max() < 1e-3


@pytest.mark.parametrize("joint", ["hip", "knee"])
def test_loss_of_one_motor_stays_bounded(leg, joint):
    r = run(leg, safe(leg), [ex.Fault.motor_loss(joint, 1.0)], duration=3.0)
    assert_sane(r)
    j = 0 if joint == "hip" else 1
    lost = r.t >= 1.0 - 1e-12
    assert (r.u_plant[lost, j] == 0).all() and (r.u_plant[lost, 1 - j] == r.u[lost, 1 - j]).all()
    # The lost joint swings under gravity; nothing diverges (no recovery is promised).
    assert no_latched_fault(r)


@pytest.mark.parametrize("fault", [ex.Fault.shank_load(3.0, 1.0), ex.Fault.load_torque("knee", 1.0, magnitude=10.0)])
def test_sudden_shank_load_is_rejected_robustly(leg, fault):
    r = run(leg, safe(leg), [fault], duration=3.0)
    assert_sane(r)
    assert r.fault_active(fault.kind)[r.t >= 1.0].all() and not r.fault_active(fault.kind)[r.t < 1.0].any()
    # A bounded tracking error under the load (the H∞ attenuation), no fault.
    assert angle_error(r).max() < 0.1 and no_latched_fault(r)


def test_non_finite_input_latches_the_safe_torque_until_reset(leg):
    for safe_torque in ("zero", "gravity"):
        c = safe(leg, safe_torque=safe_torque)
        x = np.array([0.5, 0.0, 0.8, 0.0])
        c.reset(x)
        u = c.update(x, [0.5, 0.8])
        assert np.isfinite(u).all() and c.faults == []
        expected = np.zeros(2) if safe_torque == "zero" else leg.gravity([0.5, 0.8])
        for bad_x, bad_q in [([np.nan, 0, 0.8, 0], [0.5, 0.8]), (x, [np.inf, 0.8])]:
            c.reset(x)
            c.update(x, [0.5, 0.8])
            np.testing.assert_array_equal(c.update(bad_x, bad_q), expected)
            assert c.faults == ["fault_non_finite"]
            np.testing.assert_array_equal(c.update(x, [0.5, 0.8]), expected)  # latched
        c.clear_faults()
        assert c.faults == [] and np.isfinite(c.update(x, [0.5, 0.8])).all()


def test_watchdog_from_python(leg):
    c = safe(leg, watchdog_samples=2)
    x = np.array([0.5, 0.0, 0.8, 0.0])
    c.reset(x)
    for _ in range(2):
        c.update(x, [0.5, 0.8], measured=False)
        assert "measurement_missing" in c.flags and c.faults == []
    np.testing.assert_array_equal(c.update(x, [0.5, 0.8], measured=False), [0.0, 0.0])
    assert c.faults == ["fault_watchdog"]


def test_barrier_and_reference_clamp(leg):
    # A reference beyond the knee's upper limit: clamped, and the knee stays inside its range.
    beyond = ex.Reference.constant([0.5, 2.5])
    r = ex.simulate(leg, safe(leg), beyond, 2.0, x0=[0.5, 0.0, 1.5, 0.0])
    assert_sane(r)
    assert r.flag("reference_clamped").all()
    assert r.x[:, 2].max() < np.deg2rad(120.0)
    bare = ex.simulate(leg, hinf(leg), beyond, 2.0, x0=[0.5, 0.0, 1.5, 0.0])
    assert bare.x[-1, 2] > np.deg2rad(120.0)
    # Pushed into the hip's lower margin by a disturbance, the barrier pushes back.
    push = ex.Disturbance.step("hip", 0.5, magnitude=-60.0, t_end=1.0)
    low = ex.Reference.constant([-0.40, 0.5])
    r = ex.simulate(leg, safe(leg), low, 2.0, disturbance=push)
    assert_sane(r)
    assert r.flag("barrier").any()
    unguarded = ex.simulate(leg, safe(leg, barrier_stiffness=0.0, barrier_damping=0.0), low, 2.0, disturbance=push)
    assert r.x[:, 0].min() > unguarded.x[:, 0].min()


def test_faults_are_validated():
    with pytest.raises(ex.ParameterError, match="shank_load.mass"):
        ex.Fault.shank_load(-1.0, 0.5)
    with pytest.raises(ex.ParameterError, match="t_end"):
        ex.Fault.dropout(1.0, 0.5)
    with pytest.raises(ex.InputError, match="joint"):
        ex.Fault.stuck("ankle", 0.0)
    with pytest.raises(ex.InputError, match="faults"):
        ex.simulate(ex.Exoskeleton(), ex.PdGravityController(ex.Exoskeleton(), [1, 1], [1, 1]), GAIT, 0.1, faults=[1])
    assert repr(ex.Fault.shank_load(2.0, 0.5)).startswith("Fault.shank_load(2 kg at ankle")
