//! Proof that the real-time path cannot panic: every entry point below is wrapped in
//! `#[no_panic]` (dtolnay's no-panic), which makes the *link* of this test binary fail when the
//! optimized code of the wrapper — with everything it calls — still contains a path into the
//! panic machinery (a bounds check, an `unwrap`, an overflow check, `f64::clamp`'s assertion).
//! So this file compiling is the proof; the tests then drive each entry point with real inputs
//! and check its numbers, so that the wrappers are not optimized into something else.
//!
//! The proof needs optimized code: it is compiled in release builds only (`cargo test
//! --release`, as in `make test`); a debug build of the test suite skips this file.

#![cfg(not(debug_assertions))]
#![allow(clippy::panic)] // a test binary: failures are panics

use exo_core::baselines::{ComputedTorque, LqrOnce, PdGravity, SlidingMode, TorqueLimit};
use exo_core::control::{Command, JointController, RefPoint, StateEstimator, Trajectory};
use exo_core::filter::{FilterSettings, HinfKalmanFilter};
use exo_core::hinf::{HinfController, HinfSettings};
use exo_core::lifecycle::{EffortCommand, ExoController, JointMeasurement, LifecycleSettings, UpdateStatus};
use exo_core::model::{join, split, Linearization};
use exo_core::riccati::{self, RiccatiError, RiccatiReport, RiccatiSettings};
use exo_core::safety::{Safe, SafetySettings};
use exo_core::trajectory::{gait, spline_second_derivatives, CubicSpline, MinJerkSegment, MinJerkSteps, SplineEnd};
use exo_core::types::{Mat2, Mat4, Vec2, Vec4};
use exo_core::{plant, ExoParams, Exoskeleton, ModelError};
use no_panic::no_panic;

const DT: f64 = 1e-3;

#[no_panic]
fn dynamics(m: &Exoskeleton, x: &Vec4, u: &Vec2) -> Result<Vec4, ModelError> {
    m.dynamics(x, u)
}

#[no_panic]
fn jacobians(m: &Exoskeleton, x: &Vec4, u: &Vec2) -> Result<Linearization, ModelError> {
    m.jacobians(x, u)
}

#[no_panic]
fn plant_step(m: &Exoskeleton, x: &Vec4, u: &Vec2, d: &Vec2) -> Result<Vec4, ModelError> {
    plant::step(m, x, u, d, DT, 4)
}

#[no_panic]
fn riccati_cold(
    a: &Mat4,
    s: &Mat4,
    q: &Mat4,
    settings: &RiccatiSettings,
) -> Result<(Mat4, RiccatiReport), RiccatiError> {
    riccati::solve(a, s, q, settings).map(|sol| (sol.p, sol.report))
}

#[no_panic]
fn riccati_warm(
    a: &Mat4,
    s: &Mat4,
    q: &Mat4,
    p0: &Mat4,
    settings: &RiccatiSettings,
) -> Result<(Mat4, RiccatiReport), RiccatiError> {
    riccati::solve_warm(a, s, q, p0, settings).map(|sol| (sol.p, sol.report))
}

#[no_panic]
fn filter_update(f: &mut HinfKalmanFilter, y: &Vec2, u: &Vec2) -> Vec4 {
    StateEstimator::update(f, y, u)
}

#[no_panic]
fn hinf_update(c: &mut HinfController, x_hat: &Vec4, reference: &RefPoint) -> Command {
    c.update(x_hat, reference)
}

#[no_panic]
fn safe_hinf_update(c: &mut Safe<HinfController>, x_hat: &Vec4, reference: &RefPoint) -> Command {
    c.update(x_hat, reference)
}

#[no_panic]
fn baseline_updates(
    pd: &mut PdGravity,
    ct: &mut ComputedTorque,
    smc: &mut SlidingMode,
    lqr: &mut LqrOnce,
    x_hat: &Vec4,
    reference: &RefPoint,
) -> [Command; 4] {
    [
        pd.update(x_hat, reference),
        ct.update(x_hat, reference),
        smc.update(x_hat, reference),
        lqr.update(x_hat, reference),
    ]
}

#[no_panic]
fn tick<T: Trajectory>(
    c: &mut ExoController<T>,
    t: f64,
    y: &JointMeasurement,
    out: &mut EffortCommand,
) -> UpdateStatus {
    c.update(t, DT, y, out)
}

static STEPS: [MinJerkSegment; 2] = [
    MinJerkSegment { t_start: 0.2, duration: 0.6, q_target: Vec2::new(0.6, 1.0) },
    MinJerkSegment { t_start: 1.2, duration: 0.6, q_target: Vec2::new(-0.2, 0.1) },
];

fn ok<T, E: core::fmt::Debug>(r: Result<T, E>) -> T {
    match r {
        Ok(v) => v,
        Err(e) => panic!("{e:?}"),
    }
}

fn model() -> Exoskeleton {
    ok(Exoskeleton::new(ExoParams::adult_default()))
}

fn filter_settings() -> FilterSettings {
    FilterSettings {
        theta: 1e-3,
        ..FilterSettings::new(Mat4::from_diagonal(&Vec4::new(1e-10, 1e-5, 1e-10, 1e-5)), Mat2::identity() * 1e-6)
    }
}

fn lifecycle_settings() -> LifecycleSettings {
    LifecycleSettings {
        update_rate_hz: 1.0 / DT,
        controller: HinfSettings::default(),
        filter: filter_settings(),
        filter_substeps: 2,
        filter_p0: Mat4::identity() * 1e-4,
    }
}

/// Runs `seconds` of closed loop through [`tick`] from a 0.05 rad offset and returns the final
/// joint-angle error against the reference.
fn closed_loop<T: Trajectory + Copy>(reference: T, seconds: f64) -> Vec2 {
    let m = model();
    let mut controller = ExoController::new(m, reference);
    assert_eq!(controller.configure(&lifecycle_settings()), Ok(()));
    let r0 = reference.at(0.0);
    assert_eq!(controller.activate(&r0.state()), Ok(()));
    let mut x = join(&(r0.q + Vec2::new(0.05, -0.05)), &r0.dq);
    let mut command = EffortCommand::default();
    let ticks = (seconds / DT) as usize;
    for k in 0..ticks {
        let y = JointMeasurement { hip_position: x[0], knee_position: x[2] };
        assert_eq!(tick(&mut controller, k as f64 * DT, &y, &mut command), UpdateStatus::Ok, "tick {k}");
        x = ok(plant_step(&m, &x, &Vec2::new(command.hip_effort, command.knee_effort), &Vec2::zeros()));
    }
    split(&x).0 - reference.at(ticks as f64 * DT).q
}

#[test]
fn the_lifecycle_tick_tracks_gait_steps_and_splines() {
    let gait = gait();
    let steps = ok(MinJerkSteps::new(Vec2::zeros(), &STEPS));
    let t: Vec<f64> = (0..=20).map(|k| 0.1 * k as f64).collect();
    let hip: Vec<f64> = t.iter().map(|&s| 0.3 * (std::f64::consts::PI * s).sin()).collect();
    let knee: Vec<f64> = t.iter().map(|&s| 0.4 + 0.3 * (std::f64::consts::PI * s).sin()).collect();
    let (mut m_hip, mut m_knee, mut scratch) = (vec![0.0; t.len()], vec![0.0; t.len()], vec![0.0; 4 * t.len()]);
    ok(spline_second_derivatives(&t, &hip, SplineEnd::Natural, &mut m_hip, &mut scratch));
    ok(spline_second_derivatives(&t, &knee, SplineEnd::Natural, &mut m_knee, &mut scratch));
    let spline = ok(CubicSpline::new(&t, [&hip, &knee], [&m_hip, &m_knee], SplineEnd::Natural));
    for (name, e) in
        [("gait", closed_loop(gait, 1.5)), ("steps", closed_loop(steps, 2.0)), ("spline", closed_loop(spline, 1.5))]
    {
        assert!(e.norm() < 1e-3, "{name}: final error {e:?} rad");
    }
}

#[test]
fn model_and_plant_entry_points_give_their_numbers() {
    let m = model();
    let (x, u) = (Vec4::new(0.3, 0.8, 0.6, -1.1), Vec2::new(12.0, -4.0));
    let f = ok(dynamics(&m, &x, &u));
    assert_eq!((f[0], f[2]), (x[1], x[3]), "the kinematic rows of f + g u");
    // The Jacobian's acceleration rows against a central difference of the dynamics.
    let lin = ok(jacobians(&m, &x, &u));
    for j in 0..4 {
        let h = 1e-6;
        let mut dx = Vec4::zeros();
        dx[j] = h;
        let fd = (ok(dynamics(&m, &(x + dx), &u)) - ok(dynamics(&m, &(x - dx), &u))) / (2.0 * h);
        assert!((fd - lin.a.column(j)).norm() < 1e-6 * (1.0 + fd.norm()), "column {j}");
    }
    let next = ok(plant_step(&m, &x, &u, &Vec2::zeros()));
    assert!((next - x - f * DT).norm() < 1e-3 * DT * f.norm(), "one step moves by f dt to first order");
    assert_eq!(dynamics(&m, &Vec4::new(f64::NAN, 0.0, 0.0, 0.0), &u), Err(ModelError::NonFinite));
}

#[test]
fn riccati_entry_points_solve_and_refuse() {
    let m = model();
    let lin = ok(jacobians(&m, &Vec4::new(0.3, 0.8, 0.6, -1.1), &Vec2::new(12.0, -4.0)));
    let s = ok(riccati::hinf_weight(&lin.b, 0.01, 5.0, &Mat4::identity()));
    let q = Mat4::identity();
    let settings = RiccatiSettings::default();
    let (p, report) = ok(riccati_cold(&lin.a, &s, &q, &settings));
    assert!(report.residual < 1e-13, "cold residual {:e}", report.residual);
    let (p_warm, warm) = ok(riccati_warm(&lin.a, &s, &q, &(p * (1.0 + 1e-6)), &settings));
    assert!((p_warm - p).norm() < 1e-12 * p.norm(), "warm and cold agree");
    assert!(warm.newton_steps >= 1);
    let bad = Mat4::from_element(f64::NAN);
    assert!(matches!(riccati_cold(&bad, &s, &q, &settings), Err(RiccatiError::NonFiniteInput)));
    // ρ far below ρ_min: no positive definite stabilizing solution, a typed error either way.
    let tight = ok(riccati::hinf_weight(&lin.b, 0.01, 0.05, &Mat4::identity()));
    assert!(riccati_cold(&lin.a, &tight, &q, &settings).is_err());
}

#[test]
fn filter_and_controllers_give_finite_numbers() {
    let m = model();
    let x = Vec4::new(0.3, 0.8, 0.6, -1.1);
    let mut filter = ok(HinfKalmanFilter::new(m, DT, 2, filter_settings(), x, Mat4::identity() * 1e-4));
    let estimate = filter_update(&mut filter, &Vec2::new(x[0], x[2]), &Vec2::zeros());
    assert!((estimate[0] - x[0]).abs() < 1e-3 && (estimate[2] - x[2]).abs() < 1e-3, "{estimate:?}");

    let reference = RefPoint { q: Vec2::new(0.3, 0.6), dq: Vec2::new(0.8, -1.1), ddq: Vec2::zeros() };
    let mut hinf = ok(HinfController::new(m, HinfSettings::default()));
    let u = hinf_update(&mut hinf, &x, &reference);
    // On the reference the H∞ law is its feedforward, the inverse dynamics of the reference.
    let tau_d = m.inverse_dynamics(&reference.q, &reference.dq, &reference.ddq);
    assert!((u.torque - tau_d).norm() < 1e-9 * tau_d.norm(), "{:?} vs {tau_d:?}", u.torque);
    let mut safe = ok(Safe::new(ok(HinfController::new(m, HinfSettings::default())), m, SafetySettings::default()));
    let nan = safe_hinf_update(&mut safe, &Vec4::from_element(f64::NAN), &reference);
    assert!(nan.torque.iter().all(|v| v.is_finite()), "a NaN estimate gives a finite torque");

    let limit = TorqueLimit(Vec2::new(150.0, 100.0));
    let (kp, kd) = (Vec2::new(400.0, 300.0), Vec2::new(40.0, 30.0));
    let mut pd = PdGravity { model: m, kp, kd, limit };
    let mut ct = ComputedTorque { model: m, kp, kd, limit };
    let mut smc = SlidingMode {
        model: m,
        lambda: Vec2::new(20.0, 20.0),
        gain: Vec2::new(50.0, 50.0),
        boundary: Vec2::new(0.5, 0.5),
        limit,
    };
    let mut lqr = ok(LqrOnce::new(m, &Mat4::identity(), 0.01, &x, &Vec2::zeros(), true, limit));
    for (k, c) in baseline_updates(&mut pd, &mut ct, &mut smc, &mut lqr, &x, &reference).iter().enumerate() {
        assert!(c.torque.iter().all(|v| v.is_finite() && v.abs() <= 150.0), "baseline {k}: {:?}", c.torque);
    }
}
