//! Controllers written in Python, run by the Rust simulator (`exohinf.PythonController`), and
//! one plant sample from Python (`exohinf.plant_step`).
//!
//! A `PythonController` is for controllers that cannot be Rust (the CasADi NMPC of
//! `exohinf.nmpc`): `simulate` calls it back once per sample, with the GIL, so the run sees
//! exactly the plant, noise, disturbances, estimator and metrics of the Rust controllers. It is
//! slow by construction and refused by `simulate_batch`.

use std::sync::{Arc, Mutex};

use exo_core::control::{Command, ControlStatus, JointController, RefPoint};
use exo_core::plant;
use exo_core::types::{Vec2, Vec4};
use numpy::PyArray1;
use pyo3::prelude::*;

use crate::control::ControllerHandle;
use crate::convert::{fixed, vector_out};
use crate::errors::{error, model_error, Kind};
use crate::model::PyExoskeleton;

/// The first error raised by a callback during a run, kept for `simulate` to raise.
pub type ErrorSlot = Arc<Mutex<Option<PyErr>>>;

/// A controller implemented in Python: `update(x_hat, q_d, dq_d, ddq_d) -> torque` (NumPy
/// arrays of shapes (4,), (2,), (2,), (2,) in, a finite (2,) array-like out), called once per
/// sample by `simulate`; `reset(x0)`, if given, at the start of each run. The first exception
/// raised by a callback (or a non-finite or misshapen torque) ends the use of the callbacks for
/// that run: the remaining samples get zero torque and `simulate` raises the exception.
#[pyclass(name = "PythonController", module = "exohinf", frozen)]
pub struct PyPythonController {
    update: Py<PyAny>,
    reset: Option<Py<PyAny>>,
    dt: f64,
    errors: ErrorSlot,
}

#[pymethods]
impl PyPythonController {
    #[new]
    #[pyo3(signature = (update, dt = 1e-3, reset = None))]
    fn new(update: Bound<'_, PyAny>, dt: f64, reset: Option<Bound<'_, PyAny>>) -> PyResult<Self> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(error(Kind::Parameter, format!("dt must be finite and > 0, got {dt}")));
        }
        for (name, f) in [("update", Some(&update)), ("reset", reset.as_ref())] {
            if f.is_some_and(|f| !f.is_callable()) {
                return Err(error(Kind::Input, format!("{name}: expected a callable")));
            }
        }
        Ok(Self { update: update.unbind(), reset: reset.map(Bound::unbind), dt, errors: Arc::default() })
    }

    #[getter]
    fn dt(&self) -> f64 {
        self.dt
    }

    fn __repr__(&self) -> String {
        format!("PythonController(dt={})", self.dt)
    }
}

impl ControllerHandle for PyPythonController {
    fn fresh(&self) -> Box<dyn JointController + Send> {
        Python::attach(|py| {
            if let Ok(mut slot) = self.errors.lock() {
                *slot = None;
            }
            Box::new(Callback {
                update: self.update.clone_ref(py),
                reset: self.reset.as_ref().map(|r| r.clone_ref(py)),
                errors: Arc::clone(&self.errors),
                failed: false,
            })
        })
    }

    fn dt(&self) -> f64 {
        self.dt
    }
}

/// One run's copy of a `PythonController`.
struct Callback {
    update: Py<PyAny>,
    reset: Option<Py<PyAny>>,
    errors: ErrorSlot,
    failed: bool,
}

impl Callback {
    fn fail(&mut self, e: PyErr) {
        self.failed = true;
        if let Ok(mut slot) = self.errors.lock() {
            slot.get_or_insert(e);
        }
    }
}

impl JointController for Callback {
    fn reset(&mut self, x0: &Vec4) {
        let Some(reset) = &self.reset else { return };
        let outcome = Python::attach(|py| reset.call1(py, (vector_out(py, x0),)).map(drop));
        if let Err(e) = outcome {
            self.fail(e);
        }
    }

    fn update(&mut self, x_hat: &Vec4, reference: &RefPoint) -> Command {
        if self.failed {
            return Command { status: ControlStatus::NonFiniteInput, ..Command::default() };
        }
        let torque = Python::attach(|py| -> PyResult<Vec2> {
            let args = (
                vector_out(py, x_hat),
                vector_out(py, &reference.q),
                vector_out(py, &reference.dq),
                vector_out(py, &reference.ddq),
            );
            let out = self.update.call1(py, args)?;
            fixed(out.bind(py), "PythonController torque")
        });
        match torque {
            Ok(torque) => Command { torque, ..Command::default() },
            Err(e) => {
                self.fail(e);
                Command { status: ControlStatus::NonFiniteInput, ..Command::default() }
            }
        }
    }
}

/// The error slot of `obj` if it is a `PythonController` (checked by `simulate` after the run).
pub fn error_slot(obj: &Bound<'_, PyAny>) -> Option<ErrorSlot> {
    obj.cast::<PyPythonController>().ok().map(|c| Arc::clone(&c.get().errors))
}

/// Raises the error a callback left in `slot`, if any.
pub fn raise_pending(slot: Option<&ErrorSlot>) -> PyResult<()> {
    match slot.and_then(|s| s.lock().ok().and_then(|mut e| e.take())) {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// One zero-order-hold sample of the plant: the state after `dt` under the torque `u` plus the
/// disturbance `d` (default 0), RK4 with `substeps` steps — the simulator's own step.
#[pyfunction]
#[pyo3(signature = (model, x, u, d = None, dt = 1e-3, substeps = 4))]
fn plant_step<'py>(
    py: Python<'py>,
    model: PyRef<'py, PyExoskeleton>,
    x: &Bound<'py, PyAny>,
    u: &Bound<'py, PyAny>,
    d: Option<&Bound<'py, PyAny>>,
    dt: f64,
    substeps: u32,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    if !(dt.is_finite() && dt > 0.0) || substeps == 0 {
        return Err(error(
            Kind::Parameter,
            format!("dt must be finite and > 0 and substeps >= 1, got {dt}, {substeps}"),
        ));
    }
    let d: Vec2 = d.map_or(Ok(Vec2::zeros()), |d| fixed(d, "d"))?;
    let next = plant::step(&model.0, &fixed(x, "x")?, &fixed(u, "u")?, &d, dt, substeps).map_err(model_error)?;
    Ok(vector_out(py, &next))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyPythonController>()?;
    m.add_function(wrap_pyfunction!(plant_step, m)?)?;
    Ok(())
}
