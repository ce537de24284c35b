//! The controller as a robotics framework hosts it (the ros2_control `controller_interface`
//! lifecycle): `configure` reads and validates the settings and may fail; `activate` resets the
//! filter and the controller at the present state; `update` is real-time safe — no allocation,
//! no panic, bounded time through fixed iteration caps — and returns a status; `deactivate`
//! stops commanding. Interfaces are named `<joint>/<interface>`.
//!
//! Sign at the hardware: efforts are the generalized torques τ1 (hip) and τ2 (knee) conjugate to
//! θ1 and θ2. Because θ2 is measured the other way round from the shank's absolute angle, a
//! knee motor torque τk that turns the shank the same way as a positive θ1 is τk = −τ2.

use crate::control::{ControlStatus, EstimatorStatus, JointController, StateEstimator, Trajectory};
use crate::filter::{FilterSettings, HinfKalmanFilter};
use crate::hinf::{ConfigError, HinfController, HinfSettings};
use crate::model::Exoskeleton;
use crate::params::ParamError;
use crate::safety::{Safe, SafetyFlags, SafetySettings};
use crate::types::{Mat4, Vec2, Vec4};

/// State interfaces read every update, in the order of [`JointMeasurement`].
pub const STATE_INTERFACES: [&str; 2] = ["hip/position", "knee/position"];
/// State interfaces the controller exports (estimated), in the order of [`EffortCommand::estimate`].
pub const ESTIMATED_INTERFACES: [&str; 4] = ["hip/position", "hip/velocity", "knee/position", "knee/velocity"];
/// Command interfaces written every update, in the order of [`EffortCommand`].
pub const COMMAND_INTERFACES: [&str; 2] = ["hip/effort", "knee/effort"];

/// The `hip/position` and `knee/position` state interfaces \[rad\] (θ1, θ2). A measurement with
/// a non-finite position is *missing*: the filter predicts through it (time update only) and the
/// safety layer's watchdog counts it.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct JointMeasurement {
    pub hip_position: f64,
    pub knee_position: f64,
}

impl JointMeasurement {
    /// A missing measurement (NaN positions): what to pass when no sample arrived in time.
    pub const MISSING: Self = Self { hip_position: f64::NAN, knee_position: f64::NAN };

    /// Whether both positions are finite.
    pub fn arrived(&self) -> bool {
        self.hip_position.is_finite() && self.knee_position.is_finite()
    }
}

/// The `hip/effort` and `knee/effort` command interfaces [N·m] (τ1, τ2), and the estimate.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct EffortCommand {
    pub hip_effort: f64,
    pub knee_effort: f64,
    /// The state estimate x̂ = [θ1, θ̇1, θ2, θ̇2] behind the command.
    pub estimate: Vec4,
}

/// Everything `configure` needs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LifecycleSettings {
    /// Update rate \[Hz\]; the controller's and the filter's sample period is its inverse.
    pub update_rate_hz: f64,
    /// The H∞ controller (its `dt` is overwritten by 1 / `update_rate_hz`).
    pub controller: HinfSettings,
    /// The H∞ filter.
    pub filter: FilterSettings,
    /// RK4 substeps of the filter's time update.
    pub filter_substeps: u32,
    /// Initial estimation-error covariance of the filter.
    pub filter_p0: Mat4,
}

/// Why `configure` or `activate` refused.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LifecycleError {
    Parameter(ParamError),
    Controller(ConfigError),
    /// The call does not fit the present lifecycle state.
    WrongState {
        expected: LifecycleState,
        found: LifecycleState,
    },
}

impl core::fmt::Display for LifecycleError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Parameter(e) => write!(f, "{e}"),
            Self::Controller(e) => write!(f, "{e}"),
            Self::WrongState { expected, found } => {
                write!(f, "lifecycle: expected state {expected:?}, found {found:?}")
            }
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for LifecycleError {}

/// The lifecycle states (ros2_control's unconfigured / inactive / active).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum LifecycleState {
    #[default]
    Unconfigured,
    Inactive,
    Active,
}

/// What one `update` did. Every status comes with finite efforts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum UpdateStatus {
    Ok,
    /// Not active: zero efforts written.
    Inactive,
    /// `dt` differs from the configured period by more than 1 %: the update ran with the
    /// configured period (the filter's model is discretized for it).
    PeriodMismatch,
    /// The controller or the estimator degraded (held gain, rejected measurement, …).
    Degraded {
        controller: ControlStatus,
        estimator: EstimatorStatus,
    },
}

/// The H∞ controller and filter behind the lifecycle interface, tracking `T`.
#[derive(Clone, Debug)]
pub struct ExoController<T: Trajectory> {
    model: Exoskeleton,
    reference: T,
    state: LifecycleState,
    parts: Option<(Safe<HinfController>, HinfKalmanFilter)>,
    period: f64,
    u_prev: Vec2,
    /// The safety layer's settings (its `dt` is overwritten by the period).
    safety: SafetySettings,
}

impl<T: Trajectory> ExoController<T> {
    /// `on_init`: the model and the reference to track; nothing is solved yet.
    pub fn new(model: Exoskeleton, reference: T) -> Self {
        Self {
            model,
            reference,
            state: LifecycleState::Unconfigured,
            parts: None,
            period: 0.0,
            u_prev: Vec2::zeros(),
            safety: SafetySettings::unlimited(),
        }
    }

    /// The safety layer between the controller and the efforts ([`crate::safety`]). Without
    /// this call it is [`SafetySettings::unlimited`] (only the non-finite guard); a deployment
    /// should set e.g. [`SafetySettings::default`]. Its `dt` is overwritten by the configured
    /// period. Allowed when not active; takes effect at once if already configured (the
    /// latched faults are cleared).
    pub fn set_safety(&mut self, safety: &SafetySettings) -> Result<(), LifecycleError> {
        if self.state == LifecycleState::Active {
            return Err(LifecycleError::WrongState { expected: LifecycleState::Inactive, found: self.state });
        }
        let dt = if self.period > 0.0 { self.period } else { safety.dt };
        let settings = SafetySettings { dt, ..*safety };
        settings.validate().map_err(LifecycleError::Parameter)?;
        if let Some((controller, _)) = self.parts.as_mut() {
            *controller =
                Safe::new(controller.inner().clone(), self.model, settings).map_err(LifecycleError::Parameter)?;
        }
        self.safety = settings;
        Ok(())
    }

    /// The safety layer's flags of the last update (latched faults included).
    pub fn safety_flags(&self) -> SafetyFlags {
        self.parts.as_ref().map_or(SafetyFlags::NONE, |(c, _)| c.flags())
    }

    /// Clears the safety layer's latched faults (see [`Safe::clear_faults`]); `activate`
    /// clears them too.
    pub fn clear_faults(&mut self) {
        if let Some((controller, _)) = self.parts.as_mut() {
            controller.clear_faults();
        }
    }

    pub fn state(&self) -> LifecycleState {
        self.state
    }

    /// The model the controller and the filter are built on.
    pub fn model(&self) -> &Exoskeleton {
        &self.model
    }

    /// Configured update rate \[Hz\] (0 before `configure`).
    pub fn update_rate_hz(&self) -> f64 {
        if self.period > 0.0 {
            1.0 / self.period
        } else {
            0.0
        }
    }

    /// `on_configure`: validates the settings, solves the first Riccati equation, builds the
    /// filter. Allowed when unconfigured or inactive.
    pub fn configure(&mut self, settings: &LifecycleSettings) -> Result<(), LifecycleError> {
        if self.state == LifecycleState::Active {
            return Err(LifecycleError::WrongState { expected: LifecycleState::Inactive, found: self.state });
        }
        let rate = settings.update_rate_hz;
        if !(rate.is_finite() && rate > 0.0) {
            return Err(LifecycleError::Parameter(ParamError {
                field: "update_rate_hz",
                value: rate,
                allowed: "finite and > 0",
            }));
        }
        let period = 1.0 / rate;
        let controller = HinfController::new(self.model, HinfSettings { dt: period, ..settings.controller })
            .map_err(LifecycleError::Controller)?;
        let controller = Safe::new(controller, self.model, SafetySettings { dt: period, ..self.safety })
            .map_err(LifecycleError::Parameter)?;
        let filter = HinfKalmanFilter::new(
            self.model,
            period,
            settings.filter_substeps,
            settings.filter,
            Vec4::zeros(),
            settings.filter_p0,
        )
        .map_err(LifecycleError::Parameter)?;
        self.parts = Some((controller, filter));
        self.period = period;
        self.state = LifecycleState::Inactive;
        Ok(())
    }

    /// `on_activate`: resets the filter and the controller at the present state `x0`.
    pub fn activate(&mut self, x0: &Vec4) -> Result<(), LifecycleError> {
        let Some((controller, filter)) = self.parts.as_mut().filter(|_| self.state == LifecycleState::Inactive) else {
            return Err(LifecycleError::WrongState { expected: LifecycleState::Inactive, found: self.state });
        };
        controller.reset(x0);
        filter.reset(x0);
        self.u_prev = Vec2::zeros();
        self.state = LifecycleState::Active;
        Ok(())
    }

    /// `on_deactivate`: stops commanding (efforts zero from now on).
    pub fn deactivate(&mut self) {
        if self.state == LifecycleState::Active {
            self.state = LifecycleState::Inactive;
        }
    }

    /// The real-time update at time `t` \[s\] over the period `dt` \[s\]: filter the measured
    /// angles, sample the reference, compute and write the efforts through the safety layer.
    /// A missing measurement ([`JointMeasurement::MISSING`], any non-finite position) is
    /// predicted through; past the safety layer's `watchdog_samples` in a row its watchdog
    /// latches a fault and the efforts are its safe torque (status `Degraded` with
    /// `ControlStatus::Faulted`).
    pub fn update(
        &mut self,
        t: f64,
        dt: f64,
        measurement: &JointMeasurement,
        command: &mut EffortCommand,
    ) -> UpdateStatus {
        let Some((controller, filter)) = self.parts.as_mut().filter(|_| self.state == LifecycleState::Active) else {
            *command = EffortCommand::default();
            return UpdateStatus::Inactive;
        };
        let y = Vec2::new(measurement.hip_position, measurement.knee_position);
        controller.measurement(measurement.arrived());
        let x_hat = StateEstimator::update(filter, &y, &self.u_prev);
        let out = controller.update(&x_hat, &self.reference.at(t));
        self.u_prev = out.torque;
        *command = EffortCommand { hip_effort: out.torque[0], knee_effort: out.torque[1], estimate: x_hat };
        let estimator = filter.status();
        if out.status != ControlStatus::Ok || estimator != EstimatorStatus::Ok {
            UpdateStatus::Degraded { controller: out.status, estimator }
        } else if dt.is_nan() || (dt - self.period).abs() > 0.01 * self.period {
            UpdateStatus::PeriodMismatch
        } else {
            UpdateStatus::Ok
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::ExoParams;
    use crate::trajectory::Constant;
    use crate::types::Mat2;

    fn settings() -> LifecycleSettings {
        LifecycleSettings {
            update_rate_hz: 1000.0,
            controller: HinfSettings::default(),
            filter: FilterSettings::new(
                Mat4::from_diagonal(&Vec4::new(1e-10, 1e-5, 1e-10, 1e-5)),
                Mat2::identity() * 1e-6,
            ),
            filter_substeps: 2,
            filter_p0: Mat4::identity() * 1e-4,
        }
    }

    #[test]
    fn lifecycle_order_is_enforced() {
        let Ok(model) = Exoskeleton::new(ExoParams::adult_default()) else { unreachable!() };
        let mut c = ExoController::new(model, Constant(Vec2::new(0.2, 0.3)));
        let mut cmd = EffortCommand::default();
        let m = JointMeasurement { hip_position: 0.2, knee_position: 0.3 };
        assert_eq!(c.update(0.0, 1e-3, &m, &mut cmd), UpdateStatus::Inactive);
        assert!(matches!(c.activate(&Vec4::zeros()), Err(LifecycleError::WrongState { .. })));
        assert_eq!(c.configure(&settings()), Ok(()));
        assert!((c.update_rate_hz() - 1000.0).abs() < 1e-9);
        let x0 = Vec4::new(0.2, 0.0, 0.3, 0.0);
        assert_eq!(c.activate(&x0), Ok(()));
        assert_eq!(c.update(0.0, 1e-3, &m, &mut cmd), UpdateStatus::Ok);
        // At rest on the reference the effort is the gravity torque.
        let g = model.gravity(&Vec2::new(0.2, 0.3));
        assert!((Vec2::new(cmd.hip_effort, cmd.knee_effort) - g).norm() < 1e-9 * g.norm());
        assert_eq!(c.update(1e-3, 2e-3, &m, &mut cmd), UpdateStatus::PeriodMismatch);
        let bad = JointMeasurement { hip_position: f64::NAN, knee_position: 0.3 };
        assert!(matches!(c.update(2e-3, 1e-3, &bad, &mut cmd), UpdateStatus::Degraded { .. }));
        assert!(cmd.hip_effort.is_finite() && cmd.knee_effort.is_finite());
        assert!(matches!(c.configure(&settings()), Err(LifecycleError::WrongState { .. })));
        c.deactivate();
        assert_eq!(c.update(3e-3, 1e-3, &m, &mut cmd), UpdateStatus::Inactive);
        assert_eq!((cmd.hip_effort, cmd.knee_effort), (0.0, 0.0));
    }

    #[test]
    fn watchdog_predicts_through_k_missing_measurements_then_faults() {
        let Ok(model) = Exoskeleton::new(ExoParams::adult_default()) else { unreachable!() };
        let mut c = ExoController::new(model, Constant(Vec2::new(0.2, 0.3)));
        assert_eq!(c.configure(&settings()), Ok(()));
        let safety = SafetySettings { watchdog_samples: 5, ..SafetySettings::default() };
        assert_eq!(c.set_safety(&safety), Ok(()));
        let bad = SafetySettings { barrier_margin: -1.0, ..safety };
        assert!(matches!(
            c.set_safety(&bad),
            Err(LifecycleError::Parameter(ParamError { field: "barrier_margin", .. }))
        ));
        let x0 = Vec4::new(0.2, 0.0, 0.3, 0.0);
        assert_eq!(c.activate(&x0), Ok(()));
        assert!(matches!(c.set_safety(&safety), Err(LifecycleError::WrongState { .. })));
        let mut cmd = EffortCommand::default();
        let m = JointMeasurement { hip_position: 0.2, knee_position: 0.3 };
        for k in 0..100 {
            c.update(k as f64 * 1e-3, 1e-3, &m, &mut cmd);
        }
        let held = Vec2::new(cmd.hip_effort, cmd.knee_effort);
        for k in 0..5 {
            let status = c.update(0.1 + k as f64 * 1e-3, 1e-3, &JointMeasurement::MISSING, &mut cmd);
            let expected = UpdateStatus::Degraded {
                controller: ControlStatus::Ok,
                estimator: EstimatorStatus::MeasurementRejected,
            };
            assert_eq!(status, expected);
            assert!(c.safety_flags().contains(SafetyFlags::MEASUREMENT_MISSING));
            // At rest the prediction stays at rest: the torque is still the gravity hold.
            assert!((Vec2::new(cmd.hip_effort, cmd.knee_effort) - held).norm() < 1e-6 * held.norm());
        }
        let status = c.update(0.105, 1e-3, &JointMeasurement::MISSING, &mut cmd);
        assert!(matches!(status, UpdateStatus::Degraded { controller: ControlStatus::Faulted, .. }));
        assert!(c.safety_flags().contains(SafetyFlags::FAULT_WATCHDOG));
        assert_eq!((cmd.hip_effort, cmd.knee_effort), (0.0, 0.0));
        // Latched while measurements are back, until cleared.
        assert!(matches!(c.update(0.106, 1e-3, &m, &mut cmd), UpdateStatus::Degraded { .. }));
        c.clear_faults();
        assert_eq!(c.update(0.107, 1e-3, &m, &mut cmd), UpdateStatus::Ok);
        assert!(cmd.hip_effort.abs() <= 10.0 + 1e-12, "rate-limited restart from zero");
    }
}
