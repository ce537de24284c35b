//! Scalar floating-point functions the crate needs without `std`.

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

    #[test]
    fn clamp_matches_std_and_keeps_nan() {
        for x in [-3.0, -1.0, 0.0, 0.5, 1.0, 7.0, f64::INFINITY, f64::NEG_INFINITY] {
            assert_eq!(super::clamp(x, -1.0, 1.0), x.clamp(-1.0, 1.0), "x = {x}");
        }
        assert!(super::clamp(f64::NAN, -1.0, 1.0).is_nan());
        assert_eq!(super::clamp(0.5, 1.0, -1.0), 1.0); // std would panic
    }
}
