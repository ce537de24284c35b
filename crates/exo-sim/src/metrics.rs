//! Figures of merit of a run, from the sampled columns (sample k covers [k dt, (k + 1) dt)).

use exo_core::float::{running_max, running_min};
use exo_core::types::{Mat4, Vec2, Vec4};

/// The settling band's floor: 0.5° \[rad\].
pub const SETTLING_FLOOR: f64 = 0.5 * core::f64::consts::PI / 180.0;
/// The settling band's fraction of the reference's range per joint.
pub const SETTLING_FRACTION: f64 = 0.02;

/// Tracking, effort and robustness figures; errors are e = x − x_ref (joint angle errors in
/// rad). Integrals are sums over the samples times dt (exact for the held torque).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tracking {
    /// √(mean e²) per joint \[rad\].
    pub rms_error: [f64; 2],
    /// max |e| per joint \[rad\].
    pub max_error: [f64; 2],
    /// The band per joint: max(2 % of (max − min) of the reference angle, 0.5°) \[rad\].
    pub settling_band: [f64; 2],
    /// The time after which |e| stays within the band, per joint \[s\]: the start of the sample
    /// after the last one outside it (0 if never outside, NaN if the last sample is outside).
    pub settling_time: [f64; 2],
    /// max |u| per joint [N·m].
    pub peak_torque: [f64; 2],
    /// ∫ uᵀu dt [N²·m²·s].
    pub control_energy: f64,
    /// ∫ |τⱼ q̇ⱼ| dt per joint \[J\], the actuator's absolute mechanical work (q̇ at the sample).
    pub work: [f64; 2],
    /// ∫ ‖e‖²_Q dt over the full state error.
    pub error_energy: f64,
    /// ∫ ‖d̃‖² dt of the recorded d̃_ext = g(x) d.
    pub disturbance_energy: f64,
    /// error_energy / disturbance_energy, to compare with ρ² (NaN without a disturbance).
    pub hinf_ratio: f64,
}

impl Tracking {
    /// The figures of equally long columns at sample time `dt`, with state weight `q`.
    /// Empty columns give NaN (zero for the integrals).
    pub fn compute(dt: f64, x: &[Vec4], x_ref: &[Vec4], u: &[Vec2], d_tilde: &[Vec4], q: &Mat4) -> Self {
        let n = x.len().min(x_ref.len()).min(u.len()).min(d_tilde.len());
        let (x, x_ref, u, d_tilde) = (&x[..n], &x_ref[..n], &u[..n], &d_tilde[..n]);
        let angle_error = |k: usize, j: usize| x[k][2 * j] - x_ref[k][2 * j];
        let per_joint = |f: &dyn Fn(usize) -> f64| [f(0), f(1)];
        // NaN for no samples (`running_max` keeps a NaN start only until the first number).
        let max_over = |g: &dyn Fn(usize) -> f64| {
            (0..n).map(g).fold(f64::NAN, |m, v| if m.is_nan() { v } else { running_max(m, v) })
        };

        let rms_error = per_joint(&|j| ((0..n).map(|k| angle_error(k, j).powi(2)).sum::<f64>() / n as f64).sqrt());
        let max_error = per_joint(&|j| max_over(&|k| angle_error(k, j).abs()));
        let settling_band = per_joint(&|j| {
            let (lo, hi) = x_ref.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), r| {
                (running_min(lo, r[2 * j]), running_max(hi, r[2 * j]))
            });
            (SETTLING_FRACTION * (hi - lo)).max(SETTLING_FLOOR)
        });
        let settling_time = per_joint(&|j| match (0..n).rev().find(|&k| angle_error(k, j).abs() > settling_band[j]) {
            None if n > 0 => 0.0,
            Some(k) if k + 1 < n => (k + 1) as f64 * dt,
            _ => f64::NAN,
        });
        let peak_torque = per_joint(&|j| max_over(&|k| u[k][j].abs()));
        let control_energy = u.iter().map(|v| v.norm_squared()).sum::<f64>() * dt;
        let work = per_joint(&|j| (0..n).map(|k| (u[k][j] * x[k][2 * j + 1]).abs()).sum::<f64>() * dt);
        let error_energy = (0..n).map(|k| (x[k] - x_ref[k]).dot(&(q * (x[k] - x_ref[k])))).sum::<f64>() * dt;
        let disturbance_energy = d_tilde.iter().map(|v| v.norm_squared()).sum::<f64>() * dt;
        let hinf_ratio = if disturbance_energy > 0.0 { error_energy / disturbance_energy } else { f64::NAN };
        Self {
            rms_error,
            max_error,
            settling_band,
            settling_time,
            peak_torque,
            control_energy,
            work,
            error_energy,
            disturbance_energy,
            hinf_ratio,
        }
    }
}

/// [`Tracking`] plus the status counts of a run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Metrics {
    pub tracking: Tracking,
    /// Samples whose controller status was not `Ok`.
    pub control_not_ok: usize,
    /// Samples whose estimator update fell back (H∞ existence condition failed).
    pub estimator_fallbacks: usize,
    /// Samples whose estimator rejected the measurement or failed to predict.
    pub estimator_failures: usize,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_case() {
        // Four samples, dt = 0.5: hip error 0.1, 0.1, 0.02, 0; u = (2, 0); d̃ = (0, 1, 0, 0).
        let dt = 0.5;
        let x: Vec<Vec4> = [0.1, 0.1, 0.02, 0.0].iter().map(|&e| Vec4::new(1.0 + e, 3.0, 0.0, 0.0)).collect();
        let x_ref = vec![Vec4::new(1.0, 0.0, 0.0, 0.0); 4];
        let u = vec![Vec2::new(2.0, 0.0); 4];
        let d = vec![Vec4::new(0.0, 1.0, 0.0, 0.0); 4];
        let m = Tracking::compute(dt, &x, &x_ref, &u, &d, &Mat4::identity());
        assert!((m.rms_error[0] - (0.0204_f64 / 4.0).sqrt()).abs() < 1e-15);
        assert!((m.max_error[0] - 0.1).abs() < 1e-15 && m.max_error[1] == 0.0);
        assert_eq!(m.settling_band[0], SETTLING_FLOOR);
        assert_eq!(m.settling_time, [1.5, 0.0]);
        assert_eq!(m.peak_torque, [2.0, 0.0]);
        assert_eq!(m.control_energy, 8.0);
        assert_eq!(m.work, [12.0, 0.0]);
        // Σ (e² + 3²) dt = (0.0204 + 36) · 0.5; ∫‖d̃‖² = 2.
        assert!((m.error_energy - 18.0102).abs() < 1e-12);
        assert_eq!(m.disturbance_energy, 2.0);
        assert!((m.hinf_ratio - 9.0051).abs() < 1e-12);
    }
}
