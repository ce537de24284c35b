//! Fault injection: sensor and actuator faults and a sudden shank load, each over a time
//! window [t_start, t_end) of sample times (t_end = ∞: from t_start on).
//!
//! Where each acts in the sample (see [`crate::run`]):
//! - sensor faults change the measured joint angles y after noise and delay: a **dropout**
//!   removes the whole measurement (the estimator predicts, the controller is told
//!   `measurement(false)`; without an estimator the last estimate is held), a **stuck** sensor
//!   repeats the joint's last value before the window, a **spike** adds `magnitude` to one
//!   sample (the first at or after t_start; t_end is not used);
//! - actuator faults change the torque reaching the plant (not the controller's, nor the one
//!   the estimator is told): **saturation** clamps |τⱼ| ≤ limitⱼ, **motor loss** zeroes a joint;
//! - a **shank load** adds a point mass to the shank at `distance` from the knee (the plant's
//!   m2, d2, I2 change; the load moves with the shank when attached), a **load torque** adds a
//!   constant external torque on the joints.

use exo_core::types::Vec2;
use exo_core::{ExoParams, Exoskeleton, ParamError};

use crate::invalid;

/// A joint: 0 = hip (θ1), 1 = knee (θ2).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Joint {
    Hip,
    Knee,
}

impl Joint {
    pub fn index(self) -> usize {
        match self {
            Self::Hip => 0,
            Self::Knee => 1,
        }
    }
}

/// What goes wrong.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FaultKind {
    /// No measurement at all (both angles missing).
    Dropout,
    /// The joint's sensor repeats its last value before the window.
    Stuck { joint: Joint },
    /// `magnitude` \[rad\] added to the joint's measurement on one sample.
    Spike { joint: Joint, magnitude: f64 },
    /// The plant's actuators deliver at most `limit` [N·m] per joint (≥ 0), below the
    /// controller's own limit.
    ActuatorSaturation { limit: Vec2 },
    /// The joint's motor delivers no torque.
    MotorLoss { joint: Joint },
    /// A point mass `mass` \[kg\] (> 0) on the shank at `distance` \[m\] (≥ 0) from the knee.
    ShankLoad { mass: f64, distance: f64 },
    /// An external torque [N·m] on the joints.
    LoadTorque { torque: Vec2 },
}

impl FaultKind {
    /// The bit of this kind in [`crate::SimResult::injected`].
    pub fn bit(&self) -> u32 {
        1 << match self {
            Self::Dropout => 0,
            Self::Stuck { .. } => 1,
            Self::Spike { .. } => 2,
            Self::ActuatorSaturation { .. } => 3,
            Self::MotorLoss { .. } => 4,
            Self::ShankLoad { .. } => 5,
            Self::LoadTorque { .. } => 6,
        }
    }
}

/// Names of the bits of [`crate::SimResult::injected`], in bit order.
pub const FAULT_NAMES: [&str; 7] =
    ["dropout", "stuck", "spike", "actuator_saturation", "motor_loss", "shank_load", "load_torque"];

/// A fault over [t_start, t_end).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fault {
    pub kind: FaultKind,
    pub t_start: f64,
    pub t_end: f64,
}

impl Fault {
    /// Checks finite values, t_end > t_start (∞ allowed; not for spikes, which use t_start
    /// only), limits ≥ 0, mass > 0 and distance ≥ 0.
    pub fn validate(&self) -> Result<(), ParamError> {
        if !self.t_start.is_finite() {
            return Err(invalid("fault.t_start", self.t_start, "finite"));
        }
        if !matches!(self.kind, FaultKind::Spike { .. }) && (self.t_end.is_nan() || self.t_end <= self.t_start) {
            return Err(invalid("fault.t_end", self.t_end, "> t_start (inf allowed)"));
        }
        match self.kind {
            FaultKind::Dropout | FaultKind::Stuck { .. } | FaultKind::MotorLoss { .. } => Ok(()),
            FaultKind::Spike { magnitude, .. } if !magnitude.is_finite() => {
                Err(invalid("fault.spike.magnitude", magnitude, "finite [rad]"))
            }
            FaultKind::Spike { .. } => Ok(()),
            FaultKind::ActuatorSaturation { limit } => match limit.iter().find(|l| !(l.is_finite() && **l >= 0.0)) {
                Some(&bad) => Err(invalid("fault.actuator_saturation.limit", bad, "finite and >= 0 per joint [N m]")),
                None => Ok(()),
            },
            FaultKind::ShankLoad { mass, distance } => {
                if !(mass.is_finite() && mass > 0.0) {
                    Err(invalid("fault.shank_load.mass", mass, "finite and > 0 [kg]"))
                } else if !(distance.is_finite() && distance >= 0.0) {
                    Err(invalid("fault.shank_load.distance", distance, "finite and >= 0 [m]"))
                } else {
                    Ok(())
                }
            }
            FaultKind::LoadTorque { torque } => match torque.iter().find(|v| !v.is_finite()) {
                Some(&bad) => Err(invalid("fault.load_torque.torque", bad, "finite [N m]")),
                None => Ok(()),
            },
        }
    }

    /// Whether the fault acts on the sample k at time t = k dt.
    fn active(&self, k: usize, t: f64, dt: f64) -> bool {
        match self.kind {
            // The first sample at or after t_start (robust to t_start = k dt in rounding).
            FaultKind::Spike { .. } => k as f64 == (self.t_start / dt - 1e-9).ceil().max(0.0),
            _ => t >= self.t_start && t < self.t_end,
        }
    }
}

/// The plant's parameters with a point mass `mass` on the shank at `distance` from the knee:
/// the combined mass, centre of mass and inertia about it (parallel-axis theorem).
pub fn loaded_params(p: &ExoParams, mass: f64, distance: f64) -> ExoParams {
    let m2 = p.m2 + mass;
    let d2 = (p.m2 * p.d2 + mass * distance) / m2;
    let i2 = p.I2 + p.m2 * (p.d2 - d2) * (p.d2 - d2) + mass * (distance - d2) * (distance - d2);
    ExoParams { m2, d2, I2: i2, ..*p }
}

/// The faults of one run and their state (the held values of stuck sensors).
pub(crate) struct FaultState<'a> {
    faults: &'a [Fault],
    /// The value each fault holds (stuck sensors), captured at its first active sample.
    held: Vec<Option<f64>>,
    /// The last measured angles before the sensor faults (what a stuck sensor repeats).
    last_raw: Option<Vec2>,
    dt: f64,
}

/// What the faults do to one sample.
pub(crate) struct Sample {
    /// The injected-fault bits active this sample.
    pub mask: u32,
    /// The plant model this sample (a shank load changes it).
    pub plant: Exoskeleton,
    /// External torque of load-torque faults [N·m].
    pub load_torque: Vec2,
}

impl<'a> FaultState<'a> {
    pub(crate) fn new(faults: &'a [Fault], dt: f64) -> Self {
        Self { faults, held: vec![None; faults.len()], last_raw: None, dt }
    }

    /// The mask, the plant and the load torque at sample k (time t).
    pub(crate) fn sample(&self, k: usize, t: f64, plant: &Exoskeleton) -> Result<Sample, ParamError> {
        let mut out = Sample { mask: 0, plant: *plant, load_torque: Vec2::zeros() };
        let mut params = *plant.params();
        let mut loaded = false;
        for f in self.faults.iter().filter(|f| f.active(k, t, self.dt)) {
            out.mask |= f.kind.bit();
            match f.kind {
                FaultKind::ShankLoad { mass, distance } => {
                    params = loaded_params(&params, mass, distance);
                    loaded = true;
                }
                FaultKind::LoadTorque { torque } => out.load_torque += torque,
                _ => {}
            }
        }
        if loaded {
            out.plant = Exoskeleton::new(params)?;
        }
        Ok(out)
    }

    /// The measured angles after the sensor faults (None: dropout).
    pub(crate) fn measure(&mut self, k: usize, t: f64, raw: Vec2) -> Option<Vec2> {
        let mut y = raw;
        let mut dropped = false;
        for (i, f) in self.faults.iter().enumerate() {
            if !f.active(k, t, self.dt) {
                if !matches!(f.kind, FaultKind::Spike { .. }) {
                    self.held[i] = None;
                }
                continue;
            }
            match f.kind {
                FaultKind::Dropout => dropped = true,
                FaultKind::Stuck { joint } => {
                    let j = joint.index();
                    let value = *self.held[i].get_or_insert(self.last_raw.map_or(raw[j], |last| last[j]));
                    y[j] = value;
                }
                FaultKind::Spike { joint, magnitude } => y[joint.index()] += magnitude,
                _ => {}
            }
        }
        self.last_raw = Some(raw);
        if dropped {
            None
        } else {
            Some(y)
        }
    }

    /// The torque reaching the plant after the actuator faults.
    pub(crate) fn actuate(&self, k: usize, t: f64, u: Vec2) -> Vec2 {
        let mut u = u;
        for f in self.faults.iter().filter(|f| f.active(k, t, self.dt)) {
            match f.kind {
                FaultKind::ActuatorSaturation { limit } => {
                    u = Vec2::new(u[0].clamp(-limit[0], limit[0]), u[1].clamp(-limit[1], limit[1]));
                }
                FaultKind::MotorLoss { joint } => u[joint.index()] = 0.0,
                _ => {}
            }
        }
        u
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fault(kind: FaultKind, t_start: f64, t_end: f64) -> Fault {
        Fault { kind, t_start, t_end }
    }

    #[test]
    fn sensor_faults_act_in_their_windows() {
        let faults = [
            fault(FaultKind::Stuck { joint: Joint::Hip }, 0.002, 0.004),
            fault(FaultKind::Spike { joint: Joint::Knee, magnitude: 1.0 }, 0.003, f64::NAN),
            fault(FaultKind::Dropout, 0.005, 0.006),
        ];
        let mut s = FaultState::new(&faults, 1e-3);
        let y: Vec<Option<Vec2>> =
            (0..8).map(|k| s.measure(k, k as f64 * 1e-3, Vec2::new(k as f64, 10.0 * k as f64))).collect();
        assert_eq!(y[1], Some(Vec2::new(1.0, 10.0)));
        // Stuck at the last value before the window (sample 1), for samples 2 and 3.
        assert_eq!(y[2], Some(Vec2::new(1.0, 20.0)));
        assert_eq!(y[3], Some(Vec2::new(1.0, 31.0)));
        assert_eq!(y[4], Some(Vec2::new(4.0, 40.0)));
        assert_eq!((y[5], y[6]), (None, Some(Vec2::new(6.0, 60.0))));
    }

    #[test]
    fn actuator_faults_and_the_shank_load() {
        let faults = [
            fault(FaultKind::ActuatorSaturation { limit: Vec2::new(20.0, 5.0) }, 0.0, 0.01),
            fault(FaultKind::MotorLoss { joint: Joint::Knee }, 0.005, f64::INFINITY),
            fault(FaultKind::ShankLoad { mass: 2.0, distance: 0.43 }, 0.005, f64::INFINITY),
        ];
        let s = FaultState::new(&faults, 1e-3);
        assert_eq!(s.actuate(0, 0.0, Vec2::new(50.0, -50.0)), Vec2::new(20.0, -5.0));
        assert_eq!(s.actuate(6, 0.006, Vec2::new(50.0, -50.0)), Vec2::new(20.0, 0.0));
        assert_eq!(s.actuate(20, 0.02, Vec2::new(50.0, -50.0)), Vec2::new(50.0, 0.0));
        let Ok(leg) = Exoskeleton::new(ExoParams::adult_default()) else { unreachable!() };
        let Ok(before) = s.sample(0, 0.0, &leg) else { unreachable!() };
        let Ok(after) = s.sample(6, 0.006, &leg) else { unreachable!() };
        assert_eq!((before.mask, after.mask), (1 << 3, (1 << 3) | (1 << 4) | (1 << 5)));
        assert_eq!(before.plant, leg);
        // 2 kg at the ankle: the shank's gravity torque coefficient g (m2 d2) grows by g · 2 · 0.43.
        let (p0, p1) = (leg.params(), after.plant.params());
        assert!((p1.m2 * p1.d2 - p0.m2 * p0.d2 - 2.0 * 0.43).abs() < 1e-12);
        assert!(p1.I2 > p0.I2);
    }

    #[test]
    fn validation_names_the_field() {
        let bad = fault(FaultKind::ShankLoad { mass: 0.0, distance: 0.1 }, 0.0, 1.0);
        assert_eq!(bad.validate().map_err(|e| e.field), Err("fault.shank_load.mass"));
        let bad = fault(FaultKind::Dropout, 1.0, 0.5);
        assert_eq!(bad.validate().map_err(|e| e.field), Err("fault.t_end"));
        let bad = fault(FaultKind::ActuatorSaturation { limit: Vec2::new(-1.0, 1.0) }, 0.0, 1.0);
        assert_eq!(bad.validate().map_err(|e| e.field), Err("fault.actuator_saturation.limit"));
        assert_eq!(fault(FaultKind::Spike { joint: Joint::Hip, magnitude: 1.0 }, 0.0, f64::NAN).validate(), Ok(()));
    }
}
