//! References, disturbances and the closed-loop simulation from Python. `simulate` is one FFI
//! call per run and releases the GIL while exo-sim runs; it returns a dict of NumPy arrays
//! that `exohinf.sim.SimResult` wraps.

use exo_core::control::{ControlStatus, RefPoint, Trajectory};
use exo_core::trajectory::{
    spline_second_derivatives, Constant, CubicSpline, MinJerkSegment, MinJerkSteps, Multisine, Sine, SplineEnd,
};
use exo_core::types::{Mat4, Vec2, Vec4};
use exo_core::ParamError;
use exo_sim::{Disturbance, Outcome, SimConfig, SimResult, Tracking};
use numpy::PyArray1;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyFloat, PyInt, PyString, PyTuple};

use crate::control::{controller_dt, controller_from_py};
use crate::convert::{fixed, matrix, rows_out, vector};
use crate::errors::{error, parameter_error, Kind};
use crate::filter::{estimator_from_py, estimator_status_code, ESTIMATOR_STATUS_NAMES};
use crate::model::PyExoskeleton;

/// Names of the controller status codes (index = code).
pub const CONTROL_STATUS_NAMES: [&str; 4] = ["ok", "held_last_gain", "non_finite_input", "faulted"];

pub(crate) fn control_status_code(s: ControlStatus) -> u8 {
    match s {
        ControlStatus::Ok => 0,
        ControlStatus::HeldLastGain => 1,
        ControlStatus::NonFiniteInput => 2,
        ControlStatus::Faulted => 3,
    }
}

fn input_error(e: ParamError) -> PyErr {
    error(Kind::Input, e.to_string())
}

/// The value of a Python number or a 0-d array (a 1-element array is not a number here).
fn scalar(obj: &Bound<'_, PyAny>) -> Option<f64> {
    let zero_dim = obj.getattr("ndim").and_then(|n| n.extract::<usize>()).is_ok_and(|n| n == 0);
    if obj.is_instance_of::<PyFloat>() || obj.is_instance_of::<PyInt>() || zero_dim {
        obj.extract::<f64>().ok()
    } else {
        None
    }
}

/// A per-joint pair from a number (both joints) or an array of shape (2,).
pub(crate) fn pair(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec2> {
    match scalar(obj) {
        Some(v) if v.is_finite() => Ok(Vec2::new(v, v)),
        Some(v) => Err(error(Kind::Input, format!("{name}: {v} is not finite"))),
        None => fixed(obj, name),
    }
}

/// A joint index from 0 / 1 or "hip" / "knee".
pub(crate) fn joint_index(obj: &Bound<'_, PyAny>) -> Option<PyResult<usize>> {
    if let Ok(s) = obj.cast::<PyString>() {
        return Some(match s.to_str() {
            Ok("hip") => Ok(0),
            Ok("knee") => Ok(1),
            _ => Err(error(Kind::Input, format!("joint: expected 'hip' or 'knee', got {s}"))),
        });
    }
    let i = obj.cast::<PyInt>().ok()?.extract::<i64>().ok()?;
    Some(match i {
        0 | 1 => Ok(i as usize),
        _ => Err(error(Kind::Input, format!("joint: expected 0 (hip) or 1 (knee), got {i}"))),
    })
}

/// Torques on the joints from either a joint (index or name) and a `value`, or an array of
/// shape (2,) (then `value` must be None).
pub(crate) fn joint_vector(obj: &Bound<'_, PyAny>, value: Option<f64>, what: &str) -> PyResult<Vec2> {
    match (joint_index(obj), value) {
        (Some(j), Some(v)) => {
            let mut out = Vec2::zeros();
            out[j?] = v;
            Ok(out)
        }
        (Some(_), None) => Err(error(Kind::Input, format!("{what}: a joint was given without its value"))),
        (None, None) => fixed(obj, what),
        (None, Some(_)) => Err(error(Kind::Input, format!("{what}: give either a joint and a value, or a (2,) array"))),
    }
}

/// A reference: the core trajectory over its own data, validated once when built (evaluating
/// it costs no check: O(1) per sample, O(log knots) for a spline).
#[derive(Clone, Debug)]
pub(crate) enum RefData {
    Constant(Constant),
    MinJerk(MinJerkSteps<Vec<MinJerkSegment>>),
    Multisine(Multisine<Vec<Sine>>),
    Spline(CubicSpline<Vec<f64>>),
}

impl Trajectory for RefData {
    fn at(&self, t: f64) -> RefPoint {
        match self {
            Self::Constant(c) => c.at(t),
            Self::MinJerk(c) => c.at(t),
            Self::Multisine(c) => c.at(t),
            Self::Spline(c) => c.at(t),
        }
    }
}

/// A joint reference q_d(t) with analytic q̇_d and q̈_d, evaluated in Rust.
#[pyclass(name = "Reference", module = "exohinf", frozen)]
#[derive(Clone)]
pub struct PyReference(pub(crate) RefData);

#[pymethods]
impl PyReference {
    /// Hold the pose `q` (shape (2,), rad).
    #[staticmethod]
    fn constant(q: &Bound<'_, PyAny>) -> PyResult<Self> {
        Ok(Self(RefData::Constant(Constant(fixed(q, "q")?))))
    }

    /// Minimum-jerk moves (q̇ = q̈ = 0 at both ends of each): from `q0` (2,), move k goes to
    /// `q_target[k]` (K, 2) starting at `t_start[k]` (K,) over `duration` (K,) or one number
    /// for all [s]. Moves must not overlap; between and after them the last target is held.
    #[staticmethod]
    fn min_jerk_steps(
        q0: &Bound<'_, PyAny>,
        t_start: &Bound<'_, PyAny>,
        duration: &Bound<'_, PyAny>,
        q_target: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        let starts = vector(t_start, "t_start")?;
        let k = starts.len();
        let durations = match scalar(duration) {
            Some(d) => vec![d; k],
            None => vector(duration, "duration")?,
        };
        let (rows, cols, targets) = matrix(q_target, "q_target")?;
        if durations.len() != k || rows != k || cols != 2 {
            return Err(error(Kind::Input, format!(
                "t_start ({k},), duration ({},) and q_target ({rows}, {cols}) must describe the same K moves, q_target of shape (K, 2)",
                durations.len()
            )));
        }
        let segments = (0..k)
            .map(|i| MinJerkSegment {
                t_start: starts[i],
                duration: durations[i],
                q_target: Vec2::new(targets[2 * i], targets[2 * i + 1]),
            })
            .collect();
        let steps = MinJerkSteps::new(fixed(q0, "q0")?, segments).map_err(parameter_error)?;
        Ok(Self(RefData::MinJerk(steps)))
    }

    /// q_j = offset_j + a_j sin(2π f_j t + φ_j): `amplitude` [rad], `frequency_hz`, `phase`
    /// [rad] and `offset` [rad], each a number (both joints) or shape (2,).
    #[staticmethod]
    #[pyo3(signature = (amplitude, frequency_hz, phase = None, offset = None))]
    fn sinusoid(
        amplitude: &Bound<'_, PyAny>,
        frequency_hz: &Bound<'_, PyAny>,
        phase: Option<&Bound<'_, PyAny>>,
        offset: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let (a, f) = (pair(amplitude, "amplitude")?, pair(frequency_hz, "frequency_hz")?);
        let phi = phase.map_or(Ok(Vec2::zeros()), |p| pair(p, "phase"))?;
        let offset = offset.map_or(Ok(Vec2::zeros()), |o| pair(o, "offset"))?;
        let sine = |j: usize| vec![Sine { amplitude: a[j], frequency_hz: f[j], phase: phi[j] }];
        Ok(Self(RefData::Multisine(Multisine::new(offset, [sine(0), sine(1)]).map_err(parameter_error)?)))
    }

    /// q_j = offset_j + Σᵢ aᵢ sin(2π fᵢ t + φᵢ): `hip` and `knee` are arrays of shape (K, 3)
    /// with rows (amplitude [rad], frequency [Hz], phase [rad]); `offset` a number or (2,).
    #[staticmethod]
    #[pyo3(signature = (offset, hip = None, knee = None))]
    fn multisine(
        offset: &Bound<'_, PyAny>,
        hip: Option<&Bound<'_, PyAny>>,
        knee: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let read = |obj: Option<&Bound<'_, PyAny>>, name: &str| -> PyResult<Vec<Sine>> {
            let Some(obj) = obj else {
                return Ok(Vec::new());
            };
            match matrix(obj, name)? {
                (_, 3, v) => {
                    Ok(v.chunks_exact(3).map(|c| Sine { amplitude: c[0], frequency_hz: c[1], phase: c[2] }).collect())
                }
                (r, c, _) => Err(error(Kind::Input, format!("{name}: expected shape (K, 3), got ({r}, {c})"))),
            }
        };
        let sines = [read(hip, "hip")?, read(knee, "knee")?];
        Ok(Self(RefData::Multisine(Multisine::new(pair(offset, "offset")?, sines).map_err(parameter_error)?)))
    }

    /// The C² cubic spline through samples `q` (N, 2) [rad] at times `t` (N,) [s], strictly
    /// increasing: natural ends (held constant outside [t₀, t_{N−1}]), or periodic (q[0] must
    /// equal q[-1]; N ≥ 4; repeats with period t_{N−1} − t₀). Same spline as SciPy's
    /// `CubicSpline(t, q, bc_type='natural' / 'periodic')`.
    #[staticmethod]
    #[pyo3(signature = (t, q, periodic = false))]
    fn from_samples(t: &Bound<'_, PyAny>, q: &Bound<'_, PyAny>, periodic: bool) -> PyResult<Self> {
        let t = vector(t, "t")?;
        let (rows, cols, values) = matrix(q, "q")?;
        if rows != t.len() || cols != 2 {
            return Err(error(
                Kind::Input,
                format!("q: expected shape ({}, 2) to match t, got ({rows}, {cols})", t.len()),
            ));
        }
        let end = if periodic { SplineEnd::Periodic } else { SplineEnd::Natural };
        let y = [0, 1].map(|j| values.iter().skip(j).step_by(2).copied().collect::<Vec<f64>>());
        let mut scratch = vec![0.0; 2 * rows];
        let mut m = [vec![0.0; rows], vec![0.0; rows]];
        for j in 0..2 {
            spline_second_derivatives(&t, &y[j], end, &mut m[j], &mut scratch).map_err(input_error)?;
        }
        Ok(Self(RefData::Spline(CubicSpline::new(t, y, m, end).map_err(input_error)?)))
    }

    /// (q, q̇, q̈) at the times `t`: arrays of shape (N, 2) for t of shape (N,), (2,) for a
    /// number.
    #[allow(clippy::type_complexity)]
    fn evaluate<'py>(&self, py: Python<'py>, t: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyTuple>> {
        let number = scalar(t);
        let times = match number {
            Some(v) => vec![v],
            None => vector(t, "t")?,
        };
        let n = times.len();
        let (mut q, mut dq, mut ddq) =
            (Vec::with_capacity(2 * n), Vec::with_capacity(2 * n), Vec::with_capacity(2 * n));
        for &ti in &times {
            let p = self.0.at(ti);
            q.extend_from_slice(p.q.as_slice());
            dq.extend_from_slice(p.dq.as_slice());
            ddq.extend_from_slice(p.ddq.as_slice());
        }
        let out = |v: Vec<f64>| -> PyResult<Bound<'py, PyAny>> {
            if number.is_some() {
                Ok(PyArray1::from_vec(py, v).into_any())
            } else {
                Ok(rows_out(py, n, 2, v)?.into_any())
            }
        };
        PyTuple::new(py, [out(q)?, out(dq)?, out(ddq)?])
    }

    /// "constant", "min_jerk", "multisine", "spline" or "periodic_spline".
    #[getter]
    fn kind(&self) -> &'static str {
        match &self.0 {
            RefData::Constant(_) => "constant",
            RefData::MinJerk(_) => "min_jerk",
            RefData::Multisine(_) => "multisine",
            RefData::Spline(s) if s.end() == SplineEnd::Natural => "spline",
            RefData::Spline(_) => "periodic_spline",
        }
    }

    fn __repr__(&self) -> String {
        match &self.0 {
            RefData::Constant(c) => format!("Reference.constant({:?})", c.0.as_slice()),
            RefData::MinJerk(steps) => format!("Reference(min_jerk, {} moves)", steps.segments().len()),
            RefData::Multisine(sines) => {
                let [hip, knee] = sines.components();
                format!("Reference(multisine, {} + {} sines)", hip.len(), knee.len())
            }
            RefData::Spline(spline) => {
                let t = spline.knots();
                format!("Reference({}, {} knots on [{}, {}] s)", self.kind(), t.len(), t[0], t[t.len() - 1])
            }
        }
    }
}

/// An external disturbance torque on the joints [N·m]; add them with `+`. Over each sample
/// the plant sees the exact mean of the deterministic shapes (a pulse shorter than dt keeps
/// its area) plus the current noise sample.
#[pyclass(name = "Disturbance", module = "exohinf", frozen)]
#[derive(Clone)]
pub struct PyDisturbance(pub Disturbance);

impl PyDisturbance {
    fn checked(d: Disturbance) -> PyResult<Self> {
        d.validate().map_err(parameter_error)?;
        Ok(Self(d))
    }
}

#[pymethods]
impl PyDisturbance {
    /// A step of torque from `t0` until `t_end` (default: forever): `step("hip", 1.0,
    /// magnitude=5.0)` or `step([5.0, -2.0], 1.0)`.
    #[staticmethod]
    #[pyo3(
        signature = (joint_or_torques, t0 = 0.0, magnitude = None, t_end = f64::INFINITY),
        text_signature = "(joint_or_torques, t0=0.0, magnitude=None, t_end=math.inf)"
    )]
    fn step(joint_or_torques: &Bound<'_, PyAny>, t0: f64, magnitude: Option<f64>, t_end: f64) -> PyResult<Self> {
        let torque = joint_vector(joint_or_torques, magnitude, "step")?;
        Self::checked(Disturbance::Step { torque, t_start: t0, t_end })
    }

    /// a sin(2π f (t − t0) + phase) from `t0` on: `sinusoid("knee", 2.0, amplitude=3.0)` or
    /// `sinusoid([3.0, 1.0], 2.0)`.
    #[staticmethod]
    #[pyo3(signature = (joint_or_amplitudes, frequency_hz, amplitude = None, phase = 0.0, t0 = 0.0))]
    fn sinusoid(
        joint_or_amplitudes: &Bound<'_, PyAny>,
        frequency_hz: f64,
        amplitude: Option<f64>,
        phase: f64,
        t0: f64,
    ) -> PyResult<Self> {
        let amplitude = joint_vector(joint_or_amplitudes, amplitude, "sinusoid")?;
        Self::checked(Disturbance::Sinusoid { amplitude, frequency_hz, phase, t_start: t0 })
    }

    /// A rectangular pulse of angular impulse `area` [N·m·s] on [t0, t0 + width):
    /// `impulse("hip", 0.5, area=2.0)` or `impulse([2.0, 0.0], 0.5, width=0.005)`.
    #[staticmethod]
    #[pyo3(signature = (joint_or_areas, t0, area = None, width = 0.01))]
    fn impulse(joint_or_areas: &Bound<'_, PyAny>, t0: f64, area: Option<f64>, width: f64) -> PyResult<Self> {
        let area = joint_vector(joint_or_areas, area, "impulse")?;
        Self::checked(Disturbance::Impulse { area, t_start: t0, width })
    }

    /// Gaussian noise of standard deviation `std` [N·m] (number or (2,)) through a first-order
    /// low-pass of corner `cutoff_hz` (inf: white at the sample rate), seeded by `simulate`.
    #[staticmethod]
    fn noise(std: &Bound<'_, PyAny>, cutoff_hz: f64) -> PyResult<Self> {
        Self::checked(Disturbance::Noise { std: pair(std, "std")?, cutoff_hz })
    }

    fn __add__(&self, other: PyRef<'_, PyDisturbance>) -> Self {
        Self(self.0.clone() + other.0.clone())
    }

    /// `0 + d` is `d`, so that `sum(disturbances)` adds them up; anything else on the left is
    /// not a disturbance sum (NotImplemented: Python raises the TypeError).
    fn __radd__<'py>(&self, py: Python<'py>, other: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        match other.extract::<i64>() {
            Ok(0) => Ok(Bound::new(py, Self(self.0.clone()))?.into_any()),
            _ => Ok(py.NotImplemented().into_bound(py)),
        }
    }

    fn __repr__(&self) -> String {
        format!("Disturbance({:?})", self.0)
    }
}

fn flat<const N: usize>(rows: &[nalgebra::SVector<f64, N>]) -> Vec<f64> {
    rows.iter().flat_map(|r| r.iter().copied()).collect()
}

fn columns<'py>(py: Python<'py>, r: SimResult) -> PyResult<Bound<'py, PyDict>> {
    let n = r.t.len();
    let d = PyDict::new(py);
    d.set_item("dt", r.dt)?;
    d.set_item("t", PyArray1::from_vec(py, r.t))?;
    for (name, rows) in [("x", &r.x), ("x_hat", &r.x_hat), ("x_ref", &r.x_ref), ("d_tilde", &r.d_tilde)] {
        d.set_item(name, rows_out(py, n, 4, flat(rows))?)?;
    }
    for (name, rows) in [("u", &r.u), ("d", &r.d), ("y", &r.y)] {
        d.set_item(name, rows_out(py, n, 2, flat(rows))?)?;
    }
    d.set_item("u_plant", rows_out(py, n, 2, flat(&r.u_plant))?)?;
    d.set_item("faults", PyArray1::from_slice(py, &r.injected))?;
    d.set_item("safety", PyArray1::from_iter(py, r.safety.iter().map(|f| f.bits())))?;
    d.set_item("V", PyArray1::from_iter(py, r.diagnostics.iter().map(|g| g.lyapunov)))?;
    let diag = PyDict::new(py);
    diag.set_item("residual", PyArray1::from_iter(py, r.diagnostics.iter().map(|g| g.residual)))?;
    diag.set_item("iterations", PyArray1::from_iter(py, r.diagnostics.iter().map(|g| g.iterations)))?;
    diag.set_item("path", PyArray1::from_iter(py, r.diagnostics.iter().map(|g| g.path)))?;
    diag.set_item("control_status", PyArray1::from_iter(py, r.control_status.iter().map(|s| control_status_code(*s))))?;
    diag.set_item(
        "estimator_status",
        PyArray1::from_iter(py, r.estimator_status.iter().map(|s| estimator_status_code(*s))),
    )?;
    d.set_item("diagnostics", diag)?;
    match r.outcome {
        Outcome::Completed => {
            d.set_item("outcome", "completed")?;
            d.set_item("failure", py.None())?;
        }
        Outcome::PlantFailed { t, error } => {
            d.set_item("outcome", "plant_failed")?;
            d.set_item("failure", format!("plant integration failed in the sample starting at t = {t} s: {error}"))?;
        }
    }
    Ok(d)
}

/// Checks that a component designed for `own` runs at the simulation's `dt`.
pub(crate) fn same_dt(what: &str, own: f64, dt: f64) -> PyResult<()> {
    if (own - dt).abs() > 1e-12 * dt {
        return Err(error(
            Kind::Parameter,
            format!("{what} was designed for dt = {own} s but the simulation runs at dt = {dt} s"),
        ));
    }
    Ok(())
}

/// One closed-loop run (see `exohinf.simulate`); returns the dict of columns.
#[pyfunction]
#[pyo3(name = "_simulate", signature = (plant, controller, reference, duration, estimator = None, x0 = None, noise_std = None, disturbance = None, seed = 0, dt = None, substeps = 4, delay = 0, x_hat0 = None, faults = None))]
#[allow(clippy::too_many_arguments)]
fn simulate<'py>(
    py: Python<'py>,
    plant: PyRef<'py, PyExoskeleton>,
    controller: &Bound<'py, PyAny>,
    reference: PyRef<'py, PyReference>,
    duration: f64,
    estimator: Option<&Bound<'py, PyAny>>,
    x0: Option<&Bound<'py, PyAny>>,
    noise_std: Option<&Bound<'py, PyAny>>,
    disturbance: Option<PyRef<'py, PyDisturbance>>,
    seed: u64,
    dt: Option<f64>,
    substeps: u32,
    delay: usize,
    x_hat0: Option<&Bound<'py, PyAny>>,
    faults: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let design_dt = controller_dt(controller)?;
    let dt = dt.unwrap_or(design_dt);
    same_dt("the controller", design_dt, dt)?;
    let python_errors = crate::pycontroller::error_slot(controller);
    let mut controller = controller_from_py(controller)?;
    let mut estimator = match estimator {
        Some(obj) => {
            let (e, own) = estimator_from_py(obj)?;
            same_dt("the estimator", own, dt)?;
            Some(e)
        }
        None => None,
    };
    let data = reference.0.clone();
    let x0: Vec4 = match x0 {
        Some(x) => fixed(x, "x0")?,
        None => data.at(0.0).state(),
    };
    let noise = noise_std.map_or(Ok(Vec2::zeros()), |s| pair(s, "noise_std"))?;
    let config = SimConfig {
        dt,
        duration,
        substeps,
        x0,
        x_hat0: x_hat0.map(|x| fixed(x, "x_hat0")).transpose()?,
        noise_std: [noise[0], noise[1]],
        delay_samples: delay,
        seed,
        disturbance: disturbance.map(|d| d.0.clone()),
        faults: crate::faults::faults_from_py(faults, plant.0.params().l2)?,
    };
    let model = plant.0;
    let result = py.detach(move || {
        let estimator = estimator.as_deref_mut().map(|e| e as &mut dyn exo_core::control::StateEstimator);
        exo_sim::run(&model, controller.as_mut(), estimator, &data, &config)
    });
    crate::pycontroller::raise_pending(python_errors.as_ref())?;
    columns(py, result.map_err(parameter_error)?)
}

/// Rows of an (N, C) array entry of `data` as fixed-size vectors.
fn rows<const C: usize>(data: &Bound<'_, PyDict>, key: &str) -> PyResult<Vec<nalgebra::SVector<f64, C>>> {
    let obj = data.get_item(key)?.ok_or_else(|| error(Kind::Input, format!("result: missing column {key}")))?;
    match matrix(&obj, key)? {
        (_, c, v) if c == C => Ok(v.chunks_exact(C).map(nalgebra::SVector::<f64, C>::from_column_slice).collect()),
        (r, c, _) => Err(error(Kind::Input, format!("{key}: expected shape (N, {C}), got ({r}, {c})"))),
    }
}

/// The tracking figures of a result dict (exo-sim's `Tracking::compute`), state weight `Q`
/// (default I4).
#[pyfunction]
#[pyo3(name = "_tracking_metrics", signature = (data, Q = None))]
#[allow(non_snake_case)]
fn tracking_metrics<'py>(
    py: Python<'py>,
    data: &Bound<'py, PyDict>,
    Q: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let q: Mat4 = Q.map_or(Ok(Mat4::identity()), |q| fixed(q, "Q"))?;
    let dt: f64 = data.get_item("dt")?.ok_or_else(|| error(Kind::Input, "result: missing dt"))?.extract()?;
    let m = Tracking::compute(
        dt,
        &rows::<4>(data, "x")?,
        &rows::<4>(data, "x_ref")?,
        &rows::<2>(data, "u")?,
        &rows::<4>(data, "d_tilde")?,
        &q,
    );
    let out = PyDict::new(py);
    for (k, v) in [
        ("rms_error", m.rms_error),
        ("max_error", m.max_error),
        ("settling_band", m.settling_band),
        ("settling_time", m.settling_time),
        ("peak_torque", m.peak_torque),
        ("work", m.work),
    ] {
        out.set_item(k, PyArray1::from_slice(py, &v))?;
    }
    for (k, v) in [
        ("control_energy", m.control_energy),
        ("error_energy", m.error_energy),
        ("disturbance_energy", m.disturbance_energy),
        ("hinf_ratio", m.hinf_ratio),
    ] {
        out.set_item(k, v)?;
    }
    Ok(out)
}

/// Registers the classes, functions and status names of this module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyReference>()?;
    m.add_class::<PyDisturbance>()?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(tracking_metrics, m)?)?;
    m.add("CONTROL_STATUS_NAMES", PyTuple::new(m.py(), CONTROL_STATUS_NAMES)?)?;
    m.add("ESTIMATOR_STATUS_NAMES", PyTuple::new(m.py(), ESTIMATOR_STATUS_NAMES)?)?;
    Ok(())
}
