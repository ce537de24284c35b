//! Real Schur form and its reordering, following LAPACK's small-matrix routines:
//!
//! - [`hessenberg`]: Householder reduction to upper Hessenberg form (dgehd2), accumulating the
//!   orthogonal factor (dorghr);
//! - [`hqr`]: the Francis double-shift QR iteration with the Ahues–Tisseur deflation criterion and
//!   exceptional shifts every 10 iterations without deflation (dlahqr), 2×2 blocks standardized
//!   by [`lanv2`] (dlanv2);
//! - [`reorder_stable`]: moves the eigenvalues with Re λ < 0 to the top by swapping adjacent 1×1
//!   and 2×2 blocks with the Bai–Demmel direct method (dtrsen → dtrexc → dlaexc), rejecting a swap
//!   that fails the standard stability test (the swapped-out block's residual exceeds
//!   10 ε ‖D‖_max, D the 2×2…4×4 block being swapped);
//! - [`hessenberg_charpoly`], [`hamiltonian_shifts`], [`deflate_unstable`]: the ordering by
//!   shifts instead of swaps — the Hamiltonian's unstable eigenvalues estimated from its
//!   characteristic polynomial, then deflated at the bottom by QR sweeps with them as shifts;
//! - [`balance_symplectic`]: the diagonal scaling of a Hamiltonian by powers of two that keeps it
//!   Hamiltonian (dgebal on H, averaged into D = diag(E, E⁻¹)).
//!
//! The quasi-triangular result T has 1×1 blocks (real eigenvalues) and standardized 2×2 blocks
//! [[a, b], [c, a]] with b c < 0 (a complex pair a ± i√|bc|), so the real part of every eigenvalue
//! sits on the diagonal of T.

use super::dense::{binary_exponent, hypot, pow2, MatMut, MatRef};
use crate::float::{running_max, running_min};

const EPS: f64 = f64::EPSILON;
const SAFMIN: f64 = f64::MIN_POSITIVE;

/// Plane rotation of the rows/columns x, y: x ← c x + s y, y ← c y − s x (BLAS drot).
#[inline(always)]
fn rot(x: &mut f64, y: &mut f64, c: f64, s: f64) {
    let (a, b) = (*x, *y);
    *x = c * a + s * b;
    *y = c * b - s * a;
}

/// Rotates rows `r1`, `r2` of `t` over the columns `c0..c1`.
fn rot_rows<const LD: usize>(t: &mut MatMut<'_, LD>, r1: usize, r2: usize, c0: usize, c1: usize, c: f64, s: f64) {
    for j in c0..c1 {
        let (mut x, mut y) = (t[(r1, j)], t[(r2, j)]);
        rot(&mut x, &mut y, c, s);
        t[(r1, j)] = x;
        t[(r2, j)] = y;
    }
}

/// Rotates columns `k1`, `k2` of `t` over the rows `r0..r1`.
fn rot_cols<const LD: usize>(t: &mut MatMut<'_, LD>, k1: usize, k2: usize, r0: usize, r1: usize, c: f64, s: f64) {
    for i in r0..r1 {
        let (mut x, mut y) = (t[(i, k1)], t[(i, k2)]);
        rot(&mut x, &mut y, c, s);
        t[(i, k1)] = x;
        t[(i, k2)] = y;
    }
}

/// Sum of squares of `x`, and whether it is safely inside the floating-point range (no
/// overflow, no loss to underflow), so that its square root is accurate.
#[inline(always)]
fn sum_squares(alpha: f64, x: &[f64]) -> (f64, bool) {
    let mut s = alpha * alpha;
    for v in x {
        s += v * v;
    }
    (s, s < 1e300 && s > 1e-290)
}

/// Euclidean norm of [α, x], rescaled by the largest entry only when the plain sum of squares
/// would overflow or underflow.
#[cold]
fn scaled_norm(alpha: f64, x: &[f64]) -> f64 {
    let big = x.iter().fold(alpha.abs(), |m, v| running_max(m, v.abs()));
    if big == 0.0 || !big.is_finite() {
        return big;
    }
    let mut s = (alpha / big) * (alpha / big);
    for v in x {
        let r = v / big;
        s += r * r;
    }
    big * crate::float::sqrt(s)
}

/// Householder reflector (LAPACK dlarfg): given α and x, finds β, τ and v = [1, v₂…] with
/// (I − τ v vᵀ)[α; x] = [β; 0], β = −sign(α)‖[α; x]‖. Overwrites `alpha` with β and `x` with
/// v₂…; returns τ (0 when x = 0: the identity).
#[inline]
pub(crate) fn larfg(alpha: &mut f64, x: &mut [f64]) -> f64 {
    let (xs, _) = sum_squares(0.0, x);
    if xs == 0.0 {
        return 0.0;
    }
    let a = *alpha;
    let (s, safe) = sum_squares(a, x);
    // Inside the safe range √s is positive and finite; only the rescaled norm needs the check.
    let norm = if safe { crate::float::sqrt(s) } else { scaled_norm(a, x) };
    if !safe && (!(norm > 0.0) || !norm.is_finite()) {
        return 0.0;
    }
    let beta = -f64::copysign(norm, a);
    // One division: with w = 1/(β(α − β)), τ = (β − α)/β = −(α − β)² w and 1/(α − β) = β w.
    let amb = a - beta;
    let w = 1.0 / (beta * amb);
    let tau = -(amb * amb) * w;
    let scal = beta * w;
    for v in x.iter_mut() {
        *v *= scal;
    }
    *alpha = beta;
    tau
}

/// The result of [`lanv2`]: the standardized block and the rotation.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Lanv2 {
    pub a: f64,
    pub b: f64,
    pub c: f64,
    pub d: f64,
    pub cs: f64,
    pub sn: f64,
}

/// Schur factorization of a real 2×2 matrix in standardized form (LAPACK dlanv2):
/// [[a, b], [c, d]] = [[cs, −sn], [sn, cs]] [[aa, bb], [cc, dd]] [[cs, sn], [−sn, cs]] where
/// either cc = 0 (real eigenvalues aa, dd) or aa = dd and bb·cc < 0 (a complex pair).
pub(crate) fn lanv2(a: f64, b: f64, c: f64, d: f64) -> Lanv2 {
    const MULTPL: f64 = 4.0;
    // SAFMN2 = 2^⌊log2(SAFMIN/EPS)/2⌋ = 2^−485, as dlanv2.
    let safmn2 = f64::from_bits(((1023 - 485) as u64) << 52);
    let safmx2 = 1.0 / safmn2;
    let (mut a, mut b, mut c, mut d) = (a, b, c, d);
    let (mut cs, mut sn);
    if c == 0.0 {
        cs = 1.0;
        sn = 0.0;
    } else if b == 0.0 {
        cs = 0.0;
        sn = 1.0;
        core::mem::swap(&mut a, &mut d);
        b = -c;
        c = 0.0;
    } else if a - d == 0.0 && f64::copysign(1.0, b) != f64::copysign(1.0, c) {
        cs = 1.0;
        sn = 0.0;
    } else {
        let mut temp = a - d;
        let mut p = 0.5 * temp;
        let bcmax = b.abs().max(c.abs());
        let bcmis = b.abs().min(c.abs()) * f64::copysign(1.0, b) * f64::copysign(1.0, c);
        let mut scale = p.abs().max(bcmax);
        let mut z = (p / scale) * p + (bcmax / scale) * bcmis;
        if z >= MULTPL * EPS {
            // Real eigenvalues.
            z = p + f64::copysign(crate::float::sqrt(scale) * crate::float::sqrt(z), p);
            a = d + z;
            d -= (bcmax / z) * bcmis;
            let tau = hypot(c, z);
            cs = z / tau;
            sn = c / tau;
            b -= c;
            c = 0.0;
        } else {
            // Complex or nearly equal real eigenvalues: make the diagonal equal.
            let mut count = 0;
            let mut sigma = b + c;
            loop {
                count += 1;
                scale = temp.abs().max(sigma.abs());
                if scale >= safmx2 {
                    sigma *= safmn2;
                    temp *= safmn2;
                    if count <= 20 {
                        continue;
                    }
                }
                if scale <= safmn2 {
                    sigma *= safmx2;
                    temp *= safmx2;
                    if count <= 20 {
                        continue;
                    }
                }
                break;
            }
            p = 0.5 * temp;
            let mut tau = hypot(sigma, temp);
            cs = crate::float::sqrt(0.5 * (1.0 + sigma.abs() / tau));
            sn = -(p / (tau * cs)) * f64::copysign(1.0, sigma);
            let aa = a * cs + b * sn;
            let bb = -a * sn + b * cs;
            let cc = c * cs + d * sn;
            let dd = -c * sn + d * cs;
            a = aa * cs + cc * sn;
            b = bb * cs + dd * sn;
            c = -aa * sn + cc * cs;
            d = -bb * sn + dd * cs;
            temp = 0.5 * (a + d);
            a = temp;
            d = temp;
            if c != 0.0 {
                if b != 0.0 {
                    if f64::copysign(1.0, b) == f64::copysign(1.0, c) {
                        // Real eigenvalues: reduce to upper triangular form.
                        let sab = crate::float::sqrt(b.abs());
                        let sac = crate::float::sqrt(c.abs());
                        p = f64::copysign(sab * sac, c);
                        tau = 1.0 / crate::float::sqrt((b + c).abs());
                        a = temp + p;
                        d = temp - p;
                        b -= c;
                        c = 0.0;
                        let cs1 = sab * tau;
                        let sn1 = sac * tau;
                        let t = cs * cs1 - sn * sn1;
                        sn = cs * sn1 + sn * cs1;
                        cs = t;
                    }
                } else {
                    b = -c;
                    c = 0.0;
                    let t = cs;
                    cs = -sn;
                    sn = t;
                }
            }
        }
    }
    Lanv2 { a, b, c, d, cs, sn }
}

/// Reduces the leading n×n block of `h` to upper Hessenberg form Qᵀ H Q by Householder
/// reflectors (LAPACK dgehd2); with `z`, sets z = Q (z is overwritten, not multiplied).
/// The reflector vectors live below the subdiagonal of `h` while they are applied and are
/// zeroed afterwards.
pub(crate) fn hessenberg<const LD: usize>(n: usize, h: &mut MatMut<'_, LD>, z: Option<&mut MatMut<'_, LD>>) {
    // The whole array (every fixed-size call) with the order a constant, so that the short
    // loops unroll; any other order as it comes.
    if n == LD {
        reduce_to_hessenberg(LD, h, z);
    } else {
        reduce_to_hessenberg(n, h, z);
    }
}

#[inline(always)]
fn reduce_to_hessenberg<const LD: usize>(n: usize, h: &mut MatMut<'_, LD>, mut z: Option<&mut MatMut<'_, LD>>) {
    if let Some(z) = z.as_deref_mut() {
        for j in 0..n {
            for i in 0..n {
                z[(i, j)] = if i == j { 1.0 } else { 0.0 };
            }
        }
    }
    if n == LD && LD <= 8 {
        // The real-time orders (the Hamiltonian of n ≤ 4): each step's column a constant too,
        // so that its reflector's loops have constant lengths and unroll.
        hessenberg_step(0, LD, h, z.as_deref_mut());
        hessenberg_step(1, LD, h, z.as_deref_mut());
        hessenberg_step(2, LD, h, z.as_deref_mut());
        hessenberg_step(3, LD, h, z.as_deref_mut());
        hessenberg_step(4, LD, h, z.as_deref_mut());
        hessenberg_step(5, LD, h, z.as_deref_mut());
    } else {
        for k in 0..n.saturating_sub(2) {
            hessenberg_step(k, n, h, z.as_deref_mut());
        }
    }
}

/// Step k of [`reduce_to_hessenberg`] (nothing when k + 2 ≥ n): the reflector that zeroes
/// column k below its subdiagonal, applied to H from both sides and to Z from the right.
#[inline(always)]
fn hessenberg_step<const LD: usize>(k: usize, n: usize, h: &mut MatMut<'_, LD>, z: Option<&mut MatMut<'_, LD>>) {
    if k + 2 >= n {
        return;
    }
    let mut alpha = h[(k + 1, k)];
    let tau = larfg(&mut alpha, h.col_mut(k, k + 2, n));
    if tau != 0.0 {
        // v = [1, h[k+2.., k]]: H[k+1.., k+1..] from the left, H[.., k+1..] and Z[.., k+1..]
        // from the right.
        let mut v = [0.0f64; LD];
        v[0] = 1.0;
        for i in k + 2..n {
            v[i - k - 1] = h[(i, k)];
        }
        let v = &v[..n - k - 1];
        for j in k + 1..n {
            let col = h.col_mut(j, k + 1, n);
            let dot: f64 = col.iter().zip(v).map(|(x, y)| x * y).sum();
            let s = tau * dot;
            for (x, y) in col.iter_mut().zip(v) {
                *x -= s * y;
            }
        }
        reflect_right_axpy(h, v, tau, 0, n, k + 1);
        if let Some(z) = z {
            reflect_right_axpy(z, v, tau, 0, n, k + 1);
        }
    }
    h[(k + 1, k)] = alpha;
    for i in k + 2..n {
        h[(i, k)] = 0.0;
    }
}

/// h[(k, k−1)] is negligible (k ≥ 1): the Ahues–Tisseur test of dlahqr, against its
/// neighbours on the diagonal and the superdiagonal.
fn negligible_subdiagonal<const LD: usize>(n: usize, h: MatRef<'_, LD>, k: usize) -> bool {
    let smlnum = SAFMIN * (n as f64 / EPS);
    let hkk1 = h[(k, k - 1)].abs();
    if hkk1 <= smlnum {
        return true;
    }
    let mut tst = h[(k - 1, k - 1)].abs() + h[(k, k)].abs();
    if tst == 0.0 {
        if k >= 2 {
            tst += h[(k - 1, k - 2)].abs();
        }
        if k + 1 < n {
            tst += h[(k + 1, k)].abs();
        }
    }
    if hkk1 > EPS * tst {
        return false;
    }
    let hk1k = h[(k - 1, k)].abs();
    let ab = hkk1.max(hk1k);
    let ba = hkk1.min(hk1k);
    let diff = (h[(k - 1, k - 1)] - h[(k, k)]).abs();
    let aa = h[(k, k)].abs().max(diff);
    let bb = h[(k, k)].abs().min(diff);
    let s = aa + ab;
    ba * (ab / s) <= smlnum.max(EPS * (bb * (aa / s)))
}

/// The top row of the active block that ends at row `i`: the largest k in lo+1..=i whose
/// subdiagonal entry is negligible ([`negligible_subdiagonal`]), or `lo` when none is. A first
/// pass over the whole diagonal (constant indices for a whole-array `h`) marks the entries that
/// fail that test's first comparisons — above the underflow level and above ε times their two
/// diagonal neighbours (a nonzero sum) — so that the full test runs only where it may pass.
fn block_top<const LD: usize>(n: usize, h: MatRef<'_, LD>, i: usize, lo: usize) -> usize {
    let smlnum = SAFMIN * (n as f64 / EPS);
    let mut coupled = [false; LD];
    for k in 1..n.min(LD) {
        let (sub, tst) = (h[(k, k - 1)].abs(), h[(k - 1, k - 1)].abs() + h[(k, k)].abs());
        coupled[k] = sub > smlnum && tst != 0.0 && sub > EPS * tst;
    }
    let mut k = i;
    while k > lo && (coupled.get(k).copied().unwrap_or(false) || !negligible_subdiagonal(n, h, k)) {
        k -= 1;
    }
    k
}

/// One implicit double-shift QR sweep on the active block l..=i of the Hessenberg `h`, with the
/// shifts [re₁, im₁, re₂, im₂] (a real pair or a complex-conjugate pair); the reflectors are
/// applied from the left to the columns up to i2 (the whole matrix for the Schur form, the
/// block alone for its eigenvalues), from the right to all n rows, and accumulated into `z`.
/// The bulge starts at the lowest row m where two consecutive subdiagonal entries are small
/// enough (dlahqr).
fn francis_sweep<const LD: usize>(
    n: usize,
    h: &mut MatMut<'_, LD>,
    z: Option<&mut MatMut<'_, LD>>,
    window: [usize; 3],
    shifts: [f64; 4],
) {
    // As in `hessenberg`: the order a constant for the whole array.
    if n == LD {
        sweep(LD, h, z, window, shifts);
    } else {
        sweep(n, h, z, window, shifts);
    }
}

#[inline(always)]
fn sweep<const LD: usize>(
    n: usize,
    h: &mut MatMut<'_, LD>,
    mut z: Option<&mut MatMut<'_, LD>>,
    [l, i, i2]: [usize; 3],
    [rt1r, rt1i, rt2r, rt2i]: [f64; 4],
) {
    // Look for two consecutive small subdiagonal elements.
    let mut v = [0.0f64; 3];
    let mut m = i - 2;
    loop {
        let h21s0 = h[(m + 1, m)];
        let s = (h[(m, m)] - rt2r).abs() + rt2i.abs() + h21s0.abs();
        let h21s = h21s0 / s;
        v[0] = h21s * h[(m, m + 1)] + (h[(m, m)] - rt1r) * ((h[(m, m)] - rt2r) / s) - rt1i * (rt2i / s);
        v[1] = h21s * (h[(m, m)] + h[(m + 1, m + 1)] - rt1r - rt2r);
        v[2] = h21s * h[(m + 2, m + 1)];
        let s = v[0].abs() + v[1].abs() + v[2].abs();
        v[0] /= s;
        v[1] /= s;
        v[2] /= s;
        if m == l {
            break;
        }
        let h00 = h[(m, m - 1)].abs() * (v[1].abs() + v[2].abs());
        let h11m = v[0].abs() * (h[(m - 1, m - 1)].abs() + h[(m, m)].abs() + h[(m + 1, m + 1)].abs());
        if h00 <= EPS * h11m {
            break;
        }
        m -= 1;
    }
    // The double-shift QR sweep.
    for k in m..i {
        let nr = 3.min(i - k + 1);
        if k > m {
            v[0] = h[(k, k - 1)];
            v[1] = h[(k + 1, k - 1)];
            if nr == 3 {
                v[2] = h[(k + 2, k - 1)];
            }
        }
        let mut alpha = v[0];
        // The reflector's length a constant in each arm, so that larfg's loops unroll.
        let [_, tail @ ..] = &mut v;
        let t1 = if nr == 3 { larfg(&mut alpha, tail) } else { larfg(&mut alpha, &mut tail[..1]) };
        v[0] = alpha;
        if k > m {
            h[(k, k - 1)] = v[0];
            h[(k + 1, k - 1)] = 0.0;
            if k + 1 < i {
                h[(k + 2, k - 1)] = 0.0;
            }
        } else if m > l {
            h[(k, k - 1)] *= 1.0 - t1;
        }
        // (I − τ v vᵀ) with v = [1, v₂(, v₃)] on rows/columns k.. of H and on Z. From the
        // right, all n rows of H: a loop of constant length where rows min(k + 3, i) + 1.. hold
        // exact zeros in these columns (Hessenberg form, deflated blocks), which stay zeros,
        // and rows above the active block belong to a coupling block no later sweep reads.
        if nr == 3 {
            let v = [1.0, v[1], v[2]];
            reflect_left(h, &v, t1, k, k, i2 + 1);
            reflect_right(h, &v, t1, 0, n, k);
            if let Some(z) = z.as_deref_mut() {
                reflect_right(z, &v, t1, 0, n, k);
            }
        } else if nr == 2 {
            let v = [1.0, v[1]];
            reflect_left(h, &v, t1, k, k, i2 + 1);
            reflect_right(h, &v, t1, 0, n, k);
            if let Some(z) = z.as_deref_mut() {
                reflect_right(z, &v, t1, 0, n, k);
            }
        }
    }
}

/// The Francis double-shift QR iteration on the upper Hessenberg n×n block of `h`
/// (LAPACK dlahqr with ilo = 1, ihi = n). With `want_t` the full quasi-triangular Schur form
/// is computed, otherwise only the diagonal blocks (the eigenvalues) are; with `z` the
/// transformations are accumulated into it (z ← z Q). Adds the number of QR sweeps to
/// `sweeps`; `Err(())` when an eigenvalue needs more than 30·max(10, n) sweeps.
pub(crate) fn hqr<const LD: usize>(
    n: usize,
    h: &mut MatMut<'_, LD>,
    mut z: Option<&mut MatMut<'_, LD>>,
    want_t: bool,
    sweeps: &mut u32,
) -> Result<(), ()> {
    const KEXSH: usize = 10;
    const DAT1: f64 = 0.75;
    const DAT2: f64 = -0.4375;
    if n <= 1 {
        return Ok(());
    }
    for j in 0..n.saturating_sub(3) {
        h[(j + 2, j)] = 0.0;
        h[(j + 3, j)] = 0.0;
    }
    if n >= 3 {
        h[(n - 1, n - 3)] = 0.0;
    }
    let (mut i1, mut i2) = (0usize, n - 1);
    let itmax = 30 * n.max(10);
    let mut kdefl = 0usize;
    // `i` is the last row of the active block; the loop ends when i would go below row 0.
    let mut i = n - 1;
    loop {
        let mut l = 0usize;
        let mut converged = false;
        for _its in 0..=itmax {
            // Look for a single small subdiagonal element.
            l = block_top(n, h.rb(), i, l);
            if l > 0 {
                h[(l, l - 1)] = 0.0;
            }
            if l + 1 >= i {
                converged = true;
                break;
            }
            kdefl += 1;
            if !want_t {
                i1 = l;
                i2 = i;
            }
            let (mut h11, mut h12, mut h21, mut h22);
            // `is_multiple_of` would need Rust 1.87; the workspace MSRV is 1.80.
            #[allow(clippy::manual_is_multiple_of)]
            let (exceptional_bottom, exceptional_top) = (kdefl % (2 * KEXSH) == 0, kdefl % KEXSH == 0);
            if exceptional_bottom {
                let s = h[(i, i - 1)].abs() + h[(i - 1, i - 2)].abs();
                h11 = DAT1 * s + h[(i, i)];
                h12 = DAT2 * s;
                h21 = s;
                h22 = h11;
            } else if exceptional_top {
                let s = h[(l + 1, l)].abs() + h[(l + 2, l + 1)].abs();
                h11 = DAT1 * s + h[(l, l)];
                h12 = DAT2 * s;
                h21 = s;
                h22 = h11;
            } else {
                h11 = h[(i - 1, i - 1)];
                h21 = h[(i, i - 1)];
                h12 = h[(i - 1, i)];
                h22 = h[(i, i)];
            }
            let s = h11.abs() + h12.abs() + h21.abs() + h22.abs();
            let (rt1r, rt1i, rt2r, rt2i);
            if s == 0.0 {
                rt1r = 0.0;
                rt1i = 0.0;
                rt2r = 0.0;
                rt2i = 0.0;
            } else {
                h11 /= s;
                h21 /= s;
                h12 /= s;
                h22 /= s;
                let tr = 0.5 * (h11 + h22);
                let det = (h11 - tr) * (h22 - tr) - h12 * h21;
                let rtdisc = crate::float::sqrt(det.abs());
                if det >= 0.0 {
                    rt1r = tr * s;
                    rt2r = rt1r;
                    rt1i = rtdisc * s;
                    rt2i = -rt1i;
                } else {
                    let (a1, a2) = (tr + rtdisc, tr - rtdisc);
                    let pick = if (a1 - h22).abs() <= (a2 - h22).abs() { a1 } else { a2 };
                    rt1r = pick * s;
                    rt2r = rt1r;
                    rt1i = 0.0;
                    rt2i = 0.0;
                }
            }
            francis_sweep(n, h, z.as_deref_mut(), [l, i, i2], [rt1r, rt1i, rt2r, rt2i]);
            *sweeps += 1;
        }
        if !converged {
            return Err(());
        }
        if l + 1 == i {
            // A 2×2 block has split off: standardize it.
            let r = lanv2(h[(i - 1, i - 1)], h[(i - 1, i)], h[(i, i - 1)], h[(i, i)]);
            h[(i - 1, i - 1)] = r.a;
            h[(i - 1, i)] = r.b;
            h[(i, i - 1)] = r.c;
            h[(i, i)] = r.d;
            if want_t {
                if i2 > i {
                    rot_rows(h, i - 1, i, i + 1, i2 + 1, r.cs, r.sn);
                }
                rot_cols(h, i - 1, i, i1, i - 1, r.cs, r.sn);
            }
            if let Some(z) = z.as_deref_mut() {
                rot_cols(z, i - 1, i, 0, n, r.cs, r.sn);
            }
        }
        kdefl = 0;
        if l == 0 {
            return Ok(());
        }
        i = l - 1;
        if i == 0 {
            return Ok(());
        }
    }
}

/// The characteristic polynomial det(xI − H) of the upper Hessenberg m×m block of `h`
/// (m ≤ LD), by the recurrence over its leading principal submatrices (Wilkinson, *The
/// Algebraic Eigenvalue Problem*, §7.11): with p₀ = 1,
/// p_k(x) = (x − h_kk) p_{k−1}(x) − Σ_{i<k} h_ik (h_{i+1,i} ⋯ h_{k,k−1}) p_{i−1}(x).
/// `coef[k−1][j]` holds the coefficient of x^j in p_k (j < k; p_k is monic); the answer is row m−1.
pub(crate) fn hessenberg_charpoly<const LD: usize>(m: usize, h: MatRef<'_, LD>, coef: &mut [[f64; LD]; LD]) {
    // As in `hessenberg`: the order a constant for the whole array.
    if m == LD {
        charpoly_recurrence(LD, h, coef);
    } else {
        charpoly_recurrence(m, h, coef);
    }
}

#[inline(always)]
fn charpoly_recurrence<const LD: usize>(m: usize, h: MatRef<'_, LD>, coef: &mut [[f64; LD]; LD]) {
    for k in 1..=m.min(LD) {
        // Rows of p_1 … p_{k−1} above, p_k's row below.
        let Some((done, rest)) = coef.split_at_mut_checked(k - 1) else { return };
        let Some(row) = rest.first_mut() else { return };
        *row = [0.0; LD];
        // (x − h_kk) p_{k−1}: x p_{k−1} shifts its coefficients up (its x^k is implicit), and
        // −h_kk p_{k−1} includes p_{k−1}'s leading 1 at x^(k−1).
        let hkk = h[(k - 1, k - 1)];
        if let Some(prev) = done.last() {
            for (r, &c) in row.iter_mut().skip(1).zip(prev.iter().take(k - 1)) {
                *r += c;
            }
            for (r, &c) in row.iter_mut().zip(prev.iter().take(k - 1)) {
                *r -= hkk * c;
            }
        }
        if let Some(r) = row.get_mut(k - 1) {
            *r -= hkk;
        }
        // − Σ_{i<k} h_ik (h_{i+1,i} ⋯ h_{k,k−1}) p_{i−1}, the product built from i = k − 1 down.
        let mut prod = 1.0;
        for i in (1..k).rev() {
            prod *= h[(i, i - 1)];
            let w = h[(i - 1, k - 1)] * prod;
            if let Some(r) = row.get_mut(i - 1) {
                *r -= w;
            }
            if let Some(lower) = i.checked_sub(2).and_then(|r| done.get(r)) {
                for (r, &c) in row.iter_mut().zip(lower.iter().take(i - 1)) {
                    *r -= w * c;
                }
            }
        }
    }
}

/// Sweeps spent on one group of exact shifts before [`deflate_unstable`] gives up.
const MAX_SWEEPS_PER_SHIFT: usize = 4;

/// Estimates of a 2m×2m Hamiltonian's eigenvalues with Re λ > 0, as the shifts of
/// [`deflate_unstable`]'s sweeps: its characteristic polynomial is even, p(x) = q(x²) with q of
/// degree m, so λ = √μ over the roots μ of q — found by Laguerre's method
/// ([`roots::polynomial_roots`](super::roots::polynomial_roots)) after the change of variable
/// μ = σν (σ a power of two near the geometric mean of |μ|) that keeps the coefficients near
/// unity. `coef` is [`hessenberg_charpoly`]'s of the Hessenberg form of H. Writes the groups of
/// shifts into `groups`, returns how many; `Err(())` if a root μ is real and ≤ 0 (λ on the
/// imaginary axis), the root finder fails or a value is not finite.
pub(crate) fn hamiltonian_shifts<const LD: usize>(
    m: usize,
    coef: &[f64],
    groups: &mut [ShiftGroup; LD],
) -> Result<usize, ()> {
    let m = m.min(LD);
    let c0 = coef.first().copied().unwrap_or(0.0).abs();
    if m == 0 || !(c0 > 0.0) || !c0.is_finite() {
        return Err(());
    }
    // σ = 2^k with k ≈ log2(c0)/m, from the exponent bits (log2 and exp2 cost 2 % of a cold
    // solve): any power of two near the mean serves, as the iteration below commutes with the
    // exact scaling by one (the same roots, to the bit, away from overflow).
    let m_i = i32::try_from(m).unwrap_or(i32::MAX);
    let k = (2 * binary_exponent(c0) + m_i).div_euclid(2 * m_i).clamp(-1022, 1023);
    let sigma = pow2(k);
    // q(σν)/σ^m = ν^m + Σ_j (c_2j / σ^(m−j)) ν^j.
    let mut low = [0.0f64; LD];
    let mut scale = 1.0;
    for j in (0..m).rev() {
        scale /= sigma;
        if let Some(l) = low.get_mut(j) {
            *l = coef.get(2 * j).copied().unwrap_or(f64::NAN) * scale;
        }
    }
    if !low.iter().all(|c| c.is_finite()) {
        return Err(());
    }
    let mut found = [super::roots::Root::default(); LD];
    let count = super::roots::polynomial_roots(m, &low, &mut found)?;
    // Complex pairs are groups as they come; the real roots are sorted and paired neighbour
    // with neighbour (a last one alone). The groups go smallest magnitude first, to the very
    // bottom: on graded Hamiltonians (badly scaled data) the opposite order cost up to three
    // digits of the solution where this one matches the ordering by swaps (tests/test_riccati.py).
    let mut reals = [0.0f64; LD];
    let (mut len, mut nreal) = (0usize, 0usize);
    for root in found.iter().take(count) {
        let a = sigma * root.re;
        if root.im != 0.0 {
            // μ = a ± ib → λ = α ± iβ, α = √((|μ| + a)/2), β = b/(2α).
            let b = sigma * root.im;
            let alpha = crate::float::sqrt(0.5 * (hypot(a, b) + a));
            let beta = b / (2.0 * alpha);
            if !(alpha > 0.0 && beta.is_finite()) {
                return Err(());
            }
            if let Some(g) = groups.get_mut(len) {
                *g = ShiftGroup { shifts: [alpha, beta, alpha, -beta], size: 2 };
                len += 1;
            }
            continue;
        }
        if !(a > 0.0) {
            return Err(());
        }
        if let Some(r) = reals.get_mut(nreal) {
            *r = crate::float::sqrt(a);
            nreal += 1;
        }
    }
    let reals = reals.get_mut(..nreal).unwrap_or_default();
    reals.sort_unstable_by(|x, y| y.total_cmp(x));
    for pair in reals.chunks(2) {
        let (first, second) = match *pair {
            [x, y] => (x, y),
            [x] => (x, x),
            _ => continue,
        };
        if let Some(g) = groups.get_mut(len) {
            *g = ShiftGroup { shifts: [first, 0.0, second, 0.0], size: pair.len() };
            len += 1;
        }
    }
    let groups = groups.get_mut(..len).unwrap_or_default();
    groups.sort_unstable_by(|x, y| hypot(x.shifts[0], x.shifts[1]).total_cmp(&hypot(y.shifts[0], y.shifts[1])));
    Ok(len)
}

/// The shifts of one double-shift sweep, [re₁, im₁, re₂, im₂] (a real pair or a complex
/// pair), and how many eigenvalues (1 or 2) they stand for.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct ShiftGroup {
    pub shifts: [f64; 4],
    pub size: usize,
}

/// Orders the spectrum of the Hessenberg `h` by shifts instead of swaps: QR sweeps whose
/// shifts are (estimates of) its eigenvalues with Re λ > 0, one group at a time, deflate those
/// at the bottom of `h` (in exact arithmetic an exact shift deflates in one sweep: it makes the
/// sweep's QR factor singular; with an estimate δ off, each sweep shrinks the coupling by about
/// (δ/gap)²). The result is a block Schur form Zᵀ H Z = [[T11, T12], [0, T22]] with
/// Re Λ(T22) > 0, so the leading columns of `z` span the invariant subspace of the rest — all
/// the Schur method needs — with T11 and T22 left Hessenberg and T12 not formed (reflectors
/// act inside the active block only). Returns the number of rows of T11 and the smallest real
/// part in T22; `Err(())` when a group has not deflated after [`MAX_SWEEPS_PER_SHIFT`] sweeps
/// or deflated eigenvalues with Re ≤ 0, and the caller must start again with the QR iteration.
/// A `coupling_tol` > 0 also deflates a group whose coupling is that small relative to its
/// diagonal neighbours, for a caller that refines the solution by a Newton step.
pub(crate) fn deflate_unstable<const LD: usize>(
    n: usize,
    h: &mut MatMut<'_, LD>,
    z: &mut MatMut<'_, LD>,
    groups: &[ShiftGroup],
    coupling_tol: f64,
    sweeps: &mut u32,
) -> Result<(usize, f64), ()> {
    let (mut rows, mut min_real) = (n, f64::INFINITY);
    for g in groups {
        let (top, re) = deflate_group(n, h, z, rows, g.shifts, g.size, coupling_tol, sweeps)?;
        rows = top;
        min_real = running_min(min_real, re);
    }
    Ok((rows, min_real))
}

/// Deflates the `size` eigenvalues `shifts` (Re > 0) at the bottom of the leading `rows` rows
/// of `h` (rows − size..rows); returns rows − size and the smallest real part of the block.
/// The coupling h[(top, top − 1)] above the block also counts as negligible once it is at most
/// `coupling_tol`·(|h[(top − 1, top − 1)]| + |h[(top, top)]|).
#[allow(clippy::too_many_arguments)]
fn deflate_group<const LD: usize>(
    n: usize,
    h: &mut MatMut<'_, LD>,
    z: &mut MatMut<'_, LD>,
    rows: usize,
    shifts: [f64; 4],
    size: usize,
    coupling_tol: f64,
    sweeps: &mut u32,
) -> Result<(usize, f64), ()> {
    let (Some(i), Some(top)) = (rows.checked_sub(1), rows.checked_sub(size)) else { return Err(()) };
    for sweep in 0..=MAX_SWEEPS_PER_SHIFT {
        if coupling_tol > 0.0
            && top > 0
            && h[(top, top - 1)].abs() <= coupling_tol * (h[(top - 1, top - 1)].abs() + h[(top, top)].abs())
        {
            h[(top, top - 1)] = 0.0;
            break;
        }
        // The active block l..=i ends above the lowest negligible subdiagonal entry.
        let l = block_top(n, h.rb(), i, 0);
        if l > 0 {
            h[(l, l - 1)] = 0.0;
        }
        if l == top {
            break;
        }
        if l > top || i < l + 2 || sweep == MAX_SWEEPS_PER_SHIFT {
            return Err(());
        }
        francis_sweep(n, h, Some(&mut *z), [l, i, i], shifts);
        *sweeps += 1;
    }
    // The deflated block must hold eigenvalues with Re > 0.
    let min_real = if size == 1 {
        h[(i, i)]
    } else {
        let r = lanv2(h[(top, top)], h[(top, i)], h[(i, top)], h[(i, i)]);
        r.a.min(r.d)
    };
    if min_real > 0.0 {
        Ok((top, min_real))
    } else {
        Err(())
    }
}

/// Sylvester solve for the swap (LAPACK dlasy2 with isgn = −1, no transposes):
/// TL X − X TR = B with TL n1×n1 at (j1, j1), TR n2×n2 at (j1+n1, j1+n1) and B the n1×n2 block
/// between them, all read from the local copy `d` (4×4, ld 4). Returns X (row-major 2×2).
fn sylvester_swap(d: &[[f64; 4]; 4], n1: usize, n2: usize) -> [[f64; 2]; 2] {
    // Block orders are 1 or 2.
    let (n1, n2) = (n1.min(2), n2.min(2));
    let dim = n1 * n2;
    let mut k = [[0.0f64; 4]; 4];
    let mut rhs = [0.0f64; 4];
    let mut big = 0.0f64;
    // Unknown x_(i, j) has index i + j n1; row (i, j) of the system is
    // Σ_p TL[i,p] x_(p,j) − Σ_q x_(i,q) TR[q,j] = B[i,j].
    for j in 0..n2 {
        for i in 0..n1 {
            let row = i + j * n1;
            for p in 0..n1 {
                k[row][p + j * n1] += d[i][p];
            }
            for q in 0..n2 {
                k[row][i + q * n1] -= d[n1 + q][n1 + j];
            }
            rhs[row] = d[i][n1 + j];
        }
    }
    for row in k.iter().take(dim) {
        for v in row.iter().take(dim) {
            big = running_max(big, v.abs());
        }
    }
    let smin = (EPS * big).max(SAFMIN / EPS);
    let (x, _) = super::dense::solve_small(dim, k, rhs, smin);
    let mut out = [[0.0; 2]; 2];
    for j in 0..n2 {
        for i in 0..n1 {
            out[i][j] = x[i + j * n1];
        }
    }
    out
}

/// H = I − τ v vᵀ (v of length R) applied from the left to rows r0..r0+R, columns c0..c1.
/// Each column's R entries are one fixed-size chunk: no per-entry bounds check, and the R-loops
/// unroll.
#[inline(always)]
fn reflect_left<const LD: usize, const R: usize>(
    t: &mut MatMut<'_, LD>,
    v: &[f64; R],
    tau: f64,
    r0: usize,
    c0: usize,
    c1: usize,
) {
    for col in t.columns_mut(c0, c1) {
        let Some(x) = col.get_mut(r0..).and_then(|c| c.first_chunk_mut::<R>()) else { return };
        let mut dot = 0.0;
        for r in 0..R {
            dot += v[r] * x[r];
        }
        let s = tau * dot;
        for r in 0..R {
            x[r] -= s * v[r];
        }
    }
}

/// H = I − τ v vᵀ (v of length R) applied from the right to rows r0..r1, columns c0..c0+R:
/// R whole columns, the row loop free of bounds checks.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // the row index runs across the R columns at once
fn reflect_right<const LD: usize, const R: usize>(
    t: &mut MatMut<'_, LD>,
    v: &[f64; R],
    tau: f64,
    r0: usize,
    r1: usize,
    c0: usize,
) {
    let Some(cols) = t.columns_mut(c0, c0 + R).first_chunk_mut::<R>() else { return };
    for i in r0..r1.min(LD) {
        let mut dot = 0.0;
        for r in 0..R {
            dot += v[r] * cols[r][i];
        }
        let s = tau * dot;
        for r in 0..R {
            cols[r][i] -= s * v[r];
        }
    }
}

/// H = I − τ v vᵀ applied from the right to rows r0..r1, columns c0..c0+len(v), in column
/// (axpy) form — w = H[r0..r1, cols] v, then H[:, c] −= (τ w) v_c — so that every loop runs
/// down a contiguous column: the Hessenberg reduction's long reflectors. Inlined into each
/// reduction step, whose constant column index fixes the loop lengths: the Python extension's
/// inliner had left it outlined, and its 8×8 reduction took 3.56 k instructions instead of 2.84 k.
#[inline(always)]
fn reflect_right_axpy<const LD: usize>(t: &mut MatMut<'_, LD>, v: &[f64], tau: f64, r0: usize, r1: usize, c0: usize) {
    if r0 >= r1 || r1 > LD {
        return;
    }
    let cols = t.columns_mut(c0, c0 + v.len());
    let mut w = [0.0f64; LD];
    for (col, vc) in cols.iter().zip(v) {
        for (wi, x) in w[r0..r1].iter_mut().zip(&col[r0..r1]) {
            *wi += x * vc;
        }
    }
    for wi in w[r0..r1].iter_mut() {
        *wi *= tau;
    }
    for (col, vc) in cols.iter_mut().zip(v) {
        for (x, wi) in col[r0..r1].iter_mut().zip(&w[r0..r1]) {
            *x -= wi * vc;
        }
    }
}

/// The same two operations on the local 4×4 array (row-major).
fn local_left(d: &mut [[f64; 4]; 4], v: &[f64; 3], tau: f64, r0: usize, ncols: usize) {
    let [a, b, c] = match &mut d[r0..r0 + 3] {
        [a, b, c] => [a, b, c],
        _ => return,
    };
    for ((x, y), z) in a.iter_mut().zip(b.iter_mut()).zip(c.iter_mut()).take(ncols) {
        let s = tau * (v[0] * *x + v[1] * *y + v[2] * *z);
        *x -= s * v[0];
        *y -= s * v[1];
        *z -= s * v[2];
    }
}

fn local_right(d: &mut [[f64; 4]; 4], v: &[f64; 3], tau: f64, nrows: usize, c0: usize) {
    for row in d.iter_mut().take(nrows) {
        let s = tau * (v[0] * row[c0] + v[1] * row[c0 + 1] + v[2] * row[c0 + 2]);
        row[c0] -= s * v[0];
        row[c0 + 1] -= s * v[1];
        row[c0 + 2] -= s * v[2];
    }
}

/// Standardizes the 2×2 block at (j, j) of `t` and applies the rotation to the rest of `t`
/// and to `z`.
fn standardize<const LD: usize>(n: usize, t: &mut MatMut<'_, LD>, z: &mut MatMut<'_, LD>, j: usize) {
    let r = lanv2(t[(j, j)], t[(j, j + 1)], t[(j + 1, j)], t[(j + 1, j + 1)]);
    t[(j, j)] = r.a;
    t[(j, j + 1)] = r.b;
    t[(j + 1, j)] = r.c;
    t[(j + 1, j + 1)] = r.d;
    if j + 2 < n {
        rot_rows(t, j, j + 1, j + 2, n, r.cs, r.sn);
    }
    rot_cols(t, j, j + 1, 0, j, r.cs, r.sn);
    rot_cols(z, j, j + 1, 0, n, r.cs, r.sn);
}

/// Swaps the adjacent diagonal blocks T11 (n1×n1 at j1) and T22 (n2×n2 at j1+n1) of the
/// quasi-triangular `t` by an orthogonal similarity, accumulated into `z` (LAPACK dlaexc).
/// `Err(())` if the swap is rejected by the stability test (t and z are then unchanged).
pub(crate) fn swap_blocks<const LD: usize>(
    n: usize,
    t: &mut MatMut<'_, LD>,
    z: &mut MatMut<'_, LD>,
    j1: usize,
    n1: usize,
    n2: usize,
) -> Result<(), ()> {
    if n1 == 0 || n2 == 0 || j1 + n1 >= n {
        return Ok(());
    }
    let (j2, j3, j4) = (j1 + 1, j1 + 2, j1 + 3);
    if n1 == 1 && n2 == 1 {
        let t11 = t[(j1, j1)];
        let t22 = t[(j2, j2)];
        let f = t[(j1, j2)];
        let g = t22 - t11;
        let r = hypot(f, g);
        let (cs, sn) = if g == 0.0 {
            (1.0, 0.0)
        } else if f == 0.0 {
            (0.0, 1.0)
        } else {
            (f / r, g / r)
        };
        if j3 < n {
            rot_rows(t, j1, j2, j3, n, cs, sn);
        }
        rot_cols(t, j1, j2, 0, j1, cs, sn);
        t[(j1, j1)] = t22;
        t[(j2, j2)] = t11;
        rot_cols(z, j1, j2, 0, n, cs, sn);
        return Ok(());
    }
    let nd = n1 + n2;
    let mut d = [[0.0f64; 4]; 4];
    let mut dnorm = 0.0f64;
    for (r, row) in d.iter_mut().enumerate().take(nd) {
        for (c, v) in row.iter_mut().enumerate().take(nd) {
            *v = t[(j1 + r, j1 + c)];
            dnorm = running_max(dnorm, v.abs());
        }
    }
    let thresh = (10.0 * EPS * dnorm).max(SAFMIN / EPS);
    let x = sylvester_swap(&d, n1, n2);
    let scale = 1.0;
    match (n1, n2) {
        (1, 2) => {
            let mut u = [scale, x[0][0], x[0][1]];
            let mut alpha = u[2];
            let tau = larfg(&mut alpha, &mut u[..2]);
            let u = [u[0], u[1], 1.0];
            let t11 = t[(j1, j1)];
            local_left(&mut d, &u, tau, 0, 3);
            local_right(&mut d, &u, tau, 3, 0);
            if d[2][0].abs().max(d[2][1].abs()).max((d[2][2] - t11).abs()) > thresh {
                return Err(());
            }
            reflect_left(t, &u, tau, j1, j1, n);
            reflect_right(t, &u, tau, 0, j2 + 1, j1);
            t[(j3, j1)] = 0.0;
            t[(j3, j2)] = 0.0;
            t[(j3, j3)] = t11;
            reflect_right(z, &u, tau, 0, n, j1);
        }
        (2, 1) => {
            let mut u = [-x[0][0], -x[1][0], scale];
            let mut alpha = u[0];
            let tau = larfg(&mut alpha, &mut u[1..]);
            let u = [1.0, u[1], u[2]];
            let t33 = t[(j3, j3)];
            local_left(&mut d, &u, tau, 0, 3);
            local_right(&mut d, &u, tau, 3, 0);
            if d[1][0].abs().max(d[2][0].abs()).max((d[0][0] - t33).abs()) > thresh {
                return Err(());
            }
            reflect_right(t, &u, tau, 0, j3 + 1, j1);
            reflect_left(t, &u, tau, j1, j2, n);
            t[(j1, j1)] = t33;
            t[(j2, j1)] = 0.0;
            t[(j3, j1)] = 0.0;
            reflect_right(z, &u, tau, 0, n, j1);
        }
        _ => {
            let mut u1 = [-x[0][0], -x[1][0], scale];
            let mut alpha = u1[0];
            let tau1 = larfg(&mut alpha, &mut u1[1..]);
            let u1 = [1.0, u1[1], u1[2]];
            let temp = -tau1 * (x[0][1] + u1[1] * x[1][1]);
            let mut u2 = [-temp * u1[1] - x[1][1], -temp * u1[2], scale];
            let mut alpha2 = u2[0];
            let tau2 = larfg(&mut alpha2, &mut u2[1..]);
            let u2 = [1.0, u2[1], u2[2]];
            local_left(&mut d, &u1, tau1, 0, 4);
            local_right(&mut d, &u1, tau1, 4, 0);
            local_left(&mut d, &u2, tau2, 1, 4);
            local_right(&mut d, &u2, tau2, 4, 1);
            if d[2][0].abs().max(d[2][1].abs()).max(d[3][0].abs()).max(d[3][1].abs()) > thresh {
                return Err(());
            }
            reflect_left(t, &u1, tau1, j1, j1, n);
            reflect_right(t, &u1, tau1, 0, j4 + 1, j1);
            reflect_left(t, &u2, tau2, j2, j1, n);
            reflect_right(t, &u2, tau2, 0, j4 + 1, j2);
            t[(j3, j1)] = 0.0;
            t[(j3, j2)] = 0.0;
            t[(j4, j1)] = 0.0;
            t[(j4, j2)] = 0.0;
            reflect_right(z, &u1, tau1, 0, n, j1);
            reflect_right(z, &u2, tau2, 0, n, j2);
        }
    }
    if n2 == 2 {
        standardize(n, t, z, j1);
    }
    if n1 == 2 {
        standardize(n, t, z, j1 + n2);
    }
    Ok(())
}

/// Size (1 or 2) of the diagonal block that starts at row `k` of the quasi-triangular `t`.
#[inline]
fn block_size<const LD: usize>(n: usize, t: MatRef<'_, LD>, k: usize) -> usize {
    if k + 1 < n && t[(k + 1, k)] != 0.0 {
        2
    } else {
        1
    }
}

/// Moves the block starting at row `ifst` up to start at row `ilst` < `ifst` (LAPACK dtrexc,
/// the upward case). Every block in between is swapped past it; `Err(())` on a rejected swap.
pub(crate) fn move_block_up<const LD: usize>(
    n: usize,
    t: &mut MatMut<'_, LD>,
    z: &mut MatMut<'_, LD>,
    ifst: usize,
    ilst: usize,
) -> Result<(), ()> {
    let mut nbf = block_size(n, t.rb(), ifst);
    let mut here = ifst;
    while here > ilst {
        let mut nbnext = if here >= 2 && t[(here - 1, here - 2)] != 0.0 { 2 } else { 1 };
        if nbf == 1 || nbf == 2 {
            swap_blocks(n, t, z, here - nbnext, nbnext, nbf)?;
            here -= nbnext;
            if nbf == 2 && t[(here + 1, here)] == 0.0 {
                nbf = 3;
            }
        } else {
            // The moving 2×2 block has split into two 1×1 blocks: move them one by one.
            swap_blocks(n, t, z, here - nbnext, nbnext, 1)?;
            if nbnext == 1 {
                swap_blocks(n, t, z, here, 1, 1)?;
                here -= 1;
            } else {
                if t[(here, here - 1)] == 0.0 {
                    nbnext = 1;
                }
                if nbnext == 2 {
                    swap_blocks(n, t, z, here - 1, 2, 1)?;
                } else {
                    swap_blocks(n, t, z, here, 1, 1)?;
                    swap_blocks(n, t, z, here - 1, 1, 1)?;
                }
                here -= 2;
            }
        }
    }
    Ok(())
}

/// Reorders the real Schur form so that the eigenvalues with Re λ < 0 come first (LAPACK
/// dtrsen's reordering loop with `select` = "diagonal entry < 0"). Returns the number of
/// swapped-in eigenvalues; `Err(())` on a rejected swap.
pub(crate) fn reorder_stable<const LD: usize>(
    n: usize,
    t: &mut MatMut<'_, LD>,
    z: &mut MatMut<'_, LD>,
) -> Result<usize, ()> {
    let mut ks = 0usize;
    let mut k = 0usize;
    while k < n {
        let nb = block_size(n, t.rb(), k);
        if t[(k, k)] < 0.0 {
            if k != ks {
                move_block_up(n, t, z, k, ks)?;
            }
            ks += nb;
        }
        k += nb;
    }
    Ok(ks)
}

/// Diagonal balancing of the 2m×2m Hamiltonian `h` that keeps it Hamiltonian: the LAPACK
/// dgebal scaling loop (no permutations, radix 2, 2-norms, factor 0.95) gives D = diag(d) with
/// D⁻¹ H D balanced, and the symplectic scaling is e_i = 2^round((log2 d_i − log2 d_{m+i})/2),
/// D_s = diag(E, E⁻¹). Writes e into `e[..m]`; `dx`, `dl` (length ≥ m) hold d's two halves.
/// The caller applies D_s⁻¹ H D_s by scaling the data: A' = E⁻¹AE, S' = E⁻¹SE⁻¹, Q' = EQE,
/// whose solution is P' = EPE.
pub(crate) fn balance_symplectic<const LD: usize>(
    m: usize,
    h: MatRef<'_, LD>,
    dx: &mut [f64],
    dl: &mut [f64],
    e: &mut [f64],
) {
    const FACTOR: f64 = 0.95;
    let nn = 2 * m;
    for v in dx.iter_mut().chain(dl.iter_mut()) {
        *v = 1.0;
    }
    let get = |dx: &[f64], dl: &[f64], k: usize| if k < m { dx[k] } else { dl[k - m] };
    for _sweep in 0..100 {
        let mut noconv = false;
        for i in 0..nn {
            let di = get(dx, dl, i);
            let (mut c, mut r) = (0.0, 0.0);
            for k in 0..nn {
                if k != i {
                    let dk = get(dx, dl, k);
                    let hc = h[(k, i)] * (di / dk);
                    let hr = h[(i, k)] * (dk / di);
                    c += hc * hc;
                    r += hr * hr;
                }
            }
            let (mut c, mut r) = (crate::float::sqrt(c), crate::float::sqrt(r));
            if c == 0.0 || r == 0.0 || !(c + r).is_finite() {
                continue;
            }
            let s = c + r;
            let mut f = 1.0;
            let mut g = r / 2.0;
            let mut guard = 0;
            while c < g && guard < 500 {
                f *= 2.0;
                c *= 2.0;
                r /= 2.0;
                g /= 2.0;
                guard += 1;
            }
            g = c / 2.0;
            while g >= r && guard < 1000 {
                f /= 2.0;
                c /= 2.0;
                g /= 2.0;
                r *= 2.0;
                guard += 1;
            }
            if c + r >= FACTOR * s {
                continue;
            }
            if i < m {
                dx[i] *= f;
            } else {
                dl[i - m] *= f;
            }
            noconv = true;
        }
        if !noconv {
            break;
        }
    }
    for i in 0..m {
        let lg = 0.5 * (libm::log2(dx[i]) - libm::log2(dl[i]));
        e[i] = libm::exp2(libm::round(lg));
    }
}
