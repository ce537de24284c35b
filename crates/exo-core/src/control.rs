//! The interface every joint controller implements, so that the H∞ controller and the
//! baselines run in the same simulator and the same real-time loop.

use crate::safety::SafetyFlags;
use crate::types::{Vec2, Vec4};

/// A point of the desired joint trajectory: q_d, q̇_d and q̈_d (the feedforward needs q̈_d).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct RefPoint {
    pub q: Vec2,
    pub dq: Vec2,
    pub ddq: Vec2,
}

impl RefPoint {
    /// The desired state x_d = [q_d1, q̇_d1, q_d2, q̇_d2].
    pub fn state(&self) -> Vec4 {
        crate::model::join(&self.q, &self.dq)
    }
}

/// A desired joint trajectory, defined for every t (held constant outside its span).
pub trait Trajectory {
    fn at(&self, t: f64) -> RefPoint;
}

/// How a control update went. Anything but `Ok` still comes with a finite torque.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ControlStatus {
    #[default]
    Ok,
    /// The gain could not be updated this tick (e.g. the Riccati equation had no valid
    /// solution); the last valid gain was used.
    HeldLastGain,
    /// The input (estimate or reference) was not finite; the safe torque was output.
    NonFiniteInput,
    /// A safety fault is latched (see [`crate::safety`]): the safe torque was output.
    Faulted,
}

/// Per-tick diagnostics. Controllers without a Riccati equation leave those fields at zero.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Diagnostics {
    /// Lyapunov function V = ½ eᵀ P e (0 for controllers without a P).
    pub lyapunov: f64,
    /// Relative residual of the Riccati solve.
    pub residual: f64,
    /// Riccati iterations this tick (QR sweeps or Newton steps).
    pub iterations: u32,
    /// Solver path code (see the controller's documentation); 0 when not applicable.
    pub path: u8,
}

/// u limited joint by joint to [−limit, limit] (a NaN entry stays NaN for the caller's check).
pub(crate) fn saturate(u: Vec2, limit: Vec2) -> Vec2 {
    Vec2::new(crate::float::clamp(u[0], -limit[0], limit[0]), crate::float::clamp(u[1], -limit[1], limit[1]))
}

/// One controller output.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Command {
    /// Joint torques [τ1, τ2], always finite and within the controller's limits.
    pub torque: Vec2,
    pub status: ControlStatus,
    pub diagnostics: Diagnostics,
}

/// A joint-torque controller updated once per sample.
pub trait JointController {
    /// Prepares for a run starting at state `x0` (clears warm starts and held torques).
    fn reset(&mut self, x0: &Vec4);
    /// The torque for the state estimate `x_hat` and the reference at this sample.
    fn update(&mut self, x_hat: &Vec4, reference: &RefPoint) -> Command;
    /// Told before each `update` whether this sample's measurement arrived (`false`: missing,
    /// the estimate is a prediction). The safety layer's watchdog counts these; other
    /// controllers ignore it.
    fn measurement(&mut self, _arrived: bool) {}
    /// The safety layer's flags of the last update ([`SafetyFlags::NONE`] without one).
    fn safety_flags(&self) -> SafetyFlags {
        SafetyFlags::NONE
    }
}

/// How the last estimator update went. Anything but `Ok` still comes with a finite estimate.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum EstimatorStatus {
    #[default]
    Ok,
    /// The robust bound could not be honoured this sample (e.g. the H∞ filter's existence
    /// condition failed) and a fallback update was used.
    BoundFallback,
    /// The measurement was not finite; the prediction was kept as the estimate.
    MeasurementRejected,
    /// The time update failed (non-finite estimate or torque); the last estimate was held.
    PredictionFailed,
}

/// A state estimator fed the measured joint angles once per sample.
pub trait StateEstimator {
    /// Starts from the estimate `x0`.
    fn reset(&mut self, x0: &Vec4);
    /// The estimate after measuring `y` = [θ1, θ2]; `u_prev` is the torque applied over the
    /// last sample.
    fn update(&mut self, y: &Vec2, u_prev: &Vec2) -> Vec4;
    /// The status of the last `update` (estimators that cannot fail keep the default).
    fn status(&self) -> EstimatorStatus {
        EstimatorStatus::Ok
    }
}
