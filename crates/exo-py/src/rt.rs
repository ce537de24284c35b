//! The fixed-rate loop runner of exo-rt, reachable from Python (`exohinf loop`).

use exo_rt::{exo_loop, LoopOptions};
use pyo3::prelude::*;

use crate::errors::{error, Kind};

/// Runs the H∞ controller and filter at `rate` Hz for `seconds` against the simulated leg
/// (absolute-deadline sleeping, optional CPU pinning and SCHED_FIFO) and returns the timing
/// report as a JSON string. With `prewarm`, each wake-up first runs the update on a copy of
/// the controller, so that the timed update starts with warm caches. Releases the GIL for the
/// whole run.
#[pyfunction]
#[pyo3(signature = (rate = 1000.0, seconds = 10.0, cpu = None, fifo = None, spin_us = 50, prewarm = false))]
fn run_loop(
    py: Python<'_>,
    rate: f64,
    seconds: f64,
    cpu: Option<usize>,
    fifo: Option<i32>,
    spin_us: u64,
    prewarm: bool,
) -> PyResult<String> {
    if !(rate.is_finite() && rate > 0.0 && seconds.is_finite() && seconds > 0.0) {
        return Err(error(Kind::Parameter, format!("rate and seconds must be finite and > 0, got {rate}, {seconds}")));
    }
    let options = LoopOptions {
        rate_hz: rate,
        ticks: (seconds * rate).round() as usize,
        spin_ns: spin_us * 1000,
        cpu,
        fifo_priority: fifo,
    };
    let report = py.detach(|| exo_loop::run(&options, prewarm)).map_err(|e| error(Kind::Parameter, e.to_string()))?;
    serde_json::to_string(&report).map_err(|e| error(Kind::Input, e.to_string()))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(run_loop, m)?)
}
