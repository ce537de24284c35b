//! The safety layer from Python: `SafetySettings` and `SafeController`, which wraps any exohinf
//! controller in exo-core's `Safe` (torque and rate limits, joint-range barrier, non-finite
//! guard, watchdog) and is itself a controller for `simulate`.

use exo_core::control::{Command, JointController, RefPoint};
use exo_core::safety::{Safe, SafeTorque, SafetyFlags, SafetySettings};
use exo_core::types::{Vec2, Vec4};
use exo_core::{ExoParams, Exoskeleton};
use std::sync::Mutex;

use numpy::PyArray1;
use pyo3::prelude::*;

use crate::control::{controller_dt, controller_from_py, with_handle, ControllerHandle};
use crate::convert::{fixed, fixed_any, pair_allow_inf, vector_out};
use crate::errors::{error, parameter_error, Kind};
use crate::model::PyExoskeleton;

/// A boxed controller as a `JointController` (the safety layer's inner controller).
pub struct DynController(pub Box<dyn JointController + Send>);

impl JointController for DynController {
    fn reset(&mut self, x0: &Vec4) {
        self.0.reset(x0);
    }
    fn update(&mut self, x_hat: &Vec4, reference: &RefPoint) -> Command {
        self.0.update(x_hat, reference)
    }
    fn measurement(&mut self, arrived: bool) {
        self.0.measurement(arrived);
    }
    fn safety_flags(&self) -> SafetyFlags {
        self.0.safety_flags()
    }
}

/// The names of the set flags, in bit order.
pub fn flag_names(flags: SafetyFlags) -> Vec<&'static str> {
    SafetyFlags::NAMES.iter().filter(|(f, _)| flags.contains(*f)).map(|(_, n)| *n).collect()
}

fn safe_torque_name(s: SafeTorque) -> &'static str {
    match s {
        SafeTorque::Zero => "zero",
        SafeTorque::GravityHold => "gravity",
    }
}

/// Settings of the safety layer (all keyword arguments; per-joint values are a number for both
/// joints or [hip, knee]; ±inf allowed where it means "no limit"):
///
/// - ``torque_limit`` [N·m] > 0, default (150, 100);
/// - ``torque_rate_limit`` [N·m/s] > 0, default 10 000 (10 N·m per sample at 1 kHz);
/// - ``q_min``, ``q_max`` [rad]: the joint range, default hip −30°…+120°, knee 0°…120°
///   (q_max > q_min + 2·barrier_margin);
/// - ``barrier_margin`` [rad] ≥ 0, default 5°: inside it a spring-damper torque
///   k·p + c·v·min(p/margin, 1) pushes the joint back (p the penetration, v ≥ 0 the velocity
///   towards the limit);
/// - ``barrier_stiffness`` k [N·m/rad] ≥ 0, default (300, 200); ``barrier_damping`` c
///   [N·m·s/rad] ≥ 0, default (20, 10);
/// - ``clamp_reference``: clamp the reference into [q_min + margin, q_max − margin] (default
///   True);
/// - ``safe_torque``: the output while a fault is latched: ``"zero"`` (default) or
///   ``"gravity"`` (G(q̂) at the last finite estimate before the fault);
/// - ``watchdog_samples`` ≥ 0: consecutive missing measurements predicted through before the
///   watchdog fault (default 20).
#[pyclass(name = "SafetySettings", module = "exohinf", frozen)]
#[derive(Clone)]
pub struct PySafetySettings(pub SafetySettings);

#[pymethods]
impl PySafetySettings {
    #[new]
    #[pyo3(signature = (*, torque_limit = None, torque_rate_limit = None, q_min = None, q_max = None, barrier_margin = None, barrier_stiffness = None, barrier_damping = None, clamp_reference = true, safe_torque = "zero", watchdog_samples = 20))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        torque_limit: Option<&Bound<'_, PyAny>>,
        torque_rate_limit: Option<&Bound<'_, PyAny>>,
        q_min: Option<&Bound<'_, PyAny>>,
        q_max: Option<&Bound<'_, PyAny>>,
        barrier_margin: Option<f64>,
        barrier_stiffness: Option<&Bound<'_, PyAny>>,
        barrier_damping: Option<&Bound<'_, PyAny>>,
        clamp_reference: bool,
        safe_torque: &str,
        watchdog_samples: i64,
    ) -> PyResult<Self> {
        let d = SafetySettings::default();
        let pair = |obj: Option<&Bound<'_, PyAny>>, name: &str, default: Vec2| {
            obj.map_or(Ok(default), |o| pair_allow_inf(o, name))
        };
        let safe_torque = match safe_torque {
            "zero" => SafeTorque::Zero,
            "gravity" => SafeTorque::GravityHold,
            other => {
                return Err(error(
                    Kind::Parameter,
                    format!("safe_torque must be \"zero\" or \"gravity\", got {other:?}"),
                ))
            }
        };
        let watchdog_samples = u32::try_from(watchdog_samples).map_err(|_| {
            error(
                Kind::Parameter,
                format!("watchdog_samples must be an integer in [0, 4294967295], got {watchdog_samples}"),
            )
        })?;
        let settings = SafetySettings {
            torque_limit: pair(torque_limit, "torque_limit", d.torque_limit)?,
            torque_rate_limit: pair(torque_rate_limit, "torque_rate_limit", d.torque_rate_limit)?,
            q_min: pair(q_min, "q_min", d.q_min)?,
            q_max: pair(q_max, "q_max", d.q_max)?,
            barrier_margin: barrier_margin.unwrap_or(d.barrier_margin),
            barrier_stiffness: pair(barrier_stiffness, "barrier_stiffness", d.barrier_stiffness)?,
            barrier_damping: pair(barrier_damping, "barrier_damping", d.barrier_damping)?,
            clamp_reference,
            safe_torque,
            watchdog_samples,
            dt: d.dt,
        };
        settings.validate().map_err(parameter_error)?;
        Ok(Self(settings))
    }

    /// No limits: infinite torque and rate limits and range, no barrier, no reference clamp,
    /// watchdog off; only the non-finite guard (safe torque zero) remains.
    #[staticmethod]
    fn unlimited() -> Self {
        Self(SafetySettings::unlimited())
    }

    #[getter]
    fn torque_limit<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vector_out(py, &self.0.torque_limit)
    }
    #[getter]
    fn torque_rate_limit<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vector_out(py, &self.0.torque_rate_limit)
    }
    #[getter]
    fn q_min<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vector_out(py, &self.0.q_min)
    }
    #[getter]
    fn q_max<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vector_out(py, &self.0.q_max)
    }
    #[getter]
    fn barrier_margin(&self) -> f64 {
        self.0.barrier_margin
    }
    #[getter]
    fn barrier_stiffness<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vector_out(py, &self.0.barrier_stiffness)
    }
    #[getter]
    fn barrier_damping<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vector_out(py, &self.0.barrier_damping)
    }
    #[getter]
    fn clamp_reference(&self) -> bool {
        self.0.clamp_reference
    }
    #[getter]
    fn safe_torque(&self) -> &'static str {
        safe_torque_name(self.0.safe_torque)
    }
    #[getter]
    fn watchdog_samples(&self) -> u32 {
        self.0.watchdog_samples
    }

    fn __repr__(&self) -> String {
        let s = &self.0;
        format!(
            "SafetySettings(torque_limit={:?}, torque_rate_limit={:?}, q_min={:?}, q_max={:?}, barrier_margin={}, safe_torque={:?}, watchdog_samples={})",
            s.torque_limit.as_slice(),
            s.torque_rate_limit.as_slice(),
            s.q_min.as_slice(),
            s.q_max.as_slice(),
            s.barrier_margin,
            safe_torque_name(s.safe_torque),
            s.watchdog_samples
        )
    }
}

/// A controller behind the safety layer. ``SafeController(controller, safety=None,
/// model=None)``: ``controller`` any exohinf controller (copied for each simulation run),
/// ``safety`` a :class:`SafetySettings` (default ``SafetySettings()``; its sample period is the
/// controller's), ``model`` the :class:`Exoskeleton` of the gravity hold (default: the
/// controller's ``model`` if it has one; required for ``safe_torque="gravity"`` otherwise).
///
/// Its own ``update`` runs a persistent copy: unlike the other controllers' ``update``, a
/// NaN/inf ``x_hat`` or reference is not an ``InputError`` here but what the non-finite guard
/// is for: it latches ``fault_non_finite`` and the safe torque is returned until ``reset`` or
/// ``clear_faults``.
#[pyclass(name = "SafeController", module = "exohinf")]
pub struct PySafeController {
    inner: Py<PyAny>,
    /// The validated layer (settings with the controller's dt, model), around nothing.
    template: Safe<()>,
    /// The persistent copy behind `update` (built at the first `update` or `reset`; a mutex
    /// only to make the class `Sync`: every access holds the object's borrow).
    live: Mutex<Option<Safe<DynController>>>,
}

/// The controller handle of a `SafeController`: the inner handle, wrapped.
struct SafeHandle<'a> {
    inner: &'a dyn ControllerHandle,
    template: &'a Safe<()>,
}

impl ControllerHandle for SafeHandle<'_> {
    fn fresh(&self) -> Box<dyn JointController + Send> {
        Box::new(self.template.wrap(DynController(self.inner.fresh())))
    }
    fn dt(&self) -> f64 {
        self.inner.dt()
    }
}

/// `with_handle` through a non-generic call, so that a `SafeController` around a
/// `SafeController` does not instantiate `with_handle` without end.
fn inner_handle(obj: &Bound<'_, PyAny>, g: &mut dyn FnMut(&dyn ControllerHandle)) -> PyResult<()> {
    with_handle(obj, |h| g(h))
}

/// Applies `f` to the handle of the `SafeController` `obj` (called from `with_handle`).
pub(crate) fn with_safe<R>(
    obj: &Bound<'_, PySafeController>,
    f: impl FnOnce(&dyn ControllerHandle) -> R,
) -> PyResult<R> {
    let c = obj.try_borrow()?;
    let mut f = Some(f);
    let mut out = None;
    inner_handle(c.inner.bind(obj.py()), &mut |h| {
        if let Some(f) = f.take() {
            out = Some(f(&SafeHandle { inner: h, template: &c.template }));
        }
    })?;
    out.ok_or_else(|| error(Kind::Input, "controller: the wrapped controller could not be read"))
}

fn poisoned<T>(_: T) -> PyErr {
    error(Kind::Input, "SafeController: its state was poisoned by an earlier failure")
}

impl PySafeController {
    fn live(&mut self, py: Python<'_>) -> PyResult<&mut Safe<DynController>> {
        let live = self.live.get_mut().map_err(poisoned)?;
        if live.is_none() {
            *live = Some(self.template.wrap(DynController(controller_from_py(self.inner.bind(py))?)));
        }
        live.as_mut().ok_or_else(|| error(Kind::Input, "SafeController: no controller"))
    }

    /// `f` of the persistent copy, or `default` before the first update.
    fn peek<R>(&self, f: impl FnOnce(&Safe<DynController>) -> R, default: R) -> PyResult<R> {
        Ok(self.live.lock().map_err(poisoned)?.as_ref().map_or(default, f))
    }
}

#[pymethods]
impl PySafeController {
    #[new]
    #[pyo3(signature = (controller, safety = None, model = None))]
    fn new(
        controller: &Bound<'_, PyAny>,
        safety: Option<PyRef<'_, PySafetySettings>>,
        model: Option<PyRef<'_, PyExoskeleton>>,
    ) -> PyResult<Self> {
        let dt = controller_dt(controller)?;
        let settings = SafetySettings { dt, ..safety.map_or_else(SafetySettings::default, |s| s.0) };
        let own_model = controller.getattr("model").ok().and_then(|m| m.extract::<PyRef<'_, PyExoskeleton>>().ok());
        let model = match (model, own_model) {
            (Some(m), _) | (None, Some(m)) => m.0,
            (None, None) if settings.safe_torque == SafeTorque::GravityHold => {
                return Err(error(
                    Kind::Parameter,
                    "safe_torque=\"gravity\" needs the model of the gravity torque: pass model=Exoskeleton(...)",
                ))
            }
            (None, None) => Exoskeleton::new(ExoParams::adult_default()).map_err(parameter_error)?,
        };
        let template = Safe::new((), model, settings).map_err(parameter_error)?;
        Ok(Self { inner: controller.clone().unbind(), template, live: Mutex::new(None) })
    }

    /// The torque through the safety layer for the estimate `x_hat` and the reference at this
    /// sample (q̇_d, q̈_d default to zero); `measured=False` tells the watchdog that this
    /// sample's measurement was missing. NaN/inf inputs latch the non-finite fault.
    #[pyo3(signature = (x_hat, q_d, dq_d = None, ddq_d = None, measured = true))]
    fn update<'py>(
        &mut self,
        py: Python<'py>,
        x_hat: &Bound<'py, PyAny>,
        q_d: &Bound<'py, PyAny>,
        dq_d: Option<&Bound<'py, PyAny>>,
        ddq_d: Option<&Bound<'py, PyAny>>,
        measured: bool,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let x: Vec4 = fixed_any(x_hat, "x_hat")?;
        let zero_or = |v: Option<&Bound<'py, PyAny>>, name| v.map_or(Ok(Vec2::zeros()), |v| fixed_any(v, name));
        let reference =
            RefPoint { q: fixed_any(q_d, "q_d")?, dq: zero_or(dq_d, "dq_d")?, ddq: zero_or(ddq_d, "ddq_d")? };
        let live = self.live(py)?;
        live.measurement(measured);
        let command = live.update(&x, &reference);
        Ok(vector_out(py, &command.torque))
    }

    /// Resets the wrapped controller at `x0` (default rest), clears the faults and the
    /// watchdog, and restarts the rate limit from zero torque.
    #[pyo3(signature = (x0 = None))]
    fn reset(&mut self, py: Python<'_>, x0: Option<&Bound<'_, PyAny>>) -> PyResult<()> {
        let x0: Vec4 = x0.map_or(Ok(Vec4::zeros()), |x| fixed(x, "x0"))?;
        self.live(py)?.reset(&x0);
        Ok(())
    }

    /// Clears the latched faults: normal control resumes at the next update.
    fn clear_faults(&mut self) -> PyResult<()> {
        if let Some(live) = self.live.get_mut().map_err(poisoned)?.as_mut() {
            live.clear_faults();
        }
        Ok(())
    }

    /// The flags of the last `update` (names, e.g. ``["saturated", "rate_limited"]``).
    #[getter]
    fn flags(&self) -> PyResult<Vec<&'static str>> {
        Ok(flag_names(self.peek(|l| l.flags(), SafetyFlags::NONE)?))
    }

    /// The latched faults (names: ``"fault_non_finite"``, ``"fault_watchdog"``); empty if none.
    #[getter]
    fn faults(&self) -> PyResult<Vec<&'static str>> {
        Ok(flag_names(self.peek(|l| l.faults(), SafetyFlags::NONE)?))
    }

    /// The safe torque now (before saturation): zero, or G(q̂) at the last finite estimate.
    #[getter]
    fn safe_torque<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        Ok(vector_out(py, &self.peek(|l| l.safe_torque(), self.template.safe_torque())?))
    }

    #[getter]
    fn controller(&self, py: Python<'_>) -> Py<PyAny> {
        self.inner.clone_ref(py)
    }

    #[getter]
    fn safety(&self) -> PySafetySettings {
        PySafetySettings(*self.template.settings())
    }

    #[getter]
    fn model(&self) -> PyExoskeleton {
        PyExoskeleton(*self.template.model())
    }

    #[getter]
    fn dt(&self) -> f64 {
        self.template.settings().dt
    }

    fn __repr__(&self, py: Python<'_>) -> String {
        let inner = self.inner.bind(py).repr().map_or_else(|_| "?".to_string(), |r| r.to_string());
        format!("SafeController({inner}, {})", PySafetySettings(*self.template.settings()).__repr__())
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySafetySettings>()?;
    m.add_class::<PySafeController>()?;
    let names: Vec<&str> = SafetyFlags::NAMES.iter().map(|(_, n)| *n).collect();
    let bits: Vec<u32> = SafetyFlags::NAMES.iter().map(|(f, _)| f.bits()).collect();
    m.add("SAFETY_FLAG_NAMES", pyo3::types::PyTuple::new(m.py(), names)?)?;
    m.add("SAFETY_FLAG_BITS", pyo3::types::PyTuple::new(m.py(), bits)?)?;
    Ok(())
}
