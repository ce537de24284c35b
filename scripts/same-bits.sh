#!/usr/bin/env bash
# The real-time stack computes the same bits when built for the machine's own CPU
# (`-C target-cpu=native`: AVX, FMA, ... where the baseline x86-64 build has SSE2) as in the
# baseline build that the Python wheel and the tests use: the fingerprint of
# crates/exo-sim/examples/fingerprint.rs from both builds must be equal.
#
#     scripts/same-bits.sh
#
# Why it can hold: Rust emits no fast-math flags, so the compiler may neither fuse a·b + c into
# one rounding nor reassociate a sum; wider vectors compute the same IEEE operations. It found a
# miscompilation when it first ran (see `running_max` in crates/exo-core/src/float.rs).
set -euo pipefail
cd "$(dirname "$0")/.."
run() {
    cargo build --quiet --release -p exo-sim --example fingerprint
    "${CARGO_TARGET_DIR:-target}/release/examples/fingerprint"
}
baseline=$(run)
native=$(CARGO_TARGET_DIR=target/native RUSTFLAGS="-C target-cpu=native" run)
echo "baseline: $baseline"
echo "native:   $native"
if [ "$baseline" != "$native" ]; then
    echo "the build for this CPU computes different bits from the baseline build" >&2
    exit 1
fi
