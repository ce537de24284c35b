//! Unit tests of the Riccati kernels and solver.

use nalgebra::{Complex, SMatrix};

use super::dense::{self, MatMut, MatRef};
use super::lyapunov::{KroneckerLu, LyapunovWork};
use super::newton::{self, Counters, Equation, NewtonWork, ResidualWork};
use super::*;
use crate::types::{Mat4, Vec2, Vec4};
use crate::{ExoParams, Exoskeleton};

/// Deterministic pseudo-random numbers in [−1, 1).
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    fn matrix<const R: usize, const C: usize>(&mut self, scale: f64) -> SMatrix<f64, R, C> {
        SMatrix::from_fn(|_, _| scale * self.next())
    }

    fn symmetric<const N: usize>(&mut self, scale: f64) -> SMatrix<f64, N, N> {
        let m: SMatrix<f64, N, N> = self.matrix(scale);
        (m + m.transpose()) * 0.5
    }
}

fn ok<T, E: core::fmt::Debug>(r: Result<T, E>) -> T {
    match r {
        Ok(v) => v,
        Err(e) => unreachable!("unexpected error {e:?}"),
    }
}

/// Schur form of `h` (n = the const size): returns (T, Z, sweeps).
fn schur_of<const M: usize>(h: &SMatrix<f64, M, M>) -> (SMatrix<f64, M, M>, SMatrix<f64, M, M>) {
    let mut t = *h;
    let mut z = SMatrix::<f64, M, M>::zeros();
    {
        let mut tm = MatMut::new(&mut t.data.0);
        let mut zm = MatMut::new(&mut z.data.0);
        schur::hessenberg(M, &mut tm, Some(&mut zm));
        let mut sweeps = 0;
        ok(schur::hqr(M, &mut tm, Some(&mut zm), true, &mut sweeps));
    }
    (t, z)
}

/// Checks T is quasi-triangular with standardized 2×2 blocks; returns its eigenvalues.
fn quasi_triangular_eigenvalues<const M: usize>(t: &SMatrix<f64, M, M>) -> Vec<Complex<f64>> {
    let mut out = Vec::new();
    let mut k = 0;
    while k < M {
        for i in k + 2..M {
            assert_eq!(t[(i, k)], 0.0, "T[{i},{k}] below the subdiagonal");
        }
        if k + 1 < M && t[(k + 1, k)] != 0.0 {
            if k + 2 < M {
                assert_eq!(t[(k + 2, k + 1)], 0.0, "two consecutive subdiagonals at {k}");
            }
            let (a, b, c, d) = (t[(k, k)], t[(k, k + 1)], t[(k + 1, k)], t[(k + 1, k + 1)]);
            assert_eq!(a, d, "2x2 block at {k} not standardized");
            assert!(b * c < 0.0, "2x2 block at {k} has real eigenvalues");
            let im = (b.abs()).sqrt() * (c.abs()).sqrt();
            out.push(Complex::new(a, im));
            out.push(Complex::new(a, -im));
            k += 2;
        } else {
            out.push(Complex::new(t[(k, k)], 0.0));
            k += 1;
        }
    }
    out
}

fn cdist(x: &Complex<f64>, y: &Complex<f64>) -> f64 {
    (x.re - y.re).hypot(x.im - y.im)
}

/// Max over `ours` of the distance to the nearest unused eigenvalue in `reference`.
fn eigen_distance(ours: &[Complex<f64>], reference: &[Complex<f64>]) -> f64 {
    let mut used = vec![false; reference.len()];
    let mut worst = 0.0f64;
    for e in ours {
        let mut best = (f64::INFINITY, 0);
        for (j, r) in reference.iter().enumerate() {
            if !used[j] && cdist(e, r) < best.0 {
                best = (cdist(e, r), j);
            }
        }
        used[best.1] = true;
        worst = worst.max(best.0);
    }
    worst
}

fn check_schur<const M: usize>(h: &SMatrix<f64, M, M>, t: &SMatrix<f64, M, M>, z: &SMatrix<f64, M, M>) {
    let orth = (z.transpose() * z - SMatrix::<f64, M, M>::identity()).abs().max();
    assert!(orth <= 1e-14, "Z not orthogonal: {orth:e}");
    let back = (z.transpose() * h * z - t).norm() / h.norm();
    assert!(back <= 1e-14, "ZᵀHZ ≠ T: {back:e}");
}

#[test]
fn lanv2_standardizes_and_reconstructs() {
    let mut rng = Lcg(7);
    for _ in 0..2000 {
        let (a, b, c, d) = (rng.next(), rng.next(), rng.next(), rng.next());
        let r = schur::lanv2(a, b, c, d);
        let rot = SMatrix::<f64, 2, 2>::new(r.cs, -r.sn, r.sn, r.cs);
        let std = SMatrix::<f64, 2, 2>::new(r.a, r.b, r.c, r.d);
        let orig = SMatrix::<f64, 2, 2>::new(a, b, c, d);
        assert!((rot * std * rot.transpose() - orig).norm() < 1e-15 * 4.0);
        assert!(r.c == 0.0 || (r.a == r.d && r.b * r.c < 0.0));
    }
}

#[test]
fn schur_form_of_random_matrices_and_hamiltonians() {
    let mut rng = Lcg(11);
    for trial in 0..300 {
        let scale = [1.0, 1e-3, 1e3, 1e6][trial % 4];
        let h: SMatrix<f64, 8, 8> = rng.matrix(scale);
        let (t, z) = schur_of(&h);
        check_schur(&h, &t, &z);
        let ours = quasi_triangular_eigenvalues(&t);
        let reference: Vec<_> = h.complex_eigenvalues().iter().copied().collect();
        let d = eigen_distance(&ours, &reference);
        assert!(d <= 1e-9 * h.norm(), "eigenvalues moved by {d:e}");
        // Eigenvalues preserved: trace and the sum of squares.
        let tr: f64 = ours.iter().map(|e| e.re).sum();
        assert!((tr - h.trace()).abs() <= 1e-13 * h.norm());
    }
    // Hamiltonians of random Riccati data (the solver's actual input).
    for _ in 0..300 {
        let a: SMatrix<f64, 4, 4> = rng.matrix(10.0);
        let s = rng.symmetric::<4>(5.0);
        let q = rng.symmetric::<4>(3.0);
        let mut h = SMatrix::<f64, 8, 8>::zeros();
        h.fixed_view_mut::<4, 4>(0, 0).copy_from(&a);
        h.fixed_view_mut::<4, 4>(0, 4).copy_from(&(-s));
        h.fixed_view_mut::<4, 4>(4, 0).copy_from(&(-q));
        h.fixed_view_mut::<4, 4>(4, 4).copy_from(&(-a.transpose()));
        let (t, z) = schur_of(&h);
        check_schur(&h, &t, &z);
        let ours = quasi_triangular_eigenvalues(&t);
        // Hamiltonian spectrum is symmetric about the imaginary axis.
        let mirrored: Vec<_> = ours.iter().map(|e| Complex::new(-e.re, e.im)).collect();
        assert!(eigen_distance(&ours, &mirrored) <= 1e-8 * h.norm());
    }
    // Odd sizes and already-triangular / zero inputs.
    let h5: SMatrix<f64, 5, 5> = rng.matrix(1.0);
    let (t, z) = schur_of(&h5);
    check_schur(&h5, &t, &z);
    let zero = SMatrix::<f64, 6, 6>::zeros();
    let (t, _) = schur_of(&zero);
    assert_eq!(t, zero);
    let upper = SMatrix::<f64, 5, 5>::from_fn(|i, j| if i <= j { (i + 2 * j) as f64 } else { 0.0 });
    let (t, z) = schur_of(&upper);
    check_schur(&upper, &t, &z);
}

/// A matrix with the given eigenvalues (real ones and pairs a ± bi), by a random similarity.
fn with_spectrum<const M: usize>(rng: &mut Lcg, blocks: &[(f64, f64)]) -> SMatrix<f64, M, M> {
    let mut d = SMatrix::<f64, M, M>::zeros();
    let mut k = 0;
    for &(re, im) in blocks {
        if im == 0.0 {
            d[(k, k)] = re;
            k += 1;
        } else {
            d[(k, k)] = re;
            d[(k + 1, k + 1)] = re;
            d[(k, k + 1)] = im;
            d[(k + 1, k)] = -im;
            k += 2;
        }
    }
    assert_eq!(k, M);
    let v: SMatrix<f64, M, M> = SMatrix::identity() + rng.matrix::<M, M>(0.4);
    let Some(vi) = v.try_inverse() else { unreachable!("singular similarity") };
    v * d * vi
}

#[test]
fn reordering_moves_the_known_stable_eigenvalues_first() {
    let mut rng = Lcg(23);
    let spectra: [&[(f64, f64)]; 5] = [
        &[(3.0, 0.0), (-1.0, 0.0), (2.0, 1.0), (-2.0, 1.0), (0.5, 0.0), (-0.25, 0.0)],
        &[(1.0, 2.0), (2.0, 3.0), (-1.0, 2.0), (-2.0, 3.0)],
        &[(5.0, 0.0), (4.0, 0.0), (3.0, 0.0), (-3.0, 0.0), (-4.0, 0.0), (-5.0, 0.0), (1.0, 1.0)],
        &[(0.1, 5.0), (-0.1, 5.0), (7.0, 0.0), (-7.0, 0.0)],
        &[(2.0, 0.5), (-2.0, 0.5), (1.0, 0.0), (-1.0, 0.0), (-3.0, 0.0), (3.0, 0.0)],
    ];
    for round in 0..40 {
        let spec = spectra[round % spectra.len()];
        let count: usize = spec.iter().map(|&(_, im)| if im == 0.0 { 1 } else { 2 }).sum();
        if count == 8 {
            run_reorder::<8>(&mut rng, spec);
        } else if count == 10 {
            run_reorder::<10>(&mut rng, spec);
        } else {
            run_reorder::<6>(&mut rng, spec);
        }
    }
}

fn run_reorder<const M: usize>(rng: &mut Lcg, spec: &[(f64, f64)]) {
    let h = with_spectrum::<M>(rng, spec);
    let (mut t, mut z) = schur_of(&h);
    let stable_expected: usize = spec.iter().filter(|b| b.0 < 0.0).map(|b| if b.1 == 0.0 { 1 } else { 2 }).sum();
    {
        let mut tm = MatMut::new(&mut t.data.0);
        let mut zm = MatMut::new(&mut z.data.0);
        let k = ok(schur::reorder_stable(M, &mut tm, &mut zm));
        assert_eq!(k, stable_expected);
    }
    check_schur(&h, &t, &z);
    let ours = quasi_triangular_eigenvalues(&t);
    let mut expected: Vec<Complex<f64>> = Vec::new();
    for &(re, im) in spec {
        expected.push(Complex::new(re, im));
        if im != 0.0 {
            expected.push(Complex::new(re, -im));
        }
    }
    for (i, e) in ours.iter().enumerate() {
        assert_eq!(e.re < 0.0, i < stable_expected, "eigenvalue {i} = {e} on the wrong side");
    }
    let d = eigen_distance(&ours, &expected);
    assert!(d < 1e-10, "eigenvalues moved by {d:e}");
}

fn lyapunov_case<const M: usize>(rng: &mut Lcg, trial: usize) {
    // A stable F: negative definite symmetric part plus a skew part (non-normal for trial > 0).
    let g: SMatrix<f64, M, M> = rng.matrix(1.5);
    let k: SMatrix<f64, M, M> = rng.matrix(3.0 * (trial % 4) as f64);
    let f = -(g * g.transpose()) - SMatrix::<f64, M, M>::identity() * 0.1 + (k - k.transpose());
    let c = rng.symmetric::<M>(2.0);
    let mut x = SMatrix::<f64, M, M>::zeros();
    let mut t = SMatrix::<f64, M, M>::zeros();
    let mut u = SMatrix::<f64, M, M>::zeros();
    let mut w = SMatrix::<f64, M, M>::zeros();
    let mut work = lyapunov::LyapunovWork {
        t: MatMut::new(&mut t.data.0),
        u: MatMut::new(&mut u.data.0),
        w: MatMut::new(&mut w.data.0),
        lu: &mut lyapunov::KroneckerLu::new(),
    };
    let (f_ref, c_ref) = (MatRef::new(&f.data.0), MatRef::new(&c.data.0));
    assert!(!lyapunov::resolve(c_ref, &mut MatMut::new(&mut x.data.0), &mut work), "nothing factorized yet");
    let info = ok(lyapunov::solve(M, f_ref, c_ref, &mut MatMut::new(&mut x.data.0), &mut work));
    let res = (f.transpose() * x + x * f - c).norm() / (2.0 * f.norm() * x.norm() + c.norm());
    assert!(res < 1e-15 * M as f64, "Lyapunov residual {res:e} at n = {M}");
    assert_eq!(x, x.transpose());
    // Kronecker form up to n = 4, Bartels–Stewart (with QR sweeps) above.
    assert_eq!(info.sweeps == 0, M <= lyapunov::KRONECKER_MAX_ORDER);
    // A second right-hand side through the kept factorization (the chord step's solve): the
    // same bits as a fresh solve, since it replays the elimination; none to reuse above n = 4.
    let c2 = rng.symmetric::<M>(2.0);
    let mut again = SMatrix::<f64, M, M>::zeros();
    let reused = lyapunov::resolve(MatRef::new(&c2.data.0), &mut MatMut::new(&mut again.data.0), &mut work);
    assert_eq!(reused, M <= lyapunov::KRONECKER_MAX_ORDER);
    if reused {
        let mut fresh = SMatrix::<f64, M, M>::zeros();
        ok(lyapunov::solve(M, f_ref, MatRef::new(&c2.data.0), &mut MatMut::new(&mut fresh.data.0), &mut work));
        assert!(again.iter().zip(fresh.iter()).all(|(a, b)| a.to_bits() == b.to_bits()), "n = {M}");
    }
}

#[test]
fn lyapunov_solver_residual() {
    let mut rng = Lcg(31);
    for trial in 0..300 {
        lyapunov_case::<2>(&mut rng, trial);
        lyapunov_case::<4>(&mut rng, trial);
        lyapunov_case::<5>(&mut rng, trial);
        lyapunov_case::<9>(&mut rng, trial);
    }
    // A singular operator (λ_i + λ_j = 0) is reported, not solved.
    let f = SMatrix::<f64, 2, 2>::new(1.0, 0.0, 0.0, -1.0);
    let c = SMatrix::<f64, 2, 2>::identity();
    let mut x = SMatrix::<f64, 2, 2>::zeros();
    let (mut t, mut u, mut w) = (x, x, x);
    let mut work = lyapunov::LyapunovWork {
        t: MatMut::new(&mut t.data.0),
        u: MatMut::new(&mut u.data.0),
        w: MatMut::new(&mut w.data.0),
        lu: &mut lyapunov::KroneckerLu::new(),
    };
    let r =
        lyapunov::solve(2, MatRef::new(&f.data.0), MatRef::new(&c.data.0), &mut MatMut::new(&mut x.data.0), &mut work);
    assert_eq!(r, Err(lyapunov::LyapunovError::Singular));
    // A failed factorization is not reused.
    assert!(!lyapunov::resolve(MatRef::new(&c.data.0), &mut MatMut::new(&mut x.data.0), &mut work));
}

#[test]
fn symmetric_eigenvalues_match_nalgebra() {
    let mut rng = Lcg(41);
    for trial in 0..500 {
        let mut a = rng.symmetric::<6>(10.0);
        if trial % 3 == 0 {
            a[(0, 5)] = 0.0;
            a[(5, 0)] = 0.0;
        }
        let mut reference: Vec<f64> = a.symmetric_eigenvalues().iter().copied().collect();
        reference.sort_by(f64::total_cmp);
        let mut work = a;
        let (mut d, mut e) = ([0.0; 6], [0.0; 6]);
        ok(dense::symmetric_eigenvalues(6, &mut MatMut::new(&mut work.data.0), &mut d, &mut e));
        d.sort_by(f64::total_cmp);
        for (x, y) in d.iter().zip(&reference) {
            assert!((x - y).abs() <= 1e-13 * a.norm(), "{x} vs {y}");
        }
    }
}

/// Relative residual as the report defines it.
fn relative_residual<const N: usize>(
    a: &SMatrix<f64, N, N>,
    s: &SMatrix<f64, N, N>,
    q: &SMatrix<f64, N, N>,
    p: &SMatrix<f64, N, N>,
) -> f64 {
    let r = a.transpose() * p + p * a + q - p * s * p;
    let (aa, pa, sa, qa) = (a.abs(), p.abs(), s.abs(), q.abs());
    r.norm() / (qa + aa.transpose() * pa + pa * aa + pa * sa * pa).norm()
}

#[test]
fn slicot_sb02md_example() {
    // SLICOT SB02MD documentation example: A = [[0,1],[0,0]], Q = diag(1, 2), G = B R⁻¹ Bᵀ =
    // [[0,0],[0,1]] → X = [[2, 1], [1, 2]].
    let a = SMatrix::<f64, 2, 2>::new(0.0, 1.0, 0.0, 0.0);
    let s = SMatrix::<f64, 2, 2>::new(0.0, 0.0, 0.0, 1.0);
    let q = SMatrix::<f64, 2, 2>::new(1.0, 0.0, 0.0, 2.0);
    let sol = ok(solve(&a, &s, &q, &RiccatiSettings::care()));
    let x = SMatrix::<f64, 2, 2>::new(2.0, 1.0, 1.0, 2.0);
    assert!((sol.p - x).abs().max() < 1e-14, "{}", sol.p);
    assert!(sol.report.residual < 1e-15);
    // The dynamic entry: same numbers.
    let mut p = [0.0; 4];
    let rep = ok(solve_dyn(2, a.as_slice(), s.as_slice(), q.as_slice(), None, &mut p, &RiccatiSettings::care()));
    assert_eq!(&p, sol.p.as_slice());
    assert_eq!(rep, sol.report);
}

#[test]
fn matlab_care_example() {
    // MATLAB `care` documentation: a = [[-3,2],[1,1]], b = [0;1], c = [1,-1], r = 3.
    let a = SMatrix::<f64, 2, 2>::new(-3.0, 2.0, 1.0, 1.0);
    let b = SMatrix::<f64, 2, 1>::new(0.0, 1.0);
    let c = SMatrix::<f64, 1, 2>::new(1.0, -1.0);
    let s = b * b.transpose() / 3.0;
    let q = c.transpose() * c;
    let sol = ok(solve(&a, &s, &q, &RiccatiSettings::care()));
    let x = SMatrix::<f64, 2, 2>::new(0.5895, 1.8216, 1.8216, 8.8188);
    assert!((sol.p - x).abs().max() < 5e-5, "{}", sol.p);
    assert!(relative_residual(&a, &s, &q, &sol.p) < 1e-15);
    // Closed-loop eigenvalues of the MATLAB example: −3.5026 and −1.4370.
    assert!((sol.report.max_real_closed_loop + 1.4370).abs() < 1e-4);
}

fn exo_linearization(x: &Vec4) -> (Mat4, SMatrix<f64, 4, 2>) {
    let model = ok(Exoskeleton::new(ExoParams::adult_default()));
    let lin = ok(model.jacobians(x, &Vec2::zeros()));
    (lin.a, lin.b)
}

#[test]
fn exoskeleton_hinf_cold_and_warm() {
    let (a, b) = exo_linearization(&Vec4::zeros());
    let q = Mat4::from_diagonal(&Vec4::new(100.0, 1.0, 100.0, 1.0));
    let l = Mat4::identity();
    let settings = RiccatiSettings::default();
    let cold = ok(solve_hinf(&a, &b, &q, 0.01, 5.0, &l, None, &settings));
    let s = ok(hinf_weight(&b, 0.01, 5.0, &l));
    assert!(cold.report.residual < 1e-14, "{:?}", cold.report);
    assert!((relative_residual(&a, &s, &q, &cold.p) - cold.report.residual).abs() < 1e-15);
    assert!(cold.report.min_eig_p > 0.0 && cold.report.max_real_closed_loop < 0.0);
    assert!(matches!(cold.report.path, SolvePath::Schur | SolvePath::SchurRefined));
    // Warm start from a perturbed P at a nearby state.
    let (a2, b2) = exo_linearization(&Vec4::new(0.01, 0.05, 0.02, -0.03));
    let s2 = ok(hinf_weight(&b2, 0.01, 5.0, &l));
    let warm = ok(solve_warm(&a2, &s2, &q, &cold.p, &settings));
    let cold2 = ok(solve(&a2, &s2, &q, &settings));
    assert_eq!(warm.report.path, SolvePath::Warm);
    assert!(warm.report.newton_steps >= 1 && warm.report.newton_steps <= 4);
    assert!((warm.p - cold2.p).norm() <= 1e-12 * cold2.p.norm());
    // Warm start from garbage falls back to Schur and still returns the stabilizing P.
    let bad = -Mat4::identity() * 1e3;
    let fallback = ok(solve_warm(&a2, &s2, &q, &bad, &settings));
    assert!(matches!(fallback.report.path, SolvePath::WarmFallbackToSchur | SolvePath::WarmFallbackToSchurRefined));
    assert!((fallback.p - cold2.p).norm() <= 1e-12 * cold2.p.norm());
    // Balancing gives the same P.
    let balanced = ok(solve(&a2, &s2, &q, &RiccatiSettings { balance: true, ..settings }));
    assert!((balanced.p - cold2.p).norm() <= 1e-12 * cold2.p.norm());
}

#[test]
fn extreme_magnitudes_are_solved_in_an_exactly_scaled_frame() {
    // (A, S, Q) → (2^ka A, 2^(ka−kb) S, 2^(ka+kb) Q) has the solution 2^kb P and the closed
    // loop 2^ka (A − SP). Data far outside 2^±256 are solved in a unit frame: the answer is the
    // scaled one to rounding, where the unscaled products would underflow or overflow.
    let (a, b) = exo_linearization(&Vec4::new(0.3, 0.1, -0.5, 0.2));
    let q = Mat4::from_diagonal(&Vec4::new(100.0, 1.0, 100.0, 1.0));
    let s = ok(hinf_weight(&b, 0.01, 5.0, &Mat4::identity()));
    let settings = RiccatiSettings::default();
    let base = ok(solve(&a, &s, &q, &settings));
    let pow2 = |k: i32| 2f64.powi(k);
    for (ka, kb) in [(-990, 10), (-990, -10), (-700, 0), (900, 0), (600, 300), (0, 700), (0, -700)] {
        let (a_k, s_k, q_k) = (a * pow2(ka), s * pow2(ka - kb), q * pow2(ka + kb));
        let scaled = ok(solve(&a_k, &s_k, &q_k, &settings));
        let p = scaled.p / pow2(kb);
        assert!((p - base.p).norm() <= 1e-12 * base.p.norm(), "ka = {ka}, kb = {kb}: {p} vs {}", base.p);
        let (r, r0) = (scaled.report, base.report);
        assert!(r.residual <= 1e-14, "ka = {ka}, kb = {kb}: {r:?}");
        let close = |x: f64, x0: f64| (x - x0).abs() <= 1e-10 * x0.abs();
        assert!(close(r.max_real_closed_loop / pow2(ka), r0.max_real_closed_loop), "{r:?} vs {r0:?}");
        assert!(close(r.min_eig_p / pow2(kb), r0.min_eig_p) && close(r.max_eig_p / pow2(kb), r0.max_eig_p));
        // The warm path from the scaled previous answer.
        let warm = ok(solve_warm(&a_k, &s_k, &q_k, &scaled.p, &settings));
        assert_eq!(warm.report.path, SolvePath::Warm);
        assert!((warm.p / pow2(kb) - base.p).norm() <= 1e-12 * base.p.norm());
    }
    // Below ρ_min the typed failure is the same, its magnitudes scaled.
    let s_low = ok(hinf_weight(&b, 0.01, 0.05, &Mat4::identity()));
    let e0 = solve(&a, &s_low, &q, &settings).err();
    let e = solve(&(a * pow2(-990)), &(s_low * pow2(-1000)), &(q * pow2(-980)), &settings).err();
    assert_eq!(core::mem::discriminant(&e0), core::mem::discriminant(&e), "{e0:?} vs {e:?}");
    assert!(e.is_some());
    // A solution that f64 cannot hold is a typed error, not ±∞ or a P rounded to nothing:
    // −2ap + q = 0 (S = 0) has p = q/(2|a|).
    let lyapunov = |a: f64, q: f64| {
        let one = |v: f64| SMatrix::<f64, 1, 1>::new(v);
        solve(&one(a), &one(0.0), &one(q), &RiccatiSettings::care())
    };
    assert_eq!(ok(lyapunov(-pow2(-100), pow2(900))).p[0], pow2(999));
    assert_eq!(lyapunov(-pow2(-100), pow2(1000)).err(), Some(RiccatiError::SolutionOutOfRange { exponent: 1100 }));
    assert_eq!(ok(lyapunov(-pow2(100), pow2(-900))).p[0], pow2(-1001));
    let below = lyapunov(-pow2(200), pow2(-900));
    assert_eq!(below.err(), Some(RiccatiError::SolutionOutOfRange { exponent: -1100 }));
}

#[test]
fn weights_far_below_a_unit_a_keep_their_solution() {
    // A ≈ 1 fixes the scaled frame, so S and Q stay near 1e-170 in it: their squares underflow.
    // P solves AᵀP + PA + Q = 0 to ≈ 1e-170 (PSP ≈ 1e-510 is far below rounding). The norms of
    // the residual and its scale once underflowed to 0 and P = 0 came back with a residual of 0.
    let a = SMatrix::<f64, 2, 2>::new(-1.0, 0.5, 0.2, -2.0);
    for e in [1e-170, 1e-200, 1e-280] {
        let q = SMatrix::<f64, 2, 2>::new(3.0, 1.0, 1.0, 2.0) * e;
        let s = SMatrix::<f64, 2, 2>::identity() * e;
        let sol = ok(solve(&a, &s, &q, &RiccatiSettings::care()));
        // The Lyapunov solution by the 3×3 symmetric Kronecker system (p11, p12, p22).
        let k = SMatrix::<f64, 3, 3>::new(
            2.0 * a[(0, 0)],
            2.0 * a[(1, 0)],
            0.0,
            a[(0, 1)],
            a[(0, 0)] + a[(1, 1)],
            a[(1, 0)],
            0.0,
            2.0 * a[(0, 1)],
            2.0 * a[(1, 1)],
        );
        let Some(x) = k.lu().solve(&nalgebra::Vector3::new(-q[(0, 0)], -q[(0, 1)], -q[(1, 1)])) else { unreachable!() };
        let expected = SMatrix::<f64, 2, 2>::new(x[0], x[1], x[1], x[2]);
        // Compared at unit size: nalgebra's norms of 1e-170 matrices underflow too.
        let (p, expected) = (sol.p / e, expected / e);
        assert!((p - expected).norm() <= 1e-14 * expected.norm(), "{e:e}: {p} vs {expected}");
        assert!(sol.report.residual <= 1e-15, "{e:e}: {:?}", sol.report);
    }
}

#[test]
fn norms_keep_tiny_and_huge_entries() {
    let norm = |m: SMatrix<f64, 2, 2>| dense::frobenius(2, 2, MatRef::new(&m.data.0));
    let unit = SMatrix::<f64, 2, 2>::new(3.0, 0.0, 4.0, 0.0);
    for scale in [1.0, 1e-170, 1e-310, 1e200, 1e300] {
        let expected = 5.0 * scale;
        assert!(
            (norm(unit * scale) - expected).abs() <= 4.0 * f64::EPSILON * expected,
            "{scale:e}: {}",
            norm(unit * scale)
        );
    }
    assert_eq!(norm(SMatrix::zeros()), 0.0);
    assert!(norm(SMatrix::<f64, 2, 2>::new(1e-300, f64::NAN, 0.0, 0.0)).is_nan());
    assert_eq!(norm(SMatrix::<f64, 2, 2>::new(1e-300, f64::INFINITY, 0.0, 0.0)), f64::INFINITY);
}

/// Newton's method from `p0` through the crate-internal iteration: (P, counters).
fn newton_from(a: &Mat4, s: &Mat4, q: &Mat4, p0: &Mat4) -> (Mat4, Counters) {
    let (a, s, q) = (MatRef::new(&a.data.0), MatRef::new(&s.data.0), MatRef::new(&q.data.0));
    let eq = Equation::new(a, s, q);
    let mut p = *p0;
    let mut blocks = [[[0.0; 4]; 4]; 7];
    let [sp, ac, r, delta, t, u, w] = &mut blocks;
    let mut work = NewtonWork {
        res: ResidualWork { sp: MatMut::new(sp), ac: MatMut::new(ac), r: MatMut::new(r) },
        delta: MatMut::new(delta),
        lyap: LyapunovWork { t: MatMut::new(t), u: MatMut::new(u), w: MatMut::new(w), lu: &mut KroneckerLu::new() },
    };
    let mut counters = Counters::default();
    ok(newton::iterate(&eq, &mut MatMut::new(&mut p.data.0), 8, 1e-14, 1e-12, &mut work, &mut counters));
    (p, counters)
}

#[test]
fn newton_takes_a_chord_step_only_from_close_and_lands_on_the_schur_solution() {
    let (a, b) = exo_linearization(&Vec4::new(0.3, 0.8, 0.6, -1.1));
    let q = Mat4::from_diagonal(&Vec4::new(100.0, 1.0, 100.0, 1.0));
    let s = ok(hinf_weight(&b, 0.01, 5.0, &Mat4::identity()));
    let exact = ok(solve(&a, &s, &q, &RiccatiSettings::default())).p;
    let bump = Mat4::from_fn(|i, j| 1.0 + 0.5 * ((i + 2 * j) % 3) as f64);
    let bump = (bump + bump.transpose()) * 0.5;
    // From 1e-6: a Newton step, then a chord step. From 1e-3 the first step is too large for a
    // chord (its contraction factor would be ≈ 1e-3 × the operator's sensitivity): two Newton
    // steps, then the chord step.
    for (size, steps, chords) in [(1e-6, 2, 1), (1e-3, 3, 1)] {
        let start = exact + bump.component_mul(&exact) * size;
        let (p, counters) = newton_from(&a, &s, &q, &start);
        let err = (p - exact).norm() / exact.norm();
        assert!(err < 1e-14, "start {size:e}: {err:e} from the Schur solution ({counters:?})");
        assert_eq!((counters.newton_steps, counters.chord_steps), (steps, chords), "start {size:e}");
    }
}

#[test]
fn rho_min_of_the_exoskeleton_and_the_typed_failures_around_it() {
    let (a, b) = exo_linearization(&Vec4::zeros());
    let l = Mat4::identity();
    let settings = RiccatiSettings::default();
    let search = RhoSearch::default();
    // ρ_min at x = 0 (SciPy's solve_continuous_are agrees in tests/test_riccati.py): the
    // boundary where the stabilizing P turns positive definite.
    for (q, expect) in [
        (Mat4::identity(), 1.319527),
        (Mat4::from_diagonal(&Vec4::new(1e4, 10.0, 1e4, 10.0)), 5.598330),
        (Mat4::from_diagonal(&Vec4::new(1e5, 100.0, 1e5, 100.0)), 12.072506),
    ] {
        let found = ok(rho_min(&a, &b, &q, 0.01, &l, &settings, &search));
        assert!((found.rho - expect).abs() < 2e-6 * expect, "rho_min = {} vs {expect}", found.rho);
        assert!(found.lower < found.upper && found.upper - found.lower <= 1e-6 * found.upper);
        assert!(solve_hinf(&a, &b, &q, 0.01, 1.001 * found.rho, &l, None, &settings).is_ok());
        match solve_hinf(&a, &b, &q, 0.01, 0.999 * found.rho, &l, None, &settings) {
            Err(RiccatiError::NotPositiveDefinite { .. }) | Err(RiccatiError::NoStabilizingSolution { .. }) => {}
            other => unreachable!("below rho_min: {other:?}"),
        }
    }
}

#[test]
fn dynamic_hinf_weight_with_and_without_an_explicit_identity() {
    let mut rng = Lcg(31);
    let b: SMatrix<f64, 4, 2> = rng.matrix(3.0);
    let l: SMatrix<f64, 4, 3> = rng.matrix(1.0);
    let (r, rho) = (0.01, 2.5);
    let mut s = [0.0; 16];
    let mut with_eye = [0.0; 16];
    ok(hinf_weight_dyn(4, 2, b.as_slice(), r, rho, None, &mut s));
    ok(hinf_weight_dyn(4, 2, b.as_slice(), r, rho, Some((4, Mat4::identity().as_slice())), &mut with_eye));
    // L = None subtracts ρ⁻² from the diagonal: the same bits as the identity's products.
    assert_eq!(s.map(f64::to_bits), with_eye.map(f64::to_bits));
    let fixed = ok(hinf_weight(&b, r, rho, &Mat4::identity()));
    let general = ok(hinf_weight(&b, r, rho, &l));
    let mut dyn_general = [0.0; 16];
    ok(hinf_weight_dyn(4, 2, b.as_slice(), r, rho, Some((3, l.as_slice())), &mut dyn_general));
    // The fixed-size and the dynamic entries form every entry in the same order: the same bits,
    // and within rounding of nalgebra's products.
    let control = b * b.transpose() * (2.0 / r);
    let wl = 1.0 / (rho * rho);
    for (ours, reference, exact) in
        [(&s, &fixed, control - Mat4::identity() * wl), (&dyn_general, &general, control - l * l.transpose() * wl)]
    {
        assert!(ours.iter().zip(reference.iter()).all(|(x, y)| x.to_bits() == y.to_bits()));
        let diff = (SMatrix::<f64, 4, 4>::from_column_slice(ours) - exact).norm();
        assert!(diff <= 1e-15 * exact.norm(), "{diff:e}");
    }
    assert!(fixed.iter().zip(fixed.transpose().iter()).all(|(x, y)| x.to_bits() == y.to_bits()));
    // The controller's split: the disturbance part formed once, the rest per sample.
    let d = ok(disturbance_weight(rho, &l));
    assert_eq!(ok(hinf_weight_with(&b, r, &d)), general);
    assert_eq!(disturbance_weight(0.0, &l), Err(RiccatiError::InvalidArgument { what: "rho must be > 0" }));
    assert_eq!(hinf_weight_with(&b, -1.0, &d), Err(RiccatiError::InvalidArgument { what: "r must be > 0" }));
    let invalid = |what| Err(RiccatiError::InvalidArgument { what });
    assert_eq!(hinf_weight_dyn(0, 2, b.as_slice(), r, rho, None, &mut s), invalid("order must be in 1..=16"));
    assert_eq!(
        hinf_weight_dyn(4, 2, b.as_slice(), r, rho, Some((3, &l.as_slice()[..11])), &mut s),
        invalid("L has fewer than n*k entries")
    );
    let mut bn = b;
    bn[(3, 1)] = f64::NAN;
    assert_eq!(hinf_weight_dyn(4, 2, bn.as_slice(), r, rho, None, &mut s), Err(RiccatiError::NonFiniteInput));
}

#[test]
fn hinf_weight_refuses_scalars_and_products_out_of_range() {
    fn invalid<T>(what: &'static str) -> Result<T, RiccatiError> {
        Err(RiccatiError::InvalidArgument { what })
    }
    let b = SMatrix::<f64, 2, 1>::new(1.0, -2.0);
    let eye = SMatrix::<f64, 2, 2>::identity();
    let mut s = [0.0; 4];
    // 2/r overflows below r = 2/f64::MAX; ρ⁻² leaves the range where ρ² is no normal number.
    assert_eq!(hinf_weight(&b, 1e-309, 5.0, &eye), invalid("r is too small: 2/r overflows"));
    assert_eq!(hinf_weight(&b, 1e-300, 1e-160, &eye), invalid("rho is too small: 1/rho² is out of the double range"));
    assert_eq!(disturbance_weight(1.4e-154, &eye), invalid("rho is too small: 1/rho² is out of the double range"));
    assert_eq!(
        hinf_weight_dyn(2, 1, b.as_slice(), 1e-309, 5.0, None, &mut s),
        invalid("r is too small: 2/r overflows")
    );
    // A huge ρ is the LQR limit: ρ⁻² = 0.
    assert_eq!(ok(hinf_weight(&b, 2.0, 1e200, &eye)), b * b.transpose());
    // 2/r = 2e300 scales B first, so that (2/r)·b_i·b_j = 2e-100 b_i b_j is not lost to an
    // underflowing b_i b_j = 1e-400 (it came out 0).
    let tiny = b * 1e-200;
    let weight = ok(hinf_weight(&tiny, 1e-300, 1e200, &eye));
    let expected = b * b.transpose() * 2e-100;
    assert!((weight - expected).abs().max() <= 4.0 * f64::EPSILON * expected.abs().max(), "{weight}");
    // Products out of range: S overflows, or a term (2/r)·b_2 = 2e-310 below the normal range
    // loses bits that b_1 = 1e100 then multiplies (S_21 = 2e-210, up to 5e-224 off).
    let huge = b * 1e200;
    let overflow = "S = (2/r) B Bᵀ − ρ⁻² L Lᵀ overflows";
    assert_eq!(hinf_weight(&huge, 0.01, 5.0, &eye), invalid(overflow));
    assert_eq!(hinf_weight(&b, 0.01, 1.0, &(eye * 1e200)), invalid(overflow));
    assert_eq!(hinf_weight_dyn(2, 1, huge.as_slice(), 0.01, 5.0, None, &mut s), invalid(overflow));
    let spread = SMatrix::<f64, 2, 1>::new(1e100, 1e-300);
    let underflow = "S = (2/r) B Bᵀ − ρ⁻² L Lᵀ underflows in double precision (B, L, r or rho too badly scaled)";
    assert_eq!(hinf_weight(&spread, 1e10, 5.0, &eye), invalid(underflow));
    assert_eq!(hinf_weight_dyn(2, 1, spread.as_slice(), 1e10, 5.0, None, &mut s), invalid(underflow));
    // Non-finite data come first, also where ρ⁻²LLᵀ overflows (fuzzing:
    // regressions/riccati-weight-nan-before-overflow).
    let nan = SMatrix::<f64, 2, 1>::new(f64::NAN, 1.0);
    assert_eq!(hinf_weight(&nan, 0.01, 1.0, &(eye * 1e200)), Err(RiccatiError::NonFiniteInput));
    let l_huge = (eye * 1e200).as_slice().to_vec();
    assert_eq!(
        hinf_weight_dyn(2, 1, nan.as_slice(), 0.01, 1.0, Some((2, &l_huge)), &mut s),
        Err(RiccatiError::NonFiniteInput)
    );
    // At r = 2 (2/r = 1) no factor falls below the range; b_2·b_2 = 1e-600 is S's own entry,
    // rounded to 0, not refused.
    let exact = ok(hinf_weight(&spread, 2.0, 1e200, &eye));
    assert_eq!(exact, SMatrix::<f64, 2, 2>::new(1e200, 1e-200, 1e-200, 0.0));
}

#[test]
fn argument_and_data_errors_are_typed() {
    let (a, b) = exo_linearization(&Vec4::zeros());
    let l = Mat4::identity();
    let q = Mat4::identity();
    let s = RiccatiSettings::default();
    assert_eq!(
        solve_hinf(&a, &b, &q, 0.0, 5.0, &l, None, &s).map(|_| ()),
        Err(RiccatiError::InvalidArgument { what: "r must be > 0" })
    );
    assert_eq!(
        solve_hinf(&a, &b, &q, 0.01, -1.0, &l, None, &s).map(|_| ()),
        Err(RiccatiError::InvalidArgument { what: "rho must be > 0" })
    );
    assert_eq!(hinf_weight(&b, f64::NAN, 5.0, &l), Err(RiccatiError::NonFiniteInput));
    let mut an = a;
    an[(2, 1)] = f64::INFINITY;
    assert_eq!(solve(&an, &q, &q, &s).map(|_| ()), Err(RiccatiError::NonFiniteInput));
    let bad = RiccatiSettings { warm_tol: -1.0, ..s };
    assert!(matches!(bad.validate(), Err(RiccatiError::InvalidArgument { .. })));
    // A simple Hamiltonian eigenvalue pair on the imaginary axis: P² + 1 = 0 (A = 0, S = −1,
    // Q = 1) has no real solution; H = [[0, 1], [−1, 0]] has eigenvalues ±i.
    let one = |v: f64| SMatrix::<f64, 1, 1>::new(v);
    match solve(&one(0.0), &one(-1.0), &one(1.0), &RiccatiSettings::care()) {
        Err(e @ RiccatiError::NoStabilizingSolution { cause: Unstable::NearImaginaryAxis, .. }) => {
            assert_eq!(e.name(), "NoStabilizingSolution");
        }
        other => unreachable!("{other:?}"),
    }
    // An uncontrollable oscillator: H has the double (defective) pair ±i, which rounding splits
    // by √ε — found at one of the later checks (closed loop not Hurwitz, or U11 singular).
    let a0 = SMatrix::<f64, 2, 2>::new(0.0, 1.0, -1.0, 0.0);
    let s0 = SMatrix::<f64, 2, 2>::zeros();
    let q0 = SMatrix::<f64, 2, 2>::identity();
    assert!(matches!(
        solve(&a0, &s0, &q0, &RiccatiSettings::care()),
        Err(RiccatiError::NoStabilizingSolution { .. } | RiccatiError::IllConditioned { .. })
    ));
    assert!(solve_dyn(17, &[], &[], &[], None, &mut [], &s).is_err());
}

#[test]
fn random_lqr_and_hinf_problems_have_small_residuals() {
    let mut rng = Lcg(97);
    let settings = RiccatiSettings::care();
    let mut solved = 0;
    for trial in 0..400 {
        let a: SMatrix<f64, 6, 6> = rng.matrix(1.0 + (trial % 5) as f64 * 10.0);
        let b: SMatrix<f64, 6, 2> = rng.matrix(1.0);
        let q = {
            let c: SMatrix<f64, 6, 6> = rng.matrix(1.0);
            c.transpose() * c + SMatrix::<f64, 6, 6>::identity() * 0.1
        };
        let s = b * b.transpose() * 2.0 - SMatrix::<f64, 6, 6>::identity() * if trial % 2 == 0 { 0.0 } else { 0.05 };
        if let Ok(sol) = solve(&a, &s, &q, &settings) {
            solved += 1;
            let res = relative_residual(&a, &s, &q, &sol.p);
            assert!(res < 1e-13, "trial {trial}: residual {res:e}");
            let ac = a - s * sol.p;
            let abscissa = ac.complex_eigenvalues().iter().map(|e| e.re).fold(f64::NEG_INFINITY, f64::max);
            assert!(abscissa < 0.0);
            assert!((abscissa - sol.report.max_real_closed_loop).abs() <= 1e-8 * ac.norm());
        }
    }
    assert!(solved > 300, "only {solved} of 400 solved");
}

#[test]
fn unbalanced_weights_are_solved_in_a_balanced_frame() {
    // A = −I, S = 2^−e I, Q = 2^e I: −2p + 2^e − 2^−e p² = 0, p = (√2 − 1)·2^e, closed loop
    // −√2. Unbalanced, the Hamiltonian's norm (≈ 2^e) dwarfs its eigenvalues ±√2: solved
    // as it stands, e = 40 was refused as "near the imaginary axis".
    let one = Mat4::identity();
    for e in [0, 16, 32, 33, 40, 100, 200, 255, -40, -200] {
        let k = 2f64.powi(e);
        let solved = ok(solve(&(-one), &(one / k), &(one * k), &RiccatiSettings::default()));
        let exact = (core::f64::consts::SQRT_2 - 1.0) * k;
        assert!((solved.p - one * exact).norm() <= 1e-15 * exact, "e = {e}: {}", solved.p);
        let r = solved.report;
        assert!((r.max_real_closed_loop + core::f64::consts::SQRT_2).abs() <= 1e-14, "e = {e}: {r:?}");
        assert!(r.residual <= 1e-15, "e = {e}: {r:?}");
    }
}

#[test]
fn characteristic_polynomial_of_a_hessenberg_matrix() {
    let mut rng = Lcg(5);
    for _ in 0..50 {
        let mut h: SMatrix<f64, 7, 7> = rng.matrix(2.0);
        for j in 0..7 {
            for i in j + 2..7 {
                h[(i, j)] = 0.0;
            }
        }
        let mut coef = [[0.0; 7]; 7];
        schur::hessenberg_charpoly(7, MatRef::new(&h.data.0), &mut coef);
        for x in [0.0, 0.37, -1.9, 3.3] {
            let p = coef[6].iter().rev().fold(1.0, |acc, c| acc * x + c);
            let det = (SMatrix::<f64, 7, 7>::identity() * x - h).determinant();
            let scale = (SMatrix::<f64, 7, 7>::identity() * x.abs() + h.abs()).determinant().abs().max(1.0);
            assert!((p - det).abs() <= 1e-12 * scale, "x = {x}: {p} against {det}");
        }
    }
}

/// The ordering by shifts (the default) and by swaps give the same solution, and the shifts
/// take fewer QR sweeps (so they did not fall back).
#[test]
fn orderings_by_shifts_and_by_swaps_agree() {
    let mut rng = Lcg(41);
    let l = Mat4::identity();
    let by = |ordering| RiccatiSettings { ordering, ..RiccatiSettings::default() };
    let (mut compared, mut fewer) = (0, 0);
    for trial in 0..300 {
        let (a, b) = if trial % 2 == 0 {
            exo_linearization(&Vec4::new(rng.next(), 3.0 * rng.next(), 1.0 + rng.next(), 3.0 * rng.next()))
        } else {
            (rng.matrix(1.0 + 9.0 * (trial % 3) as f64), rng.matrix(1.0))
        };
        let qd = 10f64.powf(2.0 + 2.0 * rng.next());
        let q = Mat4::from_diagonal(&Vec4::new(qd, 1.0, qd, 1.0));
        let rho = 5.0 + 10.0 * (rng.next() + 1.0);
        let shifts = solve_hinf(&a, &b, &q, 0.01, rho, &l, None, &by(SchurOrdering::Shifts));
        let swaps = solve_hinf(&a, &b, &q, 0.01, rho, &l, None, &by(SchurOrdering::Swaps));
        match (shifts, swaps) {
            (Ok(x), Ok(y)) => {
                compared += 1;
                assert!(
                    (x.p - y.p).norm() <= 1e-12 * y.p.norm(),
                    "trial {trial}: {:e}",
                    (x.p - y.p).norm() / y.p.norm()
                );
                if x.report.qr_sweeps < y.report.qr_sweeps {
                    fewer += 1;
                }
            }
            (Err(x), Err(y)) => assert_eq!(x, y, "trial {trial}"),
            (x, y) => panic!("trial {trial}: {x:?} against {y:?}"),
        }
    }
    assert!(compared >= 200, "{compared}");
    assert!(fewer * 10 >= compared * 9, "fewer sweeps in only {fewer} of {compared}");
}

/// The loose deflation (the default: a refinement step follows) against the strict one with the
/// same refinement step (`refine_above` = the smallest normal number: the step still runs, but
/// the deflation is strict): where the step confirmed the loose solution it saved sweeps and
/// agrees to 1e-12; where it did not, the strict deflation's solution is returned, to the bit.
#[test]
fn loose_deflation_is_confirmed_or_replaced_by_the_strict_one() {
    let mut rng = Lcg(77);
    let l = Mat4::identity();
    let loose = RiccatiSettings { spectra: false, ..RiccatiSettings::default() };
    let strict = RiccatiSettings { refine_above: f64::MIN_POSITIVE, ..loose };
    let (mut confirmed, mut replaced) = (0, 0);
    for trial in 0..300 {
        let (a, b) = if trial % 3 == 0 {
            exo_linearization(&Vec4::new(rng.next(), 3.0 * rng.next(), 1.0 + rng.next(), 3.0 * rng.next()))
        } else {
            // A diagonal similarity of spread 10^±2 on every other random system: badly scaled
            // data, where the step often cannot confirm the loose deflation.
            let spread = if trial % 3 == 1 { 0.0 } else { 2.0 };
            let d = Vec4::from_fn(|_, _| 10f64.powf(spread * rng.next()));
            let (a0, b0): (Mat4, SMatrix<f64, 4, 2>) = (rng.matrix(3.0), rng.matrix(1.0));
            (Mat4::from_diagonal(&d) * a0 * Mat4::from_diagonal(&d.map(|v| 1.0 / v)), Mat4::from_diagonal(&d) * b0)
        };
        let qd = 10f64.powf(2.0 + 2.0 * rng.next());
        let q = Mat4::from_diagonal(&Vec4::new(qd, 1.0, qd, 1.0));
        let rho = 5.0 + 10.0 * (rng.next() + 1.0);
        let x = solve_hinf(&a, &b, &q, 0.01, rho, &l, None, &loose);
        let y = solve_hinf(&a, &b, &q, 0.01, rho, &l, None, &strict);
        match (x, y) {
            (Ok(x), Ok(y)) if x.report.qr_sweeps < y.report.qr_sweeps => {
                confirmed += 1;
                let e = (x.p - y.p).norm() / y.p.norm();
                assert!(e <= 1e-12, "trial {trial}: {e:e}");
            }
            (Ok(x), Ok(y)) if x.report.qr_sweeps > y.report.qr_sweeps => {
                replaced += 1;
                assert_eq!(x.p, y.p, "trial {trial}");
            }
            (Ok(x), Ok(y)) => assert!((x.p - y.p).norm() <= 1e-12 * y.p.norm(), "trial {trial}"),
            // The same refusal (the certificates leave NaN in the spectra's fields).
            (Err(x), Err(y)) => assert_eq!(format!("{x:?}"), format!("{y:?}"), "trial {trial}"),
            (x, y) => panic!("trial {trial}: {x:?} against {y:?}"),
        }
    }
    // 209 and 1 (195 and 15 when the refinement took at most two steps, each kept only when it
    // lowered the residual: the step that confirms the loose deflation now rarely fails).
    assert!(confirmed >= 150 && replaced >= 1, "confirmed {confirmed}, replaced {replaced}");
}

/// Laguerre's roots against the roots a random real polynomial of degree 1–8 was built from
/// (real roots and complex pairs, magnitudes over 1e±2).
#[test]
fn polynomial_roots_recover_the_roots_a_polynomial_was_built_from() {
    use super::roots::{polynomial_roots, Root};
    let mut rng = Lcg(23);
    let mut worst = 0.0f64;
    for trial in 0..400 {
        let deg = 1 + trial % 8;
        let mut roots: Vec<Complex<f64>> = Vec::new();
        while roots.len() < deg {
            let mag = 10f64.powf(2.0 * rng.next());
            if roots.len() + 2 <= deg && rng.next() > 0.0 {
                let z = Complex::new(mag * rng.next(), mag * rng.next().abs().max(0.05));
                roots.push(z);
                roots.push(z.conj());
            } else {
                roots.push(Complex::new(mag * rng.next(), 0.0));
            }
        }
        let mut poly = vec![Complex::new(1.0, 0.0)];
        for r in &roots {
            let mut next = vec![Complex::new(0.0, 0.0); poly.len() + 1];
            for (k, c) in poly.iter().enumerate() {
                next[k + 1] += *c;
                next[k] -= *c * r;
            }
            poly = next;
        }
        let mut low = [0.0f64; 8];
        for j in 0..deg {
            low[j] = poly[j].re;
        }
        let mut out = [Root::default(); 8];
        let count = ok(polynomial_roots(deg, &low, &mut out));
        let mut ours = Vec::new();
        for r in &out[..count] {
            ours.push(Complex::new(r.re, r.im));
            if r.im != 0.0 {
                ours.push(Complex::new(r.re, -r.im));
            }
        }
        assert_eq!(ours.len(), deg, "trial {trial}");
        // Each root to its own scale, relative to the gap to its nearest neighbour.
        for r in &roots {
            let gap = roots.iter().filter(|o| *o != r).map(|o| cdist(o, r)).fold(f64::INFINITY, f64::min);
            let d = ours.iter().map(|o| cdist(o, r)).fold(f64::INFINITY, f64::min);
            let rel = d / cdist(r, &Complex::new(0.0, 0.0)).max(1e-300);
            worst = worst.max(rel * (cdist(r, &Complex::new(0.0, 0.0)) / gap.min(cdist(r, &Complex::new(0.0, 0.0)))));
            assert!(
                d <= 1e-9 * cdist(r, &Complex::new(0.0, 0.0)).max(gap),
                "trial {trial} (degree {deg}): root {r} found {d:e} off, ours {ours:?}"
            );
        }
    }
    std::println!("worst gap-scaled relative error {worst:e}");
}

#[test]
fn care_weight_inverts_a_badly_conditioned_r_to_double_double() {
    // R = [[1, b], [b, c]] with b = 1 + 2⁻²⁰, c = b² + 2⁻⁴⁰: det R = 2⁻⁴⁰, κ(R) ≈ 4e12, and
    // R⁻¹ = 2⁴⁰ [[c, −b], [−b, 1]] is a matrix of doubles, so the double-double inverse must
    // round to it exactly. Gaussian elimination alone is 1e-6 off.
    let b = 1.0 + libm::exp2(-20.0);
    let c = 1.0 + libm::exp2(-19.0) + libm::exp2(-39.0);
    assert_eq!(c - b * b, libm::exp2(-40.0)); // b² = 1 + 2⁻¹⁹ + 2⁻⁴⁰ is exact in double
    let r = [1.0, b, b, c];
    let scale = libm::exp2(40.0);
    let exact = [c * scale, -b * scale, -b * scale, scale];
    let mut eliminated = [[1.0, 0.0], [0.0, 1.0]];
    let mut lu = [[1.0, b], [b, c]];
    dense::gauss_solve(2, &mut MatMut::new(&mut lu), &mut MatMut::new(&mut eliminated), 2).unwrap();
    let eliminated_error = (0..4).map(|k| ((eliminated[k / 2][k % 2] - exact[k]) / exact[k]).abs()).fold(0.0, f64::max);
    assert!(eliminated_error > 1e-7, "elimination alone: {eliminated_error:.1e}");
    // B = I: S = R⁻¹ itself.
    let identity = [1.0, 0.0, 0.0, 1.0];
    let (mut s, mut inverse, mut low) = ([0.0; 4], [0.0; 4], [0.0; 4]);
    care_weight_dyn(2, 2, &identity, &r, &mut s, &mut inverse, &mut low).unwrap();
    assert_eq!(inverse, exact);
    assert_eq!(s, exact);
    // The tails are the inverse's error below the rounding: 8.3e-25 relative measured, where
    // the double-double evaluation of I − RX bounds it by ≈ κ(R)ε² = 2e-19.
    for (tail, x) in low.iter().zip(exact) {
        assert!(tail.abs() <= 1e-23 * x.abs(), "tail {tail:e} of {x:e}");
    }
}

/// `solve_with` in a workspace poisoned with NaN and reused from solve to solve gives the bits
/// of fresh solves: no entry of the scratch is read before it is written, and no
/// factorization carries over — warm and cold paths, the fallback, n = 4 (Kronecker form) and
/// n = 6 (Bartels–Stewart).
#[test]
fn a_kept_workspace_changes_no_result() {
    fn check<const N: usize>(
        work: &mut RiccatiWorkspace<N>,
        a: &SMatrix<f64, N, N>,
        s: &SMatrix<f64, N, N>,
        q: &SMatrix<f64, N, N>,
        warm: Option<&SMatrix<f64, N, N>>,
    ) -> usize {
        let settings = RiccatiSettings { spectra: false, ..RiccatiSettings::default() };
        work.0.fill(f64::NAN);
        let kept = solve_with(work, a, s, q, warm, &settings);
        let fresh = match warm {
            Some(p) => solve_warm(a, s, q, p, &settings),
            None => solve(a, s, q, &settings),
        };
        match (kept, fresh) {
            (Ok(k), Ok(f)) => {
                assert!(k.p.iter().zip(f.p.iter()).all(|(x, y)| x.to_bits() == y.to_bits()));
                assert_eq!(format!("{:?}", k.report), format!("{:?}", f.report));
                1
            }
            (k, f) => {
                assert_eq!(format!("{:?}", k.err()), format!("{:?}", f.err()));
                0
            }
        }
    }
    let q = Mat4::from_diagonal(&Vec4::new(100.0, 1.0, 100.0, 1.0));
    let l = Mat4::identity();
    let mut work4 = RiccatiWorkspace::<4>::new();
    let mut solved = 0;
    let mut previous: Option<Mat4> = None;
    for k in 0..40 {
        let t = k as f64 * 0.025;
        let w = 2.0 * core::f64::consts::PI;
        let x = Vec4::new(
            0.4 * (w * t).sin(),
            0.4 * w * (w * t).cos(),
            0.6 * (1.0 - (w * t).cos()),
            0.6 * w * (w * t).sin(),
        );
        let (a, b) = exo_linearization(&x);
        let s = ok(hinf_weight(&b, 0.01, 5.0, &l));
        solved += check(&mut work4, &a, &s, &q, None);
        solved += check(&mut work4, &a, &s, &q, previous.as_ref());
        // A warm start that Newton cannot use: the fallback to Schur.
        solved += check(&mut work4, &a, &s, &q, Some(&(-Mat4::identity() * 1e3)));
        previous = Some(ok(solve(&a, &s, &q, &RiccatiSettings::default())).p);
    }
    assert_eq!(solved, 120);
    let mut rng = Lcg(5);
    let mut work6 = RiccatiWorkspace::<6>::new();
    let mut solved6 = 0;
    for trial in 0..60 {
        let a: SMatrix<f64, 6, 6> = rng.matrix(1.0 + (trial % 3) as f64);
        let b: SMatrix<f64, 6, 2> = rng.matrix(1.0);
        let q = SMatrix::<f64, 6, 6>::identity();
        let s = b * b.transpose() * 2.0 - SMatrix::<f64, 6, 6>::identity() * if trial % 2 == 0 { 0.0 } else { 0.05 };
        solved6 += check(&mut work6, &a, &s, &q, None);
        if let Ok(cold) = solve(&a, &s, &q, &RiccatiSettings::default()) {
            let near = cold.p * (1.0 + 1e-6);
            solved6 += check(&mut work6, &a, &s, &q, Some(&near));
        }
    }
    assert!(solved6 > 80, "only {solved6} solved at n = 6");
}

/// `care_weight_dyn` refuses B and R whose products over- or underflow where that changes S,
/// and rounds entries of S below the double range where it does not.
#[test]
fn care_weight_refuses_products_out_of_range() {
    let weight = |n: usize, b: &[f64], r: &[f64]| {
        let (mut s, mut inverse, mut low) = ([0.0f64; 4], [0.0f64; 4], [0.0f64; 4]);
        care_weight_dyn(n, b.len() / n, b, r, &mut s, &mut inverse, &mut low).map(|()| s)
    };
    // B R⁻¹ Bᵀ = 2e-300 (B a 1×2 row): R⁻¹ Bᵀ = [1e-300·1e-300, 1] loses its first entry to
    // underflow, which B's 1e300 then multiplies; the double result was 1e-300.
    let r = [-1.0, 1e300, 1e300, 0.0];
    let refused = weight(1, &[1e300, 1e-300], &r);
    assert!(
        matches!(refused, Err(RiccatiError::InvalidArgument { what }) if what.contains("underflows")),
        "{refused:?}"
    );
    // Underflow below the range of S itself: S = [[1e-200, 1e-400], [1e-400, 1e-600]] rounds to
    // [[1e-200, 0], [0, 0]], which is what it is.
    let s = ok(weight(2, &[1.0, 1e-200], &[1e200]));
    assert_eq!(s, [1e-200, 0.0, 0.0, 0.0]);
    // S = 2·1e-600/2.5e-265 = 8e-336, subnormal, from normal R⁻¹Bᵀ (fuzzing found it refused):
    // rounded, to within the subnormal spacing per term.
    let s = ok(weight(1, &[1e-300, 1e-300], &[2.5e-265, 0.0, 0.0, 2.5e-265]));
    assert!((s[0] - 8e-336).abs() <= 2.0 * f64::from_bits(1), "{:e}", s[0]);
    // Overflow: S = 1e400.
    let over = weight(1, &[1e200], &[1.0]);
    assert!(matches!(over, Err(RiccatiError::InvalidArgument { what }) if what.contains("overflows")), "{over:?}");
    // Well-scaled data are formed as before: B = [1, 2], R = diag(2, 4) gives 1/2 + 4/4.
    assert_eq!(ok(weight(1, &[1.0, 2.0], &[2.0, 0.0, 0.0, 4.0]))[0], 1.5);
}

/// A factor whose weights the solver's exact scaling would take below the normal range is not
/// used (fuzzing: regressions/riccati-factored-weight-scaled-below-range). B = [1e-6, 1e300]ᵀ
/// with 2/r = 2e-300 gives S22 = 2e300 against Q = 1e-300·I, scaled by 2^−997 each way, which
/// took the weight 2e-300 to 0: the refinement solved the equation with S = 0 (P = Q/2).
#[test]
fn a_factor_scaled_below_the_range_is_not_used() {
    let (a, q) = ([-1.0, 0.0, 0.0, -1.0], [1e-300, 0.0, 0.0, 1e-300]);
    let (b, r) = ([1e-6, 1e300], 1e300);
    let mut s = [0.0; 4];
    ok(hinf_weight_dyn(2, 1, &b, r, 1e300, None, &mut s));
    let weights = [2.0 / r];
    let factor = WeightFactor { columns: &b, weights: FactorWeights::Diagonal(&weights), shift: 0.0 };
    let (mut plain, mut factored) = ([0.0; 4], [0.0; 4]);
    ok(solve_dyn(2, &a, &s, &q, None, &mut plain, &RiccatiSettings::default()));
    ok(solve_dyn_factored(2, &a, &s, &q, Some(&factor), None, &mut factored, &RiccatiSettings::default()));
    let (p, pf) = (SMatrix::<f64, 2, 2>::from_column_slice(&plain), SMatrix::<f64, 2, 2>::from_column_slice(&factored));
    assert!((p - pf).abs().max() <= 1e-13 * p.abs().max(), "plain {p} factored {pf}");
    // Not the Lyapunov solution Q/2 of S = 0: P22 solves −2p + 1e-300 − 2e300 p² = 0.
    let p22 = (-2.0 + (4.0 + 4.0 * s[3] * 1e-300).sqrt()) / (2.0 * s[3]);
    assert!((pf[(1, 1)] - p22).abs() <= 1e-3 * p22, "P22 = {:e}, expected ≈ {p22:e}", pf[(1, 1)]);
}
