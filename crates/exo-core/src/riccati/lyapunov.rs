//! The continuous Lyapunov equation Fᵀ X + X F = C (C symmetric), X symmetric.
//!
//! Two direct methods, chosen by the order alone (so the fixed-size and the dynamic entries,
//! at the same n, run the same code):
//!
//! - **n ≤ 4: the symmetric Kronecker form.** The n(n+1)/2 unknowns x_pq (p ≤ q) satisfy
//!   the n(n+1)/2 equations (i ≤ j) Σ_k F_ki x_kj + Σ_k x_ik F_kj = C_ij — a 10×10 system at
//!   n = 4 (the full Kronecker form would be 16×16), solved by Gaussian elimination with partial
//!   pivoting on the stack: ≈ 330 multiply-adds, no iteration. This is the warm path's
//!   Lyapunov solve at 1 kHz, where it is 2–3× cheaper than a Schur form of F.
//! - **n > 4: Bartels–Stewart** on the real Schur form of F: O(n³) time and O(n²) memory
//!   (the Kronecker system is O(n⁶): 136×136 at n = 16), reusing the Hamiltonian's Schur kernel.
//!
//! Bartels–Stewart: with F = U T Uᵀ (T quasi-triangular, U orthogonal): Tᵀ Y + Y T = Uᵀ C U, X = U Y Uᵀ. Y is
//! symmetric, so only its lower block triangle is solved for, block column by block column:
//! for blocks k ≥ l (sizes 1 or 2),
//!   T_kkᵀ Y_kl + Y_kl T_ll = G_kl − Σ_{i<k} T_ikᵀ Y_il − Σ_{j<l} Y_kj T_jl,
//! a 1×1 … 4×4 system solved by complete pivoting ([`super::dense::solve_small`]); a pivot below
//! ε·‖T‖ (λ_i(F) + λ_j(F) ≈ 0: the operator is singular) is reported; the Kronecker form
//! reports only a numerically zero pivot (below ε²·‖F‖), as a badly scaled regular system has
//! small pivots.

use super::dense::{self, MatMut, MatRef};
use super::schur;
use crate::float::running_max;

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
    /// QR sweeps spent on the Schur form of F (0 for the Kronecker form).
    pub sweeps: u32,
}

/// Largest order solved by the symmetric Kronecker form.
pub(crate) const KRONECKER_MAX_ORDER: usize = 4;
const KDIM: usize = KRONECKER_MAX_ORDER * (KRONECKER_MAX_ORDER + 1) / 2;
/// A stored row of the Kronecker system: KDIM coefficients, the right-hand side, and one
/// padding entry, so that `eliminate` updates whole rows in pairs of entries.
const ROW: usize = KDIM + 2;
// `eliminate` and `resolve` work in pairs up to an even end inside the storage.
const _: () = assert!(KDIM & 1 == 0 && ROW & 1 == 0);

/// Workspace of a Lyapunov solve: three n×n blocks, and the last Kronecker factorization
/// (for [`resolve`]).
pub(crate) struct LyapunovWork<'a, const LD: usize> {
    pub t: MatMut<'a, LD>,
    pub u: MatMut<'a, LD>,
    pub w: MatMut<'a, LD>,
    pub lu: &'a mut KroneckerLu,
}

/// The eliminated symmetric Kronecker system of the last F (n ≤ 4): U in the upper triangle
/// of the rows `k` (below it, and in the right-hand side's entry `KDIM`, scratch), the
/// multipliers below the diagonal of the rows `lower` (row r's multiplier of pivot step c in
/// `lower[r][c]`, interchanged with the rows as LAPACK's `dgetrf` does), the original index of
/// each final row in `order`, the pivots' reciprocals in `inv_pivot`; `dim` 0 until a
/// factorization succeeded.
#[derive(Clone)]
pub(crate) struct KroneckerLu {
    k: [[f64; ROW]; KDIM],
    lower: [[f64; KDIM]; KDIM],
    order: [usize; KDIM],
    inv_pivot: [f64; KDIM],
    dim: usize,
}

impl KroneckerLu {
    pub(crate) fn new() -> Self {
        Self { k: [[0.0; ROW]; KDIM], lower: [[0.0; KDIM]; KDIM], order: [0; KDIM], inv_pivot: [0.0; KDIM], dim: 0 }
    }

    /// Every entry set to `value`, the factorization invalidated (tests of kept workspaces).
    #[cfg(test)]
    pub(crate) fn fill(&mut self, value: f64) {
        *self = Self {
            k: [[value; ROW]; KDIM],
            lower: [[value; KDIM]; KDIM],
            order: [0; KDIM],
            inv_pivot: [value; KDIM],
            dim: 0,
        };
    }

    /// Forgets the factorization (a new equation: [`resolve`] must not replay the last one's).
    pub(crate) fn invalidate(&mut self) {
        self.dim = 0;
    }
}

/// Solves Fᵀ X + X F = C for the n×n `f` and symmetric `c`, writing X into `x`.
pub(crate) fn solve<const LD: usize>(
    n: usize,
    f: MatRef<'_, LD>,
    c: MatRef<'_, LD>,
    x: &mut MatMut<'_, LD>,
    work: &mut LyapunovWork<'_, LD>,
) -> Result<LyapunovInfo, LyapunovError> {
    work.lu.invalidate();
    if n == LD && LD <= KRONECKER_MAX_ORDER {
        kronecker(f, c, x, work.lu)?;
        return Ok(LyapunovInfo { sweeps: 0 });
    }
    let LyapunovWork { t, u, w, .. } = work;
    dense::copy(n, n, f, t);
    schur::hessenberg(n, t, Some(u));
    let mut sweeps = 0;
    schur::hqr(n, t, Some(u), true, &mut sweeps).map_err(|()| LyapunovError::NoConvergence)?;
    // G = Uᵀ C U, into x (w = C U first).
    dense::matmul(n, n, n, c, u.rb(), w);
    dense::matmul_tn(n, n, n, u.rb(), w.rb(), x);
    solve_quasi_triangular(n, t.rb(), x)?;
    // X = U Y Uᵀ (w = U Y, x = w Uᵀ).
    dense::matmul(n, n, n, u.rb(), x.rb(), w);
    dense::matmul_nt(n, n, n, w.rb(), u.rb(), x);
    dense::symmetrize(n, x);
    Ok(LyapunovInfo { sweeps })
}

/// Solves Tᵀ Y + Y T = G in place (G symmetric in, Y symmetric out) for the quasi-triangular T.
pub(crate) fn solve_quasi_triangular<const LD: usize>(
    n: usize,
    t: MatRef<'_, LD>,
    y: &mut MatMut<'_, LD>,
) -> Result<(), LyapunovError> {
    let mut tnorm = 0.0f64;
    for j in 0..n {
        for i in 0..n.min(j + 2) {
            tnorm = running_max(tnorm, t[(i, j)].abs());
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

/// Index of the unknown x_pq = x_qp in the packed upper triangle (column by column):
/// `PACKED[p][q]` = q(q+1)/2 + p for p ≤ q. The index does not depend on n.
const PACKED: [[usize; KRONECKER_MAX_ORDER]; KRONECKER_MAX_ORDER] =
    [[0, 1, 3, 6], [1, 2, 4, 7], [3, 4, 5, 8], [6, 7, 8, 9]];

/// `PACKED[p][q]`; every entry is < KDIM, and `min` shows it to the compiler (no bounds check
/// left to panic).
#[inline(always)]
fn packed(p: usize, q: usize) -> usize {
    PACKED[p][q].min(KDIM - 1)
}

/// Fᵀ X + X F = C for n = LD ≤ [`KRONECKER_MAX_ORDER`] by the symmetric Kronecker form (the
/// order a compile-time constant, so every loop below has constant bounds). The system is
/// stored by rows (`k[row][col]`, the right-hand side as entry `KDIM`): a row interchange moves
/// two whole rows, and each elimination update runs along a contiguous row in aligned pairs,
/// so that every load of a pair reads what one earlier store of a pair wrote. (Stored by
/// columns, each interchange wrote single entries that the next pair loads straddled, and
/// the elimination spent half the warm solve's time waiting on memory.) The factorization
/// stays in `lu`.
fn kronecker<const LD: usize>(
    f: MatRef<'_, LD>,
    c: MatRef<'_, LD>,
    x: &mut MatMut<'_, LD>,
    lu: &mut KroneckerLu,
) -> Result<(), LyapunovError> {
    let n = LD.min(KRONECKER_MAX_ORDER);
    let dim = kronecker_dim::<LD>();
    let KroneckerLu { k, lower, order, inv_pivot, .. } = lu;
    *order = core::array::from_fn(|i| i);
    equations::<0, LD>(f, c, k);
    equations::<1, LD>(f, c, k);
    equations::<2, LD>(f, c, k);
    equations::<3, LD>(f, c, k);
    // Scale of the system: every coefficient is a sum of at most 4 entries of F.
    let mut big = 0.0f64;
    for j in 0..n {
        for i in 0..n {
            big = running_max(big, f[(i, j)].abs());
        }
    }
    // Only a numerically zero pivot is refused: a badly scaled but regular system has small
    // pivots, and the callers judge the step by its residual anyway.
    let tiny = f64::EPSILON * f64::EPSILON * 4.0 * big * dim as f64;
    // One elimination step per pivot column, the column index a constant of each call so that
    // the short inner loops are fully unrolled (they were dominated by loop control).
    let mut lu_step = Elimination { k, lower, order, inv_pivot, dim, tiny };
    lu_step.eliminate::<0>()?;
    lu_step.eliminate::<1>()?;
    lu_step.eliminate::<2>()?;
    lu_step.eliminate::<3>()?;
    lu_step.eliminate::<4>()?;
    lu_step.eliminate::<5>()?;
    lu_step.eliminate::<6>()?;
    lu_step.eliminate::<7>()?;
    lu_step.eliminate::<8>()?;
    lu_step.eliminate::<9>()?;
    lu.dim = dim;
    let rhs = core::array::from_fn(|r| lu.k[r][KDIM]);
    back_substitute(lu, rhs, x);
    Ok(())
}

/// The rows (i, J), i ≤ J, of the symmetric Kronecker system of [`kronecker`] (each row
/// whole, into `k`): Σ_l F_li x_lJ + Σ_l x_il F_lJ = C_iJ. J a constant of each call, so that
/// the loops unroll and every index is a constant; nothing when J ≥ n.
#[inline(always)]
fn equations<const J: usize, const LD: usize>(f: MatRef<'_, LD>, c: MatRef<'_, LD>, k: &mut [[f64; ROW]; KDIM]) {
    let n = LD.min(KRONECKER_MAX_ORDER);
    if J >= n {
        return;
    }
    for i in 0..=J {
        let mut row = [0.0f64; ROW];
        for l in 0..n {
            row[packed(l, J)] += f[(l, i)];
            row[packed(i, l)] += f[(l, J)];
        }
        row[KDIM] = c[(i, J)];
        k[packed(i, J)] = row;
    }
}

/// The system's order at n = LD ≤ 4: a compile-time constant, so that the loops over it unroll.
const fn kronecker_dim<const LD: usize>() -> usize {
    let n = if LD < KRONECKER_MAX_ORDER { LD } else { KRONECKER_MAX_ORDER };
    n * (n + 1) / 2
}

/// X from U x = `rhs` (the eliminated right-hand side), unpacked symmetric.
/// By columns of U: each unknown, once known, is eliminated from all the rows above at once
/// (independent lanes), so the chain of dependent operations is two multiplications and a
/// subtraction per unknown (the pivots' reciprocals are at hand), where the row-by-row dot
/// products chained every product and a division.
#[allow(clippy::needless_range_loop)] // as in `eliminate`: the index loops unroll, iterators did not
fn back_substitute<const LD: usize>(lu: &KroneckerLu, rhs: [f64; KDIM], x: &mut MatMut<'_, LD>) {
    let (k, dim) = (&lu.k, kronecker_dim::<LD>());
    let mut sol = rhs;
    for r in (0..dim).rev() {
        let v = sol[r] * lu.inv_pivot[r];
        for i in 0..r {
            sol[i] -= k[i][r] * v;
        }
        sol[r] = v;
    }
    let n = LD.min(KRONECKER_MAX_ORDER);
    for j in 0..n {
        for i in 0..=j {
            let v = sol[packed(i, j)];
            x[(i, j)] = v;
            x[(j, i)] = v;
        }
    }
}

/// Fᵀ X + X F = C with the F of the last successful Kronecker solve in `work` (a chord step:
/// the elimination replayed on the new right-hand side, ≈ 100 multiply-adds instead of ≈ 430).
/// `false` (X untouched) when there is none.
#[allow(clippy::needless_range_loop)] // as in `eliminate`: the index loops unroll, iterators did not
pub(crate) fn resolve<const LD: usize>(
    c: MatRef<'_, LD>,
    x: &mut MatMut<'_, LD>,
    work: &mut LyapunovWork<'_, LD>,
) -> bool {
    let lu = &mut work.lu;
    let dim = kronecker_dim::<LD>();
    if lu.dim != dim || LD > KRONECKER_MAX_ORDER {
        return false;
    }
    let n = LD.min(KRONECKER_MAX_ORDER);
    let mut b = [0.0f64; KDIM];
    for j in 0..n {
        for i in 0..=j {
            b[packed(i, j)] = c[(i, j)];
        }
    }
    // The interchanges all at once (each row where the elimination left it), then the
    // eliminations in the order `eliminate` applied them: each row meets the same operations
    // as there, so the result has the bits of a fresh solve. In registers, with every index a
    // constant: the interchanges one by one went through memory on the chain of dependent
    // operations.
    let mut y: [f64; KDIM] = core::array::from_fn(|i| b[lu.order[i].min(KDIM - 1)]);
    for col in 0..dim {
        let pivot = y[col];
        for r in col + 1..dim {
            y[r] -= lu.lower[r][col] * pivot;
        }
    }
    back_substitute(lu, y, x);
    true
}

/// The factorization in progress: the system's rows and the factors' storage of
/// [`KroneckerLu`], its order, and the smallest pivot accepted.
struct Elimination<'a> {
    k: &'a mut [[f64; ROW]; KDIM],
    lower: &'a mut [[f64; KDIM]; KDIM],
    order: &'a mut [usize; KDIM],
    inv_pivot: &'a mut [f64; KDIM],
    dim: usize,
    tiny: f64,
}

impl Elimination<'_> {
    /// Gaussian elimination with partial pivoting on pivot column `COL`, the interchange into
    /// `order` and `lower`, the multipliers into `lower`'s column COL; nothing when COL ≥ dim.
    ///
    /// The rows below the pivot are updated from the even column `COL & !1` to the end of the
    /// storage, so that the update runs in aligned pairs: the one or two columns it covers at
    /// or left of the pivot column are scratch from here on (their multipliers are in `lower`).
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // index loops with constant bounds: these unroll, iterators did not
    fn eliminate<const COL: usize>(&mut self) -> Result<(), LyapunovError> {
        let (k, dim) = (&mut *self.k, self.dim);
        if COL >= dim {
            return Ok(());
        }
        // The first row of largest |k[r][COL]| (r ≥ COL): two interleaved scans, then the larger
        // of their results (the lower row on a tie), half the chain of compares of one scan.
        let (mut even, mut even_row) = (k[COL][COL].abs(), COL);
        let (mut odd, mut odd_row) = (f64::NEG_INFINITY, COL + 1);
        for r in (COL + 2..dim).step_by(2) {
            let v = k[r][COL].abs();
            if v > even {
                even = v;
                even_row = r;
            }
        }
        for r in (COL + 1..dim).step_by(2) {
            let v = k[r][COL].abs();
            if v > odd {
                odd = v;
                odd_row = r;
            }
        }
        let (best, row) =
            if odd > even || (odd == even && odd_row < even_row) { (odd, odd_row) } else { (even, even_row) };
        if !(best > self.tiny) {
            return Err(LyapunovError::Singular);
        }
        let row = row.min(KDIM - 1);
        k.swap(COL, row);
        self.lower.swap(COL, row);
        self.order.swap(COL, row);
        let (above, below) = k.split_at_mut(COL + 1);
        let Some(pivot_row) = above.last() else { return Err(LyapunovError::Singular) };
        let inv = 1.0 / pivot_row[COL];
        self.inv_pivot[COL] = inv;
        let start = COL & !1;
        for r in COL + 1..dim {
            let update = &mut below[r - COL - 1];
            let factor = update[COL] * inv;
            self.lower[r][COL] = factor;
            for c in start..ROW {
                update[c] -= factor * pivot_row[c];
            }
        }
        Ok(())
    }
}
