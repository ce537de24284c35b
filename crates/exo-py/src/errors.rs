//! Raising the Python exception types of `exohinf._errors` (defined in Python so that they can
//! inherit from both `ExohinfError` and `ValueError` / `numpy.linalg.LinAlgError`).

use pyo3::prelude::*;

/// The exception classes of `exohinf._errors`.
#[derive(Clone, Copy)]
pub enum Kind {
    Parameter,
    Input,
}

impl Kind {
    fn class_name(self) -> &'static str {
        match self {
            Self::Parameter => "ParameterError",
            Self::Input => "InputError",
        }
    }
}

/// An exception of `kind` carrying `message`.
pub fn error(kind: Kind, message: impl Into<String>) -> PyErr {
    let message = message.into();
    Python::attach(|py| match errors_module(py).and_then(|m| m.getattr(kind.class_name())) {
        Ok(class) => PyErr::from_value(match class.call1((message.clone(),)) {
            Ok(instance) => instance,
            Err(e) => return e,
        }),
        Err(e) => e,
    })
}

/// `RiccatiError(message, reason)`.
pub fn riccati_error(message: impl Into<String>, reason: &str) -> PyErr {
    let message = message.into();
    Python::attach(|py| match errors_module(py).and_then(|m| m.getattr("RiccatiError")) {
        Ok(class) => match class.call1((message, reason)) {
            Ok(instance) => PyErr::from_value(instance),
            Err(e) => e,
        },
        Err(e) => e,
    })
}

/// `LifecycleError(message, expected, found)`: a lifecycle call out of order.
pub fn lifecycle_error(message: impl Into<String>, expected: &str, found: &str) -> PyErr {
    let message = message.into();
    Python::attach(|py| match errors_module(py).and_then(|m| m.getattr("LifecycleError")) {
        Ok(class) => match class.call1((message, expected, found)) {
            Ok(instance) => PyErr::from_value(instance),
            Err(e) => e,
        },
        Err(e) => e,
    })
}

fn errors_module(py: Python<'_>) -> PyResult<Bound<'_, PyModule>> {
    PyModule::import(py, "exohinf._errors")
}

pub fn parameter_error(e: exo_core::ParamError) -> PyErr {
    error(Kind::Parameter, e.to_string())
}

pub fn model_error(e: exo_core::ModelError) -> PyErr {
    error(Kind::Input, e.to_string())
}
