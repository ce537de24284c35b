//! Column-major dense kernels: the storage every Riccati kernel works in.
//!
//! A view is an array of NC columns `[[f64; LD]; NC]` (NC = LD unless said otherwise) with a
//! runtime active order (n ≤ LD): element (i, j) is `cols[j][i]`. Both dimensions are
//! compile-time constants, so with the engine instantiated at n = LD every loop bound is a
//! constant and the compiler folds the index arithmetic and drops the bounds checks; the
//! solver's entry points check once that n fits the capacity, so every index below is in range
//! by construction. Where the compiler cannot see that, the indexing clamps to the storage
//! instead of checking: no path of the solver can panic, and the integration test
//! `tests/no_panic.rs` proves it at link time (a debug build asserts the indices instead).

use core::ops::{Index, IndexMut};

use crate::float::running_max;

/// A read-only column-major view.
#[derive(Clone, Copy)]
pub(crate) struct MatRef<'a, const LD: usize, const NC: usize = LD> {
    cols: &'a [[f64; LD]; NC],
}

/// A mutable column-major view.
pub(crate) struct MatMut<'a, const LD: usize, const NC: usize = LD> {
    cols: &'a mut [[f64; LD]; NC],
}

impl<'a, const LD: usize, const NC: usize> MatRef<'a, LD, NC> {
    pub(crate) fn new(cols: &'a [[f64; LD]; NC]) -> Self {
        Self { cols }
    }
}

impl<'a, const LD: usize, const NC: usize> MatMut<'a, LD, NC> {
    pub(crate) fn new(cols: &'a mut [[f64; LD]; NC]) -> Self {
        Self { cols }
    }

    pub(crate) fn rb(&self) -> MatRef<'_, LD, NC> {
        MatRef { cols: self.cols }
    }

    /// Column `j`, rows `r0..r1`, as a contiguous slice (empty when out of range).
    #[inline(always)]
    pub(crate) fn col_mut(&mut self, j: usize, r0: usize, r1: usize) -> &mut [f64] {
        self.cols.get_mut(j).and_then(|c| c.get_mut(r0..r1)).unwrap_or_default()
    }

    /// Columns `c0..c1` (empty when out of range).
    #[inline(always)]
    pub(crate) fn columns_mut(&mut self, c0: usize, c1: usize) -> &mut [[f64; LD]] {
        self.cols.get_mut(c0..c1).unwrap_or_default()
    }
}

/// (i, j) clamped into the LD × NC storage: the identity on every index the solver forms (a
/// debug build asserts that), and a proof of range to the compiler where it cannot see one —
/// one compare-and-move in place of a bounds check that would end in a panic.
#[inline(always)]
fn clamped<const LD: usize, const NC: usize>(i: usize, j: usize) -> (usize, usize) {
    debug_assert!(i < LD && j < NC, "index ({i}, {j}) outside {LD}×{NC}");
    (i.min(LD.saturating_sub(1)), j.min(NC.saturating_sub(1)))
}

impl<const LD: usize, const NC: usize> Index<(usize, usize)> for MatRef<'_, LD, NC> {
    type Output = f64;
    #[inline(always)]
    fn index(&self, (i, j): (usize, usize)) -> &f64 {
        let (i, j) = clamped::<LD, NC>(i, j);
        &self.cols[j][i]
    }
}

impl<const LD: usize, const NC: usize> Index<(usize, usize)> for MatMut<'_, LD, NC> {
    type Output = f64;
    #[inline(always)]
    fn index(&self, (i, j): (usize, usize)) -> &f64 {
        let (i, j) = clamped::<LD, NC>(i, j);
        &self.cols[j][i]
    }
}

impl<const LD: usize, const NC: usize> IndexMut<(usize, usize)> for MatMut<'_, LD, NC> {
    #[inline(always)]
    fn index_mut(&mut self, (i, j): (usize, usize)) -> &mut f64 {
        let (i, j) = clamped::<LD, NC>(i, j);
        &mut self.cols[j][i]
    }
}

/// √(a² + b²): the plain formula when it cannot overflow or underflow, libm's otherwise.
#[inline(always)]
pub(crate) fn hypot(a: f64, b: f64) -> f64 {
    let s = a * a + b * b;
    if s < 1e300 && s > 1e-290 {
        crate::float::sqrt(s)
    } else {
        libm::hypot(a, b)
    }
}

/// `dst = src` on the leading `rows × cols` block.
#[inline]
pub(crate) fn copy<const L1: usize, const L2: usize>(
    rows: usize,
    cols: usize,
    src: MatRef<'_, L1>,
    dst: &mut MatMut<'_, L2>,
) {
    for j in 0..cols {
        for i in 0..rows {
            dst[(i, j)] = src[(i, j)];
        }
    }
}

/// `c = a b` with `a` m×k and `b` k×p.
#[inline]
pub(crate) fn matmul<const LD: usize>(
    m: usize,
    k: usize,
    p: usize,
    a: MatRef<'_, LD>,
    b: MatRef<'_, LD>,
    c: &mut MatMut<'_, LD>,
) {
    // Each column is summed in a local array (registers at small LD), not through `c`.
    for j in 0..p {
        let mut col = [0.0f64; LD];
        for l in 0..k {
            let blj = b[(l, j)];
            for (i, v) in col.iter_mut().enumerate().take(m) {
                *v += a[(i, l)] * blj;
            }
        }
        for (i, &v) in col.iter().enumerate().take(m) {
            c[(i, j)] = v;
        }
    }
}

/// `c = aᵀ b` with `a` k×m and `b` k×p.
#[inline]
pub(crate) fn matmul_tn<const LD: usize>(
    m: usize,
    k: usize,
    p: usize,
    a: MatRef<'_, LD>,
    b: MatRef<'_, LD>,
    c: &mut MatMut<'_, LD>,
) {
    for j in 0..p {
        for i in 0..m {
            let mut s = 0.0;
            for l in 0..k {
                s += a[(l, i)] * b[(l, j)];
            }
            c[(i, j)] = s;
        }
    }
}

/// `c = a bᵀ` with `a` m×k and `b` p×k.
#[inline]
pub(crate) fn matmul_nt<const LD: usize>(
    m: usize,
    k: usize,
    p: usize,
    a: MatRef<'_, LD>,
    b: MatRef<'_, LD>,
    c: &mut MatMut<'_, LD>,
) {
    for j in 0..p {
        for i in 0..m {
            c[(i, j)] = 0.0;
        }
        for l in 0..k {
            let bjl = b[(j, l)];
            for i in 0..m {
                c[(i, j)] += a[(i, l)] * bjl;
            }
        }
    }
}

/// Σ term(i, j) over the leading `rows × cols` block, in one partial sum per row. The rows are
/// independent lanes (vector registers), so the chain of dependent additions is `cols` long,
/// not `rows·cols` as in a single running sum (the compiler may not reassociate one): these
/// small kernels are bound by such chains, not by arithmetic.
#[inline(always)]
pub(crate) fn lane_sum<const LD: usize>(rows: usize, cols: usize, term: impl Fn(usize, usize) -> f64) -> f64 {
    let mut lanes = [0.0f64; LD];
    for j in 0..cols {
        for (i, lane) in lanes.iter_mut().enumerate().take(rows) {
            *lane += term(i, j);
        }
    }
    lanes.iter().sum()
}

/// The Frobenius norm of the leading `rows × cols` block of entries `entry(i, j)`: the plain
/// sum of squares while it lies safely inside the range, else (entries below ≈ 1e-145, whose
/// squares lose bits or vanish, or a sum that overflows) recomputed scaled by the largest entry
/// ([`norm_rescaled`]), so that tiny and huge data keep their norms. NaN stays NaN.
#[inline(always)]
pub(crate) fn norm_of<const LD: usize>(rows: usize, cols: usize, entry: impl Fn(usize, usize) -> f64) -> f64 {
    let ss = lane_sum::<LD>(rows, cols, |i, j| {
        let v = entry(i, j);
        v * v
    });
    if ss > 1e-290 && ss < 1e300 {
        crate::float::sqrt(ss)
    } else {
        norm_rescaled::<LD>(rows, cols, ss, entry)
    }
}

/// [`norm_of`] outside the safe range of the plain sum of squares `ss`: ‖entry / m‖_F · m with
/// m the largest |entry| (0 for a zero block, ∞ with an infinite entry).
#[cold]
fn norm_rescaled<const LD: usize>(rows: usize, cols: usize, ss: f64, entry: impl Fn(usize, usize) -> f64) -> f64 {
    if ss.is_nan() {
        return ss;
    }
    let mut big = 0.0f64;
    for j in 0..cols {
        for i in 0..rows {
            let v = entry(i, j).abs();
            if v > big {
                big = v;
            }
        }
    }
    if big == 0.0 || !big.is_finite() {
        return big;
    }
    big * crate::float::sqrt(lane_sum::<LD>(rows, cols, |i, j| {
        let v = entry(i, j) / big;
        v * v
    }))
}

/// Frobenius norm of the leading `rows × cols` block ([`norm_of`]).
#[inline]
pub(crate) fn frobenius<const LD: usize>(rows: usize, cols: usize, a: MatRef<'_, LD>) -> f64 {
    norm_of::<LD>(rows, cols, |i, j| a[(i, j)])
}

/// max |a_ij| over the leading `rows × cols` block (NaN entries are skipped: a compare the
/// compiler vectorizes, where `f64::max`'s NaN rule would not).
#[inline]
pub(crate) fn max_abs<const LD: usize>(rows: usize, cols: usize, a: MatRef<'_, LD>) -> f64 {
    let mut m = 0.0f64;
    for j in 0..cols {
        for i in 0..rows {
            let v = a[(i, j)].abs();
            if v > m {
                m = v;
            }
        }
    }
    m
}

/// Whether every entry of the leading `rows × cols` block is finite.
#[inline]
pub(crate) fn all_finite<const LD: usize>(rows: usize, cols: usize, a: MatRef<'_, LD>) -> bool {
    lane_sum::<LD>(rows, cols, |i, j| a[(i, j)] * 0.0) == 0.0
}

/// `a ← (a + aᵀ)/2` on the leading n×n block.
#[inline]
pub(crate) fn symmetrize<const LD: usize>(n: usize, a: &mut MatMut<'_, LD>) {
    for j in 0..n {
        for i in j + 1..n {
            let m = 0.5 * (a[(i, j)] + a[(j, i)]);
            a[(i, j)] = m;
            a[(j, i)] = m;
        }
    }
}

/// The 1-norm (largest column sum) of the leading `rows × cols` block.
#[inline]
pub(crate) fn norm_one<const LD: usize>(rows: usize, cols: usize, a: MatRef<'_, LD>) -> f64 {
    let mut best = 0.0f64;
    for j in 0..cols {
        let mut s = 0.0;
        for i in 0..rows {
            s += a[(i, j)].abs();
        }
        best = running_max(best, s);
    }
    best
}

/// The ∞-norm (largest row sum) of the leading `rows × cols` block.
#[inline]
pub(crate) fn norm_inf<const LD: usize>(rows: usize, cols: usize, a: MatRef<'_, LD>) -> f64 {
    let mut best = 0.0f64;
    for i in 0..rows {
        let mut s = 0.0;
        for j in 0..cols {
            s += a[(i, j)].abs();
        }
        best = running_max(best, s);
    }
    best
}

/// Gaussian elimination with partial pivoting on `a` (n×n), applied to the `nrhs` columns of
/// `b` at the same time (row swaps act on whole rows, so no pivot vector is stored), then back
/// substitution: on return `b` holds a⁻¹ b. `Err(())` on an exactly zero pivot.
pub(crate) fn gauss_solve<const LD: usize, const NB: usize>(
    n: usize,
    a: &mut MatMut<'_, LD>,
    b: &mut MatMut<'_, LD, NB>,
    nrhs: usize,
) -> Result<(), ()> {
    // The whole arrays with constant orders (the loops unroll), any other size as it comes.
    if n == LD && nrhs == NB {
        eliminate_and_substitute(LD, a, b, NB)
    } else {
        eliminate_and_substitute(n, a, b, nrhs)
    }
}

#[inline(always)]
fn eliminate_and_substitute<const LD: usize, const NB: usize>(
    n: usize,
    a: &mut MatMut<'_, LD>,
    b: &mut MatMut<'_, LD, NB>,
    nrhs: usize,
) -> Result<(), ()> {
    for k in 0..n {
        let mut p = k;
        let mut best = a[(k, k)].abs();
        for i in k + 1..n {
            let v = a[(i, k)].abs();
            if v > best {
                best = v;
                p = i;
            }
        }
        if best == 0.0 || !best.is_finite() {
            return Err(());
        }
        if p != k {
            for j in k..n {
                let t = a[(k, j)];
                a[(k, j)] = a[(p, j)];
                a[(p, j)] = t;
            }
            for j in 0..nrhs {
                let t = b[(k, j)];
                b[(k, j)] = b[(p, j)];
                b[(p, j)] = t;
            }
        }
        let inv = 1.0 / a[(k, k)];
        for i in k + 1..n {
            let l = a[(i, k)] * inv;
            if l != 0.0 {
                a[(i, k)] = l;
                for j in k + 1..n {
                    a[(i, j)] -= l * a[(k, j)];
                }
                for j in 0..nrhs {
                    b[(i, j)] -= l * b[(k, j)];
                }
            }
        }
    }
    for j in 0..nrhs {
        for i in (0..n).rev() {
            let mut s = b[(i, j)];
            for l in i + 1..n {
                s -= a[(i, l)] * b[(l, j)];
            }
            b[(i, j)] = s / a[(i, i)];
        }
    }
    Ok(())
}

/// Solves the `dim`×`dim` system `k x = b` (dim ≤ 4, `k` row-major) by Gaussian elimination
/// with complete pivoting, replacing a pivot smaller than `smin` by `smin` (as LAPACK dlasy2).
/// Returns the solution and whether a pivot was perturbed (the system is numerically singular).
pub(crate) fn solve_small(dim: usize, mut k: [[f64; 4]; 4], mut b: [f64; 4], smin: f64) -> ([f64; 4], bool) {
    let dim = dim.min(4);
    let mut perm = [0usize, 1, 2, 3];
    let mut perturbed = false;
    for i in 0..dim {
        let (mut ip, mut jp, mut best) = (i, i, -1.0f64);
        for (r, row) in k.iter().enumerate().take(dim).skip(i) {
            for (c, v) in row.iter().enumerate().take(dim).skip(i) {
                if v.abs() > best {
                    best = v.abs();
                    ip = r;
                    jp = c;
                }
            }
        }
        // ip, jp < dim ≤ 4; `min` shows the compiler that the swaps stay in range.
        let (ip, jp) = (ip.min(3), jp.min(3));
        k.swap(i, ip);
        b.swap(i, ip);
        if jp != i {
            for row in k.iter_mut() {
                row.swap(i, jp);
            }
            perm.swap(i, jp);
        }
        if !(k[i][i].abs() >= smin) {
            k[i][i] = smin;
            perturbed = true;
        }
        let piv = k[i][i];
        let pivot_row = k[i];
        for r in i + 1..dim {
            let l = k[r][i] / piv;
            b[r] -= l * b[i];
            for c in i + 1..dim {
                k[r][c] -= l * pivot_row[c];
            }
        }
    }
    let mut x = [0.0; 4];
    for i in (0..dim).rev() {
        let mut s = b[i];
        for c in i + 1..dim {
            s -= k[i][c] * x[c];
        }
        x[i] = s / k[i][i];
    }
    let mut out = [0.0; 4];
    for (xi, &p) in x.iter().zip(&perm).take(dim) {
        if let Some(o) = out.get_mut(p) {
            *o = *xi;
        }
    }
    (out, perturbed)
}

/// Eigenvalues of the symmetric n×n matrix `a` (destroyed): Householder tridiagonalization,
/// then the implicit symmetric QR iteration with Wilkinson shifts (Golub & Van Loan, alg. 8.3.3),
/// eigenvalues only. `d` and `e` are workspace; on return `d[..n]` holds the
/// eigenvalues (unsorted). `Err(())` if the iteration cap (30 n steps) is hit.
pub(crate) fn symmetric_eigenvalues<const LD: usize>(
    n: usize,
    a: &mut MatMut<'_, LD>,
    d: &mut [f64; LD],
    e: &mut [f64; LD],
) -> Result<(), ()> {
    let n = n.min(LD);
    if n == 0 {
        return Ok(());
    }
    for k in 0..n.saturating_sub(2) {
        let alpha = a[(k + 1, k)];
        let mut sigma = 0.0;
        for i in k + 2..n {
            sigma += a[(i, k)] * a[(i, k)];
        }
        if sigma == 0.0 {
            e[k] = alpha;
            continue;
        }
        let norm = crate::float::sqrt(alpha * alpha + sigma);
        let beta = if alpha <= 0.0 { norm } else { -norm };
        let v0 = alpha - beta;
        a[(k + 1, k)] = v0;
        let tau = 2.0 / (v0 * v0 + sigma);
        // p = τ A22 v (kept in d), then w = p − (τ/2)(vᵀp) v.
        let mut vtp = 0.0;
        for i in k + 1..n {
            let mut s = 0.0;
            for j in k + 1..n {
                s += a[(i, j)] * a[(j, k)];
            }
            d[i] = tau * s;
            vtp += a[(i, k)] * d[i];
        }
        let kk = 0.5 * tau * vtp;
        for i in k + 1..n {
            d[i] -= kk * a[(i, k)];
        }
        for j in k + 1..n {
            for i in k + 1..n {
                a[(i, j)] -= a[(i, k)] * d[j] + d[i] * a[(j, k)];
            }
        }
        e[k] = beta;
    }
    if n >= 2 {
        e[n - 2] = a[(n - 1, n - 2)];
    }
    for i in 0..n {
        d[i] = a[(i, i)];
    }
    e[n - 1] = 0.0;

    let eps = f64::EPSILON;
    let mut hi = n - 1;
    let mut steps = 0usize;
    while hi > 0 {
        for i in 0..hi {
            if e[i].abs() <= eps * (d[i].abs() + d[i + 1].abs()) || e[i].abs() < f64::MIN_POSITIVE {
                e[i] = 0.0;
            }
        }
        if e[hi - 1] == 0.0 {
            hi -= 1;
            continue;
        }
        let mut lo = hi - 1;
        while lo > 0 && e[lo - 1] != 0.0 {
            lo -= 1;
        }
        steps += 1;
        if steps > 30 * n {
            return Err(());
        }
        let dd = 0.5 * (d[hi - 1] - d[hi]);
        let eh = e[hi - 1];
        let root = hypot(dd, eh);
        let mu = d[hi] - eh * eh / (dd + if dd >= 0.0 { root } else { -root });
        let mut x = d[lo] - mu;
        let mut z = e[lo];
        for k in lo..hi {
            let r = hypot(x, z);
            let (c, s) = if r == 0.0 { (1.0, 0.0) } else { (x / r, z / r) };
            if k > lo {
                e[k - 1] = r;
            }
            let (p, b, q) = (d[k], e[k], d[k + 1]);
            d[k] = c * c * p + 2.0 * c * s * b + s * s * q;
            d[k + 1] = s * s * p - 2.0 * c * s * b + c * c * q;
            e[k] = c * s * (q - p) + (c * c - s * s) * b;
            if k + 1 < hi {
                z = s * e[k + 1];
                e[k + 1] *= c;
                x = e[k];
            }
        }
    }
    Ok(())
}

/// The exponent e of x = m·2^e with ½ ≤ |m| < 1 (libm's `frexp`), read from the bits of a
/// normal x: on every solve's path, where `frexp` costs a call and its subnormal handling.
pub(crate) fn binary_exponent(x: f64) -> i32 {
    if x.is_normal() {
        ((x.to_bits() >> 52) & 0x7ff) as i32 - 1022
    } else {
        libm::frexp(x).1
    }
}

/// 2^j, exactly, for −1022 ≤ j ≤ 1023.
pub(crate) const fn pow2(j: i32) -> f64 {
    f64::from_bits(((1023 + j) as u64) << 52)
}

/// x·2^k for |k| ≤ 4088, in four powers of two of one sign (a single one overflows beyond
/// ±1023): exact while the result is a normal number, the intermediate values moving
/// monotonically towards it.
pub(crate) fn times_pow2(x: f64, k: i32) -> f64 {
    let quarter = k / 4;
    x * pow2(quarter) * pow2(quarter) * pow2(quarter) * pow2(k - 3 * quarter)
}

#[cfg(test)]
mod tests {
    use super::binary_exponent;

    #[test]
    fn binary_exponent_is_frexps() {
        let mut x = f64::MAX;
        while x > 0.0 {
            for v in [x, -x, x * 0.75, x * 0.5000001] {
                assert_eq!(binary_exponent(v), libm::frexp(v).1, "{v:e}");
            }
            x *= 0.3;
        }
        for v in [f64::MIN_POSITIVE, 5e-324, 1e-310, 1.0, 0.5, 0.9999999999999999] {
            assert_eq!(binary_exponent(v), libm::frexp(v).1, "{v:e}");
        }
    }
}
