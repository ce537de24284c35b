//! The Riccati residual and Newton's method on it.
//!
//! Newton's method for R(P) = AᵀP + PA + Q − PSP = 0 is the Newton–Kleinman iteration
//! (A − SP_k)ᵀ P_{k+1} + P_{k+1} (A − SP_k) = −Q − P_k S P_k; it is run here in the equivalent
//! correction form (A − SP_k)ᵀ Δ + Δ (A − SP_k) = −R(P_k), P_{k+1} = P_k + Δ, whose right-hand
//! side is the (small) residual itself, so the update loses less to cancellation. For indefinite
//! S the iteration is not monotone and need not converge from an arbitrary start; callers cap it
//! and check the result (see the solver).

use super::dense::{self, times_pow2, MatMut, MatRef};
use super::lyapunov::{self, LyapunovWork};
use super::{FactorWeights, MAX_DYN_INPUTS};

/// The data of one Riccati equation AᵀP + PA + Q − PSP = 0, with ‖Q‖_F, and optionally the
/// exact factored form of S that the double-double residual then uses instead of S.
#[derive(Clone, Copy)]
pub(crate) struct Equation<'a, const LD: usize> {
    pub a: MatRef<'a, LD>,
    pub s: MatRef<'a, LD>,
    pub q: MatRef<'a, LD>,
    pub norm_q: f64,
    pub factor: Option<Factor<'a, LD>>,
}

impl<'a, const LD: usize> Equation<'a, LD> {
    pub(crate) fn new(a: MatRef<'a, LD>, s: MatRef<'a, LD>, q: MatRef<'a, LD>) -> Self {
        Self { a, s, q, norm_q: dense::frobenius(LD, LD, q), factor: None }
    }

    pub(crate) fn with_factor(self, factor: Option<Factor<'a, LD>>) -> Self {
        Self { factor, ..self }
    }
}

/// S = 2^exp (G W Gᵀ + shift·I) with G's columns `g` (k of them, as W's order; `exp` the
/// solver's exact scaling of out-of-range data, 0 otherwise): the form S is made in —
/// (2/r)BBᵀ − ρ⁻²LLᵀ, or BR⁻¹Bᵀ — of which the S in [`Equation::s`] is the rounding to double.
/// On ill-conditioned equations that rounding alone moves P by up to 5e-7 relative (badly
/// scaled validation problems) where the products of the factors, exact in double-double,
/// keep the data's own solution.
#[derive(Clone, Copy)]
pub(crate) struct Factor<'a, const LD: usize> {
    pub g: &'a [[f64; LD]],
    pub w: FactorWeights<'a>,
    pub shift: f64,
    pub exp: i32,
}

impl<const LD: usize> Factor<'_, LD> {
    /// The factor of 2^k S (the solver's scaling), or `None` where a nonzero weight (of W's
    /// values) or the shift would fall below the normal range: the factor is then unusable,
    /// and the refinement works on the rounded S. Fuzzing: B = [1e300, 1e-6, …] with
    /// 2/r = 2e-300 gives S up to 2e300, whose scaling by 2^−996 took the weights to 0, and the
    /// refinement solved the equation with S = 0 (reporting a residual of 5e-17).
    pub(crate) fn rescaled(self, k: i32) -> Option<Self> {
        let exp = self.exp.checked_add(k)?;
        let values = match self.w {
            FactorWeights::Diagonal(w) => w,
            FactorWeights::Symmetric { k, values, .. } => values.get(..k * k).unwrap_or(values),
        };
        let normal = |v: f64| v == 0.0 || times_pow2(v, exp).abs() >= f64::MIN_POSITIVE;
        (values.iter().all(|&v| normal(v)) && normal(self.shift)).then_some(Self { exp, ..self })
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
    minus_sp(eq, w.sp.rb(), &mut w.ac);
    dense::frobenius(n, n, w.r.rb())
}

/// The closed loop A − SP into `ac`, evaluated in double (S P into `sp`): the matrix the
/// certificates judge, as a caller computing in double would. Its double-double evaluation
/// once accepted a solution (‖P‖ = 1e12, S·P cancelling to 1e3) whose closed loop in double
/// had an eigenvalue at +3e-3 (fuzzing: regressions/riccati-refined-closed-loop-in-double).
pub(crate) fn closed_loop<const LD: usize>(
    eq: &Equation<'_, LD>,
    p: MatRef<'_, LD>,
    sp: &mut MatMut<'_, LD>,
    ac: &mut MatMut<'_, LD>,
) {
    dense::matmul(LD, LD, LD, eq.s, p, sp);
    minus_sp(eq, sp.rb(), ac);
}

/// A − SP into `ac`, from the S P in `sp`.
fn minus_sp<const LD: usize>(eq: &Equation<'_, LD>, sp: MatRef<'_, LD>, ac: &mut MatMut<'_, LD>) {
    for j in 0..LD {
        for i in 0..LD {
            ac[(i, j)] = eq.a[(i, j)] - sp[(i, j)];
        }
    }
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
/// means: the relative residual is ≤ `tol`, ‖R‖_F ≤ [`TERM_TOL`] × the size of its terms
/// ([`term_scale`]), and the step sizes d_k = ‖Δ_k‖_F/‖P‖_F show convergence — after a Newton
/// step either d_k ≤ 1e-14, or (k ≥ 2) d_k < d_{k−1} with the predicted next correction of
/// quadratic convergence d_k³/d_{k−1}² ≤ `step_tol`; after a chord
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
        // The componentwise scale can exceed the terms that actually cancel by many orders
        // (|P||S||P| ≫ |PSP| for a large P and an indefinite S): the residual must also be
        // small against those terms. The plain residual can tell only if its rounding level
        // (ε × the componentwise scale) is well below them; otherwise, from here on, the
        // residual is evaluated in double-double. The terms' products give the plain residual
        // too ([`residual_from_terms`]).
        let (r, scales) = if converged {
            let componentwise = scale(eq, p.rb(), &mut w.delta, &mut w.lyap.t).max(f64::MIN_POSITIVE);
            let terms = term_scale(eq, p.rb(), &mut w.res, &mut w.delta, &mut w.lyap.t);
            accurate |= componentwise > PLAIN_RATIO * terms;
            let r = if accurate {
                residual_accurate(eq, p.rb(), &mut w.res, &mut w.delta)
            } else {
                residual_from_terms(eq, &mut w.res, w.delta.rb(), w.lyap.t.rb())
            };
            (r, Some((componentwise, terms)))
        } else if accurate {
            (residual_accurate(eq, p.rb(), &mut w.res, &mut w.delta), None)
        } else {
            (residual_norm(eq, p.rb(), &mut w.res), None)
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

/// The warm path's second residual test: ‖R‖_F ≤ `TERM_TOL` × the size of its terms (R accurate).
const TERM_TOL: f64 = 1e-13;
/// The plain residual decides alone when the componentwise scale is at most this many times
/// the term scale (its rounding level is then ≤ 100 ε × the terms, well below `TERM_TOL`).
const PLAIN_RATIO: f64 = 100.0;

/// The size of the terms that cancel in R, ‖Q‖_F + ‖AᵀP + PA‖_F + ‖PSP‖_F, from three products
/// left for [`residual_from_terms`]: S P in `w.sp`, P·SP in `x`, P A in `y`.
fn term_scale<const LD: usize>(
    eq: &Equation<'_, LD>,
    p: MatRef<'_, LD>,
    w: &mut ResidualWork<'_, LD>,
    x: &mut MatMut<'_, LD>,
    y: &mut MatMut<'_, LD>,
) -> f64 {
    let n = LD;
    dense::matmul(n, n, n, eq.s, p, &mut w.sp);
    dense::matmul(n, n, n, p, w.sp.rb(), x);
    dense::matmul(n, n, n, p, eq.a, y);
    eq.norm_q + dense::norm_of::<LD>(n, n, |i, j| y[(i, j)] + y[(j, i)]) + dense::frobenius(n, n, x.rb())
}

/// R(P) = (PA)ᵀ + PA + Q − PSP into `w.r` and A − SP into `w.ac` from [`term_scale`]'s
/// products (no product more, where [`residual_norm`] takes two); returns ‖R‖_F.
fn residual_from_terms<const LD: usize>(
    eq: &Equation<'_, LD>,
    w: &mut ResidualWork<'_, LD>,
    psp: MatRef<'_, LD>,
    pa: MatRef<'_, LD>,
) -> f64 {
    let n = LD;
    for j in 0..n {
        for i in j..n {
            let v = pa[(i, j)] + pa[(j, i)] + eq.q[(i, j)] - 0.5 * (psp[(i, j)] + psp[(j, i)]);
            w.r[(i, j)] = v;
            w.r[(j, i)] = v;
        }
    }
    minus_sp(eq, w.sp.rb(), &mut w.ac);
    dense::frobenius(n, n, w.r.rb())
}

/// As [`residual_norm`] (R into `w.r`, A − SP into `w.ac`, returns ‖R‖_F) with R evaluated in
/// double-double ([`residual_norm_accurate`]); the closed loop stays the one evaluated in
/// double, which the certificates judge (see [`closed_loop`]). `w_lo` is scratch.
pub(crate) fn residual_accurate<const LD: usize>(
    eq: &Equation<'_, LD>,
    p: MatRef<'_, LD>,
    w: &mut ResidualWork<'_, LD>,
    w_lo: &mut MatMut<'_, LD>,
) -> f64 {
    let norm = residual_norm_accurate(eq, p, &mut w.r, &mut w.sp, w_lo);
    closed_loop(eq, p, &mut w.sp, &mut w.ac);
    norm
}

/// As [`residual_accurate`], but with the closed loop A − SP for Newton's next step: SP
/// rounded from its double-double value (of the factored S, when the equation has one) into
/// `w.sp`, not its evaluation in double. On badly conditioned data the two differ far more
/// than by rounding — with S = B R⁻¹ Bᵀ of κ(R) = 1e12, the rounded S is 2e-4 off in every
/// entry, and Newton's method on that operator crept towards P by a factor 0.03 per step
/// where this one converges quadratically.
pub(crate) fn residual_accurate_for_step<const LD: usize>(
    eq: &Equation<'_, LD>,
    p: MatRef<'_, LD>,
    w: &mut ResidualWork<'_, LD>,
    w_lo: &mut MatMut<'_, LD>,
) -> f64 {
    let norm = residual_norm_accurate(eq, p, &mut w.r, &mut w.sp, w_lo);
    minus_sp(eq, w.sp.rb(), &mut w.ac);
    norm
}

/// Error-free transformations for the double-double residual.
mod dd {
    /// a + b = s + e exactly (Knuth's TwoSum).
    #[inline(always)]
    pub(super) fn two_sum(a: f64, b: f64) -> (f64, f64) {
        let s = a + b;
        let bb = s - a;
        (s, (a - (s - bb)) + (b - bb))
    }

    /// An exact product a·b = p + e, its factors prepared once per factor (`Half`).
    pub(super) trait ExactProduct {
        type Half: Copy;
        const ZERO: Self::Half;
        fn prepare(a: f64) -> Self::Half;
        fn two_prod(a: f64, ha: Self::Half, b: f64, hb: Self::Half) -> (f64, f64);
    }

    /// Dekker's product: each factor split into 26-bit halves, four partial products (the
    /// baseline x86-64 target has no fused multiply-add).
    pub(super) struct Dekker;

    impl ExactProduct for Dekker {
        type Half = (f64, f64);
        const ZERO: (f64, f64) = (0.0, 0.0);

        #[inline(always)]
        fn prepare(a: f64) -> (f64, f64) {
            let c = 134_217_729.0 * a;
            let hi = c - (c - a);
            (hi, a - hi)
        }

        #[inline(always)]
        fn two_prod(a: f64, (ah, al): (f64, f64), b: f64, (bh, bl): (f64, f64)) -> (f64, f64) {
            let p = a * b;
            (p, ((ah * bh - p) + ah * bl + al * bh) + al * bl)
        }
    }

    /// The product's error as one fused multiply-add, fma(a, b, −p) = a·b − p exactly: the
    /// same (p, e) as Dekker's, bit for bit (both are exact while the products do not
    /// underflow), in two instructions instead of seventeen. Only inside functions compiled
    /// with the `fma` target feature (see `residual_norm_accurate`).
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    pub(super) struct Fused;

    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    impl ExactProduct for Fused {
        type Half = ();
        const ZERO: () = ();

        #[inline(always)]
        fn prepare(_: f64) {}

        #[inline(always)]
        fn two_prod(a: f64, (): (), b: f64, (): ()) -> (f64, f64) {
            let p = a * b;
            (p, a.mul_add(b, -p))
        }
    }
}

use dd::ExactProduct;

/// An LD×LD matrix stored by columns like the views (`value[j][i]`), with its factors
/// prepared for exact products.
struct Prepared<E: ExactProduct, const LD: usize> {
    value: [[f64; LD]; LD],
    half: [[E::Half; LD]; LD],
}

impl<E: ExactProduct, const LD: usize> Prepared<E, LD> {
    /// The matrix with entries `m(i, j)`.
    #[inline(always)]
    fn of(m: impl Fn(usize, usize) -> f64) -> Self {
        let mut out = Self { value: [[0.0; LD]; LD], half: [[E::ZERO; LD]; LD] };
        for j in 0..LD {
            for i in 0..LD {
                out.value[j][i] = m(i, j);
                out.half[j][i] = E::prepare(out.value[j][i]);
            }
        }
        out
    }
}

/// Double-double accumulators of one column, updated lane by lane (the lanes are independent,
/// so the loops vectorize).
#[derive(Clone, Copy)]
struct Column<const LD: usize> {
    hi: [f64; LD],
    lo: [f64; LD],
}

impl<const LD: usize> Column<LD> {
    const ZERO: Self = Self { hi: [0.0; LD], lo: [0.0; LD] };

    /// acc += x b, exactly up to the accumulation: x a column (with its prepared halves),
    /// b a scalar.
    #[inline(always)]
    fn add_times<E: ExactProduct>(&mut self, x: &[f64; LD], x_half: &[E::Half; LD], b: f64, b_half: E::Half) {
        for i in 0..LD {
            let (p, e) = E::two_prod(x[i], x_half[i], b, b_half);
            let (s, f) = dd::two_sum(self.hi[i], p);
            self.hi[i] = s;
            self.lo[i] += f + e;
        }
    }

    /// acc += x b for a double-double column x and a scalar b.
    #[inline(always)]
    fn add_dd_times<E: ExactProduct>(&mut self, x: &Self, b: f64) {
        let b_half = E::prepare(b);
        for i in 0..LD {
            let (p, e) = E::two_prod(x.hi[i], E::prepare(x.hi[i]), b, b_half);
            let (s, f) = dd::two_sum(self.hi[i], p);
            self.hi[i] = s;
            self.lo[i] += f + e + x.lo[i] * b;
        }
    }

    /// acc += column k of `x` times the scalar entry (k, j) of `b`.
    #[inline(always)]
    fn add_scaled<E: ExactProduct>(&mut self, x: &Prepared<E, LD>, k: usize, b: &Prepared<E, LD>, j: usize) {
        self.add_times::<E>(&x.value[k], &x.half[k], b.value[j][k], b.half[j][k]);
    }
}

/// The columns of W = S P in double-double from the factors S = G W Gᵀ + shift·I
/// ([`Factor`]), column-times-scalar products throughout (the lanes vectorize): the rows
/// z_c = g_cᵀP = Σ_i g_ci P[:, i] (P symmetric), y_c = Σ_d W_cd z_d, then W[:, j] += g_c y_cj;
/// finally W += shift · P. A diagonal W streams column by column; a symmetric one keeps the k
/// rows z.
#[inline(always)]
fn factored_product<E: ExactProduct, const LD: usize>(f: &Factor<'_, LD>, p: &Prepared<E, LD>) -> [Column<LD>; LD] {
    let mut w = [Column::<LD>::ZERO; LD];
    // Exact while normal (out of range, `residual_norm_accurate` falls back to S).
    let scaled = |v: f64| times_pow2(v, f.exp);
    match f.w {
        FactorWeights::Diagonal(weights) => {
            for (g, &weight) in f.g.iter().zip(weights) {
                let mut y = Column::<LD>::ZERO;
                y.add_dd_times::<E>(&row_times(g, p), scaled(weight));
                add_outer::<E, LD>(&mut w, g, &y);
            }
        }
        FactorWeights::Symmetric { k, values, low } => {
            // (k ≤ MAX_DYN_INPUTS, k² weights and no or k² tails: checked by
            // `solve_dyn_factored`.)
            let mut z = [Column::<LD>::ZERO; MAX_DYN_INPUTS];
            for (z, g) in z.iter_mut().zip(f.g.iter().take(k)) {
                *z = row_times(g, p);
            }
            for (c, g) in f.g.iter().take(k).enumerate() {
                let mut y = Column::<LD>::ZERO;
                for (d, z) in z.iter().take(k).enumerate() {
                    y.add_dd_times::<E>(z, scaled(values.get(c + d * k).copied().unwrap_or(f64::NAN)));
                    // The weight's tail (below the rounding of its value) needs no exact product.
                    let tail = scaled(low.get(c + d * k).copied().unwrap_or(0.0));
                    for (lo, &hi) in y.lo.iter_mut().zip(&z.hi) {
                        *lo += hi * tail;
                    }
                }
                add_outer::<E, LD>(&mut w, g, &y);
            }
        }
    }
    if f.shift != 0.0 {
        let shift = scaled(f.shift);
        let shift_half = E::prepare(shift);
        for (j, column) in w.iter_mut().enumerate() {
            column.add_times::<E>(&p.value[j], &p.half[j], shift, shift_half);
        }
    }
    w
}

/// The row gᵀP = Σ_i g_i P[:, i] in double-double (P symmetric; lanes over its columns).
#[inline(always)]
fn row_times<E: ExactProduct, const LD: usize>(g: &[f64; LD], p: &Prepared<E, LD>) -> Column<LD> {
    let mut z = Column::<LD>::ZERO;
    for (i, &gi) in g.iter().enumerate() {
        z.add_times::<E>(&p.value[i], &p.half[i], gi, E::prepare(gi));
    }
    z
}

/// W[:, j] += g y_j for every j (y a double-double row).
#[inline(always)]
fn add_outer<E: ExactProduct, const LD: usize>(w: &mut [Column<LD>; LD], g: &[f64; LD], y: &Column<LD>) {
    let g_half: [E::Half; LD] = core::array::from_fn(|i| E::prepare(g[i]));
    for (j, column) in w.iter_mut().enumerate() {
        let (y_hi, y_lo) = dd::two_sum(y.hi[j], y.lo[j]);
        column.add_times::<E>(g, &g_half, y_hi, E::prepare(y_hi));
        for (lo, &gi) in column.lo.iter_mut().zip(g) {
            *lo += gi * y_lo;
        }
    }
}

/// R(P) = AᵀP + PA + Q − PSP evaluated in double-double arithmetic and rounded to double,
/// into `r`; returns ‖R‖_F. The residual of a solution at the rounding level of the plain
/// evaluation is mostly rounding noise (ε·|P||S||P| can dwarf the true residual); Newton's
/// refinement step needs the true one. `w_hi`, `w_lo` are scratch (on return the
/// double-double S P). As [`residual_norm`], in the form R = MᵀP + PM + Q with
/// M = A − ½SP (exact for symmetric S, P): two double-double products, W = SP and X = PM,
/// every product a column times a scalar, column by column, so that the lanes are
/// independent. With the equation's [`Factor`], W comes from the factors: the residual of the
/// data's own S, not of its rounding. The exact products use a fused multiply-add where the CPU
/// has one (detected at run time with `std`; the same bits either way), Dekker's splitting
/// otherwise.
pub(crate) fn residual_norm_accurate<const LD: usize>(
    eq: &Equation<'_, LD>,
    p: MatRef<'_, LD>,
    r: &mut MatMut<'_, LD>,
    w_hi: &mut MatMut<'_, LD>,
    w_lo: &mut MatMut<'_, LD>,
) -> f64 {
    let norm = residual_dispatch(eq, p, r, w_hi, w_lo);
    if norm.is_finite() || eq.factor.is_none() {
        return norm;
    }
    // A product of the factors left the range of double (weights far from the scale of S
    // itself: with B = 0, S = 0 whatever 1/R is): the residual of the rounded S instead.
    residual_dispatch(&eq.with_factor(None), p, r, w_hi, w_lo)
}

/// [`residual_dd`] with the CPU's exact products.
fn residual_dispatch<const LD: usize>(
    eq: &Equation<'_, LD>,
    p: MatRef<'_, LD>,
    r: &mut MatMut<'_, LD>,
    w_hi: &mut MatMut<'_, LD>,
    w_lo: &mut MatMut<'_, LD>,
) -> f64 {
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    if std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU supports FMA (just checked), the only target feature the callee adds.
        return unsafe { residual_fused(eq, p, r, w_hi, w_lo) };
    }
    residual_dd::<dd::Dekker, LD>(eq, p, r, w_hi, w_lo)
}

/// [`residual_dd`] with fused multiply-adds.
#[cfg(all(feature = "std", target_arch = "x86_64"))]
#[target_feature(enable = "fma")]
fn residual_fused<const LD: usize>(
    eq: &Equation<'_, LD>,
    p: MatRef<'_, LD>,
    r: &mut MatMut<'_, LD>,
    w_hi: &mut MatMut<'_, LD>,
    w_lo: &mut MatMut<'_, LD>,
) -> f64 {
    residual_dd::<dd::Fused, LD>(eq, p, r, w_hi, w_lo)
}

/// [`residual_norm_accurate`] with the exact products of `E`.
#[inline(always)]
fn residual_dd<E: ExactProduct, const LD: usize>(
    eq: &Equation<'_, LD>,
    p: MatRef<'_, LD>,
    r: &mut MatMut<'_, LD>,
    w_hi: &mut MatMut<'_, LD>,
    w_lo: &mut MatMut<'_, LD>,
) -> f64 {
    let n = LD;
    let pp = Prepared::<E, LD>::of(|i, j| p[(i, j)]);
    // W = S P in double-double: W[:, j] = Σ_k S[:, k] P_kj, or from the factors.
    let w = match &eq.factor {
        Some(f) => factored_product(f, &pp),
        None => {
            let sp = Prepared::<E, LD>::of(|i, j| eq.s[(i, j)]);
            core::array::from_fn(|j| {
                let mut acc = Column::<LD>::ZERO;
                for k in 0..n {
                    acc.add_scaled(&sp, k, &pp, j);
                }
                acc
            })
        }
    };
    for (j, acc) in w.iter().enumerate() {
        for i in 0..n {
            let (hi, lo) = dd::two_sum(acc.hi[i], acc.lo[i]);
            w_hi[(i, j)] = hi;
            w_lo[(i, j)] = lo;
        }
    }
    // M = A − ½W in double-double (halving is exact).
    let mut m_lo = [[0.0f64; LD]; LD];
    let mut m_hi = [[0.0f64; LD]; LD];
    for j in 0..n {
        for i in 0..n {
            let (hi, lo) = dd::two_sum(eq.a[(i, j)], -0.5 * w_hi[(i, j)]);
            m_hi[j][i] = hi;
            m_lo[j][i] = lo - 0.5 * w_lo[(i, j)];
        }
    }
    let pm = Prepared::<E, LD>::of(|i, j| m_hi[j][i]);
    // X = P M: X[:, j] = Σ_k P[:, k] M_kj, M = M_hi + M_lo.
    let mut x_hi = [[0.0f64; LD]; LD];
    let mut x_lo = [[0.0f64; LD]; LD];
    for j in 0..n {
        let mut acc = Column::<LD>::ZERO;
        for (k, &w) in m_lo[j].iter().enumerate() {
            acc.add_scaled(&pp, k, &pm, j);
            for (lo, x) in acc.lo.iter_mut().zip(&pp.value[k]) {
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

/// Most steps of [`inverse_to_double_double`]: each squares the size of I − RX, ≈ κ(R)ε at
/// the start, and κ(R) ≤ 1e14 (the weight's conditioning test) needs four.
const INVERSE_STEPS: usize = 5;

/// R⁻¹ as the unevaluated sum `hi + lo` to double-double accuracy, from `hi` ≈ R⁻¹ in double
/// (m×m, `hi[j][i]` = X_ij; `r` column-major, m ≤ CAP): Newton's iteration for the inverse,
/// X ← X + X(I − RX), with the residual I − RX evaluated in double-double, the correction
/// added to the tail. The rounded inverse alone is κ(R)ε off, and a weight B R⁻¹ Bᵀ made of
/// it is no longer the data's (badly conditioned R: κ = 1e10 moved P by 1e-7). Stops once the
/// residual it applied was ≤ 1e-10: what is left, about its square, is below the tail's
/// rounding.
#[allow(clippy::needless_range_loop)] // i, j, k index three matrices at once
pub(crate) fn inverse_to_double_double<const CAP: usize>(
    m: usize,
    r: &[f64],
    hi: &mut [[f64; CAP]; CAP],
    lo: &mut [[f64; CAP]; CAP],
) {
    use dd::{Dekker, ExactProduct};
    let m = m.min(CAP);
    let entry = |i: usize, k: usize| r.get(i + k * m).copied().unwrap_or(f64::NAN);
    for _ in 0..INVERSE_STEPS {
        // E = I − R X, X = hi + lo.
        let mut e = [[0.0f64; CAP]; CAP];
        let mut largest = 0.0f64;
        for j in 0..m {
            for i in 0..m {
                let (mut sum, mut tail) = (if i == j { 1.0 } else { 0.0 }, 0.0);
                for k in 0..m {
                    let rik = entry(i, k);
                    let (p, p_err) = Dekker::two_prod(rik, Dekker::prepare(rik), hi[j][k], Dekker::prepare(hi[j][k]));
                    let (s, s_err) = dd::two_sum(sum, -p);
                    sum = s;
                    tail += s_err - p_err - rik * lo[j][k];
                }
                e[j][i] = sum + tail;
                largest = crate::float::running_max(largest, e[j][i].abs());
            }
        }
        if largest == 0.0 {
            return;
        }
        // X += X E (the product in double: E is small), renormalized.
        for j in 0..m {
            for i in 0..m {
                let mut d = 0.0;
                for k in 0..m {
                    d += hi[k][i] * e[j][k];
                }
                (hi[j][i], lo[j][i]) = dd::two_sum(hi[j][i], lo[j][i] + d);
            }
        }
        if largest <= 1e-10 {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Scale of the fixed-point integers below: values are k·2^−60.
    const FRAC: i32 = 60;

    /// Dyadic entries k·2^−20 in (−range, range), symmetric when asked, stored by columns;
    /// deterministic.
    fn dyadic(seed: &mut u64, range: f64, symmetric: bool) -> [[f64; 4]; 4] {
        let span = (range * 1048576.0) as i64;
        let mut m: [[f64; 4]; 4] = core::array::from_fn(|_| {
            core::array::from_fn(|_| {
                *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((*seed >> 33) as i64 % (2 * span) - span) as f64 / 1048576.0
            })
        });
        if symmetric {
            m = core::array::from_fn(|j| core::array::from_fn(|i| if i < j { m[i][j] } else { m[j][i] }));
        }
        m
    }

    /// The value as an integer multiple of 2^−60 (exact for the dyadic data here).
    fn fixed(v: f64) -> i128 {
        let scaled = v * libm::exp2(f64::from(FRAC));
        assert_eq!(scaled, libm::trunc(scaled), "{v} is not a multiple of 2^-60");
        scaled as i128
    }

    /// AᵀP + PA − PSP exactly, in units of 2^−60 (entries of 20 fractional bits: products of
    /// three have 60).
    fn exact_terms(a: &[[f64; 4]; 4], s: &[[f64; 4]; 4], p: &[[f64; 4]; 4]) -> [[i128; 4]; 4] {
        let int = |m: &[[f64; 4]; 4]| -> [[i128; 4]; 4] {
            core::array::from_fn(|j| core::array::from_fn(|i| (m[j][i] * 1048576.0) as i128))
        };
        let (a, s, p) = (int(a), int(s), int(p));
        let mut out = [[0i128; 4]; 4];
        for j in 0..4 {
            for i in 0..4 {
                let mut linear = 0i128; // (AᵀP + PA)_ij at 2^−40
                let mut quadratic = 0i128; // (PSP)_ij at 2^−60
                for k in 0..4 {
                    linear += a[i][k] * p[j][k] + p[k][i] * a[j][k];
                    for l in 0..4 {
                        quadratic += p[k][i] * s[l][k] * p[j][l];
                    }
                }
                out[j][i] = (linear << 20) - quadratic;
            }
        }
        out
    }

    /// With Q the double nearest to −(AᵀP + PA − PSP), the true residual is Q's rounding
    /// error alone (≈ 1e-14 of the terms, which reach ≈ 100), far below the plain evaluation's
    /// rounding level. The double-double residual recovers it entry by entry to a few ulps of
    /// the residual itself, whichever exact product the CPU allows.
    type DoubleDouble =
        fn(&Equation<'_, 4>, MatRef<'_, 4>, &mut MatMut<'_, 4>, &mut MatMut<'_, 4>, &mut MatMut<'_, 4>) -> f64;

    #[test]
    fn accurate_residual_is_exact_at_the_rounding_level_of_q() {
        let mut seed = 7;
        let (mut worst, mut plain_worst) = (0.0f64, 0.0f64);
        for _ in 0..200 {
            let (a, s, p) = (dyadic(&mut seed, 1.0, false), dyadic(&mut seed, 2.0, true), dyadic(&mut seed, 4.0, true));
            let terms = exact_terms(&a, &s, &p);
            let q: [[f64; 4]; 4] = core::array::from_fn(|j| {
                core::array::from_fn(|i| -(terms[j][i] as f64) * libm::exp2(-f64::from(FRAC)))
            });
            let eq = Equation::new(MatRef::new(&a), MatRef::new(&s), MatRef::new(&q));
            // (R, W_hi, W_lo) of one double-double evaluation.
            let evaluate = |residual: DoubleDouble| {
                let mut out = [[[0.0; 4]; 4]; 3];
                let [r, hi, lo] = &mut out;
                residual(&eq, MatRef::new(&p), &mut MatMut::new(r), &mut MatMut::new(hi), &mut MatMut::new(lo));
                out
            };
            let [r, w_hi, w_lo] = evaluate(residual_norm_accurate::<4>);
            let [dekker, d_hi, d_lo] = evaluate(residual_dd::<dd::Dekker, 4>);
            let (mut sp, mut ac, mut plain) = ([[0.0; 4]; 4], [[0.0; 4]; 4], [[0.0; 4]; 4]);
            let mut plain_work =
                ResidualWork { sp: MatMut::new(&mut sp), ac: MatMut::new(&mut ac), r: MatMut::new(&mut plain) };
            residual_norm(&eq, MatRef::new(&p), &mut plain_work);
            let exact_at = |i: usize, j: usize| (terms[j][i] + fixed(q[j][i])) as f64 * libm::exp2(-f64::from(FRAC));
            let largest = (0..16).map(|k| exact_at(k % 4, k / 4).abs()).fold(0.0, f64::max);
            for j in 0..4 {
                for i in 0..4 {
                    let exact = exact_at(i, j);
                    let error = (r[j][i] - exact).abs();
                    assert!(
                        error <= 8.0 * f64::EPSILON * exact.abs() + 1e-28,
                        "R[{i},{j}] = {:e}, exact {exact:e}",
                        r[j][i]
                    );
                    worst = worst.max(error / exact.abs().max(1e-300));
                    plain_worst = plain_worst.max((plain[j][i] - exact).abs() / largest);
                    // The fused and the split products are both exact: the same bits.
                    assert_eq!(r[j][i].to_bits(), dekker[j][i].to_bits());
                    assert_eq!(
                        (w_hi[j][i].to_bits(), w_lo[j][i].to_bits()),
                        (d_hi[j][i].to_bits(), d_lo[j][i].to_bits())
                    );
                }
            }
        }
        assert!(worst <= 8.0 * f64::EPSILON, "worst relative error {worst:e}");
        // The plain evaluation's rounding swamps this residual (errors of the order of its
        // largest entry): the test needs the exact one.
        assert!(plain_worst > 0.1, "plain residual's worst relative error {plain_worst:e}");
    }

    /// S = G W Gᵀ + shift·I from G of 10 fractional bits, W (column-major 2×2) of integers and
    /// the shift a power of two: exact in double, with the 20 fractional bits of `exact_terms`.
    fn factored_weight(seed: &mut u64, w: &[f64; 4]) -> ([[f64; 4]; 2], [[f64; 4]; 4]) {
        let g: [[f64; 4]; 2] = core::array::from_fn(|_| {
            core::array::from_fn(|_| {
                *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((*seed >> 33) as i64 % 2048 - 1024) as f64 / 1024.0
            })
        });
        let s = core::array::from_fn(|j| {
            core::array::from_fn(|i| {
                let mut v = if i == j { FACTOR_SHIFT } else { 0.0 };
                for c in 0..2 {
                    for d in 0..2 {
                        v += g[c][i] * w[c + 2 * d] * g[d][j];
                    }
                }
                v
            })
        });
        (g, s)
    }
    const FACTOR_WEIGHTS: [f64; 2] = [4.0, -2.0];
    /// Symmetric and indefinite (eigenvalues 3 ± √13).
    const FACTOR_SYMMETRIC: [f64; 4] = [4.0, -3.0, -3.0, 2.0];
    const FACTOR_SHIFT: f64 = -0.25;

    #[test]
    fn factored_residual_is_exact_at_the_rounding_level_of_q() {
        // As the test above, W = SP from the factors of S, diagonal and symmetric W (and 2^3 S
        // at exp = 3, whose exact residual is the one of 2^3 S).
        let mut seed = 11;
        let diagonal = [FACTOR_WEIGHTS[0], 0.0, 0.0, FACTOR_WEIGHTS[1]];
        for (weights, w) in [
            (FactorWeights::Diagonal(&FACTOR_WEIGHTS), diagonal),
            (FactorWeights::Symmetric { k: 2, values: &FACTOR_SYMMETRIC, low: &[] }, FACTOR_SYMMETRIC),
        ] {
            for exp in [0, 3] {
                for _ in 0..200 {
                    let (a, p) = (dyadic(&mut seed, 1.0, false), dyadic(&mut seed, 4.0, true));
                    let (g, s0) = factored_weight(&mut seed, &w);
                    let s = s0.map(|c| c.map(|v| v * libm::exp2(f64::from(exp))));
                    let terms = exact_terms(&a, &s, &p);
                    let q: [[f64; 4]; 4] = core::array::from_fn(|j| {
                        core::array::from_fn(|i| -(terms[j][i] as f64) * libm::exp2(-f64::from(FRAC)))
                    });
                    let factor = Factor { g: &g, w: weights, shift: FACTOR_SHIFT, exp };
                    let eq = Equation::new(MatRef::new(&a), MatRef::new(&s), MatRef::new(&q)).with_factor(Some(factor));
                    let mut out = [[[0.0; 4]; 4]; 3];
                    let [r, hi, lo] = &mut out;
                    residual_norm_accurate(
                        &eq,
                        MatRef::new(&p),
                        &mut MatMut::new(r),
                        &mut MatMut::new(hi),
                        &mut MatMut::new(lo),
                    );
                    for j in 0..4 {
                        for i in 0..4 {
                            let exact = (terms[j][i] + fixed(q[j][i])) as f64 * libm::exp2(-f64::from(FRAC));
                            let error = (r[j][i] - exact).abs();
                            assert!(
                                error <= 8.0 * f64::EPSILON * exact.abs() + 1e-28,
                                "R[{i},{j}] = {:e}, exact {exact:e}",
                                r[j][i]
                            );
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn factors_out_of_range_give_the_residual_of_s() {
        // Weights scaled to infinity against G = 0 (S = 0): the residual of S itself, not NaN.
        let mut seed = 5;
        let (a, q, p) = (dyadic(&mut seed, 1.0, false), dyadic(&mut seed, 1.0, true), dyadic(&mut seed, 1.0, true));
        let (g, s) = ([[0.0; 4]; 2], [[0.0; 4]; 4]);
        let eq = Equation::new(MatRef::new(&a), MatRef::new(&s), MatRef::new(&q));
        let factor = Factor { g: &g, w: FactorWeights::Diagonal(&FACTOR_WEIGHTS), shift: 0.0, exp: 2000 };
        let mut out = [[[0.0; 4]; 4]; 6];
        let [r, hi, lo, r_s, hi_s, lo_s] = &mut out;
        let with_factor = residual_norm_accurate(
            &eq.with_factor(Some(factor)),
            MatRef::new(&p),
            &mut MatMut::new(r),
            &mut MatMut::new(hi),
            &mut MatMut::new(lo),
        );
        let with_s = residual_norm_accurate(
            &eq,
            MatRef::new(&p),
            &mut MatMut::new(r_s),
            &mut MatMut::new(hi_s),
            &mut MatMut::new(lo_s),
        );
        assert!(with_s.is_finite() && with_s > 0.0);
        assert_eq!(with_factor.to_bits(), with_s.to_bits());
        assert_eq!(out[0], out[3]);
    }
}
