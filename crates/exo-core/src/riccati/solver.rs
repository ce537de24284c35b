//! The solver engine over runtime-order column-major slices: one implementation behind the
//! fixed-size ([`super::solve`]) and the fixed-capacity dynamic ([`super::solve_dyn`]) entries.

use super::dense::{self, binary_exponent, pow2, times_pow2, MatMut, MatRef};
use super::lyapunov::{KroneckerLu, LyapunovWork};
use super::newton::{self, Counters, Equation, Factor, NewtonWork, ResidualWork};
use super::schur;
use super::{RiccatiError, RiccatiReport, RiccatiSettings, SchurOrdering, SolvePath, Stage, Unstable};
use crate::float::{running_max, running_min};

/// The scratch of a solve of order NS: eight NS×NS blocks, four vectors and the Newton
/// steps' Kronecker factorization (n ≤ 4). Nothing in it carries over from one solve to the
/// next — every entry is written before it is read, and the factorization is invalidated at
/// the start — so a caller that solves at every sample may keep one instead of zeroing a
/// fresh one each time (3 kB at NS = 4; a tenth of the warm solve's time). The 2NS×2NS
/// Hamiltonian and its Schur vectors live on the cold path's own stack frame, so the warm path
/// never touches (or zeroes) them.
#[derive(Clone)]
pub(crate) struct Workspace<const NS: usize> {
    small: [[[f64; NS]; NS]; 8],
    v: [[f64; NS]; 4],
    lu: KroneckerLu,
}

impl<const NS: usize> Workspace<NS> {
    pub(crate) fn new() -> Self {
        Self { small: [[[0.0; NS]; NS]; 8], v: [[0.0; NS]; 4], lu: KroneckerLu::new() }
    }

    /// Every entry set to `value` (tests: a kept workspace must not change any result).
    #[cfg(test)]
    pub(crate) fn fill(&mut self, value: f64) {
        self.small = [[[value; NS]; NS]; 8];
        self.v = [[value; NS]; 4];
        self.lu.fill(value);
    }
}

/// Eight n×n scratch blocks.
fn blocks<const NS: usize>(small: &mut [[[f64; NS]; NS]; 8]) -> [MatMut<'_, NS>; 8] {
    let [b0, b1, b2, b3, b4, b5, b6, b7] = small;
    [
        MatMut::new(b0),
        MatMut::new(b1),
        MatMut::new(b2),
        MatMut::new(b3),
        MatMut::new(b4),
        MatMut::new(b5),
        MatMut::new(b6),
        MatMut::new(b7),
    ]
}

/// The inputs of one solve (n×n views).
pub(crate) struct Inputs<'a, const NS: usize> {
    pub n: usize,
    pub a: MatRef<'a, NS>,
    pub s: MatRef<'a, NS>,
    pub q: MatRef<'a, NS>,
    pub warm: Option<MatRef<'a, NS>>,
    /// The exact form of S, for the refinement's residual (see [`Factor`]).
    pub factor: Option<Factor<'a, NS>>,
}

/// Solves AᵀP + PA + Q − PSP = 0 into `p`.
pub(crate) fn solve<const NS: usize, const MS: usize>(
    inputs: &Inputs<'_, NS>,
    p: &mut MatMut<'_, NS>,
    work: &mut Workspace<NS>,
    settings: &RiccatiSettings,
) -> Result<RiccatiReport, RiccatiError> {
    settings.validate()?;
    work.lu.invalidate();
    // The engine is instantiated per exact order: n = NS is a compile-time constant below.
    if inputs.n != NS || MS != 2 * NS || NS == 0 {
        return Err(RiccatiError::InvalidArgument { what: "order does not match the workspace" });
    }
    let n = NS;
    if !(dense::all_finite(n, n, inputs.a) && dense::all_finite(n, n, inputs.s) && dense::all_finite(n, n, inputs.q)) {
        return Err(RiccatiError::NonFiniteInput);
    }
    let largest = [dense::max_abs(n, n, inputs.a), dense::max_abs(n, n, inputs.s), dense::max_abs(n, n, inputs.q)];
    let (ka, kb) = equation_scaling(largest);
    if largest.iter().all(|&v| v == 0.0 || (SAFE_MIN..=SAFE_MAX).contains(&v)) && kb.abs() <= MAX_IMBALANCE {
        return solve_in_range::<NS, MS>(inputs, p, work, settings);
    }
    // (A, S, Q) → (2^ka A, 2^(ka−kb) S, 2^(ka+kb) Q) multiplies the residual by 2^(ka+kb) and
    // the solution by 2^kb, exactly: P̃ = 2^kb P solves the scaled equation, whose closed loop is
    // 2^ka (A − SP); the factored form of S takes the same power of two.
    let (a, s, q) = (pow2_scaled(inputs.a, ka), pow2_scaled(inputs.s, ka - kb), pow2_scaled(inputs.q, ka + kb));
    let warm = inputs.warm.map(|w| pow2_scaled(w, kb));
    let inner = Inputs {
        n,
        a: MatRef::new(&a),
        s: MatRef::new(&s),
        q: MatRef::new(&q),
        warm: warm.as_ref().map(MatRef::new),
        factor: inputs.factor.and_then(|f| f.rescaled(ka - kb)),
    };
    let result = solve_in_range::<NS, MS>(&inner, p, work, settings);
    let largest = dense::max_abs(n, n, p.rb());
    dense::copy(n, n, MatRef::new(&pow2_scaled(p.rb(), -kb)), p);
    match result {
        // The caller's P = 2^−kb P̃ overflows, or its largest entry falls below the normal range
        // (where it would keep fewer than 53 bits).
        Ok(_) if largest > 0.0 && !(f64::MIN_POSITIVE..=f64::MAX).contains(&times_pow2(largest, -kb)) => {
            Err(RiccatiError::SolutionOutOfRange { exponent: binary_exponent(largest) - kb })
        }
        Ok(report) => Ok(RiccatiReport {
            min_eig_p: times_pow2(report.min_eig_p, -kb),
            max_eig_p: times_pow2(report.max_eig_p, -kb),
            max_real_closed_loop: times_pow2(report.max_real_closed_loop, -ka),
            ..report
        }),
        Err(RiccatiError::NotPositiveDefinite { min_eig, max_eig }) => Err(RiccatiError::NotPositiveDefinite {
            min_eig: times_pow2(min_eig, -kb),
            max_eig: times_pow2(max_eig, -kb),
        }),
        Err(RiccatiError::NoStabilizingSolution { cause, stable, order, min_abs_real, tolerance }) => {
            Err(RiccatiError::NoStabilizingSolution {
                cause,
                stable,
                order,
                min_abs_real: times_pow2(min_abs_real, -ka),
                tolerance: times_pow2(tolerance, -ka),
            })
        }
        Err(e) => Err(e),
    }
}

/// Data are left alone while the largest entry of each of A, S and Q is zero or within
/// [2^−256, 2^256]: products and sums of squares of a few of them stay far from underflow
/// and overflow ...
const SAFE_MIN: f64 = pow2(-256);
const SAFE_MAX: f64 = pow2(256);
/// ... and while S and Q are balanced to within ≈ 2^±32 (|kb| ≤ 16 in [`equation_scaling`]).
/// Beyond, the Hamiltonian's norm is set by the larger of S and Q and exceeds the size of its
/// eigenvalues by ≈ 2^|kb|: its Schur form loses those bits, and the imaginary-axis test,
/// relative to ‖H‖, refuses well-posed equations (A = −I, S = 2^−40 I, Q = 2^40 I was "near
/// the imaginary axis", its eigenvalues ±√2 against a tolerance of 2.2). A milder imbalance is
/// left alone: the largest entries are a blunt measure of balance, and on one of the badly
/// scaled test problems (kb = 10, tests/test_riccati.py) the scaled frame cost three digits.
const MAX_IMBALANCE: i32 = 16;

/// The exponents (ka, kb) of the exact scaling that [`solve`] applies to data outside the
/// safe range or out of balance, from the largest entries of A, S and Q (standing for their norms): the
/// Hamiltonian [[A, −S], [−Q, −Aᵀ]] is brought to unit size — kb balances S against Q
/// (‖S‖/2^kb ≈ 2^kb‖Q‖), ka brings the larger of ‖A‖ and √(‖S‖‖Q‖) to ≈ 1; with S or Q zero,
/// kb brings the other one to ≈ 1 instead.
fn equation_scaling(largest: [f64; 3]) -> (i32, i32) {
    let [ea, es, eq] = largest.map(|v| (v > 0.0).then(|| binary_exponent(v)));
    // From exponents of finite numbers (−1073 … 1024): |ka| ≤ 1073, |kb| ≤ 2097, so every
    // combined exponent is within the range of `times_pow2`.
    match (ea, es, eq) {
        (ea, Some(es), Some(eq)) => {
            let coupling = (es + eq) / 2;
            (-ea.map_or(coupling, |ea| ea.max(coupling)), (es - eq) / 2)
        }
        (ea, Some(es), None) => (-ea.unwrap_or(0), es - ea.unwrap_or(0)),
        (ea, None, Some(eq)) => (-ea.unwrap_or(0), ea.unwrap_or(0) - eq),
        (ea, None, None) => (-ea.unwrap_or(0), 0),
    }
}

/// [`solve`] for data inside the safe range and in balance.
fn solve_in_range<const NS: usize, const MS: usize>(
    inputs: &Inputs<'_, NS>,
    p: &mut MatMut<'_, NS>,
    work: &mut Workspace<NS>,
    settings: &RiccatiSettings,
) -> Result<RiccatiReport, RiccatiError> {
    let n = NS;
    let eq = Equation::new(inputs.a, inputs.s, inputs.q).with_factor(inputs.factor);
    let mut counters = Counters::default();
    if let Some(p0) = inputs.warm {
        if dense::all_finite(n, n, p0) {
            dense::copy(n, n, p0, p);
            dense::symmetrize(n, p);
            if let Some(report) = warm(&eq, p, work, settings, &mut counters) {
                return Ok(report);
            }
        }
        return cold::<NS, MS>(&eq, p, work, settings, counters, true);
    }
    cold::<NS, MS>(&eq, p, work, settings, counters, false)
}

/// max Re λ(F) of the n×n `f`, by the eigenvalue-only QR iteration in `t`.
fn max_real_eigenvalue<const NS: usize>(
    n: usize,
    f: MatRef<'_, NS>,
    t: &mut MatMut<'_, NS>,
    counters: &mut Counters,
) -> Result<f64, RiccatiError> {
    dense::copy(n, n, f, t);
    schur::hessenberg(n, t, None);
    schur::hqr(n, t, None, false, &mut counters.sweeps)
        .map_err(|()| RiccatiError::NoConvergence { stage: Stage::ClosedLoopQr })?;
    let mut m = f64::NEG_INFINITY;
    for i in 0..n {
        m = running_max(m, t[(i, i)]);
    }
    Ok(m)
}

/// (λ_min, λ_max) of the symmetric `p`.
fn eigen_range<const NS: usize>(
    n: usize,
    p: MatRef<'_, NS>,
    t: &mut MatMut<'_, NS>,
    d: &mut [f64; NS],
    e: &mut [f64; NS],
) -> Result<(f64, f64), RiccatiError> {
    dense::copy(n, n, p, t);
    dense::symmetric_eigenvalues(n, t, d, e)
        .map_err(|()| RiccatiError::NoConvergence { stage: Stage::SymmetricEigen })?;
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in d.iter().take(n) {
        lo = running_min(lo, *v);
        hi = running_max(hi, *v);
    }
    Ok((lo, hi))
}

/// Outcome of a certificate: decided either way, or too close to call.
#[derive(Clone, Copy, PartialEq)]
enum Verdict {
    Yes,
    No,
    Inconclusive,
}

const MARGIN: f64 = 1e-10;

/// P ≻ 0 by the LDLᵀ factorization (Cholesky's without its square roots, which would lie on
/// the chain of dependent operations): every pivot d_j (= the square of Cholesky's diagonal)
/// must exceed 8nε·max P_ii (a negative pivot below minus that is a definite "no"; anything
/// between is inconclusive).
fn ldlt_certificate<const NS: usize>(n: usize, p: MatRef<'_, NS>) -> Verdict {
    let mut maxdiag = 0.0f64;
    for i in 0..n {
        if p[(i, i)] > maxdiag {
            maxdiag = p[(i, i)];
        }
    }
    if !(maxdiag > 0.0) {
        return Verdict::No;
    }
    let floor = 8.0 * n as f64 * f64::EPSILON * maxdiag;
    // u[i][j] = (L D)_ij and l[j][i] = L_ij below the diagonal.
    let (mut u, mut l) = ([[0.0f64; NS]; NS], [[0.0f64; NS]; NS]);
    for j in 0..n {
        let mut d = p[(j, j)];
        for k in 0..j {
            d -= u[j][k] * l[k][j];
        }
        if !(d > floor) {
            return if d < -floor { Verdict::No } else { Verdict::Inconclusive };
        }
        let inv = 1.0 / d;
        for i in j + 1..n {
            let mut v = p[(i, j)];
            for k in 0..j {
                v -= u[i][k] * l[k][j];
            }
            u[i][j] = v;
            l[j][i] = v * inv;
        }
    }
    Verdict::Yes
}

/// F Hurwitz by the Routh–Hurwitz criterion on det(sI − F) = sⁿ + a1 sⁿ⁻¹ + … + an (n ≤ 4),
/// the coefficients by Faddeev–LeVerrier. Each Hurwitz determinant must be positive with a
/// margin of 1e-10 relative to the magnitude of its terms; n > 4 is inconclusive.
fn routh_hurwitz_certificate<const NS: usize>(
    n: usize,
    f: MatRef<'_, NS>,
    m: &mut MatMut<'_, NS>,
    t: &mut MatMut<'_, NS>,
) -> Verdict {
    if n > 4 {
        return Verdict::Inconclusive;
    }
    // M₁ = I, a_k = −tr(F M_k)/k, M_{k+1} = F M_k + a_k I: F M₁ = F needs no product, and
    // of F Mₙ only the trace is needed.
    let mut a = [0.0f64; 5];
    let norm_f = dense::frobenius(n, n, f);
    dense::copy(n, n, f, t);
    for (k, ak) in a.iter_mut().enumerate().take(n + 1).skip(1) {
        if k > 1 {
            if k == n {
                *ak = -dense::lane_sum::<NS>(n, n, |i, l| f[(i, l)] * m[(l, i)]) / k as f64;
                break;
            }
            dense::matmul(n, n, n, f, m.rb(), t);
        }
        let mut tr = 0.0;
        for i in 0..n {
            tr += t[(i, i)];
        }
        *ak = -tr / k as f64;
        for j in 0..n {
            for i in 0..n {
                m[(i, j)] = t[(i, j)] + if i == j { *ak } else { 0.0 };
            }
        }
    }
    // Scale of a_k: ‖F‖^k times the binomial bound.
    let mut scale = [1.0f64; 5];
    let mut bound = 1.0;
    for (k, sk) in scale.iter_mut().enumerate().take(n + 1).skip(1) {
        bound *= norm_f * ((n - k + 1) as f64) / (k as f64);
        *sk = bound;
    }
    let check = |v: f64, terms: f64| -> Verdict {
        if v > MARGIN * terms {
            Verdict::Yes
        } else if v < -MARGIN * terms {
            Verdict::No
        } else {
            Verdict::Inconclusive
        }
    };
    // Every coefficient positive, then (n ≥ 3) the Hurwitz determinants Δ2 = a1a2 − a3 and
    // (n = 4) Δ3 = a3Δ2 − a1²a4: one "no" decides, else one "inconclusive".
    let mut verdict = Verdict::Yes;
    let mut judge = |v: Verdict| {
        verdict = match (verdict, v) {
            (Verdict::No, _) | (_, Verdict::No) => Verdict::No,
            (Verdict::Inconclusive, _) | (_, Verdict::Inconclusive) => Verdict::Inconclusive,
            _ => Verdict::Yes,
        }
    };
    for (&ak, &sk) in a.iter().zip(&scale).take(n + 1).skip(1) {
        judge(check(ak, sk));
    }
    if n >= 3 {
        let d2 = a[1] * a[2] - a[3];
        let d2_terms = (a[1] * a[2]).abs() + a[3].abs();
        judge(check(d2, d2_terms));
        if n == 4 {
            let d3 = a[3] * d2 - a[1] * a[1] * a[4];
            judge(check(d3, (a[3] * d2).abs() + (a[1] * a[1] * a[4]).abs() + a[3].abs() * d2_terms));
        }
    }
    verdict
}

/// F Hurwitz by Lyapunov's theorem, for a P ≻ 0 (`p`, certified by [`ldlt_certificate`]):
/// W = −(FᵀP + PF) ≻ 0 implies Re λ < 0 for every eigenvalue (F v = λ v gives
/// v*Wv = −2 Re λ · v*Pv). W − δI must pass the LDLᵀ certificate, δ = 2(n + 1)ε‖P‖_F‖F‖_F
/// bounding the rounding of W's evaluation in the 2-norm. Only sufficient: the Riccati solution
/// is a Lyapunov function of its closed loop when Q + PSP ≻ 0 (always for S ⪰ 0, for the
/// H∞ equation when ρ is not too close to its minimum); anything else is inconclusive, for
/// [`routh_hurwitz_certificate`] to decide. One product where Routh–Hurwitz takes three.
fn lyapunov_certificate<const NS: usize>(n: usize, p: MatRef<'_, NS>, f: MatRef<'_, NS>) -> Verdict {
    let (mut x, mut w) = ([[0.0f64; NS]; NS], [[0.0f64; NS]; NS]);
    let (mut x, mut w) = (MatMut::new(&mut x), MatMut::new(&mut w));
    // X = P F; FᵀP = Xᵀ (P symmetric).
    dense::matmul(n, n, n, p, f, &mut x);
    let delta = 2.0 * (n + 1) as f64 * f64::EPSILON * dense::frobenius(n, n, p) * dense::frobenius(n, n, f);
    for j in 0..n {
        for i in 0..n {
            w[(i, j)] = -(x[(i, j)] + x[(j, i)]) - if i == j { delta } else { 0.0 };
        }
    }
    match ldlt_certificate(n, w.rb()) {
        Verdict::Yes => Verdict::Yes,
        _ => Verdict::Inconclusive,
    }
}

/// The acceptance tests of a candidate P with closed loop `ac`: (Hurwitz, positive definite,
/// max Re λ(ac), λ_min(P), λ_max(P)), the spectra NaN when certificates decided. P first: a
/// certified P ≻ 0 lets [`lyapunov_certificate`] decide the closed loop before Routh–Hurwitz.
#[allow(clippy::too_many_arguments)]
fn accept<const NS: usize>(
    n: usize,
    p: MatRef<'_, NS>,
    ac: MatRef<'_, NS>,
    t1: &mut MatMut<'_, NS>,
    t2: &mut MatMut<'_, NS>,
    d: &mut [f64; NS],
    e: &mut [f64; NS],
    settings: &RiccatiSettings,
    counters: &mut Counters,
) -> Result<Acceptance, RiccatiError> {
    let mut out = Acceptance { hurwitz: false, pd: false, max_real: f64::NAN, lo: f64::NAN, hi: f64::NAN };
    // The positive-definiteness tests run on P·2^−k (largest entry in [½, 1)): exact, and out
    // of the underflow range, where a P of size 1e-306 has subnormal entries and the tests'
    // own products lose all relative accuracy (fuzzing: regressions/riccati-pd-underflow).
    let k = scale_to_unit(n, p, t2);
    let pd = if settings.spectra { Verdict::Inconclusive } else { ldlt_certificate(n, t2.rb()) };
    out.pd = match pd {
        Verdict::Yes => true,
        Verdict::No => false,
        Verdict::Inconclusive => {
            let (lo, hi) = eigen_range(n, t2.rb(), t1, d, e)?;
            (out.lo, out.hi) = (times_pow2(lo, k), times_pow2(hi, k));
            positive_definite(settings, lo, hi)
        }
    };
    let hurwitz = match pd {
        Verdict::Yes if lyapunov_certificate(n, t2.rb(), ac) == Verdict::Yes => Verdict::Yes,
        _ if settings.spectra => Verdict::Inconclusive,
        _ => routh_hurwitz_certificate(n, ac, t1, t2),
    };
    out.hurwitz = match hurwitz {
        Verdict::Yes => true,
        Verdict::No => false,
        Verdict::Inconclusive => {
            out.max_real = max_real_eigenvalue(n, ac, t1, counters)?;
            out.max_real < 0.0
        }
    };
    Ok(out)
}

/// m·2^k entrywise (exact while the results are normal numbers).
fn pow2_scaled<const NS: usize>(m: MatRef<'_, NS>, k: i32) -> [[f64; NS]; NS] {
    core::array::from_fn(|j| core::array::from_fn(|i| times_pow2(m[(i, j)], k)))
}

/// `out` = P·2^−k with k the binary exponent of max |P_ij| (P copied when it is zero or not
/// finite: k = 0); returns k.
fn scale_to_unit<const NS: usize>(n: usize, p: MatRef<'_, NS>, out: &mut MatMut<'_, NS>) -> i32 {
    let big = dense::max_abs(n, n, p);
    let k = if big > 0.0 && big.is_finite() { binary_exponent(big) } else { 0 };
    dense::copy(n, n, MatRef::new(&pow2_scaled(p, -k)), out);
    k
}

struct Acceptance {
    hurwitz: bool,
    pd: bool,
    max_real: f64,
    lo: f64,
    hi: f64,
}

/// Whether (λ_min, λ_max) passes the positive-definiteness test of the settings.
fn positive_definite(settings: &RiccatiSettings, lo: f64, hi: f64) -> bool {
    lo > settings.pd_rtol * hi.abs() && lo > 0.0
}

/// The warm path: Newton from the given P. `None` means "fall back to Schur".
fn warm<const NS: usize>(
    eq: &Equation<'_, NS>,
    p: &mut MatMut<'_, NS>,
    work: &mut Workspace<NS>,
    settings: &RiccatiSettings,
    counters: &mut Counters,
) -> Option<RiccatiReport> {
    let n = NS;
    let Workspace { small, v, lu } = work;
    let [sp, ac, r, delta, t, u, w, mut spare] = blocks(small);
    let [d, e, _, _] = v;
    let mut nw = NewtonWork { res: ResidualWork { sp, ac, r }, delta, lyap: LyapunovWork { t, u, w, lu } };
    let residual =
        newton::iterate(eq, p, settings.max_newton_steps, settings.warm_tol, settings.warm_step_tol, &mut nw, counters)
            .ok()?;
    let NewtonWork { res, delta, .. } = &mut nw;
    let ok = accept(n, p.rb(), res.ac.rb(), &mut spare, delta, d, e, settings, counters).ok()?;
    if !ok.hurwitz || (settings.require_positive_definite && !ok.pd) {
        return None;
    }
    Some(RiccatiReport {
        residual,
        min_eig_p: ok.lo,
        max_eig_p: ok.hi,
        max_real_closed_loop: ok.max_real,
        qr_sweeps: counters.sweeps,
        newton_steps: counters.newton_steps,
        path: SolvePath::Warm,
        rcond: f64::NAN,
        imaginary_axis_distance: f64::NAN,
    })
}

/// The ordered Schur method (Laub 1979), then the optional Newton refinement and the checks.
/// When the ordering by shifts fails, or its solution fails a check, the method runs again with
/// the ordering by swaps, whose answer (or error) stands: the default ordering never refuses
/// what the swaps solve. A solution from the shifts' loose deflation ([`coupling_tol`]) that
/// the refinement step does not confirm is computed again with the strict one.
fn cold<const NS: usize, const MS: usize>(
    eq: &Equation<'_, NS>,
    p: &mut MatMut<'_, NS>,
    work: &mut Workspace<NS>,
    settings: &RiccatiSettings,
    mut counters: Counters,
    after_warm: bool,
) -> Result<RiccatiReport, RiccatiError> {
    let mut run = |ordering, coupling_tol| {
        schur_method::<NS, MS>(eq, p, work, settings, ordering, coupling_tol, &mut counters, after_warm)
    };
    // Only a loose deflation leaves a solution unconfirmed (`None`).
    let settled =
        |solved: Option<RiccatiReport>| solved.ok_or(RiccatiError::NoConvergence { stage: Stage::HamiltonianQr });
    match settings.ordering {
        SchurOrdering::Shifts => match run(SchurOrdering::Shifts, coupling_tol(settings)) {
            Ok(Some(report)) => Ok(report),
            Ok(None) => run(SchurOrdering::Shifts, 0.0).and_then(settled),
            Err(e) => Err(e),
        }
        .or_else(|_| run(SchurOrdering::Swaps, 0.0).and_then(settled)),
        SchurOrdering::Swaps => run(SchurOrdering::Swaps, 0.0).and_then(settled),
    }
}

/// [`cold`] with one ordering (and, for the shifts, one deflation tolerance). A failed ordering
/// by shifts is reported as `NoConvergence` of the Hamiltonian stage, which [`cold`] never
/// returns: it runs the swaps instead. `Ok(None)`: the loose deflation's solution was not
/// confirmed by the refinement step.
#[allow(clippy::too_many_arguments)]
fn schur_method<const NS: usize, const MS: usize>(
    eq: &Equation<'_, NS>,
    p: &mut MatMut<'_, NS>,
    work: &mut Workspace<NS>,
    settings: &RiccatiSettings,
    ordering: SchurOrdering,
    coupling_tol: f64,
    counters: &mut Counters,
    after_warm: bool,
) -> Result<Option<RiccatiReport>, RiccatiError> {
    let n = NS;
    let nn = 2 * n;
    let Workspace { small, v, lu } = work;
    let [e, d1, d2, d3] = v;
    let (a, s, q) = (eq.a, eq.s, eq.q);
    let mut hbuf = [[0.0f64; MS]; MS];
    let mut zbuf = [[0.0f64; MS]; MS];
    let mut h = MatMut::new(&mut hbuf);
    let mut z = MatMut::new(&mut zbuf);

    // The Hamiltonian, optionally balanced by D = diag(E, E⁻¹).
    for v in e.iter_mut() {
        *v = 1.0;
    }
    build_hamiltonian(n, a, s, q, e, &mut h);
    if settings.balance {
        // d1, d2 hold the 2n general scaling factors.
        schur::balance_symplectic(n, h.rb(), d1, d2, e);
        build_hamiltonian(n, a, s, q, e, &mut h);
    }
    let hnorm = dense::frobenius(nn, nn, h.rb());
    let tolerance = settings.imaginary_axis_tol * hnorm;
    schur::hessenberg(nn, &mut h, Some(&mut z));
    // The stable invariant subspace, in the leading n columns of z.
    let min_abs_real = match ordering {
        SchurOrdering::Shifts => order_by_shifts(n, &mut h, &mut z, tolerance, coupling_tol, counters)
            .ok_or(RiccatiError::NoConvergence { stage: Stage::HamiltonianQr })?,
        SchurOrdering::Swaps => order_by_swaps(n, &mut h, &mut z, tolerance, counters)?,
    };
    let stable = n;
    let imaginary_axis_distance = min_abs_real / hnorm.max(f64::MIN_POSITIVE);

    // P' = U21 U11⁻¹: solve U11ᵀ [P'ᵀ, W] = [U21ᵀ, I], so W = U11⁻ᵀ and ‖U11⁻¹‖₁ = ‖W‖_∞.
    let rcond;
    {
        // [U21ᵀ, I]: n rows, 2n = MS columns.
        let mut rhs_buf = [[0.0f64; NS]; MS];
        let mut lu = MatMut::new(&mut small[0]);
        let mut rhs = MatMut::new(&mut rhs_buf);
        for j in 0..n {
            for i in 0..n {
                lu[(i, j)] = z[(j, i)];
                rhs[(i, j)] = z[(n + j, i)];
                rhs[(i, n + j)] = if i == j { 1.0 } else { 0.0 };
            }
        }
        let norm_u11 = dense::norm_inf(n, n, lu.rb());
        if dense::gauss_solve(n, &mut lu, &mut rhs, 2 * n).is_err() {
            return Err(RiccatiError::IllConditioned { rcond: 0.0, residual: f64::NAN });
        }
        let mut norm_inv = 0.0f64;
        for i in 0..n {
            let mut sum = 0.0;
            for j in 0..n {
                sum += rhs[(i, n + j)].abs();
            }
            norm_inv = running_max(norm_inv, sum);
        }
        rcond = 1.0 / (norm_u11 * norm_inv);
        if !(rcond >= settings.min_rcond) {
            return Err(RiccatiError::IllConditioned {
                rcond: if rcond.is_finite() { rcond } else { 0.0 },
                residual: f64::NAN,
            });
        }
        // P = E⁻¹ P' E⁻¹ with P' = (rhs[:, :n])ᵀ.
        for j in 0..n {
            for i in 0..n {
                p[(i, j)] = rhs[(j, i)] / (e[i] * e[j]);
            }
        }
    }
    dense::symmetrize(n, p);
    if !dense::all_finite(n, n, p.rb()) {
        return Err(RiccatiError::IllConditioned { rcond, residual: f64::NAN });
    }

    let [sp, ac, r, delta, t, u, w, mut spare] = blocks(small);
    let mut nw = NewtonWork { res: ResidualWork { sp, ac, r }, delta, lyap: LyapunovWork { t, u, w, lu } };
    // The plain residual decides whether to refine only when a threshold asks for it.
    let refine = settings.refine
        && (settings.refine_above == 0.0
            || newton::residual(eq, p.rb(), &mut nw.res, &mut nw.delta, &mut nw.lyap.t) > settings.refine_above);
    let mut refined = false;
    // The refined solution's estimated relative error (see `LOOSE_ERROR`).
    let mut error_estimate = f64::NAN;
    let residual = if refine {
        // Newton steps on the residual evaluated in double-double (the plain one at this level
        // is mostly rounding noise), each kept when it lowers that accurate residual, which is
        // the one reported, each step's operator the closed loop of the rounded double-double
        // S P; more while the error estimate shows no convergence (`REFINE_STEPS`).
        let mut norm = newton::residual_accurate_for_step(eq, p.rb(), &mut nw.res, &mut nw.delta);
        let mut last_step: Option<f64> = None;
        for _ in 0..REFINE_STEPS {
            dense::copy(n, n, p.rb(), &mut spare);
            // A failed Lyapunov solve leaves P (and the closed loop) as they were.
            if newton::step(p, &mut nw, false, counters).is_err() {
                break;
            }
            let step = dense::frobenius(n, n, nw.delta.rb()) / dense::frobenius(n, n, p.rb());
            let after = newton::residual_accurate_for_step(eq, p.rb(), &mut nw.res, &mut nw.delta);
            // A step is kept when it lowers the accurate residual or, after a first one, when it
            // is at most half the one before: at the residual's own rounding level (P of size
            // 1e5 near ρ_min) a step that halves the error can leave the residual higher, and
            // discarding it had left P 6e-11 from the exact solution.
            if !(after < norm || last_step.is_some_and(|last| step <= 0.5 * last)) {
                dense::copy(n, n, spare.rb(), p);
                break;
            }
            last_step = Some(step);
            error_estimate = step * (after / norm);
            norm = after;
            refined = true;
            if error_estimate <= LOOSE_ERROR {
                break;
            }
        }
        // The certificates judge the closed loop as a caller evaluates it, in double.
        newton::closed_loop(eq, p.rb(), &mut nw.res.sp, &mut nw.res.ac);
        norm / newton::scale(eq, p.rb(), &mut nw.delta, &mut nw.lyap.t).max(f64::MIN_POSITIVE)
    } else {
        newton::residual(eq, p.rb(), &mut nw.res, &mut nw.delta, &mut nw.lyap.t)
    };
    if coupling_tol > 0.0 && !(refined && error_estimate <= LOOSE_ERROR && residual <= LOOSE_RESIDUAL) {
        return Ok(None);
    }
    if !(residual <= settings.max_residual) {
        return Err(RiccatiError::IllConditioned { rcond, residual });
    }
    let NewtonWork { res, delta, .. } = &mut nw;
    let ok = accept(n, p.rb(), res.ac.rb(), &mut spare, delta, d1, d3, settings, counters)?;
    let (max_real, lo, hi) = (ok.max_real, ok.lo, ok.hi);
    if !ok.hurwitz {
        return Err(RiccatiError::NoStabilizingSolution {
            cause: Unstable::ClosedLoopNotHurwitz,
            stable,
            order: n,
            min_abs_real,
            tolerance,
        });
    }
    if settings.require_positive_definite && !ok.pd {
        return Err(RiccatiError::NotPositiveDefinite { min_eig: lo, max_eig: hi });
    }
    let path = match (after_warm, refined) {
        (false, false) => SolvePath::Schur,
        (false, true) => SolvePath::SchurRefined,
        (true, false) => SolvePath::WarmFallbackToSchur,
        (true, true) => SolvePath::WarmFallbackToSchurRefined,
    };
    Ok(Some(RiccatiReport {
        residual,
        min_eig_p: lo,
        max_eig_p: hi,
        max_real_closed_loop: max_real,
        qr_sweeps: counters.sweeps,
        newton_steps: counters.newton_steps,
        path,
        rcond,
        imaginary_axis_distance,
    }))
}

/// The coupling (relative to its diagonal neighbours) below which the ordering by shifts
/// deflates a group when a Newton step on the double-double residual follows unconditionally
/// (0 otherwise: the Ahues–Tisseur test alone decides). Zeroing a coupling c perturbs H by c
/// and P by O(c); the step takes that to O(c²). A group's first sweep leaves ≈ 1e-13 … 1e-10,
/// the second (which this saves) ≈ 1e-22. With 1e-8 a random H∞ problem's refined solution
/// ended 13× farther from the 32-digit one than the strict deflation's (4.7e-12 against
/// 3.7e-13); with 1e-9 the orderings by shifts and by swaps agree to 1e-14 on the validation's
/// H∞ and exoskeleton problems (tests/test_riccati.py).
fn coupling_tol(settings: &RiccatiSettings) -> f64 {
    if settings.refine && settings.refine_above == 0.0 {
        LOOSE_COUPLING
    } else {
        0.0
    }
}

const LOOSE_COUPLING: f64 = 1e-9;
/// A solution from the loose deflation stands only when, after the refinement step, the
/// step's estimate of its relative error is at most `LOOSE_ERROR` and its relative residual
/// (double-double) is at the rounding level, ≤ `LOOSE_RESIDUAL`; otherwise it is computed
/// again with the strict deflation. The step Δ solved L(Δ) = −R_before (L the closed loop's
/// Lyapunov operator), so ‖L⁻¹‖ ≳ ‖Δ‖/‖R_before‖ and what is left, ≈ L⁻¹(R_after), is
/// ≈ (‖Δ‖/‖P‖)·‖R_after‖/‖R_before‖ relative. On the validation problems 1.8 % of the
/// exoskeleton's, 5 % of the random H∞ and most of those near ρ_min were computed again when
/// the refinement took at most two steps, each kept only when it lowered the residual; with up
/// to four, and a step kept when it halves the last one, far fewer are (1 of 300 in
/// `tests.rs::loose_deflation_is_confirmed_or_replaced_by_the_strict_one`, against 15).
const LOOSE_ERROR: f64 = 1e-14;
const LOOSE_RESIDUAL: f64 = 1e-16;

/// Refinement steps at most: another only while the last one's error estimate is above
/// [`LOOSE_ERROR`]. From the Schur solution of a rounded S, the first step on the residual of
/// the factored S ([`Factor`]) corrects errors of up to 5e-7 and lands ≈ κe² away, which on
/// ill-conditioned equations can still be far above rounding; with S = B R⁻¹ Bᵀ of
/// κ(R) = 1e12 the Schur solution is up to 1e-2 off, and the steps converge quadratically
/// from there (1e-2, 1e-4, 1e-8, then rounding). Newton steps per `hinf_care` on the H∞
/// validation problems (tests/test_riccati.py, both deflations counted): one on 530 of 550
/// random, 273 of 281 exoskeleton, 141 of 350 near ρ_min (three or four on 48), 104 of 150
/// badly scaled (three on 20).
const REFINE_STEPS: usize = 4;

/// The ordering by shifts ([`schur::deflate_unstable`]) on the Hessenberg form (h, z) of the
/// 2n×2n Hamiltonian, the shifts estimated from its characteristic polynomial. Returns the
/// smallest real part of the n deflated eigenvalues (by the symmetry of the spectrum, its
/// distance from the axis; the stable block's own spectrum is the closed loop's, certified
/// with the solution), or `None` when a step fails or that distance is within `tolerance`:
/// the ordering by swaps then starts again and classifies the failure.
fn order_by_shifts<const MS: usize>(
    n: usize,
    h: &mut MatMut<'_, MS>,
    z: &mut MatMut<'_, MS>,
    tolerance: f64,
    coupling_tol: f64,
    counters: &mut Counters,
) -> Option<f64> {
    let nn = 2 * n;
    let mut coef = [[0.0f64; MS]; MS];
    schur::hessenberg_charpoly(nn, h.rb(), &mut coef);
    let mut groups = [schur::ShiftGroup::default(); MS];
    let len = schur::hamiltonian_shifts(n, coef.get(nn.checked_sub(1)?)?, &mut groups).ok()?;
    let groups = groups.get(..len)?;
    let (rows, min_unstable) = schur::deflate_unstable(nn, h, z, groups, coupling_tol, &mut counters.sweeps).ok()?;
    if rows != n {
        return None;
    }
    (min_unstable > tolerance).then_some(min_unstable)
}

/// The ordering by swaps: the real Schur form of the Hessenberg (h, z) by the QR iteration,
/// its spectrum checked (exactly n eigenvalues in Re < 0, none within `tolerance` of the
/// axis), then the stable ones moved to the top ([`schur::reorder_stable`]). Returns
/// min |Re λ|.
fn order_by_swaps<const MS: usize>(
    n: usize,
    h: &mut MatMut<'_, MS>,
    z: &mut MatMut<'_, MS>,
    tolerance: f64,
    counters: &mut Counters,
) -> Result<f64, RiccatiError> {
    let nn = 2 * n;
    schur::hqr(nn, h, Some(&mut *z), true, &mut counters.sweeps)
        .map_err(|()| RiccatiError::NoConvergence { stage: Stage::HamiltonianQr })?;
    let (mut stable, mut min_abs_real) = (0usize, f64::INFINITY);
    for i in 0..nn {
        let re = h[(i, i)];
        if re < 0.0 {
            stable += 1;
        }
        min_abs_real = running_min(min_abs_real, re.abs());
    }
    let unstable = |cause| RiccatiError::NoStabilizingSolution { cause, stable, order: n, min_abs_real, tolerance };
    if !(min_abs_real > tolerance) {
        return Err(unstable(Unstable::NearImaginaryAxis));
    }
    if stable != n {
        return Err(unstable(Unstable::EigenvalueCount));
    }
    match schur::reorder_stable(nn, h, z) {
        Ok(k) if k == n => {}
        _ => return Err(unstable(Unstable::SwapRejected)),
    }
    for i in 0..nn {
        if (i < n) != (h[(i, i)] < 0.0) {
            return Err(unstable(Unstable::SwapRejected));
        }
    }
    Ok(min_abs_real)
}

/// H = [[A', −S'], [−Q', −A'ᵀ]] with A' = E⁻¹AE, S' = E⁻¹SE⁻¹, Q' = EQE (E = diag(e)).
fn build_hamiltonian<const NS: usize, const MS: usize>(
    n: usize,
    a: MatRef<'_, NS>,
    s: MatRef<'_, NS>,
    q: MatRef<'_, NS>,
    e: &[f64],
    h: &mut MatMut<'_, MS>,
) {
    for j in 0..n {
        for i in 0..n {
            let (ei, ej) = (e[i], e[j]);
            h[(i, j)] = a[(i, j)] * (ej / ei);
            h[(i, n + j)] = -s[(i, j)] / (ei * ej);
            h[(n + i, j)] = -q[(i, j)] * (ei * ej);
            h[(n + i, n + j)] = -a[(j, i)] * (ei / ej);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{ldlt_certificate, lyapunov_certificate, MatRef, Verdict};

    /// The P ≻ 0 verdict of the symmetric 4×4 `p` (rows = columns).
    fn definite(p: [[f64; 4]; 4]) -> Verdict {
        ldlt_certificate(4, MatRef::new(&p))
    }

    #[test]
    fn ldlt_certificate_decides_definiteness_with_a_rounding_margin() {
        let tridiagonal = [[4.0, 2.0, 0.0, 0.0], [2.0, 5.0, 1.0, 0.0], [0.0, 1.0, 6.0, 2.0], [0.0, 0.0, 2.0, 7.0]];
        assert!(definite(tridiagonal) == Verdict::Yes);
        // The Hilbert matrix (λ_min = 9.7e-5 of λ_max = 1.5): definite beyond the margin.
        let hilbert: [[f64; 4]; 4] = core::array::from_fn(|i| core::array::from_fn(|j| 1.0 / (i + j + 1) as f64));
        assert!(definite(hilbert) == Verdict::Yes);
        // One negative eigenvalue of unit size: a definite "no", wherever it sits.
        let mut indefinite = tridiagonal;
        indefinite[2][2] = -6.0;
        assert!(definite(indefinite) == Verdict::No);
        assert!(
            definite([[-1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
                == Verdict::No
        );
        // No positive diagonal entry: "no" before any pivot.
        assert!(definite([[0.0; 4]; 4]) == Verdict::No);
        // Rank one plus 1e-17·I: the second pivot is inside the margin 8nε·max P_ii ≈ 1.4e-14.
        let v = [1.0, 2.0, 3.0, 4.0];
        let nearly_singular: [[f64; 4]; 4] =
            core::array::from_fn(|i| core::array::from_fn(|j| v[i] * v[j] + if i == j { 1e-17 } else { 0.0 }));
        assert!(definite(nearly_singular) == Verdict::Inconclusive);
        // A NaN is never certified.
        let mut nan = tridiagonal;
        (nan[1][3], nan[3][1]) = (f64::NAN, f64::NAN);
        assert!(definite(nan) == Verdict::Inconclusive);
    }

    fn certify(p: [[f64; 2]; 2], f: [[f64; 2]; 2]) -> Verdict {
        lyapunov_certificate(2, MatRef::new(&p), MatRef::new(&f))
    }

    /// Column-major 2×2 from rows.
    fn m(rows: [[f64; 2]; 2]) -> [[f64; 2]; 2] {
        [[rows[0][0], rows[1][0]], [rows[0][1], rows[1][1]]]
    }

    #[test]
    fn lyapunov_certificate_is_sufficient_only() {
        let identity = m([[1.0, 0.0], [0.0, 1.0]]);
        // W = −(Fᵀ + F) = diag(2, 4) ≻ 0: Hurwitz.
        assert!(certify(identity, m([[-1.0, 0.0], [0.0, -2.0]])) == Verdict::Yes);
        // Hurwitz but P = I is no Lyapunov function for it (W = [[2, −10], [−10, 2]]): undecided.
        assert!(certify(identity, m([[-1.0, 10.0], [0.0, -1.0]])) == Verdict::Inconclusive);
        // The same F with a P that is one: P = [[1, 5], [5, 51]] gives W = 2I.
        assert!(certify(m([[1.0, 5.0], [5.0, 51.0]]), m([[-1.0, 10.0], [0.0, -1.0]])) == Verdict::Yes);
        // Unstable: never certified.
        assert!(certify(identity, m([[1.0, 0.0], [0.0, -1.0]])) == Verdict::Inconclusive);
        // An eigenvalue at −1e-17 of a unit-size F: within the rounding margin, undecided.
        assert!(certify(identity, m([[-1e-17, 0.0], [0.0, -1.0]])) == Verdict::Inconclusive);
    }
}
