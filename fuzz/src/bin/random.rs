//! The stable-Rust fallback driver of the `riccati` fuzz target: random byte strings (a seeded
//! xorshift64*) through the same `exo_fuzz::check`, for `--seconds` or `--cases`, whichever
//! ends first. A panic stops it with the offending input printed in hex.
//!
//! `cargo run --release --bin random -- [--seconds S] [--cases N] [--seed K]`

use std::time::{Duration, Instant};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let arg = |name: &str, default: u64| -> u64 {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .and_then(|v| v.parse().ok())
            .unwrap_or(default)
    };
    let (seconds, cases, seed) = (arg("--seconds", 60), arg("--cases", u64::MAX), arg("--seed", 1));
    let mut state = seed.max(1);
    let mut next = move || {
        state ^= state >> 12;
        state ^= state << 25;
        state ^= state >> 27;
        state.wrapping_mul(0x2545_F491_4F6C_DD1D)
    };
    let start = Instant::now();
    let mut done = 0u64;
    let mut input = Vec::with_capacity(1024);
    while done < cases && start.elapsed() < Duration::from_secs(seconds) {
        input.clear();
        let len = (next() % 600) as usize;
        input.extend((0..len).map(|_| (next() >> 32) as u8));
        let data = input.clone();
        if std::panic::catch_unwind(|| exo_fuzz::check(&data)).is_err() {
            let hex: String = input.iter().map(|b| format!("{b:02x}")).collect();
            eprintln!("contract violated after {done} cases; input (hex): {hex}");
            std::process::exit(1);
        }
        done += 1;
    }
    println!("random driver: {done} cases in {:.1} s, no contract violation", start.elapsed().as_secs_f64());
}
