//! NumPy ⇄ nalgebra conversion with shape, dtype and finiteness checks.
//!
//! Inputs may be any array-like of real numbers (lists, float32, int, bool arrays): they go
//! through `numpy.asarray`, and arrays of a float, integer or bool dtype are converted to
//! float64; any other dtype (complex, strings, objects, dates) is refused rather than cast. A
//! wrong shape, an unusable dtype or a NaN/Inf raises `exohinf.InputError` naming the argument.
//!
//! A float64 ndarray, the usual input, is read without any NumPy call or allocation, straight
//! into the caller's fixed-size (stack) storage.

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

/// `copy` applied to the row-major entries of `array`, with the index and value of the first
/// non-finite one when `finite`. `copy` must only copy: for a C-contiguous array (the usual
/// input) it reads NumPy's memory itself, with no allocation; any other layout is gathered
/// first.
fn with_row_major<R>(
    array: &Bound<'_, PyArrayDyn<f64>>,
    name: &str,
    finite: bool,
    copy: impl FnOnce(&[f64]) -> R,
) -> PyResult<R> {
    let take = |values: &[f64]| {
        // One pass without an early exit (it vectorizes); the search only when it failed.
        let bad = if !finite || values.iter().fold(true, |ok, v| ok & v.is_finite()) {
            None
        } else {
            values.iter().position(|v| !v.is_finite()).map(|i| (i, values[i]))
        };
        (copy(values), bad)
    };
    // `as_slice` also accepts Fortran order, whose memory is not the row-major entries.
    let c_order = array.is_c_contiguous();
    // SAFETY: the slice lives only while `copy` and the finiteness scan run, pure Rust with the
    // GIL held, so no Python code can write the array meanwhile; no Rust reference into a NumPy
    // array's data outlives a call of this crate. (rust-numpy's `to_vec` relies on the same;
    // its borrow tracking, `try_readonly`, would double the cost of reading a 4×4 matrix.)
    let (out, bad) = match c_order.then(|| unsafe { array.as_slice() }) {
        Some(Ok(values)) => take(values),
        _ => {
            let view = array.try_readonly().map_err(|e| error(Kind::Input, format!("{name}: cannot be read ({e})")))?;
            let values: Vec<f64> = view.as_array().iter().copied().collect();
            take(&values)
        }
    };
    match bad {
        None => Ok(out),
        Some((i, v)) => Err(error(Kind::Input, format!("{name}: entry {i} is {v} (all entries must be finite)"))),
    }
}

pub fn wrong_shape(name: &str, expected: &str, got: &[usize]) -> PyErr {
    error(Kind::Input, format!("{name}: expected shape {expected}, got {got:?}"))
}

/// An R×C matrix (C = 1 for a vector of shape (R,)), every entry finite when `finite`.
fn read_fixed<const R: usize, const C: usize>(
    obj: &Bound<'_, PyAny>,
    name: &str,
    finite: bool,
) -> PyResult<SMatrix<f64, R, C>> {
    let array = as_float_array(obj, name)?;
    let expected: &[usize] = if C == 1 { &[R] } else { &[R, C] };
    if array.shape() != expected {
        return Err(wrong_shape(name, &format!("{expected:?}"), array.shape()));
    }
    with_row_major(&array, name, finite, SMatrix::from_row_slice)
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
    let array = as_float_array(obj, name)?;
    if !matches!(array.shape(), [] | [2]) {
        return Err(wrong_shape(name, "() or (2,)", array.shape()));
    }
    let v = with_row_major(&array, name, false, |values| match *values {
        [v] => SMatrix::<f64, 2, 1>::new(v, v),
        [a, b] => SMatrix::<f64, 2, 1>::new(a, b),
        _ => SMatrix::<f64, 2, 1>::from_element(f64::NAN),
    })?;
    if v.iter().any(|x| x.is_nan()) {
        return Err(error(Kind::Input, format!("{name}: NaN is not allowed (±inf is)")));
    }
    Ok(v)
}

/// A 1-D array of any length.
pub fn vector(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<f64>> {
    let array = as_float_array(obj, name)?;
    if array.ndim() != 1 {
        return Err(wrong_shape(name, "(n,)", array.shape()));
    }
    with_row_major(&array, name, true, <[f64]>::to_vec)
}

/// A 2-D array of any shape, returned as (rows, cols, row-major values).
pub fn matrix(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<(usize, usize, Vec<f64>)> {
    let array = as_float_array(obj, name)?;
    let &[rows, cols] = array.shape() else {
        return Err(wrong_shape(name, "(rows, cols)", array.shape()));
    };
    Ok((rows, cols, with_row_major(&array, name, true, <[f64]>::to_vec)?))
}

/// A matrix of any shape read from Python, column-major as the core takes it, on the stack up
/// to the exoskeleton's 4×4; larger ones go to the heap, where the O(n³) work on them dwarfs an
/// allocation (and the stack copy stays small: a Riccati call makes seven, each zeroed when
/// made — with room for an 8×8 that zeroing was 0.75 k of a 4×4 call's 4.5 k instructions).
/// Filled in place (moving it would cost more than filling it).
pub struct ColMajor {
    rows: usize,
    cols: usize,
    inline: [f64; Self::INLINE],
    heap: Vec<f64>,
}

impl ColMajor {
    const INLINE: usize = 16;

    pub const fn new() -> Self {
        Self { rows: 0, cols: 0, inline: [0.0; Self::INLINE], heap: Vec::new() }
    }

    pub fn rows(&self) -> usize {
        self.rows
    }

    pub fn cols(&self) -> usize {
        self.cols
    }

    /// Makes `self` rows×cols and returns its entries (not cleared).
    pub fn reshape(&mut self, rows: usize, cols: usize) -> &mut [f64] {
        (self.rows, self.cols) = (rows, cols);
        if rows * cols > Self::INLINE {
            self.heap.resize(rows * cols, 0.0);
        }
        self.values_mut()
    }

    pub fn values(&self) -> &[f64] {
        let len = self.rows * self.cols;
        if len > Self::INLINE {
            &self.heap
        } else {
            &self.inline[..len]
        }
    }

    pub fn values_mut(&mut self) -> &mut [f64] {
        let len = self.rows * self.cols;
        if len > Self::INLINE {
            &mut self.heap
        } else {
            &mut self.inline[..len]
        }
    }

    /// `self` = the 2-D array `obj`, every entry finite, after `check(rows, cols)` accepted
    /// its shape.
    pub fn read(
        &mut self,
        obj: &Bound<'_, PyAny>,
        name: &str,
        check: impl FnOnce(usize, usize) -> PyResult<()>,
    ) -> PyResult<()> {
        let array = as_float_array(obj, name)?;
        let &[rows, cols] = array.shape() else {
            return Err(wrong_shape(name, "(rows, cols)", array.shape()));
        };
        check(rows, cols)?;
        let out = self.reshape(rows, cols);
        with_row_major(&array, name, true, |values| transpose_into(rows, cols, values, out))
    }

    /// The NumPy (rows, cols) matrix, C order.
    pub fn to_py<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        // The transpose's column-major entries are `self`'s row-major ones.
        let mut transpose = Self::new();
        let (rows, cols) = (self.rows, self.cols);
        transpose_into(cols, rows, self.values(), transpose.reshape(cols, rows));
        rows_copy_out(py, rows, cols, transpose.values())
    }
}

/// `out` (column-major rows×cols) = the row-major rows×cols `values`.
fn transpose_into(rows: usize, cols: usize, values: &[f64], out: &mut [f64]) {
    if rows == 0 || cols == 0 {
        return;
    }
    // Column j of `out` gathers entries j, j + cols, j + 2 cols, … of `values`.
    for (j, column) in out.chunks_exact_mut(rows).take(cols).enumerate() {
        for (o, v) in column.iter_mut().zip(values.iter().skip(j).step_by(cols)) {
            *o = *v;
        }
    }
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
