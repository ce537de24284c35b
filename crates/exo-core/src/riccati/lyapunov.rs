//! The continuous Lyapunov equation Fᵀ X + X F = C (C symmetric) by Bartels–Stewart on the
//! real Schur form of F.
//!
//! Why Bartels–Stewart and not the Kronecker form: it is O(n³) in time and O(n²) in memory for
//! every order the solver serves (the 16×16 Kronecker system of n = 4 becomes 256×256 at
//! n = 16, 512 KiB of stack), it reuses the Schur kernel of the Hamiltonian, and the Schur form
//! of the closed loop F = A − S P it computes gives the eigenvalues of F for free — the
//! Newton iteration reads its Hurwitz margin from there.
//!
//! With F = U T Uᵀ (T quasi-triangular, U orthogonal): Tᵀ Y + Y T = Uᵀ C U, X = U Y Uᵀ. Y is
//! symmetric, so only its lower block triangle is solved for, block column by block column:
//! for blocks k ≥ l (sizes 1 or 2),
//!   T_kkᵀ Y_kl + Y_kl T_ll = G_kl − Σ_{i<k} T_ikᵀ Y_il − Σ_{j<l} Y_kj T_jl,
//! a 1×1 … 4×4 system solved by complete pivoting ([`super::dense::solve_small`]); a pivot below
//! ε·‖system‖ (λ_i(F) + λ_j(F) ≈ 0: the operator is singular) is reported.

use super::dense::{self, MatMut, MatRef};
use super::schur;

/// Why a Lyapunov solve failed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum LyapunovError {
    /// The QR iteration on F did not converge.
    NoConvergence,
    /// λ_i(F) + λ_j(F) = 0 numerically: the Lyapunov operator is singular.
    Singular,
}

/// What a successful solve reports besides X.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct LyapunovInfo {
    /// QR sweeps spent on the Schur form of F.
    pub sweeps: u32,
    /// max Re λ(F), read from the Schur form.
    pub max_real: f64,
}

/// Workspace of a Lyapunov solve: three n×n blocks.
pub(crate) struct LyapunovWork<'a> {
    pub t: MatMut<'a>,
    pub u: MatMut<'a>,
    pub w: MatMut<'a>,
}

/// Solves Fᵀ X + X F = C for the n×n `f` and symmetric `c`, writing X into `x`.
pub(crate) fn solve(
    n: usize,
    f: MatRef<'_>,
    c: MatRef<'_>,
    x: &mut MatMut<'_>,
    work: &mut LyapunovWork<'_>,
) -> Result<LyapunovInfo, LyapunovError> {
    let LyapunovWork { t, u, w } = work;
    dense::copy(n, n, f, t);
    schur::hessenberg(n, t, Some(u));
    let mut sweeps = 0;
    schur::hqr(n, t, Some(u), true, &mut sweeps).map_err(|()| LyapunovError::NoConvergence)?;
    let mut max_real = f64::NEG_INFINITY;
    for i in 0..n {
        max_real = max_real.max(t[(i, i)]);
    }
    // G = Uᵀ C U, into x (w = C U first).
    dense::matmul(n, n, n, c, u.rb(), w);
    dense::matmul_tn(n, n, n, u.rb(), w.rb(), x);
    solve_quasi_triangular(n, t.rb(), x)?;
    // X = U Y Uᵀ (w = U Y, x = w Uᵀ).
    dense::matmul(n, n, n, u.rb(), x.rb(), w);
    dense::matmul_nt(n, n, n, w.rb(), u.rb(), x);
    dense::symmetrize(n, x);
    Ok(LyapunovInfo { sweeps, max_real })
}

/// Solves Tᵀ Y + Y T = G in place (G symmetric in, Y symmetric out) for the quasi-triangular T.
pub(crate) fn solve_quasi_triangular(n: usize, t: MatRef<'_>, y: &mut MatMut<'_>) -> Result<(), LyapunovError> {
    let mut tnorm = 0.0f64;
    for j in 0..n {
        for i in 0..n.min(j + 2) {
            tnorm = tnorm.max(t[(i, j)].abs());
        }
    }
    let smin = (f64::EPSILON * tnorm).max(f64::MIN_POSITIVE / f64::EPSILON);
    let size = |k: usize| if k + 1 < n && t[(k + 1, k)] != 0.0 { 2 } else { 1 };
    let mut lb = 0;
    while lb < n {
        let q = size(lb);
        let mut kb = lb;
        while kb < n {
            let p = size(kb);
            // Right-hand side of the (kb, lb) block.
            let mut g = [[0.0f64; 2]; 2];
            for (a, row) in g.iter_mut().enumerate().take(p) {
                for (b, gv) in row.iter_mut().enumerate().take(q) {
                    let (r, s) = (kb + a, lb + b);
                    let mut v = y[(r, s)];
                    for i in 0..kb {
                        v -= t[(i, r)] * y[(i, s)];
                    }
                    for j in 0..lb {
                        v -= y[(r, j)] * t[(j, s)];
                    }
                    *gv = v;
                }
            }
            // T_kkᵀ Z + Z T_ll = G: unknown z_(a, b) at a + b p; row (a, b):
            // Σ_c T_kk[c, a] z_(c, b) + Σ_d z_(a, d) T_ll[d, b].
            let dim = p * q;
            let mut k = [[0.0f64; 4]; 4];
            let mut rhs = [0.0f64; 4];
            for b in 0..q {
                for a in 0..p {
                    let row = a + b * p;
                    for c in 0..p {
                        k[row][c + b * p] += t[(kb + c, kb + a)];
                    }
                    for d in 0..q {
                        k[row][a + d * p] += t[(lb + d, lb + b)];
                    }
                    rhs[row] = g[a][b];
                }
            }
            let (z, perturbed) = dense::solve_small(dim, k, rhs, smin);
            if perturbed {
                return Err(LyapunovError::Singular);
            }
            for b in 0..q {
                for a in 0..p {
                    let v = z[a + b * p];
                    y[(kb + a, lb + b)] = v;
                    y[(lb + b, kb + a)] = v;
                }
            }
            kb += p;
        }
        lb += q;
    }
    Ok(())
}
