//! Fault injection from Python: `exohinf.Fault` (exo-sim's `Fault`), passed to `simulate` as
//! `faults=[...]`.

use exo_core::types::Vec2;
use exo_sim::{Fault, FaultKind, Joint};
use pyo3::prelude::*;
use pyo3::types::PyTuple;

use crate::errors::{error, parameter_error, Kind};
use crate::sim::{joint_index, joint_vector, pair};

/// One injected fault over the window [t0, t_end) of sample times (t_end = inf: from t0 on).
/// Build one with the static methods; `joint` is "hip"/"knee" or 0/1.
#[pyclass(name = "Fault", module = "exohinf", frozen)]
#[derive(Clone)]
pub struct PyFault {
    pub fault: Fault,
    /// A shank load placed at the ankle (distance = the plant's l2, resolved by `simulate`).
    pub at_ankle: bool,
}

fn joint(obj: &Bound<'_, PyAny>) -> PyResult<Joint> {
    match joint_index(obj) {
        Some(Ok(0)) => Ok(Joint::Hip),
        Some(Ok(_)) => Ok(Joint::Knee),
        Some(Err(e)) => Err(e),
        None => Err(error(Kind::Input, format!("joint: expected 'hip', 'knee', 0 or 1, got {}", obj.repr()?))),
    }
}

fn checked(kind: FaultKind, t_start: f64, t_end: f64) -> PyResult<PyFault> {
    let fault = Fault { kind, t_start, t_end };
    fault.validate().map_err(parameter_error)?;
    Ok(PyFault { fault, at_ankle: false })
}

impl PyFault {
    /// The fault for a run on a plant whose shank length is `l2`.
    pub fn resolved(&self, l2: f64) -> Fault {
        match self.fault.kind {
            FaultKind::ShankLoad { mass, .. } if self.at_ankle => {
                Fault { kind: FaultKind::ShankLoad { mass, distance: l2 }, ..self.fault }
            }
            _ => self.fault,
        }
    }
}

#[pymethods]
impl PyFault {
    /// Sensor dropout: no measurement on [t0, t_end). The estimator predicts through it; past
    /// the safety layer's ``watchdog_samples`` the watchdog latches its fault.
    #[staticmethod]
    #[pyo3(signature = (t0, t_end = f64::INFINITY), text_signature = "(t0, t_end=math.inf)")]
    fn dropout(t0: f64, t_end: f64) -> PyResult<Self> {
        checked(FaultKind::Dropout, t0, t_end)
    }

    /// Stuck sensor: the joint's angle repeats its last value before t0 until t_end.
    #[staticmethod]
    #[pyo3(signature = (joint, t0, t_end = f64::INFINITY), text_signature = "(joint, t0, t_end=math.inf)")]
    fn stuck(joint: &Bound<'_, PyAny>, t0: f64, t_end: f64) -> PyResult<Self> {
        checked(FaultKind::Stuck { joint: self::joint(joint)? }, t0, t_end)
    }

    /// Outlier: ``magnitude`` [rad] added to the joint's angle on one sample (the first at or
    /// after t0).
    #[staticmethod]
    fn spike(joint: &Bound<'_, PyAny>, t0: f64, magnitude: f64) -> PyResult<Self> {
        checked(FaultKind::Spike { joint: self::joint(joint)?, magnitude }, t0, t0)
    }

    /// Plant-side actuator saturation: at most ``limit`` [N·m] (a number or per joint, ≥ 0)
    /// reaches the plant, whatever the controller commands.
    #[staticmethod]
    #[pyo3(signature = (limit, t0 = 0.0, t_end = f64::INFINITY), text_signature = "(limit, t0=0.0, t_end=math.inf)")]
    fn actuator_saturation(limit: &Bound<'_, PyAny>, t0: f64, t_end: f64) -> PyResult<Self> {
        checked(FaultKind::ActuatorSaturation { limit: pair(limit, "limit")? }, t0, t_end)
    }

    /// Loss of one motor: the joint gets no torque from t0 on (until t_end).
    #[staticmethod]
    #[pyo3(signature = (joint, t0 = 0.0, t_end = f64::INFINITY), text_signature = "(joint, t0=0.0, t_end=math.inf)")]
    fn motor_loss(joint: &Bound<'_, PyAny>, t0: f64, t_end: f64) -> PyResult<Self> {
        checked(FaultKind::MotorLoss { joint: self::joint(joint)? }, t0, t_end)
    }

    /// A sudden load on the shank: a point mass ``mass`` [kg] > 0 at ``distance`` [m] ≥ 0 from
    /// the knee (default: at the ankle, the plant's l2), attached at t0 moving with the shank.
    #[staticmethod]
    #[pyo3(
        signature = (mass, t0 = 0.0, t_end = f64::INFINITY, distance = None),
        text_signature = "(mass, t0=0.0, t_end=math.inf, distance=None)"
    )]
    fn shank_load(mass: f64, t0: f64, t_end: f64, distance: Option<f64>) -> PyResult<Self> {
        let mut f = checked(FaultKind::ShankLoad { mass, distance: distance.unwrap_or(0.0) }, t0, t_end)?;
        f.at_ankle = distance.is_none();
        Ok(f)
    }

    /// An external load torque on the joints [N·m] from t0: ``load_torque("knee", 0.5,
    /// magnitude=10.0)`` or ``load_torque([0.0, 10.0], 0.5)``.
    #[staticmethod]
    #[pyo3(
        signature = (joint_or_torques, t0 = 0.0, magnitude = None, t_end = f64::INFINITY),
        text_signature = "(joint_or_torques, t0=0.0, magnitude=None, t_end=math.inf)"
    )]
    fn load_torque(joint_or_torques: &Bound<'_, PyAny>, t0: f64, magnitude: Option<f64>, t_end: f64) -> PyResult<Self> {
        let torque: Vec2 = joint_vector(joint_or_torques, magnitude, "load_torque")?;
        checked(FaultKind::LoadTorque { torque }, t0, t_end)
    }

    /// "dropout", "stuck", "spike", "actuator_saturation", "motor_loss", "shank_load" or
    /// "load_torque" (the names of `simulate`'s fault bits).
    #[getter]
    fn kind(&self) -> &'static str {
        let bit = self.fault.kind.bit();
        exo_sim::FAULT_NAMES[bit.trailing_zeros() as usize % exo_sim::FAULT_NAMES.len()]
    }

    #[getter]
    fn t0(&self) -> f64 {
        self.fault.t_start
    }

    /// The window's end (a spike acts on one sample: t_end = t0).
    #[getter]
    fn t_end(&self) -> f64 {
        self.fault.t_end
    }

    fn __repr__(&self) -> String {
        let window = format!("t0={}, t_end={}", self.fault.t_start, self.fault.t_end);
        match self.fault.kind {
            FaultKind::Dropout => format!("Fault.dropout({window})"),
            FaultKind::Stuck { joint } => format!("Fault.stuck({joint:?}, {window})"),
            FaultKind::Spike { joint, magnitude } => {
                format!("Fault.spike({joint:?}, t0={}, magnitude={magnitude})", self.fault.t_start)
            }
            FaultKind::ActuatorSaturation { limit } => {
                format!("Fault.actuator_saturation({:?}, {window})", limit.as_slice())
            }
            FaultKind::MotorLoss { joint } => format!("Fault.motor_loss({joint:?}, {window})"),
            FaultKind::ShankLoad { mass, distance } => {
                let at = if self.at_ankle { "ankle".to_string() } else { format!("{distance} m") };
                format!("Fault.shank_load({mass} kg at {at}, {window})")
            }
            FaultKind::LoadTorque { torque } => format!("Fault.load_torque({:?}, {window})", torque.as_slice()),
        }
    }
}

/// The faults of a `faults=` argument (any iterable of `Fault`), resolved for a plant with
/// shank length `l2`.
pub fn faults_from_py(obj: Option<&Bound<'_, PyAny>>, l2: f64) -> PyResult<Vec<Fault>> {
    let Some(obj) = obj else { return Ok(Vec::new()) };
    let not_faults = || error(Kind::Input, "faults: expected a list of exohinf.Fault");
    let items = obj.try_iter().map_err(|_| not_faults())?;
    let mut out = Vec::new();
    for item in items {
        let item = item?;
        let f = item.cast::<PyFault>().map_err(|_| {
            error(
                Kind::Input,
                format!(
                    "faults: expected exohinf.Fault items, got {}",
                    item.get_type().name().map_or_else(|_| "?".into(), |n| n.to_string())
                ),
            )
        })?;
        out.push(f.get().resolved(l2));
    }
    Ok(out)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyFault>()?;
    m.add("FAULT_NAMES", PyTuple::new(m.py(), exo_sim::FAULT_NAMES)?)?;
    Ok(())
}
