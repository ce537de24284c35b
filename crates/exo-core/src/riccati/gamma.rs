//! ρ_min: the smallest attenuation level with a valid H∞ solution, by bisection (γ-iteration).
//!
//! **Assumption: feasibility is monotone in ρ** — if the H∞ equation has a stabilizing,
//! positive definite solution at ρ, it has one at every ρ' > ρ. This holds for the full-
//! information state-feedback problem (the standard H∞ theory: the set of achievable γ is an
//! interval [γ*, ∞)), and the search relies on it: it brackets the boundary by doubling and
//! halving, then bisects. Were feasibility not monotone, the result would be *a* boundary point,
//! with the bracket still valid in the sense "lower fails, upper succeeds".

use super::RiccatiError;

/// Settings of the ρ_min search; every field has a default.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RhoSearch {
    /// First ρ tried. Default 1.0. Must be finite and > 0.
    pub initial: f64,
    /// Stop when upper − lower ≤ `rtol`·upper. Default 1e-6. Range (0, 1).
    pub rtol: f64,
    /// Cap on the doublings (to find a feasible upper end) and on the halvings (to find an
    /// infeasible lower end), each. Default 64.
    pub max_expansions: u32,
    /// Cap on the bisection steps. Default 200 (1e-6 needs about 20).
    pub max_bisections: u32,
}

impl Default for RhoSearch {
    fn default() -> Self {
        Self { initial: 1.0, rtol: 1e-6, max_expansions: 64, max_bisections: 200 }
    }
}

impl RhoSearch {
    pub fn validate(&self) -> Result<(), RiccatiError> {
        if !(self.initial.is_finite() && self.initial > 0.0) {
            return Err(RiccatiError::InvalidArgument { what: "the initial rho must be finite and > 0" });
        }
        if !(self.rtol > 0.0 && self.rtol < 1.0) {
            return Err(RiccatiError::InvalidArgument { what: "rtol must be in (0, 1)" });
        }
        Ok(())
    }
}

/// The result of the search: the smallest feasible ρ found (`rho` = `upper`) and the final
/// bracket — `lower` infeasible (0 when every ρ tried down to initial·2⁻ᵐᵃˣ was feasible),
/// `upper` feasible.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RhoMin {
    pub rho: f64,
    pub lower: f64,
    pub upper: f64,
    /// Bisection steps taken.
    pub iterations: u32,
    /// Riccati solves spent in all (expansions and bisections).
    pub solves: u32,
}

/// Is the error a statement about the data (ρ infeasible), or about the arguments?
fn infeasible(e: &RiccatiError) -> bool {
    !matches!(e, RiccatiError::NonFiniteInput | RiccatiError::InvalidArgument { .. })
}

/// ρ_min for any feasibility test: `solve(ρ)` returns `Ok(())` when ρ is feasible, a Riccati
/// error otherwise (`NonFiniteInput` and `InvalidArgument` abort the search and are returned).
/// When no ρ up to initial·2^max_expansions is feasible, the error of the largest ρ tried is
/// returned.
pub fn rho_min_by<F>(mut solve: F, search: &RhoSearch) -> Result<RhoMin, RiccatiError>
where
    F: FnMut(f64) -> Result<(), RiccatiError>,
{
    search.validate()?;
    let mut solves = 0u32;
    // Outer Err: an argument error (abort); inner: feasible or the infeasibility found.
    let mut test = |rho: f64| -> Result<Result<(), RiccatiError>, RiccatiError> {
        solves += 1;
        match solve(rho) {
            Ok(()) => Ok(Ok(())),
            Err(e) if infeasible(&e) => Ok(Err(e)),
            Err(e) => Err(e),
        }
    };
    let (mut lower, mut upper);
    match test(search.initial)? {
        Ok(()) => {
            upper = search.initial;
            lower = 0.0;
            let mut rho = search.initial;
            for _ in 0..search.max_expansions {
                rho *= 0.5;
                if test(rho)?.is_ok() {
                    upper = rho;
                } else {
                    lower = rho;
                    break;
                }
            }
        }
        Err(first) => {
            lower = search.initial;
            let mut last = first;
            let mut rho = search.initial;
            let mut found = None;
            for _ in 0..search.max_expansions {
                rho *= 2.0;
                match test(rho)? {
                    Ok(()) => {
                        found = Some(rho);
                        break;
                    }
                    Err(e) => {
                        lower = rho;
                        last = e;
                    }
                }
            }
            match found {
                Some(u) => upper = u,
                None => return Err(last),
            }
        }
    }
    let mut iterations = 0;
    if lower > 0.0 {
        while upper - lower > search.rtol * upper && iterations < search.max_bisections {
            let mid = 0.5 * (lower + upper);
            iterations += 1;
            if test(mid)?.is_ok() {
                upper = mid;
            } else {
                lower = mid;
            }
        }
    }
    Ok(RhoMin { rho: upper, lower, upper, iterations, solves })
}
