//! exo-sim: the closed-loop simulator of exohinf.
//!
//! Every sample k (t = k dt): the joint angles are measured with Gaussian noise and a delay of
//! `delay_samples`; the estimator (if any) turns them into x̂; the controller gives u from x̂
//! and the reference; the plant — its own [`Exoskeleton`], which may differ from the
//! controller's model — is integrated over [t, t + dt) under the zero-order hold of u plus the
//! external disturbance ([`exo_core::plant::step`], RK4 with `substeps`). Injected faults
//! ([`Fault`], `SimConfig::faults`) act on the measurement, the actuators and the plant.

use std::collections::VecDeque;

use exo_core::control::{ControlStatus, Diagnostics, EstimatorStatus, JointController, StateEstimator, Trajectory};
use exo_core::safety::SafetyFlags;
use exo_core::types::{Mat4, Vec2, Vec4};
use exo_core::{plant, Exoskeleton, ModelError, ParamError};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

pub mod batch;
mod disturbance;
mod faults;
mod metrics;

pub use disturbance::Disturbance;
use disturbance::DisturbanceSource;
pub use faults::{loaded_params, Fault, FaultKind, Joint, FAULT_NAMES};
pub use metrics::{Metrics, Tracking, SETTLING_FLOOR, SETTLING_FRACTION};

/// The most samples one run may have (memory for the recorded columns is reserved up front).
pub const MAX_TICKS: usize = 10_000_000;

/// How to run a simulation. `Default` gives 1 ms, 1 s, 4 substeps, from rest at x = 0, no
/// noise, no delay, no disturbance, seed 0.
#[derive(Clone, Debug, PartialEq)]
pub struct SimConfig {
    /// Sample (control) period \[s\] > 0.
    pub dt: f64,
    /// Run length \[s\]: round(duration/dt) samples, at least 1, at most [`MAX_TICKS`].
    pub duration: f64,
    /// RK4 steps per sample, ≥ 1.
    pub substeps: u32,
    /// Initial plant state.
    pub x0: Vec4,
    /// Initial estimate given to the estimator's and the controller's `reset` (None: x0).
    pub x_hat0: Option<Vec4>,
    /// Standard deviation of the angle measurement noise per joint \[rad\], ≥ 0.
    pub noise_std: [f64; 2],
    /// Sensor delay in samples: the measurement used at sample k was taken at k − delay (the
    /// first measurement stands in for the earlier ones). Less than the number of samples.
    pub delay_samples: usize,
    /// Seed of the ChaCha8 streams (0: measurement noise, 1: disturbance noise).
    pub seed: u64,
    pub disturbance: Option<Disturbance>,
    /// Injected faults (see [`Fault`]); empty: none.
    pub faults: Vec<Fault>,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            dt: 1e-3,
            duration: 1.0,
            substeps: 4,
            x0: Vec4::zeros(),
            x_hat0: None,
            noise_std: [0.0; 2],
            delay_samples: 0,
            seed: 0,
            disturbance: None,
            faults: Vec::new(),
        }
    }
}

/// A [`ParamError`] for `field`.
pub(crate) fn invalid(field: &'static str, value: f64, allowed: &'static str) -> ParamError {
    ParamError { field, value, allowed }
}

impl SimConfig {
    /// The number of samples, round(duration/dt).
    pub fn ticks(&self) -> usize {
        (self.duration / self.dt).round() as usize
    }

    pub fn validate(&self) -> Result<(), ParamError> {
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return Err(invalid("dt", self.dt, "finite and > 0"));
        }
        let ticks = self.duration / self.dt;
        if !(self.duration.is_finite() && ticks.round() >= 1.0 && ticks.round() <= MAX_TICKS as f64) {
            return Err(invalid("duration", self.duration, "finite, >= dt/2 and at most 1e7 samples"));
        }
        if self.substeps == 0 {
            return Err(invalid("substeps", 0.0, ">= 1"));
        }
        for (field, x) in [("x0", Some(self.x0)), ("x_hat0", self.x_hat0)] {
            if let Some(bad) = x.and_then(|x| x.iter().copied().find(|v| !v.is_finite())) {
                return Err(invalid(field, bad, "finite"));
            }
        }
        if let Some(&bad) = self.noise_std.iter().find(|s| !(s.is_finite() && **s >= 0.0)) {
            return Err(invalid("noise_std", bad, "finite and >= 0"));
        }
        if self.delay_samples >= self.ticks() {
            return Err(invalid("delay_samples", self.delay_samples as f64, "< the number of samples"));
        }
        self.faults.iter().try_for_each(Fault::validate)?;
        self.disturbance.as_ref().map_or(Ok(()), Disturbance::validate)
    }
}

/// How a run ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Outcome {
    Completed,
    /// The plant integration failed (the closed loop diverged to non-finite values) during the
    /// sample starting at `t`; the columns stop at that sample.
    PlantFailed {
        t: f64,
        error: ModelError,
    },
}

/// The recorded columns, one entry per sample.
#[derive(Clone, Debug, PartialEq)]
pub struct SimResult {
    pub dt: f64,
    /// Sample times k dt \[s\].
    pub t: Vec<f64>,
    /// Plant state at the sample.
    pub x: Vec<Vec4>,
    /// The estimate the controller used (without estimator: the delayed, noisy measured state).
    pub x_hat: Vec<Vec4>,
    /// Reference state [q_d1, q̇_d1, q_d2, q̇_d2].
    pub x_ref: Vec<Vec4>,
    /// Controller torque held over the sample.
    pub u: Vec<Vec2>,
    /// Disturbance torque applied over the sample (see [`Disturbance`]).
    pub d: Vec<Vec2>,
    /// d̃_ext = g(x) d: the external torques mapped into the state equation
    /// ẋ = f(x) + g(x)u + d̃ (g of the plant, at the sample). This is the part of the paper's
    /// d̃ due to external torques; model mismatch and linearization error are not included.
    pub d_tilde: Vec<Vec4>,
    /// The joint angles handed to the estimator (noisy, delayed, after the sensor faults; NaN
    /// at a dropout).
    pub y: Vec<Vec2>,
    pub diagnostics: Vec<Diagnostics>,
    pub control_status: Vec<ControlStatus>,
    /// Without an estimator: `Ok`, except `MeasurementRejected` at a dropout (the last
    /// estimate is held).
    pub estimator_status: Vec<EstimatorStatus>,
    /// The torque reaching the plant (the controller's, after the injected actuator faults).
    pub u_plant: Vec<Vec2>,
    /// The injected faults active at the sample: bits [`FaultKind::bit`], names [`FAULT_NAMES`].
    pub injected: Vec<u32>,
    /// The controller's safety flags after its update ([`SafetyFlags::NONE`] without a safety
    /// layer).
    pub safety: Vec<SafetyFlags>,
    pub outcome: Outcome,
}

impl SimResult {
    fn with_capacity(n: usize, dt: f64) -> Self {
        Self {
            dt,
            t: Vec::with_capacity(n),
            x: Vec::with_capacity(n),
            x_hat: Vec::with_capacity(n),
            x_ref: Vec::with_capacity(n),
            u: Vec::with_capacity(n),
            d: Vec::with_capacity(n),
            d_tilde: Vec::with_capacity(n),
            y: Vec::with_capacity(n),
            diagnostics: Vec::with_capacity(n),
            control_status: Vec::with_capacity(n),
            estimator_status: Vec::with_capacity(n),
            u_plant: Vec::with_capacity(n),
            injected: Vec::with_capacity(n),
            safety: Vec::with_capacity(n),
            outcome: Outcome::Completed,
        }
    }

    /// The figures of merit with state weight `q` for ∫‖e‖²_Q dt.
    pub fn metrics(&self, q: &Mat4) -> Metrics {
        let count = |s: &EstimatorStatus| self.estimator_status.iter().filter(|e| *e == s).count();
        Metrics {
            tracking: Tracking::compute(self.dt, &self.x, &self.x_ref, &self.u, &self.d_tilde, q),
            control_not_ok: self.control_status.iter().filter(|s| **s != ControlStatus::Ok).count(),
            estimator_fallbacks: count(&EstimatorStatus::BoundFallback),
            estimator_failures: count(&EstimatorStatus::MeasurementRejected)
                + count(&EstimatorStatus::PredictionFailed),
        }
    }
}

/// A fixed delay of `delay` samples; the first value fills the line.
struct DelayLine {
    buffer: VecDeque<Vec4>,
    delay: usize,
}

impl DelayLine {
    fn new(delay: usize) -> Self {
        Self { buffer: VecDeque::with_capacity(delay + 1), delay }
    }

    /// Pushes the newest value and returns the one from `delay` samples ago.
    fn push(&mut self, value: Vec4) -> Vec4 {
        if self.buffer.is_empty() {
            self.buffer.extend(std::iter::repeat_n(value, self.delay));
        }
        self.buffer.push_back(value);
        self.buffer.pop_front().unwrap_or(value)
    }
}

/// Runs the closed loop. Without an estimator the controller sees the full state, delayed,
/// with the angle noise added to θ1 and θ2 (the velocities are not corrupted). The estimator
/// gets the previous sample's torque with each measurement (zero at the first).
///
/// Each sample the controller is told whether the measurement arrived
/// ([`JointController::measurement`]): a dropout fault removes it, and the estimator gets NaN
/// angles (it predicts); without an estimator the last estimate is held. The sensor faults
/// replace the measured angles (also in the state handed over without an estimator), the
/// actuator faults the torque reaching the plant, a shank load the plant itself.
pub fn run(
    plant: &Exoskeleton,
    controller: &mut dyn JointController,
    mut estimator: Option<&mut dyn StateEstimator>,
    reference: &dyn Trajectory,
    config: &SimConfig,
) -> Result<SimResult, ParamError> {
    config.validate()?;
    let (n, dt) = (config.ticks(), config.dt);
    let mut out = SimResult::with_capacity(n, dt);
    let mut noise_rng = ChaCha8Rng::seed_from_u64(config.seed);
    noise_rng.set_stream(0);
    let mut disturbances = DisturbanceSource::new(config.disturbance.as_ref(), dt, config.seed);
    let mut delay = DelayLine::new(config.delay_samples);
    let mut faults = faults::FaultState::new(&config.faults, dt);

    let x_hat0 = config.x_hat0.unwrap_or(config.x0);
    if let Some(e) = estimator.as_deref_mut() {
        e.reset(&x_hat0);
    }
    controller.reset(&x_hat0);

    let mut x = config.x0;
    let mut u_prev = Vec2::zeros();
    let mut x_hat_prev = x_hat0;
    for k in 0..n {
        let t = k as f64 * dt;
        let mut draw = || -> f64 { StandardNormal.sample(&mut noise_rng) };
        let noise = Vec4::new(config.noise_std[0] * draw(), 0.0, config.noise_std[1] * draw(), 0.0);
        let mut measured = delay.push(x + noise);
        let sample = faults.sample(k, t, plant)?;
        let faulted = faults.measure(k, t, Vec2::new(measured[0], measured[2]));
        let y = faulted.unwrap_or(Vec2::new(f64::NAN, f64::NAN));
        measured[0] = y[0];
        measured[2] = y[1];
        controller.measurement(faulted.is_some());
        let (x_hat, estimator_status) = match estimator.as_deref_mut() {
            Some(e) => (e.update(&y, &u_prev), e.status()),
            None if faulted.is_none() => (x_hat_prev, EstimatorStatus::MeasurementRejected),
            None => (measured, EstimatorStatus::Ok),
        };
        x_hat_prev = x_hat;
        let r = reference.at(t);
        let command = controller.update(&x_hat, &r);
        let u_plant = faults.actuate(k, t, command.torque);
        let d = disturbances.next(t) + sample.load_torque;
        let leg = &sample.plant;
        let stepped =
            leg.input_matrix(&x).and_then(|g| Ok((g * d, plant::step(leg, &x, &u_plant, &d, dt, config.substeps)?)));
        let (d_tilde, next) = match stepped {
            Ok(v) => v,
            Err(error) => {
                out.outcome = Outcome::PlantFailed { t, error };
                break;
            }
        };
        out.t.push(t);
        out.x.push(x);
        out.x_hat.push(x_hat);
        out.x_ref.push(r.state());
        out.u.push(command.torque);
        out.d.push(d);
        out.d_tilde.push(d_tilde);
        out.y.push(y);
        out.diagnostics.push(command.diagnostics);
        out.control_status.push(command.status);
        out.estimator_status.push(estimator_status);
        out.u_plant.push(u_plant);
        out.injected.push(sample.mask);
        out.safety.push(controller.safety_flags());
        x = next;
        u_prev = command.torque;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use exo_core::baselines::{PdGravity, TorqueLimit};
    use exo_core::filter::{FilterSettings, HinfKalmanFilter};
    use exo_core::trajectory::{Constant, MinJerkSegment, MinJerkSteps};
    use exo_core::types::Mat2;
    use exo_core::ExoParams;

    use super::*;

    fn leg() -> Exoskeleton {
        match Exoskeleton::new(ExoParams::adult_default()) {
            Ok(m) => m,
            Err(e) => unreachable!("{e}"),
        }
    }

    fn pd() -> PdGravity {
        PdGravity {
            model: leg(),
            kp: Vec2::new(400.0, 200.0),
            kd: Vec2::new(40.0, 20.0),
            limit: TorqueLimit::default(),
        }
    }

    fn simulate(config: &SimConfig, reference: &dyn Trajectory) -> SimResult {
        match run(&leg(), &mut pd(), None, reference, config) {
            Ok(r) => r,
            Err(e) => unreachable!("{e}"),
        }
    }

    #[test]
    fn pd_gravity_settles_on_a_min_jerk_step() {
        let segs = [MinJerkSegment { t_start: 0.2, duration: 0.8, q_target: Vec2::new(0.5, 0.7) }];
        let Ok(traj) = MinJerkSteps::new(Vec2::zeros(), &segs) else { unreachable!() };
        let r = simulate(&SimConfig { duration: 3.0, ..SimConfig::default() }, &traj);
        assert_eq!((r.t.len(), r.outcome), (3000, Outcome::Completed));
        let last = r.x[2999];
        assert!((last[0] - 0.5).abs() < 1e-3 && (last[2] - 0.7).abs() < 1e-3, "{last:?}");
        let m = r.metrics(&Mat4::identity());
        assert!(
            m.tracking.settling_time[0] > 0.2 && m.tracking.settling_time[0] < 2.0,
            "{:?}",
            m.tracking.settling_time
        );
        assert!(m.tracking.hinf_ratio.is_nan() && m.control_not_ok == 0);
    }

    #[test]
    fn same_seed_same_run_other_seed_other_noise() {
        let config = SimConfig {
            noise_std: [1e-3, 2e-3],
            disturbance: Some(Disturbance::Noise { std: Vec2::new(1.0, 1.0), cutoff_hz: 10.0 }),
            seed: 42,
            duration: 0.2,
            ..SimConfig::default()
        };
        let hold = Constant(Vec2::new(0.1, 0.2));
        let (a, b) = (simulate(&config, &hold), simulate(&config, &hold));
        assert_eq!(a, b);
        let c = simulate(&SimConfig { seed: 43, ..config.clone() }, &hold);
        assert!(a.y[5] != c.y[5] && a.d[5] != c.d[5]);
        // Measurement noise (stream 0) does not depend on the disturbance (stream 1).
        let quiet = simulate(&SimConfig { disturbance: None, ..config }, &hold);
        assert_eq!(a.y[0], quiet.y[0]);
        assert!((a.y[0][1] - 0.0).abs() < 1e-2 && a.y[0][1] != 0.0);
    }

    #[test]
    fn delay_shifts_the_measurements() {
        let segs = [MinJerkSegment { t_start: 0.0, duration: 0.3, q_target: Vec2::new(0.4, 0.4) }];
        let Ok(traj) = MinJerkSteps::new(Vec2::zeros(), &segs) else { unreachable!() };
        let base = SimConfig { duration: 0.3, ..SimConfig::default() };
        let r = simulate(&SimConfig { delay_samples: 5, ..base.clone() }, &traj);
        for k in 5..r.t.len() {
            assert_eq!(r.y[k], Vec2::new(r.x[k - 5][0], r.x[k - 5][2]));
        }
        assert_eq!(r.y[3], Vec2::new(r.x[0][0], r.x[0][2]));
        assert_eq!(r.x_hat[10], r.x[5]);
    }

    #[test]
    fn estimator_and_disturbance_in_the_loop() {
        let dt = 1e-3;
        // Velocity process noise large enough to absorb the unmodelled step torque (with a
        // tiny Q the estimate trusts the model and the velocities come out biased).
        let q = Mat4::from_diagonal(&Vec4::new(1e-8, 1e-2, 1e-8, 1e-2));
        let settings = FilterSettings::new(q, Mat2::identity() * 1e-6);
        let Ok(mut filter) = HinfKalmanFilter::new(leg(), dt, 4, settings, Vec4::zeros(), Mat4::identity() * 1e-3)
        else {
            unreachable!()
        };
        let config = SimConfig {
            duration: 1.0,
            noise_std: [1e-3, 1e-3],
            disturbance: Some(Disturbance::Step { torque: Vec2::new(5.0, 0.0), t_start: 0.5, t_end: f64::INFINITY }),
            ..SimConfig::default()
        };
        let hold = Constant(Vec2::new(0.3, 0.3));
        let x0 = Vec4::new(0.3, 0.0, 0.3, 0.0);
        let config = SimConfig { x0, ..config };
        let Ok(r) = run(&leg(), &mut pd(), Some(&mut filter), &hold, &config) else { unreachable!() };
        assert_eq!(r.outcome, Outcome::Completed);
        // The step is in the record as applied torque and, through g(x), as d̃.
        assert!(r.d[499][0] == 0.0 && (r.d[500][0] - 5.0).abs() < 1e-9);
        let Ok(g) = leg().input_matrix(&r.x[700]) else { unreachable!() };
        assert_eq!(r.d_tilde[700], g * r.d[700]);
        let m = r.metrics(&Mat4::identity());
        assert!(m.tracking.disturbance_energy > 0.0 && m.tracking.hinf_ratio.is_finite());
        assert_eq!(m.estimator_fallbacks + m.estimator_failures, 0);
        // The PD offset under the 5 N·m step: Δθ1 ≈ 5/400 rad plus the knee coupling.
        assert!((r.x[999][0] - 0.3).abs() > 5e-3 && (r.x[999][0] - 0.3).abs() < 3e-2);
    }

    #[test]
    fn divergence_is_reported_not_hidden() {
        // Destabilising gains: negative damping blows the loop up.
        let mut bad = PdGravity { kd: Vec2::new(-200.0, -200.0), ..pd() };
        let config = SimConfig { duration: 10.0, x0: Vec4::new(0.1, 0.0, 0.1, 0.0), ..SimConfig::default() };
        let Ok(r) = run(&leg(), &mut bad, None, &Constant(Vec2::zeros()), &config) else { unreachable!() };
        assert!(matches!(r.outcome, Outcome::PlantFailed { .. }), "{:?}", r.outcome);
        assert!(r.t.len() < 10_000 && r.x.iter().all(|x| x.iter().all(|v| v.is_finite())));
    }

    #[test]
    fn dropout_is_predicted_through_then_the_watchdog_latches_the_safe_torque() {
        use exo_core::safety::{Safe, SafeTorque, SafetySettings};
        let settings =
            SafetySettings { watchdog_samples: 10, safe_torque: SafeTorque::GravityHold, ..Default::default() };
        let Ok(mut safe) = Safe::new(pd(), leg(), settings) else { unreachable!() };
        let q = Vec2::new(0.4, 0.6);
        let fault = |t_start, t_end| Fault { kind: FaultKind::Dropout, t_start, t_end };
        let config = SimConfig {
            duration: 0.5,
            x0: exo_core::model::join(&q, &Vec2::zeros()),
            faults: vec![fault(0.1, 0.105), fault(0.2, 0.3)],
            ..SimConfig::default()
        };
        let Ok(r) = run(&leg(), &mut safe, None, &Constant(q), &config) else { unreachable!() };
        assert_eq!(r.outcome, Outcome::Completed);
        // The short dropout (5 samples) is bridged: held estimate, no fault.
        assert!(r.safety[100..105]
            .iter()
            .all(|f| f.contains(SafetyFlags::MEASUREMENT_MISSING) && f.faults().is_empty()));
        assert_eq!((r.injected[99], r.injected[100], r.injected[105]), (0, 1, 0));
        assert!(r.y[102][0].is_nan() && r.x_hat[102] == r.x_hat[99]);
        // The long one latches the watchdog at its 11th sample and holds gravity from then on.
        assert!(r.safety[209].faults().is_empty() && r.safety[210].contains(SafetyFlags::FAULT_WATCHDOG));
        assert!(r.control_status[210..].iter().all(|s| *s == ControlStatus::Faulted));
        let g = leg().gravity(&Vec2::new(r.x_hat[209][0], r.x_hat[209][2]));
        assert!((r.u[400] - g).norm() < 1e-12);
        assert!(r.x.iter().all(|x| x.iter().all(|v| v.is_finite())));
    }

    #[test]
    fn actuator_faults_reach_the_plant_not_the_record_of_the_controller() {
        let q = Vec2::new(0.4, 0.6);
        let config = SimConfig {
            duration: 0.3,
            x0: exo_core::model::join(&q, &Vec2::zeros()),
            faults: vec![Fault {
                kind: FaultKind::MotorLoss { joint: Joint::Knee },
                t_start: 0.1,
                t_end: f64::INFINITY,
            }],
            ..SimConfig::default()
        };
        let r = simulate(&config, &Constant(q));
        assert!(r.u_plant[150][1] == 0.0 && r.u[150][1] != 0.0 && r.u_plant[150][0] == r.u[150][0]);
        assert_eq!(r.u_plant[50], r.u[50]);
        assert_eq!(r.injected[150], FaultKind::MotorLoss { joint: Joint::Knee }.bit());
    }

    #[test]
    fn config_is_validated() {
        let hold = Constant(Vec2::zeros());
        let check = |c: SimConfig| run(&leg(), &mut pd(), None, &hold, &c).err().map(|e| e.field);
        assert_eq!(check(SimConfig { dt: 0.0, ..SimConfig::default() }), Some("dt"));
        assert_eq!(check(SimConfig { duration: -1.0, ..SimConfig::default() }), Some("duration"));
        assert_eq!(check(SimConfig { noise_std: [0.0, -1.0], ..SimConfig::default() }), Some("noise_std"));
        assert_eq!(check(SimConfig { delay_samples: 1000, ..SimConfig::default() }), Some("delay_samples"));
        assert_eq!(check(SimConfig { substeps: 0, ..SimConfig::default() }), Some("substeps"));
    }
}
