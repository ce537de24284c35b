//! The H∞ algebraic Riccati equation of the controller, solved without allocation.
//!
//! # The equation
//!
//! AᵀP + PA + Q − P S P = 0 with S symmetric and possibly indefinite; for the H∞ controller
//! S = (2/r) B Bᵀ − (1/ρ²) L Lᵀ ([`hinf_weight`]). The wanted P is the *stabilizing* solution
//! (A − SP Hurwitz), which for the H∞ problem must also be positive definite.
//!
//! # Method
//!
//! - **Cold path: the ordered Schur method** (Laub 1979). The Hamiltonian
//!   H = [[A, −S], [−Q, −Aᵀ]] (2n×2n) is reduced to real Schur form Zᵀ H Z = T by Householder
//!   Hessenberg reduction and the Francis double-shift QR iteration (LAPACK dlahqr, see
//!   [`schur`](self) internals), then reordered so the n eigenvalues with Re λ < 0 come first by
//!   swapping adjacent 1×1/2×2 blocks (Bai–Demmel, LAPACK dtrexc/dlaexc, swaps failing the
//!   stability test are rejected): [`SchurOrdering::Swaps`]. By default the order is made
//!   directly instead ([`SchurOrdering::Shifts`]): the unstable eigenvalues, estimated from the
//!   even characteristic polynomial of H, are deflated at the bottom of the Hessenberg form by
//!   QR sweeps with them as shifts, and the stable block is never iterated; where that fails the
//!   solve falls back to the swaps. With Z = [[U11, U12], [U21, U22]], P = U21 U11⁻¹, computed by
//!   solving U11ᵀ Pᵀ = U21ᵀ with Gaussian elimination with partial pivoting, which also yields
//!   U11⁻¹ and so the exact reciprocal 1-norm condition number of U11. P is symmetrized; then
//!   Newton steps ([`RiccatiSettings::refine`]; a second one only when the first has not
//!   converged) on the residual evaluated in double-double arithmetic — iterative refinement
//!   with an extra-precise residual, each step kept only if it lowers that residual (with the
//!   plain residual the step would refine rounding noise, see
//!   [`RiccatiSettings::refine_above`]); [`solve_dyn_factored`] evaluates it with the factors
//!   S was formed from ([`WeightFactor`]), so that P solves the data's equation, not that of S
//!   rounded to double. Optionally the Hamiltonian is balanced first by
//!   a symplectic diagonal scaling ([`RiccatiSettings::balance`]).
//! - **Warm path: Newton's method** from the previous sample's P (Newton–Kleinman in correction
//!   form, each step a Lyapunov solve by Bartels–Stewart on the real Schur form of the closed
//!   loop; Kronecker form for n ≤ 4). After a small step (n ≤ 4) the next one is a chord step:
//!   the Kronecker factorization of the previous step's operator solved again for the new
//!   residual — linear convergence at a rate ∝ the last step, so from the controller's
//!   extrapolated start the second step lands at the rounding level at a fifth of the cost. It
//!   is accepted only if within [`RiccatiSettings::max_newton_steps`]: the relative residual
//!   reaches [`RiccatiSettings::warm_tol`]; the steps show convergence, quadratic after a
//!   Newton step and linear at the observed rate after a chord step
//!   ([`RiccatiSettings::warm_step_tol`]); the residual is ≤ 1e-13 of the terms that cancel in
//!   it, ‖Q‖ + ‖AᵀP + PA‖ + ‖PSP‖ (evaluated in double-double when the plain evaluation cannot
//!   resolve that); A − SP is Hurwitz (max Re λ(A − SP) < 0, the eigenvalues from the same QR
//!   iteration, or Routh–Hurwitz with `spectra` off) and P is positive definite. Otherwise the
//!   cold path runs ([`SolvePath::WarmFallbackToSchur`]). For indefinite S Newton's method is not
//!   monotone, can converge to a non-stabilizing solution, and in double precision can stagnate
//!   away from the solution on ill-conditioned data: hence the checks. (The double-double
//!   residual takes its exact products from a fused multiply-add where the CPU has one,
//!   detected at run time with the `std` feature, from Dekker's splitting otherwise: the same
//!   bits.)
//! - **Scaling.** Data with an entry outside 2^±256, or whose S and Q are out of balance by
//!   more than ≈ 2^±32, are solved in the exactly scaled frame (A, S, Q) →
//!   (2^ka A, 2^(ka−kb) S, 2^(ka+kb) Q), P → 2^kb P (powers of two: no rounding), which brings
//!   the Hamiltonian to unit size, and the answer is scaled back; other data are untouched.
//!
//! # The report
//!
//! Every solve returns a [`RiccatiReport`]: the relative residual
//!
//!   ‖AᵀP + PA + Q − PSP‖_F / max(‖ |Q| + |Aᵀ||P| + |P||A| + |P||S||P| ‖_F, MIN_POSITIVE)
//!
//! (|·| entrywise: the residual relative to the componentwise magnitude of the terms that
//! cancel in it, so that its rounding level is a small multiple of ε whatever the scaling and
//! sparsity of A, S and Q — a normwise scale such as ‖S‖‖P‖² would call a residual "small" that
//! is large relative to the terms actually present), the extreme eigenvalues of P, max Re λ(A − SP), the QR sweeps and Newton steps
//! spent, the path taken, rcond(U11) and the Hamiltonian's distance from the imaginary axis.
//!
//! # Sizes: one engine, instantiated per order
//!
//! The kernels (module `dense`: views; `schur`, `lyapunov`, `newton`, `solver`) are written
//! once, over column-major *column arrays* `[[f64; LD]]` with a compile-time leading dimension
//! LD and a runtime active order — LAPACK's layout, with the stride known to the compiler. The
//! engine `solver::solve::<NS, MS>` is instantiated for one exact order NS = n (MS = 2n for the
//! Hamiltonian), so every loop bound is a constant:
//!
//! - the fixed-size entries ([`solve`], [`solve_warm`], [`solve_with`], [`solve_hinf`],
//!   [`rho_min`]) take nalgebra `SMatrix<f64, N, N>` and pick the instantiation for N by a
//!   `match N` on the constant (one arm survives compilation; stable Rust cannot write `2 * N`
//!   in a generic array length, the match can name it); their storage is nalgebra's own column
//!   arrays, used in place, and their scratch a [`RiccatiWorkspace`], fresh per call or (with
//!   [`solve_with`]) the caller's;
//! - the dynamic entries ([`solve_dyn`], [`care_weight_dyn`], [`rho_min_dyn`], for Python's
//!   `care` up to n = [`MAX_DYN_ORDER`] = 16) dispatch the runtime n to the *same* 16
//!   instantiations.
//!
//! So there is exactly one algorithm, the core never allocates (all storage is stack arrays of
//! the exact size: 3 KiB of workspace at n = 4, and the cold path's Hamiltonian), and the n = 4 controller path is the same machine code as
//! Python's `care` at n = 4. Generic nalgebra `Dim` code was the alternative, but `Dyn` storage
//! needs `alloc`, and runtime-strided slices (the first version) ran 2–3× slower at n = 4.
//!
//! # Lyapunov solves, refinement, certificates
//!
//! Newton's Lyapunov equations use the symmetric Kronecker form for n ≤ 4 (10 unknowns, one
//! small elimination) and Bartels–Stewart above (see `lyapunov`). The refinement step after the
//! Schur method evaluates the residual in double-double arithmetic (see
//! [`RiccatiSettings::refine_above`] for why). With [`RiccatiSettings::spectra`] off, the
//! acceptance tests use an LDLᵀ factorization (P ≻ 0) and the Routh–Hurwitz criterion
//! (A − SP Hurwitz, n ≤ 4) instead of eigenvalues.

// Every acceptance test is written `!(x > limit)` on purpose: a NaN must fail it, and
// `partial_cmp` chains would hide that.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

mod dense;
mod gamma;
mod lyapunov;
mod newton;
mod roots;
mod schur;
mod solver;

use core::fmt;

use nalgebra::SMatrix;

use dense::{MatMut, MatRef};

pub use gamma::{rho_min_by, RhoMin, RhoSearch};

/// Largest order n of the dynamic entries ([`solve_dyn`] and friends).
pub const MAX_DYN_ORDER: usize = 16;
/// Largest number of columns of B (and of L) in the dynamic weight builders.
pub const MAX_DYN_INPUTS: usize = 32;

/// Which cause of [`RiccatiError::NoStabilizingSolution`] was found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Unstable {
    /// A Hamiltonian eigenvalue has |Re λ| ≤ `imaginary_axis_tol`·‖H‖_F: on the axis, or too
    /// near it to tell the stable from the anti-stable invariant subspace.
    NearImaginaryAxis,
    /// The Hamiltonian does not have exactly n eigenvalues with Re λ < 0.
    EigenvalueCount,
    /// Reordering the Schur form failed its stability test (a stable and an anti-stable
    /// eigenvalue too close to be separated accurately).
    SwapRejected,
    /// The computed P does not make A − SP Hurwitz.
    ClosedLoopNotHurwitz,
}

/// Where an iteration cap was hit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// The QR iteration on the Hamiltonian.
    HamiltonianQr,
    /// The QR iteration on the closed loop A − SP (the Hurwitz check).
    ClosedLoopQr,
    /// The symmetric eigenvalue iteration on P.
    SymmetricEigen,
}

/// Why a Riccati solve produced no solution.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RiccatiError {
    /// A, S, Q (or B, L, r, ρ) contain NaN or ±∞.
    NonFiniteInput,
    /// An argument outside its domain: r ≤ 0, ρ ≤ 0, a slice of the wrong length, an order
    /// above [`MAX_DYN_ORDER`], a singular R, a setting out of range.
    InvalidArgument { what: &'static str },
    /// No stabilizing solution: see [`Unstable`]. `stable` of the 2·`order` Hamiltonian
    /// eigenvalues have Re λ < 0; the smallest |Re λ| is `min_abs_real`, against the absolute
    /// `tolerance` = `imaginary_axis_tol`·‖H‖_F.
    NoStabilizingSolution { cause: Unstable, stable: usize, order: usize, min_abs_real: f64, tolerance: f64 },
    /// A stabilizing solution exists but is not positive definite: no valid H∞ solution.
    NotPositiveDefinite { min_eig: f64, max_eig: f64 },
    /// U11 is singular to working precision (rcond < `min_rcond`), or the solution's relative
    /// residual exceeds `max_residual` (NaN when not computed).
    IllConditioned { rcond: f64, residual: f64 },
    /// An iteration cap was hit.
    NoConvergence { stage: Stage },
    /// The stabilizing solution exists (found in a scaled frame, with every test passed) but is
    /// not representable: its largest entry, ≈ 2^`exponent`, overflows f64 or lies below its
    /// normal range.
    SolutionOutOfRange { exponent: i32 },
}

impl RiccatiError {
    /// The status name (`"NoStabilizingSolution"`, …), as Python's `RiccatiError.reason`.
    pub fn name(&self) -> &'static str {
        match self {
            Self::NonFiniteInput => "NonFiniteInput",
            Self::InvalidArgument { .. } => "InvalidArgument",
            Self::NoStabilizingSolution { .. } => "NoStabilizingSolution",
            Self::NotPositiveDefinite { .. } => "NotPositiveDefinite",
            Self::IllConditioned { .. } => "IllConditioned",
            Self::NoConvergence { .. } => "NoConvergence",
            Self::SolutionOutOfRange { .. } => "SolutionOutOfRange",
        }
    }
}

impl fmt::Display for RiccatiError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NonFiniteInput => write!(f, "non-finite value in the Riccati data"),
            Self::InvalidArgument { what } => write!(f, "invalid argument: {what}"),
            Self::NoStabilizingSolution { cause, stable, order, min_abs_real, tolerance } => match cause {
                Unstable::NearImaginaryAxis => write!(
                    f,
                    "no stabilizing solution: the Hamiltonian has an eigenvalue with |Re| = {min_abs_real:.3e} <= tolerance {tolerance:.3e}"
                ),
                Unstable::EigenvalueCount => write!(
                    f,
                    "no stabilizing solution: the Hamiltonian has {stable} eigenvalues with Re < 0, not {order}"
                ),
                Unstable::SwapRejected => write!(
                    f,
                    "no stabilizing solution: the stable and anti-stable Hamiltonian eigenvalues are too close to separate (smallest |Re| = {min_abs_real:.3e})"
                ),
                Unstable::ClosedLoopNotHurwitz => {
                    write!(f, "no stabilizing solution: the computed P does not make A - S P Hurwitz")
                }
            },
            Self::NotPositiveDefinite { min_eig, max_eig } => write!(
                f,
                "the stabilizing solution is not positive definite (eigenvalues of P from {min_eig:.3e} to {max_eig:.3e})"
            ),
            Self::IllConditioned { rcond, residual } => {
                if residual.is_nan() {
                    write!(f, "ill-conditioned: U11 is singular to working precision (rcond = {rcond:.3e})")
                } else {
                    write!(f, "ill-conditioned: relative residual {residual:.3e} is too large (rcond(U11) = {rcond:.3e})")
                }
            }
            Self::NoConvergence { stage } => write!(f, "iteration cap hit in {stage:?}"),
            Self::SolutionOutOfRange { exponent } => write!(
                f,
                "the stabilizing solution is outside the range of f64 (its largest entry is about 2^{exponent})"
            ),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for RiccatiError {}

/// Which path produced the solution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SolvePath {
    /// Ordered Schur method, no refinement (or the refinement did not lower the residual).
    Schur,
    /// Ordered Schur method plus Newton refinement steps.
    SchurRefined,
    /// Newton's method from the given P, accepted.
    Warm,
    /// Newton's method from the given P was rejected; the Schur method ran.
    WarmFallbackToSchur,
    /// As `WarmFallbackToSchur`, with Newton refinement steps.
    WarmFallbackToSchurRefined,
}

impl SolvePath {
    pub fn name(&self) -> &'static str {
        match self {
            Self::Schur => "Schur",
            Self::SchurRefined => "SchurRefined",
            Self::Warm => "Warm",
            Self::WarmFallbackToSchur => "WarmFallbackToSchur",
            Self::WarmFallbackToSchurRefined => "WarmFallbackToSchurRefined",
        }
    }
}

/// What a successful solve found (see the module doc for the residual's definition).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RiccatiReport {
    /// ‖AᵀP + PA + Q − PSP‖_F / max(‖ |Q| + |Aᵀ||P| + |P||A| + |P||S||P| ‖_F, MIN_POSITIVE),
    /// the numerator evaluated in double-double after a refinement step (and wherever the
    /// warm path needed it), in double otherwise.
    pub residual: f64,
    /// Smallest eigenvalue of P (NaN with `spectra: false`).
    pub min_eig_p: f64,
    /// Largest eigenvalue of P (NaN with `spectra: false`).
    pub max_eig_p: f64,
    /// max Re λ(A − SP) for the returned P (NaN with `spectra: false`).
    pub max_real_closed_loop: f64,
    /// Francis QR sweeps, all stages (Hamiltonian, Lyapunov solves, Hurwitz checks).
    pub qr_sweeps: u32,
    /// Newton steps (warm iterations, chord steps included, and the refinement steps).
    pub newton_steps: u32,
    pub path: SolvePath,
    /// Reciprocal 1-norm condition number of U11 (NaN on the warm path).
    pub rcond: f64,
    /// min |Re λ(H)| / ‖H‖_F (NaN on the warm path).
    pub imaginary_axis_distance: f64,
}

impl RiccatiReport {
    /// QR sweeps plus Newton steps.
    pub fn iterations(&self) -> u32 {
        self.qr_sweeps + self.newton_steps
    }
}

/// Settings of the Riccati solver; every field has a default ([`RiccatiSettings::default`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RiccatiSettings {
    /// Balance the Hamiltonian by a symplectic diagonal scaling (powers of two) before the QR
    /// iteration. Default `false`: on the exoskeleton and the random test classes it changed
    /// the accuracy by nothing measurable after the Newton refinement, and costs time.
    pub balance: bool,
    /// A Hamiltonian eigenvalue with |Re λ| ≤ `imaginary_axis_tol`·‖H‖_F counts as on the
    /// imaginary axis (→ `NoStabilizingSolution`). Default 1e-12. Range [0, 1).
    pub imaginary_axis_tol: f64,
    /// Smallest accepted reciprocal 1-norm condition number of U11 (→ `IllConditioned`).
    /// Default 1e-13. Range [0, 1).
    pub min_rcond: f64,
    /// Newton steps after the Schur solution (one, and a second while the first's error
    /// estimate is above 1e-14), on the residual evaluated in double-double arithmetic, each
    /// kept if it lowers that accurate residual. Default `true`.
    pub refine: bool,
    /// The refinement runs only when the (double-precision) relative residual exceeds this.
    /// Default 0: always. The step must use the accurate residual: at the rounding level the
    /// plain one is mostly noise (ε·|P||S||P| can dwarf the true residual), and a Newton step
    /// on noise moves P by up to ‖L⁻¹‖·noise (L the closed-loop Lyapunov operator) — on
    /// problems at 1.001 ρ_min that raised the error against a 32-digit solution from ≈ 1e-8 to
    /// ≈ 1e-4, while on badly scaled problems the same step is what brings the error from
    /// ≈ 1e-5 to ≈ 1e-9 (tests/test_riccati.py). Range [0, 1).
    pub refine_above: f64,
    /// The warm path is accepted when the relative residual is ≤ this. Default 1e-14: the
    /// forward error is about cond × residual, and at 1e-12 a random H∞ problem with ‖P‖ ≈ 2e4
    /// (rcond(U11) ≈ 5e-5) was accepted 8e-7 away from the Schur solution; one more Newton step
    /// (quadratic convergence) reaches the rounding level (≈ nε for this residual), so 1e-14 is
    /// always reachable and usually costs no extra step.
    pub warm_tol: f64,
    /// The warm path also needs convergence: with step sizes d_k = ‖Δ_k‖_F/‖P‖_F, after a
    /// Newton step either d_k ≤ 1e-14 or (k ≥ 2) d_k < d_{k−1} and the predicted next correction
    /// d_k³/d_{k−1}² ≤ `warm_step_tol`; after a chord step (k ≥ 2) d_k < d_{k−1} and
    /// d_k²/d_{k−1} ≤ `warm_step_tol` (linear convergence at the observed rate). Default 1e-12. On an ill-conditioned equation
    /// (‖P‖ ≈ 2.6e6) the iterates crept with steps of ~1e-6 and were 3e-6 from the solution with
    /// an (exactly evaluated) residual of 1e-17; only the convergence rate shows it, and those
    /// cases go to the Schur method (tests/properties.rs found the case). Range (0, 1).
    pub warm_step_tol: f64,
    /// Newton steps the warm path may take before falling back. Default 6. Range 1..=100.
    pub max_newton_steps: u32,
    /// A solution whose relative residual exceeds this is refused (→ `IllConditioned`).
    /// Default 1e-8. Range (0, ∞].
    pub max_residual: f64,
    /// Require P ≻ 0 (the H∞ condition). Default `true`; `false` for a general CARE.
    pub require_positive_definite: bool,
    /// P counts as positive definite when λ_min(P) > `pd_rtol`·|λ_max(P)| (and > 0).
    /// Default 1e-13. Range [0, 1).
    pub pd_rtol: f64,
    /// Compute the spectra for the report: λ_min(P), λ_max(P) (symmetric QR) and
    /// max Re λ(A − SP) (the QR iteration on the closed loop). Default `true`.
    ///
    /// With `false` the acceptance tests use certificates instead and those three fields are
    /// NaN: P ≻ 0 by an LDLᵀ factorization whose pivots all exceed 8nε·max P_ii, and
    /// A − SP Hurwitz by the Routh–Hurwitz criterion on its characteristic polynomial
    /// (Faddeev–LeVerrier; n ≤ 4), each test passing only with a relative margin of 1e-10; an
    /// inconclusive test (inside the margin, or n > 4) falls back to the eigenvalues. This is
    /// the controller's setting at 1 kHz, where the spectra are diagnostics it does not read.
    pub spectra: bool,
    /// How the Schur method finds the stable invariant subspace. Default
    /// [`SchurOrdering::Shifts`]; [`rho_min`] always uses [`SchurOrdering::Swaps`].
    pub ordering: SchurOrdering,
}

/// The two orderings of the Hamiltonian's Schur form (both give a block Schur form whose
/// leading n Schur vectors span the stable invariant subspace).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SchurOrdering {
    /// The unstable eigenvalues, estimated from the Hamiltonian's characteristic polynomial
    /// (even: a degree-n polynomial in λ², its roots found by Laguerre's method), are deflated
    /// at the bottom of the Hessenberg form by QR sweeps with them as shifts, two at a time,
    /// smallest first: about two sweeps per pair, no swaps, and the stable block never
    /// iterated (on the exoskeleton problem 41 k instructions against 71 k).
    /// When an estimate is unusable or a deflation fails (eigenvalues near the axis, shift
    /// blurring), the solve falls back to [`SchurOrdering::Swaps`], which then also classifies
    /// the failure.
    Shifts,
    /// The real Schur form by the Francis QR iteration, then the stable eigenvalues moved to
    /// the top by swapping 1×1 and 2×2 blocks (Bai–Demmel, as LAPACK dtrexc): Laub's method as
    /// published. The spectrum is read from the whole Schur form, which is what the
    /// γ-iteration needs at the boundary of feasibility.
    Swaps,
}

impl Default for RiccatiSettings {
    fn default() -> Self {
        Self {
            balance: false,
            imaginary_axis_tol: 1e-12,
            min_rcond: 1e-13,
            refine: true,
            refine_above: 0.0,
            warm_tol: 1e-14,
            warm_step_tol: 1e-12,
            max_newton_steps: 6,
            max_residual: 1e-8,
            require_positive_definite: true,
            pd_rtol: 1e-13,
            spectra: true,
            ordering: SchurOrdering::Shifts,
        }
    }
}

impl RiccatiSettings {
    /// Settings for a general CARE (no positive-definiteness requirement).
    pub fn care() -> Self {
        Self { require_positive_definite: false, ..Self::default() }
    }

    /// Checks every field's range (→ `InvalidArgument` naming the field).
    pub fn validate(&self) -> Result<(), RiccatiError> {
        let unit = |v: f64| (0.0..1.0).contains(&v);
        if !unit(self.imaginary_axis_tol) {
            return Err(RiccatiError::InvalidArgument { what: "imaginary_axis_tol must be in [0, 1)" });
        }
        if !unit(self.min_rcond) {
            return Err(RiccatiError::InvalidArgument { what: "min_rcond must be in [0, 1)" });
        }
        if !unit(self.refine_above) {
            return Err(RiccatiError::InvalidArgument { what: "refine_above must be in [0, 1)" });
        }
        if !unit(self.warm_tol) {
            return Err(RiccatiError::InvalidArgument { what: "warm_tol must be in [0, 1)" });
        }
        if !(self.warm_step_tol > 0.0 && self.warm_step_tol < 1.0) {
            return Err(RiccatiError::InvalidArgument { what: "warm_step_tol must be in (0, 1)" });
        }
        if self.max_newton_steps == 0 || self.max_newton_steps > 100 {
            return Err(RiccatiError::InvalidArgument { what: "max_newton_steps must be in 1..=100" });
        }
        if !(self.max_residual > 0.0) {
            return Err(RiccatiError::InvalidArgument { what: "max_residual must be > 0" });
        }
        if !unit(self.pd_rtol) {
            return Err(RiccatiError::InvalidArgument { what: "pd_rtol must be in [0, 1)" });
        }
        Ok(())
    }
}

/// A solution and its report.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RiccatiSolution<const N: usize> {
    pub p: SMatrix<f64, N, N>,
    pub report: RiccatiReport,
}

fn check_weight_scalars(r: f64, rho: f64) -> Result<(), RiccatiError> {
    if !(r.is_finite() && rho.is_finite()) {
        return Err(RiccatiError::NonFiniteInput);
    }
    if !(r > 0.0) {
        return Err(RiccatiError::InvalidArgument { what: "r must be > 0" });
    }
    if !(rho > 0.0) {
        return Err(RiccatiError::InvalidArgument { what: "rho must be > 0" });
    }
    Ok(())
}

/// The scalars (2/r, ρ⁻²) of the H∞ weight, for r and ρ finite and > 0 whose 2/r is finite
/// (r ≥ 2/f64::MAX ≈ 1.12e-308) and whose ρ² is a normal number (ρ ≥ 1.49e-154: below, ρ⁻²
/// overflows or comes from a ρ² that kept fewer than 53 bits). A huge ρ gives ρ⁻² = 0, the
/// LQR limit.
pub(crate) fn weight_scalars(r: f64, rho: f64) -> Result<(f64, f64), RiccatiError> {
    check_weight_scalars(r, rho)?;
    let control = 2.0 / r;
    if !control.is_finite() {
        return Err(RiccatiError::InvalidArgument { what: "r is too small: 2/r overflows" });
    }
    let rho2 = rho * rho;
    if !(rho2 >= f64::MIN_POSITIVE) {
        return Err(RiccatiError::InvalidArgument { what: "rho is too small: 1/rho² is out of the double range" });
    }
    Ok((control, 1.0 / rho2))
}

/// What [`hinf_weight`] and [`hinf_weight_dyn`] report for B, L, r and ρ whose products leave
/// the double range where that changes S (see [`WeightEntry::check`]).
const WEIGHT_OVERFLOWS: RiccatiError =
    RiccatiError::InvalidArgument { what: "S = (2/r) B Bᵀ − ρ⁻² L Lᵀ overflows" };
const WEIGHT_UNDERFLOWS: RiccatiError = RiccatiError::InvalidArgument {
    what: "S = (2/r) B Bᵀ − ρ⁻² L Lᵀ underflows in double precision (B, L, r or rho too badly scaled)",
};

/// One entry of w·X Xᵀ, formed as Σ_c (w·x_ic)·x_jc — the order of every H∞ weight, so that
/// the fixed-size and the dynamic entries agree bit for bit — with the magnitude
/// Σ_c |w x_ic x_jc| of its rounding and the bound of what the products w·x_ic below the
/// normal range lost there ([`UNDERFLOW_ERROR`] each, times |x_jc|; a last product below the
/// range is the entry's own rounding).
#[derive(Clone, Copy, Default)]
struct WeightEntry {
    value: f64,
    magnitude: f64,
    lost: f64,
}

impl WeightEntry {
    /// From the pairs (x_ic, x_jc), c = 1..k, and `low` = [`any_low`] of w and X: only then
    /// are the losses and the magnitude summed (never on sane data: the controller forms this
    /// weight at every sample); otherwise nothing was lost and |value| stands for the magnitude.
    #[inline(always)]
    fn gram(w: f64, low: bool, pairs: impl Iterator<Item = (f64, f64)> + Clone) -> Self {
        let mut e = Self::default();
        for (xi, xj) in pairs.clone() {
            e.value += w * xi * xj;
        }
        if low {
            for (xi, xj) in pairs {
                e.magnitude += (w * xi * xj).abs();
                e.lost += lost_in_product(w, xi) * xj.abs();
            }
        } else {
            e.magnitude = e.value.abs();
        }
        e
    }

    /// The entry of S = control − disturbance, refused where it overflows or where the
    /// underflow losses exceed its rounding level ε·magnitude (plus one subnormal spacing).
    #[inline(always)]
    fn check(control: Self, disturbance: Self) -> Result<f64, RiccatiError> {
        let v = control.value - disturbance.value;
        if !v.is_finite() {
            return Err(WEIGHT_OVERFLOWS);
        }
        let lost = control.lost + disturbance.lost;
        if lost > 0.0 && lost > f64::EPSILON * (control.magnitude + disturbance.magnitude) + UNDERFLOW_ERROR {
            return Err(WEIGHT_UNDERFLOWS);
        }
        Ok(v)
    }
}

/// Whether some product w·x of nonzero factors falls below the normal range (see
/// [`WeightEntry::gram`]).
#[inline(always)]
fn any_low(w: f64, x: impl Iterator<Item = f64>) -> bool {
    let mut low = false;
    for v in x {
        low |= lost_in_product(w, v) > 0.0;
    }
    low
}

/// w·X Xᵀ for the N×K X (the lower triangle, mirrored), checked as S's entries are.
fn scaled_gram<const N: usize, const K: usize>(
    x: &SMatrix<f64, N, K>,
    w: f64,
    out: &mut SMatrix<f64, N, N>,
    mut combine: impl FnMut(usize, usize, WeightEntry) -> Result<f64, RiccatiError>,
) -> Result<(), RiccatiError> {
    let low = any_low(w, x.iter().copied());
    for j in 0..N {
        for i in j..N {
            let v = combine(i, j, WeightEntry::gram(w, low, (0..K).map(|c| (x[(i, c)], x[(j, c)]))))?;
            out[(i, j)] = v;
            out[(j, i)] = v;
        }
    }
    Ok(())
}

/// The H∞ weight S = (2/r) B Bᵀ − (1/ρ²) L Lᵀ (symmetric, typically indefinite).
/// `r` and `rho` must be finite and > 0, with 2/r finite (r ≥ 1.12e-308) and ρ ≥ 1.49e-154 (ρ²
/// a normal number); B and L finite, and S within the double range (`InvalidArgument`
/// otherwise, as for products below the range that would change S by more than its rounding).
pub fn hinf_weight<const N: usize, const M: usize, const K: usize>(
    b: &SMatrix<f64, N, M>,
    r: f64,
    rho: f64,
    l: &SMatrix<f64, N, K>,
) -> Result<SMatrix<f64, N, N>, RiccatiError> {
    check_weight_scalars(r, rho)?;
    // Non-finite data before the range of D's products (B = NaN with an overflowing ρ⁻²LLᵀ is
    // NonFiniteInput, as when D is in range).
    if !b.iter().all(|v| v.is_finite()) {
        return Err(RiccatiError::NonFiniteInput);
    }
    hinf_weight_with(b, r, &disturbance_weight(rho, l)?)
}

/// ρ⁻² L Lᵀ, the disturbance part of [`hinf_weight`]: it changes only with ρ and L, so the
/// controller forms it once. `rho` must be finite and > 0, L finite.
pub fn disturbance_weight<const N: usize, const K: usize>(
    rho: f64,
    l: &SMatrix<f64, N, K>,
) -> Result<SMatrix<f64, N, N>, RiccatiError> {
    let (_, w) = weight_scalars(1.0, rho)?;
    if !l.iter().all(|v| v.is_finite()) {
        return Err(RiccatiError::NonFiniteInput);
    }
    let mut d = SMatrix::zeros();
    scaled_gram(l, w, &mut d, |_, _, e| WeightEntry::check(e, WeightEntry::default()))?;
    Ok(d)
}

/// S = (2/r) B Bᵀ − D for D = [`disturbance_weight`]`(ρ, L)`: the same bits as
/// [`hinf_weight`] and [`hinf_weight_dyn`]. `r` must be finite and > 0, B finite.
pub fn hinf_weight_with<const N: usize, const M: usize>(
    b: &SMatrix<f64, N, M>,
    r: f64,
    disturbance: &SMatrix<f64, N, N>,
) -> Result<SMatrix<f64, N, N>, RiccatiError> {
    let (w, _) = weight_scalars(r, 1.0)?;
    if !b.iter().all(|v| v.is_finite()) {
        return Err(RiccatiError::NonFiniteInput);
    }
    // D's range was checked where it was formed; here its entries count as their magnitude
    // (so the refusals are those of `hinf_weight_dyn` unless D's own products were low too).
    let mut s = SMatrix::zeros();
    scaled_gram(b, w, &mut s, |i, j, e| {
        let d = disturbance[(i, j)];
        WeightEntry::check(e, WeightEntry { value: d, magnitude: d.abs(), lost: 0.0 })
    })?;
    Ok(s)
}

fn solve_order<const N: usize, const MS: usize>(
    work: &mut RiccatiWorkspace<N>,
    a: &SMatrix<f64, N, N>,
    s: &SMatrix<f64, N, N>,
    q: &SMatrix<f64, N, N>,
    warm: Option<&SMatrix<f64, N, N>>,
    settings: &RiccatiSettings,
) -> Result<RiccatiSolution<N>, RiccatiError> {
    let mut p = SMatrix::<f64, N, N>::zeros();
    let inputs = solver::Inputs {
        n: N,
        a: MatRef::new(&a.data.0),
        s: MatRef::new(&s.data.0),
        q: MatRef::new(&q.data.0),
        warm: warm.map(|w| MatRef::new(&w.data.0)),
        factor: None,
    };
    let report = solver::solve::<N, MS>(&inputs, &mut MatMut::new(&mut p.data.0), &mut work.0, settings)?;
    Ok(RiccatiSolution { p, report })
}

/// [`solve`] (`warm` `None`) or [`solve_warm`] in the caller's `work`: the same results,
/// without a fresh workspace per call. The fixed-size entry behind all of them: the engine
/// instantiated for exactly N (Hamiltonian 2N), chosen at compile time (`N` is a constant, so
/// only one arm survives), so every kernel runs with compile-time sizes.
pub fn solve_with<const N: usize>(
    work: &mut RiccatiWorkspace<N>,
    a: &SMatrix<f64, N, N>,
    s: &SMatrix<f64, N, N>,
    q: &SMatrix<f64, N, N>,
    warm: Option<&SMatrix<f64, N, N>>,
    settings: &RiccatiSettings,
) -> Result<RiccatiSolution<N>, RiccatiError> {
    match N {
        1 => solve_order::<N, 2>(work, a, s, q, warm, settings),
        2 => solve_order::<N, 4>(work, a, s, q, warm, settings),
        3 => solve_order::<N, 6>(work, a, s, q, warm, settings),
        4 => solve_order::<N, 8>(work, a, s, q, warm, settings),
        5 => solve_order::<N, 10>(work, a, s, q, warm, settings),
        6 => solve_order::<N, 12>(work, a, s, q, warm, settings),
        7 => solve_order::<N, 14>(work, a, s, q, warm, settings),
        8 => solve_order::<N, 16>(work, a, s, q, warm, settings),
        9 => solve_order::<N, 18>(work, a, s, q, warm, settings),
        10 => solve_order::<N, 20>(work, a, s, q, warm, settings),
        11 => solve_order::<N, 22>(work, a, s, q, warm, settings),
        12 => solve_order::<N, 24>(work, a, s, q, warm, settings),
        13 => solve_order::<N, 26>(work, a, s, q, warm, settings),
        14 => solve_order::<N, 28>(work, a, s, q, warm, settings),
        15 => solve_order::<N, 30>(work, a, s, q, warm, settings),
        16 => solve_order::<N, 32>(work, a, s, q, warm, settings),
        _ => Err(RiccatiError::InvalidArgument { what: "order must be in 1..=16" }),
    }
}

/// The stabilizing solution of AᵀP + PA + Q − PSP = 0 by the ordered Schur method (the cold
/// path), 1 ≤ N ≤ 16 (larger N: `InvalidArgument`). S and Q must be symmetric (the method
/// assumes it; [`hinf_weight`] and [`care_weight_dyn`] build a symmetric S).
pub fn solve<const N: usize>(
    a: &SMatrix<f64, N, N>,
    s: &SMatrix<f64, N, N>,
    q: &SMatrix<f64, N, N>,
    settings: &RiccatiSettings,
) -> Result<RiccatiSolution<N>, RiccatiError> {
    solve_with(&mut RiccatiWorkspace::new(), a, s, q, None, settings)
}

/// As [`solve`], warm-started from `p_prev` (typically the previous sample's P): Newton's
/// method, falling back to the Schur method when it is not accepted (see the module doc).
pub fn solve_warm<const N: usize>(
    a: &SMatrix<f64, N, N>,
    s: &SMatrix<f64, N, N>,
    q: &SMatrix<f64, N, N>,
    p_prev: &SMatrix<f64, N, N>,
    settings: &RiccatiSettings,
) -> Result<RiccatiSolution<N>, RiccatiError> {
    solve_with(&mut RiccatiWorkspace::new(), a, s, q, Some(p_prev), settings)
}

/// The scratch memory of the fixed-size solves (≈ 3 kB at N = 4), for a caller that solves
/// at every sample: [`solve_with`] reuses it where [`solve`] and [`solve_warm`] zero a fresh
/// one per call. No result depends on what it holds.
#[derive(Clone)]
pub struct RiccatiWorkspace<const N: usize>(solver::Workspace<N>);

impl<const N: usize> RiccatiWorkspace<N> {
    pub fn new() -> Self {
        Self(solver::Workspace::new())
    }
}

impl<const N: usize> Default for RiccatiWorkspace<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> fmt::Debug for RiccatiWorkspace<N> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("RiccatiWorkspace").finish_non_exhaustive()
    }
}

/// The H∞ Riccati equation AᵀP + PA + Q − P[(2/r)BBᵀ − ρ⁻²LLᵀ]P = 0: [`hinf_weight`], then
/// [`solve`] (or [`solve_warm`] when `p_prev` is given).
#[allow(clippy::too_many_arguments)]
pub fn solve_hinf<const N: usize, const M: usize, const K: usize>(
    a: &SMatrix<f64, N, N>,
    b: &SMatrix<f64, N, M>,
    q: &SMatrix<f64, N, N>,
    r: f64,
    rho: f64,
    l: &SMatrix<f64, N, K>,
    p_prev: Option<&SMatrix<f64, N, N>>,
    settings: &RiccatiSettings,
) -> Result<RiccatiSolution<N>, RiccatiError> {
    let s = hinf_weight(b, r, rho, l)?;
    solve_with(&mut RiccatiWorkspace::new(), a, &s, q, p_prev, settings)
}

/// The smallest ρ for which the H∞ equation at (A, B, Q, r, L) has a stabilizing, positive
/// definite solution (cold path with `settings`, its ordering always
/// [`SchurOrdering::Swaps`]: at the boundary the spectrum is read from the whole Schur form),
/// by the bisection of [`rho_min_by`].
#[allow(clippy::too_many_arguments)]
pub fn rho_min<const N: usize, const M: usize, const K: usize>(
    a: &SMatrix<f64, N, N>,
    b: &SMatrix<f64, N, M>,
    q: &SMatrix<f64, N, N>,
    r: f64,
    l: &SMatrix<f64, N, K>,
    settings: &RiccatiSettings,
    search: &RhoSearch,
) -> Result<RhoMin, RiccatiError> {
    weight_scalars(r, 1.0)?;
    let settings = RiccatiSettings { ordering: SchurOrdering::Swaps, ..*settings };
    rho_min_by(|rho| solve_hinf(a, b, q, r, rho, l, None, &settings).map(|_| ()), search)
}

fn check_len(len: usize, needed: usize, what: &'static str) -> Result<(), RiccatiError> {
    if len < needed {
        Err(RiccatiError::InvalidArgument { what })
    } else {
        Ok(())
    }
}

/// What [`columns`] and [`columns_mut`] report for a slice shorter than NS².
const SHORT_SLICE: RiccatiError = RiccatiError::InvalidArgument { what: "a matrix has fewer than n*n entries" };

/// The first NS² entries of a column-major slice, seen as NS columns (no copy).
fn columns<const NS: usize>(m: &[f64]) -> Result<&[[f64; NS]; NS], RiccatiError> {
    m.as_chunks::<NS>().0.get(..NS).and_then(|c| c.try_into().ok()).ok_or(SHORT_SLICE)
}

/// [`columns`], mutable.
fn columns_mut<const NS: usize>(m: &mut [f64]) -> Result<&mut [[f64; NS]; NS], RiccatiError> {
    m.as_chunks_mut::<NS>().0.get_mut(..NS).and_then(|c| c.try_into().ok()).ok_or(SHORT_SLICE)
}

fn solve_dyn_in<const NS: usize, const MS: usize>(
    a: &[f64],
    s: &[f64],
    q: &[f64],
    factor: Option<&WeightFactor<'_>>,
    p_prev: Option<&[f64]>,
    p: &mut [f64],
    settings: &RiccatiSettings,
) -> Result<RiccatiReport, RiccatiError> {
    let mut work = solver::Workspace::<NS>::new();
    let factor = match factor {
        Some(f) => {
            let g = f.columns.as_chunks::<NS>().0.get(..f.weights.k()).ok_or(SHORT_FACTOR)?;
            Some(newton::Factor { g, w: f.weights, shift: f.shift, exp: 0 })
        }
        None => None,
    };
    let inputs = solver::Inputs {
        n: NS,
        a: MatRef::new(columns::<NS>(a)?),
        s: MatRef::new(columns::<NS>(s)?),
        q: MatRef::new(columns::<NS>(q)?),
        warm: p_prev.map(columns::<NS>).transpose()?.map(MatRef::new),
        factor,
    };
    // The solver starts from a zero P, as the fixed-size entry's.
    let p = columns_mut::<NS>(p)?;
    *p = [[0.0; NS]; NS];
    solver::solve::<NS, MS>(&inputs, &mut MatMut::new(p), &mut work, settings)
}

/// What [`solve_dyn_factored`] reports for factor columns shorter than n·k entries.
const SHORT_FACTOR_WHAT: &str = "the factor of S has fewer than n*k entries for its k weights";
const SHORT_FACTOR: RiccatiError = RiccatiError::InvalidArgument { what: SHORT_FACTOR_WHAT };

/// The exact form of the weight S = G W Gᵀ + shift·I that [`solve_dyn_factored`]'s refinement
/// evaluates its residual with: G is n×k column-major (`columns`, k set by `weights`). The S
/// passed beside it must be its rounding to double (as [`hinf_weight_dyn`] and
/// [`care_weight_dyn`] make it): the Schur method, the certificates and the closed loop use
/// that S, the refinement steps the factors — on ill-conditioned equations ε-sized changes of S
/// move P by many digits (rounding S destroys its rank-k structure), and the data's own
/// solution is what the caller asked for.
#[derive(Clone, Copy, Debug)]
pub struct WeightFactor<'a> {
    pub columns: &'a [f64],
    pub weights: FactorWeights<'a>,
    pub shift: f64,
}

/// The W of a [`WeightFactor`].
#[derive(Clone, Copy, Debug)]
pub enum FactorWeights<'a> {
    /// W = diag(w), k = w.len(): the H∞ weight's 2/r and −ρ⁻².
    Diagonal(&'a [f64]),
    /// W = `values` + `low`, symmetric k×k, column-major, k ≤ [`MAX_DYN_INPUTS`]: R⁻¹ of a
    /// CARE to double-double accuracy ([`care_weight_dyn`]); `low`, the tails below the
    /// rounding of `values`, may be empty (W = `values`).
    Symmetric { k: usize, values: &'a [f64], low: &'a [f64] },
}

impl FactorWeights<'_> {
    /// The number of factor columns k.
    fn k(&self) -> usize {
        match *self {
            Self::Diagonal(w) => w.len(),
            Self::Symmetric { k, .. } => k,
        }
    }

    /// The weights' entries (of a symmetric W, the first k² values and tails as far as given).
    fn entries(&self) -> impl Iterator<Item = &f64> {
        let (values, low): (&[f64], &[f64]) = match *self {
            Self::Diagonal(w) => (w, &[]),
            Self::Symmetric { k, values, low } => {
                (values.get(..k * k).unwrap_or(values), low.get(..k * k).unwrap_or(low))
            }
        };
        values.iter().chain(low)
    }
}

/// Dynamic-order solve: `a`, `s`, `q` (and `p_prev`, `p`) are n×n column-major slices
/// (length ≥ n²), 1 ≤ n ≤ [`MAX_DYN_ORDER`]. Writes P into `p[..n²]` (after an error, `p`
/// holds no solution). The runtime n selects
/// the same engine instantiation the fixed-size entry [`solve`] / [`solve_warm`] uses for
/// N = n: one algorithm, compile-time sizes in both.
pub fn solve_dyn(
    n: usize,
    a: &[f64],
    s: &[f64],
    q: &[f64],
    p_prev: Option<&[f64]>,
    p: &mut [f64],
    settings: &RiccatiSettings,
) -> Result<RiccatiReport, RiccatiError> {
    solve_dyn_factored(n, a, s, q, None, p_prev, p, settings)
}

/// [`solve_dyn`] with the exact form of S for the refinement's residual ([`WeightFactor`];
/// `None`: S as given). Its entries must be finite (else `NonFiniteInput`).
#[allow(clippy::too_many_arguments)]
pub fn solve_dyn_factored(
    n: usize,
    a: &[f64],
    s: &[f64],
    q: &[f64],
    factor: Option<&WeightFactor<'_>>,
    p_prev: Option<&[f64]>,
    p: &mut [f64],
    settings: &RiccatiSettings,
) -> Result<RiccatiReport, RiccatiError> {
    if n == 0 || n > MAX_DYN_ORDER {
        return Err(RiccatiError::InvalidArgument { what: "order must be in 1..=16" });
    }
    let n2 = n * n;
    check_len(a.len(), n2, "A has fewer than n*n entries")?;
    check_len(s.len(), n2, "S has fewer than n*n entries")?;
    check_len(q.len(), n2, "Q has fewer than n*n entries")?;
    check_len(p.len(), n2, "P has fewer than n*n entries")?;
    if let Some(p0) = p_prev {
        check_len(p0.len(), n2, "the warm start has fewer than n*n entries")?;
    }
    if let Some(f) = factor {
        let k = f.weights.k();
        check_len(f.columns.len(), n * k, SHORT_FACTOR_WHAT)?;
        if let FactorWeights::Symmetric { values, low, .. } = f.weights {
            if k > MAX_DYN_INPUTS {
                return Err(RiccatiError::InvalidArgument { what: "a symmetric factor weight has at most 32 columns" });
            }
            check_len(values.len(), k * k, "the symmetric factor weight has fewer than k*k entries")?;
            if !low.is_empty() {
                check_len(low.len(), k * k, "the symmetric factor weight's tails are fewer than k*k")?;
            }
        }
        if !(f.columns.iter().chain(f.weights.entries()).all(|v| v.is_finite()) && f.shift.is_finite()) {
            return Err(RiccatiError::NonFiniteInput);
        }
    }
    match n {
        1 => solve_dyn_in::<1, 2>(a, s, q, factor, p_prev, p, settings),
        2 => solve_dyn_in::<2, 4>(a, s, q, factor, p_prev, p, settings),
        3 => solve_dyn_in::<3, 6>(a, s, q, factor, p_prev, p, settings),
        4 => solve_dyn_in::<4, 8>(a, s, q, factor, p_prev, p, settings),
        5 => solve_dyn_in::<5, 10>(a, s, q, factor, p_prev, p, settings),
        6 => solve_dyn_in::<6, 12>(a, s, q, factor, p_prev, p, settings),
        7 => solve_dyn_in::<7, 14>(a, s, q, factor, p_prev, p, settings),
        8 => solve_dyn_in::<8, 16>(a, s, q, factor, p_prev, p, settings),
        9 => solve_dyn_in::<9, 18>(a, s, q, factor, p_prev, p, settings),
        10 => solve_dyn_in::<10, 20>(a, s, q, factor, p_prev, p, settings),
        11 => solve_dyn_in::<11, 22>(a, s, q, factor, p_prev, p, settings),
        12 => solve_dyn_in::<12, 24>(a, s, q, factor, p_prev, p, settings),
        13 => solve_dyn_in::<13, 26>(a, s, q, factor, p_prev, p, settings),
        14 => solve_dyn_in::<14, 28>(a, s, q, factor, p_prev, p, settings),
        15 => solve_dyn_in::<15, 30>(a, s, q, factor, p_prev, p, settings),
        16 => solve_dyn_in::<16, 32>(a, s, q, factor, p_prev, p, settings),
        _ => Err(RiccatiError::InvalidArgument { what: "order must be in 1..=16" }),
    }
}

/// S = (2/r) B Bᵀ − (1/ρ²) L Lᵀ for column-major B (n×m) and L, into `s` (n×n): the bits of
/// [`hinf_weight`], and its errors. L is n×k column-major (`Some((k, l))`) or the identity
/// (`None`, the paper's choice: then ρ⁻² is subtracted from the diagonal alone, the same
/// values the identity's zero products give).
pub fn hinf_weight_dyn(
    n: usize,
    m: usize,
    b: &[f64],
    r: f64,
    rho: f64,
    l: Option<(usize, &[f64])>,
    s: &mut [f64],
) -> Result<(), RiccatiError> {
    let (wb, wl) = weight_scalars(r, rho)?;
    if n == 0 || n > MAX_DYN_ORDER {
        return Err(RiccatiError::InvalidArgument { what: "order must be in 1..=16" });
    }
    check_len(b.len(), n * m, "B has fewer than n*m entries")?;
    check_len(s.len(), n * n, "S has fewer than n*n entries")?;
    let l = match l {
        Some((k, l)) => {
            check_len(l.len(), n * k, "L has fewer than n*k entries")?;
            Some(&l[..n * k])
        }
        None => None,
    };
    let b = &b[..n * m];
    if !(b.iter().all(|v| v.is_finite()) && l.is_none_or(|l| l.iter().all(|v| v.is_finite()))) {
        return Err(RiccatiError::NonFiniteInput);
    }
    fn pairs(x: &[f64], n: usize, i: usize, j: usize) -> impl Iterator<Item = (f64, f64)> + Clone + '_ {
        x.chunks_exact(n).map(move |col| (col[i], col[j]))
    }
    let low_b = any_low(wb, b.iter().copied());
    let low_l = l.map_or_else(|| any_low(wl, [1.0].into_iter()), |l| any_low(wl, l.iter().copied()));
    for j in 0..n {
        for i in j..n {
            let control = WeightEntry::gram(wb, low_b, pairs(b, n, i, j));
            let disturbance = match l {
                Some(l) => WeightEntry::gram(wl, low_l, pairs(l, n, i, j)),
                None if i == j => WeightEntry::gram(wl, low_l, [(1.0, 1.0)].into_iter()),
                None => WeightEntry::default(),
            };
            let v = WeightEntry::check(control, disturbance)?;
            s[i + j * n] = v;
            s[j + i * n] = v;
        }
    }
    Ok(())
}

/// S = B R⁻¹ Bᵀ for column-major B (n×m) and a symmetric invertible R (m×m, possibly
/// indefinite), into `s` (n×n), and R⁻¹ to double-double accuracy, the rounded values into
/// `r_inverse` and their tails into `r_inverse_low` (m×m each, symmetric: the weights of the
/// factored S, [`FactorWeights::Symmetric`]), n ≤ [`MAX_DYN_ORDER`], m ≤ [`MAX_DYN_INPUTS`].
/// S is formed from the rounded R⁻¹, so that it is the rounding of B R⁻¹ Bᵀ even for a badly
/// conditioned R (Gaussian elimination alone leaves R⁻¹ ≈ κ(R)ε off). A singular R (a zero
/// pivot, or a reciprocal 1-norm condition number below 1e-14) is `InvalidArgument`, and so
/// are B and R whose products over- or underflow in forming S (an underflow whose loss could
/// exceed ε|B||R⁻¹||B|ᵀ, the level of S's own rounding: each such product is up to 2⁻¹⁰⁷⁴ off).
pub fn care_weight_dyn(
    n: usize,
    m: usize,
    b: &[f64],
    r: &[f64],
    s: &mut [f64],
    r_inverse: &mut [f64],
    r_inverse_low: &mut [f64],
) -> Result<(), RiccatiError> {
    if m == 0 || m > MAX_DYN_INPUTS || n > MAX_DYN_ORDER {
        return Err(RiccatiError::InvalidArgument { what: "B must have 1..=32 columns and at most 16 rows" });
    }
    check_len(b.len(), n * m, "B has fewer than n*m entries")?;
    check_len(r.len(), m * m, "R has fewer than m*m entries")?;
    check_len(s.len(), n * n, "S has fewer than n*n entries")?;
    check_len(r_inverse.len(), m * m, "the inverse of R has fewer than m*m entries")?;
    check_len(r_inverse_low.len(), m * m, "the tails of the inverse of R have fewer than m*m entries")?;
    if !(b[..n * m].iter().all(|v| v.is_finite()) && r[..m * m].iter().all(|v| v.is_finite())) {
        return Err(RiccatiError::NonFiniteInput);
    }
    // Storage for the usual few inputs, or for the most: zeroing the largest (20 KB) cost more
    // than the rest of a 4×4 weight.
    let out = (s, r_inverse, r_inverse_low);
    if m <= FEW_INPUTS {
        care_weight_in::<FEW_INPUTS>(n, m, b, r, out)
    } else {
        care_weight_in::<MAX_DYN_INPUTS>(n, m, b, r, out)
    }
}

/// Inputs up to which [`care_weight_dyn`] works in small storage.
const FEW_INPUTS: usize = 4;

/// [`care_weight_dyn`] for validated data, m ≤ CAP; `out` = (S, R⁻¹, its tails).
/// The absolute error of a product of two nonzero doubles that falls below the normal range
/// is at most the spacing of the subnormal numbers, 2⁻¹⁰⁷⁴: a loss that a large factor
/// afterwards can raise above the rounding of S (B = [1e300, 1e-300], R⁻¹ = [[0, 1e-300],
/// [1e-300, 0]]: one term of R⁻¹Bᵀ underflowed, and S came out halved). [`care_weight_dyn`]
/// refuses data where the bound of that loss, propagated through B, exceeds ε|B||R⁻¹||B|ᵀ
/// plus one subnormal spacing; entries of S that are themselves below the double range are
/// rounded, not refused (fuzzing: B ≈ 1e-300, R ≈ 2.5e-265, S ≈ 1e-336 was refused).
const UNDERFLOW_ERROR: f64 = f64::from_bits(1);

/// [`UNDERFLOW_ERROR`] for a product x·y of nonzero factors below the normal range, else 0.
fn lost_in_product(x: f64, y: f64) -> f64 {
    if x != 0.0 && y != 0.0 && (x * y).abs() < f64::MIN_POSITIVE {
        UNDERFLOW_ERROR
    } else {
        0.0
    }
}

fn care_weight_in<const CAP: usize>(
    n: usize,
    m: usize,
    b: &[f64],
    r: &[f64],
    (s, r_inverse, r_inverse_low): (&mut [f64], &mut [f64], &mut [f64]),
) -> Result<(), RiccatiError> {
    let mut lu = [[0.0f64; CAP]; CAP];
    let mut x = [[0.0f64; CAP]; CAP];
    for j in 0..m {
        for i in 0..m {
            lu[j][i] = r[i + j * m];
        }
        x[j][j] = 1.0;
    }
    let mut lum = MatMut::new(&mut lu);
    let norm_r = dense::norm_one(m, m, lum.rb());
    if dense::gauss_solve(m, &mut lum, &mut MatMut::new(&mut x), m).is_err() {
        return Err(RiccatiError::InvalidArgument { what: "R is singular" });
    }
    let norm_inv = dense::norm_one(m, m, MatRef::new(&x));
    if !(1.0 / (norm_r * norm_inv) >= 1e-14) {
        return Err(RiccatiError::InvalidArgument { what: "R is singular to working precision" });
    }
    let mut low = [[0.0f64; CAP]; CAP];
    newton::inverse_to_double_double(m, r, &mut x, &mut low);
    // Each entry converged on its own; R⁻¹ is symmetric: the lower triangle, mirrored.
    for j in 0..m {
        for i in 0..m {
            let (row, col) = if i >= j { (i, j) } else { (j, i) };
            r_inverse[i + j * m] = x[col][row];
            r_inverse_low[i + j * m] = low[col][row];
        }
    }
    // S = B (R⁻¹ Bᵀ), symmetrized, with a bound of what products below the normal range lost
    // (`lost_*`, see `UNDERFLOW_ERROR`) and the magnitude |B||R⁻¹||B|ᵀ of S's own rounding.
    let mut y = [[0.0f64; CAP]; MAX_DYN_ORDER];
    let mut y_abs = [[0.0f64; CAP]; MAX_DYN_ORDER];
    let mut y_lost = [[0.0f64; CAP]; MAX_DYN_ORDER];
    for j in 0..n {
        for c in 0..m {
            for d in 0..m {
                let (w, bj) = (r_inverse[c + d * m], b[j + d * n]);
                y[j][c] += w * bj;
                y_abs[j][c] += (w * bj).abs();
                // A subnormal entry of R⁻¹ is itself up to 2⁻¹⁰⁷⁴ off.
                let w_lost = if w != 0.0 && w.abs() < f64::MIN_POSITIVE { bj.abs() * UNDERFLOW_ERROR } else { 0.0 };
                y_lost[j][c] += lost_in_product(w, bj) + w_lost;
            }
        }
    }
    for j in 0..n {
        for i in 0..n {
            // Only losses that a factor of B then multiplies count: a product of this last
            // level that underflows is S's own entry below the double range, rounded as any
            // result is.
            let (mut v, mut magnitude, mut lost) = (0.0, 0.0, 0.0);
            for c in 0..m {
                let bi = b[i + c * n];
                v += bi * y[j][c];
                magnitude += bi.abs() * y_abs[j][c];
                lost += bi.abs() * y_lost[j][c];
            }
            if !v.is_finite() {
                return Err(RiccatiError::InvalidArgument { what: "S = B R⁻¹ Bᵀ overflows" });
            }
            if lost > f64::EPSILON * magnitude + UNDERFLOW_ERROR {
                return Err(RiccatiError::InvalidArgument {
                    what: "S = B R⁻¹ Bᵀ underflows in double precision (B or R too badly scaled)",
                });
            }
            s[i + j * n] = v;
        }
    }
    for j in 0..n {
        for i in j + 1..n {
            let v = 0.5 * (s[i + j * n] + s[j + i * n]);
            s[i + j * n] = v;
            s[j + i * n] = v;
        }
    }
    Ok(())
}

/// ρ_min for column-major data of dynamic order (n ≤ [`MAX_DYN_ORDER`], B n×m, L as in
/// [`hinf_weight_dyn`]).
#[allow(clippy::too_many_arguments)]
pub fn rho_min_dyn(
    n: usize,
    m: usize,
    a: &[f64],
    b: &[f64],
    q: &[f64],
    r: f64,
    l: Option<(usize, &[f64])>,
    settings: &RiccatiSettings,
    search: &RhoSearch,
) -> Result<RhoMin, RiccatiError> {
    weight_scalars(r, 1.0)?;
    let settings = RiccatiSettings { ordering: SchurOrdering::Swaps, ..*settings };
    let mut s = [0.0f64; MAX_DYN_ORDER * MAX_DYN_ORDER];
    let mut p = [0.0f64; MAX_DYN_ORDER * MAX_DYN_ORDER];
    rho_min_by(
        |rho| {
            hinf_weight_dyn(n, m, b, r, rho, l, &mut s)?;
            solve_dyn(n, a, &s, q, None, &mut p, &settings).map(|_| ())
        },
        search,
    )
}

#[cfg(test)]
mod tests;
