"""The batch simulator (``exohinf.simulate_batch``), the LQR-once baseline, the Python-callback
controller, ``plant_step`` and the Dask path.

References: single ``exohinf.simulate`` runs (the batch must give their metrics bit for bit),
SciPy's CARE for the LQR gain, the H∞ gain as ρ → ∞, and the same jobs run locally for Dask.
"""

from __future__ import annotations

import math
import pickle

import exohinf
import numpy as np
import pytest
import scipy.linalg as sla
from exohinf import compare, scenarios
from exohinf.batch import METRIC_COLUMNS, BatchResult, Job, simulate_batch
from exohinf.experiments import Design

DESIGN = Design()
Q = np.diag(DESIGN.q)


@pytest.fixture(scope="module")
def leg() -> exohinf.Exoskeleton:
    return exohinf.Exoskeleton()


def heavier(scale: float) -> exohinf.ExoParams:
    p = exohinf.ExoParams.default().as_dict()
    p.update(m1=p["m1"] * scale, I2=p["I2"] * scale)
    return exohinf.ExoParams(**p)


def same(a: float, b: float) -> bool:
    """Bitwise equality, NaN equal to NaN."""
    return (math.isnan(a) and math.isnan(b)) or a == b


def assert_row_is_metrics(row: dict, m: dict) -> None:
    for j, joint in enumerate(("hip", "knee")):
        for k in ("rms_error", "max_error", "settling_band", "settling_time", "peak_torque", "work"):
            assert same(row[f"{k}_{joint}"], float(m[k][j])), (k, joint)
    for k in ("control_energy", "error_energy", "disturbance_energy", "hinf_ratio"):
        assert same(row[k], float(m[k])), k
    for k in ("control_not_ok", "estimator_fallbacks", "estimator_failures"):
        assert row[k] == m[k], k


def test_batch_rows_are_the_metrics_of_single_runs(leg):
    s1, gait = scenarios.get("setpoint1"), scenarios.gait_free(1)
    controllers = [
        exohinf.PdGravityController(leg, [400.0, 200.0], [40.0, 20.0]),
        exohinf.ComputedTorqueController(leg, [400.0, 400.0], [40.0, 40.0], torque_limit=[100.0, 60.0]),
        exohinf.SlidingModeController(leg, [20.0, 20.0], [20.0, 20.0], [0.05, 0.05]),
        exohinf.LqrController(leg, Q, DESIGN.r),
        DESIGN.controller(leg),
        DESIGN.controller(leg, mode="paper"),
    ]
    cases = [
        dict(reference=s1.reference, duration=1.5),
        dict(reference=gait.reference, duration=gait.duration, estimator=DESIGN.filter(leg), noise_std=DESIGN.noise_std, seed=7,
             disturbance=exohinf.Disturbance.sinusoid([5.0, 5.0], 2.0) + exohinf.Disturbance.noise(1.0, 20.0)),
        dict(reference=s1.reference, duration=1.0, x0=[0.05, 0.0, -0.05, 0.0], x_hat0=[0.0, 0.0, 0.0, 0.0],
             disturbance=exohinf.Disturbance.step("knee", 0.5, magnitude=10.0)),
    ]
    jobs, expected = [], []
    for i, case in enumerate(cases):
        for j, c in enumerate(controllers):
            plant = exohinf.Exoskeleton(heavier(1.0 + 0.1 * j))
            jobs.append(Job(plant=plant.params if j % 2 else plant, controller=c, tags={"case": i, "controller": type(c).__name__}, **case))
            expected.append(exohinf.simulate(plant, c, **case).metrics())
    seen: list[int] = []
    from exohinf import _exohinf

    data = _exohinf._simulate_batch(jobs, seen.append, threads=2)
    assert seen[-1] == len(jobs) and seen == sorted(seen)
    res = simulate_batch(jobs, progress=False, threads=2)
    assert len(res) == len(jobs) and list(res["outcome"]) == ["completed"] * len(jobs)
    assert res.names[:2] == ["case", "controller"] and list(res.names[2:]) == list(METRIC_COLUMNS)
    for row, m in zip(res.rows(), expected):
        assert_row_is_metrics(row, m)
    np.testing.assert_array_equal(data["rms_error_hip"], res["rms_error_hip"])
    # Compute time: the H∞ update (a Riccati solve) costs more than computed torque's.
    t = res["tick_median_us"]
    assert np.all(t > 0) and np.all(res["tick_p99_us"] >= t) and np.all(res["tick_max_us"] >= res["tick_p99_us"])
    hinf, ct = t[res["controller"] == "HinfController"], t[res["controller"] == "ComputedTorqueController"]
    assert np.median(hinf) > 5 * np.median(ct)
    # Generators and chunks give the same rows.
    again = simulate_batch((j for j in jobs), progress=False, chunk=5, total=len(jobs))
    np.testing.assert_array_equal(again["control_energy"], res["control_energy"])


def test_failures_are_rows_and_malformed_jobs_raise(leg):
    hold = exohinf.Reference.constant([0.3, 0.3])
    drifting = exohinf.PdGravityController(leg, [0.0, 0.0], [0.0, 0.0])  # gravity compensation only
    good = exohinf.PdGravityController(leg, [400.0, 200.0], [40.0, 20.0])
    jobs = [Job(leg, drifting, hold, 3.0, x0=[0.3, 1.0, 0.3, 0.0]), Job(leg, good, hold, 1.0)]
    res = simulate_batch(jobs, progress=False)
    # Pushed with no feedback the leg drifts away (nothing diverges): a completed run with a
    # large error — the compare report counts it as a failure (> 15°).
    assert res["outcome"][0] == "completed" and res["max_error_hip"][0] > 15 * math.pi / 180
    assert res["outcome"][1] == "completed" and res["max_error_hip"][1] < 1e-12
    # A malformed job raises before anything runs, naming the job.
    with pytest.raises(exohinf.ParameterError) as info:
        simulate_batch([Job(leg, good, hold, 1.0), Job(leg, good, hold, -1.0)], progress=False)
    assert "job 1" in " ".join(getattr(info.value, "__notes__", []))
    with pytest.raises(exohinf.InputError):
        simulate_batch([Job(leg, "not a controller", hold, 1.0)], progress=False)
    python = exohinf.PythonController(lambda x, q, dq, ddq: np.zeros(2))
    with pytest.raises(exohinf.InputError, match="PythonController"):
        simulate_batch([Job(leg, python, hold, 1.0)], progress=False)
    with pytest.raises(exohinf.ParameterError):
        simulate_batch([Job(leg, good, hold, 1.0)], progress=False, threads=0)
    assert len(simulate_batch([], progress=False)) == 0


def test_diverging_plant_is_a_failed_row(leg):
    hold = exohinf.Reference.constant([0.3, 0.3])
    # Computed torque with ω = 1000 rad/s sampled at 50 ms: the sampled loop is violently
    # unstable and the state overflows; the batch gives a row saying so.
    wild = exohinf.ComputedTorqueController(leg, [1e6, 1e6], [2e3, 2e3], dt=0.05)
    calm = exohinf.ComputedTorqueController(leg, [100.0, 100.0], [20.0, 20.0], dt=0.05)
    jobs = [Job(leg, wild, hold, 50.0, x0=[0.31, 0.0, 0.3, 0.0]), Job(leg, calm, hold, 1.0, x0=[0.31, 0.0, 0.3, 0.0])]
    res = simulate_batch(jobs, progress=False)
    assert list(res["outcome"]) == ["plant_failed", "completed"]
    assert "plant integration failed" in res["failure"][0] and res["failure"][1] is None
    assert 0 < res["ticks"][0] < 1000 and res["ticks"][1] == 20
    single = exohinf.simulate(leg, wild, hold, 50.0, x0=[0.31, 0.0, 0.3, 0.0])
    assert single.outcome == "plant_failed" and len(single) == res["ticks"][0]
    assert_row_is_metrics(next(res.rows()), single.metrics())


def test_csv_round_trip_and_pandas(tmp_path, leg):
    s1 = scenarios.get("setpoint1")
    c = exohinf.PdGravityController(leg, [400.0, 200.0], [40.0, 20.0])
    jobs = [Job(leg, c, s1.reference, 0.5, tags={"name": f"run{i}", "k": i, "gain": 0.5 * i}) for i in range(3)]
    res = simulate_batch(jobs, progress=False, timing=False)
    assert np.all(np.isnan(res["tick_median_us"]))
    path = res.to_csv(tmp_path / "runs.csv")
    back = BatchResult.read_csv(path)
    assert back.names == res.names
    for n in res.names:
        a, b = res[n], back[n]
        if a.dtype == object:
            assert list(a) == list(b), n
        else:
            np.testing.assert_array_equal(a, b, err_msg=n)
    pd = pytest.importorskip("pandas")
    frame = res.to_pandas()
    assert isinstance(frame, pd.DataFrame) and frame.shape == (3, len(res.names))
    assert frame["k"].tolist() == [0, 1, 2]
    both = BatchResult.concat([res, res.select(res["k"] == 1)])
    assert len(both) == 4 and both["name"][3] == "run1"


def test_python_controller_runs_in_the_simulator(leg):
    """A Python PD + gravity gives the Rust one's run; its exceptions reach the caller."""
    kp, kd = np.array([400.0, 200.0]), np.array([40.0, 20.0])

    def pd(x, q, dq, ddq):
        return leg.gravity(x[[0, 2]]) - kp * (x[[0, 2]] - q) - kd * (x[[1, 3]] - dq)

    calls = []
    py = exohinf.PythonController(pd, 1e-3, reset=calls.append)
    rust = exohinf.PdGravityController(leg, kp, kd)
    s1 = scenarios.get("setpoint1")
    a = exohinf.simulate(leg, py, s1.reference, 1.0, noise_std=1e-3, seed=3)
    b = exohinf.simulate(leg, rust, s1.reference, 1.0, noise_std=1e-3, seed=3)
    assert len(calls) == 1
    np.testing.assert_allclose(a.u, b.u, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-12)

    def broken(x, q, dq, ddq):
        raise ZeroDivisionError("from the callback")

    with pytest.raises(ZeroDivisionError, match="from the callback"):
        exohinf.simulate(leg, exohinf.PythonController(broken), s1.reference, 0.1)
    with pytest.raises(exohinf.InputError):
        exohinf.simulate(leg, exohinf.PythonController(lambda *a: [np.nan, 0.0]), s1.reference, 0.1)
    # After an error the next run works again.
    assert exohinf.simulate(leg, py, s1.reference, 0.1).outcome == "completed"


def test_plant_step_is_the_simulators_step(leg):
    zero = exohinf.PythonController(lambda *a: np.zeros(2))
    x0 = np.array([0.4, 0.2, 0.7, -0.3])
    d = exohinf.Disturbance.step([2.0, -1.0], 0.0)
    r = exohinf.simulate(leg, zero, exohinf.Reference.constant([0.0, 0.0]), 0.003, x0=x0, disturbance=d)
    x = x0
    for k in range(2):
        x = exohinf.plant_step(leg, x, [0.0, 0.0], [2.0, -1.0], dt=1e-3, substeps=4)
        np.testing.assert_array_equal(x, r.x[k + 1])
    with pytest.raises(exohinf.ParameterError):
        exohinf.plant_step(leg, x0, [0.0, 0.0], dt=0.0)


def test_lqr_once_is_the_care_gain_and_the_hinf_limit(leg):
    x_op = np.array([0.3, 0.0, 0.5, 0.0])
    lqr = exohinf.LqrController(leg, Q, DESIGN.r, x_op=x_op)
    u_op = leg.gravity(x_op[[0, 2]])
    np.testing.assert_allclose(lqr.u_op, u_op, rtol=1e-15)
    A, B = leg.jacobians(x_op, u_op)
    # AᵀP + PA + Q − P(2/r)BBᵀP = 0 is SciPy's CARE with R = (r/2) I; K = (1/r)BᵀP.
    P = sla.solve_continuous_are(A, B, Q, 0.5 * DESIGN.r * np.eye(2))
    np.testing.assert_allclose(lqr.P, P, rtol=1e-9)
    np.testing.assert_allclose(lqr.K, B.T @ P / DESIGN.r, rtol=1e-9)
    gaps = []
    for rho in (1e2, 1e3, 1e4):
        hinf = exohinf.HinfController(leg, Q, DESIGN.r, rho)
        _, K = hinf.gain_at(x_op, u_op)
        gaps.append(np.linalg.norm(K - lqr.K) / np.linalg.norm(lqr.K))
    assert gaps[2] < 1e-6 and gaps[0] / gaps[1] > 50 and gaps[1] / gaps[2] > 50  # O(ρ⁻²)
    # The feedforward variant outputs τ_d on the reference, the plain one u_op.
    q, dq, ddq = np.array([0.2, 0.6]), np.array([0.5, -1.0]), np.array([2.0, -3.0])
    x = exohinf.Exoskeleton.state(q, dq)
    np.testing.assert_allclose(lqr.update(x, q, dq, ddq), leg.inverse_dynamics(q, dq, ddq), rtol=1e-12)
    plain = exohinf.LqrController(leg, Q, DESIGN.r, x_op=x_op, feedforward=False)
    np.testing.assert_allclose(plain.update(x, q, dq, ddq), u_op, rtol=1e-12)
    assert lqr.feedforward and not plain.feedforward and isinstance(lqr, exohinf.BaselineController)
    with pytest.raises(exohinf.ParameterError):
        exohinf.LqrController(leg, Q, 0.0)


def test_monte_carlo_plants_are_reproducible_by_seed():
    a = compare.perturbed_plants(50, 0.2, 0.1, seed=11)
    b = compare.perturbed_plants(50, 0.2, 0.1, seed=11)
    c = compare.perturbed_plants(50, 0.2, 0.1, seed=12)
    assert a == b and a != c
    base = exohinf.ExoParams.default()
    f = np.array([[p.m1 / base.m1, p.m2 / base.m2, p.I1 / base.I1, p.I2 / base.I2] for p in a])
    g = np.array([[p.d1 / base.d1, p.d2 / base.d2] for p in a])
    assert f.min() >= 0.8 and f.max() <= 1.2 and g.min() >= 0.9 and g.max() <= 1.1
    assert f.min() < 0.82 and f.max() > 1.18  # the range is actually spanned
    assert all(p.l1 == base.l1 and p.l2 == base.l2 and p.g == base.g for p in a)
    # The first draw is the documented one: numpy's PCG64, four mass factors then two COM.
    rng = np.random.default_rng(11)
    first = rng.uniform(0.8, 1.2, size=4)
    assert a[0].m1 == base.m1 * first[0] and a[0].I2 == base.I2 * first[3]
    # The same specs give the same batch numbers (noise seeds included).
    tunings = compare.load_tunings()
    specs = [compare.run_spec("hinf_ff", compare.controller_params(tunings, "hinf_ff"), "gait_free:1", "combined", p, i, 100 + i) for i, p in enumerate(a[:3])]
    r1 = simulate_batch([compare.build_job(s) for s in specs], progress=False)
    r2 = simulate_batch([compare.build_job(s) for s in specs], progress=False)
    np.testing.assert_array_equal(r1["rms_error_hip"], r2["rms_error_hip"])
    assert len(set(r1["rms_error_hip"].tolist())) == 3


def test_dask_gives_the_same_numbers():
    distributed = pytest.importorskip("dask.distributed")
    tunings = compare.load_tunings()
    plants = compare.perturbed_plants(3, 0.2, 0.1, seed=5)
    specs = [
        compare.run_spec(name, compare.controller_params(tunings, name), "gait_free:1", cond, p, i, 10 + i)
        for i, p in enumerate(plants)
        for name in ("computed_torque", "hinf_ff")
        for cond in ("mismatch_20", "combined")
    ]
    assert pickle.loads(pickle.dumps(specs)) == specs  # plain data: they pickle
    local = simulate_batch([compare.build_job(s) for s in specs], progress=False)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            remote = exohinf.map_on_dask(client, specs, chunk=5, build=compare.build_job, threads=1)
    assert len(remote) == len(specs)
    for n in local.names:
        if n.startswith("tick_") or n == "wall_s":
            continue
        a, b = local[n], remote[n]
        if a.dtype == object:
            assert list(a) == list(b), n
        else:
            np.testing.assert_array_equal(a, b, err_msg=n)
