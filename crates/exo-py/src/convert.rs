//! NumPy ⇄ nalgebra conversion with shape, dtype and finiteness checks.
//!
//! Inputs may be any array-like of real numbers (lists, float32, int, bool arrays): they go
//! through `numpy.asarray`, and arrays of a float, integer or bool dtype are converted to
//! float64; any other dtype (complex, strings, objects, dates) is refused rather than cast. A
//! wrong shape, an unusable dtype or a NaN/Inf raises `exohinf.InputError` naming the argument.
//!
//! A float64 ndarray, the usual input, is read by [`read`] without any NumPy call, in one
//! memcpy; the callers keep the values in fixed-size (stack) storage.

use nalgebra::SMatrix;
use numpy::ndarray::ArrayView2;
use numpy::{PyArray1, PyArray2, PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::intern;
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;

use crate::errors::{error, Kind};

/// `numpy.asarray`, looked up once.
static ASARRAY: PyOnceLock<Py<PyAny>> = PyOnceLock::new();

/// `obj` as a float64 ndarray: itself when it is one, else converted through NumPy from real
/// (float, integer, bool) dtypes and sequences; other dtypes are refused (a complex value would
/// lose its imaginary part, a string would be parsed).
fn as_float_array<'py>(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    if let Ok(array) = obj.cast::<PyArrayDyn<f64>>() {
        return Ok(array.clone());
    }
    let py = obj.py();
    let natural = ASARRAY
        .import(py, "numpy", "asarray")?
        .call1((obj,))
        .map_err(|e| error(Kind::Input, format!("{name}: cannot be read as an array of real numbers ({e})")))?;
    let dtype = natural.getattr(intern!(py, "dtype"))?;
    let kind: String = dtype.getattr(intern!(py, "kind"))?.extract()?;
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
        .call_method1(intern!(py, "astype"), (intern!(py, "float64"),))
        .map_err(|e| error(Kind::Input, format!("{name}: cannot be read as a float64 array ({e})")))?;
    converted
        .cast_into::<PyArrayDyn<f64>>()
        .map_err(|e| error(Kind::Input, format!("{name}: cannot be read as a float64 array ({e})")))
}

/// Hands the shape and the row-major values of `obj` to `take`, after the dtype check and,
/// when `finite`, the check that every entry is finite. The values are one memcpy of a
/// C-contiguous array (this small allocation costs less than the borrow tracking a
/// `PyReadonlyArray` would add), an element-wise copy of any other.
fn read<R>(
    obj: &Bound<'_, PyAny>,
    name: &str,
    finite: bool,
    take: impl FnOnce(&[usize], Vec<f64>) -> PyResult<R>,
) -> PyResult<R> {
    let array = as_float_array(obj, name)?;
    let values = match array.is_c_contiguous().then(|| array.to_vec()) {
        Some(Ok(values)) => values,
        _ => array.to_owned_array().iter().copied().collect(),
    };
    if finite {
        if let Some(bad) = values.iter().position(|v| !v.is_finite()) {
            return Err(error(
                Kind::Input,
                format!("{name}: entry {bad} is {} (all entries must be finite)", values[bad]),
            ));
        }
    }
    take(array.shape(), values)
}

fn wrong_shape(name: &str, expected: &str, got: &[usize]) -> PyErr {
    error(Kind::Input, format!("{name}: expected shape {expected}, got {got:?}"))
}

/// An R×C matrix (C = 1 for a vector of shape (R,)), every entry finite when `finite`.
fn read_fixed<const R: usize, const C: usize>(
    obj: &Bound<'_, PyAny>,
    name: &str,
    finite: bool,
) -> PyResult<SMatrix<f64, R, C>> {
    read(obj, name, finite, |shape, values| {
        let expected: &[usize] = if C == 1 { &[R] } else { &[R, C] };
        if shape != expected {
            return Err(wrong_shape(name, &format!("{expected:?}"), shape));
        }
        Ok(SMatrix::from_row_slice(&values))
    })
}

/// An R×C matrix (C = 1 for a vector of shape (R,)).
pub fn fixed<const R: usize, const C: usize>(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<SMatrix<f64, R, C>> {
    read_fixed(obj, name, true)
}

/// An R×C matrix (C = 1 for a vector of shape (R,)) whose entries may be NaN or ±∞ (shape and
/// dtype are still checked): for the safety layer's non-finite guard.
pub fn fixed_any<const R: usize, const C: usize>(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<SMatrix<f64, R, C>> {
    read_fixed(obj, name, false)
}

/// A per-joint pair from a number (both joints) or shape (2,), ±∞ allowed, NaN refused.
pub fn pair_allow_inf(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<SMatrix<f64, 2, 1>> {
    let v = read(obj, name, false, |shape, values| match (shape, values.as_slice()) {
        ([], [v]) => Ok(SMatrix::<f64, 2, 1>::new(*v, *v)),
        ([2], [a, b]) => Ok(SMatrix::<f64, 2, 1>::new(*a, *b)),
        _ => Err(wrong_shape(name, "() or (2,)", shape)),
    })?;
    if v.iter().any(|x| x.is_nan()) {
        return Err(error(Kind::Input, format!("{name}: NaN is not allowed (±inf is)")));
    }
    Ok(v)
}

/// A 1-D array of any length.
pub fn vector(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<f64>> {
    read(obj, name, true, |shape, values| match shape {
        [_] => Ok(values),
        _ => Err(wrong_shape(name, "(n,)", shape)),
    })
}

/// Hands (rows, cols, row-major values) of a 2-D array of any shape to `take`.
pub fn read_matrix<R>(
    obj: &Bound<'_, PyAny>,
    name: &str,
    take: impl FnOnce(usize, usize, Vec<f64>) -> PyResult<R>,
) -> PyResult<R> {
    read(obj, name, true, |shape, values| match *shape {
        [rows, cols] => take(rows, cols, values),
        _ => Err(wrong_shape(name, "(rows, cols)", shape)),
    })
}

/// Hands (n, row-major values) of a square matrix of any size to `take`.
pub fn read_square<R>(
    obj: &Bound<'_, PyAny>,
    name: &str,
    take: impl FnOnce(usize, Vec<f64>) -> PyResult<R>,
) -> PyResult<R> {
    read_matrix(obj, name, |rows, cols, values| {
        if rows == cols {
            take(rows, values)
        } else {
            Err(wrong_shape(name, "(n, n)", &[rows, cols]))
        }
    })
}

/// A 2-D array of any shape, returned as (rows, cols, row-major values).
pub fn matrix(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<(usize, usize, Vec<f64>)> {
    read_matrix(obj, name, |rows, cols, values| Ok((rows, cols, values)))
}

/// A NumPy vector of shape (R,) from an R×1 matrix.
pub fn vector_out<'py, const R: usize>(py: Python<'py>, v: &SMatrix<f64, R, 1>) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_slice(py, v.as_slice())
}

/// A NumPy matrix of shape (rows, cols) taking over row-major values (no copy: for large
/// results).
pub fn rows_out<'py>(
    py: Python<'py>,
    rows: usize,
    cols: usize,
    values: Vec<f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    PyArray1::from_vec(py, values).reshape([rows, cols])
}

/// A NumPy matrix of shape (rows, cols), C order, copied from the first rows·cols row-major
/// `values` (one array object, nothing else allocated).
pub fn rows_copy_out<'py>(
    py: Python<'py>,
    rows: usize,
    cols: usize,
    values: &[f64],
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let view = values
        .get(..rows * cols)
        .and_then(|values| ArrayView2::from_shape((rows, cols), values).ok())
        .ok_or_else(|| PyValueError::new_err(format!("{} values cannot fill a {rows}×{cols} matrix", values.len())))?;
    Ok(PyArray2::from_array(py, &view))
}

/// A NumPy matrix of shape (R, C).
pub fn matrix_out<'py, const R: usize, const C: usize>(
    py: Python<'py>,
    m: &SMatrix<f64, R, C>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    rows_copy_out(py, R, C, m.transpose().as_slice())
}
