//! `simulate_batch` from Python: many closed-loop runs in parallel in Rust (exo-sim's
//! `batch::run_batch`, a rayon pool), the GIL released while they run. The jobs are read with
//! the GIL (each one exactly as `simulate` reads its arguments), then the runs go to a worker
//! thread while this thread, every 100 ms, reports progress to a Python callback and checks for
//! Ctrl-C (which cancels the jobs not yet started). The result is one summary per job, as
//! columns: a dict of NumPy arrays (and two lists of strings), ready for `pandas.DataFrame`.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Duration;

use exo_core::control::{JointController, StateEstimator, Trajectory};
use exo_core::types::{Mat4, Vec2, Vec4};
use exo_core::Exoskeleton;
use exo_sim::batch::{run_batch, BatchOptions, Job, JobOutcome, JobSummary};
use exo_sim::SimConfig;
use numpy::PyArray1;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::control::{controller_dt, controller_from_py};
use crate::convert::fixed;
use crate::errors::{error, parameter_error, Kind};
use crate::filter::estimator_from_py;
use crate::model::{PyExoParams, PyExoskeleton};
use crate::pycontroller::PyPythonController;
use crate::sim::{pair, same_dt, PyDisturbance, PyReference, RefData};

/// A job read from Python, its reference an index into the batch's distinct references.
struct Prepared {
    plant: Exoskeleton,
    controller: Box<dyn JointController + Send>,
    estimator: Option<Box<dyn StateEstimator + Send>>,
    reference: usize,
    config: SimConfig,
}

/// `getattr(job, name)`, None for a missing attribute or a Python None.
fn optional<'py>(job: &Bound<'py, PyAny>, name: &str) -> PyResult<Option<Bound<'py, PyAny>>> {
    match job.getattr(name) {
        Ok(v) if v.is_none() => Ok(None),
        Ok(v) => Ok(Some(v)),
        Err(_) => Ok(None),
    }
}

fn required<'py>(job: &Bound<'py, PyAny>, name: &str) -> PyResult<Bound<'py, PyAny>> {
    optional(job, name)?.ok_or_else(|| error(Kind::Input, format!("job: missing {name}")))
}

fn plant_of(obj: &Bound<'_, PyAny>) -> PyResult<Exoskeleton> {
    if let Ok(p) = obj.cast::<PyExoskeleton>() {
        return Ok(p.get().0);
    }
    if let Ok(p) = obj.cast::<PyExoParams>() {
        return Exoskeleton::new(p.get().0).map_err(parameter_error);
    }
    Err(error(Kind::Input, format!("plant: expected an Exoskeleton or ExoParams, got {}", obj.get_type().name()?)))
}

/// Reads one job exactly as `simulate` reads its arguments (same defaults, same checks).
fn prepare(job: &Bound<'_, PyAny>, refs: &mut Vec<RefData>, seen: &mut HashMap<usize, usize>) -> PyResult<Prepared> {
    let plant = plant_of(&required(job, "plant")?)?;
    let controller = required(job, "controller")?;
    if controller.cast::<PyPythonController>().is_ok() {
        return Err(error(
            Kind::Input,
            "controller: a PythonController cannot run in simulate_batch (the batch runs Rust controllers in parallel); use simulate",
        ));
    }
    let design_dt = controller_dt(&controller)?;
    let dt = match optional(job, "dt")? {
        Some(v) => v.extract::<f64>()?,
        None => design_dt,
    };
    same_dt("the controller", design_dt, dt)?;
    let estimator = match optional(job, "estimator")? {
        Some(obj) => {
            let (e, own) = estimator_from_py(&obj)?;
            same_dt("the estimator", own, dt)?;
            Some(e)
        }
        None => None,
    };
    let reference_obj = required(job, "reference")?;
    let reference = reference_obj
        .cast::<PyReference>()
        .map_err(|_| error(Kind::Input, "reference: expected an exohinf.Reference"))?;
    let key = reference_obj.as_ptr() as usize;
    let index = match seen.get(&key) {
        Some(&i) => i,
        None => {
            refs.push(reference.get().0.clone());
            seen.insert(key, refs.len() - 1);
            refs.len() - 1
        }
    };
    let x0: Vec4 = match optional(job, "x0")? {
        Some(x) => fixed(&x, "x0")?,
        None => refs[index].at(0.0).state(),
    };
    let noise = optional(job, "noise_std")?.map_or(Ok(Vec2::zeros()), |s| pair(&s, "noise_std"))?;
    let disturbance = match optional(job, "disturbance")? {
        Some(d) => Some(
            d.cast::<PyDisturbance>()
                .map_err(|_| error(Kind::Input, "disturbance: expected an exohinf.Disturbance"))?
                .get()
                .0
                .clone(),
        ),
        None => None,
    };
    let int = |name: &str, default: u64| -> PyResult<u64> { optional(job, name)?.map_or(Ok(default), |v| v.extract()) };
    let config = SimConfig {
        dt,
        duration: required(job, "duration")?.extract()?,
        substeps: u32::try_from(int("substeps", 4)?).map_err(|_| error(Kind::Parameter, "substeps: too large"))?,
        x0,
        x_hat0: optional(job, "x_hat0")?.map(|x| fixed(&x, "x_hat0")).transpose()?,
        noise_std: [noise[0], noise[1]],
        delay_samples: usize::try_from(int("delay", 0)?).map_err(|_| error(Kind::Parameter, "delay: too large"))?,
        seed: int("seed", 0)?,
        disturbance,
        faults: crate::faults::faults_from_py(optional(job, "faults")?.as_ref(), plant.params().l2)?,
    };
    config.validate().map_err(parameter_error)?;
    Ok(Prepared { plant, controller: controller_from_py(&controller)?, estimator, reference: index, config })
}

/// Adds "in job i" to an exception raised while reading job i (keeping its type).
fn in_job(py: Python<'_>, e: PyErr, i: usize) -> PyErr {
    let _ = e.value(py).call_method1("add_note", (format!("in simulate_batch job {i}"),));
    e
}

fn failure(outcome: &JobOutcome) -> Option<String> {
    match outcome {
        JobOutcome::Completed => None,
        JobOutcome::PlantFailed { t, error } => {
            Some(format!("plant integration failed in the sample starting at t = {t} s: {error}"))
        }
        JobOutcome::Invalid(e) => Some(e.to_string()),
        JobOutcome::Panicked => Some("the run panicked (a bug in exohinf)".into()),
        JobOutcome::Cancelled => Some("cancelled".into()),
    }
}

fn columns<'py>(py: Python<'py>, out: &[JobSummary]) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let metric = |f: &dyn Fn(&exo_sim::Metrics) -> f64| -> Vec<f64> {
        out.iter().map(|s| s.metrics.as_ref().map_or(f64::NAN, f)).collect()
    };
    let count = |f: &dyn Fn(&exo_sim::Metrics) -> usize| -> Vec<i64> {
        out.iter().map(|s| s.metrics.as_ref().map_or(-1, |m| i64::try_from(f(m)).unwrap_or(i64::MAX))).collect()
    };
    d.set_item("outcome", out.iter().map(|s| s.outcome.name()).collect::<Vec<_>>())?;
    d.set_item("failure", out.iter().map(|s| failure(&s.outcome)).collect::<Vec<_>>())?;
    d.set_item("ticks", PyArray1::from_iter(py, out.iter().map(|s| s.ticks as i64)))?;
    d.set_item("wall_s", PyArray1::from_iter(py, out.iter().map(|s| s.wall_s)))?;
    for (j, joint) in ["hip", "knee"].iter().enumerate() {
        let per_joint: [(&str, Vec<f64>); 6] = [
            ("rms_error", metric(&|m| m.tracking.rms_error[j])),
            ("max_error", metric(&|m| m.tracking.max_error[j])),
            ("settling_band", metric(&|m| m.tracking.settling_band[j])),
            ("settling_time", metric(&|m| m.tracking.settling_time[j])),
            ("peak_torque", metric(&|m| m.tracking.peak_torque[j])),
            ("work", metric(&|m| m.tracking.work[j])),
        ];
        for (name, v) in per_joint {
            d.set_item(format!("{name}_{joint}"), PyArray1::from_vec(py, v))?;
        }
    }
    for (name, v) in [
        ("control_energy", metric(&|m| m.tracking.control_energy)),
        ("error_energy", metric(&|m| m.tracking.error_energy)),
        ("disturbance_energy", metric(&|m| m.tracking.disturbance_energy)),
        ("hinf_ratio", metric(&|m| m.tracking.hinf_ratio)),
    ] {
        d.set_item(name, PyArray1::from_vec(py, v))?;
    }
    for (name, v) in [
        ("control_not_ok", count(&|m| m.control_not_ok)),
        ("estimator_fallbacks", count(&|m| m.estimator_fallbacks)),
        ("estimator_failures", count(&|m| m.estimator_failures)),
    ] {
        d.set_item(name, PyArray1::from_vec(py, v))?;
    }
    for (name, v) in [
        ("tick_median_us", out.iter().map(|s| s.timing.median_ns * 1e-3).collect::<Vec<_>>()),
        ("tick_p99_us", out.iter().map(|s| s.timing.p99_ns * 1e-3).collect()),
        ("tick_max_us", out.iter().map(|s| s.timing.max_ns * 1e-3).collect()),
        ("tick_mean_us", out.iter().map(|s| s.timing.mean_ns * 1e-3).collect()),
    ] {
        d.set_item(name, PyArray1::from_vec(py, v))?;
    }
    Ok(d)
}

/// Runs `jobs` (objects with the attributes of `simulate`'s arguments: plant, controller,
/// reference, duration; optional estimator, x0, noise_std, disturbance, seed, dt, substeps,
/// delay, x_hat0, faults) in parallel and returns the summary columns (see
/// `exohinf.simulate_batch`). `progress(done)` is called about every 100 ms.
#[pyfunction]
#[pyo3(name = "_simulate_batch", signature = (jobs, progress = None, threads = None, timing = true, Q = None))]
#[allow(non_snake_case)]
fn simulate_batch<'py>(
    py: Python<'py>,
    jobs: &Bound<'py, PyAny>,
    progress: Option<Bound<'py, PyAny>>,
    threads: Option<usize>,
    timing: bool,
    Q: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    if threads == Some(0) {
        return Err(error(Kind::Parameter, "threads must be >= 1 (or None for rayon's default)"));
    }
    let weight: Mat4 = Q.map_or(Ok(Mat4::identity()), |q| fixed(q, "Q"))?;
    let (mut refs, mut seen, mut prepared) = (Vec::new(), HashMap::new(), Vec::new());
    for (i, job) in jobs.try_iter()?.enumerate() {
        prepared.push(prepare(&job?, &mut refs, &mut seen).map_err(|e| in_job(py, e, i))?);
    }
    let jobs: Vec<Job<'_>> = prepared
        .into_iter()
        .map(|p| Job {
            plant: p.plant,
            controller: p.controller,
            estimator: p.estimator,
            reference: &refs[p.reference] as &(dyn Trajectory + Sync),
            config: p.config,
        })
        .collect();
    let (done, cancel, finished) = (AtomicUsize::new(0), AtomicBool::new(false), AtomicBool::new(false));
    let options = BatchOptions { threads, weight, timing, progress: Some(&done), cancel: Some(&cancel) };
    let summaries = std::thread::scope(|scope| -> PyResult<Vec<JobSummary>> {
        let worker = scope.spawn(|| {
            let out = run_batch(jobs, &options);
            finished.store(true, Ordering::Release);
            out
        });
        let mut interrupted: Option<PyErr> = None;
        let mut reported = usize::MAX;
        loop {
            py.detach(|| {
                for _ in 0..20 {
                    if finished.load(Ordering::Acquire) {
                        break;
                    }
                    std::thread::sleep(Duration::from_millis(5));
                }
            });
            let now = done.load(Ordering::Relaxed);
            if let (Some(cb), None) = (&progress, &interrupted) {
                if now != reported {
                    reported = now;
                    interrupted = cb.call1((now,)).err();
                }
            }
            if interrupted.is_none() {
                interrupted = py.check_signals().err();
            }
            if interrupted.is_some() {
                cancel.store(true, Ordering::Relaxed);
            }
            if finished.load(Ordering::Acquire) {
                break;
            }
        }
        let joined = py.detach(|| worker.join());
        match (interrupted, joined) {
            (Some(e), _) => Err(e),
            (None, Ok(out)) => Ok(out),
            (None, Err(_)) => Err(error(Kind::Input, "simulate_batch: the worker thread panicked")),
        }
    })?;
    columns(py, &summaries)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(simulate_batch, m)?)
}
