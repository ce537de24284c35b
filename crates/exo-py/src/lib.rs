//! Python bindings of exohinf: the only crate that knows Python. Each submodule wraps one
//! part of exo-core; conversions and errors are shared.

use pyo3::prelude::*;

mod batch;
mod control;
mod convert;
mod errors;
mod faults;
mod filter;
mod lifecycle;
mod model;
mod pycontroller;
mod riccati;
mod rt;
mod safety;
mod sim;

#[pymodule]
fn _exohinf(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<model::PyExoParams>()?;
    m.add_class::<model::PyExoskeleton>()?;
    control::register(m)?;
    m.add_class::<filter::PyHinfKalmanFilter>()?;
    m.add_class::<filter::PyLinearHinfFilter>()?;
    sim::register(m)?;
    batch::register(m)?;
    pycontroller::register(m)?;
    safety::register(m)?;
    faults::register(m)?;
    rt::register(m)?;
    lifecycle::register(m)?;
    riccati::register(m)?;
    Ok(())
}
