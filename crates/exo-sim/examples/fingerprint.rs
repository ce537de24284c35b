//! One 64-bit fingerprint (FNV-1a) of the bits of everything the real-time stack computes on a
//! fixed set of inputs: closed-loop runs of the H∞ controller (with and without the filter and
//! the safety layer, both control laws, gait and steps, noise and disturbances) and of the
//! baselines, with their figures of merit; and the Riccati solver's P, reports and errors on
//! random problems of orders 1 to 16, cold and warm, and ρ_min.
//!
//!     cargo run --release -p exo-sim --example fingerprint
//!
//! `scripts/same-bits.sh` builds it for the baseline x86-64 target and for the build machine's
//! own CPU (`-C target-cpu=native`) and requires the two fingerprints to be equal: a real-time
//! binary built for the device computes the torques of the validated build, bit for bit.

#![allow(clippy::expect_used)] // a check: a failing set-up should stop loudly

use exo_core::baselines::{ComputedTorque, LqrOnce, PdGravity, SlidingMode, TorqueLimit};
use exo_core::control::{JointController, StateEstimator, Trajectory};
use exo_core::filter::{FilterSettings, HinfKalmanFilter};
use exo_core::hinf::{HinfController, HinfSettings, Mode};
use exo_core::riccati::{self, RhoSearch, RiccatiSettings};
use exo_core::safety::{Safe, SafetySettings};
use exo_core::trajectory::{gait, MinJerkSegment, MinJerkSteps};
use exo_core::types::{Mat2, Mat4, Vec2, Vec4};
use exo_core::{ExoParams, Exoskeleton};
use exo_sim::{Disturbance, SimConfig, SimResult};

/// FNV-1a over 64-bit words.
struct Fingerprint {
    hash: u64,
    words: u64,
}

impl Fingerprint {
    fn new() -> Self {
        Self { hash: 0xcbf2_9ce4_8422_2325, words: 0 }
    }

    fn word(&mut self, w: u64) {
        self.hash = (self.hash ^ w).wrapping_mul(0x0000_0100_0000_01b3);
        self.words += 1;
    }

    fn values(&mut self, values: impl IntoIterator<Item = f64>) {
        for v in values {
            self.word(v.to_bits());
        }
    }

    /// An outcome that is not a number (an error, a status), by its debug text.
    fn text(&mut self, text: &str) {
        for b in text.bytes() {
            self.word(u64::from(b));
        }
    }

    fn run(&mut self, result: &SimResult) {
        for k in 0..result.t.len() {
            self.values(result.x[k].iter().chain(result.x_hat[k].iter()).chain(result.u[k].iter()).copied());
        }
        let metrics = result.metrics(&Mat4::from_diagonal(&Vec4::new(1e4, 10.0, 1e4, 10.0)));
        self.text(&format!("{:?} {:?} {metrics:?}", result.outcome, result.control_status.last()));
    }
}

/// A deterministic stream of numbers in [−1, 1) (a 64-bit LCG, top 53 bits).
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        (self.0 >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

static STEPS: [MinJerkSegment; 2] = [
    MinJerkSegment { t_start: 0.1, duration: 0.5, q_target: Vec2::new(0.5, 0.8) },
    MinJerkSegment { t_start: 1.0, duration: 0.4, q_target: Vec2::new(-0.2, 0.3) },
];

fn closed_loop_runs(fp: &mut Fingerprint) {
    let model = Exoskeleton::new(ExoParams::adult_default()).expect("default parameters");
    let gait = gait();
    let steps = MinJerkSteps::new(Vec2::zeros(), &STEPS).expect("steps");
    let references: [&dyn Trajectory; 2] = [&gait, &steps];
    let config = SimConfig {
        duration: 1.5,
        noise_std: [1e-4, 1e-4],
        disturbance: Some(Disturbance::Sinusoid {
            amplitude: Vec2::new(2.0, 1.0),
            frequency_hz: 1.3,
            phase: 0.2,
            t_start: 0.3,
        }),
        seed: 3,
        ..SimConfig::default()
    };
    let filter = || {
        let settings = FilterSettings {
            theta: 1e-3,
            ..FilterSettings::new(Mat4::from_diagonal(&Vec4::new(1e-10, 1e-5, 1e-10, 1e-5)), Mat2::identity() * 1e-6)
        };
        HinfKalmanFilter::new(model, config.dt, 4, settings, Vec4::zeros(), Mat4::identity() * 1e-4).expect("filter")
    };
    for reference in references {
        for mode in [Mode::Feedforward, Mode::Paper] {
            let settings = HinfSettings { rho: 8.0, mode, ..HinfSettings::default() };
            let mut controller = HinfController::new(model, settings).expect("controller");
            let mut estimator = filter();
            let result = exo_sim::run(&model, &mut controller, Some(&mut estimator), reference, &config);
            fp.run(&result.expect("valid configuration"));
        }
        let inner = HinfController::new(model, HinfSettings::default()).expect("controller");
        let mut guarded = Safe::new(inner, model, SafetySettings::default()).expect("safety layer");
        fp.run(&exo_sim::run(&model, &mut guarded, None, reference, &config).expect("valid configuration"));
        let limit = TorqueLimit(Vec2::new(60.0, 40.0));
        let (kp, kd) = (Vec2::new(900.0, 600.0), Vec2::new(60.0, 40.0));
        let q = Mat4::from_diagonal(&Vec4::new(1e4, 10.0, 1e4, 10.0));
        let mut baselines: Vec<Box<dyn JointController>> = vec![
            Box::new(PdGravity { model, kp, kd, limit }),
            Box::new(ComputedTorque { model, kp, kd, limit }),
            Box::new(SlidingMode {
                model,
                lambda: Vec2::new(20.0, 20.0),
                gain: Vec2::new(30.0, 30.0),
                boundary: Vec2::new(0.5, 0.5),
                limit,
            }),
            Box::new(LqrOnce::new(model, &q, 0.01, &Vec4::zeros(), &Vec2::zeros(), true, limit).expect("LQR")),
        ];
        for controller in &mut baselines {
            let mut estimator = filter();
            let estimator: Option<&mut dyn StateEstimator> = Some(&mut estimator);
            fp.run(&exo_sim::run(&model, controller.as_mut(), estimator, reference, &config).expect("valid"));
        }
    }
}

/// Random Riccati equations of orders 1 … 16: S = BBᵀ (LQR) or BBᵀ − γ CCᵀ (indefinite), Q = DDᵀ;
/// the cold solve, the warm solve from a perturbed solution, and ρ_min at n = 4.
fn riccati_solves(fp: &mut Fingerprint) {
    let mut rng = Lcg(7);
    let mut p = [0.0; 256];
    for k in 0..1600 {
        let n = 1 + k % 16;
        let mut random = |scale: f64| -> Vec<f64> { (0..n * n).map(|_| scale * rng.next()).collect() };
        let (a, b, c, d) = (random(2.0), random(1.0), random(1.0), random(1.0));
        let gram = |m: &[f64], w: f64, out: &mut [f64]| {
            for j in 0..n {
                for i in 0..n {
                    out[i + j * n] += w * (0..n).map(|l| m[i + l * n] * m[j + l * n]).sum::<f64>();
                }
            }
        };
        let (mut s, mut q) = (vec![0.0; n * n], vec![0.0; n * n]);
        gram(&b, 1.0, &mut s);
        if k % 3 == 0 {
            gram(&c, -0.1, &mut s);
        }
        gram(&d, 1.0, &mut q);
        let settings = if k % 2 == 0 {
            RiccatiSettings::default()
        } else {
            RiccatiSettings { spectra: false, ..RiccatiSettings::default() }
        };
        match riccati::solve_dyn(n, &a, &s, &q, None, &mut p, &settings) {
            Ok(report) => {
                fp.values(p[..n * n].iter().copied());
                fp.text(&format!("{report:?}"));
                let guess: Vec<f64> = p[..n * n].iter().map(|v| v * (1.0 + 1e-6 * rng.next())).collect();
                let warm = riccati::solve_dyn(n, &a, &s, &q, Some(&guess), &mut p, &settings);
                fp.values(p[..n * n].iter().copied());
                fp.text(&format!("{warm:?}"));
            }
            Err(error) => fp.text(&format!("{error:?}")),
        }
        if n == 4 && k % 8 == 3 {
            let l = Mat4::identity();
            let (a, b, q) = (Mat4::from_column_slice(&a), Mat4::from_column_slice(&b), Mat4::from_column_slice(&q));
            let found = riccati::rho_min(&a, &b, &q, 0.01, &l, &settings, &RhoSearch::default());
            fp.text(&format!("{found:?}"));
        }
    }
}

fn main() {
    let mut fp = Fingerprint::new();
    closed_loop_runs(&mut fp);
    riccati_solves(&mut fp);
    println!("fingerprint {:016x} of {} words", fp.hash, fp.words);
}
