//! The Riccati solver of exo-core, seen from Python: `care`, `hinf_care`, `hinf_care_report`,
//! `rho_min`, `rho_min_bracket` and the read-only `RiccatiReport`.
//!
//! Every entry runs the core's one algorithm (`exo_core::riccati::solve_dyn`, which dispatches
//! the runtime order to the same compile-time-sized engine the controller's fixed-size path
//! uses), with the GIL released during the solve. Shapes, finiteness and symmetry are checked
//! here and raise `InputError`; r, ρ and rtol outside their ranges raise `ParameterError`; a
//! solver failure raises `RiccatiError(message, reason)` with `.reason` the status name.

use exo_core::float::running_max;
use exo_core::riccati::{
    self, RhoSearch, RiccatiError, RiccatiReport, RiccatiSettings, SchurOrdering, MAX_DYN_INPUTS, MAX_DYN_ORDER,
};
use numpy::PyArray2;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{wrong_shape, ColMajor};
use crate::errors::{error, riccati_error, Kind};

/// What one Riccati solve found (read-only).
///
/// - ``residual``: ‖AᵀP + PA + Q − PSP‖_F / ‖ |Q| + |Aᵀ||P| + |P||A| + |P||S||P| ‖_F
///   (entrywise absolute values: the residual relative to the magnitude of the terms);
/// - ``min_eig_p``, ``max_eig_p``: the extreme eigenvalues of P;
/// - ``max_real_closed_loop``: max Re λ(A − SP);
/// - ``iterations``: QR sweeps plus Newton steps (``qr_sweeps``, ``newton_steps`` separately);
/// - ``path``: ``"Schur"``, ``"SchurRefined"`` (Newton steps after the Schur method),
///   ``"Warm"`` (Newton from ``warm_start``, accepted), ``"WarmFallbackToSchur"`` or
///   ``"WarmFallbackToSchurRefined"``;
/// - ``rcond``: reciprocal 1-norm condition number of U11 (NaN on the warm path);
/// - ``imaginary_axis_distance``: min |Re λ(H)| / ‖H‖_F (NaN on the warm path).
#[pyclass(name = "RiccatiReport", module = "exohinf", frozen)]
#[derive(Clone)]
pub struct PyRiccatiReport(pub RiccatiReport);

#[pymethods]
impl PyRiccatiReport {
    #[getter]
    fn residual(&self) -> f64 {
        self.0.residual
    }
    #[getter]
    fn min_eig_p(&self) -> f64 {
        self.0.min_eig_p
    }
    #[getter]
    fn max_eig_p(&self) -> f64 {
        self.0.max_eig_p
    }
    #[getter]
    fn max_real_closed_loop(&self) -> f64 {
        self.0.max_real_closed_loop
    }
    #[getter]
    fn iterations(&self) -> u32 {
        self.0.iterations()
    }
    #[getter]
    fn qr_sweeps(&self) -> u32 {
        self.0.qr_sweeps
    }
    #[getter]
    fn newton_steps(&self) -> u32 {
        self.0.newton_steps
    }
    #[getter]
    fn path(&self) -> &'static str {
        self.0.path.name()
    }
    #[getter]
    fn rcond(&self) -> f64 {
        self.0.rcond
    }
    #[getter]
    fn imaginary_axis_distance(&self) -> f64 {
        self.0.imaginary_axis_distance
    }

    /// The fields as a dict.
    pub(crate) fn as_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let r = &self.0;
        d.set_item("residual", r.residual)?;
        d.set_item("min_eig_p", r.min_eig_p)?;
        d.set_item("max_eig_p", r.max_eig_p)?;
        d.set_item("max_real_closed_loop", r.max_real_closed_loop)?;
        d.set_item("iterations", r.iterations())?;
        d.set_item("qr_sweeps", r.qr_sweeps)?;
        d.set_item("newton_steps", r.newton_steps)?;
        d.set_item("path", r.path.name())?;
        d.set_item("rcond", r.rcond)?;
        d.set_item("imaginary_axis_distance", r.imaginary_axis_distance)?;
        Ok(d)
    }

    fn __repr__(&self) -> String {
        let r = &self.0;
        format!(
            "RiccatiReport(residual={:.3e}, min_eig_p={:.6e}, max_eig_p={:.6e}, max_real_closed_loop={:.6e}, iterations={}, path='{}')",
            r.residual,
            r.min_eig_p,
            r.max_eig_p,
            r.max_real_closed_loop,
            r.iterations(),
            r.path.name()
        )
    }
}

/// The column-major n×n `m` (named `name`) must be symmetric: |m_ij − m_ji| ≤ 1e-12·max|m|
/// (then it is symmetrized).
fn check_symmetric(m: &mut ColMajor, name: &str) -> PyResult<()> {
    let n = m.rows();
    let v = m.values_mut();
    let big = v.iter().fold(0.0f64, |m, x| running_max(m, x.abs()));
    for i in 0..n {
        for j in i + 1..n {
            let (a, b) = (v[i + j * n], v[j + i * n]);
            if (a - b).abs() > 1e-12 * big {
                return Err(error(
                    Kind::Input,
                    format!("{name} must be symmetric: {name}[{i},{j}] = {a} but {name}[{j},{i}] = {b}"),
                ));
            }
            let mean = 0.5 * (a + b);
            v[i + j * n] = mean;
            v[j + i * n] = mean;
        }
    }
    Ok(())
}

/// A shape check for [`ColMajor::read`]: `name` must be n×n.
fn square(name: &str, n: usize) -> impl FnOnce(usize, usize) -> PyResult<()> + '_ {
    move |rows, cols| {
        if (rows, cols) == (n, n) {
            Ok(())
        } else {
            Err(error(Kind::Input, format!("{name}: expected shape ({n}, {n}), got ({rows}, {cols})")))
        }
    }
}

/// A shape check for [`ColMajor::read`]: `name` must be n×k with k ≥ 1 (`k` names the columns).
fn columns<'a>(name: &'a str, n: usize, k: &'a str) -> impl FnOnce(usize, usize) -> PyResult<()> + 'a {
    move |rows, cols| {
        if rows == n && cols > 0 {
            Ok(())
        } else {
            Err(error(Kind::Input, format!("{name}: expected shape ({n}, {k}) with {k} >= 1, got ({rows}, {cols})")))
        }
    }
}

/// A, B, Q (symmetric) and L (None: the identity), with the shape checks.
struct Data {
    a: ColMajor,
    b: ColMajor,
    q: ColMajor,
    l: Option<ColMajor>,
}

impl Data {
    const fn new() -> Self {
        Self { a: ColMajor::new(), b: ColMajor::new(), q: ColMajor::new(), l: None }
    }

    fn n(&self) -> usize {
        self.a.rows()
    }

    fn m(&self) -> usize {
        self.b.cols()
    }

    fn read(
        &mut self,
        a: &Bound<'_, PyAny>,
        b: &Bound<'_, PyAny>,
        q: &Bound<'_, PyAny>,
        l: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        self.a.read(a, "A", |rows, cols| {
            if rows != cols {
                Err(wrong_shape("A", "(n, n)", &[rows, cols]))
            } else if rows == 0 || rows > MAX_DYN_ORDER {
                Err(error(Kind::Input, format!("A: order {rows} is outside 1..={MAX_DYN_ORDER}")))
            } else {
                Ok(())
            }
        })?;
        let n = self.n();
        self.b.read(b, "B", columns("B", n, "m"))?;
        self.q.read(q, "Q", square("Q", n))?;
        check_symmetric(&mut self.q, "Q")?;
        if let Some(obj) = l {
            self.l.insert(ColMajor::new()).read(obj, "L", columns("L", n, "k"))?;
        }
        Ok(())
    }

    /// L as the core takes it: (k, column-major entries), None for the identity.
    fn l(&self) -> Option<(usize, &[f64])> {
        self.l.as_ref().map(|l| (l.cols(), l.values()))
    }

    /// The exact form of the H∞ weight for the refinement ([`riccati::WeightFactor`]):
    /// S = [B, L] diag(2/r, …, −ρ⁻², …) [B, L]ᵀ, or (2/r) BBᵀ − ρ⁻² I without L (B as it is).
    fn hinf_factor<'a>(
        &'a self,
        r: f64,
        rho: f64,
        columns: &'a mut ColMajor,
        weights: &'a mut ColMajor,
    ) -> riccati::WeightFactor<'a> {
        let (n, m) = (self.n(), self.m());
        let disturbance = 1.0 / (rho * rho);
        let k = m + self.l().map_or(0, |(k, _)| k);
        for (i, w) in weights.reshape(k, 1).iter_mut().enumerate() {
            *w = if i < m { 2.0 / r } else { -disturbance };
        }
        match self.l() {
            Some((_, l)) => {
                let (b_part, l_part) = columns.reshape(n, k).split_at_mut(n * m);
                b_part.copy_from_slice(self.b.values());
                l_part.copy_from_slice(l);
                riccati::WeightFactor {
                    columns: columns.values(),
                    weights: riccati::FactorWeights::Diagonal(weights.values()),
                    shift: 0.0,
                }
            }
            None => riccati::WeightFactor {
                columns: self.b.values(),
                weights: riccati::FactorWeights::Diagonal(weights.values()),
                shift: -disturbance,
            },
        }
    }

    fn rho_min(&self, r: f64, search: &RhoSearch) -> Result<riccati::RhoMin, RiccatiError> {
        let (a, b, q) = (self.a.values(), self.b.values(), self.q.values());
        riccati::rho_min_dyn(self.n(), self.m(), a, b, q, r, self.l(), &RiccatiSettings::default(), search)
    }
}

fn check_scalar(name: &str, v: f64) -> PyResult<()> {
    if !v.is_finite() || v <= 0.0 {
        return Err(error(Kind::Parameter, format!("{name} must be finite and > 0, got {v}")));
    }
    Ok(())
}

/// The Python error of a core error (`hint` is appended to solver failures).
fn to_py(e: RiccatiError, hint: &str) -> PyErr {
    match e {
        RiccatiError::NonFiniteInput => error(Kind::Input, e.to_string()),
        // The weight's scalars out of range ("r is too small…", "rho is too small…").
        RiccatiError::InvalidArgument { what } if what.starts_with("r ") || what.starts_with("rho ") => {
            error(Kind::Parameter, what.to_string())
        }
        RiccatiError::InvalidArgument { what } => error(Kind::Input, what.to_string()),
        other => riccati_error(format!("{other}{hint}"), other.name()),
    }
}

/// For a failed H∞ solve: "; increase rho (rho_min ≈ …)" when ρ_min is above the ρ asked for.
fn rho_hint(d: &Data, r: f64, rho: f64) -> String {
    let search = RhoSearch { initial: rho.max(1e-300), rtol: 1e-4, ..RhoSearch::default() };
    match d.rho_min(r, &search) {
        Ok(found) if found.rho > rho => format!("; increase rho (rho_min ≈ {:.6})", found.rho),
        _ => String::new(),
    }
}

#[allow(clippy::too_many_arguments)]
fn hinf_solve<'py>(
    py: Python<'py>,
    a: &Bound<'_, PyAny>,
    b: &Bound<'_, PyAny>,
    q: &Bound<'_, PyAny>,
    r: f64,
    rho: f64,
    l: Option<&Bound<'_, PyAny>>,
    warm_start: Option<&Bound<'_, PyAny>>,
    settings: RiccatiSettings,
) -> PyResult<(Bound<'py, PyArray2<f64>>, RiccatiReport)> {
    check_scalar("r", r)?;
    check_scalar("rho", rho)?;
    let mut d = Data::new();
    d.read(a, b, q, l)?;
    let (n, m) = (d.n(), d.m());
    let mut warm = ColMajor::new();
    if let Some(obj) = warm_start {
        warm.read(obj, "warm_start", square("warm_start", n))?;
    }
    let warm = warm_start.is_some().then(|| warm.values());
    let mut s = ColMajor::new();
    riccati::hinf_weight_dyn(n, m, d.b.values(), r, rho, d.l(), s.reshape(n, n)).map_err(|e| to_py(e, ""))?;
    let (mut columns, mut weights) = (ColMajor::new(), ColMajor::new());
    let factor = d.hinf_factor(r, rho, &mut columns, &mut weights);
    let mut p = ColMajor::new();
    let result = py.detach(|| {
        riccati::solve_dyn_factored(
            n,
            d.a.values(),
            s.values(),
            d.q.values(),
            Some(&factor),
            warm,
            p.reshape(n, n),
            &settings,
        )
    });
    match result {
        Ok(report) => Ok((p.to_py(py)?, report)),
        Err(e @ (RiccatiError::NonFiniteInput | RiccatiError::InvalidArgument { .. })) => Err(to_py(e, "")),
        Err(e) => {
            let hint = py.detach(|| rho_hint(&d, r, rho));
            Err(to_py(e, &hint))
        }
    }
}

fn settings_with(refine: bool, balance: bool, spectra: bool) -> RiccatiSettings {
    RiccatiSettings { refine, balance, spectra, ..RiccatiSettings::default() }
}

/// The stabilizing, positive definite solution P of the H∞ Riccati equation
/// AᵀP + PA + Q − P[(2/r) B Bᵀ − ρ⁻² L Lᵀ]P = 0 (L = I when None), float64 (n, n).
/// With `warm_start` (typically the previous sample's P), Newton's method from it, falling back
/// to the ordered Schur method when it is not accepted. The Newton steps correct the residual
/// of S in factored form, [B, L] diag(2/r, …, −ρ⁻², …) [B, L]ᵀ (exact in double-double): P
/// solves the equation of the data given, not of S rounded to double.
#[pyfunction]
#[pyo3(signature = (A, B, Q, r, rho, L = None, *, warm_start = None))]
#[allow(non_snake_case, clippy::too_many_arguments)]
fn hinf_care<'py>(
    py: Python<'py>,
    A: &Bound<'py, PyAny>,
    B: &Bound<'py, PyAny>,
    Q: &Bound<'py, PyAny>,
    r: f64,
    rho: f64,
    L: Option<&Bound<'py, PyAny>>,
    warm_start: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    // Only P is returned: the acceptance tests run on certificates, not on spectra.
    Ok(hinf_solve(py, A, B, Q, r, rho, L, warm_start, settings_with(true, false, false))?.0)
}

/// As `hinf_care`, returning `(P, report)`; `refine`, `balance` and `spectra` are the solver
/// settings of the same names (see `RiccatiReport` for the fields), `ordering` the Schur
/// method's: "shifts" (default) or "swaps".
#[pyfunction]
#[pyo3(signature = (A, B, Q, r, rho, L = None, *, warm_start = None, refine = true, balance = false, spectra = true, ordering = "shifts"))]
#[allow(non_snake_case, clippy::too_many_arguments)]
fn hinf_care_report<'py>(
    py: Python<'py>,
    A: &Bound<'py, PyAny>,
    B: &Bound<'py, PyAny>,
    Q: &Bound<'py, PyAny>,
    r: f64,
    rho: f64,
    L: Option<&Bound<'py, PyAny>>,
    warm_start: Option<&Bound<'py, PyAny>>,
    refine: bool,
    balance: bool,
    spectra: bool,
    ordering: &str,
) -> PyResult<(Bound<'py, PyArray2<f64>>, PyRiccatiReport)> {
    let ordering = match ordering {
        "shifts" => SchurOrdering::Shifts,
        "swaps" => SchurOrdering::Swaps,
        other => {
            return Err(error(Kind::Parameter, format!("ordering must be \"shifts\" or \"swaps\", got {other:?}")))
        }
    };
    let settings = RiccatiSettings { ordering, ..settings_with(refine, balance, spectra) };
    let (p, report) = hinf_solve(py, A, B, Q, r, rho, L, warm_start, settings)?;
    Ok((p, PyRiccatiReport(report)))
}

#[allow(non_snake_case)]
fn rho_search(
    py: Python<'_>,
    A: &Bound<'_, PyAny>,
    B: &Bound<'_, PyAny>,
    Q: &Bound<'_, PyAny>,
    r: f64,
    L: Option<&Bound<'_, PyAny>>,
    rtol: f64,
) -> PyResult<riccati::RhoMin> {
    check_scalar("r", r)?;
    if !(rtol > 0.0 && rtol < 1.0) {
        return Err(error(Kind::Parameter, format!("rtol must be in (0, 1), got {rtol}")));
    }
    let mut d = Data::new();
    d.read(A, B, Q, L)?;
    let search = RhoSearch { rtol, ..RhoSearch::default() };
    py.detach(|| d.rho_min(r, &search))
        .map_err(|e| to_py(e, " (no rho up to 2^64 gives a positive definite stabilizing solution)"))
}

/// The smallest ρ for which the H∞ equation has a stabilizing, positive definite solution, by
/// bisection to the relative tolerance `rtol` (the upper, feasible end of the final bracket).
#[pyfunction]
#[pyo3(signature = (A, B, Q, r, L = None, rtol = 1e-6))]
#[allow(non_snake_case)]
fn rho_min(
    py: Python<'_>,
    A: &Bound<'_, PyAny>,
    B: &Bound<'_, PyAny>,
    Q: &Bound<'_, PyAny>,
    r: f64,
    L: Option<&Bound<'_, PyAny>>,
    rtol: f64,
) -> PyResult<f64> {
    Ok(rho_search(py, A, B, Q, r, L, rtol)?.rho)
}

/// `(rho, lower, upper)`: ρ_min and the final bracket (lower infeasible, upper = rho feasible).
#[pyfunction]
#[pyo3(signature = (A, B, Q, r, L = None, rtol = 1e-6))]
#[allow(non_snake_case)]
fn rho_min_bracket(
    py: Python<'_>,
    A: &Bound<'_, PyAny>,
    B: &Bound<'_, PyAny>,
    Q: &Bound<'_, PyAny>,
    r: f64,
    L: Option<&Bound<'_, PyAny>>,
    rtol: f64,
) -> PyResult<(f64, f64, f64)> {
    let found = rho_search(py, A, B, Q, r, L, rtol)?;
    Ok((found.rho, found.lower, found.upper))
}

/// The stabilizing solution of AᵀP + PA − P B R⁻¹ Bᵀ P + Q = 0 (python-control's `care`
/// argument order; R symmetric and invertible, possibly indefinite), float64 (n, n), n ≤ 16.
/// The refinement corrects the residual of S = B R⁻¹ Bᵀ in factored form (as `hinf_care`),
/// R⁻¹ refined to double-double (`care_weight_dyn`).
#[pyfunction]
#[pyo3(signature = (A, B, Q, R))]
#[allow(non_snake_case)]
fn care<'py>(
    py: Python<'py>,
    A: &Bound<'py, PyAny>,
    B: &Bound<'py, PyAny>,
    Q: &Bound<'py, PyAny>,
    R: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let mut d = Data::new();
    d.read(A, B, Q, None)?;
    let (n, m) = (d.n(), d.m());
    let mut rw = ColMajor::new();
    rw.read(R, "R", |rows, cols| {
        if (rows, cols) != (m, m) {
            Err(error(
                Kind::Input,
                format!("R: expected shape ({m}, {m}) to match B's {m} columns, got ({rows}, {cols})"),
            ))
        } else if m > MAX_DYN_INPUTS {
            Err(error(Kind::Input, format!("B: at most {MAX_DYN_INPUTS} columns, got {m}")))
        } else {
            Ok(())
        }
    })?;
    check_symmetric(&mut rw, "R")?;
    let mut s = ColMajor::new();
    let (mut r_inverse, mut r_inverse_low) = (ColMajor::new(), ColMajor::new());
    riccati::care_weight_dyn(
        n,
        m,
        d.b.values(),
        rw.values(),
        s.reshape(n, n),
        r_inverse.reshape(m, m),
        r_inverse_low.reshape(m, m),
    )
    .map_err(|e| to_py(e, ""))?;
    // S = B R⁻¹ Bᵀ in factored form, R⁻¹ to double-double, for the refinement.
    let weights = riccati::FactorWeights::Symmetric { k: m, values: r_inverse.values(), low: r_inverse_low.values() };
    let factor = riccati::WeightFactor { columns: d.b.values(), weights, shift: 0.0 };
    let mut p = ColMajor::new();
    // Only P is returned: the acceptance tests run on certificates, not on spectra.
    let settings = RiccatiSettings { spectra: false, ..RiccatiSettings::care() };
    py.detach(|| {
        riccati::solve_dyn_factored(
            n,
            d.a.values(),
            s.values(),
            d.q.values(),
            Some(&factor),
            None,
            p.reshape(n, n),
            &settings,
        )
    })
    .map_err(|e| to_py(e, ""))?;
    p.to_py(py)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyRiccatiReport>()?;
    m.add_function(wrap_pyfunction!(care, m)?)?;
    m.add_function(wrap_pyfunction!(hinf_care, m)?)?;
    m.add_function(wrap_pyfunction!(hinf_care_report, m)?)?;
    m.add_function(wrap_pyfunction!(rho_min, m)?)?;
    m.add_function(wrap_pyfunction!(rho_min_bracket, m)?)?;
    Ok(())
}
