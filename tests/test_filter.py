"""The H∞ Kalman filter (``exohinf.HinfKalmanFilter``, ``exohinf.LinearHinfFilter``).

References: filterpy's plain ``KalmanFilter`` for θ = 0 (not its ``HInfinityFilter``, which
warns of itself that it is likely incorrect), the information form of the H∞ update for θ > 0,
SciPy's ``expm`` for the discretization, and a simulated run for the nonlinear filter.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter
from scipy.integrate import solve_ivp
from scipy.linalg import expm

import exohinf
from exohinf import scenarios

DT = 1e-3
H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])


@pytest.fixture(scope="module")
def leg() -> exohinf.Exoskeleton:
    return exohinf.Exoskeleton()


def linear_model() -> tuple[np.ndarray, np.ndarray]:
    """A ZOH-discretized stable 4-state, 2-input mechanical system (two coupled joints)."""
    a = np.array([[0, 1, 0, 0], [-80, -2, 30, 0], [0, 0, 0, 1], [40, 0, -120, -3]], dtype=float)
    b = np.array([[0, 0], [2, -1], [0, 0], [-1, 4]], dtype=float)
    m = expm(np.block([[a, b], [np.zeros((2, 6))]]) * DT)
    return m[:4, :4], m[:4, 4:]


@pytest.mark.parametrize(("r", "p0"), [(1e-2, 1.0), (1e-6, 0.1)])
def test_theta_zero_is_filterpys_kalman_filter(r: float, p0: float) -> None:
    f, g = linear_model()
    q = np.diag([1e-8, 1e-4, 1e-8, 1e-4])
    kf = KalmanFilter(dim_x=4, dim_z=2, dim_u=2)
    kf.F, kf.B, kf.H, kf.Q, kf.R = f, g, H, q, np.eye(2) * r
    kf.P = np.eye(4) * p0
    kf.x = np.zeros(4)
    ours = exohinf.LinearHinfFilter(f, g, H, q, np.eye(2) * r, 0.0, P0=np.eye(4) * p0)
    rng = np.random.default_rng(7)
    x = np.array([0.3, 0.0, 0.2, 0.0])
    worst_x = worst_p = 0.0
    for _ in range(200):
        u = rng.normal(size=2)
        x = f @ x + g @ u
        y = H @ x + rng.normal(size=2) * np.sqrt(r)
        kf.predict(u=u)
        ours.predict(u)
        kf.update(y)
        assert ours.update(y) == "nominal"
        worst_x = max(worst_x, np.max(np.abs(ours.x - kf.x)) / max(1.0, np.max(np.abs(kf.x))))
        worst_p = max(worst_p, np.max(np.abs(ours.P - kf.P)) / np.max(np.abs(kf.P)))
    assert worst_x <= 1e-12
    assert worst_p <= 1e-12
    assert ours.fallbacks == 0


def test_hinf_update_is_the_information_form() -> None:
    """P = (P⁻⁻¹ − θW + HᵀR⁻¹H)⁻¹ and x = x⁻ + P HᵀR⁻¹(y − Hx⁻) when the bound exists."""
    f, g = linear_model()
    p0 = np.diag([0.5, 0.8, 0.3, 0.9])
    r = np.diag([1e-2, 4e-2])
    w = np.diag([1.0, 0.5, 1.0, 0.5])
    theta = 0.7
    filt = exohinf.LinearHinfFilter(f, g, H, np.eye(4) * 1e-6, r, theta, W=w, x0=[0.1, 0, 0, 0], P0=p0)
    y = np.array([0.2, -0.1])
    assert filt.update(y) == "nominal"
    p = np.linalg.inv(np.linalg.inv(p0) - theta * w + H.T @ np.linalg.inv(r) @ H)
    x = np.array([0.1, 0, 0, 0]) + p @ H.T @ np.linalg.inv(r) @ (y - H @ [0.1, 0, 0, 0])
    np.testing.assert_allclose(filt.P, p, rtol=0, atol=1e-14)
    np.testing.assert_allclose(filt.x, x, rtol=0, atol=1e-14)
    # The bound inflates the covariance over the Kalman filter's (θ = 0).
    kalman = exohinf.LinearHinfFilter(f, g, H, np.eye(4) * 1e-6, r, 0.0, P0=p0)
    kalman.update(y)
    assert np.trace(filt.P) > np.trace(kalman.P) + 0.3


def test_existence_fallback_is_counted() -> None:
    """With P⁻ = I and W = I the unmeasured velocities need 1 − θ > 0: θ = 0.99 holds, θ = 1.01
    falls back to the Kalman update (θ = 0) and is counted, every time."""
    f, g = linear_model()
    q, r = np.eye(4) * 1e-4, np.eye(2) * 1e-2
    holds = exohinf.LinearHinfFilter(f, g, H, q, r, 0.99)
    assert holds.update([0.1, 0.2]) == "nominal"
    assert holds.fallbacks == 0
    fails = exohinf.LinearHinfFilter(f, g, H, q, r, 1.01)
    kalman = exohinf.LinearHinfFilter(f, g, H, q, r, 0.0)
    assert fails.update([0.1, 0.2]) == "fallback"
    kalman.update([0.1, 0.2])
    np.testing.assert_array_equal(fails.x, kalman.x)
    filt = exohinf.LinearHinfFilter(f, g, H, q, r, 50.0)
    for k in range(20):
        filt.predict([0.0, 0.0])
        filt.update([0.01 * k, 0.0])
    assert filt.fallbacks == 20
    assert np.all(np.isfinite(filt.x))


def test_time_update_uses_the_matrix_exponential(leg: exohinf.Exoskeleton) -> None:
    """P⁻ = F P Fᵀ + Q with F = e^{A dt} (SciPy) and x̂⁻ = the model integrated over dt."""
    x0 = np.array([0.4, 0.5, 0.9, -0.3])
    u = np.array([3.0, -1.0])
    p0 = np.diag([0.1, 0.2, 0.3, 0.4])
    q = np.diag([1e-6, 1e-3, 1e-6, 1e-3])
    filt = exohinf.HinfKalmanFilter(leg, DT, q, np.eye(2) * 1e-4, x0=x0, P0=p0, substeps=8)
    filt.predict(u)
    a, _ = leg.jacobians(x0, u)
    f = expm(a * DT)
    np.testing.assert_allclose(filt.P, f @ p0 @ f.T + q, rtol=1e-13, atol=1e-16)
    # RK4 with 8 substeps against a tight adaptive solution of the same ODE.
    sol = solve_ivp(lambda _t, x: leg.dynamics(x, u), (0.0, DT), x0, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(filt.x, sol.y[:, -1], rtol=0, atol=1e-12)


def test_nonlinear_filter_tracks_the_velocities(leg: exohinf.Exoskeleton) -> None:
    """In closed loop on setpoint 3 (0.5 Hz sinusoids), angles measured with 1e-4 rad noise,
    velocity estimate 0.5 rad/s off at the start: after 0.5 s the velocity error is about
    0.01 rad/s RMS, more than ten times better than differencing the measured angles."""
    scenario = scenarios.setpoint3()
    pd = exohinf.PdGravityController(leg, [400, 200], [40, 20])
    filt = exohinf.HinfKalmanFilter(leg, DT, np.diag([1e-10, 1e-4, 1e-10, 1e-4]), np.eye(2) * 1e-8, theta=0.5)
    x0 = scenario.x0
    run = exohinf.simulate(
        leg, pd, scenario.reference, scenario.duration, estimator=filt, noise_std=1e-4, seed=3,
        x_hat0=x0 + [0.0, 0.5, 0.0, -0.5],
    )
    assert abs(run.x_hat[0, 1] - run.x[0, 1] - 0.5) < 1e-12
    velocity_error = (run.x_hat - run.x)[500:, [1, 3]]
    rms = np.sqrt(np.mean(velocity_error**2, axis=0))
    differenced = np.diff(run.y, axis=0)[499:] / DT - run.x[500:, [1, 3]]
    rms_differenced = np.sqrt(np.mean(differenced**2, axis=0))
    assert np.all(rms < 0.02), rms
    assert np.all(rms < rms_differenced / 10), (rms, rms_differenced)
    assert run.metrics()["estimator_fallbacks"] == 0
    assert filt.fallbacks == 0  # the simulation ran on a copy


def test_step_is_predict_then_update(leg: exohinf.Exoskeleton) -> None:
    q, r = np.eye(4) * 1e-5, np.eye(2) * 1e-4
    a = exohinf.HinfKalmanFilter(leg, DT, q, r, theta=0.2, x0=[0.3, 0, 0.5, 0])
    b = exohinf.HinfKalmanFilter(leg, DT, q, r, theta=0.2, x0=[0.3, 0, 0.5, 0])
    a.step([0.31, 0.49], [1.0, 2.0])  # first step: no time update
    b.update([0.31, 0.49])
    a.step([0.32, 0.48], [1.0, 2.0])
    b.predict([1.0, 2.0])
    b.update([0.32, 0.48])
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.P, b.P)
    assert a.status == "ok"


def test_non_finite_measurement_raises_and_keeps_the_state(leg: exohinf.Exoskeleton) -> None:
    filt = exohinf.HinfKalmanFilter(leg, DT, np.eye(4) * 1e-5, np.eye(2) * 1e-4, x0=[0.1, 0.2, 0.3, 0.4])
    with pytest.raises(exohinf.InputError, match="y"):
        filt.update([np.nan, 0.0])
    np.testing.assert_array_equal(filt.x, [0.1, 0.2, 0.3, 0.4])
    np.testing.assert_array_equal(filt.P, np.eye(4))


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"Q": -np.eye(4)}, exohinf.ParameterError, "Q"),
        ({"R": np.array([[1.0, 2.0], [2.0, 1.0]])}, exohinf.ParameterError, "R"),
        ({"R": np.array([[1.0, 0.5], [0.0, 1.0]])}, exohinf.ParameterError, "symmetric"),
        ({"theta": -0.1}, exohinf.ParameterError, "theta"),
        ({"W": -np.eye(4)}, exohinf.ParameterError, "W"),
        ({"dt": 0.0}, exohinf.ParameterError, "dt"),
        ({"P0": np.diag([1.0, 1.0, 1.0, -1.0])}, exohinf.ParameterError, "P0"),
        ({"Q": np.eye(3)}, exohinf.InputError, "Q"),
        ({"x0": [0.0, np.inf, 0.0, 0.0]}, exohinf.InputError, "x0"),
    ],
)
def test_settings_are_validated(leg: exohinf.Exoskeleton, kwargs: dict, error: type, match: str) -> None:
    args: dict[str, Any] = {"dt": DT, "Q": np.eye(4) * 1e-5, "R": np.eye(2) * 1e-4} | kwargs
    with pytest.raises(error, match=match):
        exohinf.HinfKalmanFilter(leg, **args)
