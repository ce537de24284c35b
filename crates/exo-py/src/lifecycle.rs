//! The ros2_control-style lifecycle of exo-core (`exo_core::lifecycle::ExoController`) from
//! Python: `configure`, `activate`, `update`, `deactivate` on named interfaces, one tick per
//! `update` — for hosting the controller in a robot loop written in Python (a ROS 2 node, a test
//! rig). Simulations are one call into Rust (`simulate`), not loops over `update`.

use exo_core::lifecycle::{
    EffortCommand, ExoController, JointMeasurement, LifecycleError, LifecycleSettings, LifecycleState, UpdateStatus,
    COMMAND_INTERFACES, ESTIMATED_INTERFACES, STATE_INTERFACES,
};
use exo_core::types::Vec4;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyMapping, PyTuple};

use crate::control::{config_error, PyHinfController};
use crate::convert::fixed;
use crate::errors::{error, lifecycle_error, parameter_error, Kind};
use crate::filter::{estimator_status_code, PyHinfKalmanFilter, ESTIMATOR_STATUS_NAMES};
use crate::model::PyExoskeleton;
use crate::safety::{flag_names, PySafetySettings};
use crate::sim::{control_status_code, PyReference, RefData, CONTROL_STATUS_NAMES};

fn state_name(state: LifecycleState) -> &'static str {
    match state {
        LifecycleState::Unconfigured => "unconfigured",
        LifecycleState::Inactive => "inactive",
        LifecycleState::Active => "active",
    }
}

fn refused(e: LifecycleError) -> PyErr {
    match e {
        LifecycleError::Parameter(p) => parameter_error(p),
        LifecycleError::Controller(c) => config_error(c),
        LifecycleError::WrongState { expected, found } => lifecycle_error(
            format!("the call needs the lifecycle state {:?}, it is {:?}", state_name(expected), state_name(found)),
            state_name(expected),
            state_name(found),
        ),
    }
}

/// The joint angles of a measurement mapping: both state interfaces must be there; a value of
/// None or non-finite is a missing sample (predicted through, counted by the watchdog).
fn measurement(obj: Option<&Bound<'_, PyAny>>) -> PyResult<JointMeasurement> {
    let Some(obj) = obj else { return Ok(JointMeasurement::MISSING) };
    let map = obj.cast::<PyMapping>().map_err(|_| {
        error(Kind::Input, format!("measurement: expected a mapping with the keys {STATE_INTERFACES:?}, or None"))
    })?;
    let mut angles = [f64::NAN; 2];
    for (angle, name) in angles.iter_mut().zip(STATE_INTERFACES) {
        let value = map.get_item(name).map_err(|_| error(Kind::Input, format!("measurement: no {name:?}")))?;
        if !value.is_none() {
            *angle = value
                .extract::<f64>()
                .map_err(|_| error(Kind::Input, format!("measurement: {name:?} is not a number")))?;
        }
    }
    Ok(JointMeasurement { hip_position: angles[0], knee_position: angles[1] })
}

/// The H∞ controller and filter behind the ros2_control lifecycle, tracking `reference`:
/// `configure` takes the settings of an `HinfController` and an `HinfKalmanFilter` (their
/// sample periods replaced by 1 / `update_rate_hz`) and solves the first Riccati equation;
/// `activate(x0)` resets both at the present state; `update(t, dt, measurement)` reads the
/// `hip/position` and `knee/position` state interfaces and writes the `hip/effort` and
/// `knee/effort` command interfaces (`command`), through the safety layer (`set_safety`;
/// without it only the non-finite guard). One `update` is one tick of the real-time path —
/// no allocation in Rust, finite efforts whatever the input.
#[pyclass(name = "ExoController", module = "exohinf")]
pub struct PyExoController {
    inner: ExoController<RefData>,
    command: EffortCommand,
    status: UpdateStatus,
}

#[pymethods]
impl PyExoController {
    /// The state interfaces `update` reads, in order.
    #[classattr]
    #[allow(non_snake_case)]
    fn STATE_INTERFACES(py: Python<'_>) -> PyResult<Bound<'_, PyTuple>> {
        PyTuple::new(py, STATE_INTERFACES)
    }

    /// The command interfaces `update` writes, in order.
    #[classattr]
    #[allow(non_snake_case)]
    fn COMMAND_INTERFACES(py: Python<'_>) -> PyResult<Bound<'_, PyTuple>> {
        PyTuple::new(py, COMMAND_INTERFACES)
    }

    /// The interfaces of `estimate`, in order.
    #[classattr]
    #[allow(non_snake_case)]
    fn ESTIMATED_INTERFACES(py: Python<'_>) -> PyResult<Bound<'_, PyTuple>> {
        PyTuple::new(py, ESTIMATED_INTERFACES)
    }

    /// `on_init`: the model and the reference; nothing is solved yet (state "unconfigured").
    #[new]
    fn new(model: PyRef<'_, PyExoskeleton>, reference: PyRef<'_, PyReference>) -> Self {
        Self {
            inner: ExoController::new(model.0, reference.0.clone()),
            command: EffortCommand::default(),
            status: UpdateStatus::Inactive,
        }
    }

    /// `on_configure`: the controller's settings (Q, r, ρ, L, mode, torque limit, sampled-data
    /// check), the filter's (Q, R, θ, W, H, P0, substeps), the update rate [Hz]. The controller
    /// must have been designed for this model. Raises `ParameterError` or `RiccatiError` when
    /// refused, `LifecycleError` when active. Releases the GIL while solving.
    #[pyo3(signature = (controller, filter, update_rate_hz = 1000.0))]
    fn configure(
        &mut self,
        py: Python<'_>,
        controller: PyRef<'_, PyHinfController>,
        filter: PyRef<'_, PyHinfKalmanFilter>,
        update_rate_hz: f64,
    ) -> PyResult<()> {
        if controller.inner.model() != self.inner.model() {
            return Err(error(Kind::Parameter, "configure: the controller was designed for another model"));
        }
        let settings = LifecycleSettings {
            update_rate_hz,
            controller: *controller.inner.settings(),
            filter: *filter.0.core().settings(),
            filter_substeps: filter.0.substeps(),
            filter_p0: *filter.0.core().p0(),
        };
        let inner = &mut self.inner;
        py.detach(|| inner.configure(&settings)).map_err(refused)
    }

    /// `on_activate`: resets the filter and the controller at the present state
    /// x0 = [θ1, θ̇1, θ2, θ̇2]. Raises `LifecycleError` unless configured and inactive.
    fn activate(&mut self, x0: &Bound<'_, PyAny>) -> PyResult<()> {
        let x0: Vec4 = fixed(x0, "x0")?;
        self.inner.activate(&x0).map_err(refused)
    }

    /// `on_deactivate`: stops commanding; `update` writes zero efforts until `activate`.
    fn deactivate(&mut self) {
        self.inner.deactivate();
    }

    /// One tick at time `t` [s] over the period `dt` [s]: `measurement` maps the state
    /// interfaces to the joint angles [rad] (None, or a None / non-finite value: the sample is
    /// missing, predicted through). Writes `command` and `estimate` and returns the status: "ok",
    /// "inactive" (zero efforts), "period_mismatch" (`dt` more than 1 % off the configured
    /// period, which was used) or "degraded" (see `controller_status`, `estimator_status`).
    #[pyo3(signature = (t, dt, measurement))]
    fn update(&mut self, t: f64, dt: f64, measurement: Option<&Bound<'_, PyAny>>) -> PyResult<&'static str> {
        let measurement = self::measurement(measurement)?;
        self.status = self.inner.update(t, dt, &measurement, &mut self.command);
        Ok(match self.status {
            UpdateStatus::Ok => "ok",
            UpdateStatus::Inactive => "inactive",
            UpdateStatus::PeriodMismatch => "period_mismatch",
            UpdateStatus::Degraded { .. } => "degraded",
        })
    }

    /// The command interfaces of the last update, {"hip/effort": τ1, "knee/effort": τ2} [N·m].
    #[getter]
    fn command<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let out = PyDict::new(py);
        for (name, value) in COMMAND_INTERFACES.into_iter().zip([self.command.hip_effort, self.command.knee_effort]) {
            out.set_item(name, value)?;
        }
        Ok(out)
    }

    /// The estimated state interfaces of the last update (`ESTIMATED_INTERFACES` → x̂).
    #[getter]
    fn estimate<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let out = PyDict::new(py);
        for (name, value) in ESTIMATED_INTERFACES.into_iter().zip(self.command.estimate.iter()) {
            out.set_item(name, *value)?;
        }
        Ok(out)
    }

    /// The controller's status in the last update ("ok", "held_last_gain", "non_finite_input",
    /// "faulted").
    #[getter]
    fn controller_status(&self) -> &'static str {
        match self.status {
            UpdateStatus::Degraded { controller, .. } => {
                CONTROL_STATUS_NAMES[usize::from(control_status_code(controller))]
            }
            _ => CONTROL_STATUS_NAMES[0],
        }
    }

    /// The estimator's status in the last update ("ok", "bound_fallback",
    /// "measurement_rejected", "prediction_failed").
    #[getter]
    fn estimator_status(&self) -> &'static str {
        match self.status {
            UpdateStatus::Degraded { estimator, .. } => {
                ESTIMATOR_STATUS_NAMES[usize::from(estimator_status_code(estimator))]
            }
            _ => ESTIMATOR_STATUS_NAMES[0],
        }
    }

    /// "unconfigured", "inactive" or "active".
    #[getter]
    fn state(&self) -> &'static str {
        state_name(self.inner.state())
    }

    /// The configured update rate [Hz] (0 before `configure`).
    #[getter]
    fn update_rate_hz(&self) -> f64 {
        self.inner.update_rate_hz()
    }

    /// The safety layer between the controller and the efforts (its `dt` becomes the period).
    /// Allowed when not active; clears latched faults. Raises `LifecycleError` when active.
    fn set_safety(&mut self, safety: PyRef<'_, PySafetySettings>) -> PyResult<()> {
        self.inner.set_safety(&safety.0).map_err(refused)
    }

    /// The safety layer's flags of the last update, latched faults included (names as in
    /// `SafeController.flags`).
    #[getter]
    fn flags(&self) -> Vec<&'static str> {
        flag_names(self.inner.safety_flags())
    }

    /// Clears the safety layer's latched faults (`activate` clears them too).
    fn clear_faults(&mut self) {
        self.inner.clear_faults();
    }

    fn __repr__(&self) -> String {
        format!("ExoController(state={:?}, update_rate_hz={})", self.state(), self.update_rate_hz())
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyExoController>()
}
