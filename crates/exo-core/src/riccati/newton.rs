//! The Riccati residual and Newton's method on it.
//!
//! Newton's method for R(P) = AᵀP + PA + Q − PSP = 0 is the Newton–Kleinman iteration
//! (A − SP_k)ᵀ P_{k+1} + P_{k+1} (A − SP_k) = −Q − P_k S P_k; it is run here in the equivalent
//! correction form (A − SP_k)ᵀ Δ + Δ (A − SP_k) = −R(P_k), P_{k+1} = P_k + Δ, whose right-hand
//! side is the (small) residual itself, so the update loses less to cancellation. For indefinite
//! S the iteration is not monotone and need not converge from an arbitrary start; callers cap it
//! and check the result (see the solver).

use super::dense::{self, MatMut, MatRef};
use super::lyapunov::{self, LyapunovWork};

/// The data of one Riccati equation AᵀP + PA + Q − PSP = 0, with ‖Q‖_F.
#[derive(Clone, Copy)]
pub(crate) struct Equation<'a, const LD: usize> {
    pub a: MatRef<'a, LD>,
    pub s: MatRef<'a, LD>,
    pub q: MatRef<'a, LD>,
    pub norm_q: f64,
}

impl<'a, const LD: usize> Equation<'a, LD> {
    pub(crate) fn new(a: MatRef<'a, LD>, s: MatRef<'a, LD>, q: MatRef<'a, LD>) -> Self {
        Self { a, s, q, norm_q: dense::frobenius(LD, LD, q) }
    }
}

/// The scale of the relative residual, ‖ |Q| + |Aᵀ||P| + |P||A| + |P||S||P| ‖_F: the
/// componentwise magnitude of the terms of the equation, so that the rounding level of
/// evaluating R is a small multiple of ε whatever the structure of A, S and Q.
/// `x` and `y` are n×n scratch.
pub(crate) fn scale<const LD: usize>(
    eq: &Equation<'_, LD>,
    p: MatRef<'_, LD>,
    x: &mut MatMut<'_, LD>,
    y: &mut MatMut<'_, LD>,
) -> f64 {
    let n = LD;
    let abs =
        |m: MatRef<'_, LD>| -> [[f64; LD]; LD] { core::array::from_fn(|j| core::array::from_fn(|i| m[(i, j)].abs())) };
    let (abs_a_t, abs_s, abs_p) = (abs(eq.a), abs(eq.s), abs(p));
    let abs_a_t: [[f64; LD]; LD] = core::array::from_fn(|j| core::array::from_fn(|i| abs_a_t[i][j]));
    let (abs_a_t, abs_s, abs_p) = (MatRef::new(&abs_a_t), MatRef::new(&abs_s), MatRef::new(&abs_p));
    // y = |S||P|, then x = |P| y = |P||S||P|.
    dense::matmul(n, n, n, abs_s, abs_p, y);
    dense::matmul(n, n, n, abs_p, y.rb(), x);
    // y = |A|ᵀ|P| (|Aᵀ||P| + |P||A| = y + yᵀ).
    dense::matmul(n, n, n, abs_a_t, abs_p, y);
    dense::norm_of::<LD>(n, n, |i, j| eq.q[(i, j)].abs() + y[(i, j)] + y[(j, i)] + x[(i, j)])
}

/// Scratch of [`residual`]: S P and the closed loop.
pub(crate) struct ResidualWork<'a, const LD: usize> {
    pub sp: MatMut<'a, LD>,
    /// On return: the closed loop A − S P.
    pub ac: MatMut<'a, LD>,
    /// On return: R(P).
    pub r: MatMut<'a, LD>,
}

/// R(P) into `w.r`, A − SP into `w.ac`; returns ‖R‖_F.
///
/// Uses R = Mᵀ P + P M + Q with M = A − ½ S P (as AᵀP + PA − PSP = (A − ½SP)ᵀP + P(A − ½SP) for
/// symmetric S and P): two n×n products.
pub(crate) fn residual_norm<const LD: usize>(
    eq: &Equation<'_, LD>,
    p: MatRef<'_, LD>,
    w: &mut ResidualWork<'_, LD>,
) -> f64 {
    let n = LD;
    dense::matmul(n, n, n, eq.s, p, &mut w.sp);
    for j in 0..n {
        for i in 0..n {
            w.ac[(i, j)] = eq.a[(i, j)] - 0.5 * w.sp[(i, j)];
        }
    }
    dense::matmul(n, n, n, p, w.ac.rb(), &mut w.r);
    for j in 0..n {
        for i in j..n {
            let v = w.r[(i, j)] + w.r[(j, i)] + eq.q[(i, j)];
            w.r[(i, j)] = v;
            w.r[(j, i)] = v;
        }
    }
    for j in 0..n {
        for i in 0..n {
            w.ac[(i, j)] = eq.a[(i, j)] - w.sp[(i, j)];
        }
    }
    dense::frobenius(n, n, w.r.rb())
}

/// The relative residual ‖R(P)‖_F / max([`scale`], MIN_POSITIVE), with R and A − SP left in
/// `w.res`; `x`, `y` are scratch.
pub(crate) fn residual<const LD: usize>(
    eq: &Equation<'_, LD>,
    p: MatRef<'_, LD>,
    w: &mut ResidualWork<'_, LD>,
    x: &mut MatMut<'_, LD>,
    y: &mut MatMut<'_, LD>,
) -> f64 {
    let r = residual_norm(eq, p, w);
    r / scale(eq, p, x, y).max(f64::MIN_POSITIVE)
}

/// Scratch of a Newton step: the residual's, the correction and the Lyapunov solver's.
pub(crate) struct NewtonWork<'a, const LD: usize> {
    pub res: ResidualWork<'a, LD>,
    pub delta: MatMut<'a, LD>,
    pub lyap: LyapunovWork<'a, LD>,
}

/// Counters shared by the solver's stages.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Counters {
    pub sweeps: u32,
    /// Steps taken, chord steps included.
    pub newton_steps: u32,
    /// Of those, the chord steps.
    pub chord_steps: u32,
}

/// One Newton step from P, given `w.res` filled by [`residual`] at P: P ← P + Δ with
/// (A − SP)ᵀΔ + Δ(A − SP) = −R(P). With `chord`, the Lyapunov operator of the previous step's
/// P is used instead when its factorization is at hand (a chord step: the same fixed point,
/// linear instead of quadratic convergence, a fraction of the cost). Returns whether the step
/// was a chord step; `Err(())` when the Lyapunov solve fails.
pub(crate) fn step<const LD: usize>(
    p: &mut MatMut<'_, LD>,
    w: &mut NewtonWork<'_, LD>,
    chord: bool,
    counters: &mut Counters,
) -> Result<bool, ()> {
    let n = LD;
    for j in 0..n {
        for i in 0..n {
            w.res.r[(i, j)] = -w.res.r[(i, j)];
        }
    }
    let chord = chord && lyapunov::resolve(w.res.r.rb(), &mut w.delta, &mut w.lyap);
    if !chord {
        let info = lyapunov::solve(n, w.res.ac.rb(), w.res.r.rb(), &mut w.delta, &mut w.lyap).map_err(|_| ())?;
        counters.sweeps += info.sweeps;
    }
    counters.newton_steps += 1;
    counters.chord_steps += u32::from(chord);
    for j in 0..n {
        for i in 0..n {
            p[(i, j)] += w.delta[(i, j)];
        }
    }
    dense::symmetrize(n, p);
    Ok(chord)
}

/// A chord step is taken after a step of relative size at most this (its contraction factor is
/// ≈ 2‖L⁻¹‖‖S‖‖Δ‖, L the Lyapunov operator: small for a small last step unless L is nearly
/// singular, which the convergence test then shows) ...
const CHORD_AFTER_STEP: f64 = 1e-4;
/// ... and only while the chord steps contract at least this much per step; otherwise the next
/// step refactors (a Newton step).
const CHORD_MIN_CONTRACTION: f64 = 1e-2;

/// Newton's method from the P in `p` until converged, at most `max_steps` steps. Converged
/// means: the relative residual is ≤ `tol`, ‖R‖_F ≤ [`TERM_TOL`]·[`term_scale`], and the step
/// sizes d_k = ‖Δ_k‖_F/‖P‖_F show convergence — after a Newton step either d_k ≤ 1e-14, or (k ≥ 2) d_k < d_{k−1} with the
/// predicted next correction of quadratic convergence d_k³/d_{k−1}² ≤ `step_tol`; after a chord
/// step (k ≥ 2) d_k < d_{k−1} with the prediction of linear convergence at the observed rate,
/// d_k²/d_{k−1} ≤ `step_tol`. A step is a chord step (the last factorized Lyapunov operator
/// reused, see [`step`]) when the previous one was at most [`CHORD_AFTER_STEP`] and, if itself a
/// chord step, contracted by [`CHORD_MIN_CONTRACTION`]: from the controller's extrapolated start
/// the second step is a chord step that lands at the rounding level like a Newton step would.
/// The residual is evaluated once per iterate: in double, or — from the first iterate whose
/// step sizes pass and whose plain residual could not decide the `TERM_TOL` test — in
/// double-double ([`residual_accurate`]), for the rest of the iteration.
///
/// Both tests are needed: on an ill-conditioned equation (‖P‖ ≈ 2.6e6, S indefinite) the
/// iterates crept towards the solution with steps of ~1e-6 and were still 3e-6 away when their
/// residual — even evaluated exactly — was 1e-17 (tests/properties.rs found the case); only the
/// convergence rate gives that away. On `Ok(residual)`, `w.res` holds R and A − SP at the
/// returned P. `Err(())` when the cap is hit, a Lyapunov solve fails, or the residual is not
/// finite.
pub(crate) fn iterate<const LD: usize>(
    eq: &Equation<'_, LD>,
    p: &mut MatMut<'_, LD>,
    max_steps: u32,
    tol: f64,
    step_tol: f64,
    w: &mut NewtonWork<'_, LD>,
    counters: &mut Counters,
) -> Result<f64, ()> {
    let n = LD;
    let mut steps = 0;
    let (mut prev_step, mut last_step) = (f64::INFINITY, f64::INFINITY);
    let mut last_was_chord = false;
    let mut accurate = false;
    loop {
        // The step sizes alone decide whether P may have converged; only then are the scales
        // (functions of P alone) worth computing, and they tell which precision the residual
        // needs before it is evaluated — once per iterate.
        let converged = if last_was_chord {
            steps >= 2 && last_step < prev_step && last_step * last_step <= step_tol * prev_step
        } else {
            last_step <= 1e-14
                || (steps >= 2
                    && last_step < prev_step
                    && last_step * last_step * last_step <= step_tol * prev_step * prev_step)
        };
        let scales = converged.then(|| {
            let componentwise = scale(eq, p.rb(), &mut w.delta, &mut w.lyap.t).max(f64::MIN_POSITIVE);
            (componentwise, term_scale(eq, p.rb(), &mut w.delta, &mut w.lyap.t))
        });
        // The componentwise scale can exceed the terms that actually cancel by many orders
        // (|P||S||P| ≫ |PSP| for a large P and an indefinite S): the residual must also be
        // small against those terms. The plain residual can tell only if its rounding level
        // (ε × the componentwise scale) is well below them; otherwise, from here on, the
        // residual is evaluated in double-double.
        if let Some((componentwise, terms)) = scales {
            accurate |= componentwise > PLAIN_RATIO * terms;
        }
        let r = if accurate {
            residual_accurate(eq, p.rb(), &mut w.res, &mut w.delta)
        } else {
            residual_norm(eq, p.rb(), &mut w.res)
        };
        if !r.is_finite() {
            return Err(());
        }
        if let Some((componentwise, terms)) = scales {
            let rel = r / componentwise;
            if rel <= tol && r <= TERM_TOL * terms {
                return Ok(rel);
            }
        }
        if steps >= max_steps {
            return Err(());
        }
        let chord =
            last_step <= CHORD_AFTER_STEP && (!last_was_chord || last_step <= CHORD_MIN_CONTRACTION * prev_step);
        last_was_chord = step(p, w, chord, counters)?;
        prev_step = last_step;
        last_step = dense::frobenius(n, n, w.delta.rb()) / dense::frobenius(n, n, p.rb()).max(f64::MIN_POSITIVE);
        steps += 1;
    }
}

/// The warm path's second residual test: ‖R‖_F ≤ `TERM_TOL`·[`term_scale`] (R accurate).
const TERM_TOL: f64 = 1e-13;
/// The plain residual decides alone when the componentwise scale is at most this many times
/// the term scale (its rounding level is then ≤ 100 ε × the terms, well below `TERM_TOL`).
const PLAIN_RATIO: f64 = 100.0;

/// ‖Q‖_F + ‖AᵀP + PA‖_F + ‖PSP‖_F: the size of the terms that cancel in R. `x`, `y` scratch.
fn term_scale<const LD: usize>(
    eq: &Equation<'_, LD>,
    p: MatRef<'_, LD>,
    x: &mut MatMut<'_, LD>,
    y: &mut MatMut<'_, LD>,
) -> f64 {
    let n = LD;
    // x = S P, y = P x (PSP).
    dense::matmul(n, n, n, eq.s, p, x);
    dense::matmul(n, n, n, p, x.rb(), y);
    let psp = dense::frobenius(n, n, y.rb());
    // x = P A; AᵀP + PA = x + xᵀ.
    dense::matmul(n, n, n, p, eq.a, x);
    eq.norm_q + dense::norm_of::<LD>(n, n, |i, j| x[(i, j)] + x[(j, i)]) + psp
}

/// As [`residual_norm`] (R into `w.r`, A − SP into `w.ac`, returns ‖R‖_F) with R evaluated in
/// double-double ([`residual_norm_accurate`]); `w_lo` is scratch.
pub(crate) fn residual_accurate<const LD: usize>(
    eq: &Equation<'_, LD>,
    p: MatRef<'_, LD>,
    w: &mut ResidualWork<'_, LD>,
    w_lo: &mut MatMut<'_, LD>,
) -> f64 {
    let norm = residual_norm_accurate(eq, p, &mut w.r, &mut w.sp, w_lo);
    for j in 0..LD {
        for i in 0..LD {
            w.ac[(i, j)] = eq.a[(i, j)] - (w.sp[(i, j)] + w_lo[(i, j)]);
        }
    }
    norm
}

/// Error-free transformations for the double-double residual (no FMA on the baseline target:
/// Dekker's splitting).
mod dd {
    /// a + b = s + e exactly (Knuth's TwoSum).
    #[inline(always)]
    pub(super) fn two_sum(a: f64, b: f64) -> (f64, f64) {
        let s = a + b;
        let bb = s - a;
        (s, (a - (s - bb)) + (b - bb))
    }

    /// Dekker's split a = hi + lo with 26-bit halves.
    #[inline(always)]
    pub(super) fn split(a: f64) -> (f64, f64) {
        let c = 134_217_729.0 * a;
        let hi = c - (c - a);
        (hi, a - hi)
    }

    /// a·b = p + e exactly, the factors given pre-split.
    #[inline(always)]
    pub(super) fn two_prod(a: f64, (ah, al): (f64, f64), b: f64, (bh, bl): (f64, f64)) -> (f64, f64) {
        let p = a * b;
        (p, ((ah * bh - p) + ah * bl + al * bh) + al * bl)
    }
}

/// Dekker's splits of an LD×LD matrix, stored by columns like the views (`hi[j][i]`).
struct Split<const LD: usize> {
    hi: [[f64; LD]; LD],
    lo: [[f64; LD]; LD],
}

impl<const LD: usize> Split<LD> {
    /// The splits of the matrix with entries `m(i, j)`.
    #[inline(always)]
    fn of(m: impl Fn(usize, usize) -> f64) -> Self {
        let mut out = Self { hi: [[0.0; LD]; LD], lo: [[0.0; LD]; LD] };
        for j in 0..LD {
            for i in 0..LD {
                (out.hi[j][i], out.lo[j][i]) = dd::split(m(i, j));
            }
        }
        out
    }
}

/// Double-double accumulators of one column, updated lane by lane (the lanes are independent,
/// so the loops vectorize).
struct Column<const LD: usize> {
    hi: [f64; LD],
    lo: [f64; LD],
}

impl<const LD: usize> Column<LD> {
    /// acc_i += x_i·b for the column x (values and splits) and the scalar b (value and split).
    #[inline(always)]
    fn add_scaled(&mut self, x: &[f64; LD], xh: &[f64; LD], xl: &[f64; LD], b: f64, (bh, bl): (f64, f64)) {
        for i in 0..LD {
            let (p, e) = dd::two_prod(x[i], (xh[i], xl[i]), b, (bh, bl));
            let (s, f) = dd::two_sum(self.hi[i], p);
            self.hi[i] = s;
            self.lo[i] += f + e;
        }
    }
}

/// R(P) = AᵀP + PA + Q − PSP evaluated in double-double arithmetic and rounded to double,
/// into `r`; returns ‖R‖_F. The residual of a solution at the rounding level of the plain
/// evaluation is mostly rounding noise (ε·|P||S||P| can dwarf the true residual); Newton's
/// refinement step needs the true one. `w_hi`, `w_lo` are scratch (on return the
/// double-double S P). As [`residual_norm`], in the form R = MᵀP + PM + Q with
/// M = A − ½SP (exact for symmetric S, P): two double-double products, W = SP and X = PM.
/// Each factor is split once (Dekker), not once per product; every product is a column
/// times a scalar, column by column, so that the lanes are independent.
pub(crate) fn residual_norm_accurate<const LD: usize>(
    eq: &Equation<'_, LD>,
    p: MatRef<'_, LD>,
    r: &mut MatMut<'_, LD>,
    w_hi: &mut MatMut<'_, LD>,
    w_lo: &mut MatMut<'_, LD>,
) -> f64 {
    let n = LD;
    let columns =
        |m: MatRef<'_, LD>| -> [[f64; LD]; LD] { core::array::from_fn(|j| core::array::from_fn(|i| m[(i, j)])) };
    let (pc, sc) = (columns(p), columns(eq.s));
    let (sp, ss_) = (Split::<LD>::of(|i, j| pc[j][i]), Split::<LD>::of(|i, j| sc[j][i]));
    // W = S P in double-double: W[:, j] = Σ_k S[:, k] P_kj.
    for j in 0..n {
        let mut acc = Column::<LD> { hi: [0.0; LD], lo: [0.0; LD] };
        for k in 0..n {
            acc.add_scaled(&sc[k], &ss_.hi[k], &ss_.lo[k], pc[j][k], (sp.hi[j][k], sp.lo[j][k]));
        }
        for i in 0..n {
            let (hi, lo) = dd::two_sum(acc.hi[i], acc.lo[i]);
            w_hi[(i, j)] = hi;
            w_lo[(i, j)] = lo;
        }
    }
    // M = A − ½W in double-double (halving is exact).
    let mut m_hi = [[0.0f64; LD]; LD];
    let mut m_lo = [[0.0f64; LD]; LD];
    for j in 0..n {
        for i in 0..n {
            let (hi, lo) = dd::two_sum(eq.a[(i, j)], -0.5 * w_hi[(i, j)]);
            m_hi[j][i] = hi;
            m_lo[j][i] = lo - 0.5 * w_lo[(i, j)];
        }
    }
    let sm = Split::<LD>::of(|i, j| m_hi[j][i]);
    // X = P M: X[:, j] = Σ_k P[:, k] M_kj, M = M_hi + M_lo.
    let mut x_hi = [[0.0f64; LD]; LD];
    let mut x_lo = [[0.0f64; LD]; LD];
    for j in 0..n {
        let mut acc = Column::<LD> { hi: [0.0; LD], lo: [0.0; LD] };
        for k in 0..n {
            acc.add_scaled(&pc[k], &sp.hi[k], &sp.lo[k], m_hi[j][k], (sm.hi[j][k], sm.lo[j][k]));
            let w = m_lo[j][k];
            for (lo, x) in acc.lo.iter_mut().zip(&pc[k]) {
                *lo += x * w;
            }
        }
        (x_hi[j], x_lo[j]) = (acc.hi, acc.lo);
    }
    // R = X + Xᵀ + Q, the upper triangle mirrored.
    for j in 0..n {
        for i in 0..=j {
            let (s1, e1) = dd::two_sum(x_hi[j][i], x_hi[i][j]);
            let (s2, e2) = dd::two_sum(s1, eq.q[(i, j)]);
            let (v, _) = dd::two_sum(s2, e1 + e2 + x_lo[j][i] + x_lo[i][j]);
            r[(i, j)] = v;
            r[(j, i)] = v;
        }
    }
    dense::frobenius(n, n, r.rb())
}
