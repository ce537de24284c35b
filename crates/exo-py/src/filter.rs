//! The H∞ Kalman filter from Python: on the exoskeleton (`HinfKalmanFilter`) and on a given
//! linear model (`LinearHinfFilter`, the one to compare with filterpy's `KalmanFilter`).

use exo_core::control::{EstimatorStatus, StateEstimator};
use exo_core::filter::{
    angle_measurement, FilterError, FilterSettings, HinfKalmanFilter, LinearHinfFilter, UpdateKind, DEFAULT_SUBSTEPS,
};
use exo_core::types::{Mat4, Mat4x2, Vec2, Vec4};
use numpy::{PyArray1, PyArray2};
use pyo3::prelude::*;

use crate::convert::{fixed, matrix_out, vector_out};
use crate::errors::{error, parameter_error, Kind};
use crate::model::PyExoskeleton;

fn filter_error(e: FilterError) -> PyErr {
    error(Kind::Input, e.to_string())
}

fn kind_name(kind: UpdateKind) -> &'static str {
    match kind {
        UpdateKind::Nominal => "nominal",
        UpdateKind::Fallback => "fallback",
    }
}

/// The code and name of an estimator status, as recorded by `simulate`.
pub fn estimator_status_code(s: EstimatorStatus) -> u8 {
    match s {
        EstimatorStatus::Ok => 0,
        EstimatorStatus::BoundFallback => 1,
        EstimatorStatus::MeasurementRejected => 2,
        EstimatorStatus::PredictionFailed => 3,
    }
}

/// Names of the estimator status codes (index = code).
pub const ESTIMATOR_STATUS_NAMES: [&str; 4] = ["ok", "bound_fallback", "measurement_rejected", "prediction_failed"];

/// Settings, initial estimate and covariance from the Python arguments (defaults: θ = 0,
/// W = I, H picks θ1 and θ2, x0 = 0, P0 = I).
#[allow(non_snake_case, clippy::too_many_arguments)]
fn read_settings(
    Q: &Bound<'_, PyAny>,
    R: &Bound<'_, PyAny>,
    theta: f64,
    W: Option<&Bound<'_, PyAny>>,
    H: Option<&Bound<'_, PyAny>>,
    x0: Option<&Bound<'_, PyAny>>,
    P0: Option<&Bound<'_, PyAny>>,
) -> PyResult<(FilterSettings, Vec4, Mat4)> {
    let mut s = FilterSettings::new(fixed(Q, "Q")?, fixed(R, "R")?);
    s.theta = theta;
    if let Some(w) = W {
        s.w = fixed(w, "W")?;
    }
    s.h = H.map_or(Ok(angle_measurement()), |h| fixed(h, "H"))?;
    let x0 = x0.map_or(Ok(Vec4::zeros()), |x| fixed(x, "x0"))?;
    let p0 = P0.map_or(Ok(Mat4::identity()), |p| fixed(p, "P0"))?;
    Ok((s, x0, p0))
}

/// The H∞ Kalman filter on the exoskeleton (Simon 2006, ch. 11; the paper's section 5):
/// measurement update D = [I − θWP⁻ + HᵀR⁻¹HP⁻]⁻¹, K = P⁻DHᵀR⁻¹; time update through the
/// nonlinear model (RK4, `substeps` steps per sample: one by default, within 4e-13 rad of the exact
/// flow at 1 kHz) and F = e^{A dt} of the linearization at (x̂, u).
/// When the existence condition P⁻⁻¹ − θW + HᵀR⁻¹H ≻ 0 fails, that update uses θ = 0 and
/// `fallbacks` counts it. Used by `simulate` as the estimator: a copy, reset to the run's
/// `x_hat0` (default its x0) and P0, so this object is not changed by a simulation.
#[pyclass(name = "HinfKalmanFilter", module = "exohinf")]
#[derive(Clone)]
pub struct PyHinfKalmanFilter(pub HinfKalmanFilter);

// The signature's default is a literal, so that Python's `inspect` (and the stubs' check) can
// read it; it is the core's default.
const _: () = assert!(DEFAULT_SUBSTEPS == 1);

#[pymethods]
#[allow(non_snake_case)]
impl PyHinfKalmanFilter {
    #[new]
    #[pyo3(signature = (model, dt, Q, R, theta = 0.0, W = None, H = None, x0 = None, P0 = None, substeps = 1))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        model: PyRef<'_, PyExoskeleton>,
        dt: f64,
        Q: &Bound<'_, PyAny>,
        R: &Bound<'_, PyAny>,
        theta: f64,
        W: Option<&Bound<'_, PyAny>>,
        H: Option<&Bound<'_, PyAny>>,
        x0: Option<&Bound<'_, PyAny>>,
        P0: Option<&Bound<'_, PyAny>>,
        substeps: i64,
    ) -> PyResult<Self> {
        // Taken as i64 so that a negative count is a ParameterError, not an OverflowError.
        let substeps = u32::try_from(substeps).map_err(|_| {
            error(Kind::Parameter, format!("substeps must be an integer in [1, 4294967295], got {substeps}"))
        })?;
        let (s, x0, p0) = read_settings(Q, R, theta, W, H, x0, P0)?;
        HinfKalmanFilter::new(model.0, dt, substeps, s, x0, p0).map(Self).map_err(parameter_error)
    }

    /// Time update with the torque `u` held over one sample.
    fn predict(&mut self, u: &Bound<'_, PyAny>) -> PyResult<()> {
        let u: Vec2 = fixed(u, "u")?;
        self.0.predict(&u).map_err(filter_error)
    }

    /// Measurement update with the joint angles `y`; returns "nominal" or "fallback" (θ = 0
    /// used this step). A non-finite `y` raises InputError and leaves the filter unchanged.
    fn update(&mut self, y: &Bound<'_, PyAny>) -> PyResult<&'static str> {
        let y: Vec2 = fixed(y, "y")?;
        self.0.update(&y).map(kind_name).map_err(filter_error)
    }

    /// One sample as in the simulator: time update with the last torque `u` (skipped at the
    /// first step after construction or `reset`), then the measurement update; returns x̂.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        y: &Bound<'py, PyAny>,
        u: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (y, u): (Vec2, Vec2) = (fixed(y, "y")?, fixed(u, "u")?);
        Ok(vector_out(py, &StateEstimator::update(&mut self.0, &y, &u)))
    }

    /// Restarts from `x0` (default: the current estimate) with P = P0; clears `fallbacks`.
    #[pyo3(signature = (x0 = None))]
    fn reset(&mut self, x0: Option<&Bound<'_, PyAny>>) -> PyResult<()> {
        let x0 = x0.map_or(Ok(*self.0.core().x()), |x| fixed(x, "x0"))?;
        StateEstimator::reset(&mut self.0, &x0);
        Ok(())
    }

    /// The current estimate x̂ (prior after `predict`, posterior after `update`).
    #[getter]
    fn x<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vector_out(py, self.0.core().x())
    }

    /// The current covariance P (4×4).
    #[getter]
    fn P<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        matrix_out(py, self.0.core().p())
    }

    /// Updates that fell back to θ = 0 since construction or the last reset.
    #[getter]
    fn fallbacks(&self) -> u64 {
        self.0.core().fallbacks()
    }

    /// Status of the last `step`: "ok", "bound_fallback", "measurement_rejected" or
    /// "prediction_failed".
    #[getter]
    fn status(&self) -> &'static str {
        ESTIMATOR_STATUS_NAMES[usize::from(estimator_status_code(StateEstimator::status(&self.0)))]
    }

    #[getter]
    fn dt(&self) -> f64 {
        self.0.dt()
    }

    #[getter]
    fn theta(&self) -> f64 {
        self.0.core().settings().theta
    }

    fn __repr__(&self) -> String {
        format!("HinfKalmanFilter(dt={}, theta={}, fallbacks={})", self.0.dt(), self.theta(), self.fallbacks())
    }
}

/// The same H∞ filter recursion on a fixed linear model x(k+1) = F x + G u + w,
/// y = H x + v (H of shape (2, 4)). With θ = 0 it is the Kalman filter, step for step the
/// same as filterpy's `KalmanFilter` (predict, then update).
#[pyclass(name = "LinearHinfFilter", module = "exohinf")]
#[derive(Clone)]
pub struct PyLinearHinfFilter {
    core: LinearHinfFilter,
    f: Mat4,
    g: Mat4x2,
}

#[pymethods]
#[allow(non_snake_case)]
impl PyLinearHinfFilter {
    #[new]
    #[pyo3(signature = (F, G, H, Q, R, theta = 0.0, W = None, x0 = None, P0 = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        F: &Bound<'_, PyAny>,
        G: &Bound<'_, PyAny>,
        H: &Bound<'_, PyAny>,
        Q: &Bound<'_, PyAny>,
        R: &Bound<'_, PyAny>,
        theta: f64,
        W: Option<&Bound<'_, PyAny>>,
        x0: Option<&Bound<'_, PyAny>>,
        P0: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let (f, g): (Mat4, Mat4x2) = (fixed(F, "F")?, fixed(G, "G")?);
        let (s, x0, p0) = read_settings(Q, R, theta, W, Some(H), x0, P0)?;
        let core = LinearHinfFilter::new(s, x0, p0).map_err(parameter_error)?;
        Ok(Self { core, f, g })
    }

    /// x⁻ = F x + G u, P⁻ = F P Fᵀ + Q.
    #[pyo3(signature = (u = None))]
    fn predict(&mut self, u: Option<&Bound<'_, PyAny>>) -> PyResult<()> {
        let u = u.map_or(Ok(Vec2::zeros()), |u| fixed(u, "u"))?;
        self.core.predict(&self.f, &self.g, &u).map_err(filter_error)
    }

    /// Measurement update; returns "nominal" or "fallback".
    fn update(&mut self, y: &Bound<'_, PyAny>) -> PyResult<&'static str> {
        let y: Vec2 = fixed(y, "y")?;
        self.core.update(&y).map(kind_name).map_err(filter_error)
    }

    #[getter]
    fn x<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vector_out(py, self.core.x())
    }

    #[getter]
    fn P<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        matrix_out(py, self.core.p())
    }

    #[getter]
    fn fallbacks(&self) -> u64 {
        self.core.fallbacks()
    }

    fn __repr__(&self) -> String {
        format!("LinearHinfFilter(theta={}, fallbacks={})", self.core.settings().theta, self.core.fallbacks())
    }
}

/// A fresh copy of the estimator behind `obj` and its sample period, for one simulation run.
pub fn estimator_from_py(obj: &Bound<'_, PyAny>) -> PyResult<(Box<dyn StateEstimator + Send>, f64)> {
    match obj.cast::<PyHinfKalmanFilter>() {
        Ok(f) => {
            let filter = f.borrow().0;
            Ok((Box::new(filter), filter.dt()))
        }
        Err(_) => {
            Err(error(Kind::Input, format!("estimator: expected a HinfKalmanFilter, got {}", obj.get_type().name()?)))
        }
    }
}
