//! Riccati solver timings at n = 4 on the exoskeleton Jacobian at a typical gait state.
//!
//! `cargo bench -p exo-core --bench riccati` prints the medians; the targets on the shared
//! 2-core box are cold ≤ 3 µs and warm ≤ 0.7 µs.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use exo_core::riccati::{self, RiccatiSettings};
use exo_core::types::{Mat4, Vec2, Vec4};
use exo_core::{ExoParams, Exoskeleton};

/// (A, S, Q) at the state x of a gait-like trajectory, and the previous sample's P (1 ms earlier).
fn problem() -> (Mat4, Mat4, Mat4, Mat4) {
    let Ok(model) = Exoskeleton::new(ExoParams::adult_default()) else { unreachable!("default parameters") };
    let q = Mat4::from_diagonal(&Vec4::new(100.0, 1.0, 100.0, 1.0));
    let l = Mat4::identity();
    let state = |t: f64| {
        let w = 2.0 * core::f64::consts::PI;
        Vec4::new(0.4 * (w * t).sin(), 0.4 * w * (w * t).cos(), 0.6 * (1.0 - (w * t).cos()), 0.6 * w * (w * t).sin())
    };
    let lin = |x: Vec4| {
        let Ok(lin) = model.jacobians(&x, &Vec2::new(5.0, -2.0)) else { unreachable!("finite state") };
        let Ok(s) = riccati::hinf_weight(&lin.b, 0.01, 5.0, &l) else { unreachable!("valid weight") };
        (lin.a, s)
    };
    let (a_prev, s_prev) = lin(state(0.299));
    let (a, s) = lin(state(0.300));
    let Ok(prev) = riccati::solve(&a_prev, &s_prev, &q, &RiccatiSettings::default()) else { unreachable!("solvable") };
    (a, s, q, prev.p)
}

fn bench(c: &mut Criterion) {
    let (a, s, q, p_prev) = problem();
    let settings = RiccatiSettings::default();
    let mut group = c.benchmark_group("riccati_n4");
    group.bench_function("cold_schur", |b| {
        b.iter(|| riccati::solve(black_box(&a), black_box(&s), black_box(&q), black_box(&settings)))
    });
    let no_refine = RiccatiSettings { refine: false, ..settings };
    group.bench_function("cold_schur_no_refine", |b| {
        b.iter(|| riccati::solve(black_box(&a), black_box(&s), black_box(&q), black_box(&no_refine)))
    });
    group.bench_function("warm_newton", |b| {
        b.iter(|| {
            riccati::solve_warm(black_box(&a), black_box(&s), black_box(&q), black_box(&p_prev), black_box(&settings))
        })
    });
    let certificates = RiccatiSettings { spectra: false, ..settings };
    group.bench_function("cold_schur_certificates", |b| {
        b.iter(|| riccati::solve(black_box(&a), black_box(&s), black_box(&q), black_box(&certificates)))
    });
    group.bench_function("warm_newton_certificates", |b| {
        b.iter(|| {
            riccati::solve_warm(
                black_box(&a),
                black_box(&s),
                black_box(&q),
                black_box(&p_prev),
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
                &settings,
            )
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
