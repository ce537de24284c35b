#!/usr/bin/env bash
# Instructions per run of a benchmark workload (see crates/exo-core/examples/instruction_count.rs),
# counted by callgrind at 1000 and 2000 runs (the difference removes the set-up), in the release
# profile the product ships with (fat LTO):
#
#     scripts/instructions.sh cold|certificates|bare|warm|warm_kept|tick|tick_cold
#
# Needs valgrind (Debian: apt-get install valgrind).
set -euo pipefail
workload=${1:?usage: scripts/instructions.sh cold|certificates|bare|warm|warm_kept|tick|tick_cold}
command -v valgrind >/dev/null || { echo "valgrind is not installed" >&2; exit 1; }
cargo build --quiet --release -p exo-core --example instruction_count
binary=target/release/examples/instruction_count
count() {
    valgrind --tool=callgrind --callgrind-out-file=/dev/null "$binary" "$workload" "$1" 2>&1 |
        sed -n 's/.*refs: *//p' | tr -d ,
}
low=$(count 1000)
high=$(count 2000)
echo "$workload: $(( (high - low) / 1000 )) instructions per run"
