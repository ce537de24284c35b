//! The controllers a user would otherwise pick, behind the same [`JointController`]
//! interface as the H∞ controller, for side-by-side comparisons. Errors are e = q − q_d.

use crate::control::{Command, ControlStatus, JointController, RefPoint};
use crate::model::{split, Exoskeleton};
use crate::types::{Vec2, Vec4};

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
        let l = self.0;
        Command { torque: Vec2::new(u[0].clamp(-l[0], l[0]), u[1].clamp(-l[1], l[1])), ..Command::default() }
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
        let sat = Vec2::new((s[0] / self.boundary[0]).clamp(-1.0, 1.0), (s[1] / self.boundary[1]).clamp(-1.0, 1.0));
        let v = reference.ddq - self.lambda.component_mul(&de) - self.gain.component_mul(&sat);
        self.limit.command(self.model.inverse_dynamics(&q, &dq, &v))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::ExoParams;

    fn model() -> Exoskeleton {
        match Exoskeleton::new(ExoParams::adult_default()) {
            Ok(m) => m,
            Err(e) => unreachable!("{e}"),
        }
    }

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
    fn saturation_and_non_finite_guard() {
        let limit = TorqueLimit(Vec2::new(100.0, 60.0));
        assert_eq!(limit.command(Vec2::new(500.0, -500.0)).torque, Vec2::new(100.0, -60.0));
        let c = limit.command(Vec2::new(f64::NAN, 0.0));
        assert_eq!((c.torque, c.status), (Vec2::zeros(), ControlStatus::NonFiniteInput));
    }
}
