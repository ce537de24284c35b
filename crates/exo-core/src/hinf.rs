//! The nonlinear H∞ controller of the paper (sections 3–4), updated once per sample:
//!
//! 1. linearize at the temporary operating point (x*, u*) = (x̂, u_prev):
//!    A = ∇x[f + g u], B = g(x*);
//! 2. solve AᵀP + PA + Q − P((2/r)BBᵀ − (1/ρ²)LLᵀ)P = 0 (Newton warm-started from the
//!    extrapolation 2P_k − P_(k−1) of the last two samples);
//! 3. K = (1/r)BᵀP and u = −K(x̂ − x_d) (eq. 50), plus in `Feedforward` mode the flatness
//!    torque τ_d = M(q_d)q̈_d + C(q_d, q̇_d) + G(q_d) (eq. 33) — our addition, not the paper's;
//! 4. saturate per joint.
//!
//! On a Riccati failure the last valid gain is kept and the status says so; the torque is
//! always finite.

use core::fmt;

use nalgebra::SMatrix;

use crate::control::{Command, ControlStatus, Diagnostics, JointController, RefPoint};
use crate::model::{Exoskeleton, ModelError};
use crate::plant;
use crate::riccati::{self, RiccatiError, RiccatiSettings, SolvePath};
use crate::types::{Mat4, Vec2, Vec4};

/// The feedback gain K (2×4).
pub type Gain = SMatrix<f64, 2, 4>;

/// Which control law.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Mode {
    /// Exactly the paper's eq. 50: u = −K(x̂ − x_d).
    Paper,
    /// u = τ_d − K(x̂ − x_d) with the model-based feedforward τ_d of the reference (default).
    #[default]
    Feedforward,
}

/// What to do when the sampled-data check finds the discretized closed loop unstable.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum SampledCheck {
    /// Refuse the configuration (default).
    #[default]
    Refuse,
    /// Accept it; the caller is told through [`HinfController::sampled_spectral_radius`].
    Allow,
}

/// Controller settings. Every field has a default (see `Default`); `validate()` checks ranges.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HinfSettings {
    /// State weight Q (symmetric positive semidefinite). Default diag(1e4, 10, 1e4, 10).
    pub q: Mat4,
    /// Input weight r > 0. Default 0.01.
    pub r: f64,
    /// Attenuation level ρ > 0 (must exceed ρ_min of the linearizations met). Default 10.
    pub rho: f64,
    /// Disturbance input matrix L. Default I4 (the paper's choice).
    pub l: Mat4,
    /// Sample period \[s\] > 0. Default 1 ms.
    pub dt: f64,
    pub mode: Mode,
    /// Per-joint torque limits [N·m] > 0 (∞ for none). Default none.
    pub torque_limit: Vec2,
    /// Riccati solver settings. Default: [`RiccatiSettings::default`] with `spectra: false` —
    /// at 1 kHz the acceptance tests run on certificates (Cholesky, Routh–Hurwitz) instead of
    /// eigenvalues, and the report's three spectral fields are NaN (the controller reads only
    /// the residual, the iterations and the path).
    pub riccati: RiccatiSettings,
    pub sampled_check: SampledCheck,
}

impl Default for HinfSettings {
    fn default() -> Self {
        Self {
            q: Mat4::from_diagonal(&Vec4::new(1e4, 10.0, 1e4, 10.0)),
            r: 0.01,
            rho: 10.0,
            l: Mat4::identity(),
            dt: 1e-3,
            mode: Mode::Feedforward,
            torque_limit: Vec2::new(f64::INFINITY, f64::INFINITY),
            riccati: RiccatiSettings { spectra: false, ..RiccatiSettings::default() },
            sampled_check: SampledCheck::Refuse,
        }
    }
}

/// Why a controller configuration was refused.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ConfigError {
    /// A setting out of range: which one and the allowed range.
    Setting { name: &'static str, allowed: &'static str },
    /// No valid H∞ solution at the configuration point.
    Riccati(RiccatiError),
    /// The configuration point is not a valid state.
    Model(ModelError),
    /// The zero-order-hold closed loop at the configuration point has spectral radius ≥ 1.
    SampledUnstable { spectral_radius: f64 },
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Setting { name, allowed } => write!(f, "setting {name} out of range: allowed {allowed}"),
            Self::Riccati(e) => write!(f, "no valid H-infinity gain at the configuration point: {e}"),
            Self::Model(e) => write!(f, "invalid configuration point: {e}"),
            Self::SampledUnstable { spectral_radius } => write!(
                f,
                "the sampled closed loop is unstable at this dt: spectral radius {spectral_radius:.4} >= 1 \
                 (lower the gains (larger r, smaller Q) or the sample period)"
            ),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for ConfigError {}

fn finite<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> bool {
    m.iter().all(|v| v.is_finite())
}

impl HinfSettings {
    pub fn validate(&self) -> Result<(), ConfigError> {
        let fail = |name, allowed| Err(ConfigError::Setting { name, allowed });
        if !finite(&self.q) || crate::filter::psd(&self.q, "Q").is_err() {
            return fail("Q", "finite, symmetric positive semidefinite 4x4");
        }
        // The H∞ weight's own range: 2/r and 1/ρ² finite (riccati::hinf_weight).
        if riccati::weight_scalars(self.r, 1.0).is_err() {
            return fail("r", "finite and > 0, with 2/r finite (r >= 1.12e-308)");
        }
        if riccati::weight_scalars(1.0, self.rho).is_err() {
            return fail("rho", "finite and > 0, with 1/rho² finite (rho >= 1.49e-154)");
        }
        if !finite(&self.l) {
            return fail("L", "finite 4x4");
        }
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return fail("dt", "finite and > 0");
        }
        if !self.torque_limit.iter().all(|&t| t > 0.0 && !t.is_nan()) {
            return fail("torque_limit", "> 0 per joint (inf for no limit)");
        }
        Ok(())
    }
}

/// A Riccati solution and the gain it gives at one operating point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GainPoint {
    pub p: Mat4,
    pub k: Gain,
    pub report: riccati::RiccatiReport,
}

/// The nonlinear H∞ controller. Construction may fail; `update` never allocates, never
/// panics and always returns a finite torque.
#[derive(Clone, Debug)]
pub struct HinfController {
    model: Exoskeleton,
    settings: HinfSettings,
    /// The last valid Riccati solution and gain.
    last: GainPoint,
    /// The solution one sample before `last` (= `last.p` after a reset or a failed solve): the
    /// warm start of the next sample is the linear extrapolation 2·P_k − P_(k−1), whose error
    /// along a smooth trajectory is O(dt²) instead of the O(dt) of P_k alone — one Newton step
    /// fewer per sample on the gait.
    before: Mat4,
    /// The torque applied over the last sample: u* of the next linearization.
    u_prev: Vec2,
    /// ρ⁻² L Lᵀ, the constant part of the H∞ weight ([`riccati::disturbance_weight`]).
    disturbance: Mat4,
    /// The Riccati solves' scratch, kept from sample to sample.
    workspace: riccati::RiccatiWorkspace<4>,
}

impl HinfController {
    /// Validates the settings and solves the Riccati equation at the configuration point
    /// (x = 0, u = 0: the leg hanging at rest), refusing a sampled closed loop that is
    /// unstable there unless `sampled_check` is `Allow`.
    pub fn new(model: Exoskeleton, settings: HinfSettings) -> Result<Self, ConfigError> {
        settings.validate()?;
        let disturbance = riccati::disturbance_weight(settings.rho, &settings.l).map_err(ConfigError::Riccati)?;
        let x0 = Vec4::zeros();
        let u0 = Vec2::zeros();
        let mut workspace = riccati::RiccatiWorkspace::new();
        let last = Self::solve_at(&mut workspace, &model, &settings, &disturbance, &x0, &u0, None)?;
        let controller = Self { model, settings, last, before: last.p, u_prev: u0, disturbance, workspace };
        if settings.sampled_check == SampledCheck::Refuse {
            let spectral_radius = controller.sampled_spectral_radius(&x0, &u0)?;
            if spectral_radius.is_nan() || spectral_radius >= 1.0 {
                return Err(ConfigError::SampledUnstable { spectral_radius });
            }
        }
        Ok(controller)
    }

    /// Linearizes at (x, u) and solves the H∞ equation there (from `warm` when given).
    fn solve_at(
        workspace: &mut riccati::RiccatiWorkspace<4>,
        model: &Exoskeleton,
        settings: &HinfSettings,
        disturbance: &Mat4,
        x: &Vec4,
        u: &Vec2,
        warm: Option<&Mat4>,
    ) -> Result<GainPoint, ConfigError> {
        let lin = model.jacobians(x, u).map_err(ConfigError::Model)?;
        let s = riccati::hinf_weight_with(&lin.b, settings.r, disturbance).map_err(ConfigError::Riccati)?;
        let sol = riccati::solve_with(workspace, &lin.a, &s, &settings.q, warm, &settings.riccati)
            .map_err(ConfigError::Riccati)?;
        Ok(GainPoint { p: sol.p, k: lin.b.transpose() * sol.p / settings.r, report: sol.report })
    }

    pub fn settings(&self) -> &HinfSettings {
        &self.settings
    }

    pub fn model(&self) -> &Exoskeleton {
        &self.model
    }

    /// The last valid Riccati solution and gain.
    pub fn last_gain(&self) -> &GainPoint {
        &self.last
    }

    /// The Riccati solution and gain at an arbitrary operating point (x, u), cold.
    pub fn gain_at(&self, x: &Vec4, u: &Vec2) -> Result<GainPoint, ConfigError> {
        Self::solve_at(
            &mut riccati::RiccatiWorkspace::new(),
            &self.model,
            &self.settings,
            &self.disturbance,
            x,
            u,
            None,
        )
    }

    /// Spectral radius of the zero-order-hold closed loop x(k+1) = (Φ − ΓK)x(k) of the
    /// linearization at (x, u), with Φ = e^{A dt}, Γ = ∫₀^dt e^{As} ds B taken from the
    /// exponential of the augmented matrix [[A, B], [0, 0]] dt (`plant::zero_order_hold`). Below 1 the sampled loop is
    /// locally stable; the continuous-time design alone does not guarantee it.
    pub fn sampled_spectral_radius(&self, x: &Vec4, u: &Vec2) -> Result<f64, ConfigError> {
        let point = self.gain_at(x, u)?;
        let lin = self.model.jacobians(x, u).map_err(ConfigError::Model)?;
        let (phi, gamma) = plant::zero_order_hold(&lin.a, &lin.b, self.settings.dt).map_err(ConfigError::Model)?;
        let closed = phi - gamma * point.k;
        // nalgebra's Schur with an iteration cap (configuration time only, not the hot path).
        let schur = nalgebra::Schur::try_new(closed, f64::EPSILON, 10_000)
            .ok_or(ConfigError::Riccati(RiccatiError::NoConvergence { stage: riccati::Stage::ClosedLoopQr }))?;
        Ok(schur
            .complex_eigenvalues()
            .iter()
            .fold(0.0_f64, |m, z| crate::float::running_max(m, libm::hypot(z.re, z.im))))
    }

    /// The feedforward torque τ_d of the reference (zero in `Paper` mode).
    fn feedforward(&self, reference: &RefPoint) -> Vec2 {
        match self.settings.mode {
            Mode::Paper => Vec2::zeros(),
            Mode::Feedforward => self.model.inverse_dynamics(&reference.q, &reference.dq, &reference.ddq),
        }
    }

    fn saturate(&self, u: Vec2) -> Vec2 {
        crate::control::saturate(u, self.settings.torque_limit)
    }
}

/// The code of a Riccati path in [`Diagnostics::path`]: 0 = gain held from an earlier
/// sample (Riccati failure this tick), 1 = Schur, 2 = Schur + Newton refinement, 3 = warm
/// Newton accepted, 4 and 5 = warm start rejected, then Schur (refined).
pub fn path_code(path: Option<SolvePath>) -> u8 {
    match path {
        None => 0,
        Some(SolvePath::Schur) => 1,
        Some(SolvePath::SchurRefined) => 2,
        Some(SolvePath::Warm) => 3,
        Some(SolvePath::WarmFallbackToSchur) => 4,
        Some(SolvePath::WarmFallbackToSchurRefined) => 5,
    }
}

impl JointController for HinfController {
    fn reset(&mut self, x0: &Vec4) {
        self.u_prev = Vec2::zeros();
        let solved =
            Self::solve_at(&mut self.workspace, &self.model, &self.settings, &self.disturbance, x0, &self.u_prev, None);
        if let Ok(point) = solved {
            self.last = point;
        }
        self.before = self.last.p;
    }

    fn update(&mut self, x_hat: &Vec4, reference: &RefPoint) -> Command {
        let x_d = reference.state();
        if !(finite(x_hat) && finite(&x_d) && finite(&reference.ddq)) {
            self.u_prev = Vec2::zeros();
            return Command { torque: self.u_prev, status: ControlStatus::NonFiniteInput, ..Command::default() };
        }
        let guess = self.last.p * 2.0 - self.before;
        self.before = self.last.p;
        let solved = Self::solve_at(
            &mut self.workspace,
            &self.model,
            &self.settings,
            &self.disturbance,
            x_hat,
            &self.u_prev,
            Some(&guess),
        );
        let (status, path) = match solved {
            Ok(point) => {
                self.last = point;
                (ControlStatus::Ok, path_code(Some(point.report.path)))
            }
            Err(_) => (ControlStatus::HeldLastGain, path_code(None)),
        };
        let e = x_hat - x_d;
        let torque = self.saturate(self.feedforward(reference) - self.last.k * e);
        // Finite by construction (finite inputs, finite gain); guarded all the same.
        let torque = if finite(&torque) { torque } else { Vec2::zeros() };
        self.u_prev = torque;
        let diagnostics = Diagnostics {
            lyapunov: 0.5 * e.dot(&(self.last.p * e)),
            residual: self.last.report.residual,
            iterations: self.last.report.iterations(),
            path,
        };
        Command { torque, status, diagnostics }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::model;

    /// Q = diag(1e5, 100, 1e5, 100), r = 1e-4: stable in continuous time (max Re λ ≈ −32),
    /// spectral radius ≈ 5.2 under a 1 ms zero-order hold (SciPy's ARE + expm agree).
    #[test]
    fn high_gain_design_is_refused_at_one_millisecond() {
        let settings = HinfSettings {
            q: Mat4::from_diagonal(&Vec4::new(1e5, 100.0, 1e5, 100.0)),
            r: 1e-4,
            rho: 20.0,
            ..HinfSettings::default()
        };
        match HinfController::new(model(), settings) {
            Err(ConfigError::SampledUnstable { spectral_radius }) => {
                assert!(spectral_radius > 5.0 && spectral_radius < 5.3)
            }
            other => unreachable!("expected a refusal, got {other:?}"),
        }
        let allowed = HinfSettings { sampled_check: SampledCheck::Allow, ..settings };
        assert!(HinfController::new(model(), allowed).is_ok());
    }

    #[test]
    fn default_design_is_stable_sampled() {
        let Ok(c) = HinfController::new(model(), HinfSettings::default()) else { unreachable!() };
        let Ok(radius) = c.sampled_spectral_radius(&Vec4::zeros(), &Vec2::zeros()) else { unreachable!() };
        assert!(radius < 1.0 && radius > 0.9, "{radius}");
    }

    #[test]
    fn settings_are_validated() {
        let bad = HinfSettings { r: 0.0, ..HinfSettings::default() };
        assert_eq!(
            HinfController::new(model(), bad).err(),
            Some(ConfigError::Setting { name: "r", allowed: "finite and > 0, with 2/r finite (r >= 1.12e-308)" })
        );
        for (r, rho, name) in [(1e-309, 10.0, "r"), (0.01, 1e-160, "rho")] {
            let bad = HinfSettings { r, rho, ..HinfSettings::default() };
            assert!(
                matches!(HinfController::new(model(), bad), Err(ConfigError::Setting { name: n, .. }) if n == name)
            );
        }
        let mut q = Mat4::identity();
        q[(0, 1)] = 1.0;
        let bad = HinfSettings { q, ..HinfSettings::default() };
        assert!(matches!(HinfController::new(model(), bad), Err(ConfigError::Setting { name: "Q", .. })));
    }

    #[test]
    fn non_finite_estimate_gives_zero_torque_and_a_status() {
        let Ok(mut c) = HinfController::new(model(), HinfSettings::default()) else { unreachable!() };
        let cmd = c.update(&Vec4::new(f64::NAN, 0.0, 0.0, 0.0), &RefPoint::default());
        assert_eq!(cmd.status, ControlStatus::NonFiniteInput);
        assert_eq!(cmd.torque, Vec2::zeros());
    }

    #[test]
    fn feedforward_holds_a_static_pose_without_error() {
        let Ok(mut c) = HinfController::new(model(), HinfSettings::default()) else { unreachable!() };
        let q = Vec2::new(0.5, 0.8);
        let reference = RefPoint { q, ..RefPoint::default() };
        let x = crate::model::join(&q, &Vec2::zeros());
        let cmd = c.update(&x, &reference);
        let g = c.model().gravity(&q);
        assert!((cmd.torque - g).norm() < 1e-12 * g.norm());
    }
}
