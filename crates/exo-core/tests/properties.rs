//! Property tests (proptest) of the core's contract on random finite and non-finite inputs:
//! nothing panics, the status says what happened, and every success is a correct result.
//!
//! - Riccati: random H∞ data → `Ok` has a finite symmetric positive definite P, residual ≤ the
//!   requested 1e-10 (recomputed here independently), A − SP Hurwitz (checked with nalgebra's
//!   Schur), the same bits from the dynamic entry and the same P from a warm start (to the
//!   first-order forward-error bound); any NaN/±∞
//!   → `NonFiniteInput`; r ≤ 0 or ρ ≤ 0 → `InvalidArgument`; arbitrary bit patterns → no panic
//!   and a consistent status.
//! - Model: physical-range inputs → finite dynamics and Jacobians, M ≻ 0; any input → no panic,
//!   non-finite → `NonFinite`; random parameters → accepted exactly when valid.
//! - Controller, baselines, safety layer and filter: any sequence of inputs, finite or not →
//!   finite outputs within the torque limits (and the rate limit unless a fault is latched).
//!
//! Case counts are set per block (`ProptestConfig::with_cases`) to keep each test at a few
//! seconds or less in release mode.

use exo_core::baselines::{ComputedTorque, PdGravity, SlidingMode, TorqueLimit};
use exo_core::control::{ControlStatus, JointController, RefPoint, StateEstimator};
use exo_core::filter::{FilterSettings, HinfKalmanFilter};
use exo_core::hinf::{HinfController, HinfSettings};
use exo_core::model::{join, split};
use exo_core::riccati::{self, hinf_weight, RiccatiError, RiccatiSettings};
use exo_core::safety::{Safe, SafetySettings};
use exo_core::types::{Mat2, Mat4, Mat4x2, Vec2, Vec4};
use exo_core::{ExoParams, Exoskeleton, ModelError};
use proptest::prelude::*;

fn leg() -> Exoskeleton {
    match Exoskeleton::new(ExoParams::adult_default()) {
        Ok(m) => m,
        Err(e) => unreachable!("{e}"),
    }
}

fn mat4(range: core::ops::Range<f64>) -> impl Strategy<Value = Mat4> {
    prop::array::uniform16(range).prop_map(|a| Mat4::from_column_slice(&a))
}

fn mat4x2(range: core::ops::Range<f64>) -> impl Strategy<Value = Mat4x2> {
    prop::array::uniform8(range).prop_map(|a| Mat4x2::from_column_slice(&a))
}

/// A value that is NaN, +∞ or −∞.
fn special() -> impl Strategy<Value = f64> {
    prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY)]
}

/// Mostly moderate values, sometimes huge, tiny or non-finite.
fn wild() -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => -5.0..5.0f64,
        1 => -1e8..1e8f64,
        1 => special(),
        1 => any::<f64>(),
    ]
}

fn wild4() -> impl Strategy<Value = Vec4> {
    prop::array::uniform4(wild()).prop_map(|a| Vec4::from_column_slice(&a))
}

fn wild2() -> impl Strategy<Value = Vec2> {
    prop::array::uniform2(wild()).prop_map(|a| Vec2::from_column_slice(&a))
}

fn finite<const R: usize, const C: usize>(m: &nalgebra::SMatrix<f64, R, C>) -> bool {
    m.iter().all(|v| v.is_finite())
}

/// ‖AᵀP + PA + Q − PSP‖_F / ‖ |Q| + |Aᵀ||P| + |P||A| + |P||S||P| ‖_F, as the solver documents it.
fn relative_residual(a: &Mat4, s: &Mat4, q: &Mat4, p: &Mat4) -> f64 {
    let r = a.transpose() * p + p * a + q - p * s * p;
    let (aa, pa, sa) = (a.abs(), p.abs(), s.abs());
    r.norm() / (q.abs() + aa.transpose() * pa + pa * aa + pa * sa * pa).norm().max(f64::MIN_POSITIVE)
}

fn max_real_eigenvalue(m: &Mat4) -> f64 {
    match nalgebra::Schur::try_new(*m, f64::EPSILON, 100_000) {
        Some(s) => s.complex_eigenvalues().iter().fold(f64::NEG_INFINITY, |acc, z| acc.max(z.re)),
        None => f64::NAN,
    }
}

/// The first-order forward-error scale of P for the Riccati equation, relative to ‖P‖:
/// ‖L⁻¹‖₂ · ‖ |Q| + |Aᵀ||P| + |P||A| + |P||S||P| ‖_F / ‖P‖_F, with L(X) = FᵀX + XF the
/// closed-loop Lyapunov operator (F = A − SP, ‖L⁻¹‖₂ = 1/σ_min(I ⊗ Fᵀ + Fᵀ ⊗ I)): a residual
/// perturbation of a few ε in the componentwise sense moves P by up to ε times this. κ(P) alone
/// underestimates it for a strongly non-normal F (proptest found ‖F‖ = 1.6e4 with
/// eigenvalues −6…−10: ‖L⁻¹‖ = 6.7e4, and two P with exact residuals 2e-9 and 3e-9 that
/// differ by 4e-9 relative).
fn forward_error_scale(a: &Mat4, s: &Mat4, q: &Mat4, p: &Mat4) -> f64 {
    let f = a - s * p;
    let kron =
        |x: &Mat4, y: &Mat4| nalgebra::SMatrix::<f64, 16, 16>::from_fn(|i, j| x[(i / 4, j / 4)] * y[(i % 4, j % 4)]);
    let l = kron(&Mat4::identity(), &f.transpose()) + kron(&f.transpose(), &Mat4::identity());
    let sigma_min = l.singular_values().min();
    let (aa, pa, sa) = (a.abs(), p.abs(), s.abs());
    let scale = (q.abs() + aa.transpose() * pa + pa * aa + pa * sa * pa).norm();
    scale / (sigma_min * p.norm())
}

/// The solver settings of the properties: the residual bound tightened to 1e-10.
fn tight() -> RiccatiSettings {
    RiccatiSettings { max_residual: 1e-10, ..RiccatiSettings::default() }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(4096))]

    #[test]
    fn riccati_ok_means_a_correct_stabilizing_solution(
        a in mat4(-10.0..10.0),
        c in mat4(-3.0..3.0),
        b in mat4x2(-3.0..3.0),
        r in 1e-2..10.0f64,
        rho in 0.1..100.0f64,
    ) {
        let q = c.transpose() * c + Mat4::identity() * 1e-3;
        let l = Mat4::identity();
        let settings = tight();
        let Ok(s) = hinf_weight(&b, r, rho, &l) else { unreachable!("finite weights") };
        match riccati::solve_hinf(&a, &b, &q, r, rho, &l, None, &settings) {
            Ok(sol) => {
                let p = sol.p;
                prop_assert!(finite(&p));
                prop_assert!((p - p.transpose()).abs().max() <= 1e-12 * p.abs().max());
                prop_assert!(sol.report.residual <= 1e-10, "{:e}", sol.report.residual);
                let residual = relative_residual(&a, &s, &q, &p);
                prop_assert!(residual <= 2e-10, "recomputed residual {residual:e}");
                prop_assert!(sol.report.min_eig_p > 0.0 && sol.report.max_real_closed_loop < 0.0);
                let worst = max_real_eigenvalue(&(a - s * p));
                prop_assert!(worst < 1e-9 * (a - s * p).norm(), "A - SP: max Re = {worst:e}");
                // The dynamic entry runs the same engine: the same bits.
                let mut p_dyn = [0.0; 16];
                let dynamic = riccati::solve_dyn(4, a.as_slice(), s.as_slice(), q.as_slice(), None, &mut p_dyn, &settings);
                prop_assert!(dynamic.is_ok());
                prop_assert!(p.as_slice().iter().zip(&p_dyn).all(|(x, y)| x.to_bits() == y.to_bits()));
                // Warm-started from a perturbed P: the same (unique) stabilizing solution, to
                // the accuracy its conditioning allows (both have residuals at rounding level;
                // the forward error grows with κ(P), found up to 1e7 here).
                let warm = p * (1.0 + 1e-3) + Mat4::identity() * (1e-6 * p.abs().max());
                match riccati::solve_warm(&a, &s, &q, &warm, &settings) {
                    Ok(w) => {
                        prop_assert!(w.report.residual <= 1e-10 && w.report.max_real_closed_loop < 0.0);
                        let kappa = sol.report.max_eig_p / sol.report.min_eig_p;
                        let sensitivity = forward_error_scale(&a, &s, &q, &p);
                        let diff = (w.p - p).abs().max() / p.abs().max();
                        prop_assert!(
                            diff <= (1e-12 * kappa.max(1e3)).max(1e-15 * sensitivity),
                            "warm P differs by {diff:e} (kappa {kappa:e}, sensitivity {sensitivity:e}, {:?})",
                            w.report.path
                        );
                    }
                    Err(e) => prop_assert!(false, "cold Ok but warm {e:?}"),
                }
            }
            Err(e) => prop_assert!(
                !matches!(e, RiccatiError::NonFiniteInput | RiccatiError::InvalidArgument { .. }),
                "finite, valid data refused with {e:?}"
            ),
        }
    }

    #[test]
    fn riccati_non_finite_data_is_refused_with_its_status(
        a in mat4(-10.0..10.0),
        c in mat4(-3.0..3.0),
        b in mat4x2(-3.0..3.0),
        which in 0usize..3,
        index in 0usize..16,
        bad in special(),
    ) {
        let q = c.transpose() * c;
        let Ok(s) = hinf_weight(&b, 0.1, 10.0, &Mat4::identity()) else { unreachable!() };
        let mut m = [a, s, q];
        m[which][index] = bad;
        let [a, s, q] = m;
        let settings = RiccatiSettings::default();
        prop_assert_eq!(riccati::solve(&a, &s, &q, &settings).err(), Some(RiccatiError::NonFiniteInput));
        prop_assert_eq!(riccati::solve_warm(&a, &s, &q, &Mat4::identity(), &settings).err(), Some(RiccatiError::NonFiniteInput));
        let mut p = [0.0; 16];
        prop_assert_eq!(
            riccati::solve_dyn(4, a.as_slice(), s.as_slice(), q.as_slice(), None, &mut p, &settings).err(),
            Some(RiccatiError::NonFiniteInput)
        );
    }

    #[test]
    fn riccati_weights_are_checked(
        a in mat4(-10.0..10.0),
        b in mat4x2(-3.0..3.0),
        index in 0usize..8,
        bad in special(),
        r in -10.0..=0.0f64,
        rho in -10.0..=0.0f64,
    ) {
        let (q, l, settings) = (Mat4::identity(), Mat4::identity(), RiccatiSettings::default());
        let solve = |b: &Mat4x2, r: f64, rho: f64, l: &Mat4| riccati::solve_hinf(&a, b, &q, r, rho, l, None, &settings).err();
        let mut b_bad = b;
        b_bad[index] = bad;
        prop_assert_eq!(solve(&b_bad, 0.1, 10.0, &l), Some(RiccatiError::NonFiniteInput));
        let mut l_bad = l;
        l_bad[index] = bad;
        prop_assert_eq!(solve(&b, 0.1, 10.0, &l_bad), Some(RiccatiError::NonFiniteInput));
        prop_assert_eq!(solve(&b, bad, 10.0, &l), Some(RiccatiError::NonFiniteInput));
        prop_assert_eq!(solve(&b, 0.1, bad, &l), Some(RiccatiError::NonFiniteInput));
        let invalid = |e: Option<RiccatiError>| matches!(e, Some(RiccatiError::InvalidArgument { .. }));
        prop_assert!(invalid(solve(&b, r, 10.0, &l)), "r = {}", r);
        prop_assert!(invalid(solve(&b, 0.1, rho, &l)), "rho = {}", rho);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2048))]

    #[test]
    fn riccati_arbitrary_bits_never_panic(
        a in prop::array::uniform16(any::<f64>()),
        s in prop::array::uniform16(wild()),
        q in prop::array::uniform16(wild()),
    ) {
        let (a, s, q) = (Mat4::from_column_slice(&a), Mat4::from_column_slice(&s), Mat4::from_column_slice(&q));
        let s = (s + s.transpose()) * 0.5;
        let q = (q + q.transpose()) * 0.5;
        let data_finite = finite(&a) && finite(&s) && finite(&q);
        for settings in [RiccatiSettings::default(), RiccatiSettings { spectra: false, ..RiccatiSettings::care() }] {
            match riccati::solve(&a, &s, &q, &settings) {
                Ok(sol) => {
                    prop_assert!(data_finite && finite(&sol.p));
                    prop_assert!(sol.report.residual <= settings.max_residual);
                }
                Err(RiccatiError::NonFiniteInput) => prop_assert!(!data_finite),
                Err(RiccatiError::InvalidArgument { what }) => prop_assert!(false, "InvalidArgument {what}"),
                Err(_) => prop_assert!(data_finite),
            }
        }
    }

    #[test]
    fn model_is_finite_on_physical_inputs(
        q in prop::array::uniform2(-50.0..50.0f64),
        dq in prop::array::uniform2(-100.0..100.0f64),
        u in prop::array::uniform2(-1e4..1e4f64),
    ) {
        let m = leg();
        let (q, dq, u) = (Vec2::from(q), Vec2::from(dq), Vec2::from(u));
        let x = join(&q, &dq);
        let mass = m.mass_matrix(&q);
        prop_assert!(mass[(0, 0)] > 0.0 && mass.determinant() > 0.0 && mass[(0, 1)] == mass[(1, 0)]);
        let Ok(xdot) = m.dynamics(&x, &u) else { return Err(TestCaseError::fail("dynamics refused")) };
        prop_assert!(finite(&xdot));
        let Ok(lin) = m.jacobians(&x, &u) else { return Err(TestCaseError::fail("jacobians refused")) };
        prop_assert!(finite(&lin.a) && finite(&lin.b));
        let ddq = Vec2::new(xdot[1], xdot[3]);
        let tau = m.inverse_dynamics(&q, &dq, &ddq);
        prop_assert!((tau - u).norm() <= 1e-9 * (1.0 + u.norm() + m.coriolis(&q, &dq).norm()));
    }

    #[test]
    fn model_never_panics_and_refuses_non_finite_input(x in wild4(), u in wild2()) {
        let m = leg();
        let input_finite = finite(&x) && finite(&u);
        for result in [m.dynamics(&x, &u).map(|_| ()), m.jacobians(&x, &u).map(|_| ())] {
            match result {
                Err(ModelError::NonFinite) => {}
                Err(e) => prop_assert!(false, "{e:?}"),
                Ok(()) => prop_assert!(input_finite),
            }
            if !input_finite {
                prop_assert_eq!(result, Err(ModelError::NonFinite));
            }
        }
        // The plant step (what the simulator and the filter use) never returns a non-finite state.
        if let Ok(next) = exo_core::plant::step(&m, &x, &u, &Vec2::zeros(), 1e-3, 2) {
            prop_assert!(finite(&next));
        }
    }

    #[test]
    fn parameters_are_accepted_exactly_when_valid(p in prop::array::uniform9(wild())) {
        let [m1, m2, l1, l2, d1, d2, i1, i2, g] = p;
        let valid = p.iter().all(|v| v.is_finite())
            && m1 > 0.0 && m2 > 0.0 && l1 > 0.0 && l2 > 0.0 && d1 > 0.0 && d1 <= l1 && d2 > 0.0
            && i1 > 0.0 && i2 > 0.0 && g >= 0.0;
        let result = ExoParams::new(m1, m2, l1, l2, d1, d2, i1, i2, g);
        prop_assert_eq!(result.is_ok(), valid);
        if let Ok(params) = result {
            prop_assert!(Exoskeleton::new(params).is_ok());
        }
    }
}

/// One controller step's input: the estimate and the reference.
fn step_input() -> impl Strategy<Value = (Vec4, RefPoint)> {
    (wild4(), wild2(), wild2(), wild2()).prop_map(|(x, q, dq, ddq)| (x, RefPoint { q, dq, ddq }))
}

const LIMIT: Vec2 = Vec2::new(150.0, 100.0);

fn within_limit(u: &Vec2) -> bool {
    finite(u) && u[0].abs() <= LIMIT[0] && u[1].abs() <= LIMIT[1]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn controllers_output_finite_limited_torques_for_any_inputs(
        steps in prop::collection::vec(step_input(), 1..24),
        missing in prop::collection::vec(any::<bool>(), 24),
    ) {
        let m = leg();
        let settings = HinfSettings { torque_limit: LIMIT, ..HinfSettings::default() };
        let Ok(hinf) = HinfController::new(m, settings) else { unreachable!("default design") };
        let limit = TorqueLimit(LIMIT);
        let gains = Vec2::new(100.0, 50.0);
        let mut controllers: Vec<Box<dyn JointController>> = vec![
            Box::new(hinf.clone()),
            Box::new(PdGravity { model: m, kp: gains, kd: gains, limit }),
            Box::new(ComputedTorque { model: m, kp: gains, kd: gains, limit }),
            Box::new(SlidingMode { model: m, lambda: gains, gain: gains, boundary: Vec2::new(0.1, 0.1), limit }),
        ];
        for c in &mut controllers {
            c.reset(&Vec4::zeros());
            for (x, r) in &steps {
                let cmd = c.update(x, r);
                prop_assert!(within_limit(&cmd.torque), "{:?} from x = {x:?}", cmd.torque);
            }
        }
        // The safety layer around the H∞ controller: limits, and the rate limit unless faulted.
        let Ok(mut safe) = Safe::new(hinf, m, SafetySettings::default()) else { unreachable!() };
        safe.reset(&Vec4::zeros());
        let step = SafetySettings::default().torque_rate_limit * SafetySettings::default().dt;
        let mut last = Vec2::zeros();
        for ((x, r), gone) in steps.iter().zip(&missing) {
            safe.measurement(!gone);
            let cmd = safe.update(x, r);
            prop_assert!(within_limit(&cmd.torque));
            if cmd.status != ControlStatus::Faulted {
                let d = (cmd.torque - last).abs();
                prop_assert!(d[0] <= step[0] * (1.0 + 1e-12) && d[1] <= step[1] * (1.0 + 1e-12));
            } else {
                prop_assert!(!safe.faults().is_empty());
            }
            last = cmd.torque;
        }
    }

    #[test]
    fn filter_estimate_stays_finite_for_any_measurements(
        inputs in prop::collection::vec((wild2(), wild2()), 1..32),
    ) {
        let settings = FilterSettings { theta: 1e-3, ..FilterSettings::new(Mat4::identity() * 1e-6, Mat2::identity() * 1e-4) };
        let Ok(mut f) = HinfKalmanFilter::new(leg(), 1e-3, 2, settings, Vec4::zeros(), Mat4::identity() * 1e-3) else {
            unreachable!()
        };
        for (y, u) in &inputs {
            let x = StateEstimator::update(&mut f, y, u);
            prop_assert!(finite(&x) && finite(f.core().p()), "{x:?} after y = {y:?}, u = {u:?}");
            let (q, _) = split(&x);
            prop_assert!(finite(&q));
        }
    }
}

/// The first property is not vacuous: most of its random H∞ problems are solvable (so the
/// checks on `Ok` run), and some are not (so the refusals run too).
#[test]
fn the_random_riccati_problems_are_mostly_solvable() {
    use proptest::strategy::ValueTree;
    use proptest::test_runner::TestRunner;
    let mut runner = TestRunner::deterministic();
    let strategy = (mat4(-10.0..10.0), mat4(-3.0..3.0), mat4x2(-3.0..3.0), 1e-2..10.0f64, 0.1..100.0f64);
    let mut ok = 0;
    for _ in 0..1000 {
        let Ok(tree) = strategy.new_tree(&mut runner) else { unreachable!() };
        let (a, c, b, r, rho) = tree.current();
        let q = c.transpose() * c + Mat4::identity() * 1e-3;
        ok += usize::from(riccati::solve_hinf(&a, &b, &q, r, rho, &Mat4::identity(), None, &tight()).is_ok());
    }
    assert!((500..1000).contains(&ok), "{ok} of 1000 solvable");
}
