//! The plant over one sample: the nonlinear zero-order-hold step used by the simulator, the
//! real-time loop and the filter's time update, and the matrix exponential that discretizes a
//! linearization. Nothing here allocates or panics.

use nalgebra::SMatrix;

use crate::model::{Exoskeleton, ModelError};
use crate::types::{Mat4, Mat4x2, Vec2, Vec4};

/// The state after one zero-order-hold interval of length `dt`: ẋ = f(x) + g(x)(u + d) with the
/// torque u + d held constant, integrated by classical RK4 over `substeps` equal steps
/// (`substeps = 0` is taken as 1). The local error is O((dt/substeps)⁵) per substep.
///
/// Fails with [`ModelError::NonFinite`] for a non-finite `x`, `u`, `d` or `dt`, or when the
/// result overflows.
pub fn step(model: &Exoskeleton, x: &Vec4, u: &Vec2, d: &Vec2, dt: f64, substeps: u32) -> Result<Vec4, ModelError> {
    if !dt.is_finite() {
        return Err(ModelError::NonFinite);
    }
    let n = substeps.max(1);
    let h = dt / f64::from(n);
    let tau = u + d;
    let mut x = *x;
    for _ in 0..n {
        let k1 = model.dynamics(&x, &tau)?;
        let k2 = model.dynamics(&(x + k1 * (0.5 * h)), &tau)?;
        let k3 = model.dynamics(&(x + k2 * (0.5 * h)), &tau)?;
        let k4 = model.dynamics(&(x + k3 * h), &tau)?;
        x += (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0);
    }
    if x.iter().all(|v| v.is_finite()) {
        Ok(x)
    } else {
        Err(ModelError::NonFinite)
    }
}

/// Coefficients cⱼ = (2q − j)! q! / ((2q)! j! (q − j)!) of the diagonal Padé approximant of
/// degree q = 6 of eˣ: N(X) = Σ cⱼ Xʲ, D(X) = N(−X).
const PADE6: [f64; 7] = [1.0, 0.5, 5.0 / 44.0, 1.0 / 66.0, 1.0 / 792.0, 1.0 / 15840.0, 1.0 / 665_280.0];

/// e^A by scaling and squaring with the [6/6] Padé approximant (Golub & Van Loan, *Matrix
/// Computations*, alg. 9.3.1): A is scaled by 2⁻ˢ until ‖A/2ˢ‖∞ ≤ ½, then
/// e^A ≈ (D⁻¹N)^(2ˢ). The result is the exact exponential of A + E with
/// ‖E‖∞ ≤ 2³⁻¹² (6!)² / (12! 13!) ‖A‖∞ ≈ 3.4·10⁻¹⁶ ‖A‖∞, i.e. backward stable to double
/// precision (the squarings can amplify rounding for matrices with large ‖A‖ and strongly
/// non-normal structure; for A dt of the exoskeleton at 1 kHz, ‖A dt‖ < 1 and s ≤ 1).
///
/// nalgebra's own `exp()` is not used: it exists only with nalgebra's `std` feature and
/// unwraps its linear solve. Fails with [`ModelError::NonFinite`] for non-finite entries or an
/// overflowing result; the denominator D(X) is always invertible since ‖D(X) − I‖∞ < 1 for
/// ‖X‖∞ ≤ ½.
pub fn expm<const N: usize>(a: &SMatrix<f64, N, N>) -> Result<SMatrix<f64, N, N>, ModelError> {
    let norm = a.row_iter().map(|r| r.iter().map(|v| v.abs()).sum::<f64>()).fold(0.0, crate::float::running_max);
    if !norm.is_finite() {
        return Err(ModelError::NonFinite);
    }
    let mut squarings = 0u32;
    let mut scaled_norm = norm;
    while scaled_norm > 0.5 {
        scaled_norm *= 0.5;
        squarings += 1;
    }
    let x = a * libm::exp2(-f64::from(squarings));
    let id = SMatrix::<f64, N, N>::identity();
    let x2 = x * x;
    let x4 = x2 * x2;
    let x6 = x4 * x2;
    let c = PADE6;
    let odd = x * (id * c[1] + x2 * c[3] + x4 * c[5]);
    let even = id * c[0] + x2 * c[2] + x4 * c[4] + x6 * c[6];
    let mut e = (even - odd).try_inverse().ok_or(ModelError::NonFinite)? * (even + odd);
    for _ in 0..squarings {
        e = e * e;
    }
    if e.iter().all(|v| v.is_finite()) {
        Ok(e)
    } else {
        Err(ModelError::NonFinite)
    }
}

/// The zero-order-hold discretization of ẋ = Ax + Bu over `dt`: Φ = e^{A dt} and
/// Γ = ∫₀^dt e^{As} ds B, read from e^{[[A, B], [0, 0]] dt} (Van Loan, 1978).
pub fn zero_order_hold(a: &Mat4, b: &Mat4x2, dt: f64) -> Result<(Mat4, Mat4x2), ModelError> {
    let mut aug = SMatrix::<f64, 6, 6>::zeros();
    aug.fixed_view_mut::<4, 4>(0, 0).copy_from(&(a * dt));
    aug.fixed_view_mut::<4, 2>(0, 4).copy_from(&(b * dt));
    let e = expm(&aug)?;
    Ok((e.fixed_view::<4, 4>(0, 0).into_owned(), e.fixed_view::<4, 2>(0, 4).into_owned()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::model;

    #[test]
    fn step_matches_a_tight_reference_integration() {
        let m = model();
        let x0 = Vec4::new(0.8, -1.0, 1.2, 2.0);
        let (u, d) = (Vec2::new(5.0, -3.0), Vec2::new(1.0, 0.5));
        let Ok(coarse) = step(&m, &x0, &u, &d, 1e-3, 4) else { unreachable!() };
        // Reference: the same interval in 4000 RK4 steps (error ~1e-20, at rounding level).
        let Ok(fine) = step(&m, &x0, &u, &d, 1e-3, 4000) else { unreachable!() };
        let err = (coarse - fine).norm();
        assert!(err < 1e-13, "{err:e}");
        // Fourth order: halving the substep divides the error by about 2⁴ (checked on 50 ms).
        let Ok(ref50) = step(&m, &x0, &u, &d, 0.05, 4000) else { unreachable!() };
        let (Ok(a), Ok(b)) = (step(&m, &x0, &u, &d, 0.05, 5), step(&m, &x0, &u, &d, 0.05, 10)) else { unreachable!() };
        let ratio = (a - ref50).norm() / (b - ref50).norm();
        assert!((12.0..20.0).contains(&ratio), "{ratio}");
    }

    #[test]
    fn step_refuses_non_finite_input() {
        let m = model();
        let x = Vec4::zeros();
        let nan = Vec2::new(f64::NAN, 0.0);
        assert_eq!(step(&m, &x, &Vec2::zeros(), &nan, 1e-3, 4), Err(ModelError::NonFinite));
        assert_eq!(step(&m, &x, &Vec2::zeros(), &Vec2::zeros(), f64::INFINITY, 4), Err(ModelError::NonFinite));
    }

    #[test]
    fn expm_of_a_rotation_generator_is_the_rotation() {
        // e^{[[0, w], [−w, 0]]} = [[cos w, sin w], [−sin w, cos w]]; w = 3 forces 3 squarings.
        for w in [1e-3, 0.3, 3.0] {
            let a = nalgebra::Matrix2::new(0.0, w, -w, 0.0);
            let Ok(e) = expm(&a) else { unreachable!() };
            let exact = nalgebra::Matrix2::new(libm::cos(w), libm::sin(w), -libm::sin(w), libm::cos(w));
            assert!((e - exact).abs().max() < 4e-16 * (1.0 + w), "w = {w}: {:e}", (e - exact).abs().max());
        }
    }

    #[test]
    fn expm_of_a_nilpotent_matrix_is_its_finite_series() {
        // A strictly upper triangular: e^A = I + A + A²/2 + A³/6 exactly.
        let mut a = Mat4::zeros();
        let mut v = 0.3;
        for i in 0..4 {
            for j in (i + 1)..4 {
                a[(i, j)] = v;
                v += 0.7;
            }
        }
        let a2 = a * a;
        let exact = Mat4::identity() + a + a2 / 2.0 + a2 * a / 6.0;
        let Ok(e) = expm(&a) else { unreachable!() };
        assert!((e - exact).abs().max() < 1e-14 * exact.abs().max());
        assert_eq!(expm(&Mat4::from_element(f64::NAN)), Err(ModelError::NonFinite));
    }

    #[test]
    fn zero_order_hold_of_a_double_integrator() {
        // ẍ = u: Φ = [[1, dt], [0, 1]], Γ = [dt²/2, dt].
        let mut a = Mat4::zeros();
        a[(0, 1)] = 1.0;
        let mut b = Mat4x2::zeros();
        b[(1, 0)] = 1.0;
        let dt = 0.01;
        let Ok((phi, gamma)) = zero_order_hold(&a, &b, dt) else { unreachable!() };
        assert!((phi[(0, 1)] - dt).abs() < 1e-17 && (phi[(0, 0)] - 1.0).abs() < 1e-16);
        assert!((gamma[(0, 0)] - dt * dt / 2.0).abs() < 1e-18 && (gamma[(1, 0)] - dt).abs() < 1e-17);
    }
}
