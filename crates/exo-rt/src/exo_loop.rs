//! The exoskeleton's control task in a fixed-rate loop: each tick reads the simulated plant's
//! joint angles, runs the lifecycle `update` (H∞ filter + linearization + Riccati + gain),
//! then advances the plant by one period (RK4). The controller's own compute time is timed
//! separately from the whole tick (which includes the plant simulation).

use exo_core::control::Trajectory;
use exo_core::filter::{FilterSettings, DEFAULT_SUBSTEPS};
use exo_core::hinf::HinfSettings;
use exo_core::lifecycle::{
    EffortCommand, ExoController, JointMeasurement, LifecycleError, LifecycleSettings, UpdateStatus,
};
use exo_core::trajectory::{gait, Multisine, Sine};
use exo_core::types::{Mat2, Mat4, Vec2, Vec4};
use exo_core::{plant, ExoParams, Exoskeleton};
use serde::Serialize;

use crate::{now_ns, run_fixed_rate, LoopOptions, LoopStats, PeriodicTask, Summary};

/// The reference of the loop: [`exo_core::trajectory::gait`].
type Gait = Multisine<&'static [Sine; 2]>;

/// The report of one loop run.
#[derive(Clone, Debug, Serialize)]
pub struct ExoLoopReport {
    pub timing: LoopStats,
    /// Compute time of the controller update alone (filter + Riccati + gain) \[µs\].
    pub controller_compute_us: Summary,
    /// Updates whose status was not `Ok`.
    pub degraded_updates: usize,
    /// RMS tracking error of θ1 and θ2 over the run \[rad\].
    pub rms_error: [f64; 2],
}

/// The default settings of the loop: the H∞ design of the README at `rate_hz`.
pub fn default_settings(rate_hz: f64) -> LifecycleSettings {
    LifecycleSettings {
        update_rate_hz: rate_hz,
        controller: HinfSettings { rho: 8.0, torque_limit: Vec2::new(150.0, 100.0), ..HinfSettings::default() },
        filter: FilterSettings {
            theta: 1e-3,
            ..FilterSettings::new(Mat4::from_diagonal(&Vec4::new(1e-10, 1e-5, 1e-10, 1e-5)), Mat2::identity() * 1e-6)
        },
        filter_substeps: DEFAULT_SUBSTEPS,
        filter_p0: Mat4::identity() * 1e-4,
    }
}

/// The control task against the simulated plant, with its bookkeeping.
struct ControlTask {
    model: Exoskeleton,
    reference: Gait,
    controller: ExoController<Gait>,
    /// The copy the dry run of [`PeriodicTask::prepare`] updates (when `prewarm`).
    scratch: ExoController<Gait>,
    prewarm: bool,
    dt: f64,
    /// The plant state; its angles are the next measurement.
    x: Vec4,
    last_measurement: JointMeasurement,
    command: EffortCommand,
    control_us: Vec<f64>,
    degraded: usize,
    squared: [f64; 2],
}

impl PeriodicTask for ControlTask {
    /// The dry run: the same update on a copy of the controller with the last measurement (the
    /// next one is not available before the deadline), its command discarded.
    fn prepare(&mut self, k: usize) {
        if self.prewarm {
            self.scratch.clone_from(&self.controller);
            let mut discarded = EffortCommand::default();
            self.scratch.update(k as f64 * self.dt, self.dt, &self.last_measurement, &mut discarded);
        }
    }

    fn tick(&mut self, k: usize) {
        let t = k as f64 * self.dt;
        let measurement = JointMeasurement { hip_position: self.x[0], knee_position: self.x[2] };
        let start = now_ns();
        let status = self.controller.update(t, self.dt, &measurement, &mut self.command);
        self.control_us.push((now_ns() - start) as f64 / 1e3);
        if status != UpdateStatus::Ok {
            self.degraded += 1;
        }
        self.last_measurement = measurement;
        let reference_q = self.reference.at(t).q;
        self.squared[0] += (self.x[0] - reference_q[0]).powi(2);
        self.squared[1] += (self.x[2] - reference_q[1]).powi(2);
        let u = Vec2::new(self.command.hip_effort, self.command.knee_effort);
        // A failed plant step (non-finite state) freezes the plant; the report shows the error.
        if let Ok(next) = plant::step(&self.model, &self.x, &u, &Vec2::zeros(), self.dt, 4) {
            self.x = next;
        }
    }
}

/// Runs the control task for `options.ticks` ticks against the simulated default leg. With
/// `prewarm`, each wake-up first runs the update on a copy of the controller (see
/// [`PeriodicTask::prepare`]), so that the timed update starts with warm caches.
pub fn run(options: &LoopOptions, prewarm: bool) -> Result<ExoLoopReport, LifecycleError> {
    let model = Exoskeleton::new(ExoParams::adult_default()).map_err(LifecycleError::Parameter)?;
    let reference = gait();
    let mut controller = ExoController::new(model, reference);
    controller.configure(&default_settings(options.rate_hz))?;
    let x0 = reference.at(0.0).state();
    controller.activate(&x0)?;
    let mut task = ControlTask {
        model,
        reference,
        scratch: controller.clone(),
        controller,
        prewarm,
        dt: 1.0 / options.rate_hz,
        x: x0,
        last_measurement: JointMeasurement { hip_position: x0[0], knee_position: x0[2] },
        command: EffortCommand::default(),
        control_us: Vec::with_capacity(options.ticks),
        degraded: 0,
        squared: [0.0; 2],
    };
    let timing = run_fixed_rate(options, &mut task);
    task.controller.deactivate();
    let n = options.ticks.max(1) as f64;
    Ok(ExoLoopReport {
        timing,
        controller_compute_us: Summary::of(&mut task.control_us),
        degraded_updates: task.degraded,
        rms_error: [(task.squared[0] / n).sqrt(), (task.squared[1] / n).sqrt()],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_dry_run_leaves_the_control_unchanged() {
        let options = LoopOptions { rate_hz: 1000.0, ticks: 100, spin_ns: 50_000, cpu: None, fifo_priority: None };
        let run = |prewarm| match run(&options, prewarm) {
            Ok(report) => report,
            Err(e) => unreachable!("the default loop configures: {e}"),
        };
        let (plain, prewarmed) = (run(false), run(true));
        assert_eq!(plain.rms_error, prewarmed.rms_error);
        assert_eq!((plain.degraded_updates, prewarmed.degraded_updates), (0, 0));
        assert!(plain.rms_error[0] > 0.0 && plain.rms_error[0] < 1e-3);
    }
}
