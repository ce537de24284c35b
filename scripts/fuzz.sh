#!/usr/bin/env bash
# Fuzzes the Riccati solver (fuzz/fuzz_targets/riccati.rs, contract in fuzz/src/lib.rs).
#
#   scripts/fuzz.sh [SECONDS] [--random]
#
# SECONDS: run time (default 60, the CI run; the documented long run is `scripts/fuzz.sh 3600`).
# The target is built with libFuzzer's coverage instrumentation on stable Rust — the flags
# `cargo fuzz` passes, less its nightly-only AddressSanitizer (exo-core's only unsafe code: the
# SSE2 square root's register-only intrinsics, and the call into the FMA-compiled residual after
# the CPU check) —
# so neither nightly nor cargo-fuzz is needed. The regression inputs in fuzz/regressions are
# replayed first; the corpus grows in fuzz/corpus/riccati, a failing input lands in
# fuzz/artifacts/riccati (and the script fails).
#
# --random: the plain-Rust fallback instead (random byte strings through the same contract, no
# C++ compiler or instrumentation needed).
#
# FUZZ_TARGET_DIR: where to build (default fuzz/target); a directory outside the clone (e.g.
# /var/tmp/exohinf-fuzz) lets CI on the same machine reuse the build.
#
# With cargo-fuzz installed (`cargo install cargo-fuzz`), the same target also runs as
#   cd fuzz && RUSTC_BOOTSTRAP=1 cargo fuzz run riccati -- -max_total_time=60
set -euo pipefail
cd "$(dirname "$0")/../fuzz"
seconds="${1:-60}"
mode="${2:-libfuzzer}"
target_dir="${FUZZ_TARGET_DIR:-target}"

if [[ "$mode" == "--random" ]]; then
    cargo build --release --no-default-features --bin random --target-dir "$target_dir/random"
    exec "$target_dir/random/release/random" --seconds "$seconds"
fi

host=$(rustc -vV | sed -n 's/^host: //p')
export RUSTFLAGS="-Cpasses=sancov-module -Cllvm-args=-sanitizer-coverage-level=4 \
-Cllvm-args=-sanitizer-coverage-inline-8bit-counters -Cllvm-args=-sanitizer-coverage-pc-table \
-Cllvm-args=-sanitizer-coverage-trace-compares --cfg fuzzing -Cdebug-assertions"
# --target keeps the instrumentation off the build scripts (as cargo-fuzz does).
cargo build --release --bin riccati --target "$host" --target-dir "$target_dir/stable"
bin="$target_dir/stable/$host/release/riccati"
mkdir -p corpus/riccati artifacts/riccati
"$bin" regressions/*
exec "$bin" corpus/riccati regressions -max_total_time="$seconds" -max_len=2048 \
    -artifact_prefix=artifacts/riccati/ -print_final_stats=1
