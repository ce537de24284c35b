#!/usr/bin/env bash
# The real-time stack computes the same bits in every build for x86-64: the portable x86-64
# target (SSE2), the default x86-64-v3 (AVX2, FMA: .cargo/config.toml) and the machine's own
# CPU (`-C target-cpu=native`, AVX-512 where it has it): the fingerprint of
# crates/exo-sim/examples/fingerprint.rs must be equal in all three.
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
default=$(run)
native=$(CARGO_TARGET_DIR=target/native RUSTFLAGS="-C target-cpu=native" run)
echo "default (x86-64-v3 on x86-64): $default"
echo "native:                        $native"
differ=0
[ "$native" = "$default" ] || differ=1
if [ "$(uname -m)" = x86_64 ]; then
    portable=$(CARGO_TARGET_DIR=target/portable RUSTFLAGS="-C target-cpu=x86-64" run)
    echo "portable x86-64:               $portable"
    [ "$portable" = "$default" ] || differ=1
fi
if [ "$differ" = 1 ]; then
    echo "builds for different CPUs compute different bits" >&2
    exit 1
fi
