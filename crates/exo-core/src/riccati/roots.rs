//! Roots of a real monic polynomial by Laguerre's method with deflation and polishing
//! (Numerical Recipes §9.5, `zroots`/`laguer`): cubically convergent to a simple root from
//! almost any start, found from z = 0 in increasing magnitude (which keeps the deflation
//! stable), each polished on the undeflated polynomial before it is divided out — a complex
//! root with its conjugate as one real quadratic factor.

use super::dense::hypot;
use nalgebra::Complex;

/// Iterations per root before the search gives up.
const MAX_ITERATIONS: usize = 80;
/// Steps every `BREAK_EVERY` iterations are shortened (Laguerre's rare limit cycles).
const BREAK_EVERY: usize = 10;

/// A root: `im` = 0 for a real one, `im` > 0 for the pair re ± i·im.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct Root {
    pub re: f64,
    pub im: f64,
}

/// |z|, by the plain formula inside the safe range ([`hypot`]).
#[inline(always)]
fn modulus(z: Complex<f64>) -> f64 {
    hypot(z.re, z.im)
}

/// The principal square root √z (Re ≥ 0) in closed form, t = √((|a| + |z|)/2) and
/// b/(2t): one square root more than |z| where the polar form needs atan2 and sin/cos.
#[inline(always)]
fn principal_sqrt(z: Complex<f64>) -> Complex<f64> {
    let t = crate::float::sqrt(0.5 * (z.re.abs() + modulus(z)));
    if t == 0.0 {
        Complex::new(0.0, 0.0)
    } else if z.re >= 0.0 {
        Complex::new(t, z.im / (2.0 * t))
    } else {
        Complex::new(z.im.abs() / (2.0 * t), f64::copysign(t, z.im))
    }
}

/// p(z) for the monic p of degree `deg` with lower coefficients `low` (p = z^deg + Σ low_j z^j),
/// with p', p''/2 and the rounding bound of p (Horner's scheme with Σ |low_j||z|^j).
fn horner(low: &[f64], z: Complex<f64>) -> (Complex<f64>, Complex<f64>, Complex<f64>, f64) {
    let (mut p, mut d1, mut d2) = (Complex::new(1.0, 0.0), Complex::new(0.0, 0.0), Complex::new(0.0, 0.0));
    let az = modulus(z);
    let mut bound = 1.0;
    for &c in low.iter().rev() {
        d2 = d2 * z + d1;
        d1 = d1 * z + p;
        p = p * z + c;
        bound = bound * az + c.abs();
    }
    (p, d1, d2, bound)
}

/// Laguerre's iteration on the monic polynomial `low` (degree = its length) from `z`.
fn laguerre(low: &[f64], mut z: Complex<f64>) -> Option<Complex<f64>> {
    const FRACTIONS: [f64; 8] = [0.5, 0.25, 0.75, 0.13, 0.38, 0.62, 0.88, 1.0];
    let deg = low.len() as f64;
    for it in 1..=MAX_ITERATIONS {
        let (p, d1, d2, bound) = horner(low, z);
        if modulus(p) <= f64::EPSILON * bound {
            return Some(z);
        }
        let g = d1 / p;
        let g2 = g * g;
        let h = g2 - d2 * (2.0 / p);
        let sq = principal_sqrt((h * deg - g2) * (deg - 1.0));
        let (gp, gm) = (g + sq, g - sq);
        let den = if gp.norm_sqr() >= gm.norm_sqr() { gp } else { gm };
        let dx = if den.re != 0.0 || den.im != 0.0 {
            Complex::new(deg, 0.0) / den
        } else {
            Complex::new(libm::cos(it as f64), libm::sin(it as f64)) * (1.0 + modulus(z))
        };
        let next = z - dx;
        if next == z {
            return Some(z);
        }
        z = if it % BREAK_EVERY == 0 { z - dx * FRACTIONS[(it / BREAK_EVERY) % FRACTIONS.len()] } else { next };
        if !(z.re.is_finite() && z.im.is_finite()) {
            return None;
        }
    }
    None
}

/// The roots of z^deg + Σ_{j<deg} low_j z^j (real coefficients, deg ≤ LD): real roots and one
/// entry per complex-conjugate pair, written to `out`; returns how many entries. A root whose
/// imaginary part is within a few ulps of its modulus counts as real. `Err(())` when an
/// iteration does not converge or a value is not finite.
pub(crate) fn polynomial_roots<const LD: usize>(
    deg: usize,
    low: &[f64; LD],
    out: &mut [Root; LD],
) -> Result<usize, ()> {
    let deg = deg.min(LD);
    let original = low.get(..deg).ok_or(())?;
    let mut work = *low;
    let (mut d, mut count) = (deg, 0usize);
    let mut push = |out: &mut [Root; LD], r: Root| {
        if let Some(slot) = out.get_mut(count) {
            *slot = r;
            count += 1;
        }
    };
    while d > 2 {
        let current = work.get(..d).ok_or(())?;
        let z = laguerre(current, Complex::new(0.0, 0.0)).ok_or(())?;
        // Polished on the undeflated polynomial; the first root was found on it already (the
        // polish would return it unchanged: its first step repeats the last one's test).
        let z = if d == deg { z } else { laguerre(original, z).ok_or(())? };
        let mut quotient = [0.0f64; LD];
        if z.im.abs() <= 4.0 * f64::EPSILON * z.re.abs() {
            // Divide by (x − r): b_{d−1} = 1, b_{j−1} = a_j + r b_j.
            let r = z.re;
            let mut b = 1.0;
            for j in (1..d).rev() {
                b = work.get(j).copied().unwrap_or(1.0) + r * b;
                if let Some(q) = quotient.get_mut(j - 1) {
                    *q = b;
                }
            }
            push(out, Root { re: r, im: 0.0 });
            d -= 1;
        } else {
            // Divide by x² + p x + s, p = −2 Re z, s = |z|²: b_{d−2} = 1, b_{d−3} = a_{d−1} − p,
            // b_{j−2} = a_j − p b_{j−1} − s b_j.
            let (p, s) = (-2.0 * z.re, z.re * z.re + z.im * z.im);
            let (mut b1, mut b0) = (0.0, 1.0);
            for j in (2..d).rev() {
                let b = work.get(j).copied().unwrap_or(0.0) - p * b0 - s * b1;
                if let Some(q) = quotient.get_mut(j - 2) {
                    *q = b;
                }
                (b1, b0) = (b0, b);
            }
            push(out, Root { re: z.re, im: z.im.abs() });
            d -= 2;
        }
        work = quotient;
    }
    // The last linear or quadratic factor in closed form.
    match d {
        1 => push(out, Root { re: -work[0], im: 0.0 }),
        2 => {
            let (b, c) = (work[1], work[0]);
            let disc = b * b - 4.0 * c;
            if disc >= 0.0 {
                let q = -0.5 * (b + f64::copysign(crate::float::sqrt(disc), b));
                push(out, Root { re: q, im: 0.0 });
                push(out, Root { re: if q != 0.0 { c / q } else { 0.0 }, im: 0.0 });
            } else {
                push(out, Root { re: -0.5 * b, im: 0.5 * crate::float::sqrt(-disc) });
            }
        }
        _ => {}
    }
    let finite = out.iter().take(count).all(|r| r.re.is_finite() && r.im.is_finite());
    if finite {
        Ok(count)
    } else {
        Err(())
    }
}
