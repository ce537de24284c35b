//! A fixed-rate loop in the style of an embedded control task: absolute deadlines on
//! `CLOCK_MONOTONIC` (`clock_nanosleep` with `TIMER_ABSTIME`, so errors never accumulate), a
//! short busy-wait tail for the last microseconds, optional core pinning and `SCHED_FIFO`, and
//! per-tick timing statistics gathered into buffers sized before the loop starts.

use serde::Serialize;

pub mod exo_loop;

/// How to run the loop.
#[derive(Clone, Debug)]
pub struct LoopOptions {
    /// Loop rate \[Hz\] > 0.
    pub rate_hz: f64,
    /// Number of ticks to run.
    pub ticks: usize,
    /// Sleep until this long before each deadline, then spin \[ns\].
    pub spin_ns: u64,
    /// Pin the thread to this CPU.
    pub cpu: Option<usize>,
    /// Run under `SCHED_FIFO` with this priority (1–99), when permitted.
    pub fifo_priority: Option<i32>,
}

impl LoopOptions {
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.rate_hz).round() as u64
    }
}

/// What the real-time set-up achieved, in words (a failure is not fatal: the loop still runs).
#[derive(Clone, Debug, Serialize)]
pub struct RtSetup {
    pub cpu_pinning: String,
    pub scheduler: String,
    /// A set-up that will stall the loop (see `rt_throttling_warning`).
    pub warning: Option<String>,
}

fn os_error(what: &str) -> String {
    let e = std::io::Error::last_os_error();
    let hint = if e.raw_os_error() == Some(libc::EPERM) {
        " (not permitted: run as root or grant CAP_SYS_NICE / an rtprio limit)"
    } else {
        ""
    };
    format!("{what} failed: {e}{hint}")
}

/// Pins the calling thread and switches it to `SCHED_FIFO` as requested.
pub fn apply_realtime(options: &LoopOptions) -> RtSetup {
    let cpu_pinning = match options.cpu {
        None => "not requested".to_string(),
        Some(cpu) => {
            // SAFETY: cpu_set_t is plain data; CPU_SET writes within it for cpu < CPU_SETSIZE.
            unsafe {
                let mut set: libc::cpu_set_t = std::mem::zeroed();
                if cpu >= libc::CPU_SETSIZE as usize {
                    format!("cpu {cpu} is out of range")
                } else {
                    libc::CPU_SET(cpu, &mut set);
                    if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0 {
                        format!("pinned to cpu {cpu}")
                    } else {
                        os_error("sched_setaffinity")
                    }
                }
            }
        }
    };
    let (scheduler, fifo) = match options.fifo_priority {
        None => ("SCHED_OTHER (SCHED_FIFO not requested)".to_string(), false),
        Some(priority) => {
            let param = libc::sched_param { sched_priority: priority };
            // SAFETY: a valid sched_param for the calling thread (pid 0).
            if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0 {
                (format!("SCHED_FIFO priority {priority}"), true)
            } else {
                (format!("SCHED_OTHER ({})", os_error("sched_setscheduler(SCHED_FIFO)")), false)
            }
        }
    };
    let warning = if fifo { rt_throttling_warning(options, read_rt_budget()) } else { None };
    RtSetup { cpu_pinning, scheduler, warning }
}

/// The kernel's real-time budget (`kernel.sched_rt_runtime_us`, `kernel.sched_rt_period_us`)
/// [µs]; runtime −1 means unlimited. `None` where /proc does not tell.
fn read_rt_budget() -> Option<(i64, i64)> {
    let read = |name: &str| std::fs::read_to_string(format!("/proc/sys/kernel/{name}")).ok()?.trim().parse().ok();
    Some((read("sched_rt_runtime_us")?, read("sched_rt_period_us")?))
}

/// A `SCHED_FIFO` thread that busy-waits through the whole period never sleeps, so the
/// kernel's real-time throttling stops it for (period − runtime) of every throttling period
/// (50 ms per second by default): measured here, 494 of 10 000 deadlines missed by up to 51 ms.
fn rt_throttling_warning(options: &LoopOptions, budget: Option<(i64, i64)>) -> Option<String> {
    let (runtime, period) = budget?;
    let spins_through = options.spin_ns >= options.period_ns();
    (spins_through && runtime >= 0 && runtime < period).then(|| {
        format!(
            "the busy-wait covers the whole period under SCHED_FIFO: the kernel's real-time \
             throttling (kernel.sched_rt_runtime_us = {runtime} of {period}) will stop this thread for \
             {} µs every {period} µs; spin under SCHED_OTHER on a pinned core, or leave part of the \
             period to sleep",
            period - runtime
        )
    })
}

/// CLOCK_MONOTONIC now \[ns\].
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes a timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

fn sleep_until_ns(deadline: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: absolute sleep on CLOCK_MONOTONIC; EINTR just returns early and the spin tail
    // (or the next loop) absorbs it.
    unsafe { libc::clock_nanosleep(libc::CLOCK_MONOTONIC, libc::TIMER_ABSTIME, &ts, std::ptr::null_mut()) };
}

/// Percentiles of a set of durations \[ns\].
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct Summary {
    pub p50: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
    pub mean: f64,
}

impl Summary {
    /// Nearest-rank percentiles of `values` (sorted in place).
    pub fn of(values: &mut [f64]) -> Self {
        if values.is_empty() {
            return Self::default();
        }
        values.sort_by(f64::total_cmp);
        let rank = |p: f64| values[((p * values.len() as f64).ceil() as usize).clamp(1, values.len()) - 1];
        Self {
            p50: rank(0.50),
            p99: rank(0.99),
            p999: rank(0.999),
            max: values[values.len() - 1],
            mean: values.iter().sum::<f64>() / values.len() as f64,
        }
    }
}

/// Timing of a run, all durations in microseconds.
#[derive(Clone, Debug, Serialize)]
pub struct LoopStats {
    pub rate_hz: f64,
    pub ticks: usize,
    /// |actual period − nominal period| between consecutive tick starts.
    pub period_jitter_us: Summary,
    /// Lateness of each wake-up past its deadline.
    pub wake_latency_us: Summary,
    /// Time spent in the tick function.
    pub compute_us: Summary,
    /// Ticks whose work ended after the next deadline.
    pub deadline_misses: usize,
    pub setup: RtSetup,
}

/// The work of a fixed-rate loop. A closure `FnMut(usize)` is a task with only a tick.
pub trait PeriodicTask {
    /// The work due at deadline k; its time is the tick's compute time.
    fn tick(&mut self, k: usize);

    /// Runs when the thread wakes for deadline k, before the busy-wait to it, untimed: room for
    /// work that makes the tick itself faster (a dry run that brings caches and branch
    /// predictors back after the sleep). Skipped when the thread wakes at or after the
    /// deadline; it should take well under the spin tail (`spin_ns`), or it delays the tick.
    /// Default: nothing.
    fn prepare(&mut self, _k: usize) {}
}

impl<F: FnMut(usize)> PeriodicTask for F {
    fn tick(&mut self, k: usize) {
        self(k)
    }
}

/// Runs `task.tick(k)` for k = 0..ticks at absolute deadlines start + k·period.
pub fn run_fixed_rate(options: &LoopOptions, task: &mut impl PeriodicTask) -> LoopStats {
    let setup = apply_realtime(options);
    let period = options.period_ns();
    let mut starts = Vec::with_capacity(options.ticks);
    let mut wake = Vec::with_capacity(options.ticks);
    let mut compute = Vec::with_capacity(options.ticks);
    let mut misses = 0;
    let origin = now_ns() + period;
    for k in 0..options.ticks {
        let deadline = origin + k as u64 * period;
        sleep_until_ns(deadline.saturating_sub(options.spin_ns));
        if now_ns() < deadline {
            task.prepare(k);
        }
        let mut now = now_ns();
        while now < deadline {
            std::hint::spin_loop();
            now = now_ns();
        }
        task.tick(k);
        let end = now_ns();
        if end > deadline + period {
            misses += 1;
        }
        starts.push(now);
        wake.push((now - deadline) as f64 / 1e3);
        compute.push((end - now) as f64 / 1e3);
    }
    let mut jitter: Vec<f64> = starts.windows(2).map(|w| ((w[1] - w[0]) as f64 - period as f64).abs() / 1e3).collect();
    LoopStats {
        rate_hz: options.rate_hz,
        ticks: options.ticks,
        period_jitter_us: Summary::of(&mut jitter),
        wake_latency_us: Summary::of(&mut wake),
        compute_us: Summary::of(&mut compute),
        deadline_misses: misses,
        setup,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warns_of_rt_throttling_only_for_a_spin_through_the_period() {
        let options = |spin_ns| LoopOptions { rate_hz: 1000.0, ticks: 1, spin_ns, cpu: None, fifo_priority: Some(50) };
        let budget = Some((950_000, 1_000_000));
        let warning = rt_throttling_warning(&options(1_000_000), budget);
        assert!(warning.is_some_and(|w| w.contains("50000 µs every 1000000 µs")));
        assert_eq!(rt_throttling_warning(&options(50_000), budget), None);
        assert_eq!(rt_throttling_warning(&options(1_000_000), Some((-1, 1_000_000))), None);
        assert_eq!(rt_throttling_warning(&options(1_000_000), None), None);
    }

    #[test]
    fn nearest_rank_percentiles() {
        let mut v: Vec<f64> = (1..=1000).rev().map(f64::from).collect();
        let s = Summary::of(&mut v);
        assert_eq!((s.p50, s.p99, s.p999, s.max), (500.0, 990.0, 999.0, 1000.0));
        assert!((s.mean - 500.5).abs() < 1e-12);
    }

    #[test]
    fn loop_keeps_its_rate() {
        let options = LoopOptions { rate_hz: 2000.0, ticks: 200, spin_ns: 50_000, cpu: None, fifo_priority: None };
        let mut count = 0;
        let t0 = now_ns();
        let stats = run_fixed_rate(&options, &mut |_| count += 1);
        let elapsed = (now_ns() - t0) as f64 / 1e9;
        assert_eq!(count, 200);
        assert_eq!(stats.ticks, 200);
        // 200 ticks at 2 kHz take 0.1 s (plus the first period); a loaded box may add a little.
        assert!(elapsed > 0.1 && elapsed < 0.3, "{elapsed}");
    }
}
