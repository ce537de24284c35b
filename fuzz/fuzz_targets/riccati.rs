//! cargo-fuzz target: bytes → Riccati data → every solver entry, checked against the
//! documented contract (see `exo_fuzz::check`).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    exo_fuzz::check(data);
});
