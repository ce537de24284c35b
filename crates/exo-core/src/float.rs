//! Scalar floating-point functions the crate needs without `std`, and the running extrema its
//! reductions use (public for the crates above it).

/// √x, correctly rounded (IEEE 754), as one instruction in the build's own encoding.
///
/// libm 0.2's x86 `sqrt` is an inline-assembly legacy-SSE `sqrtsd`; inside code compiled with
/// AVX enabled (`-C target-cpu=native`) every call pays an SSE/AVX transition, which made the
/// cold Riccati solve 3× slower than the baseline build. The SSE2 intrinsic is encoded as
/// `vsqrtsd` there and inlines like any arithmetic.
#[inline(always)]
pub(crate) fn sqrt(x: f64) -> f64 {
    #[cfg(target_arch = "x86_64")]
    {
        use core::arch::x86_64::{_mm_cvtsd_f64, _mm_set_sd, _mm_sqrt_pd};
        // SAFETY: SSE2 is part of the x86_64 baseline, so these intrinsics are always available;
        // they only compute on registers.
        unsafe { _mm_cvtsd_f64(_mm_sqrt_pd(_mm_set_sd(x))) }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        libm::sqrt(x)
    }
}

/// x limited to [lo, hi] as `f64::clamp` does for lo ≤ hi (a NaN x stays NaN), without its
/// panic on lo > hi or a NaN bound: the bounds come from validated settings, and this keeps
/// the real-time path free of panic branches (tests/no_panic.rs).
#[inline(always)]
pub(crate) fn clamp(x: f64, lo: f64, hi: f64) -> f64 {
    if x < lo {
        lo
    } else if x > hi {
        hi
    } else {
        x
    }
}

/// One step of a running maximum, `x` when x > acc, else `acc`: a NaN `x` is skipped, as
/// `f64::max` skips it (`acc` starts at a number). Not `f64::max`: the LLVM of rustc 1.95 (22.1)
/// vectorizes maxnum reductions, and with AVX enabled (`-C target-cpu=native`, x86-64-v3) it
/// dropped the last iterations of loops of 9–11 and 13–15 trips — ‖U11‖∞ at n = 11 came out
/// as the largest of its first 8 row sums (`scripts/same-bits.sh` found it,
/// `scripts/maxnum-miscompile.rs` reproduces it). Reductions by compare and select compile
/// right at every vector width.
#[inline(always)]
pub fn running_max(acc: f64, x: f64) -> f64 {
    if x > acc {
        x
    } else {
        acc
    }
}

/// One step of a running minimum, as [`running_max`].
#[inline(always)]
pub fn running_min(acc: f64, x: f64) -> f64 {
    if x < acc {
        x
    } else {
        acc
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn sqrt_is_correctly_rounded_and_ieee_at_the_edges() {
        for x in [0.0, 1.0, 2.0, 1e-310, 1e300, 0.1, 7.0 / 3.0] {
            assert_eq!(super::sqrt(x).to_bits(), libm::sqrt(x).to_bits(), "x = {x}");
        }
        assert_eq!(super::sqrt(-0.0).to_bits(), (-0.0f64).to_bits());
        assert!(super::sqrt(-1.0).is_nan() && super::sqrt(f64::NAN).is_nan());
        assert_eq!(super::sqrt(f64::INFINITY), f64::INFINITY);
    }

    /// The shape that was miscompiled with AVX: the largest of N row sums of an N×N array,
    /// N a constant; here at every N up to 16 with the largest sum in each position.
    #[test]
    fn running_extrema_see_every_row() {
        fn check<const N: usize>() {
            for top in 0..N {
                let a: [[f64; N]; N] = core::array::from_fn(|j| {
                    core::array::from_fn(|i| {
                        if j == 0 {
                            if i == top {
                                2.0 * N as f64
                            } else {
                                i as f64
                            }
                        } else {
                            0.5
                        }
                    })
                });
                let a = core::hint::black_box(a);
                let (mut hi, mut lo) = (0.0f64, f64::INFINITY);
                for i in 0..N {
                    let mut s = 0.0;
                    for col in &a {
                        s += col[i].abs();
                    }
                    hi = super::running_max(hi, s);
                    lo = super::running_min(lo, -s);
                }
                let want = 2.0 * N as f64 + 0.5 * (N - 1) as f64;
                assert_eq!((hi, lo), (want, -want), "N = {N}, largest row {top}");
            }
        }
        check::<1>();
        check::<2>();
        check::<3>();
        check::<4>();
        check::<5>();
        check::<6>();
        check::<7>();
        check::<8>();
        check::<9>();
        check::<10>();
        check::<11>();
        check::<12>();
        check::<13>();
        check::<14>();
        check::<15>();
        check::<16>();
        assert_eq!(super::running_max(1.0, f64::NAN), 1.0);
        assert_eq!(super::running_min(1.0, f64::NAN), 1.0);
    }

    #[test]
    fn clamp_matches_std_and_keeps_nan() {
        for x in [-3.0, -1.0, 0.0, 0.5, 1.0, 7.0, f64::INFINITY, f64::NEG_INFINITY] {
            assert_eq!(super::clamp(x, -1.0, 1.0), x.clamp(-1.0, 1.0), "x = {x}");
        }
        assert!(super::clamp(f64::NAN, -1.0, 1.0).is_nan());
        assert_eq!(super::clamp(0.5, 1.0, -1.0), 1.0); // std would panic
    }
}
