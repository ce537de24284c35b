//! `exo-loop`: the H∞ controller and filter in a fixed-rate loop against the simulated leg;
//! prints period jitter, wake-up latency and compute time per tick (p50/p99/p99.9/max), the
//! deadline misses, and a JSON summary.

use std::process::ExitCode;

use clap::Parser;
use exo_rt::{exo_loop, LoopOptions, Summary};

#[derive(Parser)]
#[command(version, about)]
struct Args {
    /// Loop rate \[Hz\].
    #[arg(long, default_value_t = 1000.0)]
    rate: f64,
    /// Duration \[s\].
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Pin the loop thread to this CPU.
    #[arg(long)]
    cpu: Option<usize>,
    /// Run under SCHED_FIFO with this priority (1-99) when permitted.
    #[arg(long)]
    fifo: Option<i32>,
    /// Busy-wait this long before each deadline \[µs\].
    #[arg(long, default_value_t = 50)]
    spin_us: u64,
    /// Before each busy-wait, run the update once on a copy of the controller (with the last
    /// measurement), so that the real update starts with warm caches.
    #[arg(long)]
    prewarm: bool,
    /// Also write the JSON summary to this file.
    #[arg(long)]
    json: Option<std::path::PathBuf>,
}

fn row(name: &str, s: &Summary) {
    println!("{name:<28} {:>9.2} {:>9.2} {:>9.2} {:>9.2}", s.p50, s.p99, s.p999, s.max);
}

fn main() -> ExitCode {
    let args = Args::parse();
    if !(args.rate.is_finite() && args.rate > 0.0 && args.seconds.is_finite() && args.seconds > 0.0) {
        eprintln!("exo-loop: --rate and --seconds must be finite and > 0");
        return ExitCode::from(2);
    }
    let options = LoopOptions {
        rate_hz: args.rate,
        ticks: (args.seconds * args.rate).round() as usize,
        spin_ns: args.spin_us * 1000,
        cpu: args.cpu,
        fifo_priority: args.fifo,
    };
    let report = match exo_loop::run(&options, args.prewarm) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("exo-loop: {e}");
            return ExitCode::FAILURE;
        }
    };
    let t = &report.timing;
    println!("exo-loop: {} ticks at {} Hz; {}; {}", t.ticks, t.rate_hz, t.setup.scheduler, t.setup.cpu_pinning);
    if let Some(warning) = &t.setup.warning {
        eprintln!("exo-loop: warning: {warning}");
    }
    println!("{:<28} {:>9} {:>9} {:>9} {:>9}", "[µs]", "p50", "p99", "p99.9", "max");
    row("period jitter", &t.period_jitter_us);
    row("wake-up latency", &t.wake_latency_us);
    row("tick compute (ctrl+plant)", &t.compute_us);
    row("controller update", &report.controller_compute_us);
    println!("deadline misses: {}; degraded updates: {}", t.deadline_misses, report.degraded_updates);
    println!(
        "RMS tracking error [deg]: hip {:.4}, knee {:.4}",
        report.rms_error[0].to_degrees(),
        report.rms_error[1].to_degrees()
    );
    let json = match serde_json::to_string_pretty(&report) {
        Ok(j) => j,
        Err(e) => {
            eprintln!("exo-loop: {e}");
            return ExitCode::FAILURE;
        }
    };
    println!("{json}");
    if let Some(path) = args.json {
        if let Err(e) = std::fs::write(&path, &json) {
            eprintln!("exo-loop: cannot write {}: {e}", path.display());
            return ExitCode::FAILURE;
        }
    }
    ExitCode::SUCCESS
}
