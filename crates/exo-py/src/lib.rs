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

// Python allocates every object 16-byte aligned, so a pyclass must not ask for more: with a
// 64-byte aligned solver workspace inside `HinfController`, the compiler moved it with aligned
// AVX loads that faulted on the object (tests/test_batch.py). The classes that hold core state:
const _: () = {
    const PYTHON_OBJECT_ALIGN: usize = 16;
    assert!(core::mem::align_of::<control::PyHinfController>() <= PYTHON_OBJECT_ALIGN);
    assert!(core::mem::align_of::<filter::PyHinfKalmanFilter>() <= PYTHON_OBJECT_ALIGN);
    assert!(core::mem::align_of::<filter::PyLinearHinfFilter>() <= PYTHON_OBJECT_ALIGN);
    assert!(core::mem::align_of::<lifecycle::PyExoController>() <= PYTHON_OBJECT_ALIGN);
    assert!(core::mem::align_of::<safety::PySafeController>() <= PYTHON_OBJECT_ALIGN);
};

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
