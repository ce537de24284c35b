//! Proof that the real-time path allocates nothing: a counting global allocator (this test
//! binary only, since the allocator is process-wide; it counts on the test thread) wraps the system allocator, and ≥ 100 000
//! lifecycle updates (H∞ filter + linearization + Riccati + gain) plus simulated plant steps
//! run along gait-like and step trajectories after activation with the counters armed.

#![allow(clippy::panic)] // a test binary: failures are panics

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use exo_core::control::Trajectory;
use exo_core::filter::FilterSettings;
use exo_core::hinf::HinfSettings;
use exo_core::lifecycle::{EffortCommand, ExoController, JointMeasurement, LifecycleSettings, UpdateStatus};
use exo_core::model::join;
use exo_core::trajectory::{gait, MinJerkSegment, MinJerkSteps};
use exo_core::types::{Mat2, Mat4, Vec2, Vec4};
use exo_core::{plant, ExoParams, Exoskeleton};

struct Counting;

thread_local! {
    /// Armed on the test's own thread only: libtest's other threads (its timer, its output
    /// capture) may allocate at any time and are not the real-time path.
    static ARMED: Cell<bool> = const { Cell::new(false) };
}

fn armed() -> bool {
    ARMED.try_with(Cell::get).unwrap_or(false)
}
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);
static DEALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if armed() {
            ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        if armed() {
            DEALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        }
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if armed() {
            ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

const DT: f64 = 1e-3;

static STEPS: [MinJerkSegment; 3] = [
    MinJerkSegment { t_start: 0.5, duration: 0.8, q_target: Vec2::new(0.6, 1.0) },
    MinJerkSegment { t_start: 2.0, duration: 0.8, q_target: Vec2::new(-0.2, 0.1) },
    MinJerkSegment { t_start: 3.5, duration: 1.0, q_target: Vec2::new(1.2, 1.4) },
];

fn settings() -> LifecycleSettings {
    LifecycleSettings {
        update_rate_hz: 1.0 / DT,
        controller: HinfSettings { torque_limit: Vec2::new(150.0, 100.0), ..HinfSettings::default() },
        filter: FilterSettings {
            theta: 1e-3,
            ..FilterSettings::new(Mat4::from_diagonal(&Vec4::new(1e-10, 1e-5, 1e-10, 1e-5)), Mat2::identity() * 1e-6)
        },
        filter_substeps: 2,
        filter_p0: Mat4::identity() * 1e-4,
    }
}

/// Runs `ticks` closed-loop samples with the counters armed after activation; returns the
/// number of updates that were not `Ok`.
fn closed_loop<T: Trajectory + Copy>(model: Exoskeleton, reference: T, ticks: usize) -> usize {
    let mut controller = ExoController::new(model, reference);
    assert_eq!(controller.configure(&settings()), Ok(()));
    let r0 = reference.at(0.0);
    let mut x = join(&(r0.q + Vec2::new(0.05, -0.05)), &r0.dq);
    assert_eq!(controller.activate(&r0.state()), Ok(()));
    let mut command = EffortCommand::default();
    let mut degraded = 0;
    ARMED.with(|a| a.set(true));
    for k in 0..ticks {
        let t = k as f64 * DT;
        let measurement = JointMeasurement { hip_position: x[0], knee_position: x[2] };
        if controller.update(t, DT, &measurement, &mut command) != UpdateStatus::Ok {
            degraded += 1;
        }
        let u = Vec2::new(command.hip_effort, command.knee_effort);
        x = match plant::step(&model, &x, &u, &Vec2::zeros(), DT, 4) {
            Ok(next) => next,
            Err(e) => panic!("plant step failed: {e}"),
        };
    }
    ARMED.with(|a| a.set(false));
    let e = x - reference.at(ticks as f64 * DT).state();
    assert!(e[0].abs() < 1e-3 && e[2].abs() < 1e-3, "the loop did not track: {e:?}");
    degraded
}

#[test]
fn control_ticks_and_plant_steps_allocate_nothing() {
    let model = match Exoskeleton::new(ExoParams::adult_default()) {
        Ok(m) => m,
        Err(e) => panic!("{e}"),
    };
    let gait = gait();
    let steps = match MinJerkSteps::new(Vec2::new(0.0, 0.0), &STEPS) {
        Ok(t) => t,
        Err(e) => panic!("{e}"),
    };
    let degraded = closed_loop(model, gait, 60_000) + closed_loop(model, steps, 50_000);
    assert_eq!(ALLOCATIONS.load(Ordering::SeqCst), 0, "allocations on the real-time path");
    assert_eq!(DEALLOCATIONS.load(Ordering::SeqCst), 0, "deallocations on the real-time path");
    assert_eq!(degraded, 0);
}
