//! exo-core: the real-time numerics of exohinf.
//!
//! A 2-DOF hip/knee exoskeleton (state x = [θ1, θ̇1, θ2, θ̇2], input u = [τ1, τ2]), its
//! Euler–Lagrange model in the form ẋ = f(x) + g(x)u with analytic Jacobians, and the solvers
//! of the nonlinear H∞ controller. Everything here works on fixed-size stack matrices: the crate
//! is `#![no_std]` without `alloc`, so nothing in it can allocate. Failures are typed errors,
//! never panics.
#![cfg_attr(not(feature = "std"), no_std)]

pub mod baselines;
pub mod control;
pub mod filter;
pub mod float;
pub mod hinf;
pub mod lifecycle;
pub mod model;
pub mod params;
pub mod plant;
pub mod riccati;
pub mod safety;
pub mod trajectory;

pub use model::{Exoskeleton, ModelError};

/// Shared set-up of the unit tests.
#[cfg(test)]
pub(crate) mod testing {
    use crate::{ExoParams, Exoskeleton};

    /// The exoskeleton with the default adult parameters.
    pub(crate) fn model() -> Exoskeleton {
        match Exoskeleton::new(ExoParams::adult_default()) {
            Ok(m) => m,
            Err(e) => unreachable!("default parameters rejected: {e}"),
        }
    }
}
pub use params::{ExoParams, ParamError};

/// Column vectors and matrices used throughout the crate.
pub mod types {
    use nalgebra::{SMatrix, SVector};
    /// Joint-space vector [θ1, θ2] (or torques, or velocities).
    pub type Vec2 = SVector<f64, 2>;
    /// State vector [θ1, θ̇1, θ2, θ̇2].
    pub type Vec4 = SVector<f64, 4>;
    pub type Mat2 = SMatrix<f64, 2, 2>;
    pub type Mat4 = SMatrix<f64, 4, 4>;
    pub type Mat4x2 = SMatrix<f64, 4, 2>;
}
