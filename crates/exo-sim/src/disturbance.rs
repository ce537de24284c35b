//! External disturbance torques on the joints, applied under the zero-order hold.
//!
//! Over the interval [t, t + dt) the plant sees one constant torque per joint: for the
//! deterministic shapes (steps, sinusoids, rectangular pulses) the exact interval mean
//! (1/dt)∫d(s)ds, so a pulse shorter than dt still delivers its full area (angular impulse);
//! for noise, the current sample of the noise process.

use core::ops::Add;

use exo_core::types::Vec2;
use exo_core::ParamError;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::invalid;

/// A disturbance torque d(t) = [d1, d2] [N·m] added to the controller's torque.
#[derive(Clone, Debug, PartialEq)]
pub enum Disturbance {
    /// `torque` on [t_start, t_end) (t_end = ∞ for a persistent step).
    Step { torque: Vec2, t_start: f64, t_end: f64 },
    /// amplitude · sin(2π f (t − t_start) + phase) for t ≥ t_start, zero before.
    Sinusoid { amplitude: Vec2, frequency_hz: f64, phase: f64, t_start: f64 },
    /// A rectangular pulse of height area/width on [t_start, t_start + width): angular impulse
    /// `area` [N·m·s].
    Impulse { area: Vec2, t_start: f64, width: f64 },
    /// Band-limited Gaussian noise: white noise through a first-order low-pass of corner
    /// `cutoff_hz`, sampled exactly (an Ornstein–Uhlenbeck process):
    /// n(k+1) = α n(k) + √(1 − α²) σ ξ(k), α = e^{−2π f_c dt}, ξ ~ N(0, 1), started in its
    /// stationary law, so `std` is the standard deviation of d at every sample.
    /// `cutoff_hz = ∞` gives white noise at the sample rate.
    Noise { std: Vec2, cutoff_hz: f64 },
    /// The sum of the parts.
    Sum(Vec<Disturbance>),
}

impl Add for Disturbance {
    type Output = Disturbance;

    /// The sum, flattened (a + b + c is one `Sum` of three).
    fn add(self, other: Self) -> Self {
        let mut parts = Vec::new();
        for d in [self, other] {
            match d {
                Self::Sum(inner) => parts.extend(inner),
                leaf => parts.push(leaf),
            }
        }
        Self::Sum(parts)
    }
}

fn finite(field: &'static str, values: &[f64]) -> Result<(), ParamError> {
    match values.iter().find(|v| !v.is_finite()) {
        Some(&bad) => Err(invalid(field, bad, "finite")),
        None => Ok(()),
    }
}

/// Length of the overlap of [a0, a1) and [b0, b1).
fn overlap(a0: f64, a1: f64, b0: f64, b1: f64) -> f64 {
    (a1.min(b1) - a0.max(b0)).max(0.0)
}

impl Disturbance {
    /// Checks finite values, t_end > t_start, width > 0, frequency ≥ 0, std ≥ 0 and
    /// cutoff > 0 (∞ allowed).
    pub fn validate(&self) -> Result<(), ParamError> {
        match self {
            Self::Step { torque, t_start, t_end } => {
                finite("disturbance.step", &[torque[0], torque[1], *t_start])?;
                if t_end.is_nan() || t_end <= t_start {
                    return Err(invalid("disturbance.step.t_end", *t_end, "> t_start (inf allowed)"));
                }
            }
            Self::Sinusoid { amplitude, frequency_hz, phase, t_start } => {
                finite("disturbance.sinusoid", &[amplitude[0], amplitude[1], *frequency_hz, *phase, *t_start])?;
                if *frequency_hz < 0.0 {
                    return Err(invalid("disturbance.sinusoid.frequency_hz", *frequency_hz, ">= 0"));
                }
            }
            Self::Impulse { area, t_start, width } => {
                finite("disturbance.impulse", &[area[0], area[1], *t_start, *width])?;
                if *width <= 0.0 {
                    return Err(invalid("disturbance.impulse.width", *width, "> 0"));
                }
            }
            Self::Noise { std, cutoff_hz } => {
                finite("disturbance.noise.std", std.as_slice())?;
                if let Some(&bad) = std.iter().find(|s| **s < 0.0) {
                    return Err(invalid("disturbance.noise.std", bad, ">= 0"));
                }
                if cutoff_hz.is_nan() || *cutoff_hz <= 0.0 {
                    return Err(invalid("disturbance.noise.cutoff_hz", *cutoff_hz, "> 0 (inf allowed)"));
                }
            }
            Self::Sum(parts) => parts.iter().try_for_each(Self::validate)?,
        }
        Ok(())
    }

    /// The deterministic part's mean over [t0, t0 + dt) (noise contributes 0 here).
    fn interval_mean(&self, t0: f64, dt: f64) -> Vec2 {
        let t1 = t0 + dt;
        match self {
            Self::Step { torque, t_start, t_end } => torque * (overlap(t0, t1, *t_start, *t_end) / dt),
            Self::Impulse { area, t_start, width } => {
                area * (overlap(t0, t1, *t_start, t_start + width) / (width * dt))
            }
            Self::Sinusoid { amplitude, frequency_hz, phase, t_start } => {
                let (a, b) = (t0.max(*t_start), t1);
                if b <= a {
                    return Vec2::zeros();
                }
                let w = 2.0 * core::f64::consts::PI * frequency_hz;
                // ∫ₐᵇ sin(w(s − t_s) + φ) ds = 2 sin(w((a + b)/2 − t_s) + φ) sin(w(b − a)/2) / w.
                let mean = if w == 0.0 {
                    phase.sin() * (b - a)
                } else {
                    2.0 * (w * (0.5 * (a + b) - t_start) + phase).sin() * (0.5 * w * (b - a)).sin() / w
                };
                amplitude * (mean / dt)
            }
            Self::Noise { .. } | Self::Sum(_) => Vec2::zeros(),
        }
    }
}

/// The per-run generator: the leaves of a disturbance with the noise states and the RNG.
pub(crate) struct DisturbanceSource<'a> {
    leaves: Vec<&'a Disturbance>,
    /// Current sample n(k) of each `Noise` leaf, in leaf order (unused entries for others).
    noise: Vec<Vec2>,
    rng: ChaCha8Rng,
    dt: f64,
}

fn collect<'a>(d: &'a Disturbance, leaves: &mut Vec<&'a Disturbance>) {
    match d {
        Disturbance::Sum(parts) => parts.iter().for_each(|p| collect(p, leaves)),
        leaf => leaves.push(leaf),
    }
}

impl<'a> DisturbanceSource<'a> {
    /// A source for `d` (validated) at sample time `dt`; noise is drawn from ChaCha8 with
    /// `seed` on stream 1 (the measurement noise uses stream 0).
    pub(crate) fn new(d: Option<&'a Disturbance>, dt: f64, seed: u64) -> Self {
        let mut leaves = Vec::new();
        if let Some(d) = d {
            collect(d, &mut leaves);
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(1);
        let mut source = Self { noise: vec![Vec2::zeros(); leaves.len()], leaves, rng, dt };
        for i in 0..source.leaves.len() {
            if let Disturbance::Noise { std, .. } = source.leaves[i] {
                source.noise[i] = source.gaussian().component_mul(std);
            }
        }
        source
    }

    fn gaussian(&mut self) -> Vec2 {
        let mut draw = || -> f64 { StandardNormal.sample(&mut self.rng) };
        Vec2::new(draw(), draw())
    }

    /// The torque applied over [t, t + dt); advances the noise processes by one sample.
    pub(crate) fn next(&mut self, t: f64) -> Vec2 {
        let mut total = Vec2::zeros();
        for i in 0..self.leaves.len() {
            let leaf = self.leaves[i];
            if let Disturbance::Noise { std, cutoff_hz } = leaf {
                total += self.noise[i];
                let alpha = (-2.0 * core::f64::consts::PI * cutoff_hz * self.dt).exp();
                let xi = self.gaussian();
                self.noise[i] = self.noise[i] * alpha + xi.component_mul(std) * (1.0 - alpha * alpha).sqrt();
            } else {
                total += leaf.interval_mean(t, self.dt);
            }
        }
        total
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sampled(d: &Disturbance, dt: f64, n: usize, seed: u64) -> Vec<Vec2> {
        let mut s = DisturbanceSource::new(Some(d), dt, seed);
        (0..n).map(|k| s.next(k as f64 * dt)).collect()
    }

    #[test]
    fn a_pulse_shorter_than_dt_keeps_its_area() {
        let d = Disturbance::Impulse { area: Vec2::new(0.5, -0.2), t_start: 0.0105, width: 0.0002 };
        let v = sampled(&d, 1e-3, 20, 0);
        let area: Vec2 = v.iter().sum::<Vec2>() * 1e-3;
        assert!((area - Vec2::new(0.5, -0.2)).norm() < 1e-12);
        assert_eq!(v.iter().filter(|x| x.norm() > 0.0).count(), 1);
        assert!((v[10][0] - 500.0).abs() < 1e-9);
    }

    #[test]
    fn step_and_sinusoid_means() {
        let d = Disturbance::Step { torque: Vec2::new(2.0, 0.0), t_start: 0.0025, t_end: 0.006 }
            + Disturbance::Sinusoid { amplitude: Vec2::new(0.0, 1.0), frequency_hz: 50.0, phase: 0.0, t_start: 0.0 };
        let v = sampled(&d, 1e-3, 10, 0);
        assert_eq!([v[1][0], v[2][0], v[3][0], v[5][0], v[6][0]], [0.0, 1.0, 2.0, 2.0, 0.0]);
        // Mean of sin over [0, dt): (1 − cos(w dt)) / (w dt).
        let w = 2.0 * core::f64::consts::PI * 50.0;
        assert!((v[0][1] - (1.0 - (w * 1e-3).cos()) / (w * 1e-3)).abs() < 1e-15);
        // Over one period (20 samples) the sinusoid averages to zero.
        let period: f64 = sampled(&d, 1e-3, 20, 0).iter().map(|x| x[1]).sum();
        assert!(period.abs() < 1e-13);
    }

    #[test]
    fn noise_is_reproducible_with_the_requested_std_and_correlation() {
        let d = Disturbance::Noise { std: Vec2::new(2.0, 0.5), cutoff_hz: 5.0 };
        let (a, b, c) = (sampled(&d, 1e-3, 40_000, 7), sampled(&d, 1e-3, 40_000, 7), sampled(&d, 1e-3, 10, 8));
        assert_eq!(a, b);
        assert_ne!(a[..10], c[..]);
        let n = a.len() as f64;
        let var = a.iter().map(|x| x[0] * x[0]).sum::<f64>() / n;
        // 40 s of a 5 Hz process: about 400 correlation times, so ±10 % on the variance.
        assert!((var.sqrt() - 2.0).abs() < 0.2, "{}", var.sqrt());
        let lag: f64 = a.windows(2).map(|w| w[0][1] * w[1][1]).sum::<f64>() / (n - 1.0);
        let var1 = a.iter().map(|x| x[1] * x[1]).sum::<f64>() / n;
        let alpha = (-2.0 * core::f64::consts::PI * 5.0 * 1e-3_f64).exp();
        assert!((lag / var1 - alpha).abs() < 0.01, "{}", lag / var1);
    }

    #[test]
    fn validation_names_the_field() {
        let d = Disturbance::Impulse { area: Vec2::zeros(), t_start: 0.0, width: 0.0 };
        assert_eq!(d.validate().map_err(|e| e.field), Err("disturbance.impulse.width"));
        let d = Disturbance::Noise { std: Vec2::new(-1.0, 0.0), cutoff_hz: 1.0 } + d;
        assert_eq!(d.validate().map_err(|e| e.field), Err("disturbance.noise.std"));
    }
}
