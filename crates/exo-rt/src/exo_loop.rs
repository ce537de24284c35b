//! The exoskeleton's control task in a fixed-rate loop: each tick reads the simulated plant's
//! joint angles, runs the lifecycle `update` (H∞ filter + linearization + Riccati + gain),
//! then advances the plant by one period (RK4). The controller's own compute time is timed
//! separately from the whole tick (which includes the plant simulation).

use exo_core::control::Trajectory;
use exo_core::filter::FilterSettings;
use exo_core::hinf::HinfSettings;
use exo_core::lifecycle::{
    EffortCommand, ExoController, JointMeasurement, LifecycleError, LifecycleSettings, UpdateStatus,
};
use exo_core::trajectory::{Multisine, Sine};
use exo_core::types::{Mat2, Mat4, Vec2, Vec4};
use exo_core::{plant, ExoParams, Exoskeleton};
use serde::Serialize;

use crate::{now_ns, run_fixed_rate, LoopOptions, LoopStats, Summary};

/// Gait-like hip and knee motion at 0.9 Hz (the first two harmonics of a free-speed stride).
static HIP: [Sine; 2] =
    [Sine { amplitude: 0.35, frequency_hz: 0.9, phase: 0.0 }, Sine { amplitude: 0.05, frequency_hz: 1.8, phase: 0.5 }];
static KNEE: [Sine; 2] =
    [Sine { amplitude: 0.45, frequency_hz: 0.9, phase: -1.2 }, Sine { amplitude: 0.15, frequency_hz: 1.8, phase: 0.3 }];

/// The report of one loop run.
#[derive(Clone, Debug, Serialize)]
pub struct ExoLoopReport {
    pub timing: LoopStats,
    /// Compute time of the controller update alone (filter + Riccati + gain) [µs].
    pub controller_compute_us: Summary,
    /// Updates whose status was not `Ok`.
    pub degraded_updates: usize,
    /// RMS tracking error of θ1 and θ2 over the run [rad].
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
        filter_substeps: 2,
        filter_p0: Mat4::identity() * 1e-4,
    }
}

/// Runs the control task for `options.ticks` ticks against the simulated default leg.
pub fn run(options: &LoopOptions) -> Result<ExoLoopReport, LifecycleError> {
    let model = Exoskeleton::new(ExoParams::adult_default()).map_err(LifecycleError::Parameter)?;
    let reference = Multisine::new(Vec2::new(0.2, 0.5), [&HIP, &KNEE]).map_err(LifecycleError::Parameter)?;
    let mut controller = ExoController::new(model, reference);
    controller.configure(&default_settings(options.rate_hz))?;
    let x0 = reference.at(0.0).state();
    controller.activate(&x0)?;

    let dt = 1.0 / options.rate_hz;
    let mut x = x0;
    let mut command = EffortCommand::default();
    let mut control_us = Vec::with_capacity(options.ticks);
    let mut degraded = 0;
    let mut squared = [0.0; 2];
    let timing = run_fixed_rate(options, |k| {
        let t = k as f64 * dt;
        let measurement = JointMeasurement { hip_position: x[0], knee_position: x[2] };
        let start = now_ns();
        let status = controller.update(t, dt, &measurement, &mut command);
        control_us.push((now_ns() - start) as f64 / 1e3);
        if status != UpdateStatus::Ok {
            degraded += 1;
        }
        let reference_q = reference.at(t).q;
        squared[0] += (x[0] - reference_q[0]).powi(2);
        squared[1] += (x[2] - reference_q[1]).powi(2);
        let u = Vec2::new(command.hip_effort, command.knee_effort);
        // A failed plant step (non-finite state) freezes the plant; the report shows the error.
        if let Ok(next) = plant::step(&model, &x, &u, &Vec2::zeros(), dt, 4) {
            x = next;
        }
    });
    controller.deactivate();
    let n = options.ticks.max(1) as f64;
    Ok(ExoLoopReport {
        timing,
        controller_compute_us: Summary::of(&mut control_us),
        degraded_updates: degraded,
        rms_error: [(squared[0] / n).sqrt(), (squared[1] / n).sqrt()],
    })
}
