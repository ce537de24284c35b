//! Python bindings of exohinf: the only crate that knows Python. Each submodule wraps one
//! part of exo-core; conversions and errors are shared.

use pyo3::prelude::*;

mod convert;
mod errors;
mod model;

#[pymodule]
fn _exohinf(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<model::PyExoParams>()?;
    m.add_class::<model::PyExoskeleton>()?;
    Ok(())
}
