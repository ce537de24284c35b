//! The H∞ Kalman filter of the paper's section 5 (Simon, *Optimal State Estimation*, 2006,
//! ch. 11), for x(k+1) = F x(k) + G u(k) + w, y(k) = H x(k) + v, with bound θ ≥ 0 and weight W:
//!
//! - measurement update: D = [I − θ W P⁻ + Hᵀ R⁻¹ H P⁻]⁻¹, K = P⁻ D Hᵀ R⁻¹,
//!   x̂ = x̂⁻ + K (y − H x̂⁻), and the posterior P = P⁻ D (symmetric: P = (P⁻⁻¹ − θW + HᵀR⁻¹H)⁻¹,
//!   evaluated as MᵀM from the Cholesky factors of the existence check below, M = L_N⁻¹Lᵀ);
//! - time update: x̂⁻(k+1) = F x̂(k) + G u(k) (the estimate, not the true state: the printed
//!   eq. 71 is wrong), P⁻(k+1) = F P⁻ D Fᵀ + Q = F P Fᵀ + Q.
//!
//! The existence condition P⁻⁻¹ − θW + HᵀR⁻¹H ≻ 0 is checked at every measurement update with
//! θ > 0, by Cholesky factors: with P⁻ = LLᵀ it is congruent to I − θ LᵀWL + LᵀHᵀR⁻¹HL. When it
//! fails (or P⁻ is not positive definite) that update uses θ = 0, the ordinary Kalman update,
//! which always exists, and the fallback counter is incremented. θ = 0 is the Kalman filter
//! (no check needed: the condition then holds for any P⁻ ≻ 0).
//!
//! [`LinearHinfFilter`] is the recursion on a given (F, G, H); [`HinfKalmanFilter`] runs the same
//! core on the exoskeleton, propagating the estimate through the nonlinear model and F = e^{A dt}
//! of the linearization at (x̂, u). No allocation, no panic.

use core::fmt;

use nalgebra::linalg::{Cholesky, SymmetricEigen};
use nalgebra::SMatrix;

use crate::control::{EstimatorStatus, StateEstimator};
use crate::model::{Exoskeleton, ModelError};
use crate::params::ParamError;
use crate::plant;
use crate::types::{Mat2, Mat4, Mat4x2, Vec2, Vec4};

/// The measurement matrix H (2×4).
pub type Mat2x4 = SMatrix<f64, 2, 4>;

/// Tolerance of the symmetry and semidefiniteness checks, relative to the largest entry.
const SYMMETRY_TOL: f64 = 1e-12;

/// Filter settings. `Q`, `W` must be symmetric positive semidefinite, `R` symmetric positive
/// definite, θ ≥ 0; symmetry is checked to 1e-12 of the largest entry and the symmetric part
/// is used.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FilterSettings {
    /// Process noise covariance Q.
    pub q: Mat4,
    /// Measurement noise covariance R.
    pub r: Mat2,
    /// Bound θ ≥ 0 (0: the Kalman filter).
    pub theta: f64,
    /// Estimation-error weight W = Lzᵀ S Lz (the paper's W(k)). Default I4.
    pub w: Mat4,
    /// Measurement matrix H. Default: y = [x1, x3] = [θ1, θ2].
    pub h: Mat2x4,
}

impl FilterSettings {
    /// Settings with the defaults θ = 0, W = I4 and H picking θ1 and θ2.
    pub fn new(q: Mat4, r: Mat2) -> Self {
        Self { q, r, theta: 0.0, w: Mat4::identity(), h: angle_measurement() }
    }

    /// Checks the ranges and returns the settings with the symmetric parts of Q, R and W.
    pub fn validated(&self) -> Result<Self, ParamError> {
        if !(self.theta.is_finite() && self.theta >= 0.0) {
            return Err(ParamError { field: "theta", value: self.theta, allowed: "finite and >= 0" });
        }
        if let Some(bad) = self.h.iter().find(|v| !v.is_finite()) {
            return Err(ParamError { field: "H", value: *bad, allowed: "finite" });
        }
        Ok(Self { q: psd(&self.q, "Q")?, r: pd2(&self.r, "R")?, theta: self.theta, w: psd(&self.w, "W")?, h: self.h })
    }
}

/// H = [[1, 0, 0, 0], [0, 0, 1, 0]]: the joint angles θ1 = x1 and θ2 = x3.
pub fn angle_measurement() -> Mat2x4 {
    Mat2x4::new(1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0)
}

/// max |m_ij|, by compare and select ([`crate::float::running_max`]; nalgebra's `max()` folds
/// with `f64::max`, whose vectorized reduction LLVM 22 miscompiles with AVX).
fn largest_abs<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> f64 {
    m.iter().fold(0.0, |acc, v| crate::float::running_max(acc, v.abs()))
}

/// The symmetric part of a finite, symmetric (to [`SYMMETRY_TOL`]) matrix.
fn symmetric<const N: usize>(m: &SMatrix<f64, N, N>, field: &'static str) -> Result<SMatrix<f64, N, N>, ParamError> {
    if let Some(bad) = m.iter().find(|v| !v.is_finite()) {
        return Err(ParamError { field, value: *bad, allowed: "finite" });
    }
    let asymmetry = largest_abs(&(m - m.transpose()));
    if asymmetry > SYMMETRY_TOL * largest_abs(m) {
        return Err(ParamError { field, value: asymmetry, allowed: "symmetric (the value is max |M - M^T|)" });
    }
    Ok((m + m.transpose()) * 0.5)
}

/// A symmetric positive semidefinite 4×4 matrix: smallest eigenvalue ≥ −1e-12 of the largest
/// entry.
pub(crate) fn psd(m: &Mat4, field: &'static str) -> Result<Mat4, ParamError> {
    let s = symmetric(m, field)?;
    let allowed = "symmetric positive semidefinite (the value is the smallest eigenvalue)";
    let lowest = SymmetricEigen::try_new(s, f64::EPSILON, 1000)
        .map_or(f64::NAN, |e| e.eigenvalues.iter().copied().fold(f64::INFINITY, crate::float::running_min));
    if lowest >= -SYMMETRY_TOL * largest_abs(&s) {
        Ok(s)
    } else {
        Err(ParamError { field, value: lowest, allowed })
    }
}

/// A symmetric positive definite 2×2 matrix (both eigenvalues > 0).
fn pd2(m: &Mat2, field: &'static str) -> Result<Mat2, ParamError> {
    let s = symmetric(m, field)?;
    let (mean, det) = (0.5 * (s[(0, 0)] + s[(1, 1)]), s.determinant());
    let lowest = mean - crate::float::sqrt((mean * mean - det).max(0.0));
    if lowest > 0.0 && Cholesky::new(s).is_some() {
        Ok(s)
    } else {
        Err(ParamError {
            field,
            value: lowest,
            allowed: "symmetric positive definite (the value is the smallest eigenvalue)",
        })
    }
}

/// Why a filter step was refused. The filter's estimate and covariance are left unchanged.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FilterError {
    /// The measurement y has a NaN or infinite entry.
    NonFiniteMeasurement,
    /// A torque or a transition matrix has a NaN or infinite entry.
    NonFiniteInput,
    /// The nonlinear model refused the estimate (see [`ModelError`]).
    Model(ModelError),
    /// D could not be formed or the update produced non-finite numbers.
    Numerical,
}

impl fmt::Display for FilterError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NonFiniteMeasurement => {
                write!(f, "the measurement is not finite; the prediction was kept")
            }
            Self::NonFiniteInput => write!(f, "the torque or the transition matrix is not finite"),
            Self::Model(e) => write!(f, "the time update failed: {e}"),
            Self::Numerical => write!(f, "the measurement update is numerically singular"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for FilterError {}

/// Which measurement update was applied.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum UpdateKind {
    /// The H∞ update with the configured θ.
    Nominal,
    /// The existence condition failed: the update used θ = 0 (counted in `fallbacks`).
    Fallback,
}

fn finite<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> bool {
    m.iter().all(|v| v.is_finite())
}

/// The H∞ filter recursion on a linear model. Holds one estimate x and covariance P, the prior
/// after [`predict`](Self::predict) and the posterior after [`update`](Self::update), as in
/// filterpy's `KalmanFilter`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinearHinfFilter {
    settings: FilterSettings,
    /// HᵀR⁻¹ and the information of one measurement HᵀR⁻¹H, fixed with the settings.
    ht_rinv: Mat4x2,
    information: Mat4,
    x: Vec4,
    p: Mat4,
    p0: Mat4,
    fallbacks: u64,
}

impl LinearHinfFilter {
    /// Validates the settings and the initial covariance `p0` (symmetric positive
    /// semidefinite) and starts from (x0, p0).
    pub fn new(settings: FilterSettings, x0: Vec4, p0: Mat4) -> Result<Self, ParamError> {
        let settings = settings.validated()?;
        let p0 = psd(&p0, "P0")?;
        if let Some(bad) = x0.iter().find(|v| !v.is_finite()) {
            return Err(ParamError { field: "x0", value: *bad, allowed: "finite" });
        }
        // R is positive definite, so the inverse exists; the guard keeps the code panic-free.
        let r_inv = settings.r.try_inverse().ok_or(ParamError {
            field: "R",
            value: settings.r.determinant(),
            allowed: "invertible",
        })?;
        let ht_rinv = settings.h.transpose() * r_inv;
        Ok(Self { settings, ht_rinv, information: ht_rinv * settings.h, x: x0, p: p0, p0, fallbacks: 0 })
    }

    pub fn settings(&self) -> &FilterSettings {
        &self.settings
    }

    /// The current estimate (prior after `predict`, posterior after `update`).
    pub fn x(&self) -> &Vec4 {
        &self.x
    }

    /// The current covariance (P⁻ after `predict`, P = P⁻D after `update`).
    pub fn p(&self) -> &Mat4 {
        &self.p
    }

    /// The initial covariance, which `reset` restores.
    pub fn p0(&self) -> &Mat4 {
        &self.p0
    }

    /// Measurement updates that fell back to θ = 0 since construction or the last reset.
    pub fn fallbacks(&self) -> u64 {
        self.fallbacks
    }

    /// Restarts from (x0, P0) and clears the fallback counter.
    pub fn reset(&mut self, x0: &Vec4) {
        self.x = *x0;
        self.p = self.p0;
        self.fallbacks = 0;
    }

    /// The posterior covariance P = (P⁻⁻¹ − θW + HᵀR⁻¹H)⁻¹ = P⁻D and which θ it used. With
    /// P⁻ = LLᵀ it is L N⁻¹ Lᵀ, N = I + Lᵀ(HᵀR⁻¹H − θW)L: N ≻ 0 is the existence condition, and
    /// its Cholesky factor L_N gives P = MᵀM with M = L_N⁻¹Lᵀ (one triangular solve; symmetric
    /// and positive definite by construction). A P⁻ that is only semidefinite has no L: the
    /// bound cannot be checked, and the Kalman update (θ = 0) is taken in the D form.
    fn posterior(&self) -> Option<(Mat4, UpdateKind)> {
        let s = &self.settings;
        let Some(chol) = Cholesky::new(self.p) else {
            let kind = if s.theta == 0.0 { UpdateKind::Nominal } else { UpdateKind::Fallback };
            let d = (Mat4::identity() + self.information * self.p).try_inverse()?;
            return Some((self.p * d, kind));
        };
        let l = chol.l();
        let factor = |theta: f64| {
            let n = Mat4::identity() + l.transpose() * (self.information - s.w * theta) * l;
            Cholesky::new((n + n.transpose()) * 0.5)
        };
        let bounded = if s.theta > 0.0 { factor(s.theta) } else { None };
        let (n, kind) = match bounded {
            Some(n) => (n, UpdateKind::Nominal),
            None => (factor(0.0)?, if s.theta == 0.0 { UpdateKind::Nominal } else { UpdateKind::Fallback }),
        };
        let m = n.l().solve_lower_triangular(&l.transpose())?;
        Some((m.tr_mul(&m), kind))
    }

    /// The measurement update with y = [θ1, θ2] (any H: y = Hx + v). A non-finite y is
    /// refused and the prediction kept.
    pub fn update(&mut self, y: &Vec2) -> Result<UpdateKind, FilterError> {
        if !finite(y) {
            return Err(FilterError::NonFiniteMeasurement);
        }
        let (p_post, kind) = self.posterior().ok_or(FilterError::Numerical)?;
        let gain = p_post * self.ht_rinv;
        let x = self.x + gain * (y - self.settings.h * self.x);
        let p = (p_post + p_post.transpose()) * 0.5;
        if !(finite(&x) && finite(&p)) {
            return Err(FilterError::Numerical);
        }
        self.x = x;
        self.p = p;
        if kind == UpdateKind::Fallback {
            self.fallbacks += 1;
        }
        Ok(kind)
    }

    /// The linear time update x⁻ = F x + G u, P⁻ = F P Fᵀ + Q.
    pub fn predict(&mut self, f: &Mat4, g: &Mat4x2, u: &Vec2) -> Result<(), FilterError> {
        if !(finite(f) && finite(g) && finite(u)) {
            return Err(FilterError::NonFiniteInput);
        }
        self.propagate(f * self.x + g * u, f)
    }

    /// The time update with the propagated estimate given: x⁻ = `x_next`, P⁻ = F P Fᵀ + Q.
    pub fn propagate(&mut self, x_next: Vec4, f: &Mat4) -> Result<(), FilterError> {
        let p = f * self.p * f.transpose() + self.settings.q;
        let p = (p + p.transpose()) * 0.5;
        if !(finite(&x_next) && finite(&p)) {
            return Err(FilterError::NonFiniteInput);
        }
        self.x = x_next;
        self.p = p;
        Ok(())
    }
}

/// RK4 steps per sample of the time update unless chosen otherwise: one. Over a 1 ms sample
/// along the gait one step is within 4e-13 rad and 3.1e-12 rad/s of the exact flow (a
/// 256-step integration; test `one_rk4_step_per_millisecond_is_far_below_the_noise`), seven
/// orders of magnitude below the process noise of a typical design (√Q ≈ 1e-5 rad,
/// 3e-3 rad/s); the error grows as dt⁵, so slow rates (dt ≳ 10 ms) may want more.
pub const DEFAULT_SUBSTEPS: u32 = 1;

/// The H∞ Kalman filter on the exoskeleton: measurement update of [`LinearHinfFilter`]; time
/// update x̂⁻(k+1) = x̂(k) propagated through the nonlinear model over `dt` with the held torque
/// (RK4, [`plant::step`]), P⁻(k+1) = F P Fᵀ + Q with F = e^{A dt} ([`plant::expm`]: [6/6]
/// Padé with scaling and squaring, backward error ≤ 3.4·10⁻¹⁶ ‖A dt‖) of the linearization A
/// at (x̂(k), u(k)).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HinfKalmanFilter {
    model: Exoskeleton,
    dt: f64,
    substeps: u32,
    core: LinearHinfFilter,
    /// Whether an update has happened since the reset (the first measurement needs no
    /// time update: x0 is the prior at the first sample).
    primed: bool,
    status: EstimatorStatus,
}

impl HinfKalmanFilter {
    /// Validates dt > 0, `substeps` ≥ 1 and the settings; starts from (x0, p0).
    pub fn new(
        model: Exoskeleton,
        dt: f64,
        substeps: u32,
        settings: FilterSettings,
        x0: Vec4,
        p0: Mat4,
    ) -> Result<Self, ParamError> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(ParamError { field: "dt", value: dt, allowed: "finite and > 0" });
        }
        if substeps == 0 {
            return Err(ParamError { field: "substeps", value: 0.0, allowed: ">= 1" });
        }
        let core = LinearHinfFilter::new(settings, x0, p0)?;
        Ok(Self { model, dt, substeps, core, primed: false, status: EstimatorStatus::Ok })
    }

    /// The recursion state: estimate, covariance, settings and fallback counter.
    pub fn core(&self) -> &LinearHinfFilter {
        &self.core
    }

    /// RK4 substeps of the time update.
    pub fn substeps(&self) -> u32 {
        self.substeps
    }

    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// The nonlinear time update with the torque `u` held over the sample.
    pub fn predict(&mut self, u: &Vec2) -> Result<(), FilterError> {
        let x = *self.core.x();
        let x_next =
            plant::step(&self.model, &x, u, &Vec2::zeros(), self.dt, self.substeps).map_err(FilterError::Model)?;
        let lin = self.model.jacobians(&x, u).map_err(FilterError::Model)?;
        let f = plant::expm(&(lin.a * self.dt)).map_err(FilterError::Model)?;
        self.core.propagate(x_next, &f)
    }

    /// The measurement update with the joint angles y (see [`LinearHinfFilter::update`]).
    pub fn update(&mut self, y: &Vec2) -> Result<UpdateKind, FilterError> {
        self.core.update(y)
    }
}

impl StateEstimator for HinfKalmanFilter {
    fn reset(&mut self, x0: &Vec4) {
        self.core.reset(x0);
        self.primed = false;
        self.status = EstimatorStatus::Ok;
    }

    /// Time update with `u_prev` (skipped at the first sample after a reset), then the
    /// measurement update with `y`. A failed step leaves the last finite estimate.
    fn update(&mut self, y: &Vec2, u_prev: &Vec2) -> Vec4 {
        let predicted = !self.primed || self.predict(u_prev).is_ok();
        self.primed = true;
        let measured = self.core.update(y);
        self.status = match (predicted, measured) {
            (false, _) => EstimatorStatus::PredictionFailed,
            (true, Ok(UpdateKind::Nominal)) => EstimatorStatus::Ok,
            (true, Ok(UpdateKind::Fallback)) => EstimatorStatus::BoundFallback,
            (true, Err(_)) => EstimatorStatus::MeasurementRejected,
        };
        *self.core.x()
    }

    fn status(&self) -> EstimatorStatus {
        self.status
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::ExoParams;

    fn settings() -> FilterSettings {
        FilterSettings::new(Mat4::identity() * 1e-4, Mat2::identity() * 1e-2)
    }

    #[test]
    fn one_kalman_step_by_hand() {
        // Scalar-like check on the first joint: P⁻ = 1, R = 0.01 → K = 1/1.01, P = 0.01/1.01.
        let Ok(mut f) = LinearHinfFilter::new(settings(), Vec4::zeros(), Mat4::identity()) else { unreachable!() };
        assert_eq!(f.update(&Vec2::new(1.0, -2.0)), Ok(UpdateKind::Nominal));
        let k = 1.0 / 1.01;
        assert!((f.x()[0] - k).abs() < 1e-15 && (f.x()[2] + 2.0 * k).abs() < 1e-15);
        assert!((f.p()[(0, 0)] - 0.01 / 1.01).abs() < 1e-16 && (f.p()[(1, 1)] - 1.0).abs() < 1e-15);
        // Time update of a double integrator per joint: P⁻ = F P Fᵀ + Q.
        let mut fm = Mat4::identity();
        fm[(0, 1)] = 0.1;
        fm[(2, 3)] = 0.1;
        let p_before = *f.p();
        let Ok(()) = f.predict(&fm, &Mat4x2::zeros(), &Vec2::zeros()) else { unreachable!() };
        let expected = fm * p_before * fm.transpose() + Mat4::identity() * 1e-4;
        assert!((f.p() - expected).abs().max() < 1e-16);
        assert!((f.x()[0] - k).abs() < 1e-15);
    }

    #[test]
    fn hinf_update_matches_the_information_form() {
        // P = (P⁻⁻¹ − θW + HᵀR⁻¹H)⁻¹ when the bound exists.
        let s = FilterSettings { theta: 0.5, ..settings() };
        let p0 = Mat4::from_diagonal(&Vec4::new(0.5, 0.8, 0.3, 0.9));
        let Ok(mut f) = LinearHinfFilter::new(s, Vec4::zeros(), p0) else { unreachable!() };
        assert_eq!(f.update(&Vec2::new(0.1, 0.2)), Ok(UpdateKind::Nominal));
        let Some(p0_inv) = p0.try_inverse() else { unreachable!() };
        let h = angle_measurement();
        let info = p0_inv - Mat4::identity() * 0.5 + h.transpose() * h * 100.0;
        let Some(expected) = info.try_inverse() else { unreachable!() };
        assert!((f.p() - expected).abs().max() < 1e-14);
        assert_eq!(f.fallbacks(), 0);
        // The unmeasured velocities have P⁻⁻¹ − θ = 1/0.8 − 0.5 > 0; with θ = 2 it fails.
        let s = FilterSettings { theta: 2.0, ..settings() };
        let Ok(mut f) = LinearHinfFilter::new(s, Vec4::zeros(), p0) else { unreachable!() };
        assert_eq!(f.update(&Vec2::new(0.1, 0.2)), Ok(UpdateKind::Fallback));
        assert_eq!(f.fallbacks(), 1);
        let Ok(mut kalman) = LinearHinfFilter::new(settings(), Vec4::zeros(), p0) else { unreachable!() };
        let Ok(_) = kalman.update(&Vec2::new(0.1, 0.2)) else { unreachable!() };
        assert_eq!(f.x(), kalman.x());
    }

    #[test]
    fn factored_posterior_is_the_paper_d_form() {
        // A full P⁻ and W: the Cholesky-factor evaluation against P⁻[I − θWP⁻ + HᵀR⁻¹HP⁻]⁻¹.
        let g = Mat4::new(1.0, 0.2, -0.3, 0.1, 0.0, 0.9, 0.4, -0.2, 0.3, 0.0, 1.1, 0.5, -0.1, 0.6, 0.0, 0.7);
        let p0 = g * g.transpose() * 0.5 + Mat4::identity() * 0.05;
        let w = Mat4::from_diagonal(&Vec4::new(1.0, 2.0, 0.5, 1.5)) + Mat4::from_element(0.1);
        let s = FilterSettings { theta: 0.3, w, ..settings() };
        let Ok(mut f) = LinearHinfFilter::new(s, Vec4::zeros(), p0) else { unreachable!() };
        assert_eq!(f.update(&Vec2::new(0.1, 0.2)), Ok(UpdateKind::Nominal));
        let h = angle_measurement();
        let d_inv = Mat4::identity() - w * p0 * 0.3 + h.transpose() * h * 100.0 * p0;
        let Some(d) = d_inv.try_inverse() else { unreachable!() };
        let expected = p0 * d;
        assert!((f.p() - expected).abs().max() < 1e-14 * expected.abs().max());
        assert_eq!(*f.p(), f.p().transpose());
    }

    #[test]
    fn semidefinite_prior_takes_the_kalman_update() {
        // P⁻ = diag(1, 0, 1, 0) has no Cholesky factor: the bound cannot be checked, so θ > 0
        // falls back and θ = 0 is nominal; both give P⁻(I + HᵀR⁻¹HP⁻)⁻¹ = diag(1/101, 0, 1/101, 0).
        let p0 = Mat4::from_diagonal(&Vec4::new(1.0, 0.0, 1.0, 0.0));
        let expected = Mat4::from_diagonal(&Vec4::new(1.0 / 101.0, 0.0, 1.0 / 101.0, 0.0));
        for (theta, kind) in [(0.0, UpdateKind::Nominal), (0.5, UpdateKind::Fallback)] {
            let s = FilterSettings { theta, ..settings() };
            let Ok(mut f) = LinearHinfFilter::new(s, Vec4::zeros(), p0) else { unreachable!() };
            assert_eq!(f.update(&Vec2::new(0.1, 0.2)), Ok(kind));
            assert!((f.p() - expected).abs().max() < 1e-17);
        }
    }

    #[test]
    fn non_finite_measurement_keeps_the_prediction() {
        let Ok(mut f) = LinearHinfFilter::new(settings(), Vec4::new(1.0, 2.0, 3.0, 4.0), Mat4::identity()) else {
            unreachable!()
        };
        assert_eq!(f.update(&Vec2::new(f64::NAN, 0.0)), Err(FilterError::NonFiniteMeasurement));
        assert_eq!(*f.x(), Vec4::new(1.0, 2.0, 3.0, 4.0));
        assert_eq!(*f.p(), Mat4::identity());
    }

    #[test]
    fn settings_are_validated() {
        let mut q = Mat4::identity();
        q[(0, 0)] = -1.0;
        let bad = FilterSettings { q, ..settings() };
        assert_eq!(bad.validated().map_err(|e| (e.field, e.value)), Err(("Q", -1.0)));
        let bad = FilterSettings { r: Mat2::new(1.0, 2.0, 2.0, 1.0), ..settings() };
        assert_eq!(bad.validated().map_err(|e| (e.field, e.value)), Err(("R", -1.0)));
        let bad = FilterSettings { theta: -0.1, ..settings() };
        assert_eq!(bad.validated().map_err(|e| e.field), Err("theta"));
        let mut w = Mat4::identity();
        w[(0, 1)] = 0.5;
        let bad = FilterSettings { w, ..settings() };
        assert_eq!(bad.validated().map_err(|e| (e.field, e.value)), Err(("W", 0.5)));
        let Ok(m) = Exoskeleton::new(ExoParams::adult_default()) else { unreachable!() };
        let err = HinfKalmanFilter::new(m, 0.0, 4, settings(), Vec4::zeros(), Mat4::identity());
        assert_eq!(err.map_err(|e| e.field), Err("dt"));
    }

    #[test]
    fn nonlinear_filter_recovers_the_velocities() {
        // Free swing of the leg from rest at θ = (0.6, 0.9) rad, angles measured exactly.
        let Ok(m) = Exoskeleton::new(ExoParams::adult_default()) else { unreachable!() };
        let dt = 1e-3;
        let s = FilterSettings::new(Mat4::identity() * 1e-8, Mat2::identity() * 1e-8);
        let Ok(mut f) = HinfKalmanFilter::new(m, dt, 4, s, Vec4::zeros(), Mat4::identity()) else { unreachable!() };
        let mut x = Vec4::new(0.6, 0.0, 0.9, 0.0);
        StateEstimator::reset(&mut f, &Vec4::new(0.6, 0.5, 0.9, -0.5));
        let (mut est, mut measured) = (Vec4::zeros(), x);
        for _ in 0..300 {
            est = StateEstimator::update(&mut f, &Vec2::new(x[0], x[2]), &Vec2::zeros());
            measured = x;
            let Ok(next) = plant::step(&m, &x, &Vec2::zeros(), &Vec2::zeros(), dt, 4) else { unreachable!() };
            x = next;
        }
        assert_eq!(f.status(), EstimatorStatus::Ok);
        // The velocities were initialised 0.5 rad/s off; after 0.3 s they are tracked.
        let err = (est - measured).abs();
        assert!(err[1] < 1e-3 && err[3] < 1e-3, "{err:?}");
    }

    #[test]
    fn one_rk4_step_per_millisecond_is_far_below_the_noise() {
        // DEFAULT_SUBSTEPS: along the gait, with its feedforward torque, one RK4 step over
        // 1 ms against 256 (exact to rounding); measured 4.0e-13 rad and 3.1e-12 rad/s.
        use crate::control::Trajectory;
        let Ok(m) = Exoskeleton::new(ExoParams::adult_default()) else { unreachable!() };
        let gait = crate::trajectory::gait();
        let (mut angle, mut velocity) = (0.0f64, 0.0f64);
        for k in 0..300 {
            let r = gait.at(f64::from(k) * 7e-3);
            let u = m.inverse_dynamics(&r.q, &r.dq, &r.ddq);
            let (Ok(one), Ok(exact)) = (
                plant::step(&m, &r.state(), &u, &Vec2::zeros(), 1e-3, DEFAULT_SUBSTEPS),
                plant::step(&m, &r.state(), &u, &Vec2::zeros(), 1e-3, 256),
            ) else {
                unreachable!()
            };
            let err = (one - exact).abs();
            angle = angle.max(err[0]).max(err[2]);
            velocity = velocity.max(err[1]).max(err[3]);
        }
        assert!(angle < 1e-12 && velocity < 1e-11, "{angle:e} rad, {velocity:e} rad/s");
    }
}
