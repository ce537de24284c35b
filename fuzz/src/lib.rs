//! The contract the `riccati` fuzz target checks, as a library so that the libFuzzer target and
//! the plain random-bytes driver (`src/bin/random.rs`) run the same code.
//!
//! The bytes decode into an order n ∈ {1, …, 6}, solver settings, A, Q, S (built from B, r, ρ,
//! L as the H∞ weight, or given directly, or BBᵀ), an optional warm start, and a choice of
//! entry. Values are mostly "reasonable" (a 16-bit mantissa times 2^±20) with NaN, ±∞, ±0,
//! 1e±300, subnormals and raw bit patterns mixed in. For every input, every entry must return
//! (no panic), and:
//!
//! - invalid settings → `InvalidArgument`, whatever the data;
//! - a NaN/±∞ in A, S or Q (or B, L, r, ρ) → `NonFiniteInput`; `NonFiniteInput` only then;
//! - r ≤ 0 or ρ ≤ 0 (finite) → `InvalidArgument`;
//! - `Ok(P)` ⇒ P finite and symmetric, the reported residual ≤ `max_residual`, the residual
//!   recomputed here ≤ 2·`max_residual`, A − SP Hurwitz (checked with nalgebra's own Schur),
//!   P ≻ 0 when required (nalgebra's symmetric eigenvalues);
//! - the fixed-size entry (`solve`, `solve_warm`) and the dynamic one (`solve_dyn`) give the
//!   same result to the bit (they run the same engine);
//! - `solve_dyn_factored`, given the factors S was formed from, keeps the same contract;
//! - `rho_min`: Ok ⇒ the H∞ equation is solvable at the returned ρ.

use exo_core::riccati::{
    self, hinf_weight, rho_min, solve, solve_dyn, solve_warm, RhoSearch, RiccatiError, RiccatiSettings,
};
use nalgebra::{DMatrix, SMatrix, SymmetricEigen};

/// A cursor over the fuzz input; reads past the end give zeros.
pub struct Bytes<'a> {
    data: &'a [u8],
    pos: usize,
}

impl<'a> Bytes<'a> {
    pub fn new(data: &'a [u8]) -> Self {
        Self { data, pos: 0 }
    }

    pub fn byte(&mut self) -> u8 {
        let b = self.data.get(self.pos).copied().unwrap_or(0);
        self.pos += 1;
        b
    }

    /// One value: mostly m·2^e with a 16-bit m and e in −20..20, sometimes a special.
    pub fn value(&mut self) -> f64 {
        let tag = self.byte();
        match tag {
            0..=239 => {
                let m = i16::from_le_bytes([self.byte(), self.byte()]);
                f64::from(m) / 32768.0 * 2f64.powi(i32::from(tag % 41) - 20)
            }
            240 => f64::NAN,
            241 => f64::INFINITY,
            242 => f64::NEG_INFINITY,
            243 => 0.0,
            244 => -0.0,
            245 => 1e300,
            246 => -1e300,
            247 => 1e-300,
            248 => f64::MIN_POSITIVE / 8.0,
            249 => f64::MAX,
            250 => 1.0,
            251 => -1.0,
            _ => {
                let mut raw = [0u8; 8];
                for b in &mut raw {
                    *b = self.byte();
                }
                f64::from_le_bytes(raw)
            }
        }
    }

    pub fn matrix<const R: usize, const C: usize>(&mut self) -> SMatrix<f64, R, C> {
        SMatrix::from_fn(|_, _| self.value())
    }

    /// A symmetric matrix from its lower triangle.
    pub fn symmetric<const N: usize>(&mut self) -> SMatrix<f64, N, N> {
        let mut m = SMatrix::<f64, N, N>::zeros();
        for j in 0..N {
            for i in j..N {
                let v = self.value();
                m[(i, j)] = v;
                m[(j, i)] = v;
            }
        }
        m
    }
}

fn finite<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> bool {
    m.iter().all(|v| v.is_finite())
}

/// The solver settings chosen by one byte; `None` for a deliberately invalid one.
fn settings(tag: u8) -> (RiccatiSettings, bool) {
    let d = RiccatiSettings::default();
    match tag % 8 {
        0 => (d, true),
        1 => (RiccatiSettings { spectra: false, ..d }, true),
        2 => (RiccatiSettings::care(), true),
        3 => (RiccatiSettings { balance: true, ..d }, true),
        4 => (RiccatiSettings { spectra: false, ..RiccatiSettings::care() }, true),
        5 => (RiccatiSettings { refine: false, max_newton_steps: 1, ..d }, true),
        6 => (RiccatiSettings { warm_tol: 1.5, ..d }, false),
        _ => (RiccatiSettings { max_residual: -1.0, ..d }, false),
    }
}

/// ‖AᵀP + PA + Q − PSP‖_F / max(‖ |Q| + |Aᵀ||P| + |P||A| + |P||S||P| ‖_F, MIN_POSITIVE).
pub fn relative_residual<const N: usize>(
    a: &SMatrix<f64, N, N>,
    (s, s_magnitude): (&SMatrix<f64, N, N>, &SMatrix<f64, N, N>),
    q: &SMatrix<f64, N, N>,
    p: &SMatrix<f64, N, N>,
) -> f64 {
    let r = a.transpose() * p + p * a + q - p * s * p;
    let (aa, pa, sa) = (a.abs(), p.abs(), s_magnitude.abs());
    let scale = q.abs() + aa.transpose() * pa + pa * aa + pa * sa * pa;
    r.norm() / scale.norm().max(f64::MIN_POSITIVE)
}

/// The binary exponent of max |m_ij|; `None` for m = 0.
fn exponent<const N: usize>(m: &SMatrix<f64, N, N>) -> Option<i32> {
    let big = m.abs().max();
    (big > 0.0).then(|| big.log2().floor() as i32)
}

/// x·2^k, exactly while the result is a normal number (four factors: 2^k alone may overflow).
fn times_pow2(x: f64, k: i32) -> f64 {
    let quarter = 2f64.powi(k / 4);
    x * quarter * quarter * quarter * 2f64.powi(k - 3 * (k / 4))
}

/// The same equation and solution in a frame where their entries are of order one:
/// (A, S, Q, P) → (2^ka A, 2^(ka−kb) S, 2^(ka+kb) Q, 2^kb P) maps solutions to solutions and
/// the closed loop A − SP to 2^ka (A − SP), exactly (powers of two), so every verdict below is
/// the verdict on the caller's data. Without it, data near 1e-300 make the checks' own sums of
/// squares and products underflow (regressions/riccati-tiny-data-residual-underflow: a
/// recomputed residual of 0/0 and a closed loop evaluated to no correct digit).
fn unit_frame<const N: usize>(
    a: &SMatrix<f64, N, N>,
    (s, s_magnitude): (&SMatrix<f64, N, N>, &SMatrix<f64, N, N>),
    q: &SMatrix<f64, N, N>,
    p: &SMatrix<f64, N, N>,
) -> [SMatrix<f64, N, N>; 5] {
    // The Hamiltonian [[A, −S], [−Q, −Aᵀ]] to unit size: S balanced against Q, then the larger
    // of ‖A‖ and √(‖S‖‖Q‖) to one (with S or Q zero, the other one to one).
    let (ea, es, eq) = (exponent(a), exponent(s), exponent(q));
    let (ka, kb) = match (ea, es, eq) {
        (ea, Some(es), Some(eq)) => (-ea.unwrap_or(i32::MIN).max((es + eq) / 2), (es - eq) / 2),
        (ea, Some(es), None) => (-ea.unwrap_or(0), es - ea.unwrap_or(0)),
        (ea, None, Some(eq)) => (-ea.unwrap_or(0), ea.unwrap_or(0) - eq),
        (ea, None, None) => (-ea.unwrap_or(0), 0),
    };
    let scaled = |m: &SMatrix<f64, N, N>, k: i32| m.map(|v| times_pow2(v, k));
    [scaled(a, ka), scaled(s, ka - kb), scaled(s_magnitude, ka - kb), scaled(q, ka + kb), scaled(p, kb)]
}

/// The checks on one `Ok(P)`. `factored`: S is not the data but the rounding of a product of
/// factors whose terms have the componentwise size given (|B||R⁻¹||B|ᵀ for B R⁻¹ Bᵀ): P solves
/// the factors' equation, so the residual recomputed with S is relative to that size, and only
/// where S is rounded to ε at all — a subnormal entry is not (fuzzing:
/// regressions/riccati-factored-subnormal-weight, S = 6e-321 from (2/r) = 1.1e-308 times
/// b² = 5.4e-13, rounded 5e-5 off).
fn check_solution<const N: usize>(
    a: &SMatrix<f64, N, N>,
    (s, factored): (&SMatrix<f64, N, N>, Option<&SMatrix<f64, N, N>>),
    q: &SMatrix<f64, N, N>,
    p: &SMatrix<f64, N, N>,
    report: &riccati::RiccatiReport,
    settings: &RiccatiSettings,
) {
    assert!(finite(p), "Ok with a non-finite P: {p:?}");
    let s_rounded_to_eps = factored.is_none() || !s.iter().any(|v| v.is_subnormal());
    let [a, s, s_magnitude, q, p] = &unit_frame(a, (s, factored.unwrap_or(s)), q, p);
    let f = a - s * p;
    if std::env::var_os("EXO_FUZZ_EXPLAIN").is_some() {
        eprintln!("A = {a}S = {s}Q = {q}P = {p}report = {report:?}\nsettings = {settings:?}\nA - SP = {f}");
    }
    let pmax = p.abs().max();
    assert!((p - p.transpose()).abs().max() <= 1e-12 * pmax, "P not symmetric: {p:?}");
    assert!(report.residual <= settings.max_residual, "reported residual {} > max", report.residual);
    let residual = relative_residual(a, (s, s_magnitude), q, p);
    if residual.is_finite() && s_rounded_to_eps {
        assert!(
            residual <= 2.0 * settings.max_residual + 1e-13,
            "recomputed residual {residual:e} (report {:e})",
            report.residual
        );
    }
    if finite(&f) {
        let f = DMatrix::from_column_slice(N, N, f.as_slice());
        if let Some(schur) = nalgebra::Schur::try_new(f.clone(), f64::EPSILON, 100_000) {
            let rightmost = schur.complex_eigenvalues().iter().map(|z| z.re).fold(f64::NEG_INFINITY, f64::max);
            let norm = f.norm();
            let tolerance = eigenvalue_uncertainty(&f, rightmost, norm);
            assert!(
                rightmost <= tolerance,
                "A - SP not Hurwitz: max Re = {rightmost:e} (norm {norm:e}, uncertainty {tolerance:e})"
            );
        }
    }
    if settings.require_positive_definite && pmax > 0.0 {
        // Scaled to unit size first: with entries near or below f64::MIN_POSITIVE (fuzzing found
        // ‖P‖ = 1.7e-306, regressions/riccati-pd-underflow) the eigensolver's own products
        // underflow and its eigenvalues lose all relative accuracy (−6e-312 for a P whose
        // scaled spectrum is positive). Dividing by max |P_ij| costs at most ε per entry.
        let sym = (p + p.transpose()) * (0.5 / pmax);
        let eig = SymmetricEigen::new(DMatrix::from_column_slice(N, N, sym.as_slice())).eigenvalues;
        let (lo, hi) = eig.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), v| (lo.min(*v), hi.max(v.abs())));
        assert!(lo >= -1e-12 * hi, "P not positive definite: eigenvalues {eig:?}");
    }
}

/// How far right of the true one the computed rightmost eigenvalue of F may sit. nalgebra's
/// Schur form is backward stable: its eigenvalues are exact for F + E with ‖E‖ a modest multiple
/// of ε‖F‖, and an eigenvalue of an m-fold (nearly defective) cluster moves by up to
/// ≈ (‖E‖‖F‖^(m−1))^(1/m) under such an E. The sensitivity is measured, not guessed: the spread
/// of the rightmost real part over four fixed perturbations with ‖E‖_F ≤ 1e3·ε‖F‖ (more than
/// the backward error), doubled; at least 1e-7‖F‖. Fuzzing found three such closed loops, all
/// lower triangular with negative diagonals (so Hurwitz) and couplings of order ‖F‖ below it
/// (the three inputs in fuzz/regressions): nalgebra put their rightmost eigenvalue at +7.2e-9,
/// +7.3e-7 and +4.6e-6.
fn eigenvalue_uncertainty(f: &DMatrix<f64>, rightmost_re: f64, norm: f64) -> f64 {
    let n = f.nrows();
    let eta = 1e3 * f64::EPSILON * norm / n as f64;
    let spread = (0..4usize)
        .filter_map(|k| {
            // Entries in {−1, −½, 0, ½, 1}·η: ‖E‖_F ≤ n η.
            let e = DMatrix::from_fn(n, n, |i, j| eta * (((i * 31 + j * 17 + k * 7) % 5) as f64 - 2.0) / 2.0);
            let schur = nalgebra::Schur::try_new(f + e, f64::EPSILON, 100_000)?;
            let moved = schur.complex_eigenvalues().iter().map(|z| z.re).fold(f64::NEG_INFINITY, f64::max);
            Some((moved - rightmost_re).abs())
        })
        .fold(0.0, f64::max);
    (1e-7 * norm).max(2.0 * spread)
}

/// `solve_dyn_factored` with the factors S was formed from — [B, L] with the weights 2/r and
/// −ρ⁻² (the H∞ weight), or B with unit weights (BBᵀ) — under the contract of [`solve`] (its
/// refinement may land elsewhere than the rounded S's, so only the contract is compared).
fn check_factored<const N: usize>(
    a: &SMatrix<f64, N, N>,
    s: &SMatrix<f64, N, N>,
    q: &SMatrix<f64, N, N>,
    b: &SMatrix<f64, N, 2>,
    (hinf, r, rho, l): (bool, f64, f64, &SMatrix<f64, N, N>),
    warm: Option<&[f64]>,
    settings: &RiccatiSettings,
) {
    let mut columns = b.as_slice().to_vec();
    let mut weights = vec![1.0; 2];
    if hinf {
        columns.extend_from_slice(l.as_slice());
        weights = vec![2.0 / r; 2];
        weights.extend([-1.0 / (rho * rho); N]);
    }
    let factor =
        riccati::WeightFactor { columns: &columns, weights: riccati::FactorWeights::Diagonal(&weights), shift: 0.0 };
    let mut p = [0.0f64; 36];
    let result =
        riccati::solve_dyn_factored(N, a.as_slice(), s.as_slice(), q.as_slice(), Some(&factor), warm, &mut p, settings);
    let factor_finite = columns.iter().chain(&weights).all(|v| v.is_finite());
    let data_finite = finite(a) && finite(s) && finite(q) && factor_finite;
    match result {
        Ok(report) => {
            assert!(data_finite, "factored: Ok for non-finite data");
            let p = SMatrix::<f64, N, N>::from_column_slice(&p[..N * N]);
            let magnitude = SMatrix::<f64, N, N>::from_fn(|i, j| {
                columns.chunks_exact(N).zip(&weights).map(|(g, w)| (w * g[i] * g[j]).abs()).sum()
            });
            check_solution(a, (s, Some(&magnitude)), q, &p, &report, settings);
        }
        Err(RiccatiError::NonFiniteInput) => assert!(!data_finite, "factored: NonFiniteInput for finite data"),
        Err(RiccatiError::InvalidArgument { what }) => panic!("factored: InvalidArgument ({what}) for valid input"),
        Err(_) => assert!(data_finite, "factored: an error other than NonFiniteInput for non-finite data"),
    }
}

/// `care_weight_dyn` (S = B R⁻¹ Bᵀ, R⁻¹ to double-double) and `solve_dyn_factored` with B and
/// that R⁻¹ as the factor, under the contract of [`solve`]. A refused R must be numerically
/// singular, or have an inverse outside the range of double.
fn check_care<const N: usize>(
    a: &SMatrix<f64, N, N>,
    q: &SMatrix<f64, N, N>,
    b: &SMatrix<f64, N, 2>,
    r: &SMatrix<f64, 2, 2>,
    warm: Option<&[f64]>,
    settings: &RiccatiSettings,
) {
    // `care_weight_dyn` forms S in double: with entries of B and R more than 1e100 apart, products
    // of them under- or overflow (B = [1e300, 1e-300], R⁻¹ = [[0, 1e-300], [1e-300, 0]]: one term
    // of S underflowed, and S came out halved until such data were refused). The contract
    // below has no exact S to compare with, so such data are not checked here.
    let magnitudes = b.iter().chain(r.iter()).filter(|v| **v != 0.0).map(|v| v.abs());
    let (smallest, largest) = magnitudes.fold((f64::INFINITY, 0.0f64), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if largest > 1e100 * smallest {
        return;
    }
    let (mut s, mut inverse, mut low) = ([0.0f64; 36], [0.0f64; 4], [0.0f64; 4]);
    let weight = riccati::care_weight_dyn(N, 2, b.as_slice(), r.as_slice(), &mut s, &mut inverse, &mut low);
    let inputs_finite = finite(b) && finite(r);
    match weight {
        Ok(()) => assert!(inputs_finite, "care_weight_dyn: Ok for non-finite B or R"),
        Err(RiccatiError::NonFiniteInput) => {
            return assert!(!inputs_finite, "care_weight_dyn: NonFiniteInput for finite data")
        }
        Err(RiccatiError::InvalidArgument { what }) => {
            let eig = SymmetricEigen::new(*r).eigenvalues.abs();
            let (lo, hi) = (eig.min(), eig.max());
            let out_of_range = eig.iter().any(|v| !v.is_finite()) || lo <= 1e-300 || hi >= 1e300;
            // S = B R⁻¹ Bᵀ overflows: up to ‖B‖² ‖R⁻¹‖ (with a margin for the estimate).
            let big_b = b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let overflows = what.contains("overflows") && big_b * big_b / lo >= 1e300;
            let refusable = out_of_range || lo <= 1e-13 * hi || overflows;
            return assert!(inputs_finite && refusable, "care_weight_dyn: {what} for R with |eigenvalues| {eig:?}");
        }
        Err(e) => panic!("care_weight_dyn returned {e:?}"),
    }
    let s = SMatrix::<f64, N, N>::from_column_slice(&s[..N * N]);
    let weights = riccati::FactorWeights::Symmetric { k: 2, values: &inverse, low: &low };
    let factor = riccati::WeightFactor { columns: b.as_slice(), weights, shift: 0.0 };
    let mut p = [0.0f64; 36];
    let result =
        riccati::solve_dyn_factored(N, a.as_slice(), s.as_slice(), q.as_slice(), Some(&factor), warm, &mut p, settings);
    let data_finite = finite(a) && finite(&s) && finite(q) && inverse.iter().chain(&low).all(|v| v.is_finite());
    match result {
        Ok(report) => {
            assert!(data_finite, "care: Ok for non-finite data");
            let p = SMatrix::<f64, N, N>::from_column_slice(&p[..N * N]);
            // S = B R⁻¹ Bᵀ can cancel far below |B||R⁻¹||B|ᵀ (R nearly singular): its rounding
            // to double is ε of the latter, and P solves the data's equation, not the rounded one
            // (`check_solution`).
            let inverse = SMatrix::<f64, 2, 2>::from_column_slice(&inverse);
            let magnitude = b.abs() * inverse.abs() * b.abs().transpose();
            check_solution(a, (&s, Some(&magnitude)), q, &p, &report, settings);
        }
        Err(RiccatiError::NonFiniteInput) => assert!(!data_finite, "care: NonFiniteInput for finite data"),
        Err(RiccatiError::InvalidArgument { what }) => panic!("care: InvalidArgument ({what}) for valid input"),
        Err(_) => assert!(data_finite, "care: an error other than NonFiniteInput for non-finite data"),
    }
}

/// Whether `hinf_weight` may refuse finite (B, r, ρ, L) with `InvalidArgument`: r or ρ not > 0,
/// 2/r or 1/ρ² out of the double range ...
fn weight_scalars_refused(r: f64, rho: f64) -> bool {
    r <= 0.0 || rho <= 0.0 || !(2.0 / r).is_finite() || rho * rho < f64::MIN_POSITIVE
}

/// ... or a product of the weight's formation (2/r)·b_i·b_j, ρ⁻²·l_i·l_j over- or underflowing:
/// S near the top of the range, or a nonzero factor (2/r)·b_i, ρ⁻²·l_i below the normal range.
fn weight_products_refusable<const N: usize>(b: &SMatrix<f64, N, 2>, r: f64, rho: f64, l: &SMatrix<f64, N, N>) -> bool {
    let (wb, wl) = (2.0 / r, 1.0 / (rho * rho));
    let big = |w: f64, m: &[f64]| m.iter().any(|&x| m.iter().any(|&y| (w * x * y).abs() >= 1e300 / m.len() as f64));
    let low = |w: f64, m: &[f64]| m.iter().any(|&x| x != 0.0 && (w * x).abs() < f64::MIN_POSITIVE);
    big(wb, b.as_slice()) || big(wl, l.as_slice()) || low(wb, b.as_slice()) || low(wl, l.as_slice())
}

/// Runs every entry on the data of order N and checks the contract.
fn run<const N: usize>(bytes: &mut Bytes<'_>) {
    let (settings, valid) = settings(bytes.byte());
    let shape = bytes.byte();
    let a: SMatrix<f64, N, N> = bytes.matrix();
    let q: SMatrix<f64, N, N> = if shape & 1 == 0 {
        let c: SMatrix<f64, N, N> = bytes.matrix();
        c.transpose() * c
    } else {
        bytes.symmetric()
    };
    // S: the H∞ weight of (B, r, ρ, L), a given symmetric matrix, or BBᵀ.
    let b: SMatrix<f64, N, 2> = bytes.matrix();
    let (r, rho) = (bytes.value(), bytes.value());
    let l = SMatrix::<f64, N, N>::identity() * bytes.value();
    let weight_kind = (shape >> 1) % 3;
    let hinf = weight_kind == 0;
    let s: SMatrix<f64, N, N> = match weight_kind {
        0 => match hinf_weight(&b, r, rho, &l) {
            Ok(s) => s,
            Err(e) => {
                let inputs_finite = finite(&b) && finite(&l) && r.is_finite() && rho.is_finite();
                match e {
                    RiccatiError::NonFiniteInput => assert!(!inputs_finite, "NonFiniteInput from finite B, r, rho, L"),
                    RiccatiError::InvalidArgument { .. } => {
                        // r and ρ are checked first, then B and L.
                        let refusable = weight_scalars_refused(r, rho)
                            || (inputs_finite && weight_products_refusable(&b, r, rho, &l));
                        assert!(r.is_finite() && rho.is_finite() && refusable, "{e:?} for r = {r}, rho = {rho}")
                    }
                    other => panic!("hinf_weight returned {other:?}"),
                }
                let direct = riccati::solve_hinf(&a, &b, &q, r, rho, &l, None, &settings);
                if valid {
                    assert_eq!(direct.err(), Some(e), "solve_hinf and hinf_weight disagree");
                }
                return;
            }
        },
        1 => bytes.symmetric(),
        _ => b * b.transpose(),
    };
    let warm: Option<SMatrix<f64, N, N>> = match bytes.byte() % 3 {
        0 => None,
        1 => Some(bytes.symmetric()),
        _ => solve(&a, &s, &q, &settings).ok().map(|sol| sol.p),
    };
    let data_finite = finite(&a) && finite(&s) && finite(&q);

    let fixed = match &warm {
        None => solve(&a, &s, &q, &settings),
        Some(p0) => solve_warm(&a, &s, &q, p0, &settings),
    };
    // The dynamic entry on the same data must agree to the bit.
    let mut p_dyn = [0.0f64; 36];
    let warm_slice = warm.as_ref().map(|w| w.as_slice().to_vec());
    let dynamic = solve_dyn(N, a.as_slice(), s.as_slice(), q.as_slice(), warm_slice.as_deref(), &mut p_dyn, &settings);
    match (&fixed, &dynamic) {
        (Ok(sol), Ok(report)) => {
            assert_eq!(format!("{:?}", sol.report), format!("{report:?}"), "fixed and dynamic reports differ");
            for (x, y) in sol.p.as_slice().iter().zip(&p_dyn[..N * N]) {
                assert_eq!(x.to_bits(), y.to_bits(), "fixed and dynamic P differ");
            }
        }
        (Err(e1), Err(e2)) => assert_eq!(format!("{e1:?}"), format!("{e2:?}"), "fixed and dynamic errors differ"),
        (x, y) => panic!("fixed {x:?} but dynamic {y:?}"),
    }

    match fixed {
        Ok(sol) => {
            assert!(valid && data_finite, "Ok for invalid settings or non-finite data");
            check_solution(&a, (&s, None), &q, &sol.p, &sol.report, &settings);
        }
        Err(RiccatiError::InvalidArgument { what }) => assert!(!valid, "InvalidArgument ({what}) for valid settings"),
        Err(RiccatiError::NonFiniteInput) => {
            assert!(valid && !data_finite, "NonFiniteInput for finite data (or before the settings check)")
        }
        Err(e) => assert!(valid && data_finite, "{e:?} for invalid settings or non-finite data"),
    }
    if !valid {
        return;
    }
    if weight_kind != 1 {
        check_factored(&a, &s, &q, &b, (hinf, r, rho, &l), warm_slice.as_deref(), &settings);
    }
    if weight_kind == 2 {
        check_care(&a, &q, &b, &bytes.symmetric(), warm_slice.as_deref(), &settings);
    }
    // The H∞ entry: same as hinf_weight + solve; r, ρ checked first.
    if hinf {
        let direct = riccati::solve_hinf(&a, &b, &q, r, rho, &l, warm.as_ref(), &settings);
        assert_eq!(format!("{direct:?}"), format!("{fixed:?}"), "solve_hinf differs from hinf_weight + solve");
        // ρ_min on a tenth of the inputs (a bisection: tens of solves).
        if bytes.byte() < 26 {
            let search = RhoSearch { max_expansions: 24, max_bisections: 30, ..RhoSearch::default() };
            match rho_min(&a, &b, &q, r, &l, &settings, &search) {
                Ok(found) => {
                    assert!(found.rho > 0.0 && found.rho.is_finite() && found.lower < found.upper, "{found:?}");
                    let at = riccati::solve_hinf(&a, &b, &q, r, found.rho, &l, None, &settings);
                    assert!(at.is_ok(), "rho_min returned {found:?} but the solve there gives {at:?}");
                }
                Err(RiccatiError::NonFiniteInput) => assert!(!data_finite, "rho_min: NonFiniteInput for finite data"),
                Err(RiccatiError::InvalidArgument { what }) => {
                    // Legitimate for a bad r, or where the weight is refused at either end of
                    // the range of ρ the search may try (S overflows as ρ → 0; ρ⁻²L may
                    // underflow as ρ grows).
                    let ends = [-1, 1].map(|sign| 2f64.powi(sign * search.max_expansions as i32));
                    assert!(
                        weight_scalars_refused(r, 1.0) || ends.iter().any(|&rho| hinf_weight(&b, r, rho, &l).is_err()),
                        "rho_min: InvalidArgument {what} for r = {r}"
                    )
                }
                Err(_) => {}
            }
        }
    }
}

/// One fuzz input: must not panic (a panic is the failure libFuzzer reports).
pub fn check(data: &[u8]) {
    let mut bytes = Bytes::new(data);
    match bytes.byte() % 6 {
        0 => run::<1>(&mut bytes),
        1 => run::<2>(&mut bytes),
        2 => run::<3>(&mut bytes),
        3 => run::<4>(&mut bytes),
        4 => run::<5>(&mut bytes),
        _ => run::<6>(&mut bytes),
    }
}
