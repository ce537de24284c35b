//! The controllers a user would otherwise pick, behind the same [`JointController`]
//! interface as the H∞ controller, for side-by-side comparisons. Errors are e = q − q_d.

use crate::control::{Command, ControlStatus, JointController, RefPoint};
use crate::hinf::{ConfigError, Gain};
use crate::model::{split, Exoskeleton};
use crate::riccati::{self, RiccatiSettings};
use crate::types::{Mat4, Vec2, Vec4};

/// Per-joint torque saturation shared by the baselines (∞ = no limit).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TorqueLimit(pub Vec2);

impl Default for TorqueLimit {
    fn default() -> Self {
        Self(Vec2::new(f64::INFINITY, f64::INFINITY))
    }
}

impl TorqueLimit {
    /// Clamps `u` joint by joint; a non-finite `u` gives zero torque and a status.
    fn command(&self, u: Vec2) -> Command {
        if !u.iter().all(|v| v.is_finite()) {
            return Command { status: ControlStatus::NonFiniteInput, ..Command::default() };
        }
        Command { torque: crate::control::saturate(u, self.0), ..Command::default() }
    }
}

/// PD with gravity compensation: τ = G(q) − Kp e − Kd ė.
#[derive(Clone, Copy, Debug)]
pub struct PdGravity {
    pub model: Exoskeleton,
    pub kp: Vec2,
    pub kd: Vec2,
    pub limit: TorqueLimit,
}

impl JointController for PdGravity {
    fn reset(&mut self, _x0: &Vec4) {}

    fn update(&mut self, x_hat: &Vec4, reference: &RefPoint) -> Command {
        let (q, dq) = split(x_hat);
        let u = self.model.gravity(&q)
            - self.kp.component_mul(&(q - reference.q))
            - self.kd.component_mul(&(dq - reference.dq));
        self.limit.command(u)
    }
}

/// Computed torque (feedback linearization + PD), the usual exoskeleton choice:
/// τ = M(q)(q̈_d − Kd ė − Kp e) + C(q, q̇) + G(q).
#[derive(Clone, Copy, Debug)]
pub struct ComputedTorque {
    pub model: Exoskeleton,
    pub kp: Vec2,
    pub kd: Vec2,
    pub limit: TorqueLimit,
}

impl JointController for ComputedTorque {
    fn reset(&mut self, _x0: &Vec4) {}

    fn update(&mut self, x_hat: &Vec4, reference: &RefPoint) -> Command {
        let (q, dq) = split(x_hat);
        let v = reference.ddq - self.kd.component_mul(&(dq - reference.dq)) - self.kp.component_mul(&(q - reference.q));
        self.limit.command(self.model.inverse_dynamics(&q, &dq, &v))
    }
}

/// Sliding-mode control with a boundary layer: s = ė + Λe,
/// τ = M(q)(q̈_d − Λė − K sat(s/φ)) + C(q, q̇) + G(q), sat the unit saturation, so the
/// switching term is continuous inside the layer |s| < φ (no chattering at 1 kHz).
#[derive(Clone, Copy, Debug)]
pub struct SlidingMode {
    pub model: Exoskeleton,
    /// Surface slope Λ per joint [1/s].
    pub lambda: Vec2,
    /// Switching gain K per joint [rad/s²].
    pub gain: Vec2,
    /// Boundary-layer width φ per joint [rad/s].
    pub boundary: Vec2,
    pub limit: TorqueLimit,
}

impl JointController for SlidingMode {
    fn reset(&mut self, _x0: &Vec4) {}

    fn update(&mut self, x_hat: &Vec4, reference: &RefPoint) -> Command {
        let (q, dq) = split(x_hat);
        let (e, de) = (q - reference.q, dq - reference.dq);
        let s = de + self.lambda.component_mul(&e);
        let sat = crate::control::saturate(s.component_div(&self.boundary), Vec2::repeat(1.0));
        let v = reference.ddq - self.lambda.component_mul(&de) - self.gain.component_mul(&sat);
        self.limit.command(self.model.inverse_dynamics(&q, &dq, &v))
    }
}

/// LQR designed once, at a fixed operating point (x_op, u_op): the "linearize once"
/// alternative to re-linearizing every sample. With (A, B) the Jacobians at (x_op, u_op), P is
/// the stabilizing solution of AᵀP + PA + Q − P((2/r)BBᵀ)P = 0 and K = (1/r)BᵀP: the H∞
/// controller's equation and gain in the limit ρ → ∞ (the same weighting convention as
/// [`crate::hinf`], so that with the same Q and r the two differ only by re-linearization and
/// the disturbance term). The law is u = u_ff − K(x̂ − x_d), with u_ff = τ_d = M(q_d)q̈_d +
/// C(q_d, q̇_d) + G(q_d) when `feedforward` (our feedforward, so that a comparison with the H∞
/// controller isolates re-linearization) and u_ff = u_op otherwise (the classic
/// linearize-once LQR; at the default operating point, rest, u_op = 0 and this is the
/// paper's eq. 50 with a frozen gain).
#[derive(Clone, Copy, Debug)]
pub struct LqrOnce {
    model: Exoskeleton,
    q: Mat4,
    r: f64,
    x_op: Vec4,
    u_op: Vec2,
    feedforward: bool,
    p: Mat4,
    k: Gain,
    limit: TorqueLimit,
}

impl LqrOnce {
    /// Solves the Riccati equation once at (x_op, u_op). Fails on a non-PSD or non-finite Q,
    /// r ≤ 0, a non-finite operating point, or when no stabilizing positive definite P exists.
    pub fn new(
        model: Exoskeleton,
        q: &Mat4,
        r: f64,
        x_op: &Vec4,
        u_op: &Vec2,
        feedforward: bool,
        limit: TorqueLimit,
    ) -> Result<Self, ConfigError> {
        if !q.iter().all(|v| v.is_finite()) || crate::filter::psd(q, "Q").is_err() {
            return Err(ConfigError::Setting { name: "Q", allowed: "finite, symmetric positive semidefinite 4x4" });
        }
        if !(r.is_finite() && r > 0.0) {
            return Err(ConfigError::Setting { name: "r", allowed: "finite and > 0" });
        }
        let lin = model.jacobians(x_op, u_op).map_err(ConfigError::Model)?;
        let s = lin.b * lin.b.transpose() * (2.0 / r);
        let s = (s + s.transpose()) * 0.5;
        let sol = riccati::solve(&lin.a, &s, q, &RiccatiSettings::default()).map_err(ConfigError::Riccati)?;
        let k = lin.b.transpose() * sol.p / r;
        Ok(Self { model, q: *q, r, x_op: *x_op, u_op: *u_op, feedforward, p: sol.p, k, limit })
    }

    /// The fixed gain K = (1/r)BᵀP (2×4).
    pub fn gain(&self) -> &Gain {
        &self.k
    }

    /// The Riccati solution P at the operating point.
    pub fn p(&self) -> &Mat4 {
        &self.p
    }

    /// The state weight Q and the input weight r of the design.
    pub fn weights(&self) -> (&Mat4, f64) {
        (&self.q, self.r)
    }

    /// The operating point (x_op, u_op) of the linearization.
    pub fn operating_point(&self) -> (&Vec4, &Vec2) {
        (&self.x_op, &self.u_op)
    }

    pub fn feedforward(&self) -> bool {
        self.feedforward
    }

    pub fn model(&self) -> &Exoskeleton {
        &self.model
    }

    pub fn limit(&self) -> TorqueLimit {
        self.limit
    }
}

impl JointController for LqrOnce {
    fn reset(&mut self, _x0: &Vec4) {}

    fn update(&mut self, x_hat: &Vec4, reference: &RefPoint) -> Command {
        let base = if self.feedforward {
            self.model.inverse_dynamics(&reference.q, &reference.dq, &reference.ddq)
        } else {
            self.u_op
        };
        self.limit.command(base - self.k * (x_hat - reference.state()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::model;

    #[test]
    fn on_the_reference_every_baseline_outputs_the_inverse_dynamics() {
        let m = model();
        let reference = RefPoint { q: Vec2::new(0.3, 0.7), dq: Vec2::new(0.5, -1.0), ddq: Vec2::new(2.0, -3.0) };
        let x = reference.state();
        let tau = m.inverse_dynamics(&reference.q, &reference.dq, &reference.ddq);
        let gains = Vec2::new(100.0, 100.0);
        let limit = TorqueLimit::default();
        let mut ct = ComputedTorque { model: m, kp: gains, kd: gains, limit };
        let mut smc = SlidingMode { model: m, lambda: gains, gain: gains, boundary: Vec2::new(0.1, 0.1), limit };
        assert!((ct.update(&x, &reference).torque - tau).norm() < 1e-12 * tau.norm());
        assert!((smc.update(&x, &reference).torque - tau).norm() < 1e-12 * tau.norm());
        let mut pd = PdGravity { model: m, kp: gains, kd: gains, limit };
        assert!((pd.update(&x, &reference).torque - m.gravity(&reference.q)).norm() < 1e-12);
    }

    #[test]
    fn lqr_once_is_the_hinf_gain_as_rho_grows() {
        use crate::hinf::{HinfController, HinfSettings};
        let m = model();
        let q = Mat4::from_diagonal(&Vec4::new(1e4, 10.0, 1e4, 10.0));
        let (x_op, u_op) = (Vec4::new(0.2, 0.0, 0.4, 0.0), m.gravity(&Vec2::new(0.2, 0.4)));
        let Ok(lqr) = LqrOnce::new(m, &q, 0.01, &x_op, &u_op, true, TorqueLimit::default()) else { unreachable!() };
        let mut last = f64::INFINITY;
        for rho in [1e2, 1e3, 1e4] {
            let settings = HinfSettings { q, r: 0.01, rho, ..HinfSettings::default() };
            let Ok(h) = HinfController::new(m, settings) else { unreachable!() };
            let Ok(point) = h.gain_at(&x_op, &u_op) else { unreachable!() };
            let gap = (point.k - lqr.gain()).norm() / lqr.gain().norm();
            assert!(gap < last / 50.0, "rho = {rho}: {gap:e}");
            last = gap;
        }
        // The gap is O(ρ⁻²): about 2e-7 at ρ = 1e4.
        assert!(last < 1e-6, "{last:e}");
        // Feedforward on the reference: the inverse dynamics; without it u_op.
        let reference = RefPoint { q: Vec2::new(0.3, 0.7), dq: Vec2::new(0.5, -1.0), ddq: Vec2::new(2.0, -3.0) };
        let mut ff = lqr;
        let tau = m.inverse_dynamics(&reference.q, &reference.dq, &reference.ddq);
        assert!((ff.update(&reference.state(), &reference).torque - tau).norm() < 1e-12 * tau.norm());
        let Ok(mut plain) = LqrOnce::new(m, &q, 0.01, &x_op, &u_op, false, TorqueLimit::default()) else {
            unreachable!()
        };
        assert_eq!(plain.update(&reference.state(), &reference).torque, u_op);
        assert!(matches!(
            LqrOnce::new(m, &q, 0.0, &x_op, &u_op, true, TorqueLimit::default()),
            Err(ConfigError::Setting { name: "r", .. })
        ));
    }

    #[test]
    fn saturation_and_non_finite_guard() {
        let limit = TorqueLimit(Vec2::new(100.0, 60.0));
        assert_eq!(limit.command(Vec2::new(500.0, -500.0)).torque, Vec2::new(100.0, -60.0));
        let c = limit.command(Vec2::new(f64::NAN, 0.0));
        assert_eq!((c.torque, c.status), (Vec2::zeros(), ControlStatus::NonFiniteInput));
    }
}
