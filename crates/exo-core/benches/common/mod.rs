//! The problems the benchmarks and `examples/instruction_count.rs` share: the Riccati
//! equation at a gait state, and the control tick's model, reference and settings.

// Each benchmark binary uses a part of this module; a failing set-up should stop loudly.
#![allow(dead_code, clippy::expect_used)]

use exo_core::filter::{FilterSettings, DEFAULT_SUBSTEPS};
use exo_core::hinf::HinfSettings;
use exo_core::lifecycle::LifecycleSettings;
use exo_core::riccati::{self, RiccatiSettings};
use exo_core::types::{Mat2, Mat4, Vec2, Vec4};
use exo_core::{ExoParams, Exoskeleton};

/// (A, S, Q) at the state x of a gait-like trajectory, the previous sample's P (1 ms earlier)
/// and the extrapolation 2P(t − 1 ms) − P(t − 2 ms).
pub fn riccati_problem() -> (Mat4, Mat4, Mat4, Mat4, Mat4) {
    let Ok(model) = Exoskeleton::new(ExoParams::adult_default()) else { unreachable!("default parameters") };
    let q = Mat4::from_diagonal(&Vec4::new(100.0, 1.0, 100.0, 1.0));
    let l = Mat4::identity();
    let state = |t: f64| {
        let w = 2.0 * core::f64::consts::PI;
        Vec4::new(0.4 * (w * t).sin(), 0.4 * w * (w * t).cos(), 0.6 * (1.0 - (w * t).cos()), 0.6 * w * (w * t).sin())
    };
    let lin = |x: Vec4| {
        let Ok(lin) = model.jacobians(&x, &Vec2::new(5.0, -2.0)) else { unreachable!("finite state") };
        let Ok(s) = riccati::hinf_weight(&lin.b, 0.01, 5.0, &l) else { unreachable!("valid weight") };
        (lin.a, s)
    };
    let solve_at = |t: f64| {
        let (a, s) = lin(state(t));
        let Ok(sol) = riccati::solve(&a, &s, &q, &RiccatiSettings::default()) else { unreachable!("solvable") };
        sol.p
    };
    let (p_before, p_prev) = (solve_at(0.298), solve_at(0.299));
    let (a, s) = lin(state(0.300));
    (a, s, q, p_prev, p_prev * 2.0 - p_before)
}

/// The control period: 1 kHz.
pub const DT: f64 = 1e-3;

pub fn model() -> Exoskeleton {
    Exoskeleton::new(ExoParams::adult_default()).expect("default parameters")
}

pub fn filter_settings() -> FilterSettings {
    FilterSettings {
        theta: 1e-3,
        ..FilterSettings::new(Mat4::from_diagonal(&Vec4::new(1e-10, 1e-5, 1e-10, 1e-5)), Mat2::identity() * 1e-6)
    }
}

pub fn controller_settings() -> HinfSettings {
    HinfSettings { rho: 8.0, ..HinfSettings::default() }
}

/// The cold path as the controller meets it: the warm start rejected (no Newton result can
/// reach a residual of 0), then the ordered Schur method.
pub fn cold_controller_settings() -> HinfSettings {
    let warm = controller_settings();
    HinfSettings {
        riccati: exo_core::riccati::RiccatiSettings { warm_tol: 0.0, max_newton_steps: 1, ..warm.riccati },
        ..warm
    }
}

/// The lifecycle settings of the tick benchmarks around `controller`.
pub fn lifecycle_settings(controller: HinfSettings) -> LifecycleSettings {
    LifecycleSettings {
        update_rate_hz: 1.0 / DT,
        controller,
        filter: filter_settings(),
        filter_substeps: DEFAULT_SUBSTEPS,
        filter_p0: Mat4::identity() * 1e-4,
    }
}
