"""Property tests of the Python API (Hypothesis): for any input — random shapes, dtypes, NaN,
±inf, huge or tiny numbers — a call either returns finite float64 results of the documented
shape or raises one of exohinf's typed errors (``TypeError`` for an argument of the wrong Python
type); never a Rust panic, never a silent NaN. The safety layer's output is finite and within
its limits for any estimate and reference, and a closed loop with random injected faults stays
finite and limited."""

from __future__ import annotations

import exohinf as ex
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

LEG = ex.Exoskeleton(ex.ExoParams.default())
Q = np.diag([1e4, 10.0, 1e4, 10.0])
LIMIT = np.array([150.0, 100.0])
TYPED = (ex.ExohinfError, TypeError)

PROFILE = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
moderate = st.floats(-5.0, 5.0)
dtypes = st.sampled_from([np.float64, np.float32, np.int64, np.int8, np.bool_, np.complex128, np.uint16])


def arrays(shapes=st.sampled_from([(2,), (4,), (3,), (2, 2), (4, 4), (1,), (), (4, 2), (0,)])):
    """Arrays of random dtype and shape, with non-finite values where the dtype has them."""
    elements = {
        np.float64: floats,
        np.float32: st.floats(allow_nan=True, allow_infinity=True, width=32),
        np.complex128: st.complex_numbers(allow_nan=True, allow_infinity=True),
    }
    return dtypes.flatmap(lambda dt: hnp.arrays(dt, shapes, elements=elements.get(dt)))


any_input = st.one_of(
    arrays(),
    st.lists(floats, max_size=5),
    st.lists(st.one_of(floats, st.text(max_size=3), st.none()), max_size=4),
    floats,
    st.text(max_size=4),
)


def norm(x: np.ndarray) -> float:
    """‖x‖_F without overflow: entries up to float64's maximum square to ∞ in `np.linalg.norm`."""
    big = float(np.abs(x).max()) if x.size else 0.0
    return big * float(np.linalg.norm(x / big)) if big > 0.0 else 0.0


def finite_array(a, shape) -> None:
    a = np.asarray(a)
    assert a.dtype == np.float64 and a.shape == shape and np.isfinite(a).all(), a


@PROFILE
@given(x=any_input, u=any_input)
def test_model_calls_return_finite_results_or_typed_errors(x, u):
    for call, shape in [
        (lambda: LEG.dynamics(x, u), (4,)),
        (lambda: LEG.jacobians(x, u)[0], (4, 4)),
        (lambda: LEG.gravity(u), (2,)),
        (lambda: LEG.mass_matrix(u), (2, 2)),
        (lambda: LEG.input_matrix(x), (4, 2)),
    ]:
        try:
            out = call()
        except TYPED:
            continue
        # Finite inputs in range give finite outputs (huge finite values may overflow: the
        # model then refuses or returns them, but never NaN from finite moderate data).
        arr = np.asarray(out)
        assert arr.dtype == np.float64 and arr.shape == shape
        if np.isfinite(arr).all():
            continue
        assert np.abs(np.asarray(x, dtype=float)).max() > 1e100 or np.abs(np.asarray(u, dtype=float)).max() > 1e100


@PROFILE
@given(r=floats, rho=floats, dt=floats, limit=st.one_of(floats, st.none()))
def test_controller_settings_are_accepted_or_refused_with_a_typed_error(r, rho, dt, limit):
    try:
        c = ex.HinfController(LEG, Q, r, rho, dt=dt, torque_limit=limit, sampled_check="off")
    except (ex.ParameterError, ex.RiccatiError, ex.InputError):
        return
    assert r > 0 and rho > 0 and dt > 0 and np.isfinite([r, rho, dt]).all()
    assert np.isfinite(c.K).all()


step = st.tuples(
    st.lists(st.one_of(moderate, floats), min_size=4, max_size=4),
    st.lists(st.one_of(moderate, floats), min_size=2, max_size=2),
    st.booleans(),
)


@PROFILE
@given(steps=st.lists(step, min_size=1, max_size=12), safe_torque=st.sampled_from(["zero", "gravity"]))
def test_safe_controller_output_is_finite_limited_and_rate_limited(steps, safe_torque):
    c = ex.SafeController(ex.HinfController(LEG, Q, 0.01, 10.0), ex.SafetySettings(safe_torque=safe_torque))
    c.reset([0.3, 0.0, 0.5, 0.0])
    last = np.zeros(2)
    for x, q, measured in steps:
        u = c.update(x, q, measured=measured)
        finite_array(u, (2,))
        assert (np.abs(u) <= LIMIT).all()
        if not c.faults:
            assert (np.abs(u - last) <= 10.0 + 1e-9).all()
        last = u
    if not all(np.isfinite(x).all() and np.isfinite(q).all() for x, q, _ in steps):
        assert "fault_non_finite" in c.faults


@PROFILE
@given(
    n=st.integers(1, 4),
    data=st.data(),
    r=st.floats(1e-3, 10.0),
    rho=st.one_of(st.floats(0.1, 100.0), floats),
)
def test_riccati_returns_a_residual_checked_solution_or_a_typed_error(n, data, r, rho):
    entry = st.one_of(st.floats(-10, 10), floats) if data.draw(st.booleans()) else st.floats(-10, 10)
    A = data.draw(hnp.arrays(np.float64, (n, n), elements=entry))
    B = data.draw(hnp.arrays(np.float64, (n, 1), elements=st.floats(-3, 3)))
    C = data.draw(hnp.arrays(np.float64, (n, n), elements=st.floats(-3, 3)))
    Qn = C.T @ C + 1e-3 * np.eye(n)
    try:
        P = ex.hinf_care(A, B, Qn, r, rho)
    except (ex.RiccatiError, ex.InputError, ex.ParameterError):
        return
    finite_array(P, (n, n))
    assert np.abs(P - P.T).max() <= 1e-12 * np.abs(P).max()
    with np.errstate(over="ignore", invalid="ignore"):
        S = (2.0 / r) * B @ B.T - (1.0 / np.float64(rho) ** 2) * np.eye(n)
        res = A.T @ P + P @ A + Qn - P @ S @ P
        scale = np.abs(Qn) + np.abs(A.T) @ np.abs(P) + np.abs(P) @ np.abs(A) + np.abs(P) @ np.abs(S) @ np.abs(P)
        F = A - S @ P
    if not (np.isfinite(res).all() and np.isfinite(scale).all() and np.isfinite(F).all()):
        return  # data near the overflow threshold: the check itself cannot be evaluated in float64
    assert norm(res) <= 2e-8 * max(norm(scale), np.finfo(float).tiny)
    # Eigenvalues scale with F: tested on F / max |F_ij| (‖F‖ may square past float64 here,
    # as for A = −1.3e154, where P ≈ 3.7e-158 is right).
    big = np.abs(F).max()
    assert big == 0.0 or np.linalg.eigvals(F / big).real.max() < 1e-7 * norm(F / big)


def test_riccati_at_a_closed_loop_near_the_overflow_threshold():
    # The example hypothesis found for the check above (its norm of F overflowed, not the
    # solver): 2aP + q + P² = 0 (S = −1/ρ² = −1) has the stabilizing root P = q / (|a| + √(a² − q))
    # ≈ q / (2|a|) = 3.7e-158, with A − SP ≈ a.
    a, q = -1.34078079e154, 1e-3
    P = ex.hinf_care([[a]], [[0.0]], [[q]], 1.0, 1.0)
    assert abs(P[0, 0] / (q / (2 * abs(a))) - 1) <= 1e-14


fault = st.one_of(
    st.builds(lambda t, w: ex.Fault.dropout(t, t + w), st.floats(0.0, 0.3), st.floats(1e-3, 0.2)),
    st.builds(lambda j, t, w: ex.Fault.stuck(j, t, t + w), st.sampled_from(["hip", "knee"]), st.floats(0.0, 0.3), st.floats(1e-3, 0.2)),
    st.builds(ex.Fault.spike, st.sampled_from(["hip", "knee", 0, 1]), st.floats(0.0, 0.4), st.floats(-3.0, 3.0)),
    st.builds(lambda lim, t: ex.Fault.actuator_saturation(lim, t), st.floats(0.0, 200.0), st.floats(0.0, 0.4)),
    st.builds(ex.Fault.motor_loss, st.sampled_from(["hip", "knee"]), st.floats(0.0, 0.4)),
    st.builds(lambda m, t: ex.Fault.shank_load(m, t), st.floats(0.1, 10.0), st.floats(0.0, 0.4)),
    st.builds(lambda v, t: ex.Fault.load_torque([0.0, v], t), st.floats(-30.0, 30.0), st.floats(0.0, 0.4)),
)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(faults=st.lists(fault, max_size=4), watchdog=st.integers(0, 50))
def test_closed_loop_with_random_faults_stays_finite_and_limited(faults, watchdog):
    c = ex.SafeController(ex.HinfController(LEG, Q, 0.01, 10.0), ex.SafetySettings(watchdog_samples=watchdog))
    filt = ex.HinfKalmanFilter(LEG, 1e-3, np.diag([1e-10, 1e-5, 1e-10, 1e-5]), np.eye(2) * 1e-6, theta=1e-3, P0=np.eye(4) * 1e-4)
    r = ex.simulate(LEG, c, ex.Reference.constant([0.5, 0.8]), 0.5, estimator=filt, faults=faults)
    assert r.outcome == "completed"
    for column in (r.x, r.x_hat, r.u, r.u_plant):
        assert np.isfinite(column).all()
    assert (np.abs(r.u) <= LIMIT + 1e-9).all()
    if any(f.kind == "dropout" and f.t_end - f.t0 > (watchdog + 1.5) * 1e-3 for f in faults):
        assert r.flag("fault_watchdog").any()


@PROFILE
@given(
    limit=st.one_of(floats, st.lists(floats, min_size=2, max_size=2)),
    margin=st.one_of(st.none(), floats),
    q_min=st.one_of(st.none(), floats),
    watchdog=st.integers(-5, 2**33),
)
def test_safety_settings_are_accepted_only_in_range(limit, margin, q_min, watchdog):
    try:
        s = ex.SafetySettings(torque_limit=limit, barrier_margin=margin, q_min=q_min, watchdog_samples=watchdog)
    except (ex.ParameterError, ex.InputError):
        return
    assert (s.torque_limit > 0).all() and s.barrier_margin >= 0 and 0 <= s.watchdog_samples < 2**32
    assert (s.q_max - s.q_min > 2 * s.barrier_margin).all()


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_every_vector_argument_refuses_non_finite(bad):
    x = np.array([0.3, bad, 0.5, 0.0])
    for call in (lambda: LEG.dynamics(x, [0, 0]), lambda: ex.Reference.constant(x[:2][::-1])):
        with pytest.raises(ex.InputError):
            call()
