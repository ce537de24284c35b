//! Controllers seen from Python, and the two functions the simulator uses to take one over:
//! every controller pyclass implements [`ControllerHandle`], and [`handle`] is the one place
//! that lists them.

use exo_core::baselines::{ComputedTorque, LqrOnce, PdGravity, SlidingMode, TorqueLimit};
use exo_core::control::{Command, JointController, RefPoint};
use exo_core::hinf::{ConfigError, HinfController, HinfSettings, Mode, SampledCheck};
use exo_core::types::{Mat4, Vec2, Vec4};
use numpy::{PyArray1, PyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{fixed, matrix_out, vector_out};
use crate::errors::{error, riccati_error, Kind};
use crate::model::PyExoskeleton;
use crate::riccati::PyRiccatiReport;

/// What the simulator needs of a controller object.
pub trait ControllerHandle {
    /// A fresh copy of the controller, for one run.
    fn fresh(&self) -> Box<dyn JointController + Send>;
    /// The sample period it was designed for [s].
    fn dt(&self) -> f64;
}

/// Applies `f` to the controller behind `obj` (the one list of controller pyclasses).
pub(crate) fn with_handle<R>(obj: &Bound<'_, PyAny>, f: impl FnOnce(&dyn ControllerHandle) -> R) -> PyResult<R> {
    if let Ok(c) = obj.cast::<crate::safety::PySafeController>() {
        return crate::safety::with_safe(c, f);
    }
    if let Ok(c) = obj.cast::<PyHinfController>() {
        return Ok(f(&*c.try_borrow()?));
    }
    if let Ok(c) = obj.cast::<PyBaseline>() {
        return Ok(f(c.get()));
    }
    if let Ok(c) = obj.cast::<crate::pycontroller::PyPythonController>() {
        return Ok(f(c.get()));
    }
    Err(error(Kind::Input, format!("controller: expected an exohinf controller, got {}", obj.get_type().name()?)))
}

/// A fresh copy of the controller behind `obj`, for one simulation run.
pub fn controller_from_py(obj: &Bound<'_, PyAny>) -> PyResult<Box<dyn JointController + Send>> {
    with_handle(obj, |h| h.fresh())
}

/// The sample period the controller behind `obj` was designed for [s].
pub fn controller_dt(obj: &Bound<'_, PyAny>) -> PyResult<f64> {
    with_handle(obj, |h| h.dt())
}

fn parameter(message: String) -> PyErr {
    error(Kind::Parameter, message)
}

pub(crate) fn config_error(e: ConfigError) -> PyErr {
    match e {
        ConfigError::Riccati(r) => riccati_error(e.to_string(), r.name()),
        ConfigError::Model(_) => error(Kind::Input, e.to_string()),
        ConfigError::Setting { .. } | ConfigError::SampledUnstable { .. } => parameter(e.to_string()),
    }
}

fn torque_limit(obj: Option<&Bound<'_, PyAny>>) -> PyResult<TorqueLimit> {
    let Some(obj) = obj else { return Ok(TorqueLimit::default()) };
    let limit: Vec2 = if let Ok(v) = obj.extract::<f64>() { Vec2::new(v, v) } else { fixed(obj, "torque_limit")? };
    if limit.iter().all(|v| *v > 0.0) {
        Ok(TorqueLimit(limit))
    } else {
        Err(parameter(format!("torque_limit must be > 0 per joint, got {:?}", limit.as_slice())))
    }
}

fn reference_point(
    q_d: &Bound<'_, PyAny>,
    dq_d: Option<&Bound<'_, PyAny>>,
    ddq_d: Option<&Bound<'_, PyAny>>,
) -> PyResult<RefPoint> {
    let zero_or = |v: Option<&Bound<'_, PyAny>>, name| v.map_or(Ok(Vec2::zeros()), |v| fixed(v, name));
    Ok(RefPoint { q: fixed(q_d, "q_d")?, dq: zero_or(dq_d, "dq_d")?, ddq: zero_or(ddq_d, "ddq_d")? })
}

/// The nonlinear H∞ controller (see the README): each sample linearize at (x̂, u_prev), solve
/// the H∞ Riccati equation warm-started, u = τ_d − (1/r)BᵀP(x̂ − x_d), saturate.
#[pyclass(name = "HinfController", module = "exohinf")]
#[derive(Clone)]
pub struct PyHinfController {
    pub(crate) inner: HinfController,
}

impl ControllerHandle for PyHinfController {
    fn fresh(&self) -> Box<dyn JointController + Send> {
        Box::new(self.inner.clone())
    }
    fn dt(&self) -> f64 {
        self.inner.settings().dt
    }
}

#[pymethods]
#[allow(non_snake_case)]
impl PyHinfController {
    /// `Q` (4×4 symmetric PSD), `r` > 0, `rho` > 0, `dt` [s] > 0, `mode` "feedforward"
    /// (default: adds τ_d = M(q_d)q̈_d + C + G) or "paper" (eq. 50 alone), `torque_limit`
    /// [N·m] per joint (scalar or 2 values), `L` (4×4, default I). `sampled_check`: "refuse"
    /// (default) raises `ParameterError` if the zero-order-hold closed loop at rest has
    /// spectral radius ≥ 1; "warn" emits `exohinf.SampledDataWarning` instead; "off" skips it.
    #[new]
    #[pyo3(signature = (model, Q, r, rho, dt = 1e-3, mode = "feedforward", torque_limit = None, L = None, sampled_check = "refuse"))]
    #[allow(non_snake_case, clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        model: PyRef<'_, PyExoskeleton>,
        Q: &Bound<'_, PyAny>,
        r: f64,
        rho: f64,
        dt: f64,
        mode: &str,
        torque_limit: Option<&Bound<'_, PyAny>>,
        L: Option<&Bound<'_, PyAny>>,
        sampled_check: &str,
    ) -> PyResult<Self> {
        let mode = match mode {
            "feedforward" => Mode::Feedforward,
            "paper" => Mode::Paper,
            other => return Err(parameter(format!("mode must be \"feedforward\" or \"paper\", got {other:?}"))),
        };
        let (check, warn) = match sampled_check {
            "refuse" => (SampledCheck::Refuse, false),
            "warn" => (SampledCheck::Allow, true),
            "off" => (SampledCheck::Allow, false),
            other => {
                return Err(parameter(format!("sampled_check must be \"refuse\", \"warn\" or \"off\", got {other:?}")))
            }
        };
        let settings = HinfSettings {
            q: fixed(Q, "Q")?,
            r,
            rho,
            l: L.map_or(Ok(Mat4::identity()), |l| fixed(l, "L"))?,
            dt,
            mode,
            torque_limit: self::torque_limit(torque_limit)?.0,
            sampled_check: check,
            ..HinfSettings::default()
        };
        let model = model.0;
        let inner = py.detach(|| HinfController::new(model, settings)).map_err(config_error)?;
        if warn {
            let radius = inner.sampled_spectral_radius(&Vec4::zeros(), &Vec2::zeros()).map_err(config_error)?;
            if radius >= 1.0 {
                let warning = PyModule::import(py, "exohinf._errors")?.getattr("SampledDataWarning")?;
                PyErr::warn(
                    py,
                    &warning,
                    &std::ffi::CString::new(format!(
                        "the sampled closed loop at rest has spectral radius {radius:.4} >= 1 at dt = {dt}: it will diverge"
                    ))?,
                    1,
                )?;
            }
        }
        Ok(Self { inner })
    }

    /// The torque for the state estimate `x_hat` and the reference (q_d, q̇_d, q̈_d) at this
    /// sample (q̇_d, q̈_d default to zero). Advances the controller's state (warm start, u_prev).
    #[pyo3(signature = (x_hat, q_d, dq_d = None, ddq_d = None))]
    fn update<'py>(
        &mut self,
        py: Python<'py>,
        x_hat: &Bound<'py, PyAny>,
        q_d: &Bound<'py, PyAny>,
        dq_d: Option<&Bound<'py, PyAny>>,
        ddq_d: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let x: Vec4 = fixed(x_hat, "x_hat")?;
        let reference = reference_point(q_d, dq_d, ddq_d)?;
        let command = self.inner.update(&x, &reference);
        Ok(vector_out(py, &command.torque))
    }

    /// Clears the warm start and the held torque; solves at `x0` (default rest).
    #[pyo3(signature = (x0 = None))]
    fn reset(&mut self, x0: Option<&Bound<'_, PyAny>>) -> PyResult<()> {
        let x0: Vec4 = x0.map_or(Ok(Vec4::zeros()), |x| fixed(x, "x0"))?;
        self.inner.reset(&x0);
        Ok(())
    }

    /// The current gain K = (1/r)BᵀP, shape (2, 4).
    #[getter]
    fn K<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        matrix_out(py, &self.inner.last_gain().k)
    }

    /// The current Riccati solution P, shape (4, 4).
    #[getter]
    fn P<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        matrix_out(py, &self.inner.last_gain().p)
    }

    /// The report of the last Riccati solve as a dict: the fields of `RiccatiReport`
    /// (`RiccatiReport.as_dict`).
    #[getter]
    fn report<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        PyRiccatiReport(self.inner.last_gain().report).as_dict(py)
    }

    /// (P, K) at the operating point (x, u), solved cold; raises `RiccatiError` if none.
    #[allow(clippy::type_complexity)]
    fn gain_at<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        u: &Bound<'py, PyAny>,
    ) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>)> {
        let point = self.inner.gain_at(&fixed(x, "x")?, &fixed(u, "u")?).map_err(config_error)?;
        Ok((matrix_out(py, &point.p)?, matrix_out(py, &point.k)?))
    }

    /// Spectral radius of the zero-order-hold closed loop of the linearization at (x, u)
    /// (default rest); < 1 means locally stable at this dt.
    #[pyo3(signature = (x = None, u = None))]
    fn sampled_spectral_radius(&self, x: Option<&Bound<'_, PyAny>>, u: Option<&Bound<'_, PyAny>>) -> PyResult<f64> {
        let x: Vec4 = x.map_or(Ok(Vec4::zeros()), |x| fixed(x, "x"))?;
        let u: Vec2 = u.map_or(Ok(Vec2::zeros()), |u| fixed(u, "u"))?;
        self.inner.sampled_spectral_radius(&x, &u).map_err(config_error)
    }

    #[getter]
    fn Q<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        matrix_out(py, &self.inner.settings().q)
    }
    #[getter]
    fn L<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        matrix_out(py, &self.inner.settings().l)
    }
    #[getter]
    fn r(&self) -> f64 {
        self.inner.settings().r
    }
    #[getter]
    fn rho(&self) -> f64 {
        self.inner.settings().rho
    }
    #[getter]
    fn dt(&self) -> f64 {
        self.inner.settings().dt
    }
    #[getter]
    fn mode(&self) -> &'static str {
        match self.inner.settings().mode {
            Mode::Paper => "paper",
            Mode::Feedforward => "feedforward",
        }
    }
    #[getter]
    fn torque_limit<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vector_out(py, &self.inner.settings().torque_limit)
    }
    #[getter]
    fn model(&self) -> PyExoskeleton {
        PyExoskeleton(*self.inner.model())
    }

    fn __repr__(&self) -> String {
        let s = self.inner.settings();
        format!("HinfController(r={}, rho={}, dt={}, mode={:?})", s.r, s.rho, s.dt, self.mode())
    }
}

/// The baselines, one Rust type each, behind one Python base class.
// LqrOnce carries its design (Q, P, K): a few hundred bytes, copied once per run.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy)]
enum Baseline {
    PdGravity(PdGravity),
    ComputedTorque(ComputedTorque),
    SlidingMode(SlidingMode),
    LqrOnce(LqrOnce),
}

/// A baseline controller (PD + gravity, computed torque, sliding mode); build one with the
/// subclasses' constructors.
#[pyclass(name = "BaselineController", module = "exohinf", subclass, frozen)]
pub struct PyBaseline {
    inner: Baseline,
    dt: f64,
}

impl Baseline {
    fn controller(&mut self) -> &mut dyn JointController {
        match self {
            Self::PdGravity(c) => c,
            Self::ComputedTorque(c) => c,
            Self::SlidingMode(c) => c,
            Self::LqrOnce(c) => c,
        }
    }
}

// The baselines keep the trait's defaults for `measurement` and `safety_flags`.
impl JointController for Baseline {
    fn reset(&mut self, x0: &Vec4) {
        self.controller().reset(x0);
    }
    fn update(&mut self, x_hat: &Vec4, reference: &RefPoint) -> Command {
        self.controller().update(x_hat, reference)
    }
}

impl ControllerHandle for PyBaseline {
    fn fresh(&self) -> Box<dyn JointController + Send> {
        Box::new(self.inner)
    }
    fn dt(&self) -> f64 {
        self.dt
    }
}

fn non_negative(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec2> {
    let v: Vec2 = fixed(obj, name)?;
    if v.iter().all(|g| *g >= 0.0) {
        Ok(v)
    } else {
        Err(parameter(format!("{name} must be >= 0 per joint, got {:?}", v.as_slice())))
    }
}

fn positive(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec2> {
    let v: Vec2 = fixed(obj, name)?;
    if v.iter().all(|g| *g > 0.0) {
        Ok(v)
    } else {
        Err(parameter(format!("{name} must be > 0 per joint, got {:?}", v.as_slice())))
    }
}

fn baseline(inner: Baseline, dt: f64) -> PyResult<PyBaseline> {
    if dt.is_finite() && dt > 0.0 {
        Ok(PyBaseline { inner, dt })
    } else {
        Err(parameter(format!("dt must be finite and > 0, got {dt}")))
    }
}

#[pymethods]
impl PyBaseline {
    /// The torque for the state estimate and the reference at this sample.
    #[pyo3(signature = (x_hat, q_d, dq_d = None, ddq_d = None))]
    fn update<'py>(
        &self,
        py: Python<'py>,
        x_hat: &Bound<'py, PyAny>,
        q_d: &Bound<'py, PyAny>,
        dq_d: Option<&Bound<'py, PyAny>>,
        ddq_d: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let x: Vec4 = fixed(x_hat, "x_hat")?;
        let reference = reference_point(q_d, dq_d, ddq_d)?;
        let mut controller = self.inner;
        Ok(vector_out(py, &controller.update(&x, &reference).torque))
    }

    #[getter]
    fn dt(&self) -> f64 {
        self.dt
    }
}

/// PD with gravity compensation: τ = G(q) − Kp(q − q_d) − Kd(q̇ − q̇_d).
#[pyclass(name = "PdGravityController", module = "exohinf", extends = PyBaseline, frozen)]
pub struct PyPdGravity;

#[pymethods]
impl PyPdGravity {
    /// `kp` [N·m/rad] and `kd` [N·m·s/rad] per joint (≥ 0).
    #[new]
    #[pyo3(signature = (model, kp, kd, dt = 1e-3, torque_limit = None))]
    fn new(
        model: PyRef<'_, PyExoskeleton>,
        kp: &Bound<'_, PyAny>,
        kd: &Bound<'_, PyAny>,
        dt: f64,
        torque_limit: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<PyClassInitializer<Self>> {
        let c = PdGravity {
            model: model.0,
            kp: non_negative(kp, "kp")?,
            kd: non_negative(kd, "kd")?,
            limit: self::torque_limit(torque_limit)?,
        };
        Ok(PyClassInitializer::from(baseline(Baseline::PdGravity(c), dt)?).add_subclass(Self))
    }
}

/// Computed torque: τ = M(q)(q̈_d − Kd ė − Kp e) + C(q, q̇) + G(q), e = q − q_d.
#[pyclass(name = "ComputedTorqueController", module = "exohinf", extends = PyBaseline, frozen)]
pub struct PyComputedTorque;

#[pymethods]
impl PyComputedTorque {
    /// `kp` [1/s²] and `kd` [1/s] per joint (≥ 0): the error dynamics ë + Kd ė + Kp e = 0.
    #[new]
    #[pyo3(signature = (model, kp, kd, dt = 1e-3, torque_limit = None))]
    fn new(
        model: PyRef<'_, PyExoskeleton>,
        kp: &Bound<'_, PyAny>,
        kd: &Bound<'_, PyAny>,
        dt: f64,
        torque_limit: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<PyClassInitializer<Self>> {
        let c = ComputedTorque {
            model: model.0,
            kp: non_negative(kp, "kp")?,
            kd: non_negative(kd, "kd")?,
            limit: self::torque_limit(torque_limit)?,
        };
        Ok(PyClassInitializer::from(baseline(Baseline::ComputedTorque(c), dt)?).add_subclass(Self))
    }
}

/// Sliding mode with a boundary layer: s = ė + Λe,
/// τ = M(q)(q̈_d − Λė − K sat(s/φ)) + C + G.
#[pyclass(name = "SlidingModeController", module = "exohinf", extends = PyBaseline, frozen)]
pub struct PySlidingMode;

#[pymethods]
impl PySlidingMode {
    /// `lam` Λ [1/s] (> 0), `gain` K [rad/s²] (≥ 0), `boundary` φ [rad/s] (> 0), per joint.
    #[new]
    #[pyo3(signature = (model, lam, gain, boundary, dt = 1e-3, torque_limit = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        model: PyRef<'_, PyExoskeleton>,
        lam: &Bound<'_, PyAny>,
        gain: &Bound<'_, PyAny>,
        boundary: &Bound<'_, PyAny>,
        dt: f64,
        torque_limit: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<PyClassInitializer<Self>> {
        let c = SlidingMode {
            model: model.0,
            lambda: positive(lam, "lam")?,
            gain: non_negative(gain, "gain")?,
            boundary: positive(boundary, "boundary")?,
            limit: self::torque_limit(torque_limit)?,
        };
        Ok(PyClassInitializer::from(baseline(Baseline::SlidingMode(c), dt)?).add_subclass(Self))
    }
}

/// LQR designed once at a fixed operating point (the "linearize once" approach): with (A, B)
/// the Jacobians at (x_op, u_op), AᵀP + PA + Q − P((2/r)BBᵀ)P = 0 (the H∞ equation as ρ → ∞,
/// the same weighting as `HinfController`), K = (1/r)BᵀP, u = u_ff − K(x̂ − x_d) with u_ff the
/// flatness feedforward τ_d when `feedforward` (default) and u_op otherwise.
#[pyclass(name = "LqrController", module = "exohinf", extends = PyBaseline, frozen)]
pub struct PyLqr(LqrOnce);

#[pymethods]
#[allow(non_snake_case)]
impl PyLqr {
    /// `Q` (4×4 symmetric PSD), `r` > 0; the operating point `x_op` (default rest, x = 0) and
    /// `u_op` (default G(q_op), the torque holding x_op at rest); `feedforward`: add τ_d =
    /// M(q_d)q̈_d + C + G (default) or u_op (the classic linearize-once LQR).
    #[new]
    #[pyo3(signature = (model, Q, r, x_op = None, u_op = None, dt = 1e-3, feedforward = true, torque_limit = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        model: PyRef<'_, PyExoskeleton>,
        Q: &Bound<'_, PyAny>,
        r: f64,
        x_op: Option<&Bound<'_, PyAny>>,
        u_op: Option<&Bound<'_, PyAny>>,
        dt: f64,
        feedforward: bool,
        torque_limit: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<PyClassInitializer<Self>> {
        let m = model.0;
        let x_op: Vec4 = x_op.map_or(Ok(Vec4::zeros()), |x| fixed(x, "x_op"))?;
        let u_op: Vec2 = match u_op {
            Some(u) => fixed(u, "u_op")?,
            None => m.gravity(&Vec2::new(x_op[0], x_op[2])),
        };
        let c = LqrOnce::new(m, &fixed(Q, "Q")?, r, &x_op, &u_op, feedforward, self::torque_limit(torque_limit)?)
            .map_err(config_error)?;
        Ok(PyClassInitializer::from(baseline(Baseline::LqrOnce(c), dt)?).add_subclass(Self(c)))
    }

    /// The fixed gain K = (1/r)BᵀP, shape (2, 4).
    #[getter]
    fn K<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        matrix_out(py, self.0.gain())
    }

    /// The Riccati solution P at the operating point, shape (4, 4).
    #[getter]
    fn P<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        matrix_out(py, self.0.p())
    }

    #[getter]
    fn x_op<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vector_out(py, self.0.operating_point().0)
    }

    #[getter]
    fn u_op<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vector_out(py, self.0.operating_point().1)
    }

    #[getter]
    fn feedforward(&self) -> bool {
        self.0.feedforward()
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyHinfController>()?;
    m.add_class::<PyBaseline>()?;
    m.add_class::<PyPdGravity>()?;
    m.add_class::<PyComputedTorque>()?;
    m.add_class::<PySlidingMode>()?;
    m.add_class::<PyLqr>()?;
    Ok(())
}
