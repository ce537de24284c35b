//! NumPy ⇄ nalgebra conversion with shape, dtype and finiteness checks.
//!
//! Inputs may be any array-like of real numbers (lists, float32, int, bool arrays): they go
//! through `numpy.asarray`, and arrays of a float, integer or bool dtype are converted to
//! float64; any other dtype (complex, strings, objects, dates) is refused rather than cast. A
//! wrong shape, an unusable dtype or a NaN/Inf raises `exohinf.InputError` naming the argument.

use nalgebra::SMatrix;
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;

use crate::errors::{error, Kind};

/// A float64 view of `obj`, converting real (float, integer, bool) dtypes and sequences
/// through NumPy; other dtypes are refused (a complex value would lose its imaginary part, a
/// string would be parsed).
fn as_float_array<'py>(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<PyReadonlyArrayDyn<'py, f64>> {
    if let Ok(array) = obj.extract::<PyReadonlyArrayDyn<'py, f64>>() {
        return Ok(array);
    }
    let py = obj.py();
    let numpy = PyModule::import(py, "numpy")?;
    let natural = numpy
        .getattr("asarray")?
        .call1((obj,))
        .map_err(|e| error(Kind::Input, format!("{name}: cannot be read as an array of real numbers ({e})")))?;
    let dtype = natural.getattr("dtype")?;
    let kind: String = dtype.getattr("kind")?.extract()?;
    if !matches!(kind.as_str(), "f" | "i" | "u" | "b") {
        return Err(error(
            Kind::Input,
            format!(
                "{name}: dtype {} cannot be converted to float64 safely (allowed: float, integer or bool values)",
                dtype.str()?
            ),
        ));
    }
    let converted = natural
        .call_method1("astype", ("float64",))
        .map_err(|e| error(Kind::Input, format!("{name}: cannot be read as a float64 array ({e})")))?;
    converted
        .extract::<PyReadonlyArrayDyn<'py, f64>>()
        .map_err(|e| error(Kind::Input, format!("{name}: cannot be read as a float64 array ({e})")))
}

/// The shape and a dense row-major copy of `obj`, any values.
fn read_raw(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<(Vec<usize>, Vec<f64>)> {
    let array = as_float_array(obj, name)?;
    let values: Vec<f64> = array.as_array().iter().copied().collect();
    Ok((array.shape().to_vec(), values))
}

/// The shape and a dense row-major copy of `obj`, every entry finite.
fn read(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<(Vec<usize>, Vec<f64>)> {
    let (shape, values) = read_raw(obj, name)?;
    if let Some(bad) = values.iter().position(|v| !v.is_finite()) {
        return Err(error(Kind::Input, format!("{name}: entry {bad} is {} (all entries must be finite)", values[bad])));
    }
    Ok((shape, values))
}

fn wrong_shape(name: &str, expected: &str, got: &[usize]) -> PyErr {
    error(Kind::Input, format!("{name}: expected shape {expected}, got {got:?}"))
}

/// An R×C matrix (C = 1 for a vector of shape (R,)).
pub fn fixed<const R: usize, const C: usize>(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<SMatrix<f64, R, C>> {
    let expected: &[usize] = if C == 1 { &[R] } else { &[R, C] };
    let (shape, values) = read(obj, name)?;
    if shape != expected {
        return Err(wrong_shape(name, &format!("{expected:?}"), &shape));
    }
    Ok(SMatrix::from_row_slice(&values))
}

/// An R×C matrix (C = 1 for a vector of shape (R,)) whose entries may be NaN or ±∞ (shape and
/// dtype are still checked): for the safety layer's non-finite guard.
pub fn fixed_any<const R: usize, const C: usize>(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<SMatrix<f64, R, C>> {
    let expected: &[usize] = if C == 1 { &[R] } else { &[R, C] };
    let (shape, values) = read_raw(obj, name)?;
    if shape != expected {
        return Err(wrong_shape(name, &format!("{expected:?}"), &shape));
    }
    Ok(SMatrix::from_row_slice(&values))
}

/// A per-joint pair from a number (both joints) or shape (2,), ±∞ allowed, NaN refused.
pub fn pair_allow_inf(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<SMatrix<f64, 2, 1>> {
    let (shape, values) = read_raw(obj, name)?;
    let v = match (shape.as_slice(), values.as_slice()) {
        ([], [v]) => SMatrix::<f64, 2, 1>::new(*v, *v),
        ([2], [a, b]) => SMatrix::<f64, 2, 1>::new(*a, *b),
        _ => return Err(wrong_shape(name, "() or (2,)", &shape)),
    };
    if v.iter().any(|x| x.is_nan()) {
        return Err(error(Kind::Input, format!("{name}: NaN is not allowed (±inf is)")));
    }
    Ok(v)
}

/// A 1-D array of any length.
pub fn vector(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<f64>> {
    match read(obj, name)? {
        (shape, values) if shape.len() == 1 => Ok(values),
        (shape, _) => Err(wrong_shape(name, "(n,)", &shape)),
    }
}

/// A 2-D array of any shape, returned as (rows, cols, row-major values).
pub fn matrix(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<(usize, usize, Vec<f64>)> {
    match read(obj, name)? {
        (shape, values) if shape.len() == 2 => Ok((shape[0], shape[1], values)),
        (shape, _) => Err(wrong_shape(name, "(rows, cols)", &shape)),
    }
}

/// A square matrix of any size, returned as (n, row-major values).
pub fn square(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<(usize, Vec<f64>)> {
    match matrix(obj, name)? {
        (r, c, values) if r == c => Ok((r, values)),
        (r, c, _) => Err(wrong_shape(name, "(n, n)", &[r, c])),
    }
}

/// A NumPy vector of shape (R,) from an R×1 matrix.
pub fn vector_out<'py, const R: usize>(py: Python<'py>, v: &SMatrix<f64, R, 1>) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_slice(py, v.as_slice())
}

/// A NumPy matrix of shape (rows, cols) from row-major values.
pub fn rows_out<'py>(
    py: Python<'py>,
    rows: usize,
    cols: usize,
    values: Vec<f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    PyArray1::from_vec(py, values).reshape([rows, cols])
}

/// A NumPy matrix of shape (R, C).
pub fn matrix_out<'py, const R: usize, const C: usize>(
    py: Python<'py>,
    m: &SMatrix<f64, R, C>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    rows_out(py, R, C, m.transpose().as_slice().to_vec())
}
