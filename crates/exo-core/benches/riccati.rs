//! Riccati solver timings at n = 4 on the exoskeleton Jacobian at a typical gait state.
//!
//! `cargo bench -p exo-core --bench riccati` prints the medians; the targets on the shared
//! 2-core box are cold ≤ 3 µs and warm ≤ 0.7 µs. Variants: the default settings (refinement
//! step and spectra in the report), `certificates` (spectra off: the controller's setting),
//! `bare` (certificates and no refinement: the ordered Schur method alone), and the warm path
//! from the previous sample's P or, as the controller does, from the extrapolation
//! 2P(t − 1 ms) − P(t − 2 ms), in a fresh workspace per solve or, as the controller does, in
//! one kept from solve to solve.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use exo_core::riccati::{self, RiccatiSettings};

mod common;

fn bench(c: &mut Criterion) {
    let (a, s, q, p_prev, p_extrapolated) = common::riccati_problem();
    let defaults = RiccatiSettings::default();
    let certificates = RiccatiSettings { spectra: false, ..defaults };
    let bare = RiccatiSettings { refine: false, ..certificates };
    let mut group = c.benchmark_group("riccati_n4");
    for (name, settings) in
        [("cold_schur", defaults), ("cold_schur_certificates", certificates), ("cold_schur_bare", bare)]
    {
        group.bench_function(name, |b| {
            b.iter(|| riccati::solve(black_box(&a), black_box(&s), black_box(&q), black_box(&settings)))
        });
    }
    for (name, settings, guess) in [
        ("warm_newton", defaults, p_prev),
        ("warm_newton_certificates", certificates, p_prev),
        ("warm_newton_extrapolated_certificates", certificates, p_extrapolated),
    ] {
        group.bench_function(name, |b| {
            b.iter(|| {
                riccati::solve_warm(
                    black_box(&a),
                    black_box(&s),
                    black_box(&q),
                    black_box(&guess),
                    black_box(&settings),
                )
            })
        });
    }
    // The controller's warm solve: its scratch kept from sample to sample.
    let mut workspace = riccati::RiccatiWorkspace::new();
    group.bench_function("warm_newton_extrapolated_kept_workspace", |b| {
        b.iter(|| {
            riccati::solve_with(
                &mut workspace,
                black_box(&a),
                black_box(&s),
                black_box(&q),
                Some(black_box(&p_extrapolated)),
                black_box(&certificates),
            )
        })
    });
    let mut p = [0.0; 16];
    group.bench_function("cold_schur_dyn_entry", |b| {
        b.iter(|| {
            riccati::solve_dyn(
                4,
                black_box(a.as_slice()),
                black_box(s.as_slice()),
                black_box(q.as_slice()),
                None,
                &mut p,
                &defaults,
            )
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
