//! `ExoParams` and `Exoskeleton`: the model of exo-core, seen from Python.

use exo_core::model::{join, split};
use exo_core::params::{DEFAULT_EXO_SHANK_MASS, DEFAULT_EXO_THIGH_MASS, STANDARD_GRAVITY};
use exo_core::types::{Mat2, Vec2, Vec4};
use exo_core::{ExoParams, Exoskeleton};
use numpy::{PyArray1, PyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{fixed, matrix_out, vector_out};
use crate::errors::{model_error, parameter_error};

/// Physical parameters of the two links, SI units (see the README for the default wearer).
#[pyclass(name = "ExoParams", module = "exohinf", frozen, eq)]
#[derive(Clone, PartialEq)]
pub struct PyExoParams(pub ExoParams);

#[pymethods]
#[allow(non_snake_case)]
impl PyExoParams {
    #[new]
    #[pyo3(
        signature = (*, m1, m2, l1, l2, d1, d2, I1, I2, g = STANDARD_GRAVITY),
        text_signature = "(*, m1, m2, l1, l2, d1, d2, I1, I2, g=9.81)"
    )]
    #[allow(clippy::too_many_arguments)]
    fn new(m1: f64, m2: f64, l1: f64, l2: f64, d1: f64, d2: f64, I1: f64, I2: f64, g: f64) -> PyResult<Self> {
        ExoParams::new(m1, m2, l1, l2, d1, d2, I1, I2, g).map(Self).map_err(parameter_error)
    }

    /// The default wearer: 75 kg, 1.75 m, Winter (2009) segment fractions plus the default
    /// exoskeleton links (1.5 kg thigh, 1.0 kg shank).
    #[staticmethod]
    fn default() -> Self {
        Self(ExoParams::adult_default())
    }

    /// A wearer of `body_mass` [kg] and `height` [m] with exoskeleton links of the given masses.
    #[staticmethod]
    #[pyo3(
        signature = (body_mass, height, exo_thigh_mass = DEFAULT_EXO_THIGH_MASS, exo_shank_mass = DEFAULT_EXO_SHANK_MASS, g = STANDARD_GRAVITY),
        text_signature = "(body_mass, height, exo_thigh_mass=1.5, exo_shank_mass=1.0, g=9.81)"
    )]
    fn from_anthropometrics(
        body_mass: f64,
        height: f64,
        exo_thigh_mass: f64,
        exo_shank_mass: f64,
        g: f64,
    ) -> PyResult<Self> {
        ExoParams::from_anthropometrics(body_mass, height, exo_thigh_mass, exo_shank_mass, g)
            .map(Self)
            .map_err(parameter_error)
    }

    #[getter]
    fn m1(&self) -> f64 {
        self.0.m1
    }
    #[getter]
    fn m2(&self) -> f64 {
        self.0.m2
    }
    #[getter]
    fn l1(&self) -> f64 {
        self.0.l1
    }
    #[getter]
    fn l2(&self) -> f64 {
        self.0.l2
    }
    #[getter]
    fn d1(&self) -> f64 {
        self.0.d1
    }
    #[getter]
    fn d2(&self) -> f64 {
        self.0.d2
    }
    #[getter]
    fn I1(&self) -> f64 {
        self.0.I1
    }
    #[getter]
    fn I2(&self) -> f64 {
        self.0.I2
    }
    #[getter]
    fn g(&self) -> f64 {
        self.0.g
    }

    /// The parameters as a dict (keyword arguments of the constructor).
    fn as_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let p = &self.0;
        for (k, v) in [
            ("m1", p.m1),
            ("m2", p.m2),
            ("l1", p.l1),
            ("l2", p.l2),
            ("d1", p.d1),
            ("d2", p.d2),
            ("I1", p.I1),
            ("I2", p.I2),
            ("g", p.g),
        ] {
            d.set_item(k, v)?;
        }
        Ok(d)
    }

    /// Pickling (for process pools and Dask workers): rebuilt through the keyword constructor.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, ())> {
        let py = slf.py();
        let functools = PyModule::import(py, "functools")?;
        let partial = functools.getattr("partial")?.call((slf.get_type(),), Some(&slf.get().as_dict(py)?))?;
        Ok((partial, ()))
    }

    fn __repr__(&self) -> String {
        let p = &self.0;
        format!(
            "ExoParams(m1={}, m2={}, l1={}, l2={}, d1={}, d2={}, I1={}, I2={}, g={})",
            p.m1, p.m2, p.l1, p.l2, p.d1, p.d2, p.I1, p.I2, p.g
        )
    }
}

/// The exoskeleton's Euler–Lagrange model M(q)q̈ + C(q, q̇) + G(q) = τ in the form
/// ẋ = f(x) + g(x)u, x = [θ1, θ̇1, θ2, θ̇2], u = [τ1, τ2].
#[pyclass(name = "Exoskeleton", module = "exohinf", frozen)]
#[derive(Clone)]
pub struct PyExoskeleton(pub Exoskeleton);

#[pymethods]
impl PyExoskeleton {
    #[new]
    #[pyo3(signature = (params = None))]
    fn new(params: Option<PyRef<'_, PyExoParams>>) -> PyResult<Self> {
        let p = params.map_or_else(ExoParams::adult_default, |p| p.0);
        Exoskeleton::new(p).map(Self).map_err(parameter_error)
    }

    #[getter]
    fn params(&self) -> PyExoParams {
        PyExoParams(*self.0.params())
    }

    /// M(q), shape (2, 2).
    fn mass_matrix<'py>(&self, py: Python<'py>, q: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let q: Vec2 = fixed(q, "q")?;
        let m: Mat2 = self.0.mass_matrix(&q);
        matrix_out(py, &m)
    }

    /// C(q, q̇), shape (2,).
    fn coriolis<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        dq: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        Ok(vector_out(py, &self.0.coriolis(&fixed(q, "q")?, &fixed(dq, "dq")?)))
    }

    /// G(q), shape (2,).
    fn gravity<'py>(&self, py: Python<'py>, q: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        Ok(vector_out(py, &self.0.gravity(&fixed(q, "q")?)))
    }

    /// q̈ = M⁻¹(τ − C − G), shape (2,).
    fn forward_dynamics<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        dq: &Bound<'py, PyAny>,
        tau: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let ddq =
            self.0.forward_dynamics(&fixed(q, "q")?, &fixed(dq, "dq")?, &fixed(tau, "tau")?).map_err(model_error)?;
        Ok(vector_out(py, &ddq))
    }

    /// τ = M q̈ + C + G, shape (2,).
    fn inverse_dynamics<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        dq: &Bound<'py, PyAny>,
        ddq: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        Ok(vector_out(py, &self.0.inverse_dynamics(&fixed(q, "q")?, &fixed(dq, "dq")?, &fixed(ddq, "ddq")?)))
    }

    /// f(x), shape (4,).
    fn drift<'py>(&self, py: Python<'py>, x: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        Ok(vector_out(py, &self.0.drift(&fixed(x, "x")?).map_err(model_error)?))
    }

    /// g(x), shape (4, 2).
    fn input_matrix<'py>(&self, py: Python<'py>, x: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        matrix_out(py, &self.0.input_matrix(&fixed(x, "x")?).map_err(model_error)?)
    }

    /// ẋ = f(x) + g(x)u, shape (4,).
    fn dynamics<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        u: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        Ok(vector_out(py, &self.0.dynamics(&fixed(x, "x")?, &fixed(u, "u")?).map_err(model_error)?))
    }

    /// (A, B) = (∇x[f(x) + g(x)u], g(x)) at (x, u), shapes (4, 4) and (4, 2).
    #[allow(clippy::type_complexity)]
    fn jacobians<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        u: &Bound<'py, PyAny>,
    ) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>)> {
        let lin = self.0.jacobians(&fixed(x, "x")?, &fixed(u, "u")?).map_err(model_error)?;
        Ok((matrix_out(py, &lin.a)?, matrix_out(py, &lin.b)?))
    }

    /// Total mechanical energy [J].
    fn energy(&self, x: &Bound<'_, PyAny>) -> PyResult<f64> {
        let x: Vec4 = fixed(x, "x")?;
        Ok(self.0.energy(&x))
    }

    /// The state [θ1, θ̇1, θ2, θ̇2] from joint positions and velocities.
    #[staticmethod]
    fn state<'py>(
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        dq: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        Ok(vector_out(py, &join(&fixed(q, "q")?, &fixed(dq, "dq")?)))
    }

    /// Joint positions and velocities of a state.
    #[staticmethod]
    #[allow(clippy::type_complexity)]
    fn split<'py>(
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<(Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>)> {
        let (q, dq) = split(&fixed(x, "x")?);
        Ok((vector_out(py, &q), vector_out(py, &dq)))
    }

    fn __repr__(&self) -> String {
        format!("Exoskeleton({})", PyExoParams(*self.0.params()).__repr__())
    }
}
