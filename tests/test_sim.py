"""The simulator (``exohinf.simulate``), references, disturbances, metrics and scenarios.

References: SciPy's ``CubicSpline`` for the splines, closed forms for the minimum-jerk moves,
sinusoids and pulse areas, hand-computed metrics on an equilibrium run, and NumPy recomputation
of the integrals from the recorded columns.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from typing import Any
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

import exohinf
from exohinf import scenarios

DT = 1e-3


@pytest.fixture(scope="module")
def leg() -> exohinf.Exoskeleton:
    return exohinf.Exoskeleton()


@pytest.fixture(scope="module")
def pd(leg: exohinf.Exoskeleton) -> exohinf.PdGravityController:
    return exohinf.PdGravityController(leg, [400.0, 200.0], [40.0, 20.0], DT)


def hold(q: list[float]) -> exohinf.Reference:
    return exohinf.Reference.constant(q)


# --- references ------------------------------------------------------------------------------


@pytest.mark.parametrize("periodic", [False, True])
def test_spline_is_scipys_cubic_spline(periodic: bool) -> None:
    rng = np.random.default_rng(11)
    t = np.cumsum(rng.uniform(0.05, 0.3, size=17))
    q = rng.normal(size=(17, 2))
    if periodic:
        q[-1] = q[0]
    ours = exohinf.Reference.from_samples(t, q, periodic=periodic)
    theirs = CubicSpline(t, q, bc_type="periodic" if periodic else "natural")
    s = np.linspace(t[0], t[-1], 1001)
    if periodic:  # SciPy extrapolates periodically too
        s = np.concatenate([s, s + 2.3 * (t[-1] - t[0]), s - 1.7 * (t[-1] - t[0])])
    value, rate, accel = ours.evaluate(s)
    np.testing.assert_allclose(value, theirs(s), rtol=0, atol=1e-12)
    np.testing.assert_allclose(rate, theirs(s, 1), rtol=0, atol=1e-12 * np.max(np.abs(theirs(s, 1))))
    np.testing.assert_allclose(accel, theirs(s, 2), rtol=0, atol=1e-12 * np.max(np.abs(theirs(s, 2))))


def test_natural_spline_holds_outside_its_span() -> None:
    ref = exohinf.Reference.from_samples([0.0, 1.0, 2.0], [[0.0, 1.0], [1.0, 0.0], [0.5, 0.5]])
    q, dq, ddq = ref.evaluate(np.array([-1.0, 3.0]))
    np.testing.assert_array_equal(q, [[0.0, 1.0], [0.5, 0.5]])
    assert np.all(dq == 0.0) and np.all(ddq == 0.0)


def test_min_jerk_steps_and_sinusoids() -> None:
    ref = exohinf.Reference.min_jerk_steps([0.0, 0.1], [0.5, 2.0], [1.0, 0.5], [[1.0, -0.5], [0.2, 0.3]])
    q, dq, ddq = ref.evaluate(np.array([0.0, 0.5, 1.0, 1.5, 2.25, 3.0]))
    np.testing.assert_allclose(q[[0, 1, 3, 5]], [[0.0, 0.1], [0.0, 0.1], [1.0, -0.5], [0.2, 0.3]], atol=1e-15)
    np.testing.assert_allclose(q[2], [0.5, -0.2], atol=1e-15)  # half-way at mid-move
    np.testing.assert_allclose(dq[2], np.array([1.0, -0.6]) * 15 / 8, atol=1e-14)  # peak 15Δ/8T
    assert np.all(np.abs(dq[[0, 1, 3, 5]]) < 1e-15) and np.all(np.abs(ddq[[0, 3, 5]]) < 1e-12)
    np.testing.assert_allclose(q[4], [0.6, -0.1], atol=1e-15)
    sine = exohinf.Reference.sinusoid([0.2, 0.1], [1.0, 2.0], phase=[0.0, 0.5], offset=0.3)
    t = np.linspace(0.0, 2.0, 9)
    q, dq, ddq = sine.evaluate(t)
    w = 2 * np.pi * np.array([1.0, 2.0])
    np.testing.assert_allclose(q, 0.3 + np.array([0.2, 0.1]) * np.sin(np.outer(t, w) + [0.0, 0.5]), atol=1e-15)
    np.testing.assert_allclose(ddq, -(w**2) * (q - 0.3), atol=1e-13)
    multi = exohinf.Reference.multisine([0.0, 0.0], hip=[[0.2, 1.0, 0.0], [0.1, 3.0, 0.5]])
    expected = 0.2 * np.sin(w[0] * 0.37) + 0.1 * np.sin(3 * w[0] * 0.37 + 0.5)
    assert abs(multi.evaluate(0.37)[0][0] - expected) < 1e-15


# --- the loop --------------------------------------------------------------------------------


def test_same_seed_same_run(leg: exohinf.Exoskeleton, pd: exohinf.PdGravityController) -> None:
    kw: dict[str, Any] = {"noise_std": [1e-3, 2e-3], "disturbance": exohinf.Disturbance.noise(1.0, 10.0), "seed": 5}
    a = exohinf.simulate(leg, pd, hold([0.1, 0.2]), 2.0, **kw)
    b = exohinf.simulate(leg, pd, hold([0.1, 0.2]), 2.0, **kw)
    other_seed: dict[str, Any] = kw | {"seed": 6}
    c = exohinf.simulate(leg, pd, hold([0.1, 0.2]), 2.0, **other_seed)
    for name in ("x", "y", "u", "d"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert np.max(np.abs(a.y - c.y)) > 1e-4
    # The measurement noise has the requested standard deviation per joint.
    noise = a.y - a.x[:, [0, 2]]
    np.testing.assert_allclose(noise.std(axis=0), [1e-3, 2e-3], rtol=0.05)
    assert a.outcome == "completed" and len(a) == 2000


def test_delay_shifts_the_measurements(leg: exohinf.Exoskeleton, pd: exohinf.PdGravityController) -> None:
    ref = exohinf.Reference.min_jerk_steps([0.0, 0.0], [0.0], 0.4, [[0.4, 0.4]])
    run = exohinf.simulate(leg, pd, ref, 0.5, delay=7)
    np.testing.assert_array_equal(run.y[7:], run.x[:-7][:, [0, 2]])
    np.testing.assert_array_equal(run.y[:7], np.repeat(run.x[:1, [0, 2]], 7, axis=0))
    np.testing.assert_array_equal(run.x_hat[7:], run.x[:-7])  # no estimator: the delayed state
    undelayed = exohinf.simulate(leg, pd, ref, 0.5)
    lag = run.metrics()["max_error"] - undelayed.metrics()["max_error"]
    assert np.all(lag > 0.0)


def test_disturbance_shapes(leg: exohinf.Exoskeleton, pd: exohinf.PdGravityController) -> None:
    d = (
        exohinf.Disturbance.step("hip", 0.1, magnitude=4.0, t_end=0.2)
        + exohinf.Disturbance.impulse([0.0, 0.03], 0.3005, width=0.0005)
        + exohinf.Disturbance.sinusoid("knee", 10.0, amplitude=2.0, t0=0.5)
    )
    run = exohinf.simulate(leg, pd, hold([0.0, 0.0]), 1.0, disturbance=d)
    hip, knee = run.d[:, 0], run.d[:, 1]
    assert np.all(hip[:100] == 0.0) and np.all(hip[200:] == 0.0)
    np.testing.assert_allclose(hip[100:200], 4.0, rtol=1e-9)
    # A pulse shorter than dt keeps its area (angular impulse) in a single sample.
    assert abs(knee[300:500].sum() * DT - 0.03) < 1e-14 and np.count_nonzero(knee[:500]) == 1
    # Sinusoid: interval means of 2 sin(2π·10 (t − 0.5)); whole periods average to zero.
    t = run.t[500:]
    expected = 2.0 * (np.cos(20 * np.pi * (t - 0.5)) - np.cos(20 * np.pi * (t + DT - 0.5))) / (20 * np.pi * DT)
    np.testing.assert_allclose(knee[500:], expected, atol=1e-12)
    assert abs(knee[500:].sum()) < 1e-11
    # d̃ = g(x) d with the plant's input matrix.
    for k in (150, 300, 700):
        np.testing.assert_allclose(run.d_tilde[k], leg.input_matrix(run.x[k]) @ run.d[k], rtol=1e-15, atol=1e-15)
    # Band-limited noise: the requested std, seeded.
    noisy = exohinf.simulate(leg, pd, hold([0.0, 0.0]), 20.0, disturbance=exohinf.Disturbance.noise([3.0, 0.0], 20.0))
    assert abs(noisy.d[:, 0].std() - 3.0) < 0.3 and np.all(noisy.d[:, 1] == 0.0)


def test_metrics_on_an_equilibrium_run(leg: exohinf.Exoskeleton) -> None:
    """Zero gains leave τ = G(q): the leg rests where it starts, 0.1 and 0.05 rad from the
    reference, so every figure is a closed form."""
    gravity_only = exohinf.PdGravityController(leg, [0.0, 0.0], [0.0, 0.0], DT)
    q0 = np.array([0.5, 0.8])
    run = exohinf.simulate(leg, gravity_only, hold([0.4, 0.75]), 2.0, x0=[q0[0], 0.0, q0[1], 0.0])
    m = run.metrics(Q=np.diag([10.0, 1.0, 4.0, 1.0]))
    g = leg.gravity(q0)
    np.testing.assert_allclose(run.x[-1], [0.5, 0.0, 0.8, 0.0], atol=1e-12)
    np.testing.assert_allclose(m["rms_error"], [0.1, 0.05], rtol=1e-9)
    np.testing.assert_allclose(m["max_error"], [0.1, 0.05], rtol=1e-9)
    np.testing.assert_allclose(m["settling_band"], math.radians(0.5))
    assert np.all(np.isnan(m["settling_time"]))
    np.testing.assert_allclose(m["peak_torque"], np.abs(g), rtol=1e-12)
    np.testing.assert_allclose(m["control_energy"], g @ g * 2.0, rtol=1e-9)
    assert np.all(m["work"] < 1e-9)
    np.testing.assert_allclose(m["error_energy"], (10 * 0.1**2 + 4 * 0.05**2) * 2.0, rtol=1e-9)
    assert m["disturbance_energy"] == 0.0 and math.isnan(m["hinf_ratio"])
    assert (m["control_not_ok"], m["estimator_fallbacks"], m["estimator_failures"]) == (0, 0, 0)


def test_metrics_integrals_match_numpy(leg: exohinf.Exoskeleton, pd: exohinf.PdGravityController) -> None:
    parts = [exohinf.Disturbance.step([3.0, -1.0], 0.2), exohinf.Disturbance.noise(0.5, 5.0)]
    d = parts[0] + parts[1]
    # sum() starts from 0: the same composite disturbance.
    assert repr(sum(parts)) == repr(d)  # type: ignore[arg-type]  # the stub's __radd__ takes only the literal 0
    with pytest.raises(TypeError):
        1 + parts[0]  # type: ignore[operator]
    run = exohinf.simulate(leg, pd, scenarios.setpoint1().reference, 1.5, disturbance=d, seed=2)
    m = run.metrics()
    e = run.x - run.x_ref
    assert m["error_energy"] == pytest.approx(np.sum(e**2) * DT, rel=1e-12)
    assert m["disturbance_energy"] == pytest.approx(np.sum(run.d_tilde**2) * DT, rel=1e-12)
    assert m["hinf_ratio"] == pytest.approx(m["error_energy"] / m["disturbance_energy"], rel=1e-15)
    np.testing.assert_allclose(m["work"], np.sum(np.abs(run.u * run.x[:, [1, 3]]), axis=0) * DT, rtol=1e-12)
    np.testing.assert_allclose(m["rms_error"], np.sqrt(np.mean(e[:, [0, 2]] ** 2, axis=0)), rtol=1e-12)


def test_to_csv_round_trip(tmp_path: Path, leg: exohinf.Exoskeleton, pd: exohinf.PdGravityController) -> None:
    run = exohinf.simulate(leg, pd, hold([0.2, 0.3]), 0.05, noise_std=1e-3)
    path = run.to_csv(tmp_path / "run.csv")
    table = np.genfromtxt(path, delimiter=",", names=True)
    assert len(table) == 50
    np.testing.assert_array_equal(table["x3"], run.x[:, 2])
    np.testing.assert_array_equal(table["u1"], run.u[:, 0])
    np.testing.assert_array_equal(table["control_status"], 0)


def test_divergence_is_reported(leg: exohinf.Exoskeleton) -> None:
    unstable = exohinf.PdGravityController(leg, [0.0, 0.0], [0.0, 0.0], 0.05)
    run = exohinf.simulate(leg, unstable, hold([0.0, 0.0]), 60.0, x0=[3.0, 40.0, 0.0, 80.0], substeps=1)
    # A 50 ms RK4 step on a fast-spinning free leg blows up; the record stops at the failure.
    assert run.outcome == "plant_failed" and "plant integration failed" in (run.failure or "")
    assert len(run) < 1200 and np.all(np.isfinite(run.x))


# --- validation ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"duration": -1.0}, exohinf.ParameterError, "duration"),
        ({"noise_std": -1e-3}, exohinf.ParameterError, "noise_std"),
        ({"delay": 10_000}, exohinf.ParameterError, "delay"),
        ({"substeps": 0}, exohinf.ParameterError, "substeps"),
        ({"dt": 2e-3}, exohinf.ParameterError, "designed for dt"),
        ({"x0": [0.0, 0.0]}, exohinf.InputError, "x0"),
        ({"x0": [0.0, np.nan, 0.0, 0.0]}, exohinf.InputError, "x0"),
    ],
)
def test_simulate_validates(leg: exohinf.Exoskeleton, pd: exohinf.PdGravityController, kwargs: dict, error: type, match: str) -> None:
    args: dict[str, Any] = {"duration": 1.0} | kwargs
    with pytest.raises(error, match=match):
        exohinf.simulate(leg, pd, hold([0.0, 0.0]), **args)


def test_components_are_checked(leg: exohinf.Exoskeleton, pd: exohinf.PdGravityController) -> None:
    with pytest.raises(exohinf.InputError, match="controller"):
        exohinf.simulate(leg, "pd", hold([0.0, 0.0]), 1.0)
    filt = exohinf.HinfKalmanFilter(leg, 2e-3, np.eye(4), np.eye(2))
    with pytest.raises(exohinf.ParameterError, match="estimator"):
        exohinf.simulate(leg, pd, hold([0.0, 0.0]), 1.0, estimator=filt)
    with pytest.raises(exohinf.InputError, match="strictly increasing"):
        exohinf.Reference.from_samples([0.0, 1.0, 1.0], np.zeros((3, 2)))
    with pytest.raises(exohinf.InputError, match="shape"):
        exohinf.Reference.from_samples([0.0, 1.0, 2.0], np.zeros((3, 3)))
    with pytest.raises(exohinf.InputError, match="periodic"):
        exohinf.Reference.from_samples(np.arange(5.0), np.arange(10.0).reshape(5, 2), periodic=True)
    with pytest.raises(exohinf.ParameterError, match="t_start"):
        exohinf.Reference.min_jerk_steps([0, 0], [0.0, 0.5], 1.0, [[1, 1], [2, 2]])
    with pytest.raises(exohinf.ParameterError, match="width"):
        exohinf.Disturbance.impulse("hip", 0.5, area=1.0, width=0.0)
    with pytest.raises(exohinf.InputError, match="joint"):
        exohinf.Disturbance.step("ankle", 0.5, magnitude=1.0)
    with pytest.raises(exohinf.ParameterError, match="cutoff"):
        exohinf.Disturbance.noise(1.0, -5.0)


# --- scenarios -------------------------------------------------------------------------------


def test_scenarios_are_complete_and_start_on_their_reference() -> None:
    assert scenarios.names() == [f"setpoint{i}" for i in range(1, 7)] + [
        "gait_veryslow", "gait_slow", "gait_free", "gait_fast", "gait_veryfast",
    ]
    for name in scenarios.names():
        s = scenarios.get(name)
        assert s.name == name and s.duration > 0 and len(s.description) > 40
    np.testing.assert_allclose(scenarios.setpoint6().x0, [math.pi / 2, 0.0, math.pi / 2, 0.0])
    with pytest.raises(KeyError):
        scenarios.get("setpoint7")


def test_gait_references_come_from_the_packaged_data() -> None:
    data = resources.files("exohinf") / "data" / "schwartz2008_sagittal_gait.csv"
    assert data.is_file() and (resources.files("exohinf") / "data" / "README.md").is_file()
    s = scenarios.gait_free(strides=3)
    stride = 120.0 / 110.0
    assert s.duration == pytest.approx(3 * stride)
    # Knee at 50 % of the cycle: the Free row at 50 % (degrees → radians), repeated each stride.
    row = [line for line in data.read_text().splitlines() if line.startswith("Free,50,")][0].split(",")
    q = s.reference.evaluate(np.array([0.5, 1.5, 2.5]) * stride)[0]
    np.testing.assert_allclose(q[:, 0], math.radians(float(row[2])), atol=1e-12)
    np.testing.assert_allclose(q[:, 1], math.radians(float(row[4])), atol=1e-12)
    # Cycle closed at the mean of the 0 % and 100 % samples.
    start = [line.split(",") for line in data.read_text().splitlines() if line.startswith(("Free,0,", "Free,100,"))]
    np.testing.assert_allclose(s.x0[0], math.radians((float(start[0][2]) + float(start[1][2])) / 2), atol=1e-12)


def test_signatures_show_the_defaults_the_calls_use() -> None:
    """help() and inspect.signature show every default (no ``...``), and each is the value a
    call without the argument gets."""
    window_ends: dict[Callable[..., exohinf.Fault], tuple[Any, ...]] = {
        exohinf.Fault.dropout: (0.5,),
        exohinf.Fault.stuck: ("hip", 0.5),
        exohinf.Fault.actuator_saturation: (20.0,),
        exohinf.Fault.motor_loss: ("knee",),
        exohinf.Fault.shank_load: (2.0,),
        exohinf.Fault.load_torque: ([1.0, 2.0],),
    }
    for make, args in window_ends.items():
        default = inspect.signature(make).parameters["t_end"].default
        assert default == math.inf and make(*args).t_end == default, make
    assert inspect.signature(exohinf.Disturbance.step).parameters["t_end"].default == math.inf
    anthropometric = inspect.signature(exohinf.ExoParams.from_anthropometrics).parameters
    shown = {k: anthropometric[k].default for k in ("exo_thigh_mass", "exo_shank_mass", "g")}
    assert exohinf.ExoParams.from_anthropometrics(75.0, 1.75, **shown) == exohinf.ExoParams.from_anthropometrics(75.0, 1.75)
    fields = exohinf.ExoParams.default().as_dict()
    del fields["g"]
    assert exohinf.ExoParams(**fields).g == inspect.signature(exohinf.ExoParams).parameters["g"].default
