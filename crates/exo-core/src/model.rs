//! The Euler–Lagrange model M(q)q̈ + C(q, q̇) + G(q) = τ of the hip/knee chain, in the paper's
//! conventions but with the printed errata corrected (M11, M21, C2, G2; see the README).
//!
//! With h = m2 l1 d2:
//! - M11 = I1 + I2 + m1 d1² + m2 l1² + m2 d2² + 2h cos θ2, M12 = M21 = −(I2 + m2 d2² + h cos θ2),
//!   M22 = I2 + m2 d2²;
//! - C1 = −h sin θ2 · θ̇2 (2θ̇1 − θ̇2), C2 = h sin θ2 · θ̇1²;
//! - G1 = g(m1 d1 + m2 l1) sin θ1 + g m2 d2 sin(θ1 − θ2), G2 = −g m2 d2 sin(θ1 − θ2).

use core::fmt;

use nalgebra::{Matrix2, Vector2};

use crate::params::{ExoParams, ParamError};
use crate::types::{Mat2, Mat4, Mat4x2, Vec2, Vec4};

/// Why a model evaluation was refused.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ModelError {
    /// A state, velocity or torque entry is NaN or infinite.
    NonFinite,
    /// det M(q) is not safely positive (cannot happen for validated parameters and finite q,
    /// but is checked rather than assumed).
    SingularMassMatrix { det: f64 },
}

impl fmt::Display for ModelError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NonFinite => write!(f, "non-finite value in the state, velocity or torque"),
            Self::SingularMassMatrix { det } => {
                write!(f, "mass matrix is singular or indefinite (det M = {det:e})")
            }
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for ModelError {}

/// The exoskeleton's rigid-body model, with the parameter combinations precomputed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Exoskeleton {
    params: ExoParams,
    /// I1 + I2 + m1 d1² + m2 l1² + m2 d2²: M11 at cos θ2 = 0.
    m11_const: f64,
    /// I2 + m2 d2² = M22 = −M12 at cos θ2 = 0.
    m22: f64,
    /// h = m2 l1 d2, the coupling coefficient.
    h: f64,
    /// g (m1 d1 + m2 l1): the hip gravity coefficient of sin θ1.
    g_hip: f64,
    /// g m2 d2: the shank gravity coefficient of sin(θ1 − θ2).
    g_shank: f64,
}

/// Jacobians of ẋ = f(x) + g(x)u at an operating point: A = ∇x[f + g u], B = g(x).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Linearization {
    pub a: Mat4,
    pub b: Mat4x2,
}

fn all_finite<const N: usize>(v: &nalgebra::SVector<f64, N>) -> bool {
    v.iter().all(|e| e.is_finite())
}

impl Exoskeleton {
    pub fn new(params: ExoParams) -> Result<Self, ParamError> {
        params.validate()?;
        let ExoParams { m1, m2, l1, d1, d2, I1, I2, g, .. } = params;
        Ok(Self {
            params,
            m11_const: I1 + I2 + m1 * d1 * d1 + m2 * l1 * l1 + m2 * d2 * d2,
            m22: I2 + m2 * d2 * d2,
            h: m2 * l1 * d2,
            g_hip: g * (m1 * d1 + m2 * l1),
            g_shank: g * m2 * d2,
        })
    }

    pub fn params(&self) -> &ExoParams {
        &self.params
    }

    /// M(q), symmetric positive definite.
    pub fn mass_matrix(&self, q: &Vec2) -> Mat2 {
        self.mass_at(&Angles::of(q))
    }

    /// Coriolis and centrifugal vector C(q, q̇).
    pub fn coriolis(&self, q: &Vec2, dq: &Vec2) -> Vec2 {
        self.coriolis_at(&Angles::of(q), dq)
    }

    /// Gravity vector G(q).
    pub fn gravity(&self, q: &Vec2) -> Vec2 {
        self.gravity_at(&Angles::of(q))
    }

    fn mass_at(&self, t: &Angles) -> Mat2 {
        let hc = self.h * t.c2;
        let m12 = -(self.m22 + hc);
        Matrix2::new(self.m11_const + 2.0 * hc, m12, m12, self.m22)
    }

    /// ∂M/∂θ2 (M does not depend on θ1).
    fn mass_dtheta2_at(&self, t: &Angles) -> Mat2 {
        let hs = self.h * t.s2;
        Matrix2::new(-2.0 * hs, hs, hs, 0.0)
    }

    fn coriolis_at(&self, t: &Angles, dq: &Vec2) -> Vec2 {
        let hs = self.h * t.s2;
        Vector2::new(-hs * dq[1] * (2.0 * dq[0] - dq[1]), hs * dq[0] * dq[0])
    }

    fn gravity_at(&self, t: &Angles) -> Vec2 {
        let shank = self.g_shank * t.s12;
        Vector2::new(self.g_hip * t.s1 + shank, -shank)
    }

    /// M(q)⁻¹ by the 2×2 adjugate, refusing a determinant that is not safely positive.
    fn inverse_mass(&self, m: &Mat2) -> Result<Mat2, ModelError> {
        let det = m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)];
        if det.is_nan() || det <= 64.0 * f64::EPSILON * m[(0, 0)] * m[(1, 1)] {
            return Err(ModelError::SingularMassMatrix { det });
        }
        Ok(Matrix2::new(m[(1, 1)], -m[(0, 1)], -m[(1, 0)], m[(0, 0)]) / det)
    }

    /// Joint accelerations q̈ = M⁻¹(τ − C − G).
    pub fn forward_dynamics(&self, q: &Vec2, dq: &Vec2, tau: &Vec2) -> Result<Vec2, ModelError> {
        if !(all_finite(q) && all_finite(dq) && all_finite(tau)) {
            return Err(ModelError::NonFinite);
        }
        let t = Angles::of(q);
        let minv = self.inverse_mass(&self.mass_at(&t))?;
        Ok(minv * (tau - self.coriolis_at(&t, dq) - self.gravity_at(&t)))
    }

    /// Torques that produce the accelerations q̈: τ = M q̈ + C + G (the flatness relation).
    pub fn inverse_dynamics(&self, q: &Vec2, dq: &Vec2, ddq: &Vec2) -> Vec2 {
        let t = Angles::of(q);
        self.mass_at(&t) * ddq + self.coriolis_at(&t, dq) + self.gravity_at(&t)
    }

    /// Drift f(x) = [x2, f2, x4, f4] with [f2, f4] = −M⁻¹(C + G).
    pub fn drift(&self, x: &Vec4) -> Result<Vec4, ModelError> {
        self.dynamics(x, &Vec2::zeros())
    }

    /// Input matrix g(x): rows 1 and 3 zero, rows 2 and 4 the rows of M⁻¹.
    pub fn input_matrix(&self, x: &Vec4) -> Result<Mat4x2, ModelError> {
        if !all_finite(x) {
            return Err(ModelError::NonFinite);
        }
        let (q, _) = split(x);
        Ok(stack_rows(&self.inverse_mass(&self.mass_matrix(&q))?))
    }

    /// ẋ = f(x) + g(x)u.
    pub fn dynamics(&self, x: &Vec4, u: &Vec2) -> Result<Vec4, ModelError> {
        let (q, dq) = split(x);
        let ddq = self.forward_dynamics(&q, &dq, u)?;
        Ok(Vec4::new(dq[0], ddq[0], dq[1], ddq[1]))
    }

    /// A = ∇x[f(x) + g(x)u] and B = g(x) at (x, u), in closed form:
    /// with q̈ = M⁻¹ w, w = u − C − G, each column is ∂q̈/∂xᵢ = M⁻¹(∂w/∂xᵢ − ∂M/∂xᵢ q̈).
    pub fn jacobians(&self, x: &Vec4, u: &Vec2) -> Result<Linearization, ModelError> {
        if !(all_finite(x) && all_finite(u)) {
            return Err(ModelError::NonFinite);
        }
        let (q, dq) = split(x);
        let (w1, w2) = (dq[0], dq[1]);
        let t = Angles::of(&q);
        let minv = self.inverse_mass(&self.mass_at(&t))?;
        let ddq = minv * (u - self.coriolis_at(&t, &dq) - self.gravity_at(&t));

        let (hs, hc) = (self.h * t.s2, self.h * t.c2);
        let c12 = self.g_shank * t.c12;
        let g_hip_c1 = self.g_hip * t.c1;

        // ∂(C + G)/∂xᵢ for xᵢ = θ1, θ̇1, θ2, θ̇2.
        let dn_dtheta1 = Vector2::new(g_hip_c1 + c12, -c12);
        let dn_domega1 = Vector2::new(-2.0 * hs * w2, 2.0 * hs * w1);
        let dn_dtheta2 = Vector2::new(-hc * w2 * (2.0 * w1 - w2) - c12, hc * w1 * w1 + c12);
        let dn_domega2 = Vector2::new(-2.0 * hs * (w1 - w2), 0.0);

        let col_theta1 = -(minv * dn_dtheta1);
        let col_omega1 = -(minv * dn_domega1);
        let col_theta2 = -(minv * (dn_dtheta2 + self.mass_dtheta2_at(&t) * ddq));
        let col_omega2 = -(minv * dn_domega2);

        let mut a = Mat4::zeros();
        a[(0, 1)] = 1.0;
        a[(2, 3)] = 1.0;
        for (j, col) in [col_theta1, col_omega1, col_theta2, col_omega2].iter().enumerate() {
            a[(1, j)] = col[0];
            a[(3, j)] = col[1];
        }
        Ok(Linearization { a, b: stack_rows(&minv) })
    }

    /// Total mechanical energy ½q̇ᵀMq̇ + potential, with heights measured as in the paper's
    /// eqs. 1–2 (the hip at height l1 + l2 above the reference).
    pub fn energy(&self, x: &Vec4) -> f64 {
        let (q, dq) = split(x);
        let kinetic = 0.5 * dq.dot(&(self.mass_matrix(&q) * dq));
        let ExoParams { m1, m2, l1, l2, d1, d2, g, .. } = self.params;
        let t = Angles::of(&q);
        let y1 = (l1 + l2) - d1 * t.c1;
        let y2 = (l1 + l2) - l1 * t.c1 - d2 * t.c12;
        kinetic + g * (m1 * y1 + m2 * y2)
    }
}

/// The sines and cosines of θ1, θ2 and θ1 − θ2 that M, C, G and their derivatives need: one
/// `sincos` per joint angle, the difference's by the angle-difference identities (as a rigid-body
/// engine composes the joint rotations), not a third argument reduction — the forward dynamics
/// runs ~10 times per tick (RK4 stages of the filter's prediction). The identities' absolute
/// error is a few ε, that of `sin` at the rounded θ1 − θ2.
struct Angles {
    s1: f64,
    c1: f64,
    s2: f64,
    c2: f64,
    s12: f64,
    c12: f64,
}

impl Angles {
    #[inline]
    fn of(q: &Vec2) -> Self {
        let ((s1, c1), (s2, c2)) = (libm::sincos(q[0]), libm::sincos(q[1]));
        Self { s1, c1, s2, c2, s12: s1 * c2 - c1 * s2, c12: c1 * c2 + s1 * s2 }
    }
}

/// Splits x = [θ1, θ̇1, θ2, θ̇2] into q = [θ1, θ2] and q̇ = [θ̇1, θ̇2].
pub fn split(x: &Vec4) -> (Vec2, Vec2) {
    (Vector2::new(x[0], x[2]), Vector2::new(x[1], x[3]))
}

/// Joins q and q̇ into the state x = [θ1, θ̇1, θ2, θ̇2].
pub fn join(q: &Vec2, dq: &Vec2) -> Vec4 {
    Vec4::new(q[0], dq[0], q[1], dq[1])
}

/// Places the rows of a 2×2 matrix at state rows 2 and 4 (the velocity rows).
fn stack_rows(m: &Mat2) -> Mat4x2 {
    let mut out = Mat4x2::zeros();
    for j in 0..2 {
        out[(1, j)] = m[(0, j)];
        out[(3, j)] = m[(1, j)];
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::model;

    /// Deterministic pseudo-random states (a small LCG keeps the test free of dependencies).
    fn states(n: usize) -> impl Iterator<Item = (Vec4, Vec2)> {
        let mut s: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut next = move || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        (0..n).map(move |_| {
            let x = Vec4::new(3.0 * next(), 5.0 * next(), 3.0 * next(), 5.0 * next());
            let u = Vec2::new(50.0 * next(), 30.0 * next());
            (x, u)
        })
    }

    #[test]
    fn jacobians_match_central_differences() {
        let m = model();
        for (x, u) in states(200) {
            let Ok(lin) = m.jacobians(&x, &u) else { unreachable!() };
            for j in 0..4 {
                let step = 1e-6;
                let mut xp = x;
                let mut xm = x;
                xp[j] += step;
                xm[j] -= step;
                let (Ok(fp), Ok(fm)) = (m.dynamics(&xp, &u), m.dynamics(&xm, &u)) else { unreachable!() };
                let fd = (fp - fm) / (2.0 * step);
                for i in 0..4 {
                    let scale = 1.0 + lin.a[(i, j)].abs();
                    assert!((fd[i] - lin.a[(i, j)]).abs() < 1e-6 * scale, "A[{i},{j}]");
                }
            }
            let Ok(g) = m.input_matrix(&x) else { unreachable!() };
            assert_eq!(g, lin.b);
        }
    }

    #[test]
    fn inverse_dynamics_inverts_forward_dynamics() {
        let m = model();
        for (x, u) in states(100) {
            let (q, dq) = split(&x);
            let Ok(ddq) = m.forward_dynamics(&q, &dq, &u) else { unreachable!() };
            let tau = m.inverse_dynamics(&q, &dq, &ddq);
            assert!((tau - u).norm() < 1e-11 * (1.0 + u.norm()));
        }
    }

    #[test]
    fn mass_matrix_is_positive_definite_on_a_knee_grid() {
        let m = model();
        for k in 0..=720 {
            let q = Vec2::new(0.0, -core::f64::consts::PI + k as f64 * core::f64::consts::PI / 360.0);
            let mm = m.mass_matrix(&q);
            assert_eq!(mm[(0, 1)], mm[(1, 0)]);
            assert!(mm[(0, 0)] > 0.0 && mm.determinant() > 0.0);
        }
    }

    #[test]
    fn non_finite_input_is_refused() {
        let m = model();
        let x = Vec4::new(0.1, f64::NAN, 0.0, 0.0);
        assert_eq!(m.dynamics(&x, &Vec2::zeros()), Err(ModelError::NonFinite));
        assert_eq!(m.jacobians(&Vec4::zeros(), &Vec2::new(f64::INFINITY, 0.0)), Err(ModelError::NonFinite));
    }
}
