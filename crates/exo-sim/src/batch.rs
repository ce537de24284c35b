//! Many closed-loop runs in parallel: a list of [`Job`]s, each one [`run`](crate::run) of its own
//! plant, controller copy, optional estimator copy, reference and [`SimConfig`], spread over a
//! rayon thread pool. Each job returns a [`JobSummary`] — the [`Metrics`] of the run (exactly
//! those of [`SimResult::metrics`](crate::SimResult::metrics) on the same run), how it ended, and
//! the controller's compute time per tick — never its time series, so a sweep of 10⁵ runs needs
//! memory for 10⁵ summaries only. A failing job (invalid configuration, diverged plant, even a
//! panic) is a summary with the failure in it, never a panic of the batch.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

use exo_core::control::{Command, JointController, RefPoint, StateEstimator, Trajectory};
use exo_core::types::{Mat4, Vec4};
use exo_core::{Exoskeleton, ModelError, ParamError};
use rayon::prelude::*;

use crate::{Metrics, Outcome, SimConfig};

/// One run of a batch. The controller and estimator are the job's own copies (reset at the
/// start of the run); the reference may be shared by many jobs.
pub struct Job<'a> {
    pub plant: Exoskeleton,
    pub controller: Box<dyn JointController + Send>,
    pub estimator: Option<Box<dyn StateEstimator + Send>>,
    pub reference: &'a (dyn Trajectory + Sync),
    pub config: SimConfig,
}

/// How a job ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum JobOutcome {
    /// All samples were simulated.
    Completed,
    /// The plant integration failed in the sample starting at `t` (the loop diverged); the
    /// metrics cover the samples before it.
    PlantFailed { t: f64, error: ModelError },
    /// The configuration was refused before the run ([`SimConfig::validate`]).
    Invalid(ParamError),
    /// The run panicked (a bug: the core is written not to); no metrics.
    Panicked,
    /// The batch was cancelled before this job started; no metrics.
    Cancelled,
}

impl JobOutcome {
    /// A short name: "completed", "plant_failed", "invalid", "panicked" or "cancelled".
    pub fn name(&self) -> &'static str {
        match self {
            Self::Completed => "completed",
            Self::PlantFailed { .. } => "plant_failed",
            Self::Invalid(_) => "invalid",
            Self::Panicked => "panicked",
            Self::Cancelled => "cancelled",
        }
    }
}

/// Wall-clock time of the controller's `update` per tick \[ns\], over the ticks of one run
/// (NaN without ticks or with timing off). Each sample includes one `Instant::now()` pair.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TickTiming {
    pub median_ns: f64,
    pub p99_ns: f64,
    pub max_ns: f64,
    pub mean_ns: f64,
}

impl TickTiming {
    const NONE: Self = Self { median_ns: f64::NAN, p99_ns: f64::NAN, max_ns: f64::NAN, mean_ns: f64::NAN };

    /// Order statistics of `ns` (reordered in place): the median is the upper median, p99 the
    /// sample of rank ⌈0.99 n⌉.
    fn of(ns: &mut [f64]) -> Self {
        let n = ns.len();
        if n == 0 {
            return Self::NONE;
        }
        ns.sort_unstable_by(f64::total_cmp);
        let rank = |p: f64| ((p * n as f64).ceil() as usize).clamp(1, n) - 1;
        Self {
            median_ns: ns[n / 2],
            p99_ns: ns[rank(0.99)],
            max_ns: ns[n - 1],
            mean_ns: ns.iter().sum::<f64>() / n as f64,
        }
    }
}

/// What one job gives back.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JobSummary {
    pub outcome: JobOutcome,
    /// Samples simulated (those the metrics cover).
    pub ticks: usize,
    /// The figures of the run (`None` for invalid, panicked or cancelled jobs).
    pub metrics: Option<Metrics>,
    pub timing: TickTiming,
    /// Wall-clock time of the whole job \[s\].
    pub wall_s: f64,
}

/// How to run a batch. `Default`: rayon's global pool, metrics weight I4, timing on, no
/// progress counter, no cancellation.
#[derive(Clone, Copy, Debug)]
pub struct BatchOptions<'a> {
    /// Worker threads (None: rayon's global pool, i.e. `RAYON_NUM_THREADS` or one per CPU).
    pub threads: Option<usize>,
    /// State weight of the error energy ∫‖e‖²_Q dt in the metrics.
    pub weight: Mat4,
    /// Time every controller update.
    pub timing: bool,
    /// Incremented once per finished job (for a progress bar polled from another thread).
    pub progress: Option<&'a AtomicUsize>,
    /// When set, jobs not yet started end as [`JobOutcome::Cancelled`].
    pub cancel: Option<&'a AtomicBool>,
}

impl Default for BatchOptions<'_> {
    fn default() -> Self {
        Self { threads: None, weight: Mat4::identity(), timing: true, progress: None, cancel: None }
    }
}

/// The controller with each `update` timed.
struct Timed<'c> {
    inner: &'c mut dyn JointController,
    ns: Vec<f64>,
}

impl JointController for Timed<'_> {
    fn reset(&mut self, x0: &Vec4) {
        self.inner.reset(x0);
    }

    fn update(&mut self, x_hat: &Vec4, reference: &RefPoint) -> Command {
        let start = Instant::now();
        let command = self.inner.update(x_hat, reference);
        self.ns.push(start.elapsed().as_nanos() as f64);
        command
    }

    fn measurement(&mut self, arrived: bool) {
        self.inner.measurement(arrived);
    }

    fn safety_flags(&self) -> exo_core::safety::SafetyFlags {
        self.inner.safety_flags()
    }
}

fn run_job(job: Job<'_>, options: &BatchOptions<'_>) -> JobSummary {
    let start = Instant::now();
    if options.cancel.is_some_and(|c| c.load(Ordering::Relaxed)) {
        return JobSummary {
            outcome: JobOutcome::Cancelled,
            ticks: 0,
            metrics: None,
            timing: TickTiming::NONE,
            wall_s: 0.0,
        };
    }
    let Job { plant, mut controller, mut estimator, reference, config } = job;
    let result = catch_unwind(AssertUnwindSafe(|| {
        let estimator = estimator.as_deref_mut().map(|e| e as &mut dyn StateEstimator);
        if options.timing {
            let capacity = if config.validate().is_ok() { config.ticks() } else { 0 };
            let mut timed = Timed { inner: controller.as_mut(), ns: Vec::with_capacity(capacity) };
            let run = crate::run(&plant, &mut timed, estimator, reference, &config);
            (run, TickTiming::of(&mut timed.ns))
        } else {
            (crate::run(&plant, controller.as_mut(), estimator, reference, &config), TickTiming::NONE)
        }
    }));
    let (outcome, ticks, metrics, timing) = match result {
        Ok((Ok(r), timing)) => {
            let outcome = match r.outcome {
                Outcome::Completed => JobOutcome::Completed,
                Outcome::PlantFailed { t, error } => JobOutcome::PlantFailed { t, error },
            };
            (outcome, r.t.len(), Some(r.metrics(&options.weight)), timing)
        }
        Ok((Err(e), _)) => (JobOutcome::Invalid(e), 0, None, TickTiming::NONE),
        Err(_) => (JobOutcome::Panicked, 0, None, TickTiming::NONE),
    };
    JobSummary { outcome, ticks, metrics, timing, wall_s: start.elapsed().as_secs_f64() }
}

/// Runs every job, in parallel, and returns their summaries in the order of `jobs`.
pub fn run_batch(jobs: Vec<Job<'_>>, options: &BatchOptions<'_>) -> Vec<JobSummary> {
    let work = || -> Vec<JobSummary> {
        jobs.into_par_iter()
            .map(|job| {
                let summary = run_job(job, options);
                if let Some(p) = options.progress {
                    p.fetch_add(1, Ordering::Relaxed);
                }
                summary
            })
            .collect()
    };
    match options.threads.map(|n| rayon::ThreadPoolBuilder::new().num_threads(n).build()) {
        Some(Ok(pool)) => pool.install(work),
        // No dedicated pool (not asked for, or it could not be built): the global one.
        _ => work(),
    }
}

#[cfg(test)]
mod tests {
    use exo_core::baselines::{ComputedTorque, PdGravity, TorqueLimit};
    use exo_core::filter::{FilterSettings, HinfKalmanFilter};
    use exo_core::hinf::{HinfController, HinfSettings};
    use exo_core::trajectory::{MinJerkSegment, MinJerkSteps};
    use exo_core::types::{Mat2, Vec2};
    use exo_core::ExoParams;

    use super::*;
    use crate::Disturbance;

    fn leg(scale: f64) -> Exoskeleton {
        let mut p = ExoParams::adult_default();
        p.m1 *= scale;
        p.I2 *= scale;
        match Exoskeleton::new(p) {
            Ok(m) => m,
            Err(e) => unreachable!("{e}"),
        }
    }

    fn controllers() -> Vec<Box<dyn JointController + Send>> {
        let m = leg(1.0);
        let limit = TorqueLimit(Vec2::new(100.0, 60.0));
        let Ok(hinf) = HinfController::new(m, HinfSettings { rho: 8.0, ..HinfSettings::default() }) else {
            unreachable!()
        };
        vec![
            Box::new(PdGravity { model: m, kp: Vec2::new(400.0, 200.0), kd: Vec2::new(40.0, 20.0), limit }),
            Box::new(ComputedTorque { model: m, kp: Vec2::new(400.0, 400.0), kd: Vec2::new(40.0, 40.0), limit }),
            Box::new(hinf),
        ]
    }

    fn filter() -> Box<dyn StateEstimator + Send> {
        let q = Mat4::from_diagonal(&Vec4::new(1e-10, 1e-5, 1e-10, 1e-5));
        let settings = FilterSettings::new(q, Mat2::identity() * 1e-6);
        match HinfKalmanFilter::new(leg(1.0), 1e-3, 4, settings, Vec4::zeros(), Mat4::identity()) {
            Ok(f) => Box::new(f),
            Err(e) => unreachable!("{e}"),
        }
    }

    #[test]
    fn batch_summaries_are_the_metrics_of_single_runs() {
        let segs = [MinJerkSegment { t_start: 0.1, duration: 0.5, q_target: Vec2::new(0.5, 0.7) }];
        let Ok(traj) = MinJerkSteps::new(Vec2::zeros(), &segs) else { unreachable!() };
        let configs = [
            SimConfig { duration: 0.8, ..SimConfig::default() },
            SimConfig {
                duration: 0.8,
                noise_std: [1e-3, 1e-3],
                seed: 9,
                disturbance: Some(Disturbance::Step {
                    torque: Vec2::new(10.0, 10.0),
                    t_start: 0.3,
                    t_end: f64::INFINITY,
                }),
                ..SimConfig::default()
            },
        ];
        let mut jobs = Vec::new();
        let mut expected = Vec::new();
        for (i, config) in configs.iter().enumerate() {
            for (j, mut c) in controllers().into_iter().enumerate() {
                let plant = leg(1.0 + 0.1 * j as f64);
                let mut e = (i == 1).then(filter);
                let single = crate::run(
                    &plant,
                    c.as_mut(),
                    e.as_deref_mut().map(|e| e as &mut dyn StateEstimator),
                    &traj,
                    config,
                );
                let Ok(single) = single else { unreachable!() };
                expected.push(single.metrics(&Mat4::identity()));
                let fresh = controllers().into_iter().nth(j);
                let Some(controller) = fresh else { unreachable!() };
                jobs.push(Job {
                    plant,
                    controller,
                    estimator: (i == 1).then(filter),
                    reference: &traj,
                    config: config.clone(),
                });
            }
        }
        let done = AtomicUsize::new(0);
        let options = BatchOptions { threads: Some(2), progress: Some(&done), ..BatchOptions::default() };
        let out = run_batch(jobs, &options);
        assert_eq!(done.load(Ordering::Relaxed), 6);
        for (summary, metrics) in out.iter().zip(&expected) {
            assert_eq!(summary.outcome, JobOutcome::Completed);
            assert_eq!(summary.ticks, 800);
            // Bit for bit (the Debug form prints every f64 exactly, and NaN as NaN).
            assert_eq!(format!("{:?}", summary.metrics), format!("{:?}", Some(metrics)));
            let t = summary.timing;
            assert!(t.median_ns > 0.0 && t.median_ns <= t.p99_ns && t.p99_ns <= t.max_ns, "{t:?}");
        }
    }

    #[test]
    fn failures_are_data() {
        let traj = exo_core::trajectory::Constant(Vec2::new(0.3, 0.3));
        // Positive feedback: the loop diverges.
        let unstable =
            PdGravity { model: leg(1.0), kp: Vec2::new(-5e4, -5e4), kd: Vec2::zeros(), limit: TorqueLimit::default() };
        let jobs = vec![
            Job {
                plant: leg(1.0),
                controller: Box::new(unstable),
                estimator: None,
                reference: &traj,
                config: SimConfig { duration: 5.0, ..SimConfig::default() },
            },
            Job {
                plant: leg(1.0),
                controller: Box::new(unstable),
                estimator: None,
                reference: &traj,
                config: SimConfig { dt: -1.0, ..SimConfig::default() },
            },
        ];
        let out = run_batch(jobs, &BatchOptions::default());
        assert!(matches!(out[0].outcome, JobOutcome::PlantFailed { .. }), "{:?}", out[0].outcome);
        assert!(out[0].ticks > 0 && out[0].ticks < 5000 && out[0].metrics.is_some());
        assert!(matches!(out[1].outcome, JobOutcome::Invalid(ParamError { field: "dt", .. })));
        assert!(out[1].metrics.is_none() && out[1].timing.median_ns.is_nan());
        let cancel = AtomicBool::new(true);
        let job = Job {
            plant: leg(1.0),
            controller: Box::new(unstable),
            estimator: None,
            reference: &traj,
            config: SimConfig::default(),
        };
        let out = run_batch(vec![job], &BatchOptions { cancel: Some(&cancel), ..BatchOptions::default() });
        assert_eq!(out[0].outcome.name(), "cancelled");
    }

    #[test]
    fn tick_timing_order_statistics() {
        let mut ns: Vec<f64> = (1..=200).rev().map(f64::from).collect();
        let t = TickTiming::of(&mut ns);
        assert_eq!((t.median_ns, t.p99_ns, t.max_ns, t.mean_ns), (101.0, 198.0, 200.0, 100.5));
        assert!(TickTiming::of(&mut []).median_ns.is_nan());
    }
}
