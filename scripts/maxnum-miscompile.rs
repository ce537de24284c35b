//! The compiler bug behind `exo_core::float::running_max`: the largest of the 11 row sums of a
//! constant 11×11 array, by `f64::max`. With rustc 1.95 (LLVM 22.1) it prints 8 instead of 11
//! when AVX is enabled:
//!
//!     rustc --edition 2021 -C opt-level=3 -C target-feature=+avx scripts/maxnum-miscompile.rs -o /tmp/maxnum
//!     /tmp/maxnum    # exit status 1 while the bug is there
//!
//! Without `-C target-feature=+avx` (SSE2 only) it prints 11.

#[inline(always)]
fn largest_row_sum(a: &[[f64; 11]; 11]) -> f64 {
    let mut best = 0.0f64;
    for i in 0..11 {
        let mut s = 0.0;
        for column in a {
            s += column[i].abs();
        }
        best = best.max(s);
    }
    best
}

fn main() {
    // Row i sums to i + 1.
    let a: [[f64; 11]; 11] =
        std::array::from_fn(|j| std::array::from_fn(|i| if j == 0 { (i + 1) as f64 } else { 0.0 }));
    let got = largest_row_sum(&std::hint::black_box(a));
    println!("largest row sum: {got} (expected 11)");
    std::process::exit(i32::from(got != 11.0));
}
