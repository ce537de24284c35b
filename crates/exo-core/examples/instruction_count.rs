//! Runs one benchmark workload N times, for instruction counts that do not drift with the
//! shared box's speed (`scripts/instructions.sh` runs it under callgrind at two N and prints
//! the difference per run):
//!
//!     instruction_count WORKLOAD N
//!
//! WORKLOAD is a Riccati solve of `--bench riccati`'s problem — `cold` (default settings),
//! `certificates`, `bare`, `warm` (from the extrapolated P, certificates: the controller's),
//! `warm_kept` (the same in a workspace kept from run to run, as the controller does) —
//! or `tick` / `tick_cold`, the warm / cold tick of `--bench tick` along the gait (the leg on
//! its reference; the reference is sampled for the measurements too, ≈ 0.6 k instructions per
//! run).

#![allow(clippy::expect_used)] // a measurement tool: bad arguments stop it loudly

use std::hint::black_box;

use exo_core::control::Trajectory;
use exo_core::lifecycle::{EffortCommand, ExoController, JointMeasurement};
use exo_core::riccati::{self, RiccatiSettings};
use exo_core::trajectory::gait;

#[path = "../benches/common/mod.rs"]
mod common;

fn main() {
    let mut args = std::env::args().skip(1);
    let workload = args.next().expect("usage: instruction_count WORKLOAD N");
    let runs: usize = args.next().and_then(|n| n.parse().ok()).expect("N: a count of runs");
    let (a, s, q, _, extrapolated) = common::riccati_problem();
    let certificates = RiccatiSettings { spectra: false, ..RiccatiSettings::default() };
    let solve = |settings: RiccatiSettings| {
        for _ in 0..runs {
            black_box(riccati::solve(black_box(&a), black_box(&s), black_box(&q), &settings)).ok();
        }
    };
    match workload.as_str() {
        "cold" => solve(RiccatiSettings::default()),
        "certificates" => solve(certificates),
        "bare" => solve(RiccatiSettings { refine: false, ..certificates }),
        "warm" => {
            for _ in 0..runs {
                black_box(riccati::solve_warm(
                    black_box(&a),
                    black_box(&s),
                    black_box(&q),
                    &extrapolated,
                    &certificates,
                ))
                .ok();
            }
        }
        "warm_kept" => {
            let mut workspace = riccati::RiccatiWorkspace::new();
            for _ in 0..runs {
                black_box(riccati::solve_with(
                    &mut workspace,
                    black_box(&a),
                    black_box(&s),
                    black_box(&q),
                    Some(black_box(&extrapolated)),
                    &certificates,
                ))
                .ok();
            }
        }
        "tick" | "tick_cold" => {
            let controller =
                if workload == "tick" { common::controller_settings() } else { common::cold_controller_settings() };
            let gait = gait();
            let mut tick = ExoController::new(common::model(), gait);
            tick.configure(&common::lifecycle_settings(controller)).expect("configure");
            tick.activate(&gait.at(0.0).state()).expect("activate");
            let mut command = EffortCommand::default();
            for k in 0..runs {
                let t = k as f64 * common::DT;
                let q = gait.at(t).q;
                let measurement = JointMeasurement { hip_position: q[0], knee_position: q[1] };
                tick.update(t, common::DT, black_box(&measurement), &mut command);
            }
        }
        other => {
            eprintln!("unknown workload {other:?}: cold, certificates, bare, warm, warm_kept, tick or tick_cold");
            std::process::exit(2);
        }
    }
}
