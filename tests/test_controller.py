"""The H∞ controller and the baselines from Python: gains against SciPy's Riccati solution, the
sampled-data check, typed errors, and the baseline laws against their NumPy formulas."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest
import scipy.linalg as sla

import exohinf
from exohinf import reference as ref

Q = np.diag([1e4, 10.0, 1e4, 10.0])
HIGH_GAIN_Q = np.diag([1e5, 100.0, 1e5, 100.0])


@pytest.fixture(scope="module")
def leg() -> exohinf.Exoskeleton:
    return exohinf.Exoskeleton(exohinf.ExoParams.default())


@pytest.fixture(scope="module")
def ref_leg() -> ref.Exoskeleton:
    return ref.Exoskeleton(ref.ExoParams.default())


def scipy_hinf(A: np.ndarray, B: np.ndarray, q: np.ndarray, r: float, rho: float) -> np.ndarray:
    """The H∞ ARE posed for SciPy: B̃ = [B, I], R̃ = diag((r/2) I2, −ρ² I4)."""
    Bt = np.hstack([B, np.eye(4)])
    Rt = sla.block_diag(0.5 * r * np.eye(2), -(rho**2) * np.eye(4))
    return sla.solve_continuous_are(A, Bt, q, Rt)


def test_gain_is_the_scipy_riccati_gain_at_every_operating_point(leg, ref_leg):
    c = exohinf.HinfController(leg, Q, 0.01, 8.0)
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(50):
        x = rng.uniform([-0.5, -2, 0, -3], [1.5, 2, 1.8, 3])
        u = rng.uniform(-40, 40, size=2)
        P, K = c.gain_at(x, u)
        A, B = ref_leg.jacobians(x, u)
        P_ref = scipy_hinf(A, B, Q, 0.01, 8.0)
        worst = max(worst, np.abs(P - P_ref).max() / np.abs(P_ref).max())
        np.testing.assert_allclose(K, B.T @ P / 0.01, rtol=1e-12, atol=0)
    assert worst < 1e-9, worst


def test_update_tracks_the_warm_path_and_reports(leg):
    c = exohinf.HinfController(leg, Q, 0.01, 8.0)
    x = np.array([0.3, 0.1, 0.5, -0.2])
    u = c.update(x, [0.25, 0.45], [0.0, 0.0], [0.0, 0.0])
    report = c.report
    A, B = leg.jacobians(x, np.zeros(2))
    assert set(report) == set(exohinf.hinf_care_report(A, B, Q, 0.01, 8.0)[1].as_dict())
    assert report["path"] in {"Warm", "Schur", "SchurRefined", "WarmFallbackToSchur", "WarmFallbackToSchurRefined"}
    assert report["residual"] < 1e-12
    assert report["iterations"] == report["qr_sweeps"] + report["newton_steps"] >= 1
    # The controller accepts P on certificates (Cholesky, Routh–Hurwitz): the spectral fields
    # are NaN, and the properties they would show hold.
    assert math.isnan(report["min_eig_p"]) and math.isnan(report["max_real_closed_loop"])
    S = (2 / 0.01) * B @ B.T - np.eye(4) / 8.0**2
    assert np.linalg.eigvalsh(c.P).min() > 0
    assert np.linalg.eigvals(A - S @ c.P).real.max() < 0
    # The torque is the feedforward of the static reference minus K e.
    e = x - np.array([0.25, 0.0, 0.45, 0.0])
    expected = leg.gravity([0.25, 0.45]) - c.K @ e
    np.testing.assert_allclose(u, expected, rtol=1e-12, atol=1e-12)


def test_paper_mode_has_no_feedforward(leg):
    c = exohinf.HinfController(leg, Q, 0.01, 8.0, mode="paper")
    x = np.array([0.25, 0.0, 0.45, 0.0])
    assert np.abs(c.update(x, [0.25, 0.45])).max() == 0.0


def test_torque_limit_saturates_per_joint(leg):
    c = exohinf.HinfController(leg, Q, 0.01, 8.0, torque_limit=[30.0, 20.0])
    u = c.update([1.0, 0.0, 1.2, 0.0], [0.0, 0.0])
    np.testing.assert_array_equal(np.abs(u), [30.0, 20.0])


def test_sampled_check_refuses_warns_or_allows(leg):
    with pytest.raises(exohinf.ParameterError, match="spectral radius 5.1"):
        exohinf.HinfController(leg, HIGH_GAIN_Q, 1e-4, 20.0)
    with pytest.warns(exohinf.SampledDataWarning, match="spectral radius"):
        c = exohinf.HinfController(leg, HIGH_GAIN_Q, 1e-4, 20.0, sampled_check="warn")
    assert 5.0 < c.sampled_spectral_radius() < 5.3
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        exohinf.HinfController(leg, HIGH_GAIN_Q, 1e-4, 20.0, sampled_check="off")
    # The same design sampled ten times faster is stable.
    fast = exohinf.HinfController(leg, HIGH_GAIN_Q, 1e-4, 20.0, dt=1e-4)
    assert fast.sampled_spectral_radius() < 1.0


def test_rho_below_the_minimum_is_a_typed_riccati_error(leg):
    with pytest.raises(exohinf.RiccatiError) as info:
        exohinf.HinfController(leg, Q, 0.01, 1.0)
    assert info.value.reason in {"NoStabilizingSolution", "NotPositiveDefinite"}
    assert isinstance(info.value, np.linalg.LinAlgError)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"r": 0.0}, "r"),
        ({"rho": -1.0}, "rho"),
        ({"dt": 0.0}, "dt"),
        ({"mode": "fast"}, "mode"),
        ({"torque_limit": [10.0, -1.0]}, "torque_limit"),
        ({"Q": np.diag([1.0, 1.0, -1.0, 1.0])}, "Q"),
        ({"Q": np.eye(4) + np.triu(np.ones((4, 4)), 1)}, "Q"),
        ({"sampled_check": "maybe"}, "sampled_check"),
    ],
)
def test_bad_settings_are_parameter_errors(leg, kwargs, match):
    args = {"Q": Q, "r": 0.01, "rho": 8.0} | kwargs
    with pytest.raises(exohinf.ParameterError, match=match):
        exohinf.HinfController(leg, args.pop("Q"), args.pop("r"), args.pop("rho"), **args)


def test_bad_arrays_are_input_errors(leg):
    with pytest.raises(exohinf.InputError, match="Q"):
        exohinf.HinfController(leg, np.eye(3), 0.01, 8.0)
    c = exohinf.HinfController(leg, Q, 0.01, 8.0)
    with pytest.raises(exohinf.InputError, match="x_hat"):
        c.update([0.0, np.nan, 0.0, 0.0], [0.0, 0.0])


def test_baselines_follow_their_formulas(leg, ref_leg):
    rng = np.random.default_rng(3)
    kp, kd = np.array([400.0, 300.0]), np.array([40.0, 30.0])
    pd = exohinf.PdGravityController(leg, kp, kd)
    ct = exohinf.ComputedTorqueController(leg, kp, kd)
    lam, k, phi = np.array([20.0, 25.0]), np.array([50.0, 60.0]), np.array([0.2, 0.3])
    smc = exohinf.SlidingModeController(leg, lam, k, phi)
    for _ in range(50):
        x = rng.uniform(-1, 1, size=4)
        qd, dqd, ddqd = rng.uniform(-1, 1, size=(3, 2))
        q, dq = x[[0, 2]], x[[1, 3]]
        e, de = q - qd, dq - dqd
        tau_pd = ref_leg.gravity(q) - kp * e - kd * de
        tau_ct = ref_leg.inverse_dynamics(q, dq, ddqd - kd * de - kp * e)
        s = de + lam * e
        tau_smc = ref_leg.inverse_dynamics(q, dq, ddqd - lam * de - k * np.clip(s / phi, -1, 1))
        np.testing.assert_allclose(pd.update(x, qd, dqd, ddqd), tau_pd, rtol=1e-12, atol=1e-10)
        np.testing.assert_allclose(ct.update(x, qd, dqd, ddqd), tau_ct, rtol=1e-12, atol=1e-10)
        np.testing.assert_allclose(smc.update(x, qd, dqd, ddqd), tau_smc, rtol=1e-12, atol=1e-10)


def test_fixed_rate_loop_reports_its_timing():
    report = json.loads(exohinf._exohinf.run_loop(rate=1000.0, seconds=0.2))
    timing = report["timing"]
    assert timing["ticks"] == 200
    assert timing["compute_us"]["p50"] > 0
    assert report["degraded_updates"] == 0
    assert max(report["rms_error"]) < np.radians(0.1)


def test_prewarmed_loop_controls_exactly_as_the_plain_one():
    """The dry run of --prewarm updates a copy: the real controller's trajectory is unchanged
    to the bit (the loop's simulation time is k·dt, not the wall clock)."""
    plain = json.loads(exohinf._exohinf.run_loop(rate=1000.0, seconds=0.2))
    prewarmed = json.loads(exohinf._exohinf.run_loop(rate=1000.0, seconds=0.2, prewarm=True))
    assert prewarmed["rms_error"] == plain["rms_error"]
    assert prewarmed["degraded_updates"] == plain["degraded_updates"] == 0
    assert prewarmed["timing"]["setup"]["warning"] is None
