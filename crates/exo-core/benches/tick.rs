//! Criterion benchmarks of the real-time path at n = 4: model, Jacobians, filter step, plant
//! step, and the whole control tick (filter + linearization + Riccati + gain) on the warm and
//! the cold path. A last pass times 100 000 consecutive ticks along a gait-like trajectory one
//! by one and prints the worst case and the tail percentiles.

#![allow(clippy::expect_used)] // benchmark set-up: a failure should stop the run loudly

use std::hint::black_box;
use std::time::Instant;

use common::{cold_controller_settings, controller_settings, filter_settings, lifecycle_settings, model, DT};
use criterion::{criterion_group, criterion_main, Criterion};
use exo_core::control::{JointController, RefPoint, StateEstimator, Trajectory};
use exo_core::filter::{HinfKalmanFilter, DEFAULT_SUBSTEPS};
use exo_core::hinf::HinfController;
use exo_core::lifecycle::{EffortCommand, ExoController, JointMeasurement};
use exo_core::trajectory::{gait, Multisine, Sine};
use exo_core::types::{Mat4, Vec2, Vec4};
use exo_core::{plant, Exoskeleton};

mod common;

fn benches(c: &mut Criterion) {
    let m = model();
    let x = Vec4::new(0.3, 0.8, 0.6, -1.1);
    let u = Vec2::new(12.0, -4.0);
    c.bench_function("model/dynamics", |b| b.iter(|| m.dynamics(black_box(&x), black_box(&u))));
    c.bench_function("model/jacobians", |b| b.iter(|| m.jacobians(black_box(&x), black_box(&u))));
    c.bench_function("plant/step_rk4x4", |b| b.iter(|| plant::step(&m, black_box(&x), &u, &Vec2::zeros(), DT, 4)));

    let mut filter =
        HinfKalmanFilter::new(m, DT, DEFAULT_SUBSTEPS, filter_settings(), x, Mat4::identity() * 1e-4).expect("filter");
    let y = Vec2::new(x[0], x[2]);
    c.bench_function("filter/step", |b| b.iter(|| StateEstimator::update(&mut filter, black_box(&y), &u)));

    let reference = RefPoint { q: Vec2::new(0.3, 0.6), dq: Vec2::new(0.8, -1.1), ddq: Vec2::zeros() };
    let mut warm = HinfController::new(m, controller_settings()).expect("controller");
    warm.update(&x, &reference);
    c.bench_function("controller/update_warm", |b| b.iter(|| warm.update(black_box(&x), &reference)));
    let cold_settings = cold_controller_settings();
    let mut cold = HinfController::new(m, cold_settings).expect("controller");
    c.bench_function("controller/update_cold", |b| b.iter(|| cold.update(black_box(&x), &reference)));

    let gait = gait();
    for (name, controller) in [
        ("tick/filter+controller (gait, warm)", controller_settings()),
        ("tick/filter+controller (gait, cold)", cold_settings),
    ] {
        let mut tick = ExoController::new(m, gait);
        tick.configure(&lifecycle_settings(controller)).expect("configure");
        tick.activate(&gait.at(0.0).state()).expect("activate");
        let mut command = EffortCommand::default();
        // The measurements (the leg on its reference) are sampled before timing: a tick starts
        // from encoder readings, and the reference's own sines would add ≈ 0.1 µs. The table
        // repeats after 10 s, where t jumps back once (a single warm start off its track).
        let measurements: Vec<JointMeasurement> = (0..10_000)
            .map(|k| {
                let q = gait.at(k as f64 * DT).q;
                JointMeasurement { hip_position: q[0], knee_position: q[1] }
            })
            .collect();
        let mut k = 0usize;
        c.bench_function(name, |b| {
            b.iter(|| {
                let i = k % measurements.len();
                k += 1;
                tick.update(i as f64 * DT, DT, &measurements[i], &mut command)
            })
        });
    }
    worst_case(m, gait);
}

/// 100 000 consecutive ticks in closed loop with the plant, each timed alone.
fn worst_case(m: Exoskeleton, gait: Multisine<&'static [Sine; 2]>) {
    let mut tick = ExoController::new(m, gait);
    tick.configure(&lifecycle_settings(controller_settings())).expect("configure");
    let mut x = gait.at(0.0).state();
    tick.activate(&x).expect("activate");
    let mut command = EffortCommand::default();
    let mut times = Vec::with_capacity(100_000);
    for k in 0..100_000 {
        let t = k as f64 * DT;
        let start = Instant::now();
        tick.update(t, DT, &JointMeasurement { hip_position: x[0], knee_position: x[2] }, &mut command);
        times.push(start.elapsed().as_nanos() as f64 / 1e3);
        x = plant::step(&m, &x, &Vec2::new(command.hip_effort, command.knee_effort), &Vec2::zeros(), DT, 4)
            .expect("plant");
    }
    times.sort_by(f64::total_cmp);
    let at = |p: f64| times[((p * times.len() as f64) as usize).min(times.len() - 1)];
    println!(
        "worst case over {} closed-loop ticks [µs]: p50 {:.2}, p99 {:.2}, p99.9 {:.2}, p99.99 {:.2}, max {:.2}",
        times.len(),
        at(0.5),
        at(0.99),
        at(0.999),
        at(0.9999),
        times[times.len() - 1]
    );
}

criterion_group!(tick, benches);
criterion_main!(tick);
